r"""The SMAC-SPH sweeps: pure Numba kernels over the cached neighbour pairs.

Notation: V = m/rho0 = dx^d (particle volume), x_ij = x_i - x_j, r = |x_ij|,
grad_i W_ij = F_ij x_ij with F = (dW/dr)/r <= 0 (``fluid.kernels``). Kinds: 0 fluid,
1 fixed wall, 2 moving boundary. One step (seed eqs. 3-5) calls, in order:

``wall_pressure``  Adami et al. (2012) wall pressure from the fluid around each wall particle::

        p_w = [ sum_f p_f W_wf + rho0 (g - a_w) . sum_f (x_w - x_f) W_wf ] / sum_f W_wf

    (hydrostatic extrapolation into the wall; a_w the wall's acceleration).

``predictor``  eq. (3), u* = u + dt ( -grad p_n / rho + nu lap u + g ), with the symmetric
    (momentum-conserving) gradient  grad p_i / rho = sum_j V_j (p_i + p_j)/rho0 F_ij x_ij
    and Morris' viscous term  nu lap u_i = sum_j V_j 2 nu F_ij r^2/(r^2 + eta^2) (u_i - u_j)
    (walls take part with their own velocity: no slip); with ``turbulence = "sps"`` the pair's
    2 nu becomes 2 nu + nu_t,i + nu_t,j (``eddy_viscosity``; a wall takes nu_t,i). It also returns per particle
    the position divergence div r_i = -sum_j V_j F_ij r^2 (= d for a full support; below
    ``threshold * d`` a particle is a free-surface particle), the kernel-gradient correction
    L_i = M_i^{-1}, M_i = -sum_j V_j F_ij x_ij (x) x_ij (exact gradients of linear fields),
    the kernel-sum density rho_i = rho0 V sum_j W_ij, and the shifting gradient grad C_i.

``ppe_count`` / ``ppe_fill``  eqs. (6)-(7): for every interior fluid particle (free-surface
    particles are Dirichlet rows, p_{n+1} = 0, so p' = -p_n there)::

        -lap p'_i = sum_j a_ij (p'_i - p'_j),  a_ij = -2 V_j F_ij  (> 0, symmetric)

    over fluid neighbours; wall neighbours mirror the fluid particle (p'_w = p'_i: the
    homogeneous Neumann condition), so they drop out and the matrix stays symmetric positive
    definite. Right side: -(rho0/dt) S_i div u*_i - alpha (rho0 - rho_i)/dt^2 S_i + Dirichlet
    terms, with S_i = sum_j a_ij r_ij^2 / (2d) for the "normalised" Laplacian (1 for "seed").

(In 2-D the four sweeps run as ``fluid.sph2d``'s scalar versions, bit-identical; the
``*_nd`` kernels are the general ones.)

``corrector``  eqs. (4)-(5): u = u* - dt/rho0 grad p' (symmetric form, walls mirrored),
    p_{n+1} = p_n + p', then the move x_{n+1} = x_n + dt u_{n+1} + dr_shift, with Lind et al.'s
    (2012) Fickian shifting dr = -A h |u| dt grad C, only tangential near a free surface.

The four sweeps are called through keyword-only wrappers that take the particles' arrays as a
``Particles`` struct, the pairs as ``Pairs`` and their outputs as a struct of the arrays they
write; the jitted bodies (``fluid.sph2d``, the ``*_nd`` kernels) take the arrays positionally.
"""
import math
from typing import NamedTuple

import numpy as np

from fluid import sph2d
from fluid.jit import njit, pjit, prange
from fluid.kinds import DIV_DIFFERENCE, DIV_PRINTED, FLUID
from fluid.kernels import w_and_f


class Particles(NamedTuple):
    """The particles' state, a struct of arrays (n particles, dim components)."""
    x: np.ndarray       # (n, dim) positions [m]
    v: np.ndarray       # (n, dim) velocities [m/s]
    p: np.ndarray       # (n,) pressure [Pa]
    kind: np.ndarray    # (n,) int8: fluid.kinds FLUID, WALL, MOVING


class Pairs(NamedTuple):
    """The neighbour pairs in CSR form (``fluid.neighbors``): particle i's pairs are
    start[i]:start[i + 1]."""
    start: np.ndarray   # (n + 1,) int64
    nbr: np.ndarray     # (m,) int64, the neighbour j of each pair
    W: np.ndarray       # (m,) kernel W_ij [1/m^dim]
    F: np.ndarray       # (m,) F_ij = (dW/dr)/r [1/m^(dim+2)]


class PredictorOut(NamedTuple):
    """What ``predictor`` writes, per particle."""
    vstar: np.ndarray   # (n, dim) u* [m/s]
    divr: np.ndarray    # (n,) position divergence div r [-]
    L: np.ndarray       # (n, dim, dim) kernel-gradient correction
    rho: np.ndarray     # (n,) kernel-sum density [kg/m^3]
    gradC: np.ndarray   # (n, dim) shifting gradient [1/m]


class PPESystem(NamedTuple):
    """The PPE's CSR matrix and right side (``ppe_count`` sizes it)."""
    indptr: np.ndarray
    indices: np.ndarray
    data: np.ndarray
    b: np.ndarray


class CorrectorOut(NamedTuple):
    """What ``corrector`` writes, per particle."""
    x: np.ndarray       # (n, dim) the moved positions [m]
    v: np.ndarray       # (n, dim) u_{n+1} [m/s]
    guarded: np.ndarray  # (n,) int8: 1 where the wall-gap guard acted


def _sweep(nd, two_d, two_d_rows, particles: Particles, rows, args) -> None:
    """Call a sweep's body: ``nd`` in 3-D, ``two_d`` in 2-D, ``two_d_rows`` on ``rows`` alone
    (2-D only)."""
    if particles.x.shape[1] != 2:
        if rows is not None:
            raise ValueError("a sweep of some rows alone exists in 2-D only")
        nd(*args)
    elif rows is None:
        two_d(*args)
    else:
        two_d_rows(rows, *args)


def predictor(*, particles: Particles, pairs: Pairs, V, rho0, nu, nu_t, eta2, g, dt, w_dx, W0,
              correct, gscale, out: PredictorOut, rows=None) -> None:
    """Eq. (3) and the per-particle geometry into ``out`` (``sph2d.predictor`` in 2-D, else
    ``predictor_nd``); ``rows``: those rows alone (2-D). V particle volume [m^dim], nu
    viscosity and nu_t (n,) eddy viscosity [m^2/s], eta2 [m^2] the viscous term's
    regulariser, g (dim,) [m/s^2], w_dx and W0 the kernel at dx and 0, correct: use L for
    the gradient (else scale it by gscale)."""
    args = (*particles, *pairs, V, rho0, nu, nu_t, eta2, g, dt, w_dx, W0, correct, gscale, *out)
    _sweep(predictor_nd, sph2d.predictor, sph2d.predictor_rows, particles, rows, args)


def divergence(*, particles: Particles, vstar, row_of, pairs: Pairs, L, V, form, out,
               rows=None) -> None:
    """div u* of the PPE rows into ``out`` (n,) [1/s], in the form ``form``
    (``fluid.kinds.DIV_*``): ``sph2d.divergence`` in 2-D, else ``divergence_nd``."""
    args = (particles.x, vstar, particles.kind, row_of, pairs.start, pairs.nbr, pairs.F, L, V,
            form, out)
    _sweep(divergence_nd, sph2d.divergence, sph2d.divergence_rows, particles, rows, args)


def ppe_fill(*, particles: Particles, row_of, pairs: Pairs, V, rho0, dt, div, rho, alpha,
             normalise, system: PPESystem, scale, uniform=None, rows=None) -> None:
    """The PPE rows into ``system`` and each row's scale S_i into ``scale`` (eqs. 6-7):
    ``sph2d.ppe_fill`` in 2-D, else ``ppe_fill_nd``. rho (n,) the kernel-sum density over the
    lattice's [kg/m^3], alpha the density relaxation, normalise: the normalised Laplacian.
    ``uniform``: ``(uni, S)`` from :func:`uniform_terms`: the matrix less the symmetric part
    of the divergence that the gradient's uniform part leaves (``fluid.ppe_uniform_term``)."""
    if uniform is None:
        uni, S, with_uni = _NO_UNIFORM[particles.x.shape[1]], _NO_S, False
    else:
        (uni, S), with_uni = uniform, True
    args = (particles.x, particles.p, particles.kind, row_of, pairs.start, pairs.nbr, pairs.F, V,
            rho0, dt, div, rho, alpha, normalise, uni, S, with_uni, *system, scale)
    _sweep(ppe_fill_nd, sph2d.ppe_fill, sph2d.ppe_fill_rows, particles, rows, args)


_NO_UNIFORM = {d: np.zeros((1, d)) for d in (1, 2, 3)}
_NO_S = np.zeros(1)


def uniform_terms(*, particles: Particles, pairs: Pairs, L, V, gscale, correct, normalise,
                  out_uni, out_S) -> None:
    r"""What the PPE needs to account for the symmetric gradient's uniform part.

    The corrector's gradient sum_j V (p_i + p_j) F_ij x_ij is the difference form
    sum_j V (p_j - p_i) F_ij x_ij plus p_i u_i, u_i = 2 sum_j V F_ij x_ij (scaled by gscale,
    or by L_i where the gradient is corrected): a push on each fluid particle in proportion
    to its own pressure, where its support is cut (the free surface) or disordered. The PPE's
    compact Laplacian does not contain it, and the divergence it leaves,
    (K p)_i = S_i sum_j V (p_j u_j - p_i u_i) . F_ij x_ij, feeds the next step: for the low
    pressure modes of a deep reservoir the correction overshoots and a period-2 oscillation
    grows (docs/decisions/0039-sabo-fine-dx-pressure-oscillation.md). With
    ``fluid.ppe_uniform_term`` the PPE's matrix is A - (K + K^T)/2, symmetric, with the pattern
    of A. Writes u into ``out_uni`` (n, dim) (0 at walls) and each particle's row scale S_i
    (as ``ppe_fill`` computes it) into ``out_S`` (n,)."""
    args = (particles.x, particles.kind, pairs.start, pairs.nbr, pairs.F, L, V, gscale, correct,
            normalise, out_uni, out_S)
    (sph2d.uniform_terms if particles.x.shape[1] == 2 else uniform_terms_nd)(*args)


@njit(inline="always")
def _dot(u, j, dim, t0, t1, t2):
    """u_j . (t0, t1, t2)[:dim], summed from 0.0 in the order of the components."""
    s = 0.0
    s += u[j, 0] * t0
    if dim > 1:
        s += u[j, 1] * t1
    if dim > 2:
        s += u[j, 2] * t2
    return s


@pjit
def uniform_terms_nd(x, kind, start, nbr, F, L, V, gscale, correct, normalise, uni, S):
    """``uniform_terms`` for any dim (<= 3; its vectors held in scalars: nothing allocated
    per particle)."""
    n, dim = x.shape
    for i in prange(n):
        q0 = q1 = q2 = 0.0
        lat = 0.0
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            r2 = 0.0
            t = x[i, 0] - x[j, 0]
            r2 += t * t
            q0 += V * 2.0 * F[k] * t
            if dim > 1:
                t = x[i, 1] - x[j, 1]
                r2 += t * t
                q1 += V * 2.0 * F[k] * t
            if dim > 2:
                t = x[i, 2] - x[j, 2]
                r2 += t * t
                q2 += V * 2.0 * F[k] * t
            lat += -2.0 * V * F[k] * r2
        S[i] = (lat / (2.0 * dim) if lat > 0.0 else 1.0) if normalise else 1.0
        for d in range(dim):
            uni[i, d] = 0.0
        if kind[i] != FLUID:
            continue
        for d in range(dim):
            if correct:
                uni[i, d] += L[i, d, 0] * q0
                if dim > 1:
                    uni[i, d] += L[i, d, 1] * q1
                if dim > 2:
                    uni[i, d] += L[i, d, 2] * q2
            else:
                uni[i, d] = (q0, q1, q2)[d] * gscale


def corrector(*, particles: Particles, vstar, pc, row_of, surface, pairs: Pairs, L, V, rho0, dt,
              h, correct, gscale, clamp, gradC, shift_coeff, dx, wall_gap,
              out: CorrectorOut) -> None:
    """Eqs. (4)-(5) and the move into ``out``, p_{n+1} = p_n + p' into ``particles.p``:
    ``sph2d.corrector`` in 2-D, else ``corrector_nd``. pc (n,) p' [Pa], clamp: negative
    pressures to 0, shift_coeff the shifting's A (0: none), wall_gap the guard's gap [dx]."""
    x, v, p, kind = particles
    (sph2d.corrector if x.shape[1] == 2 else corrector_nd)(
        x, v, vstar, p, pc, kind, row_of, surface, pairs.start, pairs.nbr, pairs.F, L, V, rho0,
        dt, h, correct, gscale, clamp, gradC, shift_coeff, dx, wall_gap, *out)


@pjit
def wall_pressure(x, p, kind, v, v_prev, dt, start, nbr, W, g, rho0, out_p, out_wet):
    """Adami wall pressure for every non-fluid particle, with the wall's acceleration
    a_w = (v - v_prev)/dt; ``out_wet`` = sum_f W_wf."""
    n, dim = x.shape
    for i in prange(n):
        if kind[i] == FLUID:
            continue
        num = 0.0
        den = 0.0
        ga = np.empty(dim)
        for d in range(dim):
            ga[d] = g[d] - (v[i, d] - v_prev[i, d]) / dt
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            if kind[j] != FLUID:
                continue
            w = W[k]
            s = 0.0
            for d in range(dim):
                s += ga[d] * (x[i, d] - x[j, d])
            num += (p[j] + rho0 * s) * w
            den += w
        out_p[i] = max(num / den, 0.0) if den > 0.0 else 0.0
        out_wet[i] = den


@njit
def repeat_rows(x, v, p, kind, wet, x0, v0, p0, kind0, wet0, changed, start, nbr, mark, rows):
    """The rows a repeated step must sweep again, against the inputs ``x0, v0, p0, kind0,
    wet0`` of the step's last sweep (its outputs still in the work arrays). ``changed``: the
    rows whose pairs the neighbour build changed (``neighbors.build``'s ``out["changed"]``).

        A  = {i: x_i, v_i, p_i, kind_i or wet_i differs (bit for bit)}
        D1 = A + N(A) + changed      the predictor's rows (row i reads its pairs and their
                                     x, v, p): u*, div r, L, rho, grad C
        D2 = D1 + N(D1)              the divergence's and the PPE's rows (row i reads L_i,
                                     u*_i, rho_i and its pairs' u*_j, x_j, p_j, kind_j)

    N: the neighbours in the present pairs (symmetric; a row whose pairs changed is in
    ``changed``). Writes ``rows[:n1]`` = D1, ``rows[n1:n2]`` = D2 - D1, each ascending, and
    returns (n1, n2). ``mark`` (int8, n): 1 in A, 2 in D1 - A, 3 in D2 - D1, else 0."""
    n, dim = x.shape
    for i in range(n):
        c = kind[i] != kind0[i] or p[i] != p0[i] or wet[i] != wet0[i]
        for d in range(dim):
            if x[i, d] != x0[i, d] or v[i, d] != v0[i, d]:
                c = True
        mark[i] = 1 if c else 0
    for q in range(changed.shape[0]):
        if mark[changed[q]] == 0:
            mark[changed[q]] = 2
    for i in range(n):
        if mark[i] == 1:
            for k in range(start[i], start[i + 1]):
                if mark[nbr[k]] == 0:
                    mark[nbr[k]] = 2
    for i in range(n):
        if mark[i] == 1 or mark[i] == 2:
            for k in range(start[i], start[i + 1]):
                if mark[nbr[k]] == 0:
                    mark[nbr[k]] = 3
    n1 = 0
    for i in range(n):
        if mark[i] == 1 or mark[i] == 2:
            rows[n1] = i
            n1 += 1
    n2 = n1
    for i in range(n):
        if mark[i] == 3:
            rows[n2] = i
            n2 += 1
    return n1, n2


@njit
def same_classes(rows, kind, divr, threshold_divr, wet, kind0, surface0, wet0):
    """Whether ``classify`` puts each of ``rows`` where it did in the step's last sweep
    (``kind0``: its kinds, ``surface0``: its free-surface flags, ``wet0``: its wet sums)."""
    for q in range(rows.shape[0]):
        i = rows[q]
        if kind[i] != kind0[i]:
            return False
        if kind[i] == FLUID:
            if (divr[i] < threshold_divr) != surface0[i]:
                return False
        elif (wet[i] > 0.0) != (wet0[i] > 0.0):
            return False
    return True


@njit
def surface_correction(kind, surface, gradC, p, g, rho0, dx, zero, pc):
    """The Dirichlet rows' p' = p_s - p_n at the free-surface fluid particles (``pc``, left
    as it is elsewhere). ``zero``: p_s = 0 at the particle. Otherwise ("half-spacing") p = 0
    on the free surface, which lies dx/2 beyond the particle along the outward normal
    n = -grad C/|grad C|, so p_s = max(-rho0 g.n dx/2, 0) (0 where grad C = 0): the hydrostatic
    part of the normal pressure gradient. (Adding the particle's own acceleration,
    rho0 (a - g).n dx/2, feeds back on itself and was measured to blow up.)"""
    n, dim = gradC.shape
    for i in range(n):
        if kind[i] != FLUID or not surface[i]:
            continue
        ps = 0.0
        if not zero:
            s = 0.0
            for d in range(dim):
                s += gradC[i, d] * gradC[i, d]
            norm = math.sqrt(s)
            if norm > 0.0:
                dot = 0.0
                for d in range(dim):
                    dot += (-gradC[i, d] / norm) * g[d]
                ps = max(-rho0 * dot * 0.5 * dx, 0.0)
        pc[i] = ps - p[i]


@pjit
def wall_wet(kind, start, nbr, W, out_wet):
    """``wall_pressure``'s ``out_wet`` = sum_f W_wf alone (the same sums, bit for bit)."""
    for i in prange(kind.shape[0]):
        if kind[i] == FLUID:
            continue
        den = 0.0
        for k in range(start[i], start[i + 1]):
            if kind[nbr[k]] == 0:
                den += W[k]
        out_wet[i] = den


@pjit
def eddy_viscosity(x, v, kind, start, nbr, F, V, cs_dx2, out):
    """Smagorinsky's sub-particle-scale eddy viscosity (Gotoh, Shao & Memita 2004; Dalrymple
    & Rogers 2006) at each fluid particle::

        nu_t,i = (C_s dx)^2 |S_i|,   |S| = sqrt(2 S:S),   S = (grad u + grad u^T) / 2,
        grad u_i = [sum_j V_j (u_j - u_i) (x) grad_i W_ij] L_i,   L_i = M_i^{-1}

    (the gradient corrected to be exact for linear fields, walls taking part with their own
    velocity, so the no-slip bed shears the layer above it). 0 at wall particles."""
    n, dim = x.shape
    for i in prange(n):
        out[i] = 0.0
        if kind[i] != FLUID:
            continue
        G = np.zeros((dim, dim))
        M = np.zeros((dim, dim))
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            f = F[k]
            xij = np.empty(dim)
            for d in range(dim):
                xij[d] = x[i, d] - x[j, d]
            for d in range(dim):
                dv = V * (v[j, d] - v[i, d]) * f
                for e in range(dim):
                    G[d, e] += dv * xij[e]
                    M[d, e] -= V * f * xij[d] * xij[e]
        det = np.linalg.det(M)
        if abs(det) > (0.05 if dim == 2 else 0.01):
            A = G @ np.linalg.inv(M)
        else:
            A = G
        s2 = 0.0
        for d in range(dim):
            for e in range(dim):
                sde = 0.5 * (A[d, e] + A[e, d])
                s2 += sde * sde
        out[i] = cs_dx2 * math.sqrt(2.0 * s2)


#: the log law of the wall for a hydraulically smooth wall, u/u_tau = ln(E y+)/kappa
#: (von Karman's kappa and E = 9.793, B = ln(E)/kappa = 5.57, as in OpenFOAM's wall functions);
#: below y+ = LAM_YPLUS (where the log law meets u+ = y+) the shear is the laminar one
KAPPA = 0.41
LOG_E = 9.793
LAM_YPLUS = 11.53


@njit
def log_law_utau(U, y, nu):
    r"""Friction velocity u_tau of a smooth wall for a tangential speed U at wall distance y::

        U / u_tau = ln(E y u_tau / nu) / kappa   (y+ = y u_tau / nu >= 11.53), else
        u_tau^2 = nu U / y                        (the viscous sublayer, u+ = y+)

    Newton on f(u) = u ln(E y u / nu) - kappa U from the laminar value, which is a lower
    bound of the log-law root (f is increasing and convex for E y u/nu > 1/e)."""
    if U <= 0.0 or y <= 0.0:
        return 0.0
    ul = math.sqrt(nu * U / y)
    if y * ul / nu < LAM_YPLUS:
        return ul
    u = ul
    for _ in range(30):
        lg = math.log(LOG_E * y * u / nu)
        f = u * lg - KAPPA * U
        du = f / (lg + 1.0)
        u -= du
        if abs(du) <= 1e-12 * u:
            break
    return u


# Long by design: one parallel pass gathers each fluid particle's wall pairs (the wall normal,
# the viscous sum taken out, the nearest wall particle) and applies the log-law shear from
# them; its vectors are held in scalars so that the loop allocates nothing per particle.
@pjit
def wall_function(x, v, kind, start, nbr, W, F, V, nu, nu_t, eta2, dx, dt, vstar, tau):
    r"""Log-law wall shear on the fluid particles next to a wall (``wall_model = "log-law"``).

    SPH at dx ~ mm cannot resolve a turbulent wall layer (y+ of the first particle ~ 50-150
    in a dam break), so the no-slip viscous sum there gives a laminar shear. For a fluid
    particle i whose distance to the wall surface is y < dx (the first layer; wall particles
    sit on cell centres, so the surface is dx/2 beyond the nearest wall particle along the
    wall normal n = sum_w x_iw W_iw / |...|), the wall pairs' viscous term is replaced by

        a_i = - (u_tau^2 / dx) t,   t = u_t / |u_t|,   u_t = (v_i - v_w) - ((v_i - v_w) . n) n

    (the wall shear rho u_tau^2 acting on the particle's face of length dx, its mass
    rho dx^d over dx^(d-1); u_tau from ``log_law_utau`` at (|u_t|, y); v_w the nearest wall
    particle's velocity), capped so that one step cannot reverse u_t. Edits ``vstar`` of those
    particles in place (the predictor's wall-pair viscous sum taken out again); ``tau``:
    u_tau^2 there (kinematic wall shear, m^2/s^2), 0 elsewhere."""
    n, dim = x.shape
    for i in prange(n):
        tau[i] = 0.0
        if kind[i] != FLUID:
            continue
        # vectors of dim <= 3 held in scalars: no allocation per particle in the step loop
        n0 = n1 = n2 = 0.0              # sum_w x_iw W_iw, the wall normal once normalised
        l0 = l1 = l2 = 0.0              # the predictor's wall-pair viscous sum
        wmax = 0.0
        jn = -1
        nti = nu_t[i]
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            if kind[j] == FLUID:
                continue
            d0 = x[i, 0] - x[j, 0]
            d1 = x[i, 1] - x[j, 1] if dim > 1 else 0.0
            d2 = x[i, 2] - x[j, 2] if dim > 2 else 0.0
            r2 = d0 ** 2 + d1 ** 2 + d2 ** 2
            visc = V * (2.0 * nu + 2.0 * nti) * F[k] * r2 / (r2 + eta2)
            n0 += d0 * W[k]
            l0 += visc * (v[i, 0] - v[j, 0])
            if dim > 1:
                n1 += d1 * W[k]
                l1 += visc * (v[i, 1] - v[j, 1])
            if dim > 2:
                n2 += d2 * W[k]
                l2 += visc * (v[i, 2] - v[j, 2])
            if W[k] > wmax:
                wmax = W[k]
                jn = j
        if jn < 0:                      # no wall neighbour (most fluid particles)
            continue
        nn = n0 * n0 + n1 * n1 + n2 * n2
        if nn <= 0.0:
            continue
        nn = math.sqrt(nn)
        n0 /= nn
        n1 /= nn
        n2 /= nn
        e0 = x[i, 0] - x[jn, 0]
        e1 = x[i, 1] - x[jn, 1] if dim > 1 else 0.0
        e2 = x[i, 2] - x[jn, 2] if dim > 2 else 0.0
        w0 = v[i, 0] - v[jn, 0]
        w1 = v[i, 1] - v[jn, 1] if dim > 1 else 0.0
        w2 = v[i, 2] - v[jn, 2] if dim > 2 else 0.0
        dist = e0 * n0 + e1 * n1 + e2 * n2
        un = w0 * n0 + w1 * n1 + w2 * n2
        y = dist - 0.5 * dx
        if not (0.0 < y < dx):
            continue
        t0 = w0 - un * n0
        t1 = w1 - un * n1
        t2 = w2 - un * n2
        U = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
        if U <= 0.0:
            continue
        u_tau = log_law_utau(U, y, nu)
        ut2 = u_tau * u_tau
        dv = min(dt * ut2 / dx, U)
        vstar[i, 0] -= dt * l0 + dv * t0 / U
        if dim > 1:
            vstar[i, 1] -= dt * l1 + dv * t1 / U
        if dim > 2:
            vstar[i, 2] -= dt * l2 + dv * t2 / U
        tau[i] = ut2


@pjit
def predictor_nd(x, v, p, kind, start, nbr, W, F, V, rho0, nu, nu_t, eta2, g, dt, w_dx, W0, correct, gscale,
              vstar, divr, L, rho, gradC):
    """Eq. (3) and the per-particle geometry (see module docstring)."""
    n, dim = x.shape
    for i in prange(n):
        if kind[i] != FLUID:
            for d in range(dim):
                vstar[i, d] = v[i, d]
            continue
        acc = np.zeros(dim)
        accp = np.zeros(dim)
        M = np.zeros((dim, dim))
        gc = np.zeros(dim)
        dr = 0.0
        ws = W0
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            f = F[k]
            r2 = 0.0
            xij = np.empty(dim)
            for d in range(dim):
                xij[d] = x[i, d] - x[j, d]
                r2 += xij[d] * xij[d]
            pp = V * (p[i] + p[j]) / rho0 * f
            # (nu_i + nu_j) with nu = nu0 + nu_t; a wall takes the fluid particle's nu_t
            nut = nu_t[i] + (nu_t[j] if kind[j] == FLUID else nu_t[i])
            visc = V * (2.0 * nu + nut) * f * r2 / (r2 + eta2)
            t = W[k] / w_dx
            t2 = t * t
            shift = V * f * (1.0 + 0.2 * t2 * t2)
            for d in range(dim):
                accp[d] -= pp * xij[d]
                acc[d] += visc * (v[i, d] - v[j, d])
                gc[d] += shift * xij[d]
                for e in range(dim):
                    M[d, e] -= V * f * xij[d] * xij[e]
            dr -= V * f * r2
            ws += W[k]
        divr[i] = dr
        rho[i] = rho0 * V * ws
        # L = M^-1 where M is well conditioned, else identity
        if dim == 2:
            det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
            if abs(det) > 0.05:
                L[i, 0, 0] = M[1, 1] / det
                L[i, 1, 1] = M[0, 0] / det
                L[i, 0, 1] = -M[0, 1] / det
                L[i, 1, 0] = -M[1, 0] / det
            else:
                L[i, 0, 0] = 1.0
                L[i, 1, 1] = 1.0
                L[i, 0, 1] = 0.0
                L[i, 1, 0] = 0.0
        else:
            det = np.linalg.det(M)
            if abs(det) > 0.01:
                L[i] = np.linalg.inv(M)
            else:
                L[i] = np.eye(dim)
        # the pressure gradient, with the kernel-gradient correction when asked (correct=1)
        for d in range(dim):
            gp = accp[d] * gscale
            if correct:
                gp = 0.0
                for e in range(dim):
                    gp += L[i, d, e] * accp[e]
            vstar[i, d] = v[i, d] + dt * (gp + acc[d] + g[d])
            gradC[i, d] = gc[d]


@njit
def classify(kind, divr, threshold_divr, wet, row_of):
    """Free-surface flags and PPE row numbers (-1: not an unknown). Unknowns are the interior
    fluid particles and the *wet* wall particles (a fluid particle within their support).
    Returns (surface, nrow)."""
    n = kind.shape[0]
    nrow = 0
    surface = np.zeros(n, np.bool_)
    for i in range(n):
        if kind[i] == FLUID:
            if divr[i] < threshold_divr:
                surface[i] = True
                row_of[i] = -1
            else:
                row_of[i] = nrow
                nrow += 1
        elif wet[i] > 0.0:
            row_of[i] = nrow
            nrow += 1
        else:
            row_of[i] = -1
    return surface, nrow


@njit
def _flood(head, tail, queue, start, nbr, row_of, reached):
    """Breadth first from queue[head:tail]: reach every PPE unknown connected to it (appended
    to the queue); returns the new tail."""
    while head < tail:
        i = queue[head]
        head += 1
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            if row_of[j] >= 0 and not reached[j]:
                reached[j] = True
                queue[tail] = j
                tail += 1
    return tail


def anchor_clusters(x, kind, g, start, nbr, surface, row_of):
    """Give every cluster of PPE unknowns a Dirichlet anchor; returns the new row count
    (``_anchor_clusters``; the rows touching a free-surface particle are found in parallel
    first, by ``_touch_surface``: a parallel kernel is not called from a cached serial one,
    which crashes Numba 0.56 when loaded from the cache)."""
    reached = np.empty(x.shape[0], np.bool_)
    _touch_surface(kind, start, nbr, row_of, reached)
    return _anchor_clusters(x, kind, g, start, nbr, surface, row_of, reached)


@pjit
def _touch_surface(kind, start, nbr, row_of, reached):
    """reached[i]: unknown i has a free-surface fluid particle among its neighbours."""
    for i in prange(row_of.shape[0]):
        r = False
        if row_of[i] >= 0:
            for k in range(start[i], start[i + 1]):
                j = nbr[k]
                if row_of[j] < 0 and kind[j] == FLUID:
                    r = True
                    break
        reached[i] = r


# Long by design: one jitted flood fill (sweeps in place, docs/decisions/0015), then the
# anchors and the renumbering over the same arrays.
@njit
def _anchor_clusters(x, kind, g, start, nbr, surface, row_of, reached):
    """Give every cluster of PPE unknowns a Dirichlet anchor; returns the new row count.

    The PPE matrix couples unknowns i, j that are neighbours; a connected cluster none of whose
    rows touches a free-surface particle is a pure-Neumann problem: A is singular there and
    CG diverges (measured: one fluid particle pressed into the bed behind the sabo plate, with
    the 15 wet wall particles around it, broke the solve at t = 0.594 s). In each such cluster
    the fluid particle highest against gravity becomes a free-surface (Dirichlet) particle,
    which is where an enclosed pocket's free surface would be. Rows are renumbered."""
    n, dim = x.shape
    queue = np.empty(n, np.int64)
    # the rows connected to the seeds: sweeps in place, by descending then ascending index
    # (rows are sorted by cell, rows of cells along the last axis: the seeds at the free
    # surface reach the water below them in one descending sweep), until one changes nothing;
    # a path that turns back and forth many times (a winding channel) finishes breadth first
    # from every row reached (the same rows, so the same result; why sweeps:
    # docs/decisions/0043-anchor-clusters-by-sweeps.md).
    changed = True
    sweeps = 0
    while changed and sweeps < 8:
        changed = False
        if sweeps % 2 == 0:
            for i in range(n - 1, -1, -1):
                if row_of[i] >= 0 and not reached[i]:
                    for k in range(start[i + 1] - 1, start[i] - 1, -1):   # those above first
                        if reached[nbr[k]]:
                            reached[i] = True
                            changed = True
                            break
        else:
            for i in range(n):
                if row_of[i] >= 0 and not reached[i]:
                    for k in range(start[i], start[i + 1]):
                        if reached[nbr[k]]:
                            reached[i] = True
                            changed = True
                            break
        sweeps += 1
    tail = 0
    if changed:
        for i in range(n):
            if reached[i]:
                queue[tail] = i
                tail += 1
        tail = _flood(0, tail, queue, start, nbr, row_of, reached)
        tail = 0
    scan = 0
    while True:
        # an unreached unknown: flood its cluster, pin its highest fluid particle
        seed = -1
        while scan < n:
            if row_of[scan] >= 0 and not reached[scan]:
                seed = scan
                break
            scan += 1
        if seed < 0:
            break
        c0 = tail
        reached[seed] = True
        queue[tail] = seed
        tail = _flood(c0, tail + 1, queue, start, nbr, row_of, reached)
        best = -1
        best_h = -np.inf
        for q in range(c0, tail):
            i = queue[q]
            if kind[i] == FLUID:
                hgt = 0.0
                for d in range(dim):
                    hgt -= g[d] * x[i, d]
                if hgt > best_h:
                    best_h = hgt
                    best = i
        if best >= 0:
            surface[best] = True
            row_of[best] = -1
        else:  # wall particles only (no fluid): they drop out
            for q in range(c0, tail):
                row_of[queue[q]] = -1
    nrow = 0
    for i in range(n):
        if row_of[i] >= 0:
            row_of[i] = nrow
            nrow += 1
    return nrow


@pjit
def divergence_nd(x, vstar, kind, row_of, start, nbr, F, L, V, form, out):
    """div u*_i for the PPE rows in the form ``form`` (``fluid.kinds.DIV_*``); wall rows
    always take the difference form (their u* is the wall velocity)."""
    n, dim = x.shape
    for i in prange(n):
        if row_of[i] < 0:
            out[i] = 0.0
            continue
        f_i = form if kind[i] == FLUID else DIV_DIFFERENCE
        acc = 0.0
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            f = F[k]
            if f_i == DIV_PRINTED:
                for d in range(dim):
                    acc += V * (vstar[i, d] + vstar[j, d]) * f * (x[i, d] - x[j, d])
            elif f_i == DIV_DIFFERENCE:
                for d in range(dim):
                    acc += V * (vstar[j, d] - vstar[i, d]) * f * (x[i, d] - x[j, d])
            else:
                for d in range(dim):
                    gd = 0.0
                    for e in range(dim):
                        gd += L[i, d, e] * (x[i, e] - x[j, e])
                    acc += V * (vstar[j, d] - vstar[i, d]) * f * gd
        out[i] = acc


@pjit
def ppe_count(kind, row_of, start, nbr, counts):
    n = kind.shape[0]
    for i in prange(n):
        r = row_of[i]
        if r < 0:
            continue
        c = 1
        for k in range(start[i], start[i + 1]):
            if row_of[nbr[k]] >= 0:
                c += 1
        counts[r] = c


@pjit
def ppe_fill_nd(x, p, kind, row_of, start, nbr, F, V, rho0, dt, div, rho, alpha, normalise,
                uni, S, with_uni, indptr, indices, data, b, scale):
    """Rows of the SPD system A p' = b (module docstring); ``with_uni``: A less the symmetric
    part of K (``uniform_terms``)."""
    n, dim = x.shape
    for i in prange(n):
        r = row_of[i]
        if r < 0:
            continue
        diag = 0.0
        lat = 0.0
        rhs_d = 0.0
        pos = indptr[r]
        diag_pos = -1
        fi = kind[i] == FLUID
        si = S[i] if with_uni else 1.0
        sg0 = sg1 = sg2 = 0.0     # sum_j V F_ij x_ij (with_uni): scalars, no allocation per row
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            r2 = 0.0
            t0 = x[i, 0] - x[j, 0]
            r2 += t0 * t0
            t1 = t2 = 0.0
            if dim > 1:
                t1 = x[i, 1] - x[j, 1]
                r2 += t1 * t1
            if dim > 2:
                t2 = x[i, 2] - x[j, 2]
                r2 += t2 * t2
            a = -2.0 * V * F[k]
            lat += a * r2
            if with_uni:
                sg0 += V * F[k] * t0
                sg1 += V * F[k] * t1
                sg2 += V * F[k] * t2
            rj = row_of[j]
            if rj < 0 and kind[j] != FLUID:
                continue  # dry wall: no fluid around it, it drops out (Neumann)
            diag += a
            if rj >= 0:
                if diag_pos < 0 and j > i:
                    diag_pos = pos
                    pos += 1
                indices[pos] = rj
                if with_uni:
                    kk = 0.0
                    if kind[j] == FLUID:      # K_ij: row i's divergence of j's uniform part
                        kk += si * V * F[k] * _dot(uni, j, dim, t0, t1, t2)
                    if fi:                    # K_ji: row j's divergence of i's
                        kk -= S[j] * V * F[k] * _dot(uni, i, dim, t0, t1, t2)
                    data[pos] = -a - 0.5 * kk
                else:
                    data[pos] = -a
                pos += 1
            else:
                rhs_d += a * (-p[j])  # Dirichlet: p'_j = -p_j (p_{n+1} = 0 at the surface)
                if with_uni:          # -K_ij p_j of a Dirichlet fluid neighbour
                    rhs_d -= si * V * F[k] * _dot(uni, j, dim, t0, t1, t2) * p[j]
        if diag_pos < 0:
            diag_pos = pos
        if with_uni and fi:       # -K_ii = S_i u_i . sum_j V F_ij x_ij
            diag += si * _dot(uni, i, dim, sg0, sg1, sg2)
        indices[diag_pos] = r
        data[diag_pos] = diag
        s = 1.0
        if normalise:
            s = lat / (2.0 * dim) if lat > 0.0 else 1.0
        scale[i] = s
        src = (rho0 / dt) * div[i]
        if kind[i] == FLUID and rho[i] > rho0:
            # density-invariance (Asai et al. 2012), one-sided: only compaction is an error;
            # a low kernel-sum density near the free surface is truncation, not expansion
            src += alpha * (rho0 - rho[i]) / (dt * dt)
        b[r] = -s * src + rhs_d


# Long by design: a fluid particle's three stages (the pressure gradient over its pairs, the
# wall guard over its wall pairs, the shifted move) in one parallel loop, each using the last
# one's result directly; split, they would be three parallel regions and two more arrays.
@pjit
def corrector_nd(x, v, vstar, p, pc, kind, row_of, surface, start, nbr, F, L, V, rho0, dt, h, correct, gscale, clamp,
              gradC, shift_coeff, dx, wall_gap, xnew, vnew, guarded):
    """Eq. (4)-(5) and the move; only fluid particles change here.

    Wall-gap guard (``wall_gap`` = c > 0): a fluid particle may not close in on a wall particle
    j to less than c dx within the step. With e = x_ij/r and the normal relative speed
    w = (u_i - u_j).e < 0 (approaching), the move would end at r + dt w; if that is below c dx,
    the approach speed is cut to max(r - c dx, 0)/dt (an inelastic collision with the wall,
    tangential velocity kept: the MPS collision model of Koshizuka et al. restricted to walls).
    Only fast approaches count (more than 0.1 dx in the step): a slow drift is the pressure's
    business, and holding slowly creeping free-surface particles at c dx destabilised the a/40
    Martin & Moyce run (docs/decisions/0019-wall-gap-guard-slow-particles.md).
    It acts only on particles about to pierce a wall, which the wall pressure alone cannot stop
    at CFL numbers near 0.5 (the falling jets of the sabo scene at the seed's dt = 1e-3 s);
    ``guarded[i]`` = 1 where it acted this step."""
    n, dim = x.shape
    gap = wall_gap * dx
    for i in prange(n):
        guarded[i] = 0
        if kind[i] != FLUID:
            continue
        grad = np.zeros(dim)
        near_surface = surface[i]
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            pj = pc[j] if (kind[j] == FLUID or row_of[j] >= 0) else pc[i]
            if kind[j] == FLUID and surface[j]:
                near_surface = True
            s = V * (pc[i] + pj) * F[k]
            for d in range(dim):
                grad[d] += s * (x[i, d] - x[j, d])
        if correct:
            gl = np.zeros(dim)
            for d in range(dim):
                for e in range(dim):
                    gl[d] += L[i, d, e] * grad[e]
            grad = gl
        else:
            for d in range(dim):
                grad[d] *= gscale
        speed2 = 0.0
        for d in range(dim):
            vnew[i, d] = vstar[i, d] - dt / rho0 * grad[d]
            speed2 += vnew[i, d] * vnew[i, d]
        if gap > 0.0:
            for k in range(start[i], start[i + 1]):
                j = nbr[k]
                if kind[j] == FLUID:
                    continue
                r2 = 0.0
                w = 0.0
                for d in range(dim):
                    t = x[i, d] - x[j, d]
                    r2 += t * t
                    w += (vnew[i, d] - v[j, d]) * t
                r = math.sqrt(r2)
                if r <= 0.0 or w >= 0.0:
                    continue
                w /= r
                if r + dt * w < gap and -dt * w > 0.1 * dx:
                    w_new = -max(r - gap, 0.0) / dt
                    for d in range(dim):
                        vnew[i, d] += (w_new - w) * (x[i, d] - x[j, d]) / r
                    guarded[i] = 1
            if guarded[i]:
                speed2 = 0.0
                for d in range(dim):
                    speed2 += vnew[i, d] * vnew[i, d]
        p[i] = p[i] + pc[i]
        if clamp and p[i] < 0.0:
            p[i] = 0.0
        # Fickian shifting (Lind et al. 2012), tangential only near the free surface
        dr = np.zeros(dim)
        if shift_coeff > 0.0:
            D = shift_coeff * h * math.sqrt(speed2) * dt
            gn = 0.0
            for d in range(dim):
                dr[d] = -D * gradC[i, d]
                gn += gradC[i, d] * gradC[i, d]
            if near_surface and gn > 0.0:
                gn = math.sqrt(gn)
                dot = 0.0
                for d in range(dim):
                    dot += dr[d] * gradC[i, d] / gn
                for d in range(dim):
                    dr[d] -= dot * gradC[i, d] / gn
            m = 0.0
            for d in range(dim):
                m += dr[d] * dr[d]
            m = math.sqrt(m)
            if m > 0.1 * dx:
                for d in range(dim):
                    dr[d] *= 0.1 * dx / m
        for d in range(dim):
            xnew[i, d] = x[i, d] + dt * vnew[i, d] + dr[d]


@njit
def max_speed(v, kind):
    m = 0.0
    arg = -1
    for i in range(v.shape[0]):
        if kind[i] != FLUID:
            continue
        s = 0.0
        for d in range(v.shape[1]):
            s += v[i, d] * v[i, d]
        if not (s <= m):  # also catches NaN
            m = s
            arg = i
            if s != s:
                break
    return math.sqrt(m), arg


@pjit
def wall_faces(x, v, kind, area, normal, start, nbr, dx, dt, depth, correct, xnew, vnew, corrected,
               inside):
    r"""Impenetrable wall faces: no fluid particle ends a step behind a wetted face.

    A face particle j (a boundary particle with ``area`` > 0 and the unit ``normal`` n_j into
    the fluid) stands for the face segment (2-D: of length area_j; 3-D: a patch of area area_j)
    half a spacing in front of it. For a fluid particle i, with e = x_i - x_j measured at the
    end of the step (the wall moved by dt v_j), d = e . n_j and s = |e - d n_j|:

    * i *crosses* the face when d < dx/2 within the segment (s <= area_j/2 in 2-D,
      sqrt(area_j/2) in 3-D) and it was in front of it at the start of the step, or is less
      than a spacing behind it now (-dx/2 < d): it is put back on the face, x_i += (dx/2 - d)
      n_j, and its velocity towards the face relative to the wall, w = (u_i - v_j) . n_j < 0,
      is removed (an inelastic normal collision; the tangential velocity is kept);
      ``corrected[i] = 1``;
    * a particle behind a face that is not put back, -depth < d < dx/2 within the segment
      (``depth``: the walls' thickness less half a spacing, so that the flow beyond the back of
      a body as thick as the walls is not counted), is inside the wall's body:
      ``inside[i] = 1``. With ``correct`` that is a particle farther behind than above (it got
      there in one step, faster than the wall-gap guard could stop); without, every particle
      behind a face (nothing is put back: a count only).

    Only ``xnew`` and ``vnew`` of fluid particles change; the pairs are the step's (x)."""
    n, dim = x.shape
    half = 0.5 * dx
    for i in prange(n):
        corrected[i] = 0
        inside[i] = 0
        if kind[i] != FLUID:
            continue
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            if kind[j] == FLUID or area[j] <= 0.0:
                continue
            d0 = 0.0
            d1 = 0.0
            for c in range(dim):
                d0 += (x[i, c] - x[j, c]) * normal[j, c]
                d1 += (xnew[i, c] - x[j, c] - dt * v[j, c]) * normal[j, c]
            if d1 >= half:
                continue
            s2 = 0.0
            for c in range(dim):
                t = xnew[i, c] - x[j, c] - dt * v[j, c] - d1 * normal[j, c]
                s2 += t * t
            ext = 0.5 * area[j] if dim == 2 else math.sqrt(0.5 * area[j])
            if s2 > ext * ext:
                continue
            if d1 <= -depth:
                continue
            if correct and (d0 >= half or d1 > -half):
                w = 0.0
                for c in range(dim):
                    xnew[i, c] += (half - d1) * normal[j, c]
                    w += (vnew[i, c] - v[j, c]) * normal[j, c]
                if w < 0.0:
                    for c in range(dim):
                        vnew[i, c] -= w * normal[j, c]
                corrected[i] = 1
            else:
                inside[i] = 1


@njit
def escaped(x, kind, lo, hi):
    """Number of fluid particles outside [lo, hi] (or at a non-finite position)."""
    n, dim = x.shape
    k = 0
    for i in range(n):
        if kind[i] != FLUID:
            continue
        for d in range(dim):
            if not (lo[d] <= x[i, d] <= hi[d]):
                k += 1
                break
    return k


@njit
def fluid_pressure_finite(p, kind):
    for i in range(p.shape[0]):
        if kind[i] == FLUID and not math.isfinite(p[i]):
            return False
    return True


@njit
def fluid_mean(a, kind):
    """The mean of ``a`` over the fluid particles (0 when there are none)."""
    acc = 0.0
    m = 0
    for i in range(a.shape[0]):
        if kind[i] == FLUID:
            acc += a[i]
            m += 1
    return acc / m if m else 0.0


@njit
def shepard(points, x, p, kind, h, kind_w, a, V, min_wet):
    """Pressure at points: sum_j p_j V W / sum_j V W over fluid and wall particles; NaN where
    the fluid kernel sum V sum_f W is below ``min_wet`` (a dry gauge)."""
    out = np.empty(points.shape[0])
    r2max = 4.0 * h * h
    for g in range(points.shape[0]):
        num = 0.0
        den = 0.0
        wet = 0.0
        for j in range(x.shape[0]):
            r2 = 0.0
            for d in range(x.shape[1]):
                t = points[g, d] - x[j, d]
                r2 += t * t
            if r2 >= r2max:
                continue
            w, f = w_and_f(kind_w, math.sqrt(r2), h, a)
            num += p[j] * V * w
            den += V * w
            if kind[j] == FLUID:
                wet += V * w
        out[g] = num / den if wet >= min_wet and den > 0.0 else np.nan
    return out
