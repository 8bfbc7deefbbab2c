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

from fluid.solver import PHASES, FluidDivergence


def run(solver, outputs=None, t_end=1.0, max_steps=None, sample_every=1, snapshot_dt=None,
        progress=True, on_step=None, label="fluid"):
    from tqdm import tqdm
    t_wall0 = time.perf_counter()
    n_target = max_steps if max_steps is not None else int(np.ceil((t_end - solver.t) / solver.dt - 1e-9))
    bar = tqdm(total=round(t_end, 6), unit="s(sim)", disable=not progress, leave=False,
               desc=label, bar_format="{desc} {percentage:3.0f}%|{bar}| t={n:.3f}/{total:.3f} s "
                                      "[{elapsed}<{remaining}, {postfix}]")
    status = "completed"
    error = None
    first_step = None
    steps0 = solver.step_count
    timings0 = None
    t_loop = None
    next_snap = solver.t
    last_good = None
    if outputs is not None:
        outputs.sample()
        if snapshot_dt:
            outputs.snapshot()
            next_snap = solver.t + snapshot_dt
    try:
        while solver.t < t_end - 1e-12 and (max_steps is None or solver.step_count - steps0 < max_steps):
            last_good = (solver.t, solver.x.copy(), solver.v.copy(), solver.p.copy(), solver.kind.copy())
            ts = time.perf_counter()
            solver.step()
            if first_step is None:
                first_step = time.perf_counter() - ts
                timings0 = dict(solver.timings)
                t_loop = time.perf_counter()
            k = solver.step_count - steps0
            if outputs is not None:
                if k % sample_every == 0:
                    outputs.sample()
                if snapshot_dt and solver.t >= next_snap - 1e-9:
                    outputs.snapshot()
                    next_snap += snapshot_dt
            if on_step is not None:
                on_step(solver)
            if progress and (k % 20 == 0):
                el = time.perf_counter() - t_wall0
                bar.n = round(min(solver.t, t_end), 6)
                bar.set_postfix_str(f"{k / max(el, 1e-9):.0f} steps/s, ppe {solver.last_ppe_iterations} it")
    except FluidDivergence as e:
        status, error = "diverged", str(e)
    except KeyboardInterrupt:
        status, error = "interrupted", "interrupted by the user (Ctrl-C)"
    finally:
        bar.close()
    wall = time.perf_counter() - t_wall0
    steps = solver.step_count - steps0
    timed_steps = max(steps - 1, 0)
    loop_wall = (time.perf_counter() - t_loop) if t_loop else 0.0
    phases = {}
    if timings0 is not None and timed_steps:
        phases = {k: 1e3 * (solver.timings[k] - timings0[k]) / timed_steps for k in PHASES}
    if outputs is not None:
        if status != "completed" and last_good is not None and outputs.writer is not None:
            t, x, v, p, kind = last_good
            outputs.writer.write(t, x, v, p, kind)
        elif snapshot_dt and outputs.png:
            outputs.snapshot("final")
        outputs.close()
        try:
            outputs.plots()
        except Exception as e:  # a plot must never lose a run
            solver.warnings.append(f"plotting failed: {e}")
    summary = dict(
        status=status,
        error=error,
        steps=steps,
        t_end=solver.t,
        particles=solver.n_particles,
        fluid_particles=solver.n_fluid,
        removed_particles=solver.removed,
        wall_guard_events=solver.wall_guard_count,
        dt=solver.dt,
        wall_time_s=wall,
        first_step_s=first_step,
        ms_per_step=(1e3 * loop_wall / timed_steps) if timed_steps else None,
        phases_ms_per_step=phases,
        ppe_iterations_mean=(solver.ppe_iterations / steps) if steps else 0,
        neighbour_searches=solver.neighbour_builds["searches"],
        neighbour_reuses=solver.neighbour_builds["reuses"],
        particle_steps_per_s=(solver.n_particles * timed_steps / loop_wall) if loop_wall else None,
        warnings=list(solver.warnings),
    )
    return summary
