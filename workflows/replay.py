"""Offline replay: the structure alone, driven by a one-way run's recorded interface loads
(``--replay loads.h5``)."""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from workflows.scene import InputError, SceneSetup, Workflow
from workflows.interface import FreeEnd, TIP_COLUMNS, TIP_COMMENT, watch_points
from workflows.output import RunOutput
from workflows.solid_side import WritingSolid
from workflows.verdict import verdict


def run_replay(wf: Workflow, sections: dict, setup: SceneSetup, out: RunOutput, mesh_file: Path,
               loads: Path) -> dict:
    """Re-run only the structure from a one-way run's ``loads.h5`` on ``mesh_file``."""
    from coupling.loads import LoadReplay
    from coupling.mapping import NearestSurfaceMap
    wall0 = time.perf_counter()
    scene, ocfg = sections["scene"], sections["output"]
    rp = LoadReplay(loads)
    try:
        n = len(rp)
        if n == 0:
            raise InputError(f"{loads}: no load records")
        dt_rec = float(rp.t[0]) if n == 1 else float(np.median(np.diff(rp.t)))
        if scene.max_steps:
            n = min(n, scene.max_steps)
        from structure.solver import ElasticSolver
        solver = ElasticSolver(sections["structure"], mesh_file, dt=dt_rec)
        solid = WritingSolid(solver, out.path("structure.xdmf"), ocfg.xdmf_dt)
        itf = solid.interface()
        mapping = NearestSurfaceMap(itf["nodes"], itf["facets"], rp.points)
        free_end = FreeEnd(mapping.nodes, itf["facets"], setup.tip, setup.thickness)
        tip_ts = out.timeseries(setup.tip_file, TIP_COLUMNS, "replay: " + TIP_COMMENT)
        tip_ts.append([0.0, *free_end.displacements(np.zeros_like(mapping.nodes))])
        watch, watch_ts = watch_points(sections["coupling"], itf, sections["fluid"].dx, out)
        if watch is not None:
            watch_ts.append([0.0, *watch.values(np.zeros_like(mapping.nodes))])
        e0 = solid.energies()
        rec, app, peak, t_prev, t_steps = _replay_loads(rp, n, mapping, solid, free_end, tip_ts,
                                                        watch, watch_ts, ocfg.sample_every)
        e1 = solid.energies()
        solid.finalize()
    finally:
        rp.close()
    out.flush()
    rec, app = np.array(rec), np.array(app)
    scale = max(float(np.abs(rec).max()), 1e-300)
    cons = float(np.abs(app - rec).max()) / scale
    mech = lambda e: e["kinetic"] + e["strain"] + e.get("dissipated", 0.0) - e.get("work_gravity", 0.0)  # noqa: E731
    dE, W = mech(e1) - mech(e0), e1["work"] - e0["work"]
    Fm = np.sqrt((rec ** 2).sum(axis=1))
    if ocfg.png:
        try:
            from fluid.output import plot_series
            plot_series(out.path(Path(setup.tip_file).with_suffix(".png").name), tip_ts, ["ux", "uy"],
                        "displacement [m]", f"{wf.name} replay: free-end displacement")
        except Exception:
            pass
    summary = {
        "scene": wf.name, "mode": "replay", "status": "completed", "error": None,
        "loads": str(loads), "mesh": str(mesh_file), "records": len(rp.t), "steps": n,
        "t_end": t_prev, "dt": dt_rec, "particles": int(rp.points.shape[0]),
        "wall_time_s": time.perf_counter() - wall0,
        "ms_per_step": 1e3 * t_steps / n, "phases_ms_per_step": {"structure": 1e3 * t_steps / n},
        "structure_dofs": solver.ndofs, "interface_nodes": int(mapping.n_nodes),
        "force_total_recorded_last": rec[-1], "force_total_applied_last": app[-1],
        "force_conservation_rel": cons,
        "mapping_max_distance": float(mapping.distance.max()),
        "peak_force": float(Fm.max()), "peak_gauge_pressure": None,
        "peak_displacement": peak, "coupling_iterations_mean": 1.0,
        "watch_points": watch.summary() if watch is not None else {},
        "interface_energy_balance": {
            "work_fluid_on_structure": W, "structure_energy_change": dE,
            "relative_mismatch": abs(dE - W) / max(abs(W), abs(dE), 1e-300),
            "text": "replayed loads: work of the mapped forces against the structure's energy"},
        "one_way_verdict": verdict(peak, 0.0, float(setup.info.get("dx", math.nan)),
                                   setup.speed_scale, sections["fluid"].rho0,
                                   sections["structure"].rho, setup.wetted_length,
                                   setup.thickness, sections["coupling"].remap_fraction),
        "warnings": [],
    }
    out.write_summary(summary)
    return summary


def _replay_loads(rp, n, mapping, solid, free_end, tip_ts, watch, watch_ts, sample_every):
    """The first ``n`` records of ``rp`` mapped conservatively onto the structure, one structure
    step each; the free end and the watch points sampled. Returns the recorded and applied
    total forces, the peak |u|, the last record's t and the structure's wall time."""
    rec, app = [], []
    peak, t_prev = 0.0, 0.0
    t_steps = 0.0
    for i in range(n):
        t = float(rp.t[i])
        F = rp.forces(i)
        Fn = mapping.conservative(F)
        t1 = time.perf_counter()
        solid.write_force(Fn)
        solid.advance(t - t_prev)  # rounding-level dt changes keep the factorisation
        u, _ = solid.read_displacement()
        t_steps += time.perf_counter() - t1
        solid.energies()
        rec.append(F.sum(axis=0))
        app.append(Fn.sum(axis=0))
        peak = max(peak, float(np.sqrt((u * u).sum(axis=1)).max()))
        w = watch.values(u) if watch is not None else None
        if (i + 1) % sample_every == 0:
            tip_ts.append([t, *free_end.displacements(u)])
            if watch is not None:
                watch_ts.append([t, *w])
        t_prev = t
    return rec, app, peak, t_prev, t_steps
