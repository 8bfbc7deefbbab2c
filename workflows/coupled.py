"""The coupled (FSI) scenes' part of the one runner (:mod:`workflows.runner`), and the names a
scene uses.

A coupled scene (``workflows.elastic_gate``, ``workflows.sabo_dam``) supplies a
:class:`Workflow` (:mod:`workflows.scene`): its preset TOML (``workflows/scenes/<name>.toml``),
the dataclass of its ``[scene]`` section and a ``setup(sections)`` function that builds the
particle scene and says where the structure is (:class:`SceneSetup`). The machinery, a module a
concern:

* **config** (:func:`workflows.cli.resolve`): preset TOML <- ``--config FILE`` <- CLI flags <-
  ``--set section.key=value``, read into ``[scene]``, ``[fluid]``
  (:class:`fluid.config.FluidConfig`), ``[structure]`` (:class:`structure.config.StructureConfig`),
  ``[coupling]`` (:class:`coupling.CouplingConfig`) and ``[output]`` (:class:`OutputConfig`);
  every error is raised before anything runs (:func:`check_inputs`); the resolved config is
  written as ``config.toml`` in the output folder.
* **the loop** (``workflows.coupled_loop.run_fluid_side``): the coupling scheme (``none | one-way |
  serial-explicit | serial-implicit``) window by window, with a tqdm progress bar, sampling the
  fluid (``probes.csv``, ``force.csv``), the structure's free end (``<tip>.csv``: ``t, ux, uy``),
  the watch points (``watchpoints.csv``: ``t, <name>_ux, <name>_uy`` for each
  ``coupling.watch_points`` entry ``name = [x, y]`` on the interface; also in replays) and the
  coupling (``coupling.csv``), particle snapshots (``particles.h5/.xdmf``, PNGs), the
  structure's displacement and von Mises stress (``structure.xdmf``, written by the solid side),
  and, for one-way runs, the interface loads (``loads.h5``) for ``--replay``.
* **faults**: a diverging fluid, an implicit window that does not converge (with
  ``coupling.on_no_convergence = "stop"``), a dead or failing peer process, Ctrl-C: the loop
  stops, every time series is flushed, the last good particle state is written, the summary
  says ``status`` and ``error``; the exit code is 1. Bad config or a bad mesh (missing tags, an
  interface that does not meet the fluid's boundary particles): exit code 2 before any step.
* **MPI** (``--transport mpi``, ``workflows.mpi_launch``): the workflow starts itself under ``mpirun`` through
  :func:`coupling.transport.launch_mpi` as one Fluid process and ``--solid-ranks`` Solid
  processes (hidden flag ``--role fluid|solid``); the children read the resolved
  ``config.toml``. In-process and MPI runs give bitwise-identical numbers.

``summary.json`` holds the fluid loop's keys (``steps``, ``particles``, ``dt``,
``wall_time_s``, ``ms_per_step``, ``phases_ms_per_step``, ``warnings``) and the coupling's:
``peak_force``, ``peak_gauge_pressure``, ``peak_displacement``, ``coupling_iterations_mean``,
``interface_energy_balance`` and ``one_way_verdict`` (``workflows.verdict``). The structure's
participant is ``workflows.solid_side``, the wetted interface (the particle body on the face,
the free end, the watch points) ``workflows.interface``, offline replay ``workflows.replay``.
"""
from __future__ import annotations

from pathlib import Path

from workflows.cli import build_parser, resolve  # noqa: F401 (the coupled scenes' names)
from workflows.coupled_config import (CLI_COUPLING, EXIT_FAILED, EXIT_INPUT, EXIT_OK,  # noqa: F401
                                      InputError, OutputConfig, SceneSetup, Workflow,
                                      added_mass_ratio, check_coupling)
from workflows.coupled_loop import run_fluid_side
from workflows.interface import FreeEnd, boundary_body, tip_index  # noqa: F401
from workflows.mpi_launch import launch
from workflows.output import RunOutput
from workflows.replay import run_replay
from workflows.runner import print_summary  # noqa: F401
from workflows.solid_side import WritingSolid, make_solid_participant  # noqa: F401
from workflows.verdict import verdict  # noqa: F401


def _mesh_for(sections: dict, setup: SceneSetup, out_dir: Path, given: str | None = None) -> Path:
    """The structure mesh: --mesh-file (MPI children) > scene.mesh > the default, built."""
    if given:
        return Path(given)
    if sections["scene"].mesh:
        return Path(sections["scene"].mesh)
    return setup.build_mesh(out_dir / setup.mesh_name)


def check_inputs(wf: Workflow, sections: dict, setup: SceneSetup, args, restart) -> None:
    """The coupled scene's input errors (InputError), before anything runs: a coupling its
    added-mass ratio rules out, a replay file that is not one, a mesh of the wrong dimension."""
    from structure.mesh import check_mesh
    ccfg = sections["coupling"]
    replay = getattr(args, "replay", None)
    check_coupling(sections, setup)
    if replay and not Path(replay).is_file():
        raise InputError(f"--replay: load file not found: {replay}")
    if replay:
        from coupling.loads import LoadReplay
        from coupling.protocol import CouplingError
        try:
            LoadReplay(replay).close()         # an HDF5 file of recorded loads?
        except CouplingError as e:
            raise InputError(str(e)) from None
    if replay and ccfg.transport == "mpi":
        raise InputError("--replay runs only the structure, in this process: drop --transport mpi")
    if sections["scene"].mesh and (ccfg.scheme != "none" or replay):
        info = check_mesh(sections["scene"].mesh)   # missing file, tags: before anything
        if info["tdim"] != sections["fluid"].dim:
            raise InputError(
                f"scene.mesh = {sections['scene'].mesh}: a {info['tdim']}-D mesh, but the "
                f"{wf.name} scene is {sections['fluid'].dim}-D (its fluid and the mapping of "
                f"the wetted face are): give it a {sections['fluid'].dim}-D mesh, e.g. "
                f"python -m meshes.build {setup.mesh_name.removesuffix('.msh')} --out FILE.msh")
    if restart is not None and replay:
        raise InputError("--restart continues a coupled run; a replay is rerun from the start")


def run_checked(wf: Workflow, sections: dict, setup: SceneSetup, args, restart):
    """The checked coupled scene: the replay, the MPI launch (its exit code) or the run in
    this process (its summary)."""
    ccfg = sections["coupling"]
    replay = getattr(args, "replay", None)
    needs_solid = ccfg.scheme != "none" or replay
    out = RunOutput(Path(args.output_dir))
    if restart is None:
        out.write_config(sections, f"resolved configuration of this {wf.name} run "
                                   f"(python -m {wf.module} --config config.toml repeats it)")
    mesh_file = _mesh_for(sections, setup, out.dir) if needs_solid else None
    if replay:
        return run_replay(wf, sections, setup, out, mesh_file, Path(replay))
    if ccfg.transport == "mpi" and needs_solid:
        return launch(wf, sections, out, mesh_file, restart)
    from fluid.solver import SPHSolver
    solver = SPHSolver(sections["fluid"], setup.particles)
    solid = make_solid_participant(sections, mesh_file, out.dir) if needs_solid else None
    try:
        return run_fluid_side(wf, sections, setup, out, solid, solver=solver, restart=restart)
    except InputError:
        if solid is not None:
            solid.solver.finalize()
        raise


def main(wf: Workflow, argv=None) -> int:
    """The coupled scene ``wf`` on the one runner (:func:`workflows.runner.main`)."""
    from workflows.runner import main as run_scene
    return run_scene(wf, argv)
