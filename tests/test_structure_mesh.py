"""A user's mesh without the contract's tags gets an error that says which and how to tag it."""
import pytest

from meshes.beam import add_group, gmsh_model
from structure.mesh import MeshError, read_mesh


def _unit_square(gmsh, plane="xy"):
    """A unit square's surface in the plane z = 0 (``xy``) or y = 0 (``xz``): (surface, lines)."""
    geo = gmsh.model.geo
    corners = ((0, 0), (1, 0), (1, 1), (0, 1))
    p = [geo.addPoint(a, 0, b, 0.5) if plane == "xz" else geo.addPoint(a, b, 0, 0.5)
         for a, b in corners]
    lines = [geo.addLine(p[i], p[(i + 1) % 4]) for i in range(4)]
    surf = geo.addPlaneSurface([geo.addCurveLoop(lines)])
    geo.synchronize()
    return surf, lines


def _square(path, groups, dim=2, mesh_dim=2):
    with gmsh_model("user") as gmsh:
        surf, lines = _unit_square(gmsh)
        for name, (d, ents) in groups.items():
            add_group(gmsh, d, [surf] if d == 2 else [lines[i] for i in ents], name)
        gmsh.model.mesh.generate(mesh_dim)
        gmsh.write(str(path))
    return path


def test_missing_file(tmp_path):
    with pytest.raises(MeshError, match="not found"):
        read_mesh(tmp_path / "nope.msh")


def test_missing_interface(tmp_path):
    p = _square(tmp_path / "a.msh", {"solid": (2, []), "clamped": (1, [0])})
    with pytest.raises(MeshError, match=r"missing physical group 'interface'.*addPhysicalGroup\(1"):
        read_mesh(p)


def test_missing_clamped(tmp_path):
    p = _square(tmp_path / "a.msh", {"solid": (2, []), "interface": (1, [1])})
    with pytest.raises(MeshError, match="'clamped'"):
        read_mesh(p)


def test_no_cell_group(tmp_path):
    p = _square(tmp_path / "a.msh", {"clamped": (1, [0]), "interface": (1, [1])})
    with pytest.raises(MeshError, match=r"physical group on the cells.*addPhysicalGroup\(2"):
        read_mesh(p)


def test_interface_on_wrong_dimension(tmp_path):
    p = _square(tmp_path / "a.msh", {"solid": (2, []), "clamped": (1, [0]), "interface": (2, [])})
    with pytest.raises(MeshError, match="interface"):
        read_mesh(p)


def test_empty_interface(tmp_path):
    path = tmp_path / "empty.msh"
    with gmsh_model("empty") as gmsh:
        surf, lines = _unit_square(gmsh)
        ghost = gmsh.model.addDiscreteEntity(1)       # a curve without elements
        add_group(gmsh, 2, [surf], "solid"); add_group(gmsh, 1, [lines[0]], "clamped")
        add_group(gmsh, 1, [ghost], "interface")
        gmsh.model.mesh.generate(2)
        gmsh.write(str(path))
    with pytest.raises(MeshError, match="'interface' is empty"):
        read_mesh(path)


def test_only_lines_is_wrong_dimension(tmp_path):
    p = _square(tmp_path / "a.msh", {"solid": (2, []), "clamped": (1, [0]), "interface": (1, [1])}, mesh_dim=1)
    with pytest.raises(MeshError, match="wrong dimension"):
        read_mesh(p)


def test_wrong_dimension_3d_surface(tmp_path):
    path = tmp_path / "shell.msh"
    with gmsh_model("shell") as gmsh:
        surf, lines = _unit_square(gmsh, plane="xz")
        add_group(gmsh, 2, [surf], "solid"); add_group(gmsh, 1, [lines[0]], "clamped")
        add_group(gmsh, 1, [lines[1]], "interface")
        gmsh.model.mesh.generate(2)
        gmsh.write(str(path))
    with pytest.raises(MeshError, match="wrong dimension"):
        read_mesh(path)
