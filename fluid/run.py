"""The fluid time loop: progress bar, sampling, snapshots, faults.

``run(solver, outputs, t_end, ...)`` steps until ``t_end`` (or ``max_steps``), sampling every
``sample_every`` steps and snapshotting every ``snapshot_dt`` seconds of flow. On divergence it
flushes every time series, writes the last good state as a snapshot and re-raises with the
message; on Ctrl-C it flushes and returns with ``status = "interrupted"``. It returns the run's
summary: ``steps``, ``particles``, ``dt``, ``wall_time_s``, ``ms_per_step`` (JIT warm-up
excluded: the first step is timed apart as ``first_step_s``), per-phase ms per step, warnings.
"""
from __future__ import annotations

import time

import numpy as np

from fluid.progress import Progress
from fluid.solver import PHASES, FluidDivergence


class Terminated(KeyboardInterrupt):
    """SIGTERM (a batch scheduler, ``timeout``, ``kill``), raised in the main thread by the
    handler :func:`terminate_on_sigterm` installs: a run stops as on Ctrl-C, with status
    ``terminated``."""


def terminate_on_sigterm() -> None:
    """From now on SIGTERM raises :class:`Terminated` in the main thread (where the time
    loops catch it, flush and write the summary)."""
    import signal
    import threading

    def handler(signum, frame):
        raise Terminated(f"terminated by signal {signum} (SIGTERM)")
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, handler)


def stop_reason(e: KeyboardInterrupt) -> tuple[str, str]:
    """(status, error) of a run stopped by Ctrl-C or SIGTERM."""
    if isinstance(e, Terminated):
        return "terminated", "terminated by SIGTERM"
    return "interrupted", "interrupted by the user (Ctrl-C)"


def io_error(e: OSError) -> str:
    """One line for an output write that failed mid-run."""
    where = f" ({e.filename})" if getattr(e, "filename", None) else ""
    return f"writing the outputs failed: {e.strerror or e}{where}; the run stopped there"


class _Timer:
    """A loop's wall time, with its first step (the JIT warm-up) timed apart."""

    def __init__(self, solver):
        self.t0 = time.perf_counter()
        self.steps0 = solver.step_count
        self.first_step = None
        self.timings0 = None
        self.t_loop = None

    def stepped(self, solver, t_step0: float) -> None:
        """Called after each step begun at ``t_step0`` (perf_counter)."""
        if self.first_step is None:
            self.first_step = time.perf_counter() - t_step0
            self.timings0 = dict(solver.timings)
            self.t_loop = time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def summary(self, solver, wall: float) -> dict:
        """The timing keys of the summary: steps after the first one only."""
        timed_steps = max(solver.step_count - self.steps0 - 1, 0)
        loop_wall = (time.perf_counter() - self.t_loop) if self.t_loop else 0.0
        phases = {}
        if self.timings0 is not None and timed_steps:
            phases = {k: 1e3 * (solver.timings[k] - self.timings0[k]) / timed_steps for k in PHASES}
        return dict(wall_time_s=wall, first_step_s=self.first_step,
                    ms_per_step=(1e3 * loop_wall / timed_steps) if timed_steps else None,
                    phases_ms_per_step=phases,
                    particle_steps_per_s=((solver.n_particles * timed_steps / loop_wall)
                                          if loop_wall else None))


class _Schedule:
    """When a loop samples the series, writes a snapshot and a checkpoint."""

    def __init__(self, solver, outputs, sample_every, snapshot_dt, checkpoint_every,
                 on_checkpoint, resume):
        self.solver, self.outputs = solver, outputs
        self.sample_every, self.snapshot_dt = sample_every, snapshot_dt
        self.on_checkpoint = on_checkpoint
        self.every = checkpoint_every if on_checkpoint is not None else 0.0
        self.next_ck = ((np.floor(solver.t / self.every + 1e-9) + 1) * self.every
                        if self.every > 0 else np.inf)
        self.next_snap = solver.t if resume is None else resume["next_snap"]
        if resume is None and outputs is not None:      # a restart has its first sample
            outputs.sample()
            if snapshot_dt:
                outputs.snapshot()
                self.next_snap = solver.t + snapshot_dt

    def after_step(self, k: int) -> None:
        """The outputs and the checkpoint due after the loop's ``k``-th step."""
        solver, outputs, every = self.solver, self.outputs, self.every
        if outputs is not None:
            if k % self.sample_every == 0:
                outputs.sample()
            if self.snapshot_dt and solver.t >= self.next_snap - 1e-9:
                outputs.snapshot()
                self.next_snap += self.snapshot_dt
        if solver.t >= self.next_ck - 1e-9 * every:
            self.on_checkpoint(solver, {"next_snap": self.next_snap})
            while self.next_ck <= solver.t + 1e-9 * every:
                self.next_ck += every


def run(solver, outputs=None, t_end=1.0, max_steps=None, sample_every=1, snapshot_dt=None,
        progress=True, on_step=None, label="fluid", checkpoint_every=0.0, on_checkpoint=None,
        resume=None):
    """``checkpoint_every`` (s of flow, 0: none): ``on_checkpoint(solver, {"next_snap": ...})``
    is called then; ``resume``: a restart's {"next_snap": ...} (the solver restored, the
    outputs appending): no first sample or snapshot, the snapshots' schedule kept."""
    timer = _Timer(solver)
    bar = Progress(t_end, label, enabled=progress)
    status, error = "completed", None
    last_good = None
    schedule = _Schedule(solver, outputs, sample_every, snapshot_dt, checkpoint_every,
                         on_checkpoint, resume)
    try:
        while solver.t < t_end - 1e-12 and (max_steps is None
                                             or solver.step_count - timer.steps0 < max_steps):
            last_good = (solver.t, solver.x.copy(), solver.v.copy(), solver.p.copy(), solver.kind.copy())
            ts = time.perf_counter()
            solver.step()
            timer.stepped(solver, ts)
            k = solver.step_count - timer.steps0
            schedule.after_step(k)
            if on_step is not None:
                on_step(solver)
            if progress and (k % 20 == 0):
                rate = k / max(timer.elapsed(), 1e-9)
                bar.update(solver.t, f"{rate:.0f} steps/s, ppe {solver.last_ppe_iterations} it")
    except FluidDivergence as e:
        status, error = "diverged", str(e)
    except KeyboardInterrupt as e:
        status, error = stop_reason(e)
    except OSError as e:                 # the outputs could not be written (a full disk, ...)
        status, error = "io-error", io_error(e)
    finally:
        bar.close()
    wall = timer.elapsed()
    times = timer.summary(solver, wall)
    if outputs is not None:
        status, error = close_outputs(solver, outputs, status, error, last_good, snapshot_dt)
    return run_summary(solver, status, error, times)


def run_summary(solver, status, error, times: dict) -> dict:
    """The summary of a fluid run (``times`` from the loop's timer)."""
    return dict(
        status=status,
        error=error,
        steps=solver.step_count,
        t_end=solver.t,
        particles=solver.n_particles,
        fluid_particles=solver.n_fluid,
        removed_particles=solver.removed,
        wall_guard_events=solver.wall_guard_count,
        escaped_particles=solver.escaped_particles,
        fluid_method=solver.cfg.method,
        wall_face_corrections=solver.wall_face_count,
        dt=solver.dt,
        wall_time_s=times["wall_time_s"],
        first_step_s=times["first_step_s"],
        ms_per_step=times["ms_per_step"],
        phases_ms_per_step=times["phases_ms_per_step"],
        ppe_iterations_mean=(solver.ppe_iterations / solver.step_count) if solver.step_count else 0,
        neighbour_searches=solver.neighbour_builds["searches"],
        neighbour_reuses=solver.neighbour_builds["reuses"],
        particle_steps_per_s=times["particle_steps_per_s"],
        warnings=list(solver.warnings),
    )


def close_outputs(solver, outputs, status, error, last_good, snapshot_dt):
    """Everything computed kept: a stopped run's last good particles (a completed one's final
    picture), the series closed, the plots; a write that fails turns a completed run's status
    into ``io-error``. Returns (status, error)."""
    try:
        if status != "completed" and last_good is not None and outputs.writer is not None:
            t, x, v, p, kind = last_good
            outputs.writer.write(t, x, v, p, kind)
        elif snapshot_dt and outputs.png:
            outputs.snapshot("final")
    except OSError as e:
        if status == "completed":
            status, error = "io-error", io_error(e)
        solver.warnings.append(f"the last snapshot: {io_error(e)}")
    try:
        outputs.close()
    except OSError as e:
        if status == "completed":
            status, error = "io-error", io_error(e)
    try:
        outputs.plots()
    except Exception as e:  # a plot must never lose a run
        solver.warnings.append(f"plotting failed: {e}")
    return status, error
