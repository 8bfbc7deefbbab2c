"""workflows.cantilever: a one-step smoke run and bad input."""
import csv
import json

import pytest

from meshes.beam import add_group, gmsh_model
from workflows import cantilever

COARSE = ["--size", "0.025", "--length", "1.0", "--thickness", "0.05"]


def test_one_step_free(tmp_path):
    out = tmp_path / "run"
    rc = cantilever.main(["--mode", "free", "--max-steps", "1", *COARSE, "--output-dir", str(out)])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["steps"] == 1 and s["dofs"] == 810
    assert s["tip_deflection"] == pytest.approx(s["tip_deflection_ref"], rel=0.01)
    for name in ("config.toml", "watch.csv", "energy.csv", "structure.xdmf", "static_deflection.png"):
        assert (out / name).is_file(), name
    rows = [r for r in csv.reader(l for l in open(out / "watch.csv") if not l.startswith("#"))]
    assert rows[0] == ["t", "tip_ux", "tip_uy", "mid_ux", "mid_uy"] and len(rows) == 3


def test_convergence_table(tmp_path):
    out = tmp_path / "conv"
    rc = cantilever.main(["--mode", "convergence", "--set", "cantilever.sizes=[0.05, 0.025]",
                          "--output-dir", str(out)])
    assert rc == 0
    rows = json.loads((out / "summary.json").read_text())["convergence"]
    assert abs(rows[1]["rel_error_timoshenko"]) < abs(rows[0]["rel_error_timoshenko"]) + 1e-4
    assert "| h [m] |" in (out / "convergence.md").read_text()


@pytest.mark.parametrize("argv,msg", [(["--E", "-1"], "E"), (["--nu", "0.5"], "nu"),
                                      (["--rho", "0"], "rho"), (["--dt=-1e-3"], "dt"),
                                      (["--mesh", "/nonexistent.msh"], "not found"),
                                      (["--set", "structure.rho_inf=2"], "rho_inf")])
def test_bad_input(tmp_path, capsys, argv, msg):
    out = tmp_path / "bad"
    assert cantilever.main([*argv, "--output-dir", str(out)]) == 2
    assert msg in capsys.readouterr().err
    assert not (out / "summary.json").exists()


def test_user_mesh_without_tags(tmp_path, capsys):
    path = tmp_path / "user.msh"
    with gmsh_model("user") as gmsh:
        geo = gmsh.model.geo
        p = [geo.addPoint(x, y, 0, 0.1) for x, y in ((0, -0.025), (1, -0.025), (1, 0.025), (0, 0.025))]
        lines = [geo.addLine(p[i], p[(i + 1) % 4]) for i in range(4)]
        surf = geo.addPlaneSurface([geo.addCurveLoop(lines)])
        geo.synchronize()
        add_group(gmsh, 2, [surf], "beam"); add_group(gmsh, 1, [lines[3]], "clamped")
        gmsh.model.mesh.generate(2)
        gmsh.write(str(path))
    assert cantilever.main(["--mesh", str(path), "--output-dir", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "'interface'" in err and "addPhysicalGroup(1" in err
