r"""2-D specialisations of the heaviest sweeps of ``fluid.sph``, bit-identical to them.

The general kernels loop over a run-time ``dim`` with small per-particle arrays; Numba cannot
unroll those loops or keep the arrays in registers, and at the seed's size (7,800 particles,
2 threads) the predictor took 2.5-3.0 ms against 0.7-1.2 ms written with scalars (x_ij = (a, b),
M as four numbers). The maths is the same as in ``fluid.sph`` and so is the order of every
floating-point operation: the results are equal bit for bit (``tests/test_fluid_operators.py``
compares each with the general kernel). ``fluid.sph`` calls these when ``x.shape[1] == 2``.
"""
import math

from fluid.jit import njit, pjit, prange
from fluid.kinds import DIV_DIFFERENCE, DIV_PRINTED, FLUID


@njit(inline="always")
def _apply_L(L, i, a, b):
    """L_i (a, b), each row summed from 0 as the general kernels do."""
    r0 = 0.0
    r0 += L[i, 0, 0] * a
    r0 += L[i, 0, 1] * b
    r1 = 0.0
    r1 += L[i, 1, 0] * a
    r1 += L[i, 1, 1] * b
    return r0, r1


@njit(inline="always")
def _predictor_row(i, x, v, p, kind, start, nbr, W, F, V, rho0, nu, nu_t, eta2, g, dt, w_dx, W0,
                   correct, gscale, vstar, divr, L, rho, gradC):
    """Row i of ``predictor``."""
    if kind[i] != FLUID:
        vstar[i, 0] = v[i, 0]
        vstar[i, 1] = v[i, 1]
        return
    a0 = 0.0
    a1 = 0.0
    p0 = 0.0
    p1 = 0.0
    m00 = 0.0
    m01 = 0.0
    m10 = 0.0
    m11 = 0.0
    c0 = 0.0
    c1 = 0.0
    dr = 0.0
    ws = W0
    xi0 = x[i, 0]
    xi1 = x[i, 1]
    vi0 = v[i, 0]
    vi1 = v[i, 1]
    pi = p[i]
    nti = nu_t[i]
    for k in range(start[i], start[i + 1]):
        j = nbr[k]
        f = F[k]
        x0 = xi0 - x[j, 0]
        x1 = xi1 - x[j, 1]
        r2 = 0.0
        r2 += x0 * x0
        r2 += x1 * x1
        pp = V * (pi + p[j]) / rho0 * f
        nut = nti + (nu_t[j] if kind[j] == FLUID else nti)
        visc = V * (2.0 * nu + nut) * f * r2 / (r2 + eta2)
        t = W[k] / w_dx
        t2 = t * t
        shift = V * f * (1.0 + 0.2 * t2 * t2)
        p0 -= pp * x0
        a0 += visc * (vi0 - v[j, 0])
        c0 += shift * x0
        m00 -= V * f * x0 * x0
        m01 -= V * f * x0 * x1
        p1 -= pp * x1
        a1 += visc * (vi1 - v[j, 1])
        c1 += shift * x1
        m10 -= V * f * x1 * x0
        m11 -= V * f * x1 * x1
        dr -= V * f * r2
        ws += W[k]
    divr[i] = dr
    rho[i] = rho0 * V * ws
    det = m00 * m11 - m01 * m10
    if abs(det) > 0.05:
        L[i, 0, 0] = m11 / det
        L[i, 1, 1] = m00 / det
        L[i, 0, 1] = -m01 / det
        L[i, 1, 0] = -m10 / det
    else:
        L[i, 0, 0] = 1.0
        L[i, 1, 1] = 1.0
        L[i, 0, 1] = 0.0
        L[i, 1, 0] = 0.0
    if correct:
        gp0, gp1 = _apply_L(L, i, p0, p1)
    else:
        gp0 = p0 * gscale
        gp1 = p1 * gscale
    vstar[i, 0] = vi0 + dt * (gp0 + a0 + g[0])
    gradC[i, 0] = c0
    vstar[i, 1] = vi1 + dt * (gp1 + a1 + g[1])
    gradC[i, 1] = c1


@pjit
def predictor(x, v, p, kind, start, nbr, W, F, V, rho0, nu, nu_t, eta2, g, dt, w_dx, W0, correct, gscale,
              vstar, divr, L, rho, gradC):
    """``fluid.sph.predictor`` in 2-D."""
    for i in prange(x.shape[0]):
        _predictor_row(i, x, v, p, kind, start, nbr, W, F, V, rho0, nu, nu_t, eta2, g, dt, w_dx,
                       W0, correct, gscale, vstar, divr, L, rho, gradC)


@njit
def predictor_rows(rows, x, v, p, kind, start, nbr, W, F, V, rho0, nu, nu_t, eta2, g, dt, w_dx, W0,
                   correct, gscale, vstar, divr, L, rho, gradC):
    """``predictor`` on the rows ``rows`` alone (the same values, bit for bit; the
    other rows are left as they are; serial: a repeated step's few rows)."""
    for q in range(rows.shape[0]):
        _predictor_row(rows[q], x, v, p, kind, start, nbr, W, F, V, rho0, nu, nu_t, eta2, g, dt,
                       w_dx, W0, correct, gscale, vstar, divr, L, rho, gradC)


@njit(inline="always")
def _divergence_row(i, x, vstar, kind, row_of, start, nbr, F, L, V, form, out):
    """Row i of ``divergence``."""
    if row_of[i] < 0:
        out[i] = 0.0
        return
    f_i = form if kind[i] == FLUID else DIV_DIFFERENCE
    acc = 0.0
    xi0 = x[i, 0]
    xi1 = x[i, 1]
    ui0 = vstar[i, 0]
    ui1 = vstar[i, 1]
    for k in range(start[i], start[i + 1]):
        j = nbr[k]
        f = F[k]
        x0 = xi0 - x[j, 0]
        x1 = xi1 - x[j, 1]
        if f_i == DIV_PRINTED:
            acc += V * (ui0 + vstar[j, 0]) * f * x0
            acc += V * (ui1 + vstar[j, 1]) * f * x1
        elif f_i == DIV_DIFFERENCE:
            acc += V * (vstar[j, 0] - ui0) * f * x0
            acc += V * (vstar[j, 1] - ui1) * f * x1
        else:
            gd = 0.0
            gd += L[i, 0, 0] * x0
            gd += L[i, 0, 1] * x1
            acc += V * (vstar[j, 0] - ui0) * f * gd
            gd = 0.0
            gd += L[i, 1, 0] * x0
            gd += L[i, 1, 1] * x1
            acc += V * (vstar[j, 1] - ui1) * f * gd
    out[i] = acc


@pjit
def divergence(x, vstar, kind, row_of, start, nbr, F, L, V, form, out):
    """``fluid.sph.divergence`` in 2-D."""
    for i in prange(x.shape[0]):
        _divergence_row(i, x, vstar, kind, row_of, start, nbr, F, L, V, form, out)


@njit
def divergence_rows(rows, x, vstar, kind, row_of, start, nbr, F, L, V, form, out):
    """``divergence`` on the rows ``rows`` alone (the same values, bit for bit; the
    other rows are left as they are; serial: a repeated step's few rows)."""
    for q in range(rows.shape[0]):
        _divergence_row(rows[q], x, vstar, kind, row_of, start, nbr, F, L, V, form, out)


@njit(inline="always")
def _ppe_fill_row(i, x, p, kind, row_of, start, nbr, F, V, rho0, dt, div, rho, alpha, normalise,
                  uni, S, with_uni, indptr, indices, data, b, scale):
    """Row i of ``ppe_fill``."""
    r = row_of[i]
    if r < 0:
        return
    diag = 0.0
    lat = 0.0
    rhs_d = 0.0
    pos = indptr[r]
    diag_pos = -1
    xi0 = x[i, 0]
    xi1 = x[i, 1]
    fi = kind[i] == FLUID
    si = S[i] if with_uni else 1.0
    ui0 = uni[i, 0] if with_uni and fi else 0.0
    ui1 = uni[i, 1] if with_uni and fi else 0.0
    sg0 = 0.0
    sg1 = 0.0
    for k in range(start[i], start[i + 1]):
        j = nbr[k]
        t0 = xi0 - x[j, 0]
        t1 = xi1 - x[j, 1]
        r2 = 0.0
        r2 += t0 * t0
        r2 += t1 * t1
        a = -2.0 * V * F[k]
        lat += a * r2
        if with_uni:
            sg0 += V * F[k] * t0
            sg1 += V * F[k] * t1
        rj = row_of[j]
        if rj < 0 and kind[j] != FLUID:
            continue
        diag += a
        if rj >= 0:
            if diag_pos < 0 and j > i:
                diag_pos = pos
                pos += 1
            indices[pos] = rj
            if with_uni:
                data[pos] = -a - 0.5 * _uniform_pair(i, j, k, t0, t1, kind, F, V, uni, S, si,
                                                     ui0, ui1)
            else:
                data[pos] = -a
            pos += 1
        else:
            rhs_d += a * (-p[j])
            if with_uni:      # -K_ij p_j of a Dirichlet fluid neighbour
                rhs_d -= si * V * F[k] * (uni[j, 0] * t0 + uni[j, 1] * t1) * p[j]
    if diag_pos < 0:
        diag_pos = pos
    if with_uni and fi:       # -K_ii = S_i u_i . sum_j V F_ij x_ij
        diag += si * (ui0 * sg0 + ui1 * sg1)
    indices[diag_pos] = r
    data[diag_pos] = diag
    s = 1.0
    if normalise:
        s = lat / 4.0 if lat > 0.0 else 1.0
    scale[i] = s
    src = (rho0 / dt) * div[i]
    if kind[i] == FLUID and rho[i] > rho0:
        src += alpha * (rho0 - rho[i]) / (dt * dt)
    b[r] = -s * src + rhs_d


@njit(inline="always")
def _uniform_pair(i, j, k, t0, t1, kind, F, V, uni, S, si, ui0, ui1):
    """K_ij + K_ji of ``fluid.sph.uniform_terms`` for the pair k = (i, j), x_ij = (t0, t1)."""
    kk = 0.0
    if kind[j] == FLUID:
        kk += si * V * F[k] * (uni[j, 0] * t0 + uni[j, 1] * t1)
    if kind[i] == FLUID:
        kk -= S[j] * V * F[k] * (ui0 * t0 + ui1 * t1)
    return kk


@pjit
def ppe_fill(x, p, kind, row_of, start, nbr, F, V, rho0, dt, div, rho, alpha, normalise,
             uni, S, with_uni, indptr, indices, data, b, scale):
    """``fluid.sph.ppe_fill`` in 2-D."""
    for i in prange(x.shape[0]):
        _ppe_fill_row(i, x, p, kind, row_of, start, nbr, F, V, rho0, dt, div, rho, alpha, normalise,
                      uni, S, with_uni, indptr, indices, data, b, scale)


@njit
def ppe_fill_rows(rows, x, p, kind, row_of, start, nbr, F, V, rho0, dt, div, rho, alpha, normalise,
                  uni, S, with_uni, indptr, indices, data, b, scale):
    """``ppe_fill`` on the rows ``rows`` alone (the same values, bit for bit; the
    other rows are left as they are; serial: a repeated step's few rows)."""
    for q in range(rows.shape[0]):
        _ppe_fill_row(rows[q], x, p, kind, row_of, start, nbr, F, V, rho0, dt, div, rho, alpha,
                      normalise, uni, S, with_uni, indptr, indices, data, b, scale)


@pjit
def uniform_terms(x, kind, start, nbr, F, L, V, gscale, correct, normalise, uni, S):
    """``fluid.sph.uniform_terms`` in 2-D."""
    for i in prange(x.shape[0]):
        q0 = 0.0
        q1 = 0.0
        lat = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            t0 = xi0 - x[j, 0]
            t1 = xi1 - x[j, 1]
            r2 = 0.0
            r2 += t0 * t0
            r2 += t1 * t1
            lat += -2.0 * V * F[k] * r2
            q0 += V * 2.0 * F[k] * t0
            q1 += V * 2.0 * F[k] * t1
        s = 1.0
        if normalise:
            s = lat / 4.0 if lat > 0.0 else 1.0
        S[i] = s
        if kind[i] != FLUID:
            uni[i, 0] = 0.0
            uni[i, 1] = 0.0
            continue
        if correct:
            q0, q1 = _apply_L(L, i, q0, q1)
        else:
            q0 *= gscale
            q1 *= gscale
        uni[i, 0] = q0
        uni[i, 1] = q1


# Long by design: a fluid particle's three stages (the pressure gradient over its pairs, the
# wall guard over its wall pairs, the shifted move) in one parallel loop, each using the last
# one's result directly; split, they would be three parallel regions and two more arrays.
@pjit
def corrector(x, v, vstar, p, pc, kind, row_of, surface, start, nbr, F, L, V, rho0, dt, h, correct, gscale, clamp,
              gradC, shift_coeff, dx, wall_gap, xnew, vnew, guarded):
    """``fluid.sph.corrector`` in 2-D."""
    n = x.shape[0]
    gap = wall_gap * dx
    for i in prange(n):
        guarded[i] = 0
        if kind[i] != FLUID:
            continue
        q0 = 0.0
        q1 = 0.0
        near_surface = surface[i]
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        pci = pc[i]
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            pj = pc[j] if (kind[j] == FLUID or row_of[j] >= 0) else pci
            if kind[j] == FLUID and surface[j]:
                near_surface = True
            s = V * (pci + pj) * F[k]
            q0 += s * (xi0 - x[j, 0])
            q1 += s * (xi1 - x[j, 1])
        if correct:
            q0, q1 = _apply_L(L, i, q0, q1)
        else:
            q0 *= gscale
            q1 *= gscale
        u0 = vstar[i, 0] - dt / rho0 * q0
        u1 = vstar[i, 1] - dt / rho0 * q1
        speed2 = 0.0
        speed2 += u0 * u0
        speed2 += u1 * u1
        if gap > 0.0:
            hit = False
            for k in range(start[i], start[i + 1]):
                j = nbr[k]
                if kind[j] == FLUID:
                    continue
                t0 = xi0 - x[j, 0]
                t1 = xi1 - x[j, 1]
                r2 = 0.0
                w = 0.0
                r2 += t0 * t0
                w += (u0 - v[j, 0]) * t0
                r2 += t1 * t1
                w += (u1 - v[j, 1]) * t1
                r = math.sqrt(r2)
                if r <= 0.0 or w >= 0.0:
                    continue
                w /= r
                if r + dt * w < gap and -dt * w > 0.1 * dx:
                    w_new = -max(r - gap, 0.0) / dt
                    u0 += (w_new - w) * t0 / r
                    u1 += (w_new - w) * t1 / r
                    hit = True
            if hit:
                guarded[i] = 1
                speed2 = 0.0
                speed2 += u0 * u0
                speed2 += u1 * u1
        vnew[i, 0] = u0
        vnew[i, 1] = u1
        p[i] = p[i] + pci
        if clamp and p[i] < 0.0:
            p[i] = 0.0
        d0 = 0.0
        d1 = 0.0
        if shift_coeff > 0.0:
            D = shift_coeff * h * math.sqrt(speed2) * dt
            c0 = gradC[i, 0]
            c1 = gradC[i, 1]
            d0 = -D * c0
            d1 = -D * c1
            gn = 0.0
            gn += c0 * c0
            gn += c1 * c1
            if near_surface and gn > 0.0:
                gn = math.sqrt(gn)
                dot = 0.0
                dot += d0 * c0 / gn
                dot += d1 * c1 / gn
                d0 -= dot * c0 / gn
                d1 -= dot * c1 / gn
            m = 0.0
            m += d0 * d0
            m += d1 * d1
            m = math.sqrt(m)
            if m > 0.1 * dx:
                d0 *= 0.1 * dx / m
                d1 *= 0.1 * dx / m
        xnew[i, 0] = xi0 + dt * u0 + d0
        xnew[i, 1] = xi1 + dt * u1 + d1
