"""A clamped beam: static tip load, free vibration and mesh convergence, checked against
Euler–Bernoulli beam theory.

    python -m workflows.cantilever --mode static|free|convergence [--length L] [--thickness t]
        [--E E] [--nu nu] [--rho rho] [--tip-load P] [--plane-stress|--plane-strain]
        [--mesh FILE] [--size H] [--degree 1|2] [--dt DT] [--t-end T | --periods N]
        [--scheme newmark|generalized-alpha] [--rho-inf R] [--max-steps N]
        [--output-dir DIR] [--config FILE] [--set section.key=value]

The built-in beam occupies x in [0, L], y in [-t/2, t/2], clamped at x = 0; the tip load P
(N per unit width, acting in -y) is a uniform shear traction P/t on the end face x = L (the
mesh's ``interface`` group). With ``--mesh FILE`` a user's gmsh mesh is used instead: its
``clamped`` group is held and its ``interface`` group carries the load P spread uniformly over
it; the tip watch-point is then the centroid of the interface nodes.

References (I = t^3/12 per unit width, A = t, E' = E in plane stress, E/(1-nu^2) in plane strain):

    static tip deflection   delta = P L^3 / (3 E' I)           (+ P L / (kappa G A), Timoshenko)
    first frequency         f1 = (1.8751^2 / 2 pi) sqrt(E' I / (rho A L^4))

Free vibration: the beam is released from the static tip-load shape (load removed, consistent
initial acceleration), integrated for ``periods`` reference periods with dt = T1 /
``steps_per_period``; the period is the mean spacing of the zero crossings of the tip
displacement (a least-squares line through the crossing times).

Defaults (``[cantilever]`` and ``[structure]`` of ``--config``, or the flags): L = 1 m, t = 0.05 m,
steel-like E, the P2 mesh of ``meshes/beam.py``; ``--dt``, ``--t-end``, ``--periods``,
``--scheme``, ``--rho-inf`` and ``--max-steps`` act in ``--mode free`` only (refused elsewhere).

Outputs (``--output-dir``, default ``results/cantilever``): ``config.toml``, ``summary.json``
(``tip_deflection`` and its error against the reference, ``first_frequency_hz`` and its error,
``energy_drift_rel``), the free vibration's tip series and plots, the convergence table.

Exit codes: 0 completed; 1 summary.json could not be written; 2 bad input or mesh, before
anything runs.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from workflows import runner
from workflows.config import (ConfigError, apply_overrides, load_sections, merge, read_toml)
from workflows.output import RunOutput
from workflows.scene import Workflow

BEAM_DEFAULTS = {"E": 2.0e11, "nu": 0.3, "rho": 7800.0, "plane": "stress"}   # steel


@dataclass(frozen=True)
class CantileverConfig:
    mode: Literal["static", "free", "convergence"] = "static"
    length: float = 1.0                 # L [m]
    thickness: float = 0.05             # t [m] (L/t = 20)
    tip_load: float = 1000.0            # P [N per unit width], in -y
    size: float = 0.0125                # element size [m] of the built-in mesh
    mesh: str = ""                      # a user's .msh instead of the built-in beam
    dt: float = 0.0                     # 0: T1 / steps_per_period
    steps_per_period: int = 100
    periods: float = 10.0
    t_end: float = 0.0                  # 0: periods * T1
    max_steps: int = 0                  # 0: no limit
    xdmf_every: int = 10                # XDMF snapshot every n steps (0: first and last only)
    sizes: tuple[float, ...] = (0.05, 0.025, 0.0125, 0.00625)   # convergence mode

    def __post_init__(self):
        for key in ("length", "thickness", "size"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"cantilever.{key} = {getattr(self, key)!r}: must be > 0 [m]")
        for key in ("dt", "t_end"):
            if getattr(self, key) < 0:
                raise ConfigError(f"cantilever.{key} = {getattr(self, key)!r}: must be > 0 (0: automatic)")
        if self.steps_per_period < 8:
            raise ConfigError(f"cantilever.steps_per_period = {self.steps_per_period}: need >= 8")
        if not self.periods > 0:
            raise ConfigError(f"cantilever.periods = {self.periods!r}: must be > 0")
        if self.max_steps < 0 or self.xdmf_every < 0:
            raise ConfigError("cantilever.max_steps and cantilever.xdmf_every must be >= 0")
        if not self.sizes or min(self.sizes) <= 0:
            raise ConfigError(f"cantilever.sizes = {list(self.sizes)}: positive element sizes")


def references(scfg, ccfg) -> dict:
    """Euler–Bernoulli (and Timoshenko) references per unit width."""
    E, nu, rho = scfg.E, scfg.nu, scfg.rho
    plane = "stress" if scfg.plane in ("stress",) else "strain"
    E_eff = E if plane == "stress" else E / (1.0 - nu ** 2)
    L, t, P = ccfg.length, ccfg.thickness, ccfg.tip_load
    I, A = t ** 3 / 12.0, t
    delta = P * L ** 3 / (3.0 * E_eff * I)
    G = E / (2.0 * (1.0 + nu))
    f1 = 1.8751040687 ** 2 / (2.0 * math.pi) * math.sqrt(E_eff * I / (rho * A * L ** 4))
    return {"E_effective": E_eff, "tip_deflection_ref": delta,
            "tip_deflection_timoshenko": delta + P * L / (5.0 / 6.0 * G * A),
            "first_frequency_ref_hz": f1, "period_ref_s": 1.0 / f1, "slenderness": L / t}


def tip_deflection_curve(x, scfg, ccfg):
    """Euler–Bernoulli deflection w(x) = P x^2 (3L - x) / (6 E' I) (positive downward)."""
    ref = references(scfg, ccfg)
    I = ccfg.thickness ** 3 / 12.0
    return ccfg.tip_load * x ** 2 * (3 * ccfg.length - x) / (6.0 * ref["E_effective"] * I)


def period_from_crossings(t: np.ndarray, y: np.ndarray) -> float | None:
    """Period from the zero crossings of y(t) (linear interpolation, least-squares spacing)."""
    y = np.asarray(y) - 0.0
    i = np.flatnonzero(np.sign(y[:-1]) * np.sign(y[1:]) < 0)
    if len(i) < 3:
        return None
    tc = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    half = np.polyfit(np.arange(len(tc)), tc, 1)[0]
    return 2.0 * half


def _make_solver(scfg, ccfg, out_dir: Path, size: float | None = None, comm=None):
    from mpi4py import MPI
    from meshes import beam
    from structure.solver import ElasticSolver
    comm = comm or MPI.COMM_WORLD
    ref = references(scfg, ccfg)
    if ccfg.mesh:
        mesh_file = Path(ccfg.mesh)
    else:
        mesh_file = out_dir / f"beam_{size or ccfg.size:g}.msh"
        if comm.rank == 0:
            beam.build(mesh_file, size=size or ccfg.size, length=ccfg.length, thickness=ccfg.thickness)
        comm.barrier()
    dt = ccfg.dt or ref["period_ref_s"] / ccfg.steps_per_period
    s = ElasticSolver(scfg, mesh_file, dt=dt, comm=comm)
    # the tip load P spread uniformly over the interface: traction P/|Gamma| in -y
    q = ccfg.tip_load / s.interface_measure()

    def tip_traction(x, t):
        tr = np.zeros((s.gdim, x.shape[1]))
        tr[1] = -q
        return tr
    s.set_traction(tip_traction)
    nodes, _ = s.interface()
    if ccfg.mesh:
        watch = {"tip": nodes.mean(axis=0)}
    else:
        watch = {"tip": np.array([ccfg.length, 0.0]), "mid": np.array([ccfg.length / 2, 0.0])}
    return s, watch


def run(scfg, ccfg, out: RunOutput) -> dict:
    """Run the configured mode; write the outputs; return the summary."""
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    root = comm.rank == 0
    wall0 = time.perf_counter()
    ref = references(scfg, ccfg)
    warnings = []
    if ref["slenderness"] < 20:
        warnings.append(f"L/t = {ref['slenderness']:.3g} < 20: Euler–Bernoulli is not accurate to 1 %")
    if scfg.plane == "3d":
        raise ConfigError("structure.plane = '3d': the cantilever workflow is 2-D (plane stress or strain)")
    summary = {"mode": ccfg.mode, **ref}
    if ccfg.mode == "convergence":
        return _convergence(scfg, ccfg, out, summary, warnings, wall0)

    s, watch = _make_solver(scfg, ccfg, out.dir)
    names = list(watch)
    pts = np.array([watch[n] for n in names])
    cols = ["t"] + [f"{n}_{c}" for n in names for c in ("ux", "uy", "uz")[:s.gdim]]
    wts = out.timeseries("watch.csv", cols, "watch-point displacements [m]; t [s]") if root else None
    ets = out.timeseries("energy.csv", ["t", "kinetic", "strain", "work", "total"],
                         "energies per unit width [J/m]; work = work of the interface loads") if root else None

    def record():
        u = s.point_displacement(pts)
        e = s.energies()
        if root:
            wts.append([s.t, *u.ravel()])
            ets.append([s.t, e["kinetic"], e["strain"], e["work"], e["total"]])
        return u, e

    s.solve_static()
    xdmf = out.path("structure.xdmf")
    s.write_xdmf(xdmf)
    u0, e0 = record()
    tip_uy = float(u0[0, 1])
    summary.update({"tip_deflection": -tip_uy, "tip_uy": tip_uy,
                    "tip_deflection_rel_error": -tip_uy / ref["tip_deflection_ref"] - 1.0,
                    "tip_deflection_timoshenko_rel_error": -tip_uy / ref["tip_deflection_timoshenko"] - 1.0,
                    "dofs": s.ndofs, "dt": s.dt, "scheme": scfg.scheme})
    steps, step_time, first_f = 0, 0.0, None
    if ccfg.mode == "free":
        steps, step_time, first_f = _free_vibration(s, ccfg, ref, e0, record, xdmf, wts, summary,
                                                    warnings)
    s.finalize()
    summary.update({
        "first_frequency_hz": first_f,
        "first_frequency_rel_error": (first_f / ref["first_frequency_ref_hz"] - 1.0) if first_f else None,
        "steps": steps, "wall_time_s": time.perf_counter() - wall0,
        "ms_per_step": 1e3 * step_time / steps if steps else None,
        "setup_timings_s": s.timings, "warnings": warnings})
    if root:
        summary["summary_written"] = out.save_summary(summary, s.t)
        out.close()
        _plots(out, scfg, ccfg, s, summary)
    return summary


def _free_vibration(s, ccfg, ref, e0, record, xdmf, wts, summary, warnings):
    """Release the loaded beam (a_0 = M^-1 (0 - K u_0)) and let it vibrate; record each step.
    Returns (steps, seconds in the steps, first frequency [Hz] or None); ``summary`` gains the
    energy drift, the end time and the periods run."""
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    s.set_traction(None)
    s.equilibrate()
    t_end = ccfg.t_end or ccfg.periods * ref["period_ref_s"]
    nsteps = int(math.ceil(t_end / s.dt - 1e-9))
    if ccfg.max_steps:
        nsteps = min(nsteps, ccfg.max_steps)
    E0 = e0["strain"]
    tot0 = s.energies()["total"]
    drift, steps, step_time, first_f = 0.0, 0, 0.0, None
    for k in range(nsteps):
        t1 = time.perf_counter()
        s.advance()
        step_time += time.perf_counter() - t1
        steps += 1
        _, e = record()
        drift = max(drift, abs(e["total"] - tot0) / E0)
        if not math.isfinite(e["total"]):
            warnings.append(f"diverged at step {steps}")
            break
        if (ccfg.xdmf_every and steps % ccfg.xdmf_every == 0) or k == nsteps - 1:
            s.write_xdmf(xdmf)
    if comm.rank == 0:
        w = wts.array()
        T = period_from_crossings(w[:, 0], w[:, 2])
        first_f = 1.0 / T if T else None
        if first_f is None:
            warnings.append("fewer than 3 zero crossings of the tip displacement: no frequency")
    first_f = comm.bcast(first_f, root=0)
    summary.update({"energy_drift_rel": drift, "t_end": s.t, "periods_run": s.t / ref["period_ref_s"]})
    return steps, step_time, first_f


def _convergence(scfg, ccfg, out, summary, warnings, wall0) -> dict:
    """Static tip deflection for each element size: a table (CSV and Markdown)."""
    from mpi4py import MPI
    root = MPI.COMM_WORLD.rank == 0
    rows = []
    for h in ccfg.sizes:
        s, _ = _make_solver(scfg, replace(ccfg, mesh=""), out.dir, size=h)
        s.solve_static()
        d = -float(s.point_displacement([[ccfg.length, 0.0]])[0, 1])
        rows.append({"size": h, "elements_through_thickness": max(2, math.ceil(ccfg.thickness / h - 1e-9)),
                     "dofs": s.ndofs, "tip_deflection": d,
                     "rel_error_euler_bernoulli": d / summary["tip_deflection_ref"] - 1.0,
                     "rel_error_timoshenko": d / summary["tip_deflection_timoshenko"] - 1.0})
    if root:
        keys = list(rows[0])
        with open(out.path("convergence.csv"), "w") as f:
            f.write("# static tip deflection vs element size; references: Euler-Bernoulli PL^3/(3E'I), "
                    "Timoshenko + PL/(kappa G A)\n" + ",".join(keys) + "\n")
            for r in rows:
                f.write(",".join(repr(r[k]) for k in keys) + "\n")
        md = ["| h [m] | el. through t | dofs | tip deflection [m] | rel. err. EB | rel. err. Timoshenko |",
              "|---|---|---|---|---|---|"]
        md += [f"| {r['size']:g} | {r['elements_through_thickness']} | {r['dofs']} | {r['tip_deflection']:.6e} "
               f"| {r['rel_error_euler_bernoulli']:+.2e} | {r['rel_error_timoshenko']:+.2e} |" for r in rows]
        out.path("convergence.md").write_text(
            f"Cantilever L = {ccfg.length} m, t = {ccfg.thickness} m, P = {ccfg.tip_load} N/m, "
            f"P{scfg.degree}, plane {scfg.plane}\n\n" + "\n".join(md) + "\n")
    summary.update({"convergence": rows, "tip_deflection": rows[-1]["tip_deflection"],
                    "tip_deflection_rel_error": rows[-1]["rel_error_euler_bernoulli"],
                    "first_frequency_hz": None, "steps": 0, "dofs": rows[-1]["dofs"],
                    "wall_time_s": time.perf_counter() - wall0, "ms_per_step": None,
                    "warnings": warnings})
    if root:
        summary["summary_written"] = out.save_summary(summary, 0.0)
    return summary


def _plots(out, scfg, ccfg, s, summary) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    w = out.series["watch.csv"].array()
    e = out.series["energy.csv"].array()
    if ccfg.mode == "free" and len(w) > 1:
        fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
        ax[0].plot(w[:, 0], w[:, 2], label="tip $u_y$")
        ax[0].set_ylabel("tip $u_y$ [m]"); ax[0].legend()
        for j, name in enumerate(["kinetic", "strain", "work", "total"], start=1):
            ax[1].plot(e[:, 0], e[:, j], label=name)
        ax[1].set_xlabel("t [s]"); ax[1].set_ylabel("energy [J/m]"); ax[1].legend()
        f = summary.get("first_frequency_hz")
        ax[0].set_title(f"free vibration: f1 = {f:.4g} Hz (ref {summary['first_frequency_ref_hz']:.4g} Hz)"
                        if f else "free vibration")
        fig.tight_layout(); fig.savefig(out.path("free_vibration.png"), dpi=100); plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot([0, ccfg.length], [0, 0], "k-", lw=0.5)
    x = np.linspace(0, ccfg.length, 41)
    ax.plot(x, tip_deflection_curve(x, scfg, ccfg), "k--", label="Euler–Bernoulli")
    ax.plot([ccfg.length], [summary["tip_deflection"]], "ro", label="FE tip")
    ax.set_xlabel("x [m]"); ax.set_ylabel("deflection [m] (downward)"); ax.legend()
    ax.set_title(f"static tip load: rel. error {summary['tip_deflection_rel_error']:+.2e}")
    fig.tight_layout(); fig.savefig(out.path("static_deflection.png"), dpi=100); plt.close(fig)


def _add_args(p) -> None:
    """The cantilever's own flags (beside the shared ones: workflows.cli.add_common_args)."""
    p.add_argument("--mode", choices=("static", "free", "convergence"), default=None,
                   help="static: the tip load's deflection; free: the free vibration released "
                   "from it (first frequency, energy drift); convergence: the static deflection "
                   "over refined meshes (default: static)")
    p.add_argument("--length", type=float, default=None, help="beam length L [m]")
    p.add_argument("--thickness", type=float, default=None, help="beam thickness t [m]")
    p.add_argument("--E", type=float, default=None, help="Young's modulus [Pa]")
    p.add_argument("--nu", type=float, default=None, help="Poisson's ratio")
    p.add_argument("--rho", type=float, default=None, help="density [kg/m^3]")
    p.add_argument("--tip-load", dest="tip_load", type=float, default=None, help="P [N/m], in -y")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--plane-stress", dest="plane", action="store_const", const="stress", default=None,
                   help="2-D plane stress (a narrow beam: E' = E)")
    g.add_argument("--plane-strain", dest="plane", action="store_const", const="strain",
                   help="2-D plane strain (a wide plate: E' = E/(1 - nu^2))")
    p.add_argument("--mesh", default=None, metavar="FILE", help="a gmsh .msh with 'clamped' and 'interface' groups")
    p.add_argument("--size", type=float, default=None, help="element size [m] (same as --dx)")
    p.add_argument("--degree", type=int, default=None, help="Lagrange degree (1 or 2)")
    p.add_argument("--periods", type=float, default=None, help="free vibration: reference periods to run")
    p.add_argument("--scheme", choices=("newmark", "generalized-alpha"), default=None,
                   help="free vibration's time integration: Newmark's average acceleration "
                   "(energy-conserving) or generalized-alpha (damps the highest frequencies)")
    p.add_argument("--rho-inf", dest="rho_inf", type=float, default=None,
                   help="generalized-alpha: spectral radius at infinite frequency, 0..1")


#: flags that only the free vibration uses (refused in the other modes: they would do nothing)
FREE_ONLY = ("dt", "t_end", "periods", "scheme", "rho_inf", "max_steps")


def check_mode_flags(args, mode: str) -> None:
    """Refuse flags that do nothing in ``mode`` (ConfigError naming them)."""
    if mode == "free":
        return
    given = [k for k in FREE_ONLY if getattr(args, k, None) is not None]
    if given:
        raise ConfigError(f"--mode {mode}: {', '.join('--' + k.replace('_', '-') for k in given)} "
                          f"only act in --mode free (a static solve has no time step)")


def _sections(args) -> dict:
    """``[structure]`` and ``[cantilever]``: the beam's defaults <- ``--config`` <- the flags <-
    ``--set``."""
    data = {"structure": dict(BEAM_DEFAULTS), "cantilever": {}}
    if args.config:
        data = merge(data, read_toml(args.config))
    st, cl = data.setdefault("structure", {}), data.setdefault("cantilever", {})
    for k in ("E", "nu", "rho", "plane", "degree", "scheme", "rho_inf"):
        if getattr(args, k) is not None:
            st[k] = getattr(args, k)
    size = args.size if args.size is not None else args.dx
    for k, v in (("mode", args.mode), ("length", args.length), ("thickness", args.thickness),
                 ("tip_load", args.tip_load), ("mesh", args.mesh), ("size", size), ("dt", args.dt),
                 ("t_end", args.t_end), ("periods", args.periods), ("max_steps", args.max_steps)):
        if v is not None:
            cl[k] = v
    apply_overrides(data, args.overrides)
    from structure.config import StructureConfig
    sections = load_sections({"structure": StructureConfig, "cantilever": CantileverConfig}, data)
    check_mode_flags(args, sections["cantilever"].mode)
    return sections


def _run(wf, sections, setup, args, restart) -> int:
    """The cantilever's run on the one runner: its mesh checked, config.toml, the mode's run,
    its main lines printed (rank 0); the exit code."""
    from mpi4py import MPI
    from structure.mesh import check_mesh
    scfg, ccfg = sections["structure"], sections["cantilever"]
    if ccfg.mesh:
        check_mesh(ccfg.mesh)            # missing file, tags, dimension: before anything runs
    out = RunOutput(args.output_dir)
    out.write_config({"structure": scfg, "cantilever": ccfg})
    summary = run(scfg, ccfg, out)
    if MPI.COMM_WORLD.rank == 0:
        keys = ("tip_deflection", "tip_deflection_ref", "tip_deflection_rel_error", "first_frequency_hz",
                "first_frequency_ref_hz", "first_frequency_rel_error", "energy_drift_rel", "steps", "ms_per_step")
        for k in keys:
            if summary.get(k) is not None:
                print(f"{k:28s} {summary[k]:.6g}")
        print(f"outputs in {args.output_dir}")
    return 0 if summary.pop("summary_written", True) else 1


WORKFLOW = Workflow(name="cantilever", module="workflows.cantilever", doc=__doc__,
                    scene_cls=CantileverConfig, setup=None, fluid=False, add_args=_add_args,
                    sections=_sections, run=_run)


def main(argv=None) -> int:
    return runner.main(WORKFLOW, argv)


if __name__ == "__main__":
    sys.exit(main())
