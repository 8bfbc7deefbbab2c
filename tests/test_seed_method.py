"""The seed's method as printed (``--fluid-method seed``) runs on every fluid workflow, and the
noise measure of the seed questions (fluid.signals.noise_rms) measures what it says.

The smokes are one step at coarse dx (a few seconds each with a warm JIT cache); the noise
tests use synthetic series whose answer is known, built so that a trailing (not centred)
running mean or a noise counted from t = 0 (not from the first wetting) would fail them.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fluid import signals
from workflows import dam_break, hydrostatic, sabo_dam

QUIET_FLUID = ["--no-progress", "--set", "output.snapshots=false", "--set", "output.png=false"]
# the tiny sabo scene of tests/test_workflow_sabo_dam.py
SABO_TINY = ["--dx", "0.02", "--set", "scene.flume_length=0.4", "--set", "scene.wall_height=0.3",
             "--set", "scene.reservoir_width=0.3", "--set", "scene.reservoir_depth=0.2",
             "--set", "scene.plate_x=0.1", "--set", "scene.plate_height=0.15",
             "--set", "output.progress=false", "--set", "output.png=false",
             "--set", "output.snapshot_dt=0"]


def _summary(d: Path) -> dict:
    return json.loads((d / "summary.json").read_text())


def _config(d: Path) -> str:
    return (d / "config.toml").read_text()


@pytest.mark.parametrize("method", ["seed", "default"])
def test_hydrostatic_one_step(tmp_path, method):
    rc = hydrostatic.main(["--dx", "0.05", "--max-steps", "1", "--fluid-method", method,
                           "--output-dir", str(tmp_path), *QUIET_FLUID])
    assert rc == 0
    s = _summary(tmp_path)
    assert s["status"] == "completed" and s["steps"] == 1
    assert s["fluid_method"] == method
    if method == "seed":     # the method's settings reach the resolved configuration
        cfg = _config(tmp_path)
        assert 'pressure_scheme = "incremental"' in cfg and 'divergence = "printed"' in cfg
        assert 'shifting = "none"' in cfg


def test_dam_break_one_step_seed(tmp_path):
    rc = dam_break.main(["--preset", "lobovsky", "--dx", "0.05", "--max-steps", "1",
                         "--fluid-method", "seed", "--output-dir", str(tmp_path), *QUIET_FLUID])
    assert rc == 0
    s = _summary(tmp_path)
    assert s["status"] == "completed" and s["steps"] == 1 and s["fluid_method"] == "seed"
    header = (tmp_path / "probes.csv").read_text().splitlines()[1].split(",")
    assert header[:5] == ["t", "P1", "P2", "P3", "P4"]     # the columns seed_questions reads


def test_sabo_dam_one_step_seed(tmp_path):
    rc = sabo_dam.main(SABO_TINY + ["--max-steps", "1", "--fluid-method", "seed",
                                    "--output-dir", str(tmp_path)])
    assert rc == 0
    s = _summary(tmp_path)
    assert s["status"] == "completed" and s["steps"] == 1 and s["fluid_method"] == "seed"
    assert 'laplacian = "seed"' in _config(tmp_path)
    for k in ("gauge_noise_rms", "force_noise_rms", "peak_force_avg", "one_way_verdict"):
        assert k in s, k


# -- the noise measure -------------------------------------------------------------------------

def _spiky(a=50.0, slope=2.0e4, t_wet=0.5, t_end=1.5, dt=1e-4):
    """Dry (0 Pa, not wet) up to t_wet, then a steep ramp from 0 plus a +/-a alternating spike
    train: the noise is a. A trailing 10 ms mean lags the ramp by slope x 5 ms = 100 (>> a); a
    noise counted over the whole record dilutes a by the dry third."""
    t = np.arange(0.0, t_end + 0.5 * dt, dt)
    y = np.zeros_like(t)
    wet = t >= t_wet - 1e-12
    k = np.arange(wet.sum())
    y[wet] = slope * (t[wet] - t_wet) + a * np.where(k % 2 == 0, 1.0, -1.0)
    return t, y


def test_noise_of_an_alternating_spike_train_is_its_amplitude():
    a = 50.0
    t, y = _spiky(a=a)
    assert signals.first_wet(t, y) == pytest.approx(0.5, abs=1e-9)
    n = signals.noise_rms(t, y)
    assert n == pytest.approx(a, rel=0.03)
    # what a broken rule would give, to show the test can tell: a trailing mean's lag ...
    m = signals.running_mean(t, y, centred=False)
    sel = t >= 0.5
    assert np.sqrt(np.mean((y[sel] - m[sel]) ** 2)) > 1.5 * a
    # ... and the rms from t = 0, dry samples included
    mc = signals.running_mean(t, y, centred=True)
    assert np.sqrt(np.mean((y - mc) ** 2)) < 0.9 * a


def test_noise_ignores_dry_samples_before_and_during():
    a = 50.0
    t, y = _spiky(a=a)
    y = y.copy()
    y[t < 0.5] = np.nan                      # dry as NaN (probes.csv's empty cells) ...
    y[(t > 1.0) & (t < 1.002)] = np.nan      # ... and a short dry spell mid-record
    assert signals.noise_rms(t, y) == pytest.approx(a, rel=0.03)
    assert signals.noise_rms(t, np.full_like(t, np.nan)) is None    # never wet
    assert signals.noise_rms(t, np.zeros_like(t)) is None           # never above 0


def test_noise_of_a_smooth_signal_is_near_zero_with_a_varying_dt():
    rng = np.random.default_rng(1)
    dt = rng.uniform(2.5e-4, 1e-3, 3000)               # an adaptive step
    t = np.concatenate([[0.0], np.cumsum(dt)])
    A = 1000.0
    y = 2.0e4 * t + A * np.sin(2 * math.pi * t / 0.5) + A   # > 0 from t = 0: wet throughout
    n = signals.noise_rms(t, y)
    assert n is not None and n < 0.01 * A
    # the same signal plus the spike train: the noise is the train's amplitude
    y2 = y + 30.0 * np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)
    assert signals.noise_rms(t, y2) == pytest.approx(30.0, rel=0.1)


def test_seed_questions_measure_reads_any_sabo_run_folder(tmp_path, capsys):
    """``scripts/seed_questions.py --measure DIR``: question 2's measures of a run folder; on a
    synthetic run whose gauge and force are constant after a ramp, the plateaus are the
    constants and the noise is ~0."""
    import sys
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
    import seed_questions
    d = tmp_path / "run"
    d.mkdir()
    t = np.arange(0, 2.3 + 1e-9, 1e-3)
    gauge = np.where(t < 0.2, np.nan, np.minimum(1.0, (t - 0.2) / 0.1) * 3000.0)
    fx = np.minimum(1.0, t / 0.3) * 600.0
    (d / "summary.json").write_text(json.dumps({"status": "completed", "t_end": float(t[-1])}))
    with open(d / "probes.csv", "w") as f:
        f.write("# gauges\nt,gauge_5cm\n")
        f.writelines(f"{a!r},{'' if math.isnan(b) else repr(b)}\n" for a, b in zip(t, gauge))
    with open(d / "force.csv", "w") as f:
        f.write("# meters\nt,plate_Fx,plate_Fy\n")
        f.writelines(f"{a!r},{b!r},0.0\n" for a, b in zip(t, fx))
    assert seed_questions.main(["--measure", str(d)]) == 0
    head, row = capsys.readouterr().out.strip().splitlines()
    r = dict(zip(head.split(","), row.split(",")))
    assert float(r["gauge_plateau"]) == pytest.approx(3000.0, rel=1e-6)
    assert float(r["force_plateau"]) == pytest.approx(600.0, rel=1e-6)
    assert float(r["gauge_peak_avg"]) == pytest.approx(3000.0, rel=1e-6)
    assert float(r["force_noise"]) < 1.0
