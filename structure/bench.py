"""Structure benchmark: milliseconds per time step with the factorisation (or AMG set-up) reused.

    python -m structure.bench [--out-dir results/bench] [--no-3d] [--no-mpi] [--steps N]

Cases (``structure_bench.csv``: case, ranks, dofs, ms_per_step, newton_its_per_advance):

* ``gate_p2``: the Antoci gate (0.079 m x 0.005 m, size 1.25 mm, P2, ~2.3k dofs), LU
  factorised once (PETSc's LU in one process, MUMPS on 2 ranks; ``gate_p2_mumps``: MUMPS in
  one process); one step = write_force + advance + read_displacement, i.e. what a coupled
  step costs. Serial, and on 2 ranks (``mpirun -n 2 python -m structure.bench --ranks-child``).
* ``gate_p2_nonlinear`` / ``gate_p2_nonlinear_full``: the same gate, St Venant-Kirchhoff with
  modified / full Newton, under a suddenly applied hydrostatic-like load of 75 N/m (the gate's
  water load), i.e. large rotations; each step a new one (a repeated implicit sub-iteration
  reuses the factorised Jacobian and costs less); ``..._x5``: each step repeated 5 times from
  its saved state (an implicit window of 5 sub-iterations, the load changed by 1e-4 each time),
  ms per advance; a repeat starts Newton from the step's last solution
  (``newton_warm_start``), ``gate_p2_nonlinear_cold_x5`` from the predictor.
* ``plate3d_p2_cg-amg``: a 3-D plate (~100k dofs, P2 tetrahedra), CG + GAMG; a few steps only
  and skipped past ``time_budget_s`` (a benchmark, not a test).

Target: gate step <= 2 ms.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def _time_case(case: str, mesh_file: Path, steps: int, solver: str, comm, load: float = 1.0,
               repeat: int = 1, **cfg_kw) -> dict:
    from structure.config import StructureConfig
    from structure.solver import ElasticSolver
    cfg = StructureConfig(E=12e6, nu=0.4, rho=1100.0, plane="auto", degree=2, solver=solver, **cfg_kw)
    t0 = time.perf_counter()
    s = ElasticSolver(cfg, mesh_file, dt=1e-4, comm=comm)
    setup = time.perf_counter() - t0
    nodes, _ = s.interface()
    F = np.zeros_like(nodes)
    if load == 1.0:
        F[:, 0] = 1.0 / len(nodes)             # 1 N/m in +x spread over the interface nodes
    else:                                      # hydrostatic-like: rho g (0.14 - y), total ``load``
        w = np.clip(0.14 - nodes[:, 1], 0.0, None)
        F[:, 0] = load * w / w.sum()
    for _ in range(2):                         # warm-up
        s.write_force(F); s.advance(); s.read_displacement()
    comm.barrier()
    t0 = time.perf_counter()
    its0 = s.newton_its_total
    for k in range(steps):
        if repeat > 1:                         # an implicit window: the step repeated from its state
            st = s.save_state()
            for j in range(repeat - 1):
                s.write_force(F * (1.0 + 1e-3 * k + 1e-4 * j))
                s.advance()
                s.read_displacement()
                s.load_state(st)
        s.write_force(F * (1.0 + 1e-3 * k))
        s.advance()
        s.read_displacement()
    comm.barrier()
    ms = 1e3 * (time.perf_counter() - t0) / (steps * repeat)   # per advance
    ms = comm.allreduce(ms, op=__import__("mpi4py").MPI.MAX)
    newton = (s.newton_its_total - its0) / (steps * repeat) if cfg.kinematics == "nonlinear" else None
    return {"case": case, "ranks": comm.size, "dofs": s.ndofs, "ms_per_step": ms, "setup_s": setup,
            "newton_its_per_advance": newton}


def _meshes(out_dir: Path, include_3d: bool) -> dict:
    from meshes import gate, plate3d
    m = {"gate_p2": gate.build(out_dir / "bench_gate.msh", size=0.00125)}
    if include_3d:
        m["plate3d_p2_cg-amg"] = plate3d.build(out_dir / "bench_plate3d.msh", size=0.0038)
    return m


def run_bench(out_dir, include_3d: bool = True, mpi: bool = True, steps: int = 200,
              time_budget_s: float = 300.0) -> dict:
    """Run the cases, write ``out_dir/structure_bench.csv``; return {case@ranks: row}."""
    from mpi4py import MPI
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    meshes = _meshes(out_dir, include_3d)
    rows = [_time_case("gate_p2", meshes["gate_p2"], steps, "direct", MPI.COMM_SELF),
            _time_case("gate_p2_mumps", meshes["gate_p2"], steps, "direct", MPI.COMM_SELF, lu="mumps"),
            _time_case("gate_p2_nonlinear", meshes["gate_p2"], steps, "direct", MPI.COMM_SELF,
                       load=75.0, kinematics="nonlinear", newton="modified"),
            _time_case("gate_p2_nonlinear_full", meshes["gate_p2"], steps, "direct", MPI.COMM_SELF,
                       load=75.0, kinematics="nonlinear", newton="full"),
            _time_case("gate_p2_nonlinear_x5", meshes["gate_p2"], max(1, steps // 5), "direct", MPI.COMM_SELF,
                       load=75.0, repeat=5, kinematics="nonlinear", newton="modified"),
            _time_case("gate_p2_nonlinear_full_x5", meshes["gate_p2"], max(1, steps // 5), "direct",
                       MPI.COMM_SELF, load=75.0, repeat=5, kinematics="nonlinear", newton="full"),
            _time_case("gate_p2_nonlinear_cold_x5", meshes["gate_p2"], max(1, steps // 5), "direct",
                       MPI.COMM_SELF, load=75.0, repeat=5, kinematics="nonlinear", newton="modified",
                       newton_warm_start=False)]
    if mpi and shutil.which("mpirun"):
        res = out_dir / "bench_child.json"
        env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
        cmd = ["mpirun", "--bind-to", "none", "--oversubscribe", "-n", "2", sys.executable, "-m",
               "structure.bench", "--ranks-child", "--mesh", str(meshes["gate_p2"]),
               "--steps", str(steps), "--result", str(res)]
        try:
            subprocess.run(cmd, check=True, env=env, timeout=300, capture_output=True)
            rows.append(json.loads(res.read_text()))
        except (subprocess.SubprocessError, OSError, ValueError) as e:
            print(f"structure.bench: 2-rank run failed: {e}", file=sys.stderr)
    if include_3d:
        if time.perf_counter() - t_start < time_budget_s:
            rows.append(_time_case("plate3d_p2_cg-amg", meshes["plate3d_p2_cg-amg"], 5, "cg-amg", MPI.COMM_SELF))
        else:
            print("structure.bench: time budget spent, 3-D case skipped", file=sys.stderr)
    with open(out_dir / "structure_bench.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["case", "ranks", "dofs", "ms_per_step", "newton_its_per_advance"])
        for r in rows:
            nw = r.get("newton_its_per_advance")
            w.writerow([r["case"], r["ranks"], r["dofs"], f"{r['ms_per_step']:.4f}",
                        "" if nw is None else f"{nw:.3f}"])
    return {f"{r['case']}@{r['ranks']}": r for r in rows}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m structure.bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out-dir", "--output-dir", dest="out_dir", default="results/bench")
    p.add_argument("--no-3d", dest="include_3d", action="store_false")
    p.add_argument("--no-mpi", dest="mpi", action="store_false")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--ranks-child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--mesh", help=argparse.SUPPRESS)
    p.add_argument("--result", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.ranks_child:
        from mpi4py import MPI
        r = _time_case("gate_p2", Path(a.mesh), a.steps, "direct", MPI.COMM_WORLD)
        if MPI.COMM_WORLD.rank == 0:
            Path(a.result).write_text(json.dumps(r))
        return 0
    rows = run_bench(a.out_dir, include_3d=a.include_3d, mpi=a.mpi, steps=a.steps)
    for k, r in rows.items():
        nw = r.get("newton_its_per_advance")
        print(f"{r['case']:22s} ranks={r['ranks']} dofs={r['dofs']:7d} {r['ms_per_step']:9.3f} ms/step"
              f"  (setup {r['setup_s']:.2f} s)" + ("" if nw is None else f", {nw:.2f} Newton its/advance"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
