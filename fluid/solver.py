"""SMAC-SPH incompressible SPH solver (seed eqs. 1-8): the time-stepping object.

One step (``SPHSolver.step``)::

    neighbours (cell list)             -> pairs (j, W_ij, F_ij), rows ascending
    wall pressure p_w (Adami)          <- p_n of the fluid
    predictor (3)                      u* = u_n + dt(-grad p_n/rho + nu lap u_n + g)
    free surface                       div r < threshold * d  ->  p_{n+1} = 0 there
    PPE (6)-(8)                        A p' = b, A SPD (eq. 7), b from div u* (eq. 8 or the
                                       consistent form); CG, warm start from last p':
                                       deflated IC(0) in Numba (fluid.pcg) or PETSc
    corrector (4), pressure (5)        u_{n+1} = u* - dt/rho grad p',  p_{n+1} = p_n + p'
    move                               x_{n+1} = x_n + dt u_{n+1} (+ shifting)

Moving-boundary particles (kind MOVING) take positions and velocities from outside
(``set_boundary_motion``) before a step: the wetted surface of an elastic structure. The
pressure force of the fluid on every boundary particle is ``-p * area * normal`` and
``boundary_force(name)`` sums it over a named boundary (the seed's force meter).
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
from petsc4py import PETSc

from fluid import kernels, neighbors, sph, sph2d
from fluid.pcg import DeflatedICC
from fluid.config import ConfigError, FluidConfig
from fluid.kinds import DIVERGENCE_FORMS, FLUID, MOVING

PHASES = ("neighbours", "predictor", "ppe_assembly", "ppe_solve", "corrector")


def lattice_moment(kernel, h_over_dx, dim, which="moment"):
    """M0 = -sum_j V F_ij x_ij,x^2 over a full square/cubic lattice (unit spacing): the factor by
    which the uncorrected SPH gradient of a linear field is off on a regular lattice
    (0.974 for Wendland C2 at h/dx = 1.3). The symmetric gradient is divided by it."""
    a = kernels.alpha(kernel, h_over_dx, dim)
    k = int(math.ceil(2 * h_over_dx)) + 1
    axes = np.meshgrid(*[np.arange(-k, k + 1)] * dim, indexing="ij")
    X = np.stack([ax.ravel() for ax in axes], axis=1).astype(float)
    r = np.linalg.norm(X, axis=1)
    W, F = np.array([kernels.w_and_f(kernel, ri, h_over_dx, a) for ri in r]).T
    if which == "sum":  # the kernel sum sum_j V W_ij of a full lattice (1.0105 for the default)
        return float(W.sum())
    return float(-(F * X[:, 0] ** 2).sum())


def _round_up(x: float) -> str:
    """x rounded up to one decimal, as text (a setting to suggest)."""
    return f"{math.ceil(10.0 * x - 1e-9) / 10.0:g}"


def _round_down(x: float) -> str:
    """x rounded down to two significant digits, as text (a step that keeps within a limit)."""
    e = math.floor(math.log10(x)) - 1
    return f"{math.floor(x / 10 ** e) * 10 ** e:.2g}"


PERIOD_TWO_STEPS = 10   # steps of the fluid's mean pressure kept for the divergence message


def period_two_growth(series) -> float | None:
    """The growth every two steps of a series that alternates step by step (each difference of
    the opposite sign to the one before, and the last larger than the first) over at least six
    values, ending at its last value or one or two before (the steps that blew up), else None."""
    v = np.asarray(series, dtype=float)
    for cut in (0, 1, 2):
        d = np.diff(v[:v.size - cut])
        if d.size >= 5 and np.all(d[1:] * d[:-1] < 0) and abs(d[-1]) > abs(d[0]):
            return float(abs(d[-1] / d[-3]))
    return None


class FluidDivergence(RuntimeError):
    """The fluid step diverged (NaN, PPE not converged, speed far past the expected scale)."""


@dataclass
class FluidState:
    """Everything a step changes (``save_state``/``load_state``)."""
    arrays: dict
    t: float
    step: int
    dt: float
    removed: int
    inside_removed: int = 0


class SPHSolver:
    PPE_HINTS = 32    # repeated PPE solves remembered: a coupling window of up to 32 fluid steps
    FEW_PARTICLES = 100   # fewer fluid particles than this: a warning (a scene, not a flow)
    PER_PARTICLE = ("x", "v", "p", "pc", "kind", "tag", "area", "normal", "pid", "v_prev",
                    "inside")

    def __init__(self, cfg: FluidConfig, scene: dict, domain=None):
        self.cfg = cfg
        self.dim = cfg.dim
        self.dx = cfg.dx
        self.h = cfg.h
        self.V = cfg.volume
        self.kernel = kernels.KERNELS[cfg.kernel]
        self.alpha = kernels.alpha(self.kernel, self.h, self.dim)
        self.W0 = kernels.w_and_f(self.kernel, 0.0, self.h, self.alpha)[0]
        self.w_dx = kernels.w_and_f(self.kernel, self.dx, self.h, self.alpha)[0]
        self.g = np.asarray(cfg.gravity, float)
        self.gscale = 1.0 / lattice_moment(self.kernel, self.h / self.dx, self.dim)
        self.lattice_density = lattice_moment(self.kernel, self.h / self.dx, self.dim, "sum")
        x = np.ascontiguousarray(scene["x"], float)
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ValueError(f"scene positions have shape {x.shape}; expected (n, {self.dim})")
        n = x.shape[0]
        self.boundaries = list(scene.get("boundaries", []))
        self.x = x
        self.v = np.zeros_like(x)
        self.p = np.zeros(n)
        self.pc = np.zeros(n)          # last pressure correction p' (warm start)
        self.kind = np.ascontiguousarray(scene["kind"], np.int8)
        self.tag = np.ascontiguousarray(scene["tag"], np.int32)
        self.area = np.ascontiguousarray(scene["area"], float)
        self.normal = np.ascontiguousarray(scene["normal"], float)
        self.pid = np.arange(n, dtype=np.int64)
        self._mean_p: dict[int, float] = {}
        self.v_prev = np.zeros_like(x)
        if "v" in scene:
            self.v[:] = scene["v"]
        if not np.any(self.kind == FLUID):
            raise ValueError("the scene has no fluid particles")
        if domain is None:
            lo = x.min(axis=0) - 10 * self.dx
            hi = x.max(axis=0) + 10 * self.dx
            hi[-1] = x[:, -1].max() + max(1.0, x[:, -1].ptp())  # room for splashes
            domain = (lo, hi)
        self.domain = (np.asarray(domain[0], float), np.asarray(domain[1], float))
        self.t = 0.0
        self.step_count = 0
        self.dt = cfg.dt_max if cfg.dt_mode == "adaptive" else cfg.dt
        self.removed = 0
        self.wall_guard_count = 0
        self.wall_face_count = 0   # fluid particles put back on a wall face (sph.wall_faces)
        self.inside = np.zeros(n, np.bool_)   # ever found inside a wall (sph.wall_faces)
        self.inside_removed = 0                # of those, removed from the domain since
        self.warnings: list[str] = []
        self._warned = set()
        self.timings = {k: 0.0 for k in PHASES}
        self.ppe_iterations = 0
        self.ppe_solves = 0
        self.ppe_reuses = 0       # repeated solves preconditioned by the step's last factor
        self._ppe_key = None      # (step, dt) of the last PPE solve
        self.last_ppe_iterations = 0
        self._pairs = {}
        self._buffers: dict[str, np.ndarray] = {}
        self._bidx: dict[str, np.ndarray] = {}
        self._ksp = None      # made at the first solve, when the PPE size is known
        self._ksp_pc = None
        c = cfg.ppe
        self._dicc = DeflatedICC(c.rtol, c.atol, c.max_it, c.drop_tolerance, c.max_aggregates,
                                 c.blocks)
        self._ppe_hints = {}  # step n -> (dt, p' by particle id) of the last steps solved
        self._repeated = False
        self._rep = None          # a repeated step's last sweep (_keep_sweep)
        self.partial_repeats = 0  # repeated steps whose PPE assembly swept some rows only
        self.n_surface = 0
        self._check_dt_limits(cfg.expected_speed)
        nf = int(np.count_nonzero(self.kind == FLUID))
        if nf < self.FEW_PARTICLES:
            self._warn("few-particles", f"only {nf} fluid particles at dx = {self.dx:g} m: too few "
                       f"for the flow to mean anything (a kernel support spans {2 * self.h:g} m); "
                       f"use a smaller dx")
        self._refresh_neighbours()
        self._update_wall_pressure()

    # --- set-up -----------------------------------------------------------------------------
    #: BoomerAMG settings for the PPE (2-D Laplacian-like, ~20 neighbours a row): HMIS
    #: coarsening with extended+i interpolation and one aggressive level keep the hierarchy
    #: light; set under the PPE's own prefix, only where the user has not set them.
    HYPRE_OPTIONS = {"pc_hypre_boomeramg_coarsen_type": "HMIS",
                     "pc_hypre_boomeramg_interp_type": "ext+i",
                     "pc_hypre_boomeramg_P_max": 4, "pc_hypre_boomeramg_agg_nl": 1,
                     "pc_hypre_boomeramg_strong_threshold": 0.25}

    def _pc_for(self, nrow: int) -> str:
        """The preconditioner for a PPE of ``nrow`` unknowns (``pc = "auto"``: by size, with
        10 % hysteresis around the threshold)."""
        c = self.cfg.ppe
        if c.pc != "auto":
            return c.pc
        cur = getattr(self, "_pc_kind", None)
        small = "deflated-icc" if c.ksp == "cg" else "icc"
        th = c.auto_threshold if small == "deflated-icc" else c.auto_threshold_icc
        lo, hi = 0.9 * th, 1.1 * th
        if cur == "hypre" and nrow >= lo or cur == small and nrow < hi:
            return cur
        return "hypre" if nrow >= th else small

    def _make_ksp(self, pc="icc", remember=True):
        c = self.cfg.ppe
        ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
        ksp.setOptionsPrefix(c.prefix)
        ksp.setType(c.ksp)
        ksp.getPC().setType(pc)
        set_keys = []
        if pc == "hypre":
            ksp.getPC().setHYPREType("boomeramg")
            opts = PETSc.Options()
            for k, v in self.HYPRE_OPTIONS.items():
                if not opts.hasName(c.prefix + k):
                    opts[c.prefix + k] = v
                    set_keys.append(c.prefix + k)
        ksp.setTolerances(rtol=c.rtol, atol=c.atol, max_it=c.max_it)
        ksp.setInitialGuessNonzero(c.warm_start)
        ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED if c.ksp == "cg" else
                        PETSc.KSP.NormType.DEFAULT)
        ksp.setFromOptions()  # users may override with -fluid_ppe_... options
        opts = PETSc.Options()
        for k in set_keys:    # leave the options database as it was
            opts.delValue(k)
        if remember:
            self._pc_kind = self._ksp_pc = pc
        return ksp

    def _petsc_solve(self, kind, indptr, indices, data, b, sol, keep=True):
        """Solve the PPE with PETSc's ``ksp`` and pc ``kind`` into ``sol`` (the guess); the KSP
        is kept for the next step (``keep=False``: a one-off, e.g. the Jacobi retry).
        Returns ``(reason, iterations, residual)``."""
        nrow = b.shape[0]
        A = PETSc.Mat().createAIJWithArrays((nrow, nrow), (indptr, indices, data),
                                           comm=PETSc.COMM_SELF)
        bv = PETSc.Vec().createWithArray(b, comm=PETSc.COMM_SELF)
        xv = PETSc.Vec().createWithArray(sol, comm=PETSc.COMM_SELF)
        if not keep:
            ksp = self._make_ksp(kind, remember=False)
            ksp.getPC().setType(kind)   # after setFromOptions: a -fluid_ppe_pc_type does not
        else:                           # turn the Jacobi retry into the pc that just failed
            if self._ksp is None or kind != self._ksp_pc:
                if self._ksp is not None:
                    self._ksp.destroy()
                self._ksp = self._make_ksp(kind)
            elif nrow != getattr(self, "_ksp_rows", nrow):
                self._ksp.reset()  # PETSc cannot change operator sizes in place
            self._ksp_rows = nrow
            ksp = self._ksp
        ksp.setOperators(A)
        ksp.solve(bv, xv)
        out = ksp.getConvergedReason(), ksp.getIterationNumber(), ksp.getResidualNorm()
        if not keep:
            ksp.destroy()
        A.destroy(); bv.destroy(); xv.destroy()
        return out

    def _warn(self, key, msg):
        if key not in self._warned:
            self._warned.add(key)
            self.warnings.append(msg)
            warnings.warn(msg, RuntimeWarning, stacklevel=3)

    def dt_limits(self, speed: float) -> dict:
        """CFL, viscous and body-force limits on dt for a velocity scale ``speed``."""
        lim = {}
        if speed > 0:
            lim["cfl"] = self.cfg.cfl * self.h / speed
        if self.cfg.nu > 0:
            lim["viscous"] = 0.125 * self.h ** 2 / self.cfg.nu
        gnorm = float(np.linalg.norm(self.g))
        if gnorm > 0:
            lim["force"] = 0.25 * math.sqrt(self.h / gnorm)
        return lim

    def _check_dt_limits(self, speed):
        """A fixed dt past a limit at the speed scale: refused (``fluid.dt_limit = "refuse"``,
        a ConfigError naming the step that works) or warned about."""
        if self.cfg.dt_mode != "fixed":
            return
        for name, lim in self.dt_limits(speed).items():
            if self.dt > lim:
                msg = (f"fixed dt = {self.dt:g} s breaks the {name} limit {lim:.3g} s "
                       f"(speed scale {speed:.3g} m/s, h = {self.h:.3g} m)")
                if self.cfg.dt_limit == "refuse":
                    raise ConfigError(f"fluid.dt: {msg}: use --dt {_round_down(lim)} or less, or "
                                      f"fluid.dt_mode = \"adaptive\" (fluid.dt_limit = \"warn\" "
                                      f"runs it anyway)")
                self._warn(f"dt-{name}", msg)

    # --- neighbours and reordering ----------------------------------------------------------
    #: the skin ``neighbour_skin = "auto"`` takes once steps are repeated (fraction of dx)
    AUTO_SKIN = 0.1

    def _skin(self) -> float:
        s = self.cfg.neighbour_skin
        if s == "auto":
            s = self.AUTO_SKIN if self._repeated else 0.0
        return s * self.dx

    def _refresh_neighbours(self):
        self.start, self.nbr, self.W, self.F = neighbors.build(
            self.x, self.h, self.kernel, self.alpha, self._pairs, skin=self._skin(), ids=self.pid)

    def _reorder(self):
        order = neighbors.cell_order(self.x, 2.0 * self.h)
        for name in self.PER_PARTICLE:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[order]))
        self._bidx.clear()

    def _remove_escaped(self):
        lo, hi = self.domain
        if sph.escaped(self.x, self.kind, lo, hi) == 0:
            return
        out = (self.kind == FLUID) & (np.any(self.x < lo, axis=1) | np.any(self.x > hi, axis=1)
                                      | ~np.all(np.isfinite(self.x), axis=1))
        k = int(out.sum())
        if k:
            keep = ~out
            self.inside_removed += int(self.inside[out].sum())
            for name in self.PER_PARTICLE:
                setattr(self, name, np.ascontiguousarray(getattr(self, name)[keep]))
            self.removed += k
            self._bidx.clear()

    # --- coupling surface -------------------------------------------------------------------
    def boundary_indices(self, name: str) -> np.ndarray:
        """Current array indices of boundary ``name``'s particles, in a fixed order
        (ascending original particle id), valid until the next reorder."""
        idx = self._bidx.get(name)
        if idx is None:
            if name not in self.boundaries:
                raise KeyError(f"no boundary named {name!r}; boundaries: {self.boundaries}")
            tag = self.boundaries.index(name)
            sel = np.nonzero((self.tag == tag) & (self.kind != FLUID))[0]
            idx = sel[np.argsort(self.pid[sel], kind="stable")]
            self._bidx[name] = idx
        return idx

    def boundary_positions(self, name: str) -> np.ndarray:
        return self.x[self.boundary_indices(name)].copy()

    def boundary_areas(self, name: str) -> np.ndarray:
        return self.area[self.boundary_indices(name)].copy()

    def boundary_normals(self, name: str) -> np.ndarray:
        return self.normal[self.boundary_indices(name)].copy()

    def set_boundary_motion(self, name: str, x: np.ndarray, v: np.ndarray, normals=None):
        """Positions and velocities of boundary ``name``'s particles for the next step."""
        idx = self.boundary_indices(name)
        if np.any(self.kind[idx] != MOVING):
            raise ValueError(f"boundary {name!r} is not a moving boundary")
        x = np.asarray(x, float)
        v = np.asarray(v, float)
        if x.shape != (idx.size, self.dim) or v.shape != (idx.size, self.dim):
            raise ValueError(f"boundary {name!r}: expected arrays of shape {(idx.size, self.dim)}, "
                             f"got {x.shape} and {v.shape}")
        self.x[idx] = x
        self.v[idx] = v
        if normals is not None:
            self.normal[idx] = normals

    def boundary_forces(self, name: str) -> np.ndarray:
        """Pressure force of the fluid on each particle of boundary ``name`` (n, dim):
        p * area * (outward normal of the fluid) = -p * area * normal."""
        idx = self.boundary_indices(name)
        return -(self.p[idx] * self.area[idx])[:, None] * self.normal[idx]

    def boundary_force(self, name: str) -> np.ndarray:
        """The force meter: total pressure force on boundary ``name`` (N/m in 2-D)."""
        return self.boundary_forces(name).sum(axis=0)

    # --- state --------------------------------------------------------------------------------
    def save_state(self) -> FluidState:
        return FluidState({k: getattr(self, k).copy() for k in self.PER_PARTICLE},
                          self.t, self.step_count, self.dt, self.removed, self.inside_removed)

    def load_state(self, s: FluidState, repeat: bool = False) -> None:
        """Restore a saved state. The continuation is bit-identical to the first run from it,
        unless ``repeat``: the caller (an implicit coupling's sub-iteration) is repeating the
        steps just taken, with a slightly moved wall, and each repeated PPE solve starts from
        the last solution of the same step (``fluid.ppe.warm_start_repeat``) instead of the
        step before's: the same answer to the solver's tolerance in fewer iterations."""
        for k, a in s.arrays.items():
            setattr(self, k, a.copy())
        if "inside" not in s.arrays:       # a state saved before the wall-face count existed
            self.inside = np.zeros(self.x.shape[0], np.bool_)
        self.t, self.step_count, self.dt, self.removed = s.t, s.step, s.dt, s.removed
        self.inside_removed = s.inside_removed
        self._bidx.clear()
        if not repeat:
            self._ppe_hints.clear()
            self._ppe_key = None          # a restart solves afresh: bit-identical continuation
        else:
            # neighbour_skin "auto" keeps a skin from now on, and PPE solves keep hints; the
            # steps before the one restored are not repeated again
            self._repeated = True
            for k in [k for k in self._ppe_hints if k < s.step]:
                del self._ppe_hints[k]
        # the pair lists are rebuilt (and the wall pressure recomputed) at the start of the next
        # step, the only place that reads them; p already holds the saved wall pressures

    #: what a checkpoint keeps besides the state: the counters the summary reports, and whether
    #: steps have been repeated (the neighbour skin and the PPE hints follow it)
    CHECKPOINT_COUNTERS = ("ppe_iterations", "ppe_solves", "ppe_reuses", "partial_repeats",
                           "wall_guard_count", "wall_face_count", "warnings", "_warned",
                           "_repeated", "n_surface")

    def checkpoint(self) -> dict:
        """The state and counters a restart needs (``restore``): plain arrays and numbers."""
        import copy
        return {"state": self.save_state(),
                "counters": {k: copy.deepcopy(getattr(self, k)) for k in self.CHECKPOINT_COUNTERS},
                "neighbour_builds": self.neighbour_builds}

    def restore(self, d: dict) -> None:
        """Continue from a checkpoint: as ``load_state`` (a fresh first solve: the same numbers
        as the uninterrupted run to the solver's tolerance, bit for bit where no PPE set-up or
        hint of a repeated step was kept), and the counters."""
        self.load_state(d["state"])
        for k, v in d["counters"].items():
            setattr(self, k, v)
        for k, v in d.get("neighbour_builds", {}).items():
            self._pairs[k] = v

    # --- the step -------------------------------------------------------------------------------
    def _update_wall_pressure(self, wet_only=False):
        """Adami's wall pressure (``sph.wall_pressure``) and the wet sums; ``wet_only``: the
        wet sums alone (a projection step, which zeroes p before its predictor)."""
        if not hasattr(self, "_wet") or self._wet.shape[0] != self.x.shape[0]:
            self._wet = np.zeros(self.x.shape[0])
        if wet_only:
            sph.wall_wet(self.kind, self.start, self.nbr, self.W, self._wet)
            return
        sph.wall_pressure(self.x, self.p, self.kind, self.v, self.v_prev, self.dt, self.start,
                          self.nbr, self.W, self.g, self.cfg.rho0, self.p, self._wet)

    def _work(self, name, shape, dtype=float):
        """A reusable work array of ``shape`` (contents undefined)."""
        a = self._buffers.get(name)
        if a is None or a.shape != shape:
            a = np.empty(shape, dtype)
            self._buffers[name] = a
        return a

    def stable_dt(self) -> float:
        """The largest dt the CFL, viscous and body-force limits allow now, capped by dt_max."""
        vmax, _ = sph.max_speed(self.v, self.kind)
        return min([self.cfg.dt_max] + list(self.dt_limits(max(vmax, 1e-12)).values()))

    def _choose_dt(self, given=None):
        """Adaptive: the stable dt; given (by a coupling scheme) or fixed: keep it, and warn
        once when it breaks the CFL limit at the current maximum speed."""
        if given is not None:
            self.dt = float(given)
        elif self.cfg.dt_mode == "adaptive":
            self.dt = self.stable_dt()
            return
        vmax, _ = sph.max_speed(self.v, self.kind)
        lim = self.cfg.cfl * self.h / vmax if vmax > 0 else math.inf
        if self.dt > lim * (1 + 1e-9):
            self._warn("dt-cfl-run", f"t = {self.t:.4g} s: dt = {self.dt:g} s exceeds the "
                       f"CFL limit {lim:.3g} s (max speed {vmax:.3g} m/s)")

    def step(self, dt: float | None = None) -> None:
        """Advance one time step of ``self.dt`` (adaptive: chosen first), or of ``dt`` when
        given (a coupling scheme that chooses the step for both participants), as the method's
        phases (``fluid.sph``'s docstring has the equations):

        1. ``_begin``: the neighbour pairs, dt, the walls' pressure;
        2. ``_predict``: u* (eq. 3), the free-surface indicator, the correction matrices;
        3. ``_assemble_ppe``: the particles' classes and anchors, div u*, the PPE (eqs. 6-7);
        4. ``_solve_ppe``: p' (with a Jacobi retry where the factorisation breaks down);
        5. ``_correct``: u and x (eqs. 4-5, shifting, the wall guards), then the new state's
           checks and the walls' pressure for it.
        """
        tm = self.timings
        t0 = time.perf_counter()
        dt = self._begin(dt)
        t1 = time.perf_counter()
        tm["neighbours"] += t1 - t0
        w = self._predict(dt)
        t2 = time.perf_counter()
        tm["predictor"] += t2 - t1
        self._assemble_ppe(dt, w)
        t3 = time.perf_counter()
        tm["ppe_assembly"] += t3 - t2
        self._solve_ppe(dt, w)
        t4 = time.perf_counter()
        tm["ppe_solve"] += t4 - t3
        self._correct(dt, w)
        tm["corrector"] += time.perf_counter() - t4

    def _begin(self, dt: float | None) -> float:
        """Phase 1: reorder (every ``reorder_every`` steps), the neighbour pairs, dt, the
        walls' pressure from the fluid's p_n."""
        cfg = self.cfg
        if cfg.reorder_every and self.step_count % cfg.reorder_every == 0:
            self._reorder()
        self._refresh_neighbours()
        self._choose_dt(dt)
        self._update_wall_pressure(wet_only=cfg.pressure_scheme != "incremental")
        return self.dt

    def _predict(self, dt: float) -> SimpleNamespace:
        """Phase 2: the predictor sweep (all rows, or the rows a repeated step changed) into
        the step's work arrays (reused between steps; every entry the sweeps read is written
        first in this step, L and gradC for fluid only, or, in a repeated step that sweeps
        some rows only, in the step's last sweep)."""
        cfg = self.cfg
        n = self.x.shape[0]
        w = SimpleNamespace(n=n)
        w.vstar = self._work("vstar", (n, self.dim))
        w.divr = self._work("divr", (n,))
        w.L = self._work("L", (n, self.dim, self.dim))
        w.rho = self._work("rho", (n,))
        w.gradC = self._work("gradC", (n, self.dim))
        eta2 = 0.01 * self.h * self.h
        if cfg.pressure_scheme != "incremental":
            self.p[:] = 0.0  # projection: the PPE solves for the whole p_{n+1}
        w.part = self._repeat_rows(dt)        # None: sweep every row
        if self._rep is not None:
            self._rep["key"] = None  # the work arrays change now (_keep_sweep: valid again)
        nu_t = self._work("nu_t", (n,))
        if cfg.turbulence == "sps":
            sph.eddy_viscosity(self.x, self.v, self.kind, self.start, self.nbr, self.F, self.V,
                               (cfg.smagorinsky * self.dx) ** 2, nu_t)
        else:
            nu_t.fill(0.0)
        if w.part is None:
            w.rho.fill(cfg.rho0)
        sph.predictor(particles=self.particles, pairs=self.pairs, V=self.V, rho0=cfg.rho0,
                      nu=cfg.nu, nu_t=nu_t, eta2=eta2, g=self.g, dt=dt, w_dx=self.w_dx,
                      W0=self.W0, correct=cfg.gradient == "corrected", gscale=self.gscale,
                      out=sph.PredictorOut(w.vstar, w.divr, w.L, w.rho, w.gradC),
                      rows=None if w.part is None else w.part["d1"])
        if cfg.wall_model == "log-law":
            self.wall_tau = self._work("wall_tau", (n,))
            sph.wall_function(self.x, self.v, self.kind, self.start, self.nbr, self.W, self.F,
                              self.V, cfg.nu, nu_t, eta2, self.dx, dt, w.vstar, self.wall_tau)
        return w

    def _assemble_ppe(self, dt: float, w: SimpleNamespace) -> None:
        """Phase 3: the rows (interior fluid and wetted wall particles; free-surface ones are
        Dirichlet), the anchors of isolated pockets, div u* and the PPE's CSR matrix and right
        side; a repeated step with the same classes and pairs refills only the rows it reaches."""
        cfg = self.cfg
        n = w.n
        w.row_of = row_of = self._work("row_of", (n,), np.int64)
        threshold = cfg.surface_threshold * self.dim
        last = self._rep
        part = w.part
        if part is not None and not (
                self._pairs["same_pattern"] and last["dicc"]
                and not (last["pinned"] and part["fluid_changed"])
                and sph.same_classes(part["d1"], self.kind, w.divr, threshold, self._wet,
                                     last["kind"], last["surface0"], last["wet"])):
            # assemble afresh: a row changed sides or a pair changed; or the last solve was
            # PETSc's, which may keep or scale the arrays; or a fluid particle changed where a
            # pocket was anchored (its highest particle is pinned: the anchor reads x)
            part = None
        div = self._work("div", (n,))
        form = DIVERGENCE_FORMS[cfg.divergence]
        scale = self._work("scale", (n,))
        div_args = dict(particles=self.particles, vstar=w.vstar, row_of=row_of, pairs=self.pairs,
                        L=w.L, V=self.V, form=form, out=div)
        fill_args = dict(particles=self.particles, row_of=row_of, pairs=self.pairs, V=self.V,
                         rho0=cfg.rho0, dt=dt, div=div, rho=w.rho / self.lattice_density,
                         alpha=cfg.density_relaxation, normalise=cfg.laplacian == "normalised",
                         scale=scale, uniform=self._uniform_terms(w))
        if part is None:
            surface, nrow0 = sph.classify(self.kind, w.divr, threshold, self._wet, row_of)
            surface0 = surface.copy() if self._repeated else None
            nrow = sph.anchor_clusters(self.x, self.kind, self.g, self.start, self.nbr, surface,
                                       row_of)
            pinned = nrow != nrow0      # an anchor turns one unknown into a Dirichlet row
            sph.divergence(**div_args)
            counts = np.empty(nrow, np.int64)
            sph.ppe_count(self.kind, row_of, self.start, self.nbr, counts)
            indptr = np.zeros(nrow + 1, PETSc.IntType)
            np.cumsum(counts, out=indptr[1:])
            nnz = int(indptr[-1])
            indices = np.empty(nnz, PETSc.IntType)
            data = np.empty(nnz)
            b = np.empty(nrow)
            sph.ppe_fill(**fill_args, system=sph.PPESystem(indptr, indices, data, b))
        else:
            # the classes, the clusters' anchors and the matrix's pattern are the last sweep's;
            # the rows that the changed particles reach are filled again in place
            surface, nrow = last["surface"], last["nrow"]
            surface0, pinned = last["surface0"], last["pinned"]
            indptr, indices, data, b = last["ppe"]
            sph.divergence(**div_args, rows=part["d2"])
            sph.ppe_fill(**fill_args, system=sph.PPESystem(indptr, indices, data, b),
                         rows=part["d2"])
            self.partial_repeats += 1
        self.n_surface = int(surface.sum())
        self.surface = surface
        self.div = div
        if self._repeated:
            self._keep_sweep(dt, surface, surface0, pinned, nrow, (indptr, indices, data, b),
                             None if part is None else part["d1"])
        w.surface, w.nrow, w.ppe = surface, nrow, (indptr, indices, data, b)

    def _uniform_terms(self, w: SimpleNamespace):
        """(u, S) of ``sph.uniform_terms`` for this step's PPE, or None
        (``fluid.ppe_uniform_term`` off)."""
        if not self.cfg.ppe_uniform_term:
            return None
        uni = self._work("uniform_u", (w.n, self.dim))
        S = self._work("uniform_S", (w.n,))
        sph.uniform_terms(particles=self.particles, pairs=self.pairs, L=w.L, V=self.V,
                          gscale=self.gscale, correct=self.cfg.gradient == "corrected",
                          normalise=self.cfg.laplacian == "normalised", out_uni=uni, out_S=S)
        return uni, S

    def _solve_ppe(self, dt: float, w: SimpleNamespace) -> None:
        """Phase 4: p' into ``w.pc`` (the free-surface rows' correction first, then the PPE's
        unknowns), warm-started; a solve that fails is retried once with Jacobi, and one that
        still fails stops the run (FluidDivergence)."""
        cfg = self.cfg
        nrow, row_of = w.nrow, w.row_of
        indptr, indices, data, b = w.ppe
        w.pc = pc = np.zeros(w.n)
        sph.surface_correction(self.kind, w.surface, w.gradC, self.p, self.g, cfg.rho0, self.dx,
                               cfg.surface_pressure == "zero", pc)
        if not nrow:
            return
        rows = row_of >= 0
        hint = self._ppe_hints.get(self.step_count) if cfg.ppe.warm_start_repeat else None
        if not cfg.ppe.warm_start:
            sol = np.zeros(nrow)
        elif hint is not None and hint[0] == dt and hint[1].shape[0] > self.pid.max():
            sol = np.ascontiguousarray(hint[1][self.pid[rows]])   # a repeated step
        else:
            sol = np.ascontiguousarray(self.pc[rows])
        kind = self._pc_for(nrow)
        if self._rep is not None:    # only deflated-icc leaves A and b as they were given
            self._rep["dicc"] = kind == "deflated-icc"
        why = ""
        if kind == "deflated-icc":
            self._pc_kind = kind
            # a sub-iteration repeating the step last solved: that solve's preconditioner
            # (remembered only once steps are repeated: a copy of A's pattern)
            keep = cfg.ppe.reuse_repeat and self._repeated
            reuse = keep and self._ppe_key == (self.step_count, dt)
            its, resid, ok = self._dicc.solve(indptr, indices, data, b, sol, self.x, row_of,
                                              cfg.ppe.deflation_spacing * self.dx, reuse, keep)
            self.ppe_reuses += self._dicc.reused
            # as KSP reasons: CONVERGED_RTOL, DIVERGED_BREAKDOWN (singular),
            # DIVERGED_NANORINF, DIVERGED_ITS
            d = self._dicc
            reason = 2 if ok else (-5 if d.singular else -9 if d.nan else -3)
            why = d.reason
        else:
            reason, its, resid = self._petsc_solve(kind, indptr, indices, data, b, sol)
        tried = f"pc={kind}: KSP reason {reason}" + (f" ({why})" if why else "") + \
            f" after {its} iterations (residual {resid:.3g})"
        hopeless = kind == "deflated-icc" and (self._dicc.singular or self._dicc.nan)
        if reason < 0 and kind != "jacobi" and not hopeless:
            # an incomplete factorisation can break down on a badly shaped particle
            # cluster: retry this step once with Jacobi from a zero guess (not where the
            # matrix is known singular, where a Jacobi CG could "converge" to p + a
            # constant, nor on NaN)
            self._warn("ppe-retry", f"t = {self.t:.4g} s: PPE with {tried}; retried with "
                       f"Jacobi")
            self.ppe_iterations += its
            sol[:] = 0.0
            if self._rep is not None:
                self._rep["dicc"] = False
            reason, its, resid = self._petsc_solve("jacobi", indptr, indices, data, b, sol,
                                                  keep=False)
            tried += f"; then pc=jacobi: KSP reason {reason} after {its} iterations " \
                f"(residual {resid:.3g})"
        self.last_ppe_iterations = its
        self.ppe_iterations += its
        self.ppe_solves += 1
        self._ppe_key = (self.step_count, dt)
        if reason < 0:
            raise FluidDivergence(
                f"PPE did not converge at step {self.step_count + 1}, t = {self.t + dt:.5g} s, "
                f"{nrow} unknowns: {tried}")
        pc[rows] = sol
        if cfg.ppe.warm_start and cfg.ppe.warm_start_repeat and self._repeated:
            self._keep_hint(dt, pc)

    def _correct(self, dt: float, w: SimpleNamespace) -> None:
        """Phase 5: the corrector and the move (with shifting and the wall-gap guard), the
        wall faces, the new state, its health checks, the walls' pressure for p_{n+1} and the
        removal of escaped particles."""
        cfg = self.cfg
        xnew = self.x.copy()
        vnew = self.v.copy()
        guarded = self._work("guarded", (w.n,), np.int8)
        sph.corrector(particles=self.particles, vstar=w.vstar, pc=w.pc, row_of=w.row_of,
                      surface=w.surface, pairs=self.pairs, L=w.L, V=self.V, rho0=cfg.rho0, dt=dt,
                      h=self.h, correct=cfg.gradient == "corrected", gscale=self.gscale,
                      clamp=cfg.clamp_negative, gradC=w.gradC,
                      shift_coeff=cfg.shifting_coeff if cfg.shifting == "fickian" else 0.0,
                      dx=self.dx, wall_gap=cfg.wall_gap,
                      out=sph.CorrectorOut(xnew, vnew, guarded))
        self._keep_out_of_walls(xnew, vnew, dt)
        ng = int(guarded.sum())
        if ng:
            self.wall_guard_count += ng
            self._warn("wall-guard", f"t = {self.t + dt:.4g} s: the wall-gap guard stopped {ng} fluid "
                       f"particle(s) closing in on a wall (dt too large for the impact speed?); "
                       f"count in the summary as wall_guard_events")
        self.pc = w.pc
        self.v_prev = self.v
        self.v = vnew
        self.x = xnew
        self.t += dt
        self.step_count += 1
        # the fluid's mean pressure by step (a repeated step overwrites its own), for the message
        # of a divergence (_period_two_hint)
        self._mean_p[self.step_count] = sph.fluid_mean(self.pc, self.kind)
        self._mean_p.pop(self.step_count - PERIOD_TWO_STEPS, None)
        self._check_health()
        # wall pressure for p_{n+1} with this step's pairs (exact again after the next search),
        # before escaped particles are removed: the pairs index the arrays as they are now (a
        # step that removed a particle once left the walls at p = 0: the force meters and
        # gauges read zero on that step)
        self._update_wall_pressure()
        self._remove_escaped()

    def _keep_out_of_walls(self, xnew, vnew, dt):
        """``sph.wall_faces`` on the step's new positions and velocities: particles that would
        end behind a wetted face are put back on it (``fluid.wall_faces``;
        ``wall_face_corrections``); those still behind one are flagged (``escaped_particles``)."""
        n = self.x.shape[0]
        corrected = self._work("wall_corrected", (n,), np.int8)
        inside = self._work("wall_inside", (n,), np.int8)
        depth = (self.cfg.wall_layers - 0.5) * self.dx
        sph.wall_faces(self.x, self.v, self.kind, self.area, self.normal, self.start, self.nbr,
                       self.dx, dt, depth, self.cfg.wall_faces, xnew, vnew, corrected, inside)
        self.wall_face_count += int(corrected.sum())
        self.inside |= inside.view(np.bool_)

    @property
    def particles(self) -> sph.Particles:
        """The state arrays as the sweeps take them (views, not copies)."""
        return sph.Particles(self.x, self.v, self.p, self.kind)

    @property
    def pairs(self) -> sph.Pairs:
        """The neighbour pairs as the sweeps take them."""
        return sph.Pairs(self.start, self.nbr, self.W, self.F)

    @property
    def escaped_particles(self) -> int:
        """Distinct fluid particles found inside a wall's body (behind a wetted face by more
        than half a spacing) at the end of some step, since the start."""
        return int(self.inside.sum()) + self.inside_removed

    def _keep_hint(self, dt, pc):
        """Remember this step's p' (by particle id, so a reorder does not scramble it) for a
        repeat of the step, once steps are being repeated; up to ``PPE_HINTS`` steps are kept
        (a coupling window's sub-steps), the oldest dropped first, their arrays reused."""
        old = self._ppe_hints.pop(self.step_count, None)
        if old is None and len(self._ppe_hints) >= self.PPE_HINTS:
            old = self._ppe_hints.pop(next(iter(self._ppe_hints)))
        need = int(self.pid.max()) + 1 if self.pid.size else 0
        by_id = old[1] if old is not None and old[1].shape[0] >= need else np.zeros(need)
        by_id[self.pid] = pc
        self._ppe_hints[self.step_count] = (dt, by_id)

    # --- repeated steps: sweeping only the rows a moved wall reaches ---------------------------
    def _keep_sweep(self, dt, surface, surface0, pinned, nrow, ppe, rows=None):
        """Remember this step's sweep for a repeat of it (``_repeat_rows``): its inputs (x, v,
        p, kind, wet; ``rows``: only these differ from the last sweep's), its classes (before
        and after the clusters' anchors; ``pinned``: an anchor was set) and PPE arrays (its
        per-row outputs stay in the work arrays until the next step)."""
        c = self._rep
        if c is None or c["x"].shape != self.x.shape:
            c = self._rep = {k: getattr(self, k).copy() for k in ("x", "v", "p", "kind")}
            c["wet"] = self._wet.copy()
        elif rows is not None:
            for k in ("x", "v", "p", "kind"):
                c[k][rows] = getattr(self, k)[rows]
            c["wet"][rows] = self._wet[rows]
        else:
            for k in ("x", "v", "p", "kind"):
                np.copyto(c[k], getattr(self, k))
            np.copyto(c["wet"], self._wet)
        c.update(key=(self.step_count, dt), builds=self._pairs["builds"], surface=surface,
                 surface0=surface0, pinned=pinned, nrow=nrow, ppe=ppe, dicc=False)

    def _repeat_rows(self, dt):
        """A step repeated right after its last sweep, whose neighbour build changed a few
        rows only (the wall moved): the rows to sweep again, ``{"d1": predictor rows, "d2":
        divergence and PPE rows, "fluid_changed": a fluid particle's inputs changed where the
        last sweep anchored a pocket}`` (``sph.repeat_rows``); None: sweep every row. Rows
        outside them read inputs equal to the last sweep's, so they would get the same values.
        How few they are: docs/decisions/0014-partial-repeats.md. Never with several fluid
        steps a coupling window (the cache holds the last step's sweep) or without a
        neighbour skin (``fluid.neighbour_skin = 0``: every build searches)."""
        c = self._rep
        cfg = self.cfg
        changed = self._pairs.get("changed")
        if (c is None or not cfg.partial_repeat or changed is None or self.dim != 2
                or cfg.turbulence != "none" or cfg.wall_model != "none"
                or c["key"] != (self.step_count, dt) or c["builds"] + 1 != self._pairs["builds"]
                or c["x"].shape != self.x.shape):
            return None
        n = self.x.shape[0]
        mark = self._work("rep_mark", (n,), np.int8)
        rows = self._work("rep_rows", (n,), np.int64)
        n1, n2 = sph.repeat_rows(self.x, self.v, self.p, self.kind, self._wet, c["x"], c["v"],
                                 c["p"], c["kind"], c["wet"], changed, self.start, self.nbr,
                                 mark, rows)
        if n2 > n // 2:
            return None         # as cheap to sweep them all
        fluid_changed = c["pinned"] and bool(np.any((mark == 1) & (self.kind == FLUID)))
        return {"d1": rows[:n1], "d2": rows[:n2], "fluid_changed": fluid_changed}

    def _check_health(self):
        vmax, arg = sph.max_speed(self.v, self.kind)
        bad = not math.isfinite(vmax) or not sph.fluid_pressure_finite(self.p, self.kind)
        limit = self.cfg.speed_limit_factor * self.cfg.expected_speed
        if bad or (limit > 0 and vmax > limit):
            where = self.x[arg] if arg >= 0 else None
            what = "NaN in velocity or pressure" if bad else \
                f"speed {vmax:.3g} m/s is more than {self.cfg.speed_limit_factor:g}x the expected " \
                f"{self.cfg.expected_speed:.3g} m/s"
            raise FluidDivergence(f"fluid diverged at step {self.step_count}, t = {self.t:.5g} s: "
                                  f"{what} (particle at {np.array2string(where, precision=4)})"
                                  f"{self._period_two_hint()}")

    def _period_two_hint(self) -> str:
        """The cause, where the fluid's mean pressure alternated step by step before it went."""
        series = [self._mean_p[k] for k in sorted(self._mean_p)]
        growth = period_two_growth(series)
        if growth is None:
            return ""
        wider = f"--set fluid.h_factor={_round_up(self.h / self.dx + 0.2)}"
        remedy = (f"a wider kernel damps it: {wider}" if self.cfg.ppe_uniform_term else
                  "the PPE's uniform term removes its cause: --set fluid.ppe_uniform_term=true "
                  f"(or a wider kernel: {wider})")
        return (f"; the fluid's mean pressure alternated step by step over the last "
                f"{len(series)} steps, growing {growth:.2f}x every two: a period-2 mode of "
                f"the pressure correction (docs/decisions/0039-sabo-fine-dx-pressure-oscillation"
                f".md); {remedy}")

    # --- measuring -------------------------------------------------------------------------------
    def pressure_at(self, points) -> np.ndarray:
        """Shepard-interpolated pressure at points (NaN where dry)."""
        pts = np.ascontiguousarray(np.asarray(points, float).reshape(-1, self.dim))
        return sph.shepard(pts, self.x, self.p, self.kind, self.h, self.kernel, self.alpha,
                           self.V, 0.25)

    @property
    def neighbour_builds(self) -> dict:
        """How many neighbour builds searched the cells and how many reused the last search
        (the skin)."""
        return {"searches": self._pairs.get("searches", 0), "reuses": self._pairs.get("reuses", 0)}

    @property
    def n_particles(self) -> int:
        return self.x.shape[0]

    @property
    def n_fluid(self) -> int:
        return int(np.count_nonzero(self.kind == FLUID))

    def finalize(self):
        if self._ksp is not None:
            self._ksp.destroy()
            self._ksp = None
