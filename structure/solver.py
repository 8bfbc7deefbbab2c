"""Linear elastodynamics with dolfinx 0.5: the structure participant.

Find the displacement u(x, t) in the solid Omega with

    rho u_tt - div sigma(u) = rho g                      in Omega,
    u = 0                                                on Gamma_clamped,
    sigma(u) n = t_fluid                                 on Gamma_interface,
    sigma(u) = 2 mu epsilon(u) + lambda tr(epsilon(u)) I,   epsilon(u) = sym(grad u),

(plane strain, plane stress with lambda* = 2 mu lambda / (lambda + 2 mu), or 3-D). The Galerkin
discretisation with vector Lagrange elements (P1/P2) gives

    M a + C v + K u = F(t),   M = (rho u, w),  K = (sigma(u), epsilon(w)),  C = alpha_R M + beta_R K.

Time stepping: generalized-alpha (Chung & Hulbert 1993), of which Newmark's average
acceleration (alpha_m = alpha_f = 0, gamma = 1/2, beta = 1/4) is the special case. The balance
is taken at the intermediate times

    M a_{n+1-alpha_m} + C v_{n+1-alpha_f} + K u_{n+1-alpha_f} = F_{n+1-alpha_f},
    x_{n+1-alpha} = (1 - alpha) x_{n+1} + alpha x_n,

with the Newmark updates

    a_{n+1} = (u_{n+1} - u_n - dt v_n) / (beta dt^2) - (1/(2 beta) - 1) a_n,
    v_{n+1} = v_n + dt ((1 - gamma) a_n + gamma a_{n+1}).

Substituting gives one linear system per step for u_{n+1},

    A u_{n+1} = b,   A = (1-alpha_m) c0 M + (1-alpha_f) g0 C + (1-alpha_f) K,

with A assembled and factorised ONCE (LU: PETSc's own in one process, MUMPS across processes;
or CG + GAMG for large 3-D meshes), and b made from matrix-vector products with M and K
(assembled once) plus the load vector: no form is assembled in the time loop.

Loads. ``write_force(F)`` takes nodal forces on the interface nodes (what a conservative
mapping of the fluid forces gives; N, per unit width in 2-D), summed straight into the load
vector, so Sum F is the resultant. ``set_traction(fn)`` takes a traction t(x, t) (Pa); its
consistent nodal forces are M_Gamma t_h, with M_Gamma = (u, w)_{Gamma_interface} assembled once
and t_h the interpolant of t at the interface nodes. The held loads are the loads at the end of
the next step (t_{n+1}); the loads of the previous step are kept for F_{n+1-alpha_f}.

Energy. kinetic = 1/2 v.M v, strain = 1/2 u.K u; the work of the interface loads is summed as
W += 1/2 (F_n + F_{n+1}).(u_{n+1} - u_n), for which Newmark's average acceleration conserves
kinetic + strain - W exactly (no damping); "total" = kinetic + strain + dissipated - work.

Geometrically nonlinear option (``kinematics = "nonlinear"``): St Venant-Kirchhoff, total
Lagrangian (every integral on the reference configuration X),

    F = I + grad u,   E = (F^T F - I)/2,   S = 2 mu E + lambda tr(E) I,   P = F S,
    f_int(u) = (P(u), grad w),   K_T(u) = d f_int/du (ufl.derivative),   psi = mu E:E + lambda/2 tr(E)^2,

with the Lame constants of the linear case: plane strain as they are; plane stress with
lambda* (the plane-stress hypothesis S_zz = 0 gives E_zz = -lambda*/(2 mu) tr E and exactly
this in-plane S; the hypothesis itself is the approximation, as in the linear case, valid while
1 + 2 E_zz > 0). The step balance is the same as above with K u replaced by f_int(u),

    R(u_{n+1}) = M a_{n+1-alpha_m} + C v_{n+1-alpha_f} + f_int(u_{n+1-alpha_f}) - F_{n+1-alpha_f} - f_g = 0,

a, v from the same Newmark updates, so R(u) = D u + f_int((1-alpha_f) u + alpha_f u_n) - b with
D = (1-alpha_m) c0 M + (1-alpha_f) g0 C and b made of u_n, v_n, a_n and the loads. Rayleigh
damping stays C = alpha_R M + beta_R K, K the small-strain stiffness. Newton on R: Jacobian
J = D + (1-alpha_f) K_T(u_{n+1-alpha_f}), assembled and factorised at every iteration (same KSP
kind as A), started from the predictor u_n + dt v_n (adding dt^2/2 a_n, the a_{n+1} = a_n
predictor, extrapolates the high-frequency content of a_n: up to twice the iterations), stopped
at |R| <= newton_rtol max(|R_0|, |b|) or |du| <= 1e-10 |u|; newton_max_it iterations without
that raise StructureDivergence (the state is left at t_n). ``newton = "modified"`` (default)
keeps the Jacobian of the step's predictor while each iteration cuts |R| 4x, and reuses its
factorisation when the same step is repeated (implicit coupling); ``"full"`` re-assembles it at
every iteration. A repeated step (the same step number and dt: an implicit sub-iteration after
load_state, each sub-step of a subcycled window) starts from u_n plus the increment of its last
solution instead of the predictor (``newton_warm_start``, default on): the loads change little
between sub-iterations, so Newton needs fewer iterations; the answer then depends on the
previous sub-iteration within the Newton tolerance (off: a repeat is bit-identical to the first
solve). The forms of f_int, K_T and psi are built once, on a
Function holding the iterate.
Loads: nodal forces (``write_force``) enter R as they are (the fluid computes them on the
current surface); a traction (``set_traction``) is a dead load per unit reference area.
Statics: f_int(u) = F + f_g by Newton with J = K_T from u = 0 (load steps on request, halved on
failure). Energy: strain = (psi, 1); the rest is counted as in the linear case.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import ufl
from dolfinx import fem, geometry, io
from dolfinx.cpp.mesh import entities_to_geometry
from mpi4py import MPI
from petsc4py import PETSc

from meshes.names import CLAMPED, INTERFACE
from structure.config import StructureConfig, StructureDivergence, check_dt, time_parameters
from structure.mesh import MeshError, read_mesh
from common.config import ConfigError

_WARM_KEEP = 8   # Newton warm start: the last steps remembered (the sub-steps of a subcycled window)

_PREFIX_COUNT: dict[str, int] = {}
_NEWTON_STOL = 1e-10        # Newton also stops when the last increment |du| <= _NEWTON_STOL |u|


def epsilon(u):
    """Small strain: epsilon(u) = sym(grad u)."""
    return ufl.sym(ufl.grad(u))


class ElasticSolver:
    """The structure participant (see the module docstring for the maths)."""

    def __init__(self, cfg: StructureConfig, mesh_file, dt: float, comm: MPI.Comm = MPI.COMM_WORLD):
        """Build the solver, in the order of the method: the mesh and its tags, the function
        space, the material and the clamp, the forms (assembled once), the state, the
        interface's arrays, then the effective matrix and its solver (factorised once)."""
        if not isinstance(cfg, StructureConfig):
            raise ConfigError(f"expected a StructureConfig, got {type(cfg).__name__}")
        self.dt = check_dt(dt)
        self.cfg = cfg
        self.comm = comm
        self.alpha_m, self.alpha_f, self.gamma, self.beta = time_parameters(cfg.scheme, cfg.rho_inf)
        timings = {}
        t0 = time.perf_counter()
        clamped_facets, g = self._read_mesh(mesh_file)
        timings["mesh"] = time.perf_counter() - t0
        self._build_space(mesh_file, clamped_facets)
        w = self._assemble_forms(timings)
        self._allocate_state(g, w, timings)

        # -- interface arrays -------------------------------------------------------------------
        t0 = time.perf_counter()
        self._build_interface()
        timings["interface"] = time.perf_counter() - t0

        # -- the effective matrix and its solver, built once -------------------------------------
        t0 = time.perf_counter()
        self.A = None
        self._ksp_keys: dict[int, list[str]] = {}
        self.ksp = self._make_ksp(self._prefix, None)
        self._set_dt(self.dt)
        if self.nonlinear:                          # J at u = 0: options read, symbolic factorisation
            self._assemble_J(1.0 - self.alpha_f, self._D, self.ksp)
        timings["factorise"] = time.perf_counter() - t0
        self._ksp_K = None
        self._ksp_M = None
        self._tree = None
        self._writers: dict[str, "StructureWriter"] = {}
        self.timings = timings
        self.ndofs = self.V.dofmap.index_map.size_global * self.bs

    # -- construction, phase by phase ---------------------------------------------------------
    def _read_mesh(self, mesh_file):
        """The mesh, its dimension and 2-D hypothesis, gravity in its dimension, the linear
        solver's kind; returns the clamped facets and gravity."""
        cfg, comm = self.cfg, self.comm
        md = read_mesh(mesh_file, comm)
        self.mesh_data = md
        self.domain = md.mesh
        self.gdim, self.tdim = md.gdim, md.tdim
        self.plane = self._plane(cfg.plane, self.gdim)
        g = tuple(float(x) for x in cfg.gravity)
        if len(g) != self.gdim:
            if len(g) == 3 and self.gdim == 2 and g[2] == 0.0:
                g = g[:2]
            elif not any(g):
                g = (0.0,) * self.gdim
            else:
                raise ConfigError(f"structure.gravity = {list(cfg.gravity)}: {len(g)} components "
                                  f"for a {self.gdim}-D mesh")
        self.solver_kind = cfg.solver if cfg.solver != "auto" else ("direct" if self.gdim == 2 else "cg-amg")
        # LU: PETSc's own in one process (the faster of the two there: python -m structure.bench;
        # the same numbers), MUMPS across processes
        self._lu = cfg.lu if cfg.lu != "auto" else ("petsc" if comm.size == 1 else "mumps")
        if self._lu == "petsc" and comm.size > 1:
            raise ConfigError("structure.lu = 'petsc' runs in one process only; use 'mumps' or 'auto' "
                              f"with {comm.size} structure ranks")
        ft = md.facet_tags
        clamped_facets = ft.indices[np.isin(ft.values, md.facet_tag_values(CLAMPED))]
        self._interface_tags = md.facet_tag_values(INTERFACE)
        return clamped_facets, g

    def _build_space(self, mesh_file, clamped_facets) -> None:
        """The vector P``degree`` space, the material's constants, Hooke's law, the clamp."""
        cfg, comm, domain = self.cfg, self.comm, self.domain
        fdim = self.tdim - 1
        self.V = V = fem.VectorFunctionSpace(domain, ("Lagrange", cfg.degree))
        self.bs = V.dofmap.index_map_bs
        mu_val, lmbda_val = cfg.lame(self.plane)
        self.mu = mu = fem.Constant(domain, PETSc.ScalarType(mu_val))
        self.lmbda = lmbda = fem.Constant(domain, PETSc.ScalarType(lmbda_val))
        self.rho = fem.Constant(domain, PETSc.ScalarType(cfg.rho))
        # sigma_zz for von Mises: lambda tr(eps) in plane strain, 0 in plane stress
        self._szz = fem.Constant(domain, PETSc.ScalarType(lmbda_val if self.plane == "strain" else 0.0))

        def sigma(u):
            """Hooke's law: sigma = 2 mu epsilon + lambda tr(epsilon) I."""
            return 2.0 * mu * epsilon(u) + lmbda * ufl.tr(epsilon(u)) * ufl.Identity(self.gdim)
        self.sigma = sigma
        self.nonlinear = cfg.kinematics == "nonlinear"

        clamped_dofs = fem.locate_dofs_topological(V, fdim, clamped_facets)
        self.bc = fem.dirichletbc(np.zeros(self.gdim, dtype=PETSc.ScalarType), clamped_dofs, V)
        n_clamped = comm.allreduce(len(clamped_dofs), op=MPI.SUM)
        if n_clamped == 0:
            raise MeshError(f"{mesh_file}: the '{CLAMPED}' group holds no degree of freedom")

    def _assemble_forms(self, timings: dict):
        """The mass, stiffness and interface-mass forms, assembled once; returns the test
        function the load forms use."""
        V, domain, rho, sigma = self.V, self.domain, self.rho, self.sigma
        ft = self.mesh_data.facet_tags
        u, w = ufl.TrialFunction(V), ufl.TestFunction(V)
        ds = ufl.Measure("ds", domain=domain, subdomain_data=ft)
        dGamma = sum((ds(int(tag)) for tag in self._interface_tags[1:]), ds(int(self._interface_tags[0])))
        self._m_form = fem.form(rho * ufl.inner(u, w) * ufl.dx)
        self._k_form = fem.form(ufl.inner(sigma(u), epsilon(w)) * ufl.dx)
        self._mG_form = fem.form(ufl.inner(u, w) * dGamma)
        t0 = time.perf_counter()
        self.M = fem.petsc.assemble_matrix(self._m_form, bcs=[self.bc])
        self.M.assemble()
        self.K = fem.petsc.assemble_matrix(self._k_form, bcs=[self.bc])
        self.K.assemble()
        self.M_Gamma = fem.petsc.assemble_matrix(self._mG_form)
        self.M_Gamma.assemble()
        timings["assemble"] = time.perf_counter() - t0
        return w

    def _allocate_state(self, g, w, timings: dict) -> None:
        """u_n, v_n, a_n, the work vectors, the gravity load, the counters and the nonlinear
        forms."""
        cfg, V, domain, rho = self.cfg, self.V, self.domain, self.rho
        self.uh = fem.Function(V, name="displacement")       # u_{n}, overwritten by u_{n+1}
        self.v_n = fem.Function(V, name="velocity")
        self.a_n = fem.Function(V, name="acceleration")
        vec = self.uh.vector
        self._u_old = vec.duplicate()
        self._b = vec.duplicate()
        self._tmp = vec.duplicate()
        self._tmp2 = vec.duplicate()
        self._f_nodal = vec.duplicate()     # held nodal forces (write_force)
        self._f_trac = vec.duplicate()      # traction load M_Gamma t_h
        self._t_h = vec.duplicate()
        self._F_n = vec.duplicate()         # interface load at t_n
        self._F_np1 = vec.duplicate()       # interface load at t_{n+1}
        for x in (self._u_old, self._f_nodal, self._f_trac, self._F_n, self._F_np1, self._t_h):
            x.set(0.0)
        self._traction = None
        self.f_gravity = None
        if any(g):
            self.g = fem.Constant(domain, PETSc.ScalarType(g))
            self.f_gravity = fem.petsc.assemble_vector(fem.form(rho * ufl.inner(self.g, w) * ufl.dx))
            self.f_gravity.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            fem.petsc.set_bc(self.f_gravity, [self.bc])
        self.t = 0.0
        self.step = 0
        self.work = 0.0
        self.work_gravity = 0.0
        self.dissipated = 0.0
        self._prefix = self._unique_prefix(cfg.petsc_prefix)
        self.newton_its_last = 0            # Newton iterations of the last advance / solve_static
        self.newton_its_total = 0           # all Newton iterations so far (repeated steps included)
        self.newton_residual_last = 0.0     # |R| at convergence of the last Newton solve
        self._fint_lin_form = None
        if self.nonlinear:
            t0 = time.perf_counter()
            self._build_nonlinear_forms(w)
            timings["nonlinear_forms"] = time.perf_counter() - t0

    # ------------------------------------------------------------------------------------------
    def _build_nonlinear_forms(self, w) -> None:
        """St Venant-Kirchhoff forms, built once: f_int and K_T on ``_u_eval`` (the iterate the
        Newton solver sets), psi on ``uh``."""
        V, mu, lmbda = self.V, self.mu, self.lmbda
        Id = ufl.Identity(self.gdim)

        def green(u):
            F = Id + ufl.grad(u)
            return 0.5 * (F.T * F - Id)

        def pk2(E):
            return 2.0 * mu * E + lmbda * ufl.tr(E) * Id

        self.green, self.pk2 = green, pk2
        self._u_eval = ue = fem.Function(V, name="iterate")
        fint = ufl.inner((Id + ufl.grad(ue)) * pk2(green(ue)), ufl.grad(w)) * ufl.dx
        self._fint_form = fem.form(fint)
        self._kt_form = fem.form(ufl.derivative(fint, ue, ufl.TrialFunction(V)))
        E = green(self.uh)
        self._psi_form = fem.form((mu * ufl.inner(E, E) + 0.5 * lmbda * ufl.tr(E) ** 2) * ufl.dx)
        self.J = fem.petsc.create_matrix(self._kt_form)
        self._D = None
        self._J_ksps: set[int] = set()      # the KSPs already configured on J
        self._J_key = None                  # (dt, u_n, v_n) of the Jacobian factorised in self.ksp
        self._warm = {}                     # step n -> (dt, u_{n+1} - u_n) of the last nonlinear steps solved
        self._J_refreshed = False
        vec = self.uh.vector
        self._R = vec.duplicate()
        self._du = vec.duplicate()
        self._bnl = vec.duplicate()

    @staticmethod
    def _plane(plane: str, gdim: int) -> str:
        if plane == "auto":
            return "strain" if gdim == 2 else "3d"
        if gdim == 3 and plane != "3d":
            raise ConfigError(f"structure.plane = {plane!r}: the mesh is 3-D; use '3d' or 'auto'")
        if gdim == 2 and plane == "3d":
            raise ConfigError("structure.plane = '3d': the mesh is 2-D; use 'strain', 'stress' or 'auto'")
        return plane

    @staticmethod
    def _unique_prefix(prefix: str) -> str:
        n = _PREFIX_COUNT.get(prefix, 0)
        _PREFIX_COUNT[prefix] = n + 1
        return prefix if n == 0 else f"{prefix}{n}_"

    def _make_ksp(self, prefix: str, kind: str | None, mass: bool = False) -> PETSc.KSP:
        """A KSP configured through its own options prefix (never the global options)."""
        kind = kind or self.solver_kind
        opts = PETSc.Options()
        opts.prefixPush(prefix)
        if kind == "direct":
            settings = {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": self._lu}
        elif mass:
            settings = {"ksp_type": "cg", "pc_type": "jacobi", "ksp_rtol": 1e-12}
        else:
            settings = {"ksp_type": "cg", "pc_type": "gamg", "ksp_rtol": 1e-10,
                        "pc_gamg_type": "agg", "mg_levels_ksp_type": "chebyshev",
                        "mg_levels_pc_type": "jacobi"}
        for k, v in settings.items():
            opts[k] = v
        opts.prefixPop()
        ksp = PETSc.KSP().create(self.comm)
        ksp.setOptionsPrefix(prefix)
        ksp.setFromOptions()
        if kind != "direct":
            ksp.setInitialGuessNonzero(True)        # u_n is a good first guess for u_{n+1}
        self._ksp_keys[id(ksp)] = [prefix + k for k in settings]
        return ksp

    def _configure(self, ksp: PETSc.KSP, A: PETSc.Mat) -> None:
        ksp.setOperators(A)
        ksp.setFromOptions()
        ksp.setUp()
        opts = PETSc.Options()
        for k in self._ksp_keys.get(id(ksp), []):     # leave the options database as we found it
            if opts.hasName(k):
                opts.delValue(k)

    def _set_dt(self, dt: float) -> None:
        """Coefficients for dt; assemble A = c_M M + c_K K once and factorise it."""
        dt = check_dt(dt)
        am, af, gamma, beta = self.alpha_m, self.alpha_f, self.gamma, self.beta
        aR, bR = self.cfg.rayleigh_alpha, self.cfg.rayleigh_beta
        c0, c1, c2 = 1.0 / (beta * dt * dt), 1.0 / (beta * dt), 1.0 / (2.0 * beta) - 1.0
        g0, g1, g2 = gamma / (beta * dt), 1.0 - gamma / beta, dt * (1.0 - gamma / (2.0 * beta))
        self._c = (c0, c1, c2)
        self._g = (g0, g1, g2)
        # rhs_M = (1-am)(c0 u + c1 v + c2 a) - am a ;  rhs_C = (1-af)(g0 u - g1 v - g2 a) - af v
        self._rM = ((1 - am) * c0, (1 - am) * c1, (1 - am) * c2 - am)
        self._rC = ((1 - af) * g0, -((1 - af) * g1 + af), -(1 - af) * g2)
        cM = (1 - am) * c0 + (1 - af) * g0 * aR
        cK = (1 - af) + (1 - af) * g0 * bR
        if self.nonlinear:                          # D = cM M + (1-af) g0 bR K; J is per iteration
            if self._D is None:
                self._D = self.M.duplicate(copy=True)
            else:
                self.M.copy(self._D, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
            self._D.scale(cM)
            if bR != 0.0:
                self._D.axpy((1 - af) * g0 * bR, self.K, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
            self.dt = dt
            self._J_key = None                      # the factorised Jacobian holds the old D
            return
        if self.A is None:
            self.A = self.M.duplicate(copy=True)
        else:
            self.M.copy(self.A, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        self.A.scale(cM)
        self.A.axpy(cK, self.K, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        if self.solver_kind == "cg-amg":
            self.A.setNearNullSpace(self._rigid_body_modes())
        self._configure(self.ksp, self.A)
        self.dt = dt

    def _rigid_body_modes(self) -> PETSc.NullSpace:
        """Translations and rotations: the near-nullspace GAMG needs for elasticity."""
        if getattr(self, "_rbm", None) is not None:
            return self._rbm
        x = self.V.tabulate_dof_coordinates()
        n_own = self.V.dofmap.index_map.size_local
        x = x[:n_own]
        bs = self.bs
        modes = []
        for k in range(bs):                       # translations
            b = self.uh.vector.duplicate(); a = b.array.reshape(-1, bs); a[:] = 0; a[:, k] = 1
            modes.append(b)
        rot = [(0, 1)] if bs == 2 else [(0, 1), (1, 2), (2, 0)]
        for i, j in rot:                          # rotations: (-x_j, x_i) in the (i, j) plane
            b = self.uh.vector.duplicate(); a = b.array.reshape(-1, bs); a[:] = 0
            a[:, i] = -x[:, j]; a[:, j] = x[:, i]
            modes.append(b)
        for b in modes:
            b.assemble()
        # Gram-Schmidt (PETSc wants an orthonormal basis)
        basis = []
        for b in modes:
            for q in basis:
                b.axpy(-b.dot(q), q)
            b.normalize()
            basis.append(b)
        self._rbm = PETSc.NullSpace().create(vectors=basis, comm=self.comm)
        return self._rbm

    # -- the interface as plain arrays ----------------------------------------------------------
    def _build_interface(self) -> None:
        """Interface nodes (DOF nodes on interface facets) and facets, gathered in a fixed order:
        nodes sorted by coordinates (x, then y, then z), so the order does not depend on the
        partition; facets sorted by their node indices. Facet node order: 2-D P1 [v0, v1],
        P2 [v0, v1, mid]; 3-D P1 [v0, v1, v2], P2 [v0, v1, v2, m01, m12, m20]; oriented so the
        outward normal is (t_y, -t_x), t = x_v1 - x_v0, in 2-D and (x1-x0) x (x2-x0) in 3-D."""
        domain, V, comm, gdim, tdim = self.domain, self.V, self.comm, self.gdim, self.tdim
        fdim = tdim - 1
        ft = self.mesh_data.facet_tags
        imap = V.dofmap.index_map
        domain.topology.create_connectivity(fdim, tdim)
        domain.topology.create_connectivity(tdim, fdim)
        f2c = domain.topology.connectivity(fdim, tdim)
        c2f = domain.topology.connectivity(tdim, fdim)
        n_own_facets = domain.topology.index_map(fdim).size_local
        facets = ft.indices[np.isin(ft.values, self._interface_tags)]
        facets = facets[facets < n_own_facets]
        X = V.tabulate_dof_coordinates()[:, :gdim]
        layout = V.dofmap.dof_layout
        gx = domain.geometry.x[:, :gdim]
        fverts = entities_to_geometry(domain._mesh, fdim, facets, False) if len(facets) else np.zeros((0, tdim), dtype=np.int32)
        nv = tdim  # vertices per simplex facet (2 in 2-D, 3 in 3-D)
        local_facets = []
        for f, gv in zip(facets, fverts):
            cell = f2c.links(f)[0]
            li = int(np.flatnonzero(c2f.links(cell) == f)[0])
            cdofs = V.dofmap.cell_dofs(cell)
            nodes = cdofs[layout.entity_closure_dofs(fdim, li)]
            xv = gx[gv[:nv]]
            # orientation: outward normal (cell centroid inside)
            centroid = X[cdofs].mean(axis=0)
            if gdim == 2:
                t = xv[1] - xv[0]
                n = np.array([t[1], -t[0]])
                if n @ (xv.mean(axis=0) - centroid) < 0:
                    xv = xv[[1, 0]]
            else:
                n = np.cross(xv[1] - xv[0], xv[2] - xv[0])
                if n @ (xv.mean(axis=0) - centroid) < 0:
                    xv = xv[[0, 2, 1]]
            targets = list(xv)
            if len(nodes) > nv:                         # P2: edge midpoints
                edges = [(0, 1)] if nv == 2 else [(0, 1), (1, 2), (2, 0)]
                targets += [(xv[i] + xv[j]) / 2 for i, j in edges]
            xn = X[nodes]
            order = [int(np.argmin(((xn - p) ** 2).sum(axis=1))) for p in targets]
            local_facets.append(nodes[order])
        local_facets = np.array(local_facets, dtype=np.int32).reshape(-1, len(layout.entity_closure_dofs(fdim, 0)))
        gl = imap.local_to_global(local_facets.ravel()).reshape(local_facets.shape) if local_facets.size else local_facets.astype(np.int64)
        lnodes = np.unique(local_facets.ravel())
        node_data = (imap.local_to_global(lnodes) if len(lnodes) else np.zeros(0, np.int64), X[lnodes])
        all_nodes = comm.allgather(node_data)
        all_facets = comm.allgather(np.asarray(gl, dtype=np.int64))
        gids = np.concatenate([a for a, _ in all_nodes]).astype(np.int64)
        xs = np.concatenate([b for _, b in all_nodes]).reshape(-1, gdim)
        gids, first = np.unique(gids, return_index=True)
        xs = xs[first]
        # fixed global order: by coordinates (rounded to absorb round-off), x first
        scale = max(1.0, float(np.abs(xs).max(initial=1.0)))
        key = np.round(xs / scale, 10)
        perm = np.lexsort(tuple(key[:, k] for k in reversed(range(gdim))))
        gids, xs = gids[perm], xs[perm]
        pos_of = dict(zip(gids.tolist(), range(len(gids))))
        npf = local_facets.shape[1]
        fac = np.concatenate(all_facets).reshape(-1, npf)
        fac = np.array([pos_of[g] for g in fac.ravel().tolist()], dtype=np.int64).reshape(-1, npf)
        srt = np.sort(fac, axis=1)
        fac = fac[np.lexsort(tuple(srt[:, k] for k in reversed(range(npf))))]
        self._if_nodes = np.ascontiguousarray(xs, dtype=np.float64)
        self._if_facets = np.ascontiguousarray(fac, dtype=np.int64)
        # owned interface dofs on this rank -> position in the global order
        r0, r1 = imap.local_range
        own = (gids >= r0) & (gids < r1)
        self._if_pos = np.flatnonzero(own)
        self._if_local = (gids[own] - r0).astype(np.int32)
        self._if_x = X[self._if_local]
        if len(self._if_nodes) == 0:
            raise MeshError(f"the '{INTERFACE}' group holds no degree of freedom")

    def interface(self) -> tuple[np.ndarray, np.ndarray]:
        """(nodes (m, gdim), facets (k, npf)): identical on every rank."""
        return self._if_nodes.copy(), self._if_facets.copy()

    def interface_measure(self) -> float:
        """|Gamma_interface| (length per unit width in 2-D, area in 3-D)."""
        self._tmp.set(0.0)
        self._tmp.array.reshape(-1, self.bs)[self._if_local, 0] = 1.0
        self.M_Gamma.mult(self._tmp, self._tmp2)
        return float(self._tmp2.sum())

    # -- loads ----------------------------------------------------------------------------------
    def write_force(self, F: np.ndarray) -> None:
        """Hold nodal forces F (m, gdim) on the interface nodes for the next advance (and the
        ones after, until replaced). Each node's force is added once (by its owning rank)."""
        F = np.asarray(F, dtype=np.float64)
        if F.shape != self._if_nodes.shape:
            raise ValueError(f"write_force: expected shape {self._if_nodes.shape}, got {F.shape}")
        self._f_nodal.set(0.0)
        self._f_nodal.array.reshape(-1, self.bs)[self._if_local] = F[self._if_pos]

    def set_traction(self, fn) -> None:
        """Hold a traction t = fn(x (gdim, npts), t) -> (gdim, npts) [Pa] on the interface,
        evaluated at the end time of each step; ``None`` removes it."""
        self._traction = fn
        self._update_traction(self.t)

    def _update_traction(self, t: float) -> None:
        if self._traction is None:
            self._f_trac.set(0.0)
            return
        vals = np.asarray(self._traction(self._if_x.T.copy(), t), dtype=np.float64)
        vals = np.broadcast_to(vals.reshape(self.gdim, -1), (self.gdim, len(self._if_local)))
        self._t_h.set(0.0)
        self._t_h.array.reshape(-1, self.bs)[self._if_local] = vals.T
        self.M_Gamma.mult(self._t_h, self._f_trac)

    def _interface_load(self, out: PETSc.Vec) -> PETSc.Vec:
        """F = nodal forces + M_Gamma t_h (the traction must be up to date)."""
        self._f_nodal.copy(out)
        if self._traction is not None:
            out.axpy(1.0, self._f_trac)
        return out

    # -- time stepping --------------------------------------------------------------------------
    def _step_rhs(self, b: PETSc.Vec) -> PETSc.Vec:
        """The part of the step's right side both paths share, b = F_{n+1-af} + f_g + M rhs_M
        + aR M rhs_C, with the loads at t_{n+1} (returned, F_{n+1}) and t_n; rhs_C is left in
        ``_tmp2`` when damped (the K part differs between the paths)."""
        u, v, a, tmp = self.uh.vector, self.v_n.vector, self.a_n.vector, self._tmp
        af, aR = self.alpha_f, self.cfg.rayleigh_alpha
        if self._traction is not None:
            self._update_traction(self.t + self.dt)
        F1 = self._interface_load(self._F_np1)
        F1.copy(b)
        if af != 0.0:
            b.scale(1.0 - af)
            b.axpy(af, self._F_n)
        if self.f_gravity is not None:
            b.axpy(1.0, self.f_gravity)
        rM0, rM1, rM2 = self._rM
        tmp.set(0.0)
        tmp.maxpy([rM0, rM1, rM2], [u, v, a])
        if aR != 0.0 or self.cfg.rayleigh_beta != 0.0:
            rC0, rC1, rC2 = self._rC
            self._tmp2.set(0.0)
            self._tmp2.maxpy([rC0, rC1, rC2], [u, v, a])
            tmp.axpy(aR, self._tmp2)                # C = aR M + bR K
        self.M.multAdd(tmp, b, b)
        return F1

    def advance(self, dt: float | None = None) -> None:
        """One step t_n -> t_{n+1} = t_n + dt with the held loads."""
        if dt is not None and abs(dt - self.dt) > 1e-9 * self.dt:
            self._set_dt(dt)                        # refactorises: avoid changing dt often
        # (a dt equal but for rounding, e.g. a difference of accumulated times, keeps the factors)
        if self.nonlinear:
            self._advance_nonlinear()
            return
        af = self.alpha_f
        u, b = self.uh.vector, self._b
        bR = self.cfg.rayleigh_beta
        damped = self.cfg.rayleigh_alpha != 0.0 or bR != 0.0

        # b = F_{n+1-af} + M rhs_M + C rhs_C - af K u_n
        F1 = self._step_rhs(b)
        if af != 0.0 or damped:
            self._tmp2.scale(bR) if damped else self._tmp2.set(0.0)
            self._tmp2.axpy(-af, u)
            self.K.multAdd(self._tmp2, b, b)
        fem.petsc.set_bc(b, [self.bc])

        u.copy(self._u_old)
        self.ksp.solve(b, u)                        # u <- u_{n+1}
        self._finish_step(F1)

    def _finish_step(self, F1: PETSc.Vec) -> None:
        """With u = u_{n+1} solved for (u_n in _u_old): a_{n+1}, v_{n+1}, dissipation, work."""
        dt = self.dt
        gamma = self.gamma
        c0, c1, c2 = self._c
        u, v, a = self.uh.vector, self.v_n.vector, self.a_n.vector
        tmp = self._tmp
        aR, bR = self.cfg.rayleigh_alpha, self.cfg.rayleigh_beta
        damped = aR != 0.0 or bR != 0.0
        # a_{n+1} = c0 (u_{n+1} - u_n) - c1 v_n - c2 a_n ;  v_{n+1} = v_n + dt((1-gamma) a_n + gamma a_{n+1})
        du = self._tmp2
        u.copy(du)
        du.axpy(-1.0, self._u_old)
        tmp.set(0.0)
        tmp.maxpy([c0, -c1, -c2], [du, v, a])       # tmp = a_{n+1}
        v.axpy(dt * (1.0 - gamma), a)
        v.axpy(dt * gamma, tmp)
        if damped:                                  # dissipation: dt vbar.C vbar, vbar = du/dt
            self.M.mult(du, self._b)
            d = aR * du.dot(self._b)
            self.K.mult(du, self._b)
            d += bR * du.dot(self._b)
            self.dissipated += d / dt
        tmp.copy(a)
        # work of the interface loads: 1/2 (F_n + F_{n+1}).(u_{n+1} - u_n)
        self.work += 0.5 * (self._F_n.dot(du) + F1.dot(du))
        if self.f_gravity is not None:
            self.work_gravity += self.f_gravity.dot(du)
        F1.copy(self._F_n)
        self.t += dt
        self.step += 1
        self._ghosts_stale = True

    # -- nonlinear (St Venant-Kirchhoff) stepping -----------------------------------------------
    def _fint(self, x: PETSc.Vec, out: PETSc.Vec) -> PETSc.Vec:
        """out = f_int(x) (no boundary condition applied; x is copied into ``_u_eval``)."""
        x.copy(self._u_eval.vector)
        self._u_eval.x.scatter_forward()
        with out.localForm() as loc:
            loc.set(0.0)
        fem.petsc.assemble_vector(out, self._fint_form)
        out.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        return out

    def _assemble_J(self, scale: float, D: PETSc.Mat | None, ksp: PETSc.KSP) -> None:
        """J = scale K_T(_u_eval) + D (clamped rows/columns: identity times scale, plus D's)."""
        J = self.J
        J.zeroEntries()
        fem.petsc.assemble_matrix(J, self._kt_form, bcs=[self.bc])
        J.assemble()
        if scale != 1.0:
            J.scale(scale)
        if D is not None:
            J.axpy(1.0, D, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        if id(ksp) not in self._J_ksps:             # first use: options, symbolic factorisation
            if self.solver_kind == "cg-amg":
                J.setNearNullSpace(self._rigid_body_modes())
            self._configure(ksp, J)
            self._J_ksps.add(id(ksp))

    def _newton(self, x: PETSc.Vec, residual, jacobian, ksp: PETSc.KSP, scale: float = 0.0,
                have_J: bool = False, full: bool = False) -> tuple[bool, int, float, float]:
        """Newton on R(x) = 0, x updated in place: (converged, iterations, |R|, |R_0|).
        Converged: |R| <= newton_rtol max(|R_0|, scale), or the last increment
        |du| <= 1e-10 |x|, or (round-off floor) an iteration with a fresh Jacobian that did
        not halve |R| <= 1e-5 max(|R_0|, scale). ``scale`` is the size of the terms that
        cancel in R (in a dynamic step |b|, the inertia and loads): a step that starts near its
        solution has a tiny |R_0| and round-off in R of ~1e-16 scale, so |R_0| alone can be
        out of reach.

        ``newton = "full"``: the Jacobian at every iterate. ``"modified"``: the Jacobian held in
        ``ksp`` (``have_J``: already factorised for this x_0) is kept while each iteration
        reduces |R| at least 4x, and re-assembled at the current iterate otherwise. Returns also
        through ``self._J_refreshed`` whether J was re-assembled after x_0."""
        rtol, max_it = self.cfg.newton_rtol, self.cfg.newton_max_it
        full = self.cfg.newton == "full" or full
        R, du = self._R, self._du
        r0, r_prev, dn = None, None, np.inf
        it = 0
        fresh = False                               # the last solve used J at its own iterate
        self._J_refreshed = False
        while True:
            residual(x, R)
            rn = R.norm()
            if r0 is None:
                r0 = rn
            if not np.isfinite(rn):
                return False, it, rn, r0
            ref = max(r0, scale)
            if rn <= rtol * ref or (it > 0 and dn <= _NEWTON_STOL * x.norm()):
                return True, it, rn, r0
            # the round-off floor: an exact Newton step that no longer halves a residual already
            # cut 1e5-fold (quadratic convergence has ended in round-off)
            if fresh and rn > 0.5 * r_prev and rn <= 1e-5 * ref:
                return True, it, rn, r0
            if it == max_it:
                return False, it, rn, r0
            fresh = False
            if full or not have_J or (r_prev is not None and rn > 0.25 * r_prev):
                jacobian()                          # at the point of the last residual
                self._J_refreshed = it > 0 or self._J_refreshed
                have_J = fresh = True
            du.set(0.0)
            ksp.solve(R, du)
            x.axpy(-1.0, du)
            dn = du.norm()
            r_prev = rn
            it += 1

    def _agree(self, flag) -> bool:
        """``flag`` on every rank (a collective AND; no message in one process)."""
        return bool(flag) if self.comm.size == 1 else self.comm.allreduce(bool(flag), op=MPI.LAND)

    def _advance_nonlinear(self) -> None:
        """One step of the generalized-alpha / Newmark scheme with f_int(u) by Newton."""
        dt = self.dt
        af = self.alpha_f
        u, v = self.uh.vector, self.v_n.vector
        b, tmp2 = self._bnl, self._tmp2
        bR = self.cfg.rayleigh_beta

        # b = F_{n+1-af} + f_g + M rhs_M + C rhs_C  (R(x) = D x + f_int((1-af) x + af u_n) - b)
        F1 = self._step_rhs(b)
        if bR != 0.0:
            tmp2.scale(bR)
            self.K.multAdd(tmp2, b, b)
        fem.petsc.set_bc(b, [self.bc])

        u_old = self._u_old
        u.copy(u_old)
        # this step again (the same step number and dt: an implicit sub-iteration after
        # load_state; with subcycling each sub-step has its own entry): from the last solution's
        # increment, u_n + (u_{n+1} - u_n)_last. Agreed on by every rank
        hit = self._warm.get(self.step) if self.cfg.newton_warm_start else None
        if hit is not None and hit[0] != dt:
            hit = None
        if self._agree(hit is not None):
            u.axpy(1.0, hit[1])                     # u = u_n + du_last
        else:
            hit = None
            u.axpy(dt, v)                           # predictor u_n + dt v_n (see the docstring)

        def residual(x, R):
            ue = self._tmp2
            x.copy(ue)
            if af != 0.0:
                ue.scale(1.0 - af)
                ue.axpy(af, u_old)
            self._fint(ue, R)
            self._D.multAdd(x, R, R)
            R.axpy(-1.0, b)
            fem.petsc.set_bc(R, [self.bc])

        # modified Newton: the Jacobian at the predictor is a function of (u_n, v_n, dt) only, so
        # the implicit coupling's sub-iterations, which repeat the step from the same state,
        # reuse its factorisation (deterministic: a continuation after load_state is bit-identical)
        key = self._J_key
        have_J = (self.cfg.newton == "modified" and key is not None and key[0] == dt
                  and np.array_equal(key[1], u_old.array) and np.array_equal(key[2], v.array))
        # a collective decision: a rank re-assembling J alone would hang the others
        have_J = self._agree(have_J)
        ok, its, rn, r0 = self._newton(u, residual, lambda: self._assemble_J(1.0 - af, self._D, self.ksp),
                                       self.ksp, scale=b.norm(), have_J=have_J)
        self._J_key = (None if self._J_refreshed or self.cfg.newton == "full"
                       else (dt, u_old.array.copy(), v.array.copy()))
        self.newton_its_last = its
        self.newton_its_total += its
        self.newton_residual_last = rn
        if ok and self.cfg.newton_warm_start:
            # (re)insert this step's increment as the newest entry, in the vector of its old entry
            # or of the oldest one evicted: no PETSc vector is created once the table is full
            old = self._warm.pop(self.step, None)
            if old is None and len(self._warm) >= _WARM_KEEP:
                old = self._warm.pop(next(iter(self._warm)))
            du = old[1] if old is not None else u.duplicate()
            u.copy(du)
            du.axpy(-1.0, u_old)
            self._warm[self.step] = (dt, du)
        if not ok:
            u_old.copy(u)                           # leave the state at t_n
            self._ghosts_stale = True
            raise StructureDivergence(f"structure Newton did not converge at t = {self.t + dt:.6g}, step "
                               f"{self.step + 1}, residual {rn:.3e} (relative {rn / r0 if r0 else 0.0:.3e}) "
                               f"after {its} iterations (structure.newton_max_it = "
                               f"{self.cfg.newton_max_it}, newton_rtol = {self.cfg.newton_rtol:g})")
        self._finish_step(F1)

    def internal_force(self) -> np.ndarray:
        """f_int(u) at the owned dofs, (n_owned_nodes, gdim), without the clamped condition (the
        clamped rows hold the reactions): (P(u), grad w) in nonlinear mode, (sigma(u), epsilon(w))
        in linear mode (that form is built on the first call)."""
        out = self._tmp
        if self.nonlinear:
            self._fint(self.uh.vector, out)
        else:
            if self._fint_lin_form is None:
                w = ufl.TestFunction(self.V)
                self._fint_lin_form = fem.form(ufl.inner(self.sigma(self.uh), epsilon(w)) * ufl.dx)
            self.uh.x.scatter_forward()
            with out.localForm() as loc:
                loc.set(0.0)
            fem.petsc.assemble_vector(out, self._fint_lin_form)
            out.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        return out.array.reshape(-1, self.bs).copy()

    def _scatter(self) -> None:
        if getattr(self, "_ghosts_stale", True):
            for f in (self.uh, self.v_n, self.a_n):
                f.x.scatter_forward()
            self._ghosts_stale = False

    def read_displacement(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) at the interface nodes, (m, gdim) each, identical on every rank."""
        bs = self.bs
        u_loc = self.uh.vector.array.reshape(-1, bs)[self._if_local]
        v_loc = self.v_n.vector.array.reshape(-1, bs)[self._if_local]
        m = len(self._if_nodes)
        if self.comm.size == 1:
            u = np.empty((m, self.gdim)); v = np.empty((m, self.gdim))
            u[self._if_pos] = u_loc; v[self._if_pos] = v_loc
            return u, v
        parts = self.comm.allgather((self._if_pos, u_loc, v_loc))
        u = np.empty((m, self.gdim)); v = np.empty((m, self.gdim))
        for p, uu, vv in parts:
            u[p] = uu; v[p] = vv
        return u, v

    # -- static solve, initial acceleration -----------------------------------------------------
    def _loads_now(self, out: PETSc.Vec) -> PETSc.Vec:
        self._update_traction(self.t)
        self._interface_load(out)
        return out

    def solve_static(self, load_steps: int = 1) -> None:
        """K u = F (held loads at the current time, plus gravity); v = a = 0. The work counter
        is set to the work of a slowly applied load, 1/2 F.u, so "total" starts at 0.

        Nonlinear mode: f_int(u) = F + f_g by Newton (J = K_T) from u = 0, the load applied in
        ``load_steps`` equal increments (an increment whose Newton fails is halved, up to 10
        times). The work of the slowly (proportionally) applied dead load is the strain energy
        at equilibrium; it is split between ``work`` and ``work_gravity`` as F.u : f_g.u."""
        if isinstance(load_steps, bool) or not isinstance(load_steps, int) or load_steps < 1:
            raise ValueError(f"solve_static: load_steps = {load_steps!r}, expected an integer >= 1")
        if self.nonlinear:
            self._solve_static_nonlinear(load_steps)
            return
        if self._ksp_K is None:
            self._ksp_K = self._make_ksp(self._prefix + "static_", None)
            if self.solver_kind == "cg-amg":
                self.K.setNearNullSpace(self._rigid_body_modes())
            self._configure(self._ksp_K, self.K)
        F = self._loads_now(self._F_n)
        F.copy(self._b)
        if self.f_gravity is not None:
            self._b.axpy(1.0, self.f_gravity)
        fem.petsc.set_bc(self._b, [self.bc])
        self._ksp_K.solve(self._b, self.uh.vector)
        self.v_n.vector.set(0.0)
        self.a_n.vector.set(0.0)
        self.work = 0.5 * F.dot(self.uh.vector)
        self.work_gravity = 0.5 * self.f_gravity.dot(self.uh.vector) if self.f_gravity is not None else 0.0
        self._ghosts_stale = True

    def _solve_static_nonlinear(self, load_steps: int) -> None:
        if self._ksp_K is None:
            self._ksp_K = self._make_ksp(self._prefix + "static_", None)
        F = self._loads_now(self._F_n)
        Ftot = self._bnl
        F.copy(Ftot)
        if self.f_gravity is not None:
            Ftot.axpy(1.0, self.f_gravity)
        fem.petsc.set_bc(Ftot, [self.bc])
        u, u_old = self.uh.vector, self._u_old
        u.set(0.0)
        lam_box = [0.0]

        def residual(x, R):
            self._fint(x, R)
            R.axpy(-lam_box[0], Ftot)
            fem.petsc.set_bc(R, [self.bc])

        lam, dlam, halvings, its_all = 0.0, 1.0 / load_steps, 0, 0
        while lam < 1.0:
            target = 1.0 if lam + dlam > 1.0 - 1e-12 else lam + dlam
            lam_box[0] = target
            u.copy(u_old)
            ok, its, rn, r0 = self._newton(u, residual, lambda: self._assemble_J(1.0, None, self._ksp_K),
                                           self._ksp_K, full=True)   # statics: full Newton
            its_all += its
            self.newton_its_total += its
            self.newton_residual_last = rn
            if ok:
                lam = target
                continue
            u_old.copy(u)
            halvings += 1
            dlam *= 0.5
            if halvings > 10:
                self._ghosts_stale = True
                raise StructureDivergence(f"structure Newton did not converge at t = {self.t:.6g}, step "
                                   f"{self.step} (static solve, load factor {target:.4g}), residual "
                                   f"{rn:.3e} (relative {rn / r0 if r0 else 0.0:.3e}); try more "
                                   f"load_steps or a larger structure.newton_max_it")
        self.newton_its_last = its_all
        self.v_n.vector.set(0.0)
        self.a_n.vector.set(0.0)
        self._ghosts_stale = True
        psi = self._strain_energy()
        wF = F.dot(u)
        wg = self.f_gravity.dot(u) if self.f_gravity is not None else 0.0
        r = psi / (wF + wg) if wF + wg != 0.0 else 0.0
        self.work, self.work_gravity = r * wF, r * wg

    def equilibrate(self) -> None:
        """a_n = M^-1 (F_n - K u_n - C v_n) with the loads held now: the consistent initial
        acceleration (e.g. after removing the static load to release a free vibration);
        f_int(u_n) in place of K u_n in nonlinear mode (C = aR M + bR K in both)."""
        if self._ksp_M is None:
            self._ksp_M = self._make_ksp(self._prefix + "mass_", None, mass=True)
            self._configure(self._ksp_M, self.M)
        F = self._loads_now(self._F_n)
        F.copy(self._b)
        if self.f_gravity is not None:
            self._b.axpy(1.0, self.f_gravity)
        if self.nonlinear:
            self._fint(self.uh.vector, self._tmp)
        else:
            self.K.mult(self.uh.vector, self._tmp)
        self._b.axpy(-1.0, self._tmp)
        aR, bR = self.cfg.rayleigh_alpha, self.cfg.rayleigh_beta
        if aR or bR:
            self.M.mult(self.v_n.vector, self._tmp); self._b.axpy(-aR, self._tmp)
            self.K.mult(self.v_n.vector, self._tmp); self._b.axpy(-bR, self._tmp)
        fem.petsc.set_bc(self._b, [self.bc])
        self._ksp_M.solve(self._b, self.a_n.vector)
        self._ghosts_stale = True

    # -- state ----------------------------------------------------------------------------------
    def save_state(self) -> dict:
        """A copy of everything a step changes (owned values; restore with load_state)."""
        return {"u": self.uh.vector.array.copy(), "v": self.v_n.vector.array.copy(),
                "a": self.a_n.vector.array.copy(), "F_n": self._F_n.array.copy(),
                "f_nodal": self._f_nodal.array.copy(), "traction": self._traction,
                "t": self.t, "step": self.step, "dt": self.dt, "work": self.work,
                "work_gravity": self.work_gravity, "dissipated": self.dissipated}

    def load_state(self, state: dict) -> None:
        self.uh.vector.array[:] = state["u"]
        self.v_n.vector.array[:] = state["v"]
        self.a_n.vector.array[:] = state["a"]
        self._F_n.array[:] = state["F_n"]
        self._f_nodal.array[:] = state["f_nodal"]
        self._traction = state["traction"]
        self.t, self.step = state["t"], state["step"]
        self.work, self.work_gravity, self.dissipated = state["work"], state["work_gravity"], state["dissipated"]
        if state["dt"] != self.dt:
            self._set_dt(state["dt"])
        self._ghosts_stale = True

    # -- diagnostics ----------------------------------------------------------------------------
    def energies(self) -> dict:
        """kinetic = 1/2 v.M v, strain = 1/2 u.K u, work (interface loads, cumulative),
        work_gravity, dissipated (Rayleigh damping), total = kinetic + strain + dissipated
        - work - work_gravity (constant for Newmark average acceleration). Nonlinear mode:
        strain = (psi(u), 1), the St Venant-Kirchhoff energy."""
        self.M.mult(self.v_n.vector, self._tmp)
        kin = 0.5 * self.v_n.vector.dot(self._tmp)
        if self.nonlinear:
            strain = self._strain_energy()
        else:
            self.K.mult(self.uh.vector, self._tmp)
            strain = 0.5 * self.uh.vector.dot(self._tmp)
        return {"kinetic": kin, "strain": strain, "work": self.work,
                "work_gravity": self.work_gravity, "dissipated": self.dissipated,
                "total": kin + strain + self.dissipated - self.work - self.work_gravity}

    def _strain_energy(self) -> float:
        self.uh.x.scatter_forward()
        return self.comm.allreduce(fem.assemble_scalar(self._psi_form), op=MPI.SUM)

    def point_displacement(self, points) -> np.ndarray:
        """u at points (p, gdim) -> (p, gdim), on all ranks (NaN outside the mesh)."""
        pts = np.zeros((len(points), 3))
        pts[:, :self.gdim] = np.asarray(points, dtype=np.float64).reshape(-1, self.gdim)
        self._scatter()
        if self._tree is None:
            self._tree = geometry.BoundingBoxTree(self.domain, self.tdim)
        cands = geometry.compute_collisions(self._tree, pts)
        cells = geometry.compute_colliding_cells(self.domain, cands, pts)
        vals = np.full((len(pts), self.gdim), np.nan)
        found = np.zeros(len(pts), dtype=bool)
        for i in range(len(pts)):
            c = cells.links(i)
            if len(c):
                vals[i] = self.uh.eval(pts[i], c[:1])
                found[i] = True
        if self.comm.size == 1:
            return vals
        parts = self.comm.allgather((found, vals))
        out = np.full_like(vals, np.nan)
        done = np.zeros(len(pts), dtype=bool)
        for f, v in parts:                          # the lowest rank that holds a point gives it
            take = f & ~done
            out[take] = v[take]
            done |= take
        return out

    def writer(self, path) -> "StructureWriter":
        return StructureWriter(self, path)

    def write_xdmf(self, path, append: bool = False) -> None:
        """Append displacement and von Mises stress at the current time to ``path`` (a new file
        at the first call, unless ``append``: a restart adds to the frames there)."""
        key = str(path)
        if key not in self._writers:
            self._writers[key] = StructureWriter(self, path, append=append)
        self._writers[key].write(self.t)

    def finalize(self) -> None:
        for w in self._writers.values():
            w.close()
        self._writers.clear()


def last_index(path) -> Path:
    """Where :class:`StructureWriter` keeps the copy of the XDMF index ``path`` that holds its
    last whole frame."""
    path = Path(path)
    return path.with_name(path.name + ".last")


class StructureWriter:
    """XDMF time series of the displacement (interpolated to P1 for ParaView) and the von
    Mises stress (cell-wise, DG0):

        s = sigma - tr(sigma_3d)/3 I,   sigma_vm = sqrt(3/2 s:s),
        with sigma_zz = lambda tr(epsilon) in plane strain, 0 in plane stress.

    Nonlinear mode: the Cauchy stress sigma = F S F^T / det F (on the reference mesh), with
    sigma_zz = lambda tr(E) / det F in plane strain (F_zz = 1, S_zz = lambda tr E: exact for
    St Venant-Kirchhoff), 0 in plane stress, where det F includes the thickness stretch
    F_zz = sqrt(1 + 2 E_zz), E_zz = -lambda*/(2 mu) tr E."""

    def __init__(self, solver: ElasticSolver, path, append: bool = False):
        self.solver = s = solver
        domain = s.domain
        self.path = Path(path)
        if s.comm.rank == 0:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        s.comm.barrier()
        self.V1 = fem.VectorFunctionSpace(domain, ("Lagrange", 1))
        self.u1 = fem.Function(self.V1, name="displacement")
        Q = fem.FunctionSpace(domain, ("DG", 0))
        self.vm = fem.Function(Q, name="von_mises")
        if s.nonlinear:
            Id = ufl.Identity(s.gdim)
            Fd = Id + ufl.grad(s.uh)
            E = s.green(s.uh)
            Jd = ufl.det(Fd)
            if s.plane == "stress":
                Jd = Jd * ufl.sqrt(1.0 + 2.0 * (-s.lmbda / (2.0 * s.mu) * ufl.tr(E)))
            sig = Fd * s.pk2(E) * Fd.T / Jd
            szz_nl = s._szz * ufl.tr(E) / Jd
        else:
            sig = s.sigma(s.uh)
        if s.gdim == 2:
            szz = s._szz * ufl.tr(epsilon(s.uh)) if not s.nonlinear else szz_nl
            sxx, syy, sxy = sig[0, 0], sig[1, 1], sig[0, 1]
            vm = ufl.sqrt(0.5 * ((sxx - syy) ** 2 + (syy - szz) ** 2 + (szz - sxx) ** 2) + 3 * sxy ** 2)
        else:
            dev = sig - ufl.tr(sig) / 3 * ufl.Identity(3)
            vm = ufl.sqrt(1.5 * ufl.inner(dev, dev))
        self.vm_expr = fem.Expression(vm, Q.element.interpolation_points())
        # the file is open only while a frame is written: between frames the XDMF and its HDF5
        # are whole on disk (readable after the process is killed at any moment)
        if not (append and self.path.is_file()):
            with io.XDMFFile(s.comm, str(self.path), "w") as f:
                f.write_mesh(domain)

    def write(self, t: float | None = None) -> None:
        s = self.solver
        s._scatter()
        self.u1.interpolate(s.uh)
        self.vm.interpolate(self.vm_expr)
        t = s.t if t is None else t
        with io.XDMFFile(s.comm, str(self.path), "a") as f:
            f.write_function(self.u1, t)
            f.write_function(self.vm, t)
        if s.comm.rank == 0:
            self._keep_last()

    @property
    def last_path(self) -> Path:
        """The index as it was after the last whole frame (``structure.xdmf.last``)."""
        return last_index(self.path)

    def _keep_last(self) -> None:
        """A copy of the index after a whole frame, replaced atomically: dolfinx rewrites the
        index in place, so a process killed in that moment leaves it cut short, and a restart
        reads this copy instead (workflows.checkpoint.cut_structure_xdmf)."""
        tmp = self.last_path.with_name(self.last_path.name + ".tmp")
        tmp.write_bytes(self.path.read_bytes())
        tmp.replace(self.last_path)

    def close(self) -> None:
        pass                         # nothing held open between frames
