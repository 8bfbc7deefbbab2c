"""The one runner of every scene: ``python -m workflows.<scene>`` is :func:`main` with the
scene's :class:`workflows.scene.Workflow`.

1. **The command line** (:func:`workflows.cli.build_parser`): the flags every scene shares,
   ``--preset`` where a scene has presets, the coupling's flags where it has a structure.
2. **The sections** (:func:`workflows.cli.resolve`): the defaults or the preset, ``--config
   FILE``, the flags, ``--set section.key=value``, each overriding the last.
3. **The scene** (``Workflow.setup``), checked with its structure mesh and its output folder;
   ``config.toml`` written. Any bad input so far: one ``error:`` line, exit code 2, nothing run.
4. **The run**: a fluid-only scene on :class:`workflows.fluid_scene.FluidRun`; a coupled one
   with any coupling (``none``, ``one-way``, ``explicit``, ``implicit``) on
   :class:`workflows.coupled_loop.CoupledRun`, its structure in this process or in MPI
   processes (``--transport mpi``: :mod:`workflows.mpi_launch`), or only its structure from
   recorded loads (``--replay``: :mod:`workflows.replay`). Both runs go on the one time loop,
   :class:`fluid.run.TimeLoop`, and write ``summary.json`` with ``RunOutput.save_summary``.
   A scene without water (the cantilever) runs its own ``Workflow.run``.
5. **The end**: the summary's main lines printed; exit code 0 completed, 1 stopped (its
   outputs kept, the summary saying why).
"""
from __future__ import annotations

import sys
from pathlib import Path

from workflows.cli import apply_restart, build_parser, resolve
from workflows.config import ConfigError
from workflows.scene import EXIT_FAILED, EXIT_INPUT, EXIT_OK, InputError, Workflow


def main(wf: Workflow, argv=None) -> int:
    """Run the scene ``wf`` with the command line ``argv``; returns the exit code."""
    from fluid.run import terminate_on_sigterm
    from structure.mesh import MeshError
    parser = build_parser(wf)
    args = parser.parse_args(argv)
    terminate_on_sigterm()
    if getattr(args, "role", None):            # one process of an MPI run
        from workflows.mpi_launch import child
        return child(wf, args)
    try:
        restart = apply_restart(parser, args)
        sections = resolve(wf, args)
        setup = wf.setup(sections) if wf.setup is not None else None
        run = wf.run or (_run_coupled if wf.coupled else _run_fluid)
        summary = run(wf, sections, setup, args, restart)
    except (ConfigError, MeshError, InputError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_INPUT
    if isinstance(summary, int):               # a run's own exit code (the MPI launch's, ...)
        return summary
    print_summary(summary, args.output_dir)
    return EXIT_OK if summary.get("status") == "completed" else EXIT_FAILED


def _run_fluid(wf, sections, setup, args, restart) -> dict:
    from workflows.fluid_scene import FluidRun
    run = FluidRun(wf, sections, setup, args.output_dir, restart)
    run.prepare()
    return run.run()


def _run_coupled(wf, sections, setup, args, restart):
    """A coupled scene: its checks, then the run in this process, under MPI, or the replay."""
    from workflows.coupled import check_inputs, run_checked
    check_inputs(wf, sections, setup, args, restart)
    return run_checked(wf, sections, setup, args, restart)


def print_summary(s: dict, out_dir) -> None:
    """A run's main lines on stdout; its error on stderr."""
    keys = ("status", "steps", "t_end", "particles", "wall_time_s", "ms_per_step", "peak_force",
            "peak_gauge_pressure", "peak_displacement", "coupling_iterations_mean")
    for k in keys:
        v = s.get(k)
        if v is not None:
            print(f"{k:26s} {v:.6g}" if isinstance(v, (int, float)) else f"{k:26s} {v}")
    v = s.get("one_way_verdict")
    if isinstance(v, dict):
        print(f"{'one_way_verdict':26s} {v.get('text')}")
    if s.get("error"):
        print(f"error: {s['error']}", file=sys.stderr)
    print(f"outputs in {Path(out_dir)}")
