"""fluid.run.TimeLoop, the one time loop of every scene, on a fake solver and fake outputs:
its schedule (samples, snapshots, checkpoints, a restart's phase) and its faults."""
from __future__ import annotations

import numpy as np
import pytest

from fluid.run import TimeLoop, Terminated
from fluid.solver import PHASES


class FakeSolver:
    """A solver of two particles that moves by dt a step; ``fail_at``: the step that raises."""

    def __init__(self, dt=0.01, fail_at=None, error=None):
        self.t, self.dt, self.step_count = 0.0, dt, 0
        self.x, self.v, self.p = np.zeros((2, 2)), np.zeros((2, 2)), np.zeros(2)
        self.kind = np.zeros(2, np.int8)
        self.timings = {k: 0.0 for k in PHASES}
        self.warnings, self.n_particles = [], 2
        self.fail_at, self.error = fail_at, error

    def step(self):
        if self.fail_at is not None and self.step_count + 1 == self.fail_at:
            raise self.error
        self.step_count += 1
        self.t = round(self.step_count * self.dt, 12)
        self.x += 1.0
        return self.step_count


class FakeWriter:
    def __init__(self):
        self.frames = []

    def write(self, t, x, v, p, kind):
        self.frames.append((t, x[0, 0]))


class FakeOutputs:
    def __init__(self):
        self.samples, self.snaps, self.closed, self.png = [], [], False, True
        self.writer = FakeWriter()

    def sample(self):
        self.samples.append(self.solver.step_count)

    def snapshot(self, tag=""):
        self.snaps.append((self.solver.step_count, tag))

    def close(self):
        self.closed = True

    def plots(self):
        raise RuntimeError("no display")


def _loop(solver, outputs, steps=10, **kw):
    outputs.solver = solver
    return TimeLoop(solver, outputs, advance=solver.step,
                    more=lambda: solver.step_count < steps, t_end=steps * solver.dt,
                    label="test", progress=False, **kw)


def test_samples_snapshots_and_checkpoints_fall_due_on_their_schedule():
    s, o, cks = FakeSolver(), FakeOutputs(), []
    loop = _loop(s, o, sample_every=3, snapshot_dt=0.04, checkpoint_every=0.05,
                 on_checkpoint=cks.append, snapshot_tag="scene")
    assert loop.run() == ("completed", None)
    assert o.samples == [0, 3, 6, 9]                    # t = 0, then every third step
    assert [k for k, _ in o.snaps] == [0, 4, 8]
    assert [c["n"] for c in cks] == [5, 10]
    assert cks[0]["next_snap"] == pytest.approx(0.08)
    assert loop.close() == ("completed", None) and o.closed
    assert o.snaps[-1] == (10, "scene final")


def test_a_restart_keeps_the_sampling_phase_and_writes_no_first_sample():
    s, o = FakeSolver(), FakeOutputs()
    s.step_count, s.t = 5, 0.05                          # restored at step 5
    loop = _loop(s, o, sample_every=3, resume={"n": 5, "next_snap": np.inf})
    loop.run()
    assert o.samples == [6, 9]                           # the uninterrupted run's steps


def test_a_scenes_fault_is_named_before_the_common_ones():
    class Diverged(RuntimeError):
        pass
    s, o = FakeSolver(fail_at=4, error=Diverged("too fast")), FakeOutputs()
    loop = _loop(s, o, faults=((Diverged, "diverged", lambda e: f"fluid: {e}"),))
    assert loop.run() == ("diverged", "fluid: too fast")
    loop.close()
    assert o.writer.frames == [(0.03, 3.0)]              # the last good state: before step 4
    assert o.closed


@pytest.mark.parametrize("error,status", [
    (OSError(28, "No space left on device", "probes.csv"), "io-error"),
    (KeyboardInterrupt(), "interrupted"),
    (Terminated("signal 15"), "terminated"),
    (ZeroDivisionError("x"), "failed"),
])
def test_every_other_fault_ends_the_loop_with_its_status(error, status, capsys):
    s, o = FakeSolver(fail_at=2, error=error), FakeOutputs()
    loop = _loop(s, o)
    assert loop.run()[0] == status
    assert s.step_count == 1


def test_a_failed_plot_is_a_warning():
    s, o = FakeSolver(), FakeOutputs()
    loop = _loop(s, o, steps=2)
    loop.run()
    loop.close()
    loop.plots()
    assert s.warnings == ["plotting failed: no display"]


def test_the_first_unit_is_timed_apart():
    s, o = FakeSolver(), FakeOutputs()
    loop = _loop(s, o, steps=4)
    loop.run()
    t = loop.timing()
    assert t["timed_steps"] == 3 and t["first_unit_s"] is not None
    assert set(t["phases"]) == set(PHASES)


def test_a_last_snapshot_that_fails_is_a_warning_and_the_series_are_closed():
    class Broken(FakeWriter):
        def write(self, *a):
            raise ValueError("Unable to create group (name already exists)")
    s, o = FakeSolver(fail_at=3, error=KeyboardInterrupt()), FakeOutputs()
    o.writer = Broken()
    loop = _loop(s, o)
    loop.run()
    assert loop.close() == ("interrupted", "interrupted by the user (Ctrl-C)")
    assert o.closed and s.warnings == ["the last snapshot: ValueError: Unable to create group "
                                       "(name already exists)"]
