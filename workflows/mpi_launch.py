"""``--transport mpi``: the workflow started under ``mpirun`` as one Fluid process and
``--solid-ranks`` Solid processes (:func:`launch`), and what each of them runs (:func:`child`)."""
from __future__ import annotations

import json
import os
import sys
import time
import traceback
from pathlib import Path

from workflows.cli import resolve
from workflows.coupled_loop import run_fluid_side
from workflows.output import RunOutput
from workflows.runner import print_summary
from workflows.scene import EXIT_FAILED, EXIT_INPUT, EXIT_OK, InputError, Workflow
from workflows.solid_side import make_solid_participant

TAG_READY = 21          # solid root -> fluid: "solver built" (or the error) before serving


def launch(wf: Workflow, sections: dict, out: RunOutput, mesh_file: Path,
            restart: Path | None = None) -> int:
    """--transport mpi: start ``mpirun -n 1 <fluid> : -n N <solid>`` of this workflow."""
    from coupling.protocol import CouplingError
    from coupling.transport import launch_mpi
    base = [sys.executable, "-m", wf.module, "--config", str(out.path("config.toml")),
            "--output-dir", str(out.dir), "--mesh-file", str(mesh_file)]
    fluid_extra = ["--restart-from", str(restart)] if restart is not None else []
    live = sys.stderr.isatty()
    summary_path = out.path("summary.json")
    if summary_path.exists():
        summary_path.unlink()
    try:
        proc = launch_mpi(base + fluid_extra + ["--role", "fluid"], base + ["--role", "solid"],
                          sections["coupling"].solid_ranks, capture=not live)
        if not live and proc.stdout:
            sys.stdout.write(proc.stdout)
    except CouplingError as e:
        s = json.loads(summary_path.read_text()) if summary_path.exists() else {}
        print(f"error: {e}", file=sys.stderr)
        if s.get("status") == "input-error":
            return EXIT_INPUT
        # the launcher sees which process died first: put its diagnosis into the summary (the
        # fluid, stopped by mpirun, only knew that it was terminated)
        s.setdefault("scene", wf.name)
        s["status"] = s.get("status") if s.get("status") not in (None, "completed") else "peer-failed"
        s["error"] = str(e).split("\n--- last output ---")[0] + (
            f" (fluid side: {s['error']})" if s.get("error") else "")
        summary_path.write_text(json.dumps(s, indent=2))
        return EXIT_FAILED
    s = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    if s.get("status") == "input-error":
        print(f"error: {s.get('error')}", file=sys.stderr)
        return EXIT_INPUT
    return EXIT_OK if s.get("status") == "completed" else EXIT_FAILED


def _wait_ready(link, timeout: float = 600.0, poll_s: float = 0.01):
    """Fluid side: wait (polling, not spinning) for the solid's "built" message."""
    from coupling.transport import PeerError
    req = link.world.irecv(source=link.solid_root, tag=TAG_READY)
    deadline = time.monotonic() + timeout
    while True:
        done, msg = req.test()
        if done:
            return msg
        if time.monotonic() > deadline:
            raise PeerError(f"the Solid process did not build its solver within {timeout:g} s")
        time.sleep(poll_s)


def child(wf: Workflow, args) -> int:
    """The Fluid or Solid process of an MPI run (reads the resolved config.toml)."""
    from coupling.transport import RemoteSolid, abort_job, serve_solid, split_world
    role = "Fluid" if args.role == "fluid" else "Solid"
    link = split_world(role)
    out = RunOutput(args.output_dir)
    if role == "Solid":
        solid = None
        root = link.local.Get_rank() == 0
        try:
            sections = resolve(wf, args)
            solid = make_solid_participant(sections, Path(args.mesh_file), out.dir, comm=link.local)
        except BaseException as e:
            if root:
                link.world.send(("error", f"{type(e).__name__}: {e}"), dest=link.fluid_root, tag=TAG_READY)
            abort_job(link, f"the structure could not be built: {type(e).__name__}: {e}")
        if root:
            link.world.send(("ok", None), dest=link.fluid_root, tag=TAG_READY)
        fault = os.environ.get("FSI_INJECT_SOLID_FAULT", "")   # test hook: "exit:N", "raise:N"
        if fault:
            from coupling.protocol import FaultySolid
            mode, _, at = fault.partition(":")
            solid = FaultySolid(solid, int(at or 1), mode)
        try:
            serve_solid(solid, link, timeout=sections["coupling"].peer_timeout_s)
        except BaseException as e:
            try:
                solid.write(force=True)
                solid.solver.finalize()
            except Exception:
                pass
            abort_job(link, f"{type(e).__name__}: {e}")
        return EXIT_OK
    # Fluid
    remote = None
    try:
        sections = resolve(wf, args)
        setup = wf.setup(sections)
        from fluid.solver import SPHSolver
        solver = SPHSolver(sections["fluid"], setup.particles)
        status, msg = _wait_ready(link)
        if status != "ok":
            out.write_summary({"scene": wf.name, "status": "input-error",
                               "error": f"the Solid process failed to start: {msg}"})
            abort_job(link, f"the Solid process failed to start: {msg}", code=2)
        remote = RemoteSolid(link, timeout=sections["coupling"].peer_timeout_s)
        summary = run_fluid_side(wf, sections, setup, out, remote, solver=solver, link=link,
                                 restart=Path(args.restart_from) if args.restart_from else None)
    except InputError as e:
        out.write_summary({"scene": wf.name, "status": "input-error", "error": str(e)})
        if remote is not None:
            remote.abort(str(e))
        abort_job(link, str(e), code=2)
    except BaseException as e:
        cause = f"{type(e).__name__}: {e}"
        sys.stderr.write(traceback.format_exc())
        if remote is not None:
            remote.abort(cause)
        abort_job(link, cause)
    print_summary(summary, args.output_dir)
    if summary["status"] != "completed":
        abort_job(link, summary.get("error") or summary["status"])
    return EXIT_OK
