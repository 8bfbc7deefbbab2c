"""Coupling schemes: fluid-only, one-way, serial-explicit and serial-implicit (its accelerations,
Aitken, IQN-ILS, IQN-IMVJ, and their fallback chain: :mod:`coupling.acceleration`).

One call of :meth:`Scheme.advance` is one coupling window of ``window`` fluid steps (the
structure sub-cycled ``subcycle`` times). Per window, as in preCICE::

    checkpoint (implicit)  ->  fluid solve with the wall's displacement guess  ->  write forces
    ->  solid advance      ->  read displacement  ->  restore and iterate, or accept  ->  report

Forces handed to the solid are the fluid forces averaged over the window, mapped conservatively;
the fluid's wall follows the mapped (consistent) displacement, linearly interpolated over the
window from its accepted start to the end-of-window value (the current one for explicit).

The wall's velocity (``wall_velocity``): ``"displacement"`` (default) gives the fluid the
velocity of the wall's own move over the window, (u_p,end - u_p,start)/dt (explicit: of the jump
from the last window's place), so the particles' positions and the velocity the PPE sees agree
(geometric conservation); ``"structure"`` passes the structure's velocity, which for Newmark's
average acceleration is v_{n+1} = 2 (u_{n+1} - u_n)/dt - v_n: it carries Newmark's undamped
period-2 mode into the fluid's pressure (docs/decisions/0021).

Diagnostics per window (:class:`StepReport`): iterations, residual (relative L2 of the
displacement update), relaxation factor, the work done by the fluid on the structure at the
interface (trapezoidal in the force, matching Newmark's energy identity) and the solid's own
reported energy, so the interface energy balance can be checked.
"""
from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections import deque
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np

from . import acceleration
from .config import CouplingConfig
from .mapping import NearestSurfaceMap
from .protocol import CouplingError

__all__ = ["StepReport", "Scheme", "FluidOnly", "OneWay", "SerialExplicit", "SerialImplicit",
           "make_scheme", "CouplingError", "CouplingWarning"]


class CouplingWarning(UserWarning):
    pass


@dataclasses.dataclass
class StepReport:
    step: int                  # window number, from 1
    t: float                   # time at the end of the window
    iterations: int            # fluid+solid solves in this window
    residual: float            # relative L2 of the last displacement update (0 if not iterated)
    converged: bool
    omega: float               # last relaxation factor used (1 for explicit)
    work: float                # interface work of the fluid on the solid in this window
    interface_work: float      # cumulative
    solid_energy: float        # solid kinetic + strain + dissipated - gravity work (nan: none)
    solid_work: float          # the solid's own count of the work of the applied forces (nan)
    force_total: tuple         # total force on the interface (sum over points), per component
    max_displacement: float    # max |u| over the interface nodes
    remapped: bool
    wall_s: float


#: ``convergence_measure = "increment"``: |u - u_n| floored at this fraction of |u|
INCREMENT_FLOOR = 1e-3


def _norm(a: np.ndarray) -> float:
    return float(np.sqrt(np.sum(a * a)))


class Scheme:
    """Base: the window loop and diagnostics. Subclasses choose the iteration."""

    name = "none"
    two_way = False
    uses_solid = True

    def __init__(self, cfg: CouplingConfig, fluid, solid=None, mapping: NearestSurfaceMap | None = None,
                 *, dt: float | None = None, dx: float | None = None, recorder=None,
                 on_window: Callable[["Scheme", StepReport], None] | None = None):
        self.cfg, self.fluid, self.solid = cfg, fluid, solid
        self.dt = float(dt if dt is not None else getattr(fluid, "dt"))
        if not (self.dt > 0.0 and math.isfinite(self.dt)):
            raise CouplingError(f"fluid time step dt = {self.dt!r} must be > 0")
        self.dx = dx if dx is not None else getattr(fluid, "dx", None)
        self.recorder, self.on_window = recorder, on_window
        self.window_dt = self.dt * cfg.window
        self.dt_min = self.dt
        self.dt_changes = 0
        self.t = float(getattr(fluid, "t", 0.0) or 0.0)
        self.step_count = 0
        # the last REPORTS_KEPT windows' reports, and what the summary needs of all of them
        # (a long run's memory stays flat)
        self.reports: deque[StepReport] = deque(maxlen=self.REPORTS_KEPT)
        self.totals = dict(iterations=0, windows=0, iterations_max=0, residual_max=0.0,
                           peak_displacement=0.0)
        self.unconverged: list[int] = []
        self.interface_work = 0.0
        self.remaps = 0
        self.points = np.ascontiguousarray(fluid.interface()["points"], dtype=np.float64)
        n, dim = self.points.shape
        self.dim = dim
        self.mapping = None
        if self.uses_solid:
            if solid is None:
                raise CouplingError(f"scheme {self.name!r} needs a solid participant")
            if mapping is None:
                itf = solid.interface()
                mapping = NearestSurfaceMap(itf["nodes"], itf["facets"], self.points)
            if mapping.n_points != n:
                raise CouplingError(f"the mapping has {mapping.n_points} points but the fluid "
                                    f"interface has {n}")
            self.mapping = mapping
            m = mapping.n_nodes
            self.nodes0 = mapping.nodes.copy()
            u, v = solid.read_displacement()
            self.u = np.ascontiguousarray(u, dtype=np.float64).reshape(m, dim)
            self.v = np.ascontiguousarray(v, dtype=np.float64).reshape(m, dim)
            self.force_nodes = np.zeros((m, dim))   # force the solid's state satisfies
            # incremental mapping after re-maps: u_points = up_ref + W (u - un_ref)
            self._un_ref = np.zeros((m, dim))
            self._up_ref = np.zeros((n, dim))
            self._th_ref = np.zeros(n)
            self._rotate = bool(cfg.rotate_layers) and dim == 2
            self._fluid_rotates = self._rotate and getattr(fluid, "accepts_rotation", False)
            e = self._energies()
            self.solid_energy0 = e[0]
        self.u_points = np.zeros((n, dim))
        self.force_points = np.zeros((n, dim))

    # -- helpers ------------------------------------------------------------------------------

    def _wall(self, u: np.ndarray, v: np.ndarray | None = None):
        """Point displacement, velocity (when ``v`` is given) and rotation (None without
        ``rotate_layers``) for nodal ``u``, ``v``: the layers behind the face move with it
        (:meth:`NearestSurfaceMap.motion`), relative to the mapping's reference state."""
        du = u - self._un_ref
        if self._rotate:
            up, vp, th = self.mapping.motion(du, v)
            return self._up_ref + up, vp, self._th_ref + th
        vp = None if v is None else self.mapping.consistent(v)
        return self._up_ref + self.mapping.consistent(du), vp, None

    def _energies(self) -> tuple[float, float]:
        fn = getattr(self.solid, "energies", None)
        if fn is None:
            return math.nan, math.nan
        e = fn()
        # mechanical energy + what damping took - what gravity gave: changes only by interface work
        mech = (float(e.get("kinetic", 0.0)) + float(e.get("strain", 0.0))
                + float(e.get("dissipated", 0.0)) - float(e.get("work_gravity", 0.0)))
        return mech, float(e.get("work", math.nan))

    def _fluid_window(self, up_start, up_end, vp, th_start=None, th_end=None) -> np.ndarray:
        """``window`` fluid steps; the wall moves linearly from up_start to up_end (and turns
        from th_start to th_end). Returns the window-averaged point forces."""
        k = self.cfg.window
        acc = np.zeros_like(self.force_points)
        for j in range(1, k + 1):
            if up_end is not None:
                uj = up_end if j == k else up_start + (j / k) * (up_end - up_start)
                if self._fluid_rotates and th_end is not None:
                    thj = th_end if j == k else th_start + (j / k) * (th_end - th_start)
                    self.fluid.write_displacement(uj, vp, rotation=thj)
                else:
                    self.fluid.write_displacement(uj, vp)
            self.fluid.advance(self.dt)
            acc += np.asarray(self.fluid.read_force(), dtype=np.float64)
        return acc / k if k > 1 else acc

    def _solid_window(self, F_nodes) -> tuple[np.ndarray, np.ndarray, float]:
        """Write the forces, advance the solid ``subcycle`` times; returns (u, v, work)."""
        s = self.cfg.subcycle
        dts = self.window_dt / s
        self.solid.write_force(F_nodes)
        u_prev, F_prev, work = self.u, self.force_nodes, 0.0
        for _ in range(s):
            self.solid.advance(dts)
            u, v = self.solid.read_displacement()
            u = np.ascontiguousarray(u, dtype=np.float64)
            work += float(np.sum(0.5 * (F_prev + F_nodes) * (u - u_prev)))
            u_prev, F_prev = u, F_nodes
        return u, np.ascontiguousarray(v, dtype=np.float64), work

    def _maybe_remap(self) -> bool:
        if self.mapping is None or not self.dx or self.cfg.remap_fraction <= 0:
            return False
        moved = float(np.max(np.abs(self.u - self._un_ref))) if self.u.size else 0.0
        if moved <= self.cfg.remap_fraction * self.dx:
            return False
        up_now, _, th_now = self._wall(self.u)   # where the points are with the accepted u
        self.mapping.update(nodes=self.nodes0 + self.u, points=self.points + up_now)
        if th_now is not None:
            self._th_ref = th_now
        self._un_ref = self.u.copy()
        self._up_ref = up_now
        self.remaps += 1
        return True

    # -- the window ---------------------------------------------------------------------------

    def _iterate(self) -> tuple[int, float, bool, float, float]:
        """Solve one window; set self.u, self.v, self.force_points, self.force_nodes."""
        raise NotImplementedError

    def _choose_dt(self) -> None:
        """A fluid that adapts its step (``next_dt``) sets the window's dt for both sides."""
        nd = getattr(self.fluid, "next_dt", None)
        if nd is None:
            return
        dt = float(nd())
        if not (dt > 0.0 and math.isfinite(dt)):
            raise CouplingError(f"the fluid asks for a time step dt = {dt!r}")
        if dt != self.dt:
            self.dt = dt
            self.window_dt = dt * self.cfg.window
            self.dt_changes += 1
        self.dt_min = min(self.dt_min, dt)

    def advance(self) -> StepReport:
        t0 = time.perf_counter()
        self._choose_dt()
        it, res, conv, omega, work = self._iterate()
        self.step_count += 1
        self.t += self.window_dt
        self.interface_work += work
        if not conv:
            self.unconverged.append(self.step_count)
        remapped = self._maybe_remap() if self.two_way else False
        if self.recorder is not None:
            self.recorder.record(self.t, self.force_points)
        if self.uses_solid:
            e, w = self._energies()
            umax = float(np.max(np.sqrt(np.sum(self.u * self.u, axis=1)))) if self.u.size else 0.0
        else:
            e, w, umax = math.nan, math.nan, 0.0
        rep = StepReport(self.step_count, self.t, it, res, conv, omega, work, self.interface_work,
                         e, w, tuple(float(x) for x in self.force_points.sum(axis=0)), umax,
                         remapped, time.perf_counter() - t0)
        self.reports.append(rep)
        tot = self.totals
        tot["iterations"] += rep.iterations
        tot["windows"] += 1
        tot["iterations_max"] = max(tot["iterations_max"], rep.iterations)
        tot["residual_max"] = max(tot["residual_max"], rep.residual)
        tot["peak_displacement"] = max(tot["peak_displacement"], rep.max_displacement)
        if self.on_window is not None:
            self.on_window(self, rep)
        return rep

    def run(self, t_end: float | None = None, windows: int | None = None) -> list[StepReport]:
        """Advance until ``t_end`` (to within half a window) or for ``windows`` windows."""
        if t_end is None and windows is None:
            raise ValueError("run: give t_end or windows")
        out = []
        n = 0
        while True:
            if windows is not None and n >= windows:
                break
            if t_end is not None and self.t + 0.5 * self.window_dt > t_end:
                break
            out.append(self.advance())
            n += 1
        return out

    #: what a checkpoint keeps of a scheme (``checkpoint``/``restore``)
    CHECKPOINT = ("dt", "window_dt", "dt_min", "dt_changes", "t", "step_count", "reports",
                  "totals", "unconverged", "interface_work", "remaps", "u_points", "force_points")
    #: window reports kept in memory (the summary's totals cover all windows)
    REPORTS_KEPT = 1000
    CHECKPOINT_SOLID = ("u", "v", "force_nodes", "_un_ref", "_up_ref", "_th_ref", "solid_energy0")

    def checkpoint(self) -> dict:
        """The scheme's history for a restart: time, reports, the accepted interface values,
        the mapping's reference state (the solvers' states are their own)."""
        import copy
        d = {k: copy.deepcopy(getattr(self, k))
             for k in self.CHECKPOINT + (self.CHECKPOINT_SOLID if self.uses_solid else ())}
        if self.mapping is not None:
            d["mapping"] = (self.mapping.nodes.copy(), self.mapping.points.copy())
        return d

    def restore(self, d: dict) -> None:
        d = dict(d)
        m = d.pop("mapping", None)
        reports = list(d.pop("reports", []))
        if "totals" not in d:      # a checkpoint written before the totals: all reports are in it
            d["totals"] = dict(iterations=sum(r.iterations for r in reports), windows=len(reports),
                               iterations_max=max((r.iterations for r in reports), default=0),
                               residual_max=max((r.residual for r in reports), default=0.0),
                               peak_displacement=max((r.max_displacement for r in reports),
                                                     default=0.0))
        self.reports = deque(reports, maxlen=self.REPORTS_KEPT)
        for k, v in d.items():
            setattr(self, k, v)
        if m is not None and self.remaps:
            self.mapping.update(nodes=m[0], points=m[1])

    def summary(self) -> dict[str, Any]:
        """Numbers for summary.json: iterations per window, residuals, energy balance."""
        tot = self.totals
        d: dict[str, Any] = {
            "scheme": self.name, "windows": self.step_count, "window": self.cfg.window,
            "subcycle": self.cfg.subcycle,
            "iterations_mean": tot["iterations"] / tot["windows"] if tot["windows"] else 0.0,
            "iterations_max": int(tot["iterations_max"]),
            "residual_max": float(tot["residual_max"]),
            "unconverged_windows": len(self.unconverged),
            "unconverged_first": self.unconverged[:10],
            "remaps": self.remaps,
            "dt_min": self.dt_min, "dt_last": self.dt, "dt_changes": self.dt_changes,
        }
        if self.uses_solid:
            e = self.reports[-1].solid_energy if self.reports else self.solid_energy0
            de = e - self.solid_energy0
            d.update({
                "interface_work": self.interface_work,
                "solid_energy_change": de,
                "solid_work": self.reports[-1].solid_work if self.reports else math.nan,
                "energy_balance_rel": (abs(de - self.interface_work)
                                       / max(abs(self.interface_work), abs(de), 1e-300)
                                       if math.isfinite(de) else math.nan),
                "peak_displacement": float(tot["peak_displacement"]),
            })
        return d

    def finalize(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
        for p in (self.fluid, self.solid):
            fn = getattr(p, "finalize", None) if p is not None else None
            if fn is not None:
                fn()


class FluidOnly(Scheme):
    """``scheme = "none"``: the fluid alone (forces still recorded if a recorder is given)."""

    name = "none"
    uses_solid = False

    def _iterate(self):
        self.force_points = self._fluid_window(None, None, None)
        return 1, 0.0, True, 1.0, 0.0


class OneWay(Scheme):
    """Fluid loads the structure; the fluid sees a fixed wall."""

    name = "one-way"

    def _iterate(self):
        self.force_points = self._fluid_window(None, None, None)
        F = self.mapping.conservative(self.force_points)
        self.u, self.v, work = self._solid_window(F)
        self.force_nodes = F
        return 1, 0.0, True, 1.0, work


class SerialExplicit(Scheme):
    """Staggered: fluid with the structure's current position and velocity -> forces ->
    structure step."""

    name = "serial-explicit"
    two_way = True

    def _iterate(self):
        if self.cfg.wall_velocity == "displacement":   # the wall jumped here from last window's place
            up, _, th = self._wall(self.u)
            vp = (up - self.u_points) / self.window_dt
        else:
            up, vp, th = self._wall(self.u, self.v)
        self.force_points = self._fluid_window(up, up, vp, th, th)
        self.u_points = up
        F = self.mapping.conservative(self.force_points)
        self.u, self.v, work = self._solid_window(F)
        self.force_nodes = F
        return 1, 0.0, True, 1.0, work


class SerialImplicit(Scheme):
    """Staggered with sub-iterations: the fluid solves with a guess of the end-of-window
    displacement, the solid answers; the guess is relaxed until the relative L2 change is below
    ``convergence`` or ``max_iterations`` is reached. How and why: docs/method/coupling.md; what
    each choice was measured to do: docs/decisions/.

    Convergence (``convergence_measure``): ``"increment"`` (default) |r| <= tol |u - u_n|, the
    residual against the window's own move (floored at 1e-3 |u|, so that a structure coming to
    rest, whose answers carry its solver's tolerance, still converges); ``"value"`` |r| <= tol
    |u| (preCICE's relative measure). The fluid gets the wall velocity (u - u_n)/dt and an
    incompressible fluid answers an error e in it with a pressure ~ rho L e/dt: against |u| an
    error tol |u| in the wall's place gives a pressure error that grows as 1/dt^2.

    The first guess of a window extrapolates the accepted displacements (``extrapolation_order``:
    0 the last one; 1 moved on by the last window's increment, preCICE's first order; 2, the
    default, quadratic: the rate of the last two windows' increments and its change, all scaled
    to the window's dt).

    The next guess of each iteration is the acceleration's (``acceleration``, on the fixed point
    u = H(x): x the displacement guess, H one fluid + solid solve, r = H(x) - x): constant
    relaxation, Aitken, IQN-ILS or IQN-IMVJ, each a class of :mod:`coupling.acceleration`, and
    the chain IQN-IMVJ -> IQN-ILS -> Aitken they fall back along (``FALLBACK``) when a step
    raises the residual or is longer than ``QN_STEP_LIMIT`` |r| (``iqn_fallbacks``,
    ``imvj_restarts``, ``qn_step_rejects``). With a quasi-Newton acceleration H must be a
    function of x alone: the wall's velocity follows the guess by Newmark's rule
    v = 2 (x - u_n)/dt - v_n, and with ``wall_velocity = "structure"`` the first guess is
    u_n + dt v_n. IQN-IMVJ's dense Jacobian is allowed up to ``IMVJ_MAX_DOFS`` interface
    unknowns. The library default stays ``aitken``; the gate takes ``iqn-imvj``, the sabo scene
    ``iqn-ils``.
    """

    name = "serial-implicit"
    two_way = True
    IMVJ_MAX_DOFS = 6000  # IQN-IMVJ's dense Jacobian: 6000^2 doubles = 288 MB
    # (coupling.acceleration's, named here as before: the secant filter, the step bound)
    iqn_filter = acceleration.IQN_FILTER
    QN_STEP_LIMIT = acceleration.QN_STEP_LIMIT

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        if self.cfg.acceleration == "iqn-imvj" and self.u.size > self.IMVJ_MAX_DOFS:
            raise CouplingError(
                f"coupling.acceleration = \"iqn-imvj\" keeps a dense {self.u.size} x {self.u.size} "
                f"Jacobian of the interface ({self.u.shape[0]} nodes x {self.dim}), above its "
                f"limit of {self.IMVJ_MAX_DOFS} unknowns: use \"iqn-ils\" for this mesh")
        self.iteration_log: list[list[float]] = []   # residuals per window
        self.acceleration = acceleration.Chain(self.cfg)   # the next guesses and their memory
        self._du_last, self._dt_last = None, None     # the last window's increment (extrapolation)
        self._du_prev, self._dt_prev = None, None     # the one before (second order)

    iqn_fallbacks = property(lambda self: self.acceleration.counters()["iqn_fallbacks"],
                             doc="IQN-ILS windows finished by Aitken")
    imvj_restarts = property(lambda self: self.acceleration.counters()["imvj_restarts"],
                             doc="IQN-IMVJ windows that dropped their Jacobian")
    qn_step_rejects = property(lambda self: self.acceleration.counters()["qn_step_rejects"],
                               doc="quasi-Newton steps past QN_STEP_LIMIT")

    CHECKPOINT = Scheme.CHECKPOINT + (
        "iteration_log", "_du_last", "_dt_last", "_du_prev", "_dt_prev")

    def checkpoint(self) -> dict:
        d = super().checkpoint()
        d["acceleration"] = self.acceleration.checkpoint()
        return d

    def restore(self, d: dict) -> None:
        d = dict(d)
        acc = d.pop("acceleration", None)
        if acc is None:       # a checkpoint with the accelerations' state among the scheme's
            acc = {k.lstrip("_"): d.pop(k) for k in list(d)
                   if k.lstrip("_") in acceleration.Chain.STATE}
        super().restore(d)
        self.acceleration.restore(acc)

    def summary(self):
        d = super().summary()
        d.update(self.acceleration.summary())
        return d

    def _iterate(self):
        """One window, as preCICE structures it: checkpoint and first guess; then solve (the
        fluid with the guessed wall, the solid with the mapped forces), measure the residual,
        stop if converged (or at ``max_iterations``), else take the acceleration's next guess
        and restore; then accept (or refuse: ``on_no_convergence``)."""
        cfg = self.cfg
        w = self._start_window()
        res, log = math.inf, []
        for k in range(1, cfg.max_iterations + 1):
            u, v, work, Fp, F, up = self._solve(w)
            r = u - w.ug
            nr = _norm(r)
            res = self._residual(nr, u, w.u0)
            log.append(res)
            if res <= cfg.convergence or not math.isfinite(res) or k == cfg.max_iterations:
                break
            w.ug = self.acceleration.next_guess(w.ug, r, u, log)
            w.vg = self._velocity_guess(w, u, v)
            self.fluid.load_state(w.cp_fluid)      # restore
            self.solid.load_state(w.cp_solid)
            self.u, self.force_nodes = w.u0, w.F0_nodes
        return self._accept(w, k, res, log, u, v, work, Fp, F, up)

    def _start_window(self) -> SimpleNamespace:
        """The window's checkpoint (both participants, the interface's state) and its first
        guess: the last accepted displacement, extrapolated (``extrapolation_order``; with
        ``wall_velocity = "structure"`` and a quasi-Newton acceleration, moved on at its
        velocity); the acceleration's start of the window."""
        cfg = self.cfg
        qn = self.acceleration.quasi_newton
        w = SimpleNamespace(cp_fluid=self.fluid.save_state(), cp_solid=self.solid.save_state(),
                            u0=self.u, v0=self.v, F0_nodes=self.force_nodes)
        w.up0, _, w.th0 = self._wall(w.u0)
        ug, vg = self.u.copy(), self.v.copy()    # guess: the last accepted values
        if qn and cfg.wall_velocity == "structure":
            ug = ug + self.window_dt * vg        # ... moved on at their velocity (consistent
            #                                      with vg(ug) below: vg = v0 here)
        elif cfg.extrapolation_order >= 1 and self._du_last is not None:
            # ... moved on by the last window's increment (preCICE's first-order extrapolation,
            # on displacements alone: Newmark's v carries a period-2 mode), scaled to this dt;
            # second order adds the change of that rate over the last two windows
            dt, rate = self.window_dt, self._du_last / self._dt_last
            if cfg.extrapolation_order == 2 and self._du_prev is not None:
                rate_prev = self._du_prev / self._dt_prev
                acc = (rate - rate_prev) / (0.5 * (self._dt_last + self._dt_prev))
                ug = ug + dt * (rate + 0.5 * (dt + self._dt_last) * acc)
            else:
                ug = ug + dt * rate
        w.ug, w.vg = ug, vg
        self.acceleration.start_window(self.window_dt)
        return w

    def _velocity_guess(self, w, u, v):
        """The wall's velocity for the guess w.ug: with a quasi-Newton acceleration a function
        of the guess alone (Newmark's trapezoidal rule from the window's start, so that the
        kept secants stay of one map H, after a fallback too); else the answer's velocity
        corrected with Newmark's sensitivity dv/du = 2/dt (the correction vanishes at
        convergence)."""
        if self.acceleration.quasi_newton:
            return (2.0 / self.window_dt) * (w.ug - w.u0) - w.v0
        return v + (2.0 / self.window_dt) * (w.ug - u)

    def _solve(self, w):
        """The fluid over the window with the guessed wall (its velocity from the guess, or
        the guessed velocity), its forces mapped conservatively, the solid under them."""
        if self.cfg.wall_velocity == "displacement":
            up, _, th = self._wall(w.ug)
            vp = (up - w.up0) / self.window_dt
        else:
            up, vp, th = self._wall(w.ug, w.vg)
        Fp = self._fluid_window(w.up0, up, vp, w.th0, th)
        F = self.mapping.conservative(Fp)
        u, v, work = self._solid_window(F)
        return u, v, work, Fp, F, up

    def _residual(self, nr: float, u, u0) -> float:
        """|r| relative to the window's move (``increment``) or to |u| (``value``)."""
        if self.cfg.convergence_measure == "increment":
            # against the window's move: the fluid sees the wall's velocity (u - u_n)/dt,
            # and its pressure answers an error in that velocity as 1/dt
            # (floored at 1e-3 |u|: a structure at rest answers to its own solver
            # tolerance, and the correction cannot shrink below that)
            nu = max(_norm(u - u0), INCREMENT_FLOOR * _norm(u))
            return 0.0 if nr == 0.0 else (nr / nu if nu > 0.0 else 1.0)
        nu = _norm(u)
        return 0.0 if nr == 0.0 else (nr / nu if nu > 0.0 else math.inf)

    def _accept(self, w, k, res, log, u, v, work, Fp, F, up):
        """The window's last answer accepted: the acceleration's memory for the next windows
        (:meth:`acceleration.Chain.end_window`), the increments, and the state; an unconverged
        window stops the run or warns (``on_no_convergence``)."""
        cfg = self.cfg
        conv = res <= cfg.convergence
        self.iteration_log.append(log)
        self.acceleration.end_window(conv)
        self._du_prev, self._dt_prev = self._du_last, self._dt_last
        self._du_last, self._dt_last = u - w.u0, self.window_dt
        self.u, self.v, self.force_nodes = u, v, F
        self.force_points, self.u_points = Fp, up
        if not conv:
            msg = (f"serial-implicit: window {self.step_count + 1} (t = {self.t + self.window_dt:.6g} s) "
                   f"did not converge in {k} iterations: residual {res:.3e} > {cfg.convergence:.1e}")
            if cfg.on_no_convergence == "stop" or not math.isfinite(res):
                raise CouplingError(msg + ("" if math.isfinite(res) else " (diverged)"))
            warnings.warn(msg + "; continuing (coupling.on_no_convergence = \"continue\")",
                          CouplingWarning, stacklevel=4)
        return k, res, conv, self.acceleration.omega, work


_SCHEMES = {"none": FluidOnly, "one-way": OneWay, "serial-explicit": SerialExplicit,
            "serial-implicit": SerialImplicit}


def make_scheme(cfg: CouplingConfig, fluid, solid=None, mapping: NearestSurfaceMap | None = None,
                **kw) -> Scheme:
    """The scheme named by ``cfg.scheme`` (keywords: dt, dx, recorder, on_window)."""
    return _SCHEMES[cfg.scheme](cfg, fluid, solid, mapping, **kw)
