"""A 3-D plate standing on its base: the box x in [x0, x0 + thickness], y in [0, height],
z in [0, width], tetrahedra; the base y = 0 is ``clamped``, the face x = x0 is the
``interface`` (the wetted face; ``wet_side="right"`` picks x = x0 + thickness)."""
from __future__ import annotations

from pathlib import Path

from meshes.beam import add_group, gmsh_model
from meshes.names import CLAMPED, DOMAIN, INTERFACE


def build(path, size: float = 0.01, thickness: float = 0.015, height: float = 0.15,
          width: float = 0.1, x0: float = 0.0, wet_side: str = "left") -> Path:
    if wet_side not in ("left", "right"):
        raise ValueError(f"wet_side {wet_side!r}: expected 'left' or 'right'")
    if min(size, thickness, height, width) <= 0:
        raise ValueError("lengths and the element size must be positive")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with gmsh_model("plate3d") as gmsh:
        box = gmsh.model.occ.addBox(x0, 0.0, 0.0, thickness, height, width)
        gmsh.model.occ.synchronize()
        eps = 1e-3 * min(size, thickness, height, width)  # OCC boxes carry a ~1e-7 tolerance
        xw = x0 if wet_side == "left" else x0 + thickness

        def faces(xmin, ymin, zmin, xmax, ymax, zmax):
            return [t for d, t in gmsh.model.getEntitiesInBoundingBox(
                xmin - eps, ymin - eps, zmin - eps, xmax + eps, ymax + eps, zmax + eps, 2)]

        base = faces(x0, 0, 0, x0 + thickness, 0, width)
        wet = faces(xw, 0, 0, xw, height, width)
        assert len(base) == 1 and len(wet) == 1, (base, wet)
        add_group(gmsh, 3, [box], DOMAIN)
        add_group(gmsh, 2, base, CLAMPED)
        add_group(gmsh, 2, wet, INTERFACE)
        gmsh.option.setNumber("Mesh.MeshSizeMin", size)
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.model.mesh.generate(3)
        gmsh.write(str(path))
    return path
