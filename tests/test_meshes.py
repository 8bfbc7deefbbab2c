"""The gmsh builders: tagged groups, geometry, the command line."""
import numpy as np
import pytest

from meshes import beam, build, gate, plate3d, sabo_plate
from meshes.names import CLAMPED, INTERFACE
from structure.mesh import check_mesh


def _group_nodes(path, name):
    import gmsh
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    try:
        gmsh.merge(str(path))
        for dim, tag in gmsh.model.getPhysicalGroups():
            if gmsh.model.getPhysicalName(dim, tag) == name:
                _, x = gmsh.model.mesh.getNodesForPhysicalGroup(dim, tag)
                return np.asarray(x).reshape(-1, 3)
    finally:
        gmsh.finalize()


def test_gate_geometry(tmp_path):
    p = gate.build(tmp_path / "gate.msh", size=0.0025, x0=0.1)
    info = check_mesh(p)
    assert info["tdim"] == 2 and info["gdim"] == 2
    wet = _group_nodes(p, INTERFACE)
    top = _group_nodes(p, CLAMPED)
    assert np.allclose(wet[:, 0], 0.1, atol=1e-12)                  # wetted face x = x0
    assert np.ptp(wet[:, 1]) == pytest.approx(0.079, rel=1e-12)     # the whole free length
    assert np.allclose(top[:, 1], 0.079, atol=1e-12)                # clamped at the top
    assert np.ptp(top[:, 0]) == pytest.approx(0.005, rel=1e-12)


def test_gate_wet_bottom(tmp_path):
    wet = _group_nodes(gate.build(tmp_path / "g.msh", size=0.0025, wet_bottom=True), INTERFACE)
    assert np.any(np.isclose(wet[:, 1], 0.0) & np.isclose(wet[:, 0], 0.105))


@pytest.mark.parametrize("upstream,x_wet", [("left", 0.2), ("right", 0.215)])
def test_sabo_plate_upstream(tmp_path, upstream, x_wet):
    p = sabo_plate.build(tmp_path / "s.msh", size=0.005, x0=0.2, upstream=upstream, height=0.12)
    wet = _group_nodes(p, INTERFACE)
    assert np.allclose(wet[:, 0], x_wet, atol=1e-12)
    assert np.ptp(wet[:, 1]) == pytest.approx(0.12, rel=1e-12)
    assert np.allclose(_group_nodes(p, CLAMPED)[:, 1], 0.0, atol=1e-12)


def test_plate3d(tmp_path):
    p = plate3d.build(tmp_path / "p.msh", size=0.03)
    info = check_mesh(p)
    assert info["tdim"] == 3 and info["groups"][INTERFACE][0] == 2
    assert np.allclose(_group_nodes(p, INTERFACE)[:, 0], 0.0, atol=1e-12)
    assert np.allclose(_group_nodes(p, CLAMPED)[:, 1], 0.0, atol=1e-12)


def test_build_cli(tmp_path, capsys):
    out = tmp_path / "b.msh"
    assert build.main(["beam", "--size", "0.05", "--length", "0.5", "--out", str(out)]) == 0
    assert np.ptp(_group_nodes(out, CLAMPED)[:, 1]) == pytest.approx(0.05)
    assert np.allclose(_group_nodes(out, INTERFACE)[:, 0], 0.5)
    with pytest.raises(SystemExit):
        build.main(["gate", "--upstream", "left", "--out", str(out)])  # gate has no --upstream
