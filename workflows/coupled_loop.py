"""The coupled time loop in the fluid process (:func:`run_fluid_side`): the coupling scheme window
by window, the series, snapshots and checkpoints it writes, its faults, and its summary."""
from __future__ import annotations

import json
import math
import time
import warnings
from pathlib import Path

import numpy as np

from fluid import signals
from workflows.scene import InputError, SceneSetup, Workflow
from workflows.interface import FreeEnd, TIP_COLUMNS, TIP_COMMENT, tip_index, watch_points
from workflows.output import RunOutput
from workflows.solid_side import STRUCTURE_STATS, TimedSolid, WritingSolid
from workflows.verdict import energy_balance, verdict


AVG_WINDOW_S = signals.AVG_WINDOW_S
_peak_running_mean = signals.peak_running_mean
SERIES = ("probes.csv", "force.csv", "coupling.csv", "watchpoints.csv")


def _cut_outputs(out: RunOutput, setup: SceneSetup, ck: dict) -> dict:
    """A restart: every series of the folder cut back to the checkpoint's time; what the
    outputs resume from."""
    from workflows import checkpoint
    t = ck["t"]
    for name in SERIES + (setup.tip_file,):
        checkpoint.cut_csv(out.path(name), t)
    checkpoint.cut_structure_xdmf(out.path("structure.xdmf"), t)
    if ck["loop"].get("loads_records") is not None:
        checkpoint.cut_loads(out.path("loads.h5"), ck["loop"]["loads_records"])
    return {"frames": checkpoint.cut_particles(out.dir, t), "n_png": ck["loop"]["n_png"]}


def _unconverged_note(scheme) -> str:
    """For a divergence: the implicit windows accepted unconverged before it, the likely cause."""
    bad = getattr(scheme, "unconverged", [])
    if not bad:
        return ""
    return (f"; {len(bad)} coupling window(s) before it ended unconverged (the first: window "
            f"{bad[0]}): the coupling did not hold the interface (coupling.on_no_convergence = "
            f"\"stop\" stops at the first)")


def _write_checkpoint(out, solver, fp, scheme, solid, loop: dict) -> None:
    """The run's state into its folder (workflows.checkpoint), its series flushed first so
    that the files hold every row up to this time."""
    from workflows import checkpoint
    out.flush()
    prefix = checkpoint.path_for(out.dir, solver.step_count)
    state = {"t": solver.t, "step": solver.step_count, "fluid": fp.checkpoint(),
             "scheme": scheme.checkpoint(), "loop": loop, "solid": None}
    if isinstance(solid, WritingSolid):
        state["solid"] = solid.checkpoint()
    elif solid is not None:
        solid.write_checkpoint(str(prefix))          # the Solid process writes its own part
    checkpoint.write(out.dir, solver.step_count, state)


def run_fluid_side(wf: Workflow, sections: dict, setup: SceneSetup, out: RunOutput, solid,
                   solver=None, link=None, restart: Path | None = None) -> dict:
    """The coupled loop in the fluid process; ``solid`` is a participant (in-process or
    :class:`coupling.transport.RemoteSolid`) or None for ``scheme = "none"``; ``restart``: the
    checkpoint to continue from (its folder is ``out``).

    Raises :class:`InputError` for a mesh that does not meet the fluid's boundary particles
    (before any step). Faults during the run end it with ``status`` != "completed"."""
    return CoupledRun(wf, sections, setup, out, solid, solver, restart).run()


class CoupledRun:
    """One coupled run on the fluid side, as its phases: :meth:`open_interface` (the mapping
    between the particles and the structure's wetted face, checked), :meth:`open_outputs`,
    :meth:`start` (from t = 0 or a checkpoint), :meth:`loop` (window by window; a fault ends
    it with its status), :meth:`close` (everything computed flushed) and :meth:`summarise`."""

    def __init__(self, wf, sections, setup, out, solid, solver=None, restart=None):
        from workflows import checkpoint
        self.ck = checkpoint.read(restart) if restart is not None else None
        Path(out.path(STRUCTURE_STATS)).unlink(missing_ok=True)   # none from an earlier run
        from coupling.participants import FluidParticipant
        from fluid.solver import SPHSolver
        self.wf, self.sections, self.setup, self.out = wf, sections, setup, out
        self.solid, self.restart = solid, restart
        self.ccfg, self.ocfg = sections["coupling"], sections["output"]
        self.wall0 = time.perf_counter()
        self.solver = solver if solver is not None else SPHSolver(sections["fluid"], setup.particles)
        self.fp = FluidParticipant(self.solver, setup.boundary)
        self.uses_solid = self.ccfg.scheme != "none"
        self.state = {"peak_vel": 0.0, "peak_tip": 0.0}
        self.status, self.error = "completed", None

    def run(self) -> dict:
        self.open_interface()
        self.open_outputs()
        self.start()
        self.loop()
        self.close()
        return self.summarise()

    # -- the phases -----------------------------------------------------------------------------

    def open_interface(self) -> None:
        """The structure's interface, its nearest-surface map onto the particles' wetted face
        (checked against the face: InputError), the free end and the watch points."""
        from coupling.mapping import NearestSurfaceMap
        from coupling.participants import check_interface
        from coupling.protocol import CouplingError
        self.timed = self.mapping = self.itf = None
        self.check = {}
        if self.uses_solid:
            self.timed = TimedSolid(self.solid)
            self.itf = self.timed.interface()
            self.mapping = NearestSurfaceMap(self.itf["nodes"], self.itf["facets"], self.fp.X0)
            try:
                self.check = check_interface(self.fp.X0, self.mapping, self.solver.dx,
                                             self.ccfg.interface_tolerance)
            except CouplingError as e:
                raise InputError(f"bad structure mesh for this scene: {e}") from e
            self.itip = tip_index(self.mapping.nodes, self.setup.tip)
            self.free_end = FreeEnd(self.mapping.nodes, self.itf["facets"], self.setup.tip,
                                    self.setup.thickness)

    def open_outputs(self) -> None:
        """The series (cut back to the checkpoint on a restart), snapshots and the load recorder."""
        from coupling.loads import LoadRecorder
        from fluid.output import FluidOutputs
        out, setup, ocfg, again = self.out, self.setup, self.ocfg, self.ck is not None
        resume = _cut_outputs(out, setup, self.ck) if again else None
        self.watch, self.watch_ts = watch_points(self.ccfg, self.itf, self.solver.dx, out, again)
        self.fout = FluidOutputs(out, self.solver, gauges=setup.gauges, meters=[setup.boundary],
                                 snapshots=ocfg.snapshots, png=ocfg.png, extra_png=setup.extra_png,
                                 resume=resume)
        self.tip_ts = (out.timeseries(setup.tip_file, TIP_COLUMNS, TIP_COMMENT, resume=again)
                       if self.uses_solid else None)
        self.cpl_ts = out.timeseries(
            "coupling.csv", ["t", "iterations", "residual", "omega", "work", "interface_work",
                             "solid_energy", "max_displacement", "Fx", "Fy"],
            "per coupling window: sub-iterations, residual, relaxation, interface work [J/m], "
            "solid energy [J/m], max |u| [m], total force [N/m]", resume=again)
        self.recorder = (LoadRecorder(out.path("loads.h5"), self.fp.X0, resume=again)
                         if self.ccfg.scheme == "one-way" else None)

    def start(self) -> None:
        """The scheme; from a checkpoint, the states and the loop's positions restored; from
        t = 0, the first samples and snapshot."""
        from coupling.schemes import make_scheme
        ck, solver = self.ck, self.solver
        if ck is not None and self.uses_solid:    # before the scheme reads (and writes) the solid
            if isinstance(self.solid, WritingSolid):
                self.solid.restore(ck["solid"])
            else:
                self.solid.read_checkpoint(str(self.restart))
        self.scheme = make_scheme(self.ccfg, self.fp, self.timed, self.mapping, dt=solver.dt,
                                  dx=solver.dx, recorder=self.recorder, on_window=self.on_window)
        resume = None
        if ck is not None:
            self.fp.restore(ck["fluid"])
            self.scheme.restore(ck["scheme"])
            self.state.update(ck["loop"]["state"])
            resume = {"n": ck["loop"]["n_win"], "next_snap": ck["loop"]["next_snap"]}
        elif self.uses_solid:
            self.tip_ts.append([self.scheme.t, *self.free_end.displacements(self.scheme.u)])
            if self.watch is not None:
                self.watch_ts.append([self.scheme.t, *self.watch.values(self.scheme.u)])
        self.time_loop = self._time_loop(resume)

    def _time_loop(self, resume):
        """The run's :class:`fluid.run.TimeLoop`: a unit is a coupling window; the coupled
        faults named before the common ones."""
        from coupling.protocol import CouplingError
        from coupling.transport import PeerError
        from fluid.run import TimeLoop
        from fluid.solver import FluidDivergence
        from structure.config import StructureDivergence
        scene, ocfg, scheme = self.sections["scene"], self.ocfg, self.scheme
        note = lambda e, side: f"{side}: {e}" + _unconverged_note(scheme)   # noqa: E731
        faults = ((FluidDivergence, "diverged", lambda e: note(e, "fluid")),
                  (StructureDivergence, "diverged", lambda e: note(e, "structure")),
                  (PeerError, "peer-failed", str), (CouplingError, "coupling-failed", str))
        max_steps = scene.max_steps or None
        max_windows = None if max_steps is None else int(math.ceil(max_steps / self.ccfg.window))

        def more():
            return (scheme.t + 0.5 * scheme.window_dt <= scene.t_end
                    and (max_windows is None or self.time_loop.n < max_windows))

        def describe(_loop, rep):
            return f"{rep.iterations} it, |u|max {rep.max_displacement:.2e} m"
        return TimeLoop(self.solver, self.fout, advance=self.advance, more=more,
                        t_end=scene.t_end, label=f"{self.wf.name} [{self.ccfg.scheme}]",
                        progress=ocfg.progress, progress_every=10, describe=describe,
                        sample_every=ocfg.sample_every, snapshot_dt=ocfg.snapshot_dt,
                        checkpoint_every=ocfg.checkpoint_every, on_checkpoint=self.checkpoint,
                        resume=resume, faults=faults, snapshot_tag=self.wf.name)

    def on_window(self, sch, rep) -> None:
        """After each accepted window: the free end, the interface's peaks, the watch points,
        the coupling's row."""
        if self.uses_solid:
            if rep.step % self.ocfg.sample_every == 0:
                self.tip_ts.append([rep.t, *self.free_end.displacements(sch.u)])
            vmax = float(np.sqrt((sch.v * sch.v).sum(axis=1)).max()) if sch.v.size else 0.0
            self.state["peak_vel"] = max(self.state["peak_vel"], vmax)
            self.state["peak_tip"] = max(self.state["peak_tip"], float(np.hypot(*sch.u[self.itip, :2])))
            if self.watch is not None:
                w = self.watch.values(sch.u)       # every window: the running peaks stay exact
                if rep.step % self.ocfg.sample_every == 0:
                    self.watch_ts.append([rep.t, *w])
        self.cpl_ts.append([rep.t, rep.iterations, rep.residual, rep.omega, rep.work,
                            rep.interface_work, rep.solid_energy, rep.max_displacement,
                            *rep.force_total[:2]])

    def loop(self) -> None:
        """Window by window to t_end (or max_steps); a fault sets the status and the error."""
        self.solid_s0 = None
        self.status, self.error = self.time_loop.run()

    def advance(self):
        """One coupling window (the loop's unit); the structure's clock read after the first."""
        rep = self.scheme.advance()
        if self.solid_s0 is None:
            self.solid_s0 = self.timed.seconds if self.timed else 0.0
        return rep

    def checkpoint(self, loop: dict) -> None:
        """The run's checkpoint, with the loop's place in it (``loop``: the TimeLoop's)."""
        if self.recorder is not None:
            self.recorder.flush()
        _write_checkpoint(self.out, self.solver, self.fp, self.scheme, self.solid, {
            "n_win": loop["n"], "next_snap": loop["next_snap"], "state": dict(self.state),
            "n_png": self.fout.n_png,
            "loads_records": self.recorder.records if self.recorder is not None else None})

    def close(self) -> None:
        """Flush and close everything computed: the last good particles of a stopped run, the
        series, the recorder, the structure (told to stop if the run failed), the plots."""
        from fluid.output import plot_series
        self.status, self.error = self.time_loop.close()
        self.out.flush()
        try:
            if self.recorder is not None:
                self.recorder.close()
            if self.uses_solid:
                if self.status == "peer-failed":
                    pass                                   # nothing to tell a dead peer
                elif self.status != "completed" and hasattr(self.solid, "abort"):
                    self.solid.abort(self.error or self.status)   # remote: it flushes and stops
                else:
                    self.timed.finalize()
            self.fp.finalize()
        except Exception as e:  # finalising must not lose the summary
            self.solver.warnings.append(f"finalize: {type(e).__name__}: {e}")
        self.time_loop.plots()
        try:
            if self.uses_solid and self.ocfg.png:
                plot_series(self.out.path(Path(self.setup.tip_file).with_suffix(".png").name),
                            self.tip_ts, ["ux", "uy"], "displacement [m]",
                            f"{self.wf.name}: free-end displacement")
        except Exception as e:
            self.solver.warnings.append(f"plotting failed: {e}")
        self.out.flush()

    def timings(self) -> dict:
        """Steps, wall times and the phases' ms per step after the first window."""
        t = self.time_loop.timing()
        timed_steps, loop_wall, phases = t["timed_steps"], t["loop_wall_s"], t["phases"]
        if phases:
            solid_s = (self.timed.seconds if self.timed else 0.0) - (self.solid_s0 or 0.0)
            phases["structure"] = 1e3 * solid_s / timed_steps
            phases["coupling_other"] = max(0.0, 1e3 * loop_wall / timed_steps - sum(phases.values()))
        return {"wall_time_s": time.perf_counter() - self.wall0,
                "first_window_s": t["first_unit_s"],
                "ms_per_step": (1e3 * loop_wall / timed_steps) if timed_steps > 0 else None,
                "phases_ms_per_step": phases}

    def summarise(self) -> dict:
        """summary.json: the run, the loads, the structure's response, the verdict."""
        solver, ccfg, setup, ck = self.solver, self.ccfg, self.setup, self.ck
        fcfg, scfg = self.sections["fluid"], self.sections["structure"]
        ssum = self.scheme.summary()
        loads = load_statistics(self.fout)
        peak_disp = float(ssum.get("peak_displacement", 0.0))
        v = verdict(peak_disp, self.state["peak_vel"], solver.dx, setup.speed_scale, fcfg.rho0,
                    scfg.rho, setup.wetted_length, setup.thickness, ccfg.remap_fraction)
        if not self.uses_solid:
            v["one_way_ok"] = None
            v["text"] = ("not assessed: --coupling none runs no structure (added-mass ratio "
                         f"rho_f L/(rho_s t) = {v['added_mass_ratio']:.3g}); run one-way to see "
                         "the structure's response")
        t = self.timings()
        summary = {
            "scene": self.wf.name, "status": self.status, "error": self.error,
            "coupling": ccfg.scheme, "transport": ccfg.transport, "solid_ranks": ccfg.solid_ranks,
            "steps": solver.step_count, "t_end": solver.t, "particles": solver.n_particles,
            "restarted_from": ({"checkpoint": Path(self.restart).name, "t": ck["t"],
                                "steps": ck["step"]} if ck is not None else None),
            "fluid_particles": solver.n_fluid, "removed_particles": solver.removed,
            "wall_guard_events": solver.wall_guard_count,
            "escaped_particles": solver.escaped_particles,
            "wall_face_corrections": solver.wall_face_count, "dt": solver.dt,
            "dx": solver.dx, "wall_time_s": t["wall_time_s"],
            "first_window_s": t["first_window_s"], "ms_per_step": t["ms_per_step"],
            "phases_ms_per_step": t["phases_ms_per_step"],
            "ppe_iterations_mean": solver.ppe_iterations / max(solver.step_count, 1),
            "ppe_solves": solver.ppe_solves,
            "ppe_iterations_per_solve": solver.ppe_iterations / max(solver.ppe_solves, 1),
            "ppe_reuses": solver.ppe_reuses,
            "partial_repeats": solver.partial_repeats,
            "neighbour_searches": solver.neighbour_builds["searches"],
            "neighbour_reuses": solver.neighbour_builds["reuses"],
            "peak_force": loads["peak_force"], "peak_force_x": loads["peak_force_x"],
            "peak_force_meter": setup.boundary,
            "peak_gauge_pressure": loads["peak_gauge_pressure"], "peak_gauge": loads["peak_gauge"],
            "averaging_window_s": AVG_WINDOW_S, "peak_force_avg": loads["peak_force_avg"],
            "force_change_rms": loads["force_change_rms"], "force_mean": loads["force_mean"],
            "peak_gauge_pressure_avg": loads["peak_gauge_pressure_avg"],
            "gauge_noise_rms": loads["gauge_noise_rms"], "force_noise_rms": loads["force_noise_rms"],
            "fluid_method": fcfg.method,
            "peak_displacement": peak_disp, "peak_tip_displacement": self.state["peak_tip"],
            "peak_interface_velocity": self.state["peak_vel"],
            "watch_points": self.watch.summary() if self.watch is not None else {},
            "coupling_iterations_mean": float(ssum.get("iterations_mean", 0.0)),
            "coupling_iterations_max": int(ssum.get("iterations_max", 0)),
            "interface_energy_balance": energy_balance(ssum),
            "one_way_verdict": v,
            "coupling_summary": ssum,
            "interface_check": self.check,
            "loads_recorded": self.recorder.records if self.recorder is not None else 0,
            "scene_info": setup.info,
            "warnings": list(solver.warnings),
        }
        self.add_scene_results(summary)
        return self.write_summary(summary)

    def add_scene_results(self, summary: dict) -> None:
        """The scene's own results (``Workflow.finish``) and the structure's statistics."""
        if self.ccfg.watch_points and not self.uses_solid:
            msg = ("coupling.watch_points ignored: --coupling none runs no structure (no "
                   "watchpoints.csv); use one-way or a two-way scheme")
            warnings.warn(msg, RuntimeWarning)
            summary["warnings"].append(msg)
        if self.wf.finish is not None and self.uses_solid:
            try:
                summary.update(self.wf.finish(summary, {"tip": self.tip_ts.array()}, self.sections,
                                              self.out) or {})
            except Exception as e:   # the scene's own results must not lose the summary
                summary["warnings"].append(f"{self.wf.name} results: {type(e).__name__}: {e}")
        stats = self.out.path(STRUCTURE_STATS)
        if self.uses_solid and Path(stats).is_file():
            try:
                summary["structure"] = json.loads(Path(stats).read_text())
            except (OSError, ValueError) as e:
                summary["warnings"].append(f"{STRUCTURE_STATS}: {e}")

    def write_summary(self, summary: dict) -> dict:
        if not self.out.save_summary(summary, self.solver.t) and summary["status"] == "completed":
            summary["status"] = "io-error"
        return summary


def load_statistics(fout) -> dict:
    """The loads of a run from its force meter and gauges: the raw peaks, the peaks of their
    AVG_WINDOW_S running means (how a meter with a finite response reads an impact), the
    noise (the series minus its centred running mean, rms from the first wetting on:
    ``fluid.signals.noise_rms``) and the rms change of the force from one sample to the next
    against its mean (a pressure-oscillation indicator)."""
    F = fout.force.array()
    Fm = np.sqrt(F[:, 1] ** 2 + F[:, 2] ** 2) if len(F) else None
    P = fout.probes.array()
    peak_p, peak_g = None, None
    if P.shape[0] and P.shape[1] > 1 and np.isfinite(P[:, 1:]).any():
        j = int(np.nanargmax(np.nanmax(P[:, 1:], axis=0)))
        peak_p, peak_g = float(np.nanmax(P[:, 1 + j])), fout.probes.columns[1 + j]
    elif P.shape[1] > 1:
        peak_p, peak_g = 0.0, fout.probes.columns[1]       # the gauges stayed dry
    pg = P[:, fout.probes.columns.index(peak_g)] if peak_g is not None else None
    if len(F) > 2:
        dF = np.diff(F[1:, 1:3], axis=0)        # from the first step on (row 0 is t = 0)
        force_change_rms = float(np.sqrt(np.mean((dF * dF).sum(axis=1))))
        force_mean = float(np.sqrt((F[1:, 1:3].mean(axis=0) ** 2).sum()))
    else:
        force_change_rms, force_mean = 0.0, 0.0
    return {
        "peak_force": float(Fm.max()) if len(F) else 0.0,
        "peak_force_x": float(np.abs(F[:, 1]).max()) if len(F) else 0.0,
        "peak_gauge_pressure": peak_p, "peak_gauge": peak_g,
        "peak_force_avg": _peak_running_mean(F[:, 0], Fm) if len(F) else 0.0,
        "peak_gauge_pressure_avg": (_peak_running_mean(P[:, 0], pg)
                                    if peak_g is not None and len(P) else None),
        "gauge_noise_rms": (signals.noise_rms(P[:, 0], pg)
                            if peak_g is not None and len(P) > 2 else None),
        "force_noise_rms": signals.noise_rms(F[:, 0], Fm) if len(F) > 2 else None,
        "force_change_rms": force_change_rms, "force_mean": force_mean,
    }
