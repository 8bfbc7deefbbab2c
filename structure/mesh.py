"""Reading a structure mesh (.msh from gmsh, ours or a user's) and checking its tags.

The contract (see :mod:`meshes.names`): cells in a physical group (any name), boundary facets
in physical groups named ``clamped`` and ``interface``. Everything is checked on the reading
rank *before* the mesh is distributed, and a :class:`MeshError` says what is wrong and how to
tag it in gmsh.

(dolfinx 0.5.2's ``gmshio.read_from_msh`` in Debian 12 is broken — it returns an undefined
name — so we open the file with gmsh ourselves and call ``gmshio.model_to_mesh``.)
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mpi4py import MPI

from meshes.names import CLAMPED, INTERFACE


class MeshError(ValueError):
    """A structure mesh that cannot be used, with the reason and the fix in the message."""


def _how_to_tag(dim: int, name: str) -> str:
    what = {1: "lines", 2: "surfaces", 3: "volumes"}.get(dim, "entities")
    return (f"tag it in gmsh: tag = gmsh.model.addPhysicalGroup({dim}, [{what}]); "
            f"gmsh.model.setPhysicalName({dim}, tag, \"{name}\")  "
            f"(gmsh >= 4.9: gmsh.model.addPhysicalGroup({dim}, [{what}], name=\"{name}\"); "
            f"in a .geo file: Physical {'Curve' if dim == 1 else 'Surface' if dim == 2 else 'Volume'}"
            f"(\"{name}\") = {{...}};)")


@dataclass
class MeshData:
    mesh: object
    cell_tags: object
    facet_tags: object
    gdim: int
    tdim: int
    groups: dict = field(default_factory=dict)   # name -> (dim, [tags])

    def facet_tag_values(self, name: str) -> list[int]:
        return list(self.groups[name][1])


def _inspect(path: Path) -> dict:
    """Open ``path`` in gmsh (this rank) and check it; leaves gmsh initialised with the model.
    Returns {"gdim", "tdim", "groups"} or {"error": message}."""
    import gmsh
    if not path.is_file():
        return {"error": f"structure mesh file not found: {path}"}
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    try:
        gmsh.merge(str(path))
    except Exception as e:  # gmsh raises a bare Exception
        return {"error": f"{path}: gmsh cannot read it as a mesh: {e}"}
    types, _, _ = gmsh.model.mesh.getElements()
    dims = set()
    for t in types:
        dims.add(gmsh.model.mesh.getElementProperties(t)[1])
    tdim = max(dims) if dims else 0
    if tdim < 2:
        hint = ""
        if not any(d >= 2 for d, _ in gmsh.model.getPhysicalGroups()):
            hint = ("; note that gmsh writes only the elements of physical groups, so the cells "
                    "need a physical group on the cells as well: " + _how_to_tag(2, "solid"))
        return {"error": f"{path}: wrong dimension: the mesh has no 2-D or 3-D elements (highest "
                         f"element dimension {tdim}); a structure mesh needs triangles/quads (2-D, "
                         f"plane strain/stress) or tetrahedra/hexahedra (3-D): "
                         f"gmsh.model.mesh.generate(2 or 3){hint}"}
    _, x, _ = gmsh.model.mesh.getNodes()
    x = np.asarray(x).reshape(-1, 3)
    gdim = tdim
    if tdim == 2 and np.abs(x[:, 2]).max(initial=0.0) > 1e-12 * max(1.0, np.abs(x).max()):
        return {"error": f"{path}: wrong dimension: a 2-D mesh must lie in the plane z = 0 "
                         f"(this surface mesh is embedded in 3-D: shells are not supported)"}
    groups: dict[str, tuple[int, list[int]]] = {}
    cell_groups = []
    for dim, tag in gmsh.model.getPhysicalGroups():
        name = gmsh.model.getPhysicalName(dim, tag)
        if dim == tdim:
            cell_groups.append(name or str(tag))
        if name:
            d, tags = groups.setdefault(name, (dim, []))
            if d != dim:
                return {"error": f"{path}: physical group '{name}' is defined on dimensions {d} and {dim}"}
            tags.append(tag)
    if not cell_groups:
        return {"error": f"{path}: no physical group on the {tdim}-D cells (gmshio reads only the "
                         f"cells of physical groups); " + _how_to_tag(tdim, "solid")}
    for name in (CLAMPED, INTERFACE):
        if name not in groups:
            have = ", ".join(f"'{n}' (dim {d})" for n, (d, _) in groups.items()) or "none"
            return {"error": f"{path}: missing physical group '{name}' on the boundary facets "
                             f"(dimension {tdim - 1}); named groups found: {have}; "
                             + _how_to_tag(tdim - 1, name)}
        d, tags = groups[name]
        if d != tdim - 1:
            return {"error": f"{path}: physical group '{name}' is on dimension {d} but must be on "
                             f"the boundary facets of this {tdim}-D mesh (dimension {tdim - 1}); "
                             + _how_to_tag(tdim - 1, name)}
        n = 0
        for tag in tags:
            for ent in gmsh.model.getEntitiesForPhysicalGroup(d, tag):
                _, etags, _ = gmsh.model.mesh.getElements(d, ent)
                n += sum(len(e) for e in etags)
        if n == 0:
            return {"error": f"{path}: physical group '{name}' is empty (no {tdim - 1}-D elements): "
                             f"its entities must be meshed, i.e. be part of the boundary of the "
                             f"meshed {tdim}-D domain; " + _how_to_tag(tdim - 1, name)}
    return {"gdim": gdim, "tdim": tdim, "groups": groups}


def check_mesh(path) -> dict:
    """Check ``path`` against the contract without building a dolfinx mesh (serial; any rank).
    Returns {"gdim", "tdim", "groups"}; raises :class:`MeshError`."""
    import gmsh
    try:
        info = _inspect(Path(path))
    finally:
        try:
            gmsh.finalize()
        except Exception:
            pass
    if "error" in info:
        raise MeshError(info["error"])
    return info


def read_mesh(path, comm: MPI.Comm = MPI.COMM_WORLD) -> MeshData:
    """Read and distribute a tagged structure mesh; raise :class:`MeshError` on every rank if
    it does not meet the contract."""
    import gmsh
    from dolfinx.io import gmshio

    path = Path(path)
    info = _inspect(path) if comm.rank == 0 else None
    info = comm.bcast(info, root=0)
    if "error" in info:
        if comm.rank == 0:
            try:
                gmsh.finalize()
            except Exception:
                pass
        raise MeshError(info["error"])
    try:
        mesh, cell_tags, facet_tags = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=info["gdim"])
    finally:
        if comm.rank == 0:
            gmsh.finalize()
    groups = info["groups"]
    # after distribution: the interface must still be there (it always is, unless gmshio dropped it)
    itags = groups[INTERFACE][1]
    n_local = int(np.isin(facet_tags.values, itags).sum())
    if comm.allreduce(n_local, op=MPI.SUM) == 0:
        raise MeshError(f"{path}: no facet of the mesh carries the '{INTERFACE}' tag after reading "
                        f"(are its elements on the boundary of the domain?); " + _how_to_tag(info["tdim"] - 1, INTERFACE))
    return MeshData(mesh, cell_tags, facet_tags, info["gdim"], info["tdim"], groups)
