"""A fluid-only scene's run (:class:`FluidRun`): its particles on the one time loop
(:class:`fluid.run.TimeLoop`, a fluid step its unit), its series (``probes.csv``, ``force.csv``,
``front.csv``), snapshots and checkpoints, its restart, and its summary with the scene's own
results (``Workflow.finish``). The runner (:mod:`workflows.runner`) builds it from the resolved
sections and the scene's :class:`workflows.scene.FluidSetup`.
"""
from __future__ import annotations

from pathlib import Path

from workflows.output import RunOutput
from workflows.scene import FluidSetup, InputError, RunConfig, Workflow  # noqa: F401 (the API)

SERIES = ("probes.csv", "force.csv", "front.csv")


class FluidRun:
    """One fluid-only run, as its phases: :meth:`prepare` (the solver, the checkpoint to go on
    from, ``config.toml``; bad input is an InputError), then :meth:`run` (the outputs, the
    loop, the summary)."""

    def __init__(self, wf: Workflow, sections: dict, setup: FluidSetup, output_dir,
                 restart: Path | None):
        self.wf, self.sections, self.setup = wf, sections, setup
        self.output_dir, self.restart = output_dir, restart

    def prepare(self) -> None:
        from fluid.solver import SPHSolver
        from workflows import checkpoint
        sec = self.sections
        sec["fluid"] = self.setup.fluid
        try:
            self.solver = SPHSolver(self.setup.fluid, self.setup.particles)
        except ValueError as e:
            raise InputError(str(e)) from None
        self.out = RunOutput(self.output_dir)
        self.ck = checkpoint.read(self.restart) if self.restart is not None else None
        if self.ck is None:
            self.out.write_config(sec, f"resolved configuration of workflows.{self.wf.name}")

    def run(self) -> dict:
        from fluid.run import run
        rc, oc = self.sections["run"], self.sections["output"]
        self.outputs = self._open_outputs()
        ck = self.ck
        summary = run(self.solver, self.outputs, t_end=rc.t_end, max_steps=rc.max_steps,
                      sample_every=oc.sample_every, snapshot_dt=oc.snapshot_dt or None,
                      progress=oc.progress, label=self.wf.name,
                      checkpoint_every=oc.checkpoint_every, on_checkpoint=self._checkpoint,
                      resume=ck["loop"] if ck is not None else None)
        summary = dict(workflow=self.wf.name, **summary)
        summary["restarted_from"] = ({"checkpoint": Path(self.restart).name, "t": ck["t"],
                                      "steps": ck["step"]} if ck is not None else None)
        if self.wf.finish is not None and summary["steps"] > 0:
            try:
                summary.update(self.wf.finish(summary, self.outputs, self.sections) or {})
            except Exception as e:   # the scene's own results must not lose the summary
                summary["warnings"].append(f"{self.wf.name} results: {type(e).__name__}: {e}")
        if not self.out.save_summary(summary, summary["t_end"]) and summary["status"] == "completed":
            summary["status"] = "io-error"
        self.solver.finalize()
        return summary

    def _open_outputs(self):
        """The series (cut back to the checkpoint on a restart, the solver restored) and the
        snapshots."""
        from fluid.output import FluidOutputs
        from workflows import checkpoint
        out, ck, setup, oc = self.out, self.ck, self.setup, self.sections["output"]
        resume = None
        if ck is not None:
            for f in SERIES:
                checkpoint.cut_csv(out.path(f), ck["t"])
            resume = {"frames": checkpoint.cut_particles(out.dir, ck["t"]),
                      "n_png": ck["loop"]["n_png"]}
            self.solver.restore(ck["fluid"])
        return FluidOutputs(out, self.solver, gauges=setup.gauges, levels=setup.levels,
                            meters=setup.meters, front=setup.front, snapshots=oc.snapshots,
                            png=oc.png, resume=resume)

    def _checkpoint(self, solver, loop: dict) -> None:
        from workflows import checkpoint
        self.out.flush()
        checkpoint.write(self.out.dir, solver.step_count, {
            "t": solver.t, "step": solver.step_count, "fluid": solver.checkpoint(),
            "loop": dict(loop, n_png=self.outputs.n_png)})
