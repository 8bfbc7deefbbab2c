"""Offline one-way coupling: record loads.h5 in a one-way run, replay on another mesh."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from coupling import (AnalyticFluid, CouplingError, LoadRecorder, LoadReplay, PrescribedSolid,
                      SpringSolid, load_config, make_scheme, replay_loads)


def setup():
    m = 11
    nodes = np.c_[np.full(m, 0.3), np.linspace(0.0, 0.1, m)]
    facets = np.c_[np.arange(m - 1), np.arange(1, m)]
    dx = 0.005
    y = np.arange(dx / 2, 0.1, dx)
    pts = np.concatenate([np.c_[np.full(y.size, 0.3 + (j + 0.5) * dx), y] for j in range(2)])
    load = lambda t, p: np.c_[1e3 * (0.1 - p[:, 1]) * np.sin(30 * t) ** 2, 3.0 * np.cos(20 * t) + 0 * p[:, 1]]
    return nodes, facets, pts, load


def test_record_and_replay_on_another_mesh(tmp_path):
    nodes, facets, pts, load = setup()
    path = tmp_path / "loads.h5"
    rec = LoadRecorder(path, pts, flush_every=4)
    solid = PrescribedSolid(nodes, facets)
    s = make_scheme(load_config({"scheme": "one-way"}), AnalyticFluid(pts, load, dt=1e-3), solid,
                    recorder=rec)
    s.run(windows=15)
    s.finalize()
    with LoadReplay(path) as rp:
        assert len(rp) == 15 and np.array_equal(rp.points, pts)
        assert np.allclose(rp.t, np.arange(1, 16) * 1e-3, rtol=1e-14)
        # another interface mesh: P2 segments, finer, same wall
        k = 7
        yy = np.linspace(0.0, 0.1, 2 * k + 1)
        n2 = np.c_[np.full(yy.size, 0.3), yy]
        f2 = np.c_[np.arange(0, 2 * k, 2), np.arange(2, 2 * k + 1, 2), np.arange(1, 2 * k, 2)]
        other = SpringSolid(n2, f2, mass=0.01, stiffness=1e4)
        out = replay_loads(rp, other)
        assert out["steps"] == 15 and out["t_end"] == pytest.approx(0.015, rel=1e-14)
        rec_tot, app_tot = out["force_total_recorded"], out["force_total_applied"]
        scale = np.abs(rec_tot).max()
        assert np.abs(app_tot - rec_tot).max() <= 1e-12 * scale
        # the recorded totals are the fluid's, and what the concurrent one-way run applied
        for i, F in enumerate(solid.forces):
            assert np.abs(F.sum(0) - rec_tot[i]).max() <= 1e-12 * scale
            assert np.abs(rec_tot[i] - load((i + 1) * 1e-3, pts).sum(0)).max() <= 1e-12 * scale
        assert other.steps == 15 and np.abs(other.q).max() > 0


def test_a_record_after_close_is_an_error(tmp_path):
    rec = LoadRecorder(tmp_path / "loads.h5", np.zeros((3, 2)), flush_every=4)
    for i in range(5):
        rec.record(1e-3 * (i + 1), np.full((3, 2), float(i)))
    rec.close()
    rec.close()                                   # twice is fine
    with pytest.raises(ValueError, match="closed"):
        rec.record(1.0, np.zeros((3, 2)))
    with LoadReplay(tmp_path / "loads.h5") as rp:
        assert len(rp) == 5 and np.all(rp.forces(4) == 4.0)


def test_crash_keeps_what_was_flushed(tmp_path):
    path = tmp_path / "loads.h5"
    code = (
        "import os, numpy as np\n"
        "from coupling import LoadRecorder\n"
        f"r = LoadRecorder({str(path)!r}, np.zeros((5, 2)), flush_every=10)\n"
        "for i in range(25): r.record(1e-3 * (i + 1), np.full((5, 2), float(i)))\n"
        "os._exit(1)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 1, p.stderr
    with LoadReplay(path) as rp:
        assert len(rp) >= 20
        assert np.all(rp.forces(19) == 19.0)


def test_bad_replay_files(tmp_path):
    with pytest.raises(CouplingError, match="not found"):
        LoadReplay(tmp_path / "missing.h5")
    import h5py
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = 1
    with pytest.raises(CouplingError, match="not a recorded loads file"):
        LoadReplay(tmp_path / "other.h5")
