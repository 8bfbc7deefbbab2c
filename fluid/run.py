"""The time loop of every scene (:class:`TimeLoop`), and the fluid-only run on it (:func:`run`).

A loop advances one *unit* at a time, a fluid step (fluid-only scenes) or a coupling window
(coupled ones), until its ``more()`` says stop. After each unit it writes what is due: a
sample of the series every ``sample_every`` units, a particle snapshot every ``snapshot_dt``
seconds of flow, a checkpoint every ``checkpoint_every`` seconds of flow; then the progress
line. It keeps the particles before each unit as the last good state. A fault ends the loop,
never with an exception: the scene's own faults first (``faults``: a diverging fluid, a dead
peer, ...), then a failed write (``io-error``), Ctrl-C (``interrupted``), SIGTERM
(``terminated``) and anything else (``failed``, its traceback printed). :meth:`TimeLoop.close`
then keeps everything computed: the last good particles of a stopped run, the series flushed.

``run(solver, outputs, t_end, ...)`` is the fluid-only run; its summary: ``steps``,
``particles``, ``dt``, ``wall_time_s``, ``ms_per_step`` (JIT warm-up excluded: the first step
is timed apart as ``first_step_s``), per-phase ms per step, warnings.
"""
from __future__ import annotations

import math
import time
import traceback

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


# a fluid-only run's own faults: (exception type, status, its error text)
FLUID_FAULTS = ((FluidDivergence, "diverged", str),)


class TimeLoop:
    """One loop of units (see the module docstring). Keyword arguments:

    ``advance()``: runs one unit and returns its report (handed to ``describe``);
    ``more()``: whether another unit is due; ``describe(loop, report)``: the progress line's
    note, every ``progress_every`` units; ``faults``: ``(type, status, text(e))`` triples
    tried in order before the common ones; ``on_checkpoint(loop_state)``: writes a checkpoint,
    ``loop_state`` being ``{"n": units, "next_snap": s}`` (what ``resume`` gives back on a
    restart: then no first sample or snapshot is written); ``snapshot_tag``: the snapshots'
    title (the last one's is ``"<tag> final"``).
    """

    def __init__(self, solver, outputs, *, advance, more, t_end: float, label: str,
                 progress: bool = True, progress_every: int = 20, describe=None,
                 sample_every: int = 1, snapshot_dt: float = 0.0, checkpoint_every: float = 0.0,
                 on_checkpoint=None, resume: dict | None = None, faults=(), snapshot_tag=""):
        self.solver, self.outputs = solver, outputs
        self.advance, self.more, self.describe = advance, more, describe
        self.t_end, self.label, self.progress = t_end, label, progress
        self.progress_every, self.sample_every = progress_every, sample_every
        self.snapshot_dt, self.snapshot_tag = snapshot_dt or 0.0, snapshot_tag
        self.on_checkpoint, self.faults = on_checkpoint, tuple(faults)
        self.every = checkpoint_every if on_checkpoint is not None else 0.0
        self.status, self.error, self.last_good, self._good = "completed", None, None, None
        self.t0 = time.perf_counter()
        self.steps0 = solver.step_count
        self.n = resume.get("n", 0) if resume is not None else 0
        self.n0 = self.n
        self.first_s = self.t_first = self.t_stop = self.timings0 = None
        self.steps_first = 0
        self.next_ck = ((math.floor(solver.t / self.every + 1e-9) + 1) * self.every
                        if self.every > 0 else math.inf)
        self.next_snap = resume["next_snap"] if resume is not None else math.inf
        if resume is None and outputs is not None:      # a restart has its first sample
            outputs.sample()
            if self.snapshot_dt:
                outputs.snapshot(snapshot_tag)
                self.next_snap = solver.t + self.snapshot_dt

    # -- the loop ----------------------------------------------------------------------------

    def run(self) -> tuple[str, str | None]:
        """Unit after unit while ``more()``; returns (status, error)."""
        bar = Progress(self.t_end, self.label, enabled=self.progress)
        try:
            while self.more():
                self._unit(bar)
        except BaseException as e:       # noqa: B902 - every fault is turned into a status
            self.status, self.error = self._fault(e)
        finally:
            bar.close()
            self.t_stop = time.perf_counter()
        return self.status, self.error

    def _unit(self, bar) -> None:
        """One unit, then its samples, snapshot, checkpoint and progress line when due."""
        s = self.solver
        self._keep_last_good()
        t_unit = time.perf_counter()
        report = self.advance()
        self.n += 1
        if self.t_first is None:                  # the first unit (JIT) is not timed
            self.t_first = time.perf_counter()
            self.first_s = self.t_first - t_unit
            self.timings0 = dict(s.timings)
            self.steps_first = s.step_count - self.steps0
        self._write_due()
        if self.progress and self.n % self.progress_every == 0:
            bar.update(s.t, self.describe(self, report) if self.describe else "")

    def _keep_last_good(self) -> None:
        """The particles before the unit into ``last_good`` (t, x, v, p, kind), copied into
        arrays kept from unit to unit (new ones only when the particle count changed)."""
        s = self.solver
        now = (s.x, s.v, s.p, s.kind)
        kept = self._good
        if kept is None or any(a.shape != b.shape for a, b in zip(kept, now)):
            kept = self._good = tuple(np.empty_like(a) for a in now)
        for a, b in zip(kept, now):
            np.copyto(a, b)
        self.last_good = (s.t, *kept)

    def _write_due(self) -> None:
        """The sample, snapshot and checkpoint due after the ``n``-th unit."""
        s, outputs, every = self.solver, self.outputs, self.every
        if outputs is not None:
            if self.n % self.sample_every == 0:
                outputs.sample()
            if self.snapshot_dt and s.t >= self.next_snap - 1e-9:
                outputs.snapshot(self.snapshot_tag)
                self.next_snap += self.snapshot_dt
        if s.t >= self.next_ck - 1e-9 * every:
            self.on_checkpoint({"n": self.n, "next_snap": self.next_snap})
            while self.next_ck <= s.t + 1e-9 * every:
                self.next_ck += every

    def _fault(self, e: BaseException) -> tuple[str, str]:
        """(status, error) of the fault that ended the loop."""
        for kind, status, text in self.faults:
            if isinstance(e, kind):
                return status, text(e)
        if isinstance(e, OSError):           # the outputs could not be written (a full disk)
            return "io-error", io_error(e)
        if isinstance(e, KeyboardInterrupt):
            return stop_reason(e)
        if not isinstance(e, Exception):     # SystemExit and the like are not the run's faults
            raise e
        traceback.print_exc()                # anything else: say what, keep what was computed
        return "failed", f"{type(e).__name__}: {e}"

    # -- after the loop ----------------------------------------------------------------------

    def close(self) -> tuple[str, str | None]:
        """Everything computed kept: a stopped run's last good particles (a completed one's
        final picture), the series closed; a write that fails turns a completed run's status
        into ``io-error`` (and is a warning). Returns (status, error)."""
        outputs = self.outputs
        try:
            if self.status != "completed" and self.last_good is not None and outputs.writer is not None:
                outputs.writer.write(*self.last_good)
            elif self.snapshot_dt and outputs.png:
                outputs.snapshot(f"{self.snapshot_tag} final".strip())
        except Exception as e:       # the series must still be closed and the summary written
            self._write_failed(e, "the last snapshot")
        try:
            outputs.close()
        except Exception as e:
            self._write_failed(e, "flushing the outputs")
        return self.status, self.error

    def _write_failed(self, e: Exception, what: str) -> None:
        """A write after the loop that failed: a warning; a failed write (OSError) of a
        completed run makes it ``io-error``."""
        text = io_error(e) if isinstance(e, OSError) else f"{type(e).__name__}: {e}"
        if self.status == "completed" and isinstance(e, OSError):
            self.status, self.error = "io-error", text
        self.solver.warnings.append(f"{what}: {text}")

    def timing(self) -> dict:
        """The loop's times: ``first_unit_s``, ``loop_wall_s`` (after the first unit),
        ``timed_steps`` (the fluid steps after the first unit) and ``phases`` (each of the
        solver's phases in ms per timed step)."""
        s = self.solver
        timed = s.step_count - self.steps0 - self.steps_first
        wall = (self.t_stop - self.t_first) if self.t_first is not None else 0.0
        phases = {}
        if self.timings0 is not None and timed > 0:
            phases = {k: 1e3 * (s.timings[k] - self.timings0[k]) / timed for k in PHASES}
        return {"first_unit_s": self.first_s, "loop_wall_s": wall, "timed_steps": timed,
                "phases": phases}

    def plots(self) -> None:
        """The series' pictures (a failed plot is a warning: it must never lose a run)."""
        try:
            self.outputs.plots()
        except Exception as e:
            self.solver.warnings.append(f"plotting failed: {e}")


# -- the fluid-only run ------------------------------------------------------------------------

def run(solver, outputs=None, t_end=1.0, max_steps=None, sample_every=1, snapshot_dt=None,
        progress=True, label="fluid", checkpoint_every=0.0, on_checkpoint=None, resume=None):
    """Steps ``solver`` to ``t_end`` (or ``max_steps`` steps of this call) on a
    :class:`TimeLoop`; returns the run's summary. ``checkpoint_every`` (s of flow, 0: none):
    ``on_checkpoint(solver, loop_state)`` is called then; ``resume``: a restart's loop state
    (the solver restored, the outputs appending)."""
    steps0 = solver.step_count

    def more():
        return solver.t < t_end - 1e-12 and (max_steps is None
                                             or solver.step_count - steps0 < max_steps)

    def describe(loop, _report):
        rate = (loop.n - loop.n0) / max(time.perf_counter() - loop.t0, 1e-9)
        return f"{rate:.0f} steps/s, ppe {solver.last_ppe_iterations} it"

    loop = TimeLoop(solver, outputs, advance=solver.step, more=more, t_end=t_end, label=label,
                    progress=progress, progress_every=20, describe=describe,
                    sample_every=sample_every, snapshot_dt=snapshot_dt,
                    checkpoint_every=checkpoint_every, faults=FLUID_FAULTS,
                    on_checkpoint=((lambda state: on_checkpoint(solver, state))
                                   if on_checkpoint is not None else None),
                    resume=resume)
    status, error = loop.run()
    times = _fluid_times(loop)
    if outputs is not None:
        status, error = loop.close()
        loop.plots()
    return run_summary(solver, status, error, times)


def _fluid_times(loop: TimeLoop) -> dict:
    """The timing keys of a fluid-only run's summary."""
    t = loop.timing()
    n, wall = t["timed_steps"], t["loop_wall_s"]
    return dict(wall_time_s=loop.t_stop - loop.t0, first_step_s=t["first_unit_s"],
                ms_per_step=(1e3 * wall / n) if n else None, phases_ms_per_step=t["phases"],
                particle_steps_per_s=(loop.solver.n_particles * n / wall) if wall else None)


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
