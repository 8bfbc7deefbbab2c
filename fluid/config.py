"""Parameters of the SMAC-SPH fluid solver (the ``[fluid]`` section of a scene TOML)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Optional, Union

from common.config import ConfigError


@dataclass(frozen=True)
class PPEConfig:
    """The pressure-correction Poisson solve: deflated IC(0) CG in Numba (``fluid.pcg``) or a
    PETSc KSP (options under ``prefix``). How each setting acts and what it was measured to do:
    ``docs/method/pressure-solve.md``."""
    ksp: Literal["cg", "gmres", "bcgs"] = "cg"
    # "deflated-icc": CG in Numba (fluid.pcg), IC(0) deflated on coarse-cell aggregates, no
    # PETSc; every other pc is PETSc's, with ``ksp``. "auto": deflated-icc (icc when ksp is not
    # cg) below auto_threshold unknowns, hypre BoomerAMG above
    pc: Literal["auto", "deflated-icc", "icc", "jacobi", "sor", "hypre", "gamg", "none"] = "auto"
    auto_threshold: int = 150000
    auto_threshold_icc: int = 15000     # the same switch with a non-CG ksp (PETSc's icc)
    # deflated-icc: the aggregates' side in particle spacings (0: no deflation, plain IC(0) CG),
    # at most max_aggregates of them (coarser beyond), and the factor's drop tolerance: couplings
    # |A_ij| < drop_tolerance sqrt(A_ii A_jj) are left out of it
    deflation_spacing: float = 10.0
    max_aggregates: int = 400
    drop_tolerance: float = 0.02
    # deflated-icc: the factor's diagonal blocks (slabs of rows), factored and applied in
    # parallel; a fixed count, not the thread count, so that results do not depend on threads
    blocks: int = 2
    rtol: float = 1e-4     # relative to |b|
    atol: float = 1e-9
    max_it: int = 500
    warm_start: bool = True
    # a step repeated by an implicit coupling's sub-iteration starts from its own last p'
    # (not the step before's)
    warm_start_repeat: bool = True
    # deflated-icc: a repeated step whose matrix has the pattern of that step's last solve
    # keeps that solve's factor and coarse space (the wall moved by microns changes a few
    # rows' values; the stop test is on the true residual either way). Off by default (it
    # changes a marginal scene's trajectory within the solver tolerance); the gate and sabo
    # scenes set it
    reuse_repeat: bool = False
    prefix: str = "fluid_ppe_"

    def __post_init__(self):
        if not (0 < self.rtol < 1):
            raise ConfigError(f"fluid.ppe.rtol = {self.rtol}: must be in (0, 1)")
        if self.atol < 0:
            raise ConfigError(f"fluid.ppe.atol = {self.atol}: must be >= 0")
        if self.auto_threshold < 1:
            raise ConfigError(f"fluid.ppe.auto_threshold = {self.auto_threshold}: must be >= 1")
        if self.auto_threshold_icc < 1:
            raise ConfigError(f"fluid.ppe.auto_threshold_icc = {self.auto_threshold_icc}: must be >= 1")
        if self.max_it < 1:
            raise ConfigError(f"fluid.ppe.max_it = {self.max_it}: must be >= 1")
        if not self.deflation_spacing >= 0:
            raise ConfigError(f"fluid.ppe.deflation_spacing = {self.deflation_spacing}: must be "
                              f">= 0 (0: no deflation)")
        if self.max_aggregates < 1:
            raise ConfigError(f"fluid.ppe.max_aggregates = {self.max_aggregates}: must be >= 1")
        if self.blocks < 1:
            raise ConfigError(f"fluid.ppe.blocks = {self.blocks}: must be >= 1")
        if not (0 <= self.drop_tolerance < 1):
            raise ConfigError(f"fluid.ppe.drop_tolerance = {self.drop_tolerance}: must be in [0, 1)")
        if self.pc == "deflated-icc" and self.ksp != "cg":
            raise ConfigError(f"fluid.ppe.pc = 'deflated-icc' is a CG: fluid.ppe.ksp = "
                              f"{self.ksp!r} needs a PETSc pc ('icc', 'hypre', ...)")


#: ``fluid.method = "seed"``: the seed paper's SMAC-SPH as printed (Sugi, Asai & Sonoda, eqs.
#: 1-8): the incremental pressure (5), the printed divergence (8), the printed Laplacian (7),
#: p = 0 at the free-surface particles, no density relaxation and no particle shifting. Keys
#: given explicitly win over these; the boundary treatment (wall pressure, wall faces) is shared.
SEED_METHOD = {"pressure_scheme": "incremental", "divergence": "printed", "laplacian": "seed",
               "surface_pressure": "zero", "density_relaxation": 0.0, "shifting": "none"}
METHODS = ("default", "seed")


def apply_method(table: dict | None) -> dict:
    """A ``[fluid]`` table with its ``method``'s settings filled in under the keys it gives
    (``"default"``: this project's defaults, nothing to fill)."""
    t = dict(table or {})
    m = t.get("method", "default")
    if m not in METHODS:
        raise ConfigError(f"fluid.method = {m!r}: allowed values: {', '.join(map(repr, METHODS))}")
    if m == "seed":
        for k, v in SEED_METHOD.items():
            t.setdefault(k, v)
    return t


@dataclass(frozen=True)
class FluidConfig:
    """SMAC-SPH: predictor (3), PPE (6)-(8), corrector (4), pressure update (5).

    ``divergence`` selects the right side of the PPE: ``"printed"`` is the seed's eq. (8),
    ``rho_i sum_j m_j (u_i/rho_i^2 + u_j/rho_j^2) . grad W`` (not zero for a uniform field where
    the support is cut); ``"difference"`` (default) is the consistent form
    ``sum_j V_j (u_j - u_i) . grad W``, minus the discrete adjoint of the corrector's symmetric
    gradient; ``"corrected"`` adds the kernel-gradient correction L_i, exact for linear fields
    also at a free surface or wall (tests/test_fluid_operators.py), but it no longer matches
    the corrector's gradient, and a period-2 pressure oscillation can grow from that mismatch
    (tests/test_fluid_robustness.py). ``laplacian``: ``"seed"`` is
    eq. (7); ``"normalised"`` (default) divides (7) by its own lattice sum so that it is exact for
    quadratic fields in the interior; the matrix stays symmetric (the scaling moves to the right
    side), so CG applies to both.

    ``turbulence = "sps"`` adds Smagorinsky's sub-particle-scale eddy viscosity
    nu_t = (smagorinsky dx)^2 |S| to nu in the viscous term (``fluid.sph.eddy_viscosity``; C_s = 0.12
    as in Gotoh et al. 2004 and Dalrymple & Rogers 2006, not tuned). Off by default.

    ``wall_model = "log-law"`` gives the fluid particles next to a wall the shear of a
    hydraulically smooth turbulent wall (u/u_tau = ln(E y+)/kappa, kappa = 0.41, E = 9.793, the
    laminar u+ = y+ below y+ = 11.53; ``fluid.sph.wall_function``) in place of the no-slip
    viscous sum, which at dx ~ mm gives only the laminar shear. Off by default.

    What each choice was measured to do: ``docs/method/fluid.md`` and ``docs/decisions/``.
    """
    method: Literal["default", "seed"] = "default"   # see SEED_METHOD and apply_method
    dim: int = 2
    dx: float = 0.01
    h_factor: float = 1.3
    kernel: Literal["wendland", "cubic"] = "wendland"
    rho0: float = 1000.0
    nu: float = 1.0e-6
    turbulence: Literal["none", "sps"] = "none"
    smagorinsky: float = 0.12
    wall_model: Literal["none", "log-law"] = "none"
    gravity: tuple[float, ...] = (0.0, -9.81)
    dt: float = 1.0e-3
    dt_mode: Literal["fixed", "adaptive"] = "fixed"
    cfl: float = 0.2
    dt_max: float = 2.0e-3
    # a fixed dt past the CFL, viscous or body-force limit at the scene's speed scale
    # (expected_speed): "refuse" stops before the run (ConfigError, naming the dt that works),
    # "warn" runs it anyway with a warning
    dt_limit: Literal["refuse", "warn"] = "refuse"
    divergence: Literal["corrected", "difference", "printed"] = "difference"
    laplacian: Literal["normalised", "seed"] = "normalised"
    gradient: Literal["symmetric", "corrected"] = "symmetric"
    surface_pressure: Literal["half-spacing", "zero"] = "half-spacing"
    clamp_negative: bool = True
    pressure_scheme: Literal["projection", "incremental"] = "projection"
    surface_threshold: float = 0.75
    density_relaxation: float = 0.05
    shifting: Literal["none", "fickian"] = "fickian"
    shifting_coeff: float = 0.5
    wall_gap: float = 0.5
    # impenetrable wall faces (fluid.sph.wall_faces): a fluid particle that would end a step
    # behind a wetted face is put back on it and loses its velocity into the wall; false: off
    wall_faces: bool = True
    # the PPE accounts for the divergence that the symmetric gradient's uniform part leaves
    # (fluid.sph.uniform_terms: its matrix less the symmetric part of that term); needs
    # divergence = "difference"; false: the compact Laplacian alone
    ppe_uniform_term: bool = False
    reorder_every: int = 20
    # Verlet skin of the neighbour search, a fraction of dx (fluid.neighbors): a build reuses
    # the last search while no particle has moved more than skin/2; bit-identical results.
    # "auto": 0 (a search every step) until a coupling first repeats a step (implicit
    # sub-iterations, which move only the wall, by microns), then AUTO_SKIN
    neighbour_skin: Union[float, Literal["auto"]] = "auto"
    # a repeated step (an implicit coupling's sub-iteration: the fluid restored, the wall moved
    # by microns) sweeps again, in the predictor and the PPE assembly, only the rows the moved
    # particles reach; the others keep their values from the step's last sweep (bit-identical
    # to sweeping all: fluid.solver.SPHSolver._repeat_rows). 2-D, without turbulence or wall model
    partial_repeat: bool = True
    expected_speed: float = 0.0
    speed_limit_factor: float = 20.0
    ppe: PPEConfig = field(default_factory=PPEConfig)

    def __post_init__(self):
        if self.method not in METHODS:
            raise ConfigError(f"fluid.method = {self.method!r}: allowed values: "
                              f"{', '.join(map(repr, METHODS))}")
        if self.dim not in (2, 3):
            raise ConfigError(f"fluid.dim = {self.dim}: allowed values: 2, 3")
        if not self.dx > 0:
            raise ConfigError(f"fluid.dx = {self.dx}: must be > 0")
        if not (1.0 <= self.h_factor <= 2.5):
            raise ConfigError(f"fluid.h_factor = {self.h_factor}: must be in [1.0, 2.5] (h/dx)")
        if not self.rho0 > 0:
            raise ConfigError(f"fluid.rho0 = {self.rho0}: must be > 0")
        if self.nu < 0:
            raise ConfigError(f"fluid.nu = {self.nu}: must be >= 0")
        if self.turbulence not in ("none", "sps"):
            raise ConfigError(f"fluid.turbulence = {self.turbulence!r}: allowed values: 'none', 'sps'")
        if self.wall_model not in ("none", "log-law"):
            raise ConfigError(f"fluid.wall_model = {self.wall_model!r}: allowed values: 'none', 'log-law'")
        if not (0 <= self.smagorinsky <= 1):
            raise ConfigError(f"fluid.smagorinsky = {self.smagorinsky}: must be in [0, 1]")
        if len(self.gravity) != self.dim:
            raise ConfigError(f"fluid.gravity has {len(self.gravity)} components; fluid.dim = {self.dim}")
        if not self.dt > 0:
            raise ConfigError(f"fluid.dt = {self.dt}: must be > 0")
        if not (0 < self.cfl <= 1):
            raise ConfigError(f"fluid.cfl = {self.cfl}: must be in (0, 1]")
        if self.dt_limit not in ("refuse", "warn"):
            raise ConfigError(f"fluid.dt_limit = {self.dt_limit!r}: allowed values: 'refuse', 'warn'")
        if not (0 < self.surface_threshold < 1):
            raise ConfigError(f"fluid.surface_threshold = {self.surface_threshold}: must be in (0, 1)")
        if not (0 <= self.density_relaxation <= 1):
            raise ConfigError(f"fluid.density_relaxation = {self.density_relaxation}: must be in [0, 1]")
        if self.ppe_uniform_term and self.divergence != "difference":
            raise ConfigError(f"fluid.ppe_uniform_term = true needs fluid.divergence = "
                              f"\"difference\" (the form its term is built for), not "
                              f"{self.divergence!r}")
        if self.shifting_coeff < 0:
            raise ConfigError(f"fluid.shifting_coeff = {self.shifting_coeff}: must be >= 0")
        if not (0 <= self.wall_gap < 1):
            raise ConfigError(f"fluid.wall_gap = {self.wall_gap}: must be in [0, 1) (fraction of dx; 0: off)")
        if not isinstance(self.wall_faces, bool):
            raise ConfigError(f"fluid.wall_faces = {self.wall_faces!r}: must be true or false")
        if self.neighbour_skin != "auto" and (isinstance(self.neighbour_skin, (str, bool))
                                              or not (0 <= self.neighbour_skin <= 1)):
            raise ConfigError(f"fluid.neighbour_skin = {self.neighbour_skin!r}: must be 'auto' or "
                              f"in [0, 1] (fraction of dx)")
        if self.reorder_every < 0:
            raise ConfigError(f"fluid.reorder_every = {self.reorder_every}: must be >= 0 (0: never)")
        if 0 < self.ppe.deflation_spacing < 2 * self.h_factor:
            raise ConfigError(f"fluid.ppe.deflation_spacing = {self.ppe.deflation_spacing}: must be "
                              f"0 or at least the kernel's support radius 2h/dx = {2 * self.h_factor:g}")

    @property
    def h(self) -> float:
        return self.h_factor * self.dx

    @property
    def volume(self) -> float:
        return self.dx ** self.dim

    @property
    def mass(self) -> float:
        return self.rho0 * self.volume

    @property
    def wall_layers(self) -> int:
        """Wall particle layers that cover the kernel support 2h."""
        return int(math.ceil(2.0 * self.h / self.dx))
