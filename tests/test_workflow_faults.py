"""The bad-input and fault matrix: each case ends with its exit code and a message that names
the problem (no traceback), and a run stopped from outside keeps what it computed."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from meshes import build as mesh_build, plate3d
from workflows import cantilever, dam_break, elastic_gate, hydrostatic, sabo_dam

ROOT = Path(__file__).resolve().parent.parent
GATE = ["--dx", "0.005", "--set", "output.progress=false", "--set", "output.png=false",
        "--set", "output.snapshot_dt=0"]
SABO = ["--dx", "0.02", "--set", "scene.flume_length=0.4", "--set", "scene.wall_height=0.3",
        "--set", "scene.reservoir_width=0.3", "--set", "scene.reservoir_depth=0.2",
        "--set", "scene.plate_x=0.1", "--set", "scene.plate_height=0.15",
        "--set", "output.progress=false", "--set", "output.png=false"]
TINY_DAM = ["--dx", "0.02", "--set", "scene.tank_length=0.6", "--set", "scene.tank_height=0.4",
            "--set", "scene.column_width=0.2", "--set", "scene.column_height=0.2",
            "--set", "output.png=false"]


def _err(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return err


# --- the output folder, before anything runs ------------------------------------------------

@pytest.mark.parametrize("main,base", [(hydrostatic.main, ["--no-progress"]), (elastic_gate.main, GATE)])
def test_output_dir_that_is_a_file(tmp_path, capsys, main, base):
    f = tmp_path / "results"
    f.write_text("a file")
    assert main(base + ["--max-steps", "1", "--output-dir", str(f)]) == 2
    assert "exists and is not a folder" in _err(capsys)


def test_output_dir_on_a_pseudo_file_system(capsys):
    assert hydrostatic.main(["--max-steps", "1", "--no-progress",
                             "--output-dir", "/proc/fsi_test_output"]) == 2
    err = _err(capsys)
    assert "/proc/fsi_test_output" in err and "pseudo file system" in err


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into any folder")
def test_output_dir_without_write_permission(tmp_path, capsys):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    try:
        assert hydrostatic.main(["--max-steps", "1", "--no-progress", "--output-dir", str(d)]) == 2
        assert "permission denied" in _err(capsys)
    finally:
        d.chmod(0o700)


# --- bad input that used to end in a traceback -----------------------------------------------

def test_replay_of_a_file_that_is_not_hdf5(tmp_path, capsys):
    bad = tmp_path / "loads.h5"
    bad.write_text("not hdf5")
    assert sabo_dam.main(SABO + ["--replay", str(bad), "--output-dir", str(tmp_path / "o")]) == 2
    assert "not an HDF5 file" in _err(capsys)


@pytest.mark.parametrize("size", ["0", "nan", "-1"])
def test_mesh_builder_refuses_a_bad_size(tmp_path, capsys, size):
    with pytest.raises(SystemExit) as e:
        mesh_build.main(["gate", "--size", size, "--out", str(tmp_path / "g.msh")])
    assert e.value.code == 2
    assert "--size" in capsys.readouterr().err


def test_a_spacing_that_needs_more_memory_than_the_machine_has(tmp_path, capsys):
    assert elastic_gate.main(GATE[2:] + ["--dx", "1e-5", "--output-dir", str(tmp_path / "o")]) == 2
    err = _err(capsys)
    assert "fluid.dx" in err and "GiB" in err and "available" in err
    assert not (tmp_path / "o").exists()


def test_a_3d_mesh_in_the_2d_gate_is_refused_with_advice_that_works(tmp_path, capsys):
    m = plate3d.build(tmp_path / "plate.msh", size=0.01, thickness=0.005, height=0.079, width=0.02)
    assert elastic_gate.main(GATE + ["--mesh", str(m), "--set", 'structure.plane="auto"',
                                     "--set", "structure.degree=1",
                                     "--output-dir", str(tmp_path / "o")]) == 2
    err = _err(capsys)
    assert "3-D mesh" in err and "2-D" in err and "meshes.build gate" in err


def test_config_that_is_a_binary_file(tmp_path, capsys):
    b = tmp_path / "scene.toml"
    b.write_bytes(bytes(range(256)) * 4)
    assert hydrostatic.main(["--config", str(b), "--output-dir", str(tmp_path / "o")]) == 2
    err = _err(capsys)
    assert str(b) in err and "not a text file" in err


def test_too_few_particles_are_warned_about(tmp_path):
    assert hydrostatic.main(["--dx", "0.2", "--max-steps", "2", "--no-progress",
                             "--output-dir", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert any("fluid particles" in w and "too few" in w for w in s["warnings"])


@pytest.mark.parametrize("argv,words", [
    (["--bogus"], ["unrecognized arguments", "--bogus"]),
    (["--set", "fluid.dxx=0.01"], ["dxx"]),
    (["--set", "fluid.dx=-1"], ["fluid.dx"]),
    (["--set", "structure.nu=0.5"], ["structure.nu"]),
    (["--set", "structure.E=-3"], ["structure.E"]),
    (["--set", "scene.water_height=0.5"], ["tank_height"]),
    (["--mesh", "/nonexistent/gate.msh"], ["not found"]),
    (["--coupling", "explicit"], ["added-mass ratio", "--coupling implicit"]),
    (["--dt", "0.01"], ["fluid.dt", "cfl", "--dt"]),
])
def test_bad_input_names_the_problem(tmp_path, capsys, argv, words):
    try:
        rc = elastic_gate.main(GATE + argv + ["--output-dir", str(tmp_path / "o")])
    except SystemExit as e:              # argparse's own errors
        rc = e.code
    assert rc == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)


def test_cantilever_refuses_time_flags_in_static_mode(tmp_path, capsys):
    assert cantilever.main(["--mode", "static", "--dt", "1e-4",
                            "--output-dir", str(tmp_path / "o")]) == 2
    assert "--dt" in _err(capsys)


def test_help_says_what_the_scene_is(capsys):
    for main, words in ((hydrostatic.main, ["Water of depth", "--fluid-method"]),
                        (dam_break.main, ["Dam break", "--preset"])):
        with pytest.raises(SystemExit):
            main(["--help"])
        out = capsys.readouterr().out
        for w in words:
            assert w in out
        assert "A workflow supplies" not in out


# --- runs stopped from outside --------------------------------------------------------------

def _start(argv, env_extra=None, **kw):
    env = dict(os.environ, FSI_NUMBA_THREADS="1", **(env_extra or {}))
    return subprocess.Popen([sys.executable, "-m", "workflows.dam_break", *argv], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _wait_for_rows(path: Path, rows: int, proc, timeout=240.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if path.is_file() and len(path.read_text().splitlines()) >= rows:
            return
        if proc.poll() is not None:
            raise AssertionError(f"the run ended early: {proc.communicate()}")
        time.sleep(0.2)
    raise AssertionError("no rows in time")


def test_sigterm_stops_the_run_like_ctrl_c(tmp_path):
    out = tmp_path / "run"
    p = _start(TINY_DAM + ["--t-end", "50", "--output-dir", str(out)])
    _wait_for_rows(out / "probes.csv", 20, p)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 1, err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "terminated" and "SIGTERM" in s["error"] and s["steps"] > 0
    rows = (out / "probes.csv").read_text().splitlines()
    assert len(rows) >= s["steps"] + 2            # the comment, the header, t = 0, every step
    with h5py.File(out / "particles.h5", "r") as f:
        assert len(f.keys()) >= 1
    assert not list(out.glob("*.tmp"))


def test_kill_9_leaves_readable_outputs(tmp_path):
    out = tmp_path / "run"
    p = _start(TINY_DAM + ["--t-end", "50", "--set", "run.snapshot_dt=0.002", "--output-dir", str(out)])
    _wait_for_rows(out / "probes.csv", 60, p)
    time.sleep(1.5)
    p.kill()
    p.communicate(timeout=60)
    with h5py.File(out / "particles.h5", "r") as f:     # whole on disk between frames
        frames = sorted(f.keys())
        assert len(frames) >= 2 and f[frames[-1]]["x"].shape[1] == 3
    xdmf = (out / "particles.xdmf").read_text()
    assert xdmf.rstrip().endswith("</Xdmf>")
    a = np.loadtxt(out / "force.csv", delimiter=",", skiprows=2, ndmin=2)   # every row whole
    assert a.shape[0] >= 58 and a.shape[1] == 7 and np.all(np.diff(a[:, 0]) > 0)


def test_a_full_disk_mid_run_is_a_message_and_exit_1(tmp_path):
    """A write that fails as on a full disk (ENOSPC, injected at the 200th row): the run stops
    with a message naming it and what was saved, exit code 1, the rows before it kept, the
    summary written, and no temporary file left."""
    out = tmp_path / "run"
    p = _start(TINY_DAM + ["--t-end", "5", "--set", "run.snapshot_dt=0.01", "--output-dir", str(out)],
               env_extra={"FSI_INJECT_WRITE_FAULT": "200"})
    _, err = p.communicate(timeout=300)
    assert p.returncode == 1, err
    assert "Traceback" not in err and "writing the outputs failed" in err and "No space" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "io-error" and s["steps"] > 0
    assert len((out / "probes.csv").read_text().splitlines()) > 10
    assert not list(out.glob("*.tmp"))


# --- one [output] table ------------------------------------------------------------------------

def test_fluid_scenes_take_the_coupled_scenes_output_keys(tmp_path):
    """progress, snapshot_dt, sample_every and checkpoint_every live in [output], as the coupled
    scenes spell them; earlier scene files' [run] spellings are read as [output]'s (a later
    source wins, whichever table it uses); a bad value names output.KEY."""
    from workflows.cli import build_parser, resolve as resolve_args
    from workflows.dam_break import PRESETS, WORKFLOW
    from workflows.output import OutputConfig
    from workflows.coupled_config import OutputConfig as Coupled
    assert Coupled is OutputConfig                                 # one [output] table

    def resolve(argv):
        return resolve_args(WORKFLOW, build_parser(WORKFLOW).parse_args(argv))
    sec = resolve(["--preset", "lobovsky", "--set", "output.snapshot_dt=0.02",
                   "--set", "output.progress=false", "--set", "output.sample_every=3"])
    o = sec["output"]
    assert (o.snapshot_dt, o.progress, o.sample_every) == (0.02, False, 3)
    sec = resolve(["--preset", "lobovsky"])
    assert sec["output"].snapshot_dt == PRESETS["lobovsky"]["output"]["snapshot_dt"]
    sec = resolve(["--preset", "lobovsky", "--set", "run.snapshot_dt=0.03"])
    assert sec["output"].snapshot_dt == 0.03 and not hasattr(sec["run"], "snapshot_dt")
    old = tmp_path / "old.toml"       # an earlier version's config.toml: [run] keys, "none"s
    old.write_text('[run]\nt_end = 0.5\nsnapshot_dt = 0.125\n[output]\nsnapshot_dt = "none"\n')
    sec = resolve(["--config", str(old)])
    assert (sec["run"].t_end, sec["output"].snapshot_dt) == (0.5, 0.125)
    rc = dam_break.main(["--preset", "lobovsky", "--set", "output.snapshot_dt=-1",
                         "--output-dir", str(tmp_path / "bad")])
    assert rc == 2
