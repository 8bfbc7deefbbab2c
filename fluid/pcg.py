"""Deflated IC(0)-preconditioned conjugate gradients for the PPE, in Numba.

The PPE matrix A (eq. 6 with the Laplacian 7) is symmetric positive definite: its rows are the
fluid particles off the free surface, ``A_ii > 0`` and ``A_ij <= 0``. CG with an incomplete
Cholesky factor ``A ~ L L^T`` of A's own pattern (IC(0), PETSc's ``icc``) needs ~30 iterations
at the seed's size. The slow part of its error is smooth: the pressure's large-scale shape, which
a local factor sees only through many iterations. Deflation removes it exactly each iteration.

Coarse space: the particles (rows) are grouped into aggregates, the cells of a coarse grid of
spacing H, and ``Z`` (n x k) is their indicator matrix, ``Z_ia = 1`` if row i is in aggregate a.
With the coarse matrix ``E = Z^T A Z`` (k x k, SPD, dense Cholesky) the method is "A-DEF2"
(Tang, Nabben, Vuik & Erlangga 2009, J. Sci. Comput. 39; Saad, Yeung, Erhel & Guyomarc'h 2000):

    x_0 <- x_0 + Z E^-1 Z^T (b - A x_0)          so that Z^T r_0 = 0
    z_j  = M^-1 r_j,   M = L L^T
    y_j  = P^T z_j + Q r_j = z_j - Z E^-1 ((A Z)^T z_j - Z^T r_j),   Q = Z E^-1 Z^T
                                                 (Z^T r_j = 0 in exact arithmetic: Z^T A p_j = 0)
    p_j  = y_j + beta_j p_{j-1},   beta_j = (r_j, y_j) / (r_{j-1}, y_{j-1})
    x_{j+1} = x_j + alpha_j p_j,  r_{j+1} = r_j - alpha_j A p_j,  alpha_j = (r_j, y_j)/(p_j, A p_j)

The recursive residual is the true residual of x_j (x and r move by the same p), so the stop test
is PETSc's unpreconditioned one: ``|r|_2 <= max(rtol |b|_2, atol)``. Without deflation (k = 0)
the iterates are those of PETSc's CG with ``icc`` to rounding (tested).

(A Z) is sparse: with H at least the support radius 2h, a row touches at most 3^dim aggregates.
Per iteration the coarse work is O(n) + O(k bw); per solve the factor and E cost O(nnz) +
O(k bw^2), bw being E's bandwidth. Parallel loops (prange) only write disjoint entries or sum
integers, and every floating-point sum runs in a fixed order: results are bit for bit the same
for any thread count.

A repeated step (an implicit coupling's sub-iteration: the wall moved by microns) may keep the
last solve's factor, E and A Z when A has the same pattern (``solve(..., reuse=True)``,
``fluid.ppe.reuse_repeat``): they then precondition a close matrix. The first guess's residual
is formed afresh and the Q r term above corrects the coarse residual left, so the stop test is
still on the true residual (tested: without either, CG stalls or stops on a false residual).
On the elastic gate's first 0.16 s it kept 1,733 of 2,537 set-ups, at the same 9.6 CG
iterations per solve; it is off by default (``PPEConfig.reuse_repeat``: with Aitken a marginal
scene's trajectory changed with it); the gate and sabo scenes (IQN-IMVJ, IQN-ILS) set it.
"""
from typing import NamedTuple

import numpy as np

from fluid.jit import njit, pjit, prange


@pjit
def diagonal(indptr, indices, data, b, dg, isd):
    """dg = diag(A) and isd = diag(A)^-1/2 (0 where diag(A) <= 0); returns how many entries
    of A and b are NaN or inf."""
    bad = 0
    for i in prange(indptr.shape[0] - 1):
        d = 0.0
        nb = 0 if np.isfinite(b[i]) else 1
        for p in range(indptr[i], indptr[i + 1]):
            if indices[p] == i:
                d = data[p]
            if not np.isfinite(data[p]):
                nb += 1
        dg[i] = d
        isd[i] = 1.0 / np.sqrt(d) if d > 0.0 else 0.0
        bad += nb
    return bad


@pjit
def diagonal_coarse(indptr, indices, data, b, dg, isd, agg, AZa, AZv):
    """``diagonal`` (with ``isd = diag(A)^-1/2``; 0 where diag(A) <= 0) and (A Z) by rows in
    one pass over A: ``width = AZa.shape[1]`` entries a row (aggregate ``AZa``, value ``AZv``;
    -1 pads). Returns (the NaN/inf count, the rows touching more than ``width``
    aggregates)."""
    n = indptr.shape[0] - 1
    width = AZa.shape[1]
    bad = 0
    over = 0
    for i in prange(n):
        d = 0.0
        nb = 0 if np.isfinite(b[i]) else 1
        for t in range(width):
            AZa[i, t] = -1
            AZv[i, t] = 0.0
        full = False
        for p in range(indptr[i], indptr[i + 1]):
            v = data[p]
            j = indices[p]
            if j == i:
                d = v
            if not np.isfinite(v):
                nb += 1
            if not full:
                a = agg[j]
                t = 0
                while t < width and AZa[i, t] != a and AZa[i, t] >= 0:
                    t += 1
                if t == width:
                    full = True
                else:
                    AZa[i, t] = a
                    AZv[i, t] += v
        dg[i] = d
        isd[i] = 1.0 / np.sqrt(d) if d > 0.0 else 0.0
        bad += nb
        if full:
            over += 1
    return bad, over


@pjit
def ic0_pattern(indptr, indices, data, theta, bstart, isd, Lptr):
    """The row pointers ``Lptr`` of the factor's strict lower part (see ``ic0``; ``isd =
    diag(A)^-1/2`` from ``diagonal`` or ``diagonal_coarse``): ``Lptr[n]`` entries are to be
    allocated."""
    n = indptr.shape[0] - 1
    nb = bstart.shape[0] - 1
    for blk in prange(nb):                  # row counts into Lptr[i + 1], then their sums
        lo = bstart[blk]
        for i in range(lo, bstart[blk + 1]):
            c = 0
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                if j >= i:
                    break
                if j >= lo and abs(data[p]) * isd[i] * isd[j] >= theta:
                    c += 1
            Lptr[i + 1] = c
    Lptr[0] = 0
    for i in range(n):
        Lptr[i + 1] += Lptr[i]


@pjit
def ic0(indptr, indices, data, theta, bstart, isd, Lptr, Lidx, Lval, Ldiag, w):
    """Block IC(0): on each diagonal block of rows ``bstart[b]:bstart[b+1]`` (particles sorted
    by cell: a block is a slab of the domain), ``L`` with the block's lower pattern of A,
    ``L_ik = (A_ik - sum_{m<k} L_im L_km) / L_kk``, ``L_ii = sqrt(A_ii - sum_{m<i} L_im^2)``
    (columns sorted in each row). Left out of the pattern: couplings between blocks (so that
    the blocks factor and solve in parallel; the deflation restores the large scales) and
    ``|A_ik| < theta sqrt(A_ii A_kk)`` (the kernel's tail: at theta = 0.02 half of the seed
    scene's entries; the factor's cost goes as the square of a row's length). L's strict
    lower part goes to the CSR ``Lptr, Lidx, Lval``, the inverse of its diagonal to ``Ldiag``; ``w`` (n,
    zero on entry and on return) holds a row scattered; ``Lptr`` and ``isd`` come from
    ``ic0_pattern`` (A's diagonal positive). A pivot under 1e-12 A_ii (never for an M-matrix,
    which the PPE's is) is replaced by A_ii; returns how many were."""
    nb = bstart.shape[0] - 1
    fixed = 0
    for blk in prange(nb):
        fixed += _ic0_block(indptr, indices, data, theta, bstart[blk], bstart[blk + 1], isd,
                            Lptr, Lidx, Lval, Ldiag, w)
    return fixed


@njit
def _ic0_block(indptr, indices, data, theta, lo, hi, isd, Lptr, Lidx, Lval, Ldiag, w):
    fixed = 0
    for i in range(lo, hi):
        dii = 0.0
        m = Lptr[i]
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j == i:
                dii = data[p]
            if j >= i:
                break
            if j >= lo and abs(data[p]) * isd[i] * isd[j] >= theta:
                Lidx[m] = j
                w[j] = data[p]
                m += 1
        s2 = 0.0
        for q in range(Lptr[i], m):
            k = Lidx[q]
            s = w[k]
            for r in range(Lptr[k], Lptr[k + 1]):     # L_km, m < k, against w_m = L_im
                s -= Lval[r] * w[Lidx[r]]
            lik = s * Ldiag[k]
            w[k] = lik
            Lval[q] = lik
            s2 += lik * lik
        piv = dii - s2
        if not piv > 1e-12 * dii:
            piv = dii
            fixed += 1
        Ldiag[i] = 1.0 / np.sqrt(piv)          # kept inverted: products, not divisions
        for q in range(Lptr[i], m):
            w[Lidx[q]] = 0.0
    return fixed


@njit
def ic_apply_block(lo, hi, Lptr, Lidx, Lval, Ldiag, r, z):
    """z = (L L^T)^-1 r on rows lo:hi (one block): forward substitution by rows, then back
    substitution by columns."""
    for i in range(lo, hi):
        s = r[i]
        for q in range(Lptr[i], Lptr[i + 1]):
            s -= Lval[q] * z[Lidx[q]]
        z[i] = s * Ldiag[i]
    for i in range(hi - 1, lo - 1, -1):
        zi = z[i] * Ldiag[i]
        z[i] = zi
        for q in range(Lptr[i], Lptr[i + 1]):
            z[Lidx[q]] -= Lval[q] * zi


@njit
def aggregate(x, row_of, nrow, H, agg):
    """Aggregates: the cells of side H holding rows, numbered in order of first row.
    ``agg[r]`` is row r's aggregate; returns their count k."""
    n, dim = x.shape
    lo = np.full(dim, np.inf)
    hi = np.full(dim, -np.inf)
    for i in range(n):
        if row_of[i] >= 0:
            for d in range(dim):
                lo[d] = min(lo[d], x[i, d])
                hi[d] = max(hi[d], x[i, d])
    size = np.empty(dim, np.int64)
    total = 1
    for d in range(dim):
        size[d] = int((hi[d] - lo[d]) / H) + 1 if nrow else 1
        total *= size[d]
    ids = np.full(total, -1, np.int64)
    cell = np.empty(nrow, np.int64)
    for i in range(n):
        r = row_of[i]
        if r >= 0:
            c = 0
            for d in range(dim):
                c = c * size[d] + min(int((x[i, d] - lo[d]) / H), size[d] - 1)
            cell[r] = c
    k = 0
    for r in range(nrow):
        c = cell[r]
        if ids[c] < 0:
            ids[c] = k
            k += 1
        agg[r] = ids[c]
    return k


@njit
def coarse_compact(dg, agg, AZa, AZv, AZptr, AZidx, AZval, E, D):
    """(A Z) as a CSR (``AZptr, AZidx, AZval``: a row's aggregates, ~3 in 2-D),
    ``E = Z^T A Z`` (k x k) from the padded rows and ``D = Z^T diag(A)``. Returns E's
    bandwidth (aggregates are numbered along the cell-sorted rows: ~ the aggregates across
    the domain, a few tens, so E's Cholesky is banded)."""
    n, width = AZa.shape
    E[:, :] = 0.0
    D[:] = 0.0
    for i in range(n):
        D[agg[i]] += dg[i]
    bw = 0
    m = 0
    AZptr[0] = 0
    for i in range(n):
        ai = agg[i]
        for t in range(width):
            a = AZa[i, t]
            if a < 0:
                break
            AZidx[m] = a
            AZval[m] = AZv[i, t]
            m += 1
            E[ai, a] += AZv[i, t]
            bw = max(bw, abs(ai - a))
        AZptr[i + 1] = m
    return bw


@njit
def cholesky(E, D, bw):
    """In place: the lower triangle of E (bandwidth ``bw``; the factor keeps it) becomes C with
    C C^T = E. Returns -1, or the first coarse index j whose pivot is under 1e-10 D_j (D_j: the
    sum of A's diagonal over aggregate j): then z^T A z ~ 0 for a z = Z c, and A itself is
    singular there (a cluster of rows that no free surface pins)."""
    k = E.shape[0]
    for j in range(k):
        m0 = max(0, j - bw)
        s = E[j, j]
        for m in range(m0, j):
            s -= E[j, m] * E[j, m]
        if not s > 1e-10 * D[j]:
            return j
        cjj = np.sqrt(s)
        E[j, j] = cjj
        for i in range(j + 1, min(k, j + bw + 1)):
            s = E[i, j]
            for m in range(max(m0, i - bw), j):
                s -= E[i, m] * E[j, m]
            E[i, j] = s / cjj
    return -1


@njit
def coarse_solve(C, bw, w):
    """w <- E^-1 w with E = C C^T (C in the lower triangle, bandwidth ``bw``)."""
    k = w.shape[0]
    for i in range(k):
        s = w[i]
        for m in range(max(0, i - bw), i):
            s -= C[i, m] * w[m]
        w[i] = s / C[i, i]
    for i in range(k - 1, -1, -1):
        s = w[i]
        for m in range(i + 1, min(k, i + bw + 1)):
            s -= C[m, i] * w[m]
        w[i] = s / C[i, i]


#: rows are split into this many fixed chunks for the parallel vector loops and their sums:
#: partial sums are added in chunk order, so the results do not depend on the thread count
CHUNKS = 8


@njit(inline="always")
def _psum(part, m, j):
    """sum_{c < m} part[c, j], in c order (the fixed order of the partial sums)."""
    s = 0.0
    for c in range(m):
        s += part[c, j]
    return s


# Long by design: the whole CG iteration in one jitted function, its four parallel regions
# fused by hand (docs/decisions/0015-cg-parallel-regions.md); split, each part is a region more.
@pjit
def dpcg(indptr, indices, data, b, x, rtol, atol, max_it, agg, k, C, AZptr, AZidx, AZval, bw,
         bstart, cstart, Lptr, Lidx, Lval, Ldiag, work, wc, part, cpart, stale=False):
    """Solve A x = b from the guess in x (see the module docstring); k = 0: no deflation.
    The factor (``Lptr ... Ldiag``, from ``ic0``, on the blocks ``bstart``) and the coarse data
    are given. Scratch: ``work`` (4, n), ``wc`` (k), ``part`` (max(blocks, chunks), 3) and
    ``cpart`` (2, blocks, k). Returns ``(iterations, |r|_2)``; iterations < 0 when max_it was
    reached unconverged. ``stale``: E and A Z (and the factor) are a close matrix's (a
    reused set-up): after the first guess's coarse correction its residual is formed afresh
    (A Z would not move r with x), so that the recursive residual stays the true one; the
    iterations' Q r term corrects the coarse residual that is left (Z^T r ~ 0, not 0).

    Each iteration is four parallel regions and no serial pass over the rows: (1) per factor
    block z = M^-1 r with the block's partial sums of r.z, (A Z)^T z and Z^T r; (2) per row
    chunk p = y + beta p, y = z - Z E^-1 (A Z)^T z; (3) q = A p with p.q; (4) x += alpha p,
    r -= alpha q with r.r. The coarse sums arrive with the factor's sweep, so
    (r, y) = (r, z) - (E^-1 (A Z)^T z, Z^T r) needs no pass of its own. Partial sums are added
    in block (chunk) order."""
    n = b.shape[0]
    nb = bstart.shape[0] - 1
    nc = cstart.shape[0] - 1
    r = work[0]
    z = work[1]
    p = work[2]
    q = work[3]
    bb = 0.0
    rr = 0.0
    for ps in range(2 if stale and k else 1):
        for c in prange(nc):                # r = b - A x, with |b|^2 and |r|^2
            sb = 0.0
            sr = 0.0
            for i in range(cstart[c], cstart[c + 1]):
                s = 0.0
                for m in range(indptr[i], indptr[i + 1]):
                    s += data[m] * x[indices[m]]
                ri = b[i] - s
                r[i] = ri
                sb += b[i] * b[i]
                sr += ri * ri
            part[c, 0] = sb
            part[c, 1] = sr
        bb = _psum(part, nc, 0)
        rr = _psum(part, nc, 1)
        if ps == 0 and k:
            # x += Z E^-1 Z^T r, r -= (A Z) E^-1 Z^T r: Z^T r = 0, the start A-DEF2 needs
            # (stale: the second pass forms r = b - A x afresh instead)
            wc[:] = 0.0
            for i in range(n):
                wc[agg[i]] += r[i]
            coarse_solve(C, bw, wc)
            for c in prange(nc):
                sr = 0.0
                for i in range(cstart[c], cstart[c + 1]):
                    x[i] += wc[agg[i]]
                    s = r[i]
                    for t in range(AZptr[i], AZptr[i + 1]):
                        s -= AZval[t] * wc[AZidx[t]]
                    r[i] = s
                    sr += s * s
                part[c, 1] = sr
            rr = _psum(part, nc, 1)
    tol = max(rtol * np.sqrt(bb), atol)
    rn = np.sqrt(rr)
    if rn <= tol:
        return 0, rn
    rz_old = 1.0
    for it in range(1, max_it + 1):
        for blk in prange(nb):              # (1) z = M^-1 r, the blocks in parallel
            lo = bstart[blk]
            hi = bstart[blk + 1]
            ic_apply_block(lo, hi, Lptr, Lidx, Lval, Ldiag, r, z)
            s = 0.0
            for i in range(lo, hi):
                s += r[i] * z[i]
            part[blk, 0] = s
            if k:
                for a in range(k):
                    cpart[0, blk, a] = 0.0
                    cpart[1, blk, a] = 0.0
                for i in range(lo, hi):
                    zi = z[i]
                    for t in range(AZptr[i], AZptr[i + 1]):
                        cpart[0, blk, AZidx[t]] += AZval[t] * zi
                    cpart[1, blk, agg[i]] += r[i]
        rz = _psum(part, nb, 0)
        if k:
            # wc = E^-1 ((A Z)^T z - Z^T r): y = z - Z wc = P^T z + Q r. Z^T r = 0 in exact
            # arithmetic with E and A Z from this A; the Q r term keeps the coarse part of the
            # residual corrected when they are a close matrix's (a reused set-up) or drift
            for a in range(k):
                s = 0.0
                for blk in range(nb):
                    s += cpart[0, blk, a] - cpart[1, blk, a]
                wc[a] = s
            coarse_solve(C, bw, wc)
            for a in range(k):              # (r, y) = (r, z) - (wc, Z^T r)
                s = 0.0
                for blk in range(nb):
                    s += cpart[1, blk, a]
                rz -= wc[a] * s
        beta = rz / rz_old if it > 1 else 0.0
        rz_old = rz
        for c in prange(nc):                # (2) p = y + beta p
            for i in range(cstart[c], cstart[c + 1]):
                yi = z[i] - wc[agg[i]] if k else z[i]
                p[i] = yi + beta * p[i] if it > 1 else yi
        for c in prange(nc):                # (3) q = A p
            sq = 0.0
            for i in range(cstart[c], cstart[c + 1]):
                s = 0.0
                for m in range(indptr[i], indptr[i + 1]):
                    s += data[m] * p[indices[m]]
                q[i] = s
                sq += p[i] * s
            part[c, 1] = sq
        alpha = rz / _psum(part, nc, 1)
        for c in prange(nc):                # (4) x += alpha p, r -= alpha q
            sr = 0.0
            for i in range(cstart[c], cstart[c + 1]):
                x[i] += alpha * p[i]
                ri = r[i] - alpha * q[i]
                r[i] = ri
                sr += ri * ri
            part[c, 2] = sr
        rn = np.sqrt(_psum(part, nc, 2))
        if rn <= tol:
            return it, rn
        if not rn < np.inf:                 # NaN or inf: stop at once (PETSc: DIVERGED_NANORINF)
            return -it, rn
    return -max_it, rn


class Preconditioner(NamedTuple):
    """What ``dpcg`` needs besides A, b and the guess: the coarse space and the IC(0) factor
    (its fields in ``dpcg``'s argument order)."""
    agg: np.ndarray      # (n,) each row's aggregate
    k: int               # aggregates (0: no deflation)
    C: np.ndarray        # (k, k) Cholesky factor of E = Z^T A Z (banded, bandwidth bw)
    AZptr: np.ndarray    # A Z in CSR form: row pointers (n + 1,)
    AZidx: np.ndarray    # its aggregate indices
    AZval: np.ndarray    # its values
    bw: int              # E's bandwidth
    bstart: np.ndarray   # the factor's diagonal blocks (slabs of rows): their first rows
    cstart: np.ndarray   # the row chunks of the parallel vector updates: their first rows
    Lptr: np.ndarray     # the IC(0) factor L in CSR form: row pointers
    Lidx: np.ndarray     # its column indices
    Lval: np.ndarray     # its off-diagonal values
    Ldiag: np.ndarray    # its diagonal


class DeflatedICC:
    """The PPE solve of ``SPHSolver`` without PETSc: IC(0) CG, deflated on aggregates of side
    ``H`` (``H <= 0``: plain IC(0) CG). Work arrays are kept between solves. After a failed
    solve ``reason`` says why; ``singular`` (a zero coarse pivot or a row without neighbours)
    and ``nan`` tell the cases that no other preconditioner can mend."""

    def __init__(self, rtol, atol, max_it, theta=0.02, max_aggregates=400, blocks=2):
        self.rtol, self.atol, self.max_it, self.theta = rtol, atol, max_it, theta
        self.blocks = blocks
        self.max_aggregates = max_aggregates
        self.k = 0
        self.pivots_fixed = 0
        self.singular = False
        self.nan = False
        self.reason = ""
        self._w = np.zeros(0)
        self._bstart = np.zeros(0, np.int64)
        self._cstart = np.zeros(0, np.int64)
        self._setup = None      # the last successful solve's pattern and coarse factor
        self.reused = False
        self._bufs = {}

    def _buf(self, name, size, dtype=np.float64):
        """A work array of ``size`` entries, kept (and grown by a quarter) between solves: no
        fresh pages to fault in each step."""
        a = self._bufs.get(name)
        if a is None or a.shape[0] < size or a.dtype != dtype:
            a = np.empty(int(1.25 * size) + 16, dtype)
            self._bufs[name] = a
        return a[:size]

    def solve(self, indptr, indices, data, b, sol, x, row_of, H, reuse=False, keep=True):
        """Solve into ``sol`` (holding the guess); rows sit at ``x[row_of >= 0]``.
        Returns ``(iterations, residual, converged)``; not converged, with ``singular`` set,
        where the coarse matrix shows A singular.

        ``reuse``: the matrix is a slight change of the last one solved (a repeated step), so
        the last solve's factor and coarse space precondition it when its pattern is the same
        (``reused`` tells whether they did); only the values of A and b are read then.
        ``keep``: remember this solve's pattern for such a repeat (a copy of A's pattern)."""
        self.reused = False
        self.singular = False
        self.nan = False
        self.reason = ""
        last = self._setup
        if (reuse and last is not None and np.array_equal(last["indptr"], indptr)
                and np.array_equal(last["indices"], indices)):
            self.reused = True
            self.k = last["pre"].k
            return self._finish(*self._cg(indptr, indices, data, b, sol, last["pre"], True))
        self._setup = None
        pre, failed = self._precondition(indptr, indices, data, b, x, row_of, H)
        if failed is not None:
            return failed
        its, rn = self._cg(indptr, indices, data, b, sol, pre, False)
        if its >= 0 and keep:   # for a repeat of this step (pre's buffers are left as they are)
            self._setup = {"indptr": indptr.copy(), "indices": indices.copy(), "pre": pre}
        return self._finish(its, rn)

    def _aggregates(self, x, row_of, n, H):
        """(k, agg): the coarse space's aggregates of size H, coarsened until at most
        ``max_aggregates``; k = 0 without deflation."""
        agg = self._buf("agg", n, np.int64)
        k = 0
        if H > 0 and n:
            k = aggregate(x, row_of, n, H, agg)
            while k > self.max_aggregates:      # a bounded coarse solve: coarsen
                H *= (k / self.max_aggregates) ** (1.0 / x.shape[1])
                k = aggregate(x, row_of, n, H, agg)
        return k, agg

    def _chunks(self, name, parts, n):
        """The starts of ``parts`` equal row ranges of n rows (kept while they fit)."""
        nb = max(1, min(parts, n))
        a = getattr(self, name)
        if a.shape[0] != nb + 1 or a[-1] != n:
            a = np.array([c * n // nb for c in range(nb + 1)], np.int64)
            setattr(self, name, a)
        return a

    def _precondition(self, indptr, indices, data, b, x, row_of, H):
        """A fresh set-up: the aggregates, diag(A) and A Z, the blocks' IC(0) factor and the
        coarse matrix's Cholesky factor. Returns ``(pre, None)``, or ``(None, result)`` with
        the failed solve's result where A or b holds NaN or A is singular."""
        n = b.shape[0]
        if self._w.shape[0] < n:
            self._w = np.zeros(n)
        self.k = 0
        self.pivots_fixed = 0
        k, agg = self._aggregates(x, row_of, n, H)
        width = 3 ** x.shape[1]             # H >= the support radius: 3 cells per axis
        AZa = self._buf("AZa", n * width, np.int64).reshape(n, width)
        AZv = self._buf("AZv", n * width).reshape(n, width)
        dg = self._buf("dg", n)
        isd = self._buf("isd", n)
        if k:                               # diag(A), its checks and (A Z) in one pass
            bad, over = diagonal_coarse(indptr, indices, data, b, dg, isd, agg, AZa, AZv)
            if over:
                k = 0               # a row touches too many aggregates: plain IC(0) CG
        else:
            bad = diagonal(indptr, indices, data, b, dg, isd)
        if bad:
            self.nan = True
            self.reason = "NaN or inf in the matrix or the right side"
            return None, (0, np.nan, False)
        if n and not np.all(dg > 0):
            self.singular = True
            self.reason = (f"singular: {int((dg <= 0).sum())} row(s) with a diagonal entry <= 0 "
                           f"(no neighbours)")
            return None, (0, np.nan, False)
        bstart = self._chunks("_bstart", self.blocks, n)
        Lptr = self._buf("Lptr", n + 1, np.int64)
        ic0_pattern(indptr, indices, data, self.theta, bstart, isd, Lptr)
        Lidx = self._buf("Lidx", Lptr[n], np.int32)
        Lval = self._buf("Lval", Lptr[n])
        Ldiag = self._buf("Ldiag", n)
        self.pivots_fixed = ic0(indptr, indices, data, self.theta, bstart, isd, Lptr, Lidx, Lval,
                                Ldiag, self._w)
        C = self._buf("C", k * k).reshape(k, k)
        D = self._buf("D", k)
        AZptr = self._buf("AZptr", n + 1, np.int64)
        AZidx = self._buf("AZidx", n * width, np.int64)
        AZval = self._buf("AZval", n * width)
        bw = 0
        if k:
            bw = coarse_compact(dg, agg, AZa, AZv, AZptr, AZidx, AZval, C, D)
            j = cholesky(C, D, bw)
            if j >= 0:
                self.singular = True
                self.reason = (f"singular: aggregate {j} of {k} has z^T A z ~ 0, a cluster of "
                               f"rows that no free surface pins")
                self.k = k
                return None, (0, np.inf, False)
        self.k = k
        cstart = self._chunks("_cstart", CHUNKS, n)
        # the preconditioner: what dpcg needs besides A, b and the guess
        return Preconditioner(agg, k, C, AZptr, AZidx, AZval, bw, bstart, cstart, Lptr, Lidx,
                              Lval, Ldiag), None

    def _cg(self, indptr, indices, data, b, sol, pre, stale):
        """``dpcg`` with the preconditioner ``pre`` and this object's scratch arrays."""
        n = b.shape[0]
        nb, nc = pre.bstart.shape[0] - 1, pre.cstart.shape[0] - 1
        part = self._buf("part", 3 * max(nb, nc)).reshape(max(nb, nc), 3)
        cpart = self._buf("cpart", 2 * nb * pre.k).reshape(2, nb, pre.k)
        return dpcg(indptr, indices, data, b, sol, self.rtol, self.atol, self.max_it, *pre,
                    self._buf("work", 4 * n).reshape(4, n), self._buf("wc", pre.k), part, cpart,
                    stale)

    def _finish(self, its, rn):
        if its < 0:
            self.nan = not np.isfinite(rn)
            self.reason = ("NaN or inf in the iterates" if self.nan else
                           f"not converged in {self.max_it} iterations")
        return abs(its), rn, its >= 0
