"""Checkpoints and restarts: a run killed after a checkpoint and restarted gives the files of the
uninterrupted run (bit for bit), fluid-only, one-way, implicit, one process and two."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from workflows import checkpoint, dam_break, elastic_gate, sabo_dam

ROOT = Path(__file__).resolve().parent.parent
DAM = ["--dx", "0.02", "--set", "scene.tank_length=0.6", "--set", "scene.tank_height=0.4",
       "--set", "scene.column_width=0.2", "--set", "scene.column_height=0.2",
       "--set", "output.png=false", "--no-progress", "--set", "run.snapshot_dt=0.05"]
SABO = ["--dx", "0.02", "--set", "scene.flume_length=0.4", "--set", "scene.wall_height=0.3",
        "--set", "scene.reservoir_width=0.3", "--set", "scene.reservoir_depth=0.2",
        "--set", "scene.plate_x=0.1", "--set", "scene.plate_height=0.15",
        "--set", "output.progress=false", "--set", "output.png=false",
        "--set", "output.snapshot_dt=0.05"]


def _series_equal(a: Path, b: Path, names) -> None:
    for n in names:
        assert (a / n).read_bytes() == (b / n).read_bytes(), n


def _kill_after_checkpoint(module, argv, out: Path, rows_after: int = 20, timeout=300.0):
    """Run ``module`` in a subprocess, kill -9 it once a checkpoint is there and the series
    have grown ``rows_after`` rows past it."""
    env = dict(os.environ, FSI_NUMBA_THREADS="1")
    p = subprocess.Popen([sys.executable, "-m", module, *argv, "--output-dir", str(out)], cwd=ROOT,
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    t0, seen = time.monotonic(), None
    while time.monotonic() - t0 < timeout:
        if p.poll() is not None:
            raise AssertionError(f"the run ended before it was killed: {p.stderr.read()[-2000:]}")
        cks = checkpoint.all_checkpoints(out)
        if cks and seen is None:
            seen = len((out / "force.csv").read_text().splitlines())
        if seen is not None and len((out / "force.csv").read_text().splitlines()) > seen + rows_after:
            p.kill()
            p.wait()
            if (out / "summary.json").exists():
                raise AssertionError("the run had finished when it was killed: give it a "
                                     "longer t_end after its first checkpoint")
            return
        time.sleep(0.05)
    p.kill()
    raise AssertionError("no checkpoint in time")


def test_fluid_only_killed_and_restarted_gives_the_uninterrupted_files(tmp_path):
    # long enough after the first checkpoint for the kill to land while the run still steps
    args = DAM + ["--t-end", "1.0", "--checkpoint-every", "0.1"]
    assert dam_break.main(args + ["--output-dir", str(tmp_path / "whole")]) == 0
    _kill_after_checkpoint("workflows.dam_break", args, tmp_path / "cut")
    assert not (tmp_path / "cut" / "summary.json").exists()
    assert dam_break.main(["--restart", str(tmp_path / "cut")]) == 0
    _series_equal(tmp_path / "whole", tmp_path / "cut", ("probes.csv", "force.csv", "front.csv"))
    s = json.loads((tmp_path / "cut" / "summary.json").read_text())
    w = json.loads((tmp_path / "whole" / "summary.json").read_text())
    assert s["restarted_from"]["t"] > 0 and s["steps"] == w["steps"]
    assert s["front_rms_rel_error"] == w["front_rms_rel_error"]


def test_one_way_killed_and_restarted_gives_the_uninterrupted_files(tmp_path):
    args = SABO + ["--t-end", "0.5", "--checkpoint-every", "0.1"]
    assert sabo_dam.main(args + ["--output-dir", str(tmp_path / "whole")]) == 0
    _kill_after_checkpoint("workflows.sabo_dam", args, tmp_path / "cut")
    import h5py
    with h5py.File(tmp_path / "cut" / "structure.h5", "r") as f:      # whole after the kill -9
        assert len(f["Function"]["displacement"]) >= 2
    assert sabo_dam.main(["--restart", str(tmp_path / "cut")]) == 0
    _series_equal(tmp_path / "whole", tmp_path / "cut",
                  ("probes.csv", "force.csv", "plate_tip.csv", "coupling.csv"))
    for name in ("particles.h5", "loads.h5"):
        with h5py.File(tmp_path / "whole" / name) as a, h5py.File(tmp_path / "cut" / name) as b:
            assert sorted(a) == sorted(b)
    assert (tmp_path / "cut" / "structure.xdmf").read_text().count("<Time ") == \
        (tmp_path / "whole" / "structure.xdmf").read_text().count("<Time ")


def test_restart_reads_a_structure_index_cut_short(tmp_path):
    """A kill while dolfinx rewrote structure.xdmf leaves it empty: the restart reads the copy
    of its last whole frame (structure.xdmf.last) and gives the uninterrupted run's files."""
    args = SABO + ["--t-end", "0.2", "--checkpoint-every", "0.1"]
    assert sabo_dam.main(args + ["--output-dir", str(tmp_path / "whole")]) == 0
    cut = tmp_path / "cut"
    shutil.copytree(tmp_path / "whole", cut)
    checkpoint.all_checkpoints(cut)[-1].unlink()
    (cut / "summary.json").unlink()
    (cut / "structure.xdmf").write_text("")
    assert sabo_dam.main(["--restart", str(cut)]) == 0
    _series_equal(tmp_path / "whole", cut, ("probes.csv", "force.csv", "plate_tip.csv", "coupling.csv"))
    times = [(d / "structure.xdmf").read_text().count("<Time ") for d in (tmp_path / "whole", cut)]
    assert times[0] == times[1] > 2


def test_implicit_restart_from_the_older_checkpoint_is_bit_identical(tmp_path):
    """The implicit gate (IQN-IMVJ: its Jacobian, the secants, the extrapolation carried in the
    checkpoint): restarted from the older of the two checkpoints kept."""
    args = ["--dx", "0.005", "--set", "output.progress=false", "--set", "output.png=false",
            "--set", "output.snapshot_dt=0.01", "--t-end", "0.03", "--checkpoint-every", "0.01"]
    assert elastic_gate.main(args + ["--output-dir", str(tmp_path / "whole")]) == 0
    cut = tmp_path / "cut"
    shutil.copytree(tmp_path / "whole", cut)
    cks = checkpoint.all_checkpoints(cut)
    assert len(cks) == 2                                   # the newest two are kept
    cks[-1].unlink()
    (cut / "summary.json").unlink()
    assert elastic_gate.main(["--restart", str(cut)]) == 0
    _series_equal(tmp_path / "whole", cut, ("probes.csv", "force.csv", "gate_tip.csv", "coupling.csv"))


def test_fluid_restart_keeps_the_sampling_phase(tmp_path):
    """A sample every 4 steps, restarted from the checkpoint at step 75: the samples stay on the
    uninterrupted run's steps (the loop's unit count is in the checkpoint)."""
    args = DAM + ["--t-end", "0.2", "--checkpoint-every", "0.05", "--set", "run.sample_every=4"]
    assert dam_break.main(args + ["--output-dir", str(tmp_path / "whole")]) == 0
    cut = tmp_path / "cut"
    shutil.copytree(tmp_path / "whole", cut)
    cks = checkpoint.all_checkpoints(cut)
    cks[-1].unlink()
    (cut / "summary.json").unlink()
    assert checkpoint.read(checkpoint.latest(cut))["step"] % 4 != 0
    assert dam_break.main(["--restart", str(cut)]) == 0
    _series_equal(tmp_path / "whole", cut, ("probes.csv", "force.csv", "front.csv"))


def test_restart_refuses_other_flags_and_a_folder_without_checkpoints(tmp_path, capsys):
    assert dam_break.main(DAM + ["--max-steps", "2", "--output-dir", str(tmp_path)]) == 0
    assert dam_break.main(["--restart", str(tmp_path)]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert dam_break.main(["--restart", str(tmp_path), "--dx", "0.01"]) == 2
    assert "--dx" in capsys.readouterr().err
    assert sabo_dam.main(["--restart", str(tmp_path / "nothing")]) == 2
    assert "config.toml" in capsys.readouterr().err


@pytest.mark.mpi
@pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun missing")
def test_two_process_restart(tmp_path):
    args = SABO + ["--coupling", "implicit", "--t-end", "0.2", "--checkpoint-every", "0.1",
                   "--transport", "mpi"]
    assert sabo_dam.main(args + ["--output-dir", str(tmp_path / "whole")]) == 0
    cut = tmp_path / "cut"
    shutil.copytree(tmp_path / "whole", cut)
    newest = checkpoint.all_checkpoints(cut)[-1]
    for f in cut.glob(newest.stem + ".*"):           # its .pkl and its .solid<rank>.pkl
        f.unlink()
    (cut / "summary.json").unlink()
    assert sabo_dam.main(["--restart", str(cut)]) == 0
    _series_equal(tmp_path / "whole", cut, ("probes.csv", "force.csv", "plate_tip.csv", "coupling.csv"))
