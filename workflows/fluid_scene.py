"""Shared machinery of the fluid-only workflows (hydrostatic, dam_break).

A workflow supplies a frozen ``Scene`` dataclass (geometry, gauges), ``build(scene, fluid_cfg)``
returning a :class:`FluidSetup` (as the coupled scenes' ``setup`` returns a
``coupled.SceneSetup``), and optionally ``finish(summary, outputs, sections)`` that adds the
scene's key results to the summary. This module parses the
common flags, resolves the config (defaults < preset/--config TOML < flags < --set), validates
it before anything runs, writes ``config.toml``, runs, and writes ``summary.json``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from dataclasses import dataclass
from typing import Any, Optional

from workflows.cli import add_common_args, apply_restart
from workflows.config import ConfigError, apply_overrides, load_sections, merge, read_toml
from workflows.output import OutputConfig, RunOutput


@dataclass
class FluidSetup:
    """What a fluid workflow's ``build`` hands to the runner."""
    particles: dict                    # fluid.geometry.SceneBuilder.build()
    gauges: dict                       # name -> (x, y): pressure gauges (probes.csv)
    levels: dict                       # name -> x: water-level gauges (probes.csv)
    meters: list                       # boundary names whose force force.csv records
    front: dict | None                 # the surge front to track (front.csv), or None
    fluid: Any                         # the fluid.config.FluidConfig the scene runs with


@dataclass(frozen=True)
class RunConfig:
    """The ``[run]`` section: how far the run goes. (Its other keys are ``[output]``'s:
    :class:`workflows.output.OutputConfig`; earlier scene files' ``[run]`` spellings of them are
    read as ``[output]``'s.)"""
    t_end: float = 1.0             # s of flow
    max_steps: Optional[int] = None   # steps of this invocation (none: no limit)

    def __post_init__(self):
        if not self.t_end > 0:
            raise ConfigError(f"run.t_end = {self.t_end}: must be > 0")
        if self.max_steps is not None and self.max_steps < 0:
            raise ConfigError(f"run.max_steps = {self.max_steps}: must be >= 0")


def resolve(argv, name, scene_cls, defaults: dict, presets: dict | None = None, extra_args=None,
            doc=None):
    """Parse flags and resolve the sections. Returns (args, sections). ``doc``: the workflow's
    own description for ``--help`` (its module docstring)."""
    from fluid.config import FluidConfig, apply_method
    p = argparse.ArgumentParser(prog=f"python -m workflows.{name}", description=doc,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common_args(p, default_output=f"results/{name}")
    if presets:
        p.add_argument("--preset", choices=sorted(presets), default=None,
                       help="a named scene preset (TOML under workflows/scenes/)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    if extra_args:
        extra_args(p)
    args = p.parse_args(argv)
    args.restart_checkpoint = apply_restart(p, args)
    moved = OutputConfig.move_run_keys      # each source's [run] output keys, as [output]'s
    data = merge({}, moved(defaults))
    if presets and args.preset:
        data = merge(data, moved(presets[args.preset]))
    if args.config:
        data = merge(data, moved(read_toml(args.config)))
    flags = {}
    if args.dx is not None:
        flags.setdefault("fluid", {})["dx"] = args.dx
    if args.dt is not None:
        flags.setdefault("fluid", {})["dt"] = args.dt
        flags["fluid"]["dt_mode"] = "fixed"   # --dt X is a fixed step X
    if args.t_end is not None:
        flags.setdefault("run", {})["t_end"] = args.t_end
    if args.max_steps is not None:
        flags.setdefault("run", {})["max_steps"] = args.max_steps
    if args.no_progress:
        flags.setdefault("output", {})["progress"] = False
    if args.fluid_method is not None:
        flags.setdefault("fluid", {})["method"] = args.fluid_method
    if args.checkpoint_every is not None:
        flags.setdefault("output", {})["checkpoint_every"] = args.checkpoint_every
    data = merge(data, flags)
    data = merge(data, moved(apply_overrides({}, args.overrides)))
    data["fluid"] = apply_method(data.get("fluid"))
    schema = {"fluid": FluidConfig, "run": RunConfig, "scene": scene_cls, "output": OutputConfig}
    return args, load_sections(schema, data)


def main_for(argv, name, scene_cls, build, defaults, finish=None, presets=None, doc=None):
    """The whole fluid workflow (exit code 0 ok, 1 diverged/interrupted, 2 bad input)."""
    from fluid.output import FluidOutputs
    from fluid.run import run, terminate_on_sigterm
    from fluid.solver import SPHSolver
    from workflows import checkpoint
    try:
        args, sec = resolve(argv, name, scene_cls, defaults, presets, doc=doc)
        setup = build(sec["scene"], sec["fluid"])
        sec["fluid"] = fcfg = setup.fluid
        solver = SPHSolver(fcfg, setup.particles)
        out = RunOutput(args.output_dir)
        ck = checkpoint.read(args.restart_checkpoint) if args.restart_checkpoint else None
        if ck is None:
            out.write_config(sec, f"resolved configuration of workflows.{name}")
    except (ConfigError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    terminate_on_sigterm()
    rc, oc = sec["run"], sec["output"]
    resume = None
    if ck is not None:                # continue: the series cut back, the solver restored
        for f in ("probes.csv", "force.csv", "front.csv"):
            checkpoint.cut_csv(out.path(f), ck["t"])
        resume = {"frames": checkpoint.cut_particles(out.dir, ck["t"]), "n_png": ck["loop"]["n_png"]}
        solver.restore(ck["fluid"])
    outputs = FluidOutputs(out, solver, gauges=setup.gauges, levels=setup.levels,
                           meters=setup.meters, front=setup.front,
                           snapshots=sec["output"].snapshots, png=sec["output"].png, resume=resume)

    def on_checkpoint(s, loop):
        out.flush()
        checkpoint.write(out.dir, s.step_count, {"t": s.t, "step": s.step_count,
                                                  "fluid": s.checkpoint(),
                                                  "loop": dict(loop, n_png=outputs.n_png)})
    summary = run(solver, outputs, t_end=rc.t_end, max_steps=rc.max_steps,
                  sample_every=oc.sample_every, snapshot_dt=oc.snapshot_dt or None,
                  progress=oc.progress, label=name, checkpoint_every=oc.checkpoint_every,
                  on_checkpoint=on_checkpoint, resume=ck["loop"] if ck is not None else None)
    summary = dict(workflow=name, **summary)
    summary["restarted_from"] = ({"checkpoint": Path(args.restart_checkpoint).name, "t": ck["t"],
                                  "steps": ck["step"]} if ck is not None else None)
    if finish is not None and summary["steps"] > 0:
        summary.update(finish(summary, outputs, sec) or {})
    if not out.save_summary(summary, summary["t_end"]):
        return 1
    solver.finalize()
    if summary["status"] != "completed":
        print(f"error: {summary['error']}", file=sys.stderr)
        print(f"(time series and the last good snapshot are in {out.dir})", file=sys.stderr)
        return 1
    return 0
