r"""Cell-linked-list neighbour search (counting sort), neighbour pairs in CSR form.

Particles are binned into square (cubic) cells of side ``cell >= 2h`` over the bounding box of
all particles. A counting sort gives ``cell_start`` (the first sorted slot of each cell) and
``order`` (particle indices sorted by cell). Neighbours of particle i are the particles in the
3^d cells around i's cell with r_ij < 2h, j != i.

The result is a CSR list: ``start[i]:start[i+1]`` indexes ``nbr`` (j, sorted ascending), and
the cached pair data ``W`` (kernel) and ``F`` ((dW/dr)/r), so that the SPH sweeps of one step
read each pair's data once instead of re-evaluating the kernel. Two parallel passes: the search
writes each row's indices into a fixed-width slab (insertion-sorted, so the PPE matrix gets
sorted column indices), then the rows are packed into CSR with their kernel values.

A *skin* (Verlet list) lets a build reuse the last search: the search then collects the
candidates within 2h + skin, and while no particle has moved more than skin/2 since (and the
arrays hold the same particles in the same order) every pair now within 2h is among them, so
a later build only filters the candidates again (r_ij < 2h) and recomputes W and F. The rows
come out the same, in the same order, as from a fresh search: the results are bit-identical
with or without a skin. An implicit coupling's sub-iterations repeat a step from the same
fluid positions with the wall moved by microns, and reuse the search every time.

Particles are periodically *reordered* by cell (see ``cell_order``) so that neighbours are
near in memory: the sweeps then read contiguous rows of cells.
"""
import math

import numpy as np

from fluid.jit import njit, pjit, prange
from fluid.kernels import w_and_f


@njit
def _grid(x, cell):
    n, dim = x.shape
    lo = np.empty(dim)
    hi = np.empty(dim)
    for d in range(dim):
        lo[d] = x[0, d]
        hi[d] = x[0, d]
    for i in range(n):
        for d in range(dim):
            v = x[i, d]
            if v < lo[d]:
                lo[d] = v
            if v > hi[d]:
                hi[d] = v
    ncell = np.empty(dim, np.int64)
    for d in range(dim):
        lo[d] -= 1e-9 + 1e-12 * abs(lo[d])
        ncell[d] = max(1, int(math.floor((hi[d] - lo[d]) / cell)) + 1)
    return lo, ncell


@njit
def _cell_ids(x, lo, ncell, cell):
    n, dim = x.shape
    cid = np.empty(n, np.int64)
    for i in range(n):
        c = 0
        stride = 1
        for d in range(dim):
            k = int((x[i, d] - lo[d]) / cell)
            if k < 0:
                k = 0
            if k >= ncell[d]:
                k = ncell[d] - 1
            c += k * stride
            stride *= ncell[d]
        cid[i] = c
    return cid


@njit
def cell_sort(x, cell):
    """Counting sort of particles by cell. Returns (lo, ncell, cid, cell_start, order)."""
    lo, ncell = _grid(x, cell)
    cid = _cell_ids(x, lo, ncell, cell)
    total = 1
    for d in range(ncell.shape[0]):
        total *= ncell[d]
    counts = np.zeros(total + 1, np.int64)
    for i in range(cid.shape[0]):
        counts[cid[i] + 1] += 1
    for c in range(total):
        counts[c + 1] += counts[c]
    cell_start = counts.copy()
    fill = counts[:-1].copy()
    order = np.empty(cid.shape[0], np.int64)
    for i in range(cid.shape[0]):
        c = cid[i]
        order[fill[c]] = i
        fill[c] += 1
    return lo, ncell, cid, cell_start, order


@njit
def cell_order(x, cell):
    """A permutation that sorts particles by cell (for reordering the particle arrays)."""
    return cell_sort(x, cell)[4]


@njit(inline="always")
def _r2(xi0, xi1, xi2, x, j, dim):
    """|x_i - x_j|^2 with x_i in scalars, summed in the order of the dimensions."""
    t = xi0 - x[j, 0]
    r2 = t * t
    if dim > 1:
        t = xi1 - x[j, 1]
        r2 += t * t
    if dim > 2:
        t = xi2 - x[j, 2]
        r2 += t * t
    return r2


@pjit
def _search(x, h, ncell, cid, cell_start, order, cap, count, slab):
    """Pass 1: the neighbours j of each particle i (r_ij < 2h, j != i) from the 3^d cells
    around its cell, into ``slab[i, :cap]`` in ascending order; ``count[i]`` is their
    number, also when it exceeds ``cap`` (then the caller grows ``cap`` and repeats).
    x_i is held in scalars (dim <= 3) and r^2 summed as (x_i - x_j)_0^2 + ...: a loop over a
    run-time ``dim`` here took twice as long (2.9 against 1.4-1.9 ms at 7,800 particles).
    The candidate loop has no data-dependent branch: every candidate is written at the row's
    end, which advances only when it is a neighbour (a third of the candidates are, in no
    predictable pattern: the branch version took 1.7-1.9 ms against 1.3 at the seed's size);
    an insertion sort then orders the row, which the cell-sorted particles leave nearly
    sorted."""
    n, dim = x.shape
    r2max = 4.0 * h * h
    for i in prange(n):
        c = cid[i]
        cx = c % ncell[0]
        cy = (c // ncell[0]) % ncell[1] if dim > 1 else 0
        cz = c // (ncell[0] * ncell[1]) if dim > 2 else 0
        z0 = max(cz - 1, 0) if dim > 2 else 0
        z1 = min(cz + 1, ncell[2] - 1) if dim > 2 else 0
        xi0 = x[i, 0]
        xi1 = x[i, 1] if dim > 1 else 0.0
        xi2 = x[i, 2] if dim > 2 else 0.0
        m = 0
        for kz in range(z0, z1 + 1):
            for dy in range(-1, 2):
                ky = cy + dy
                if ky < 0 or ky >= ncell[1]:
                    continue
                kx0 = max(cx - 1, 0)
                kx1 = min(cx + 1, ncell[0] - 1)
                base = (kz * ncell[1] + ky) * ncell[0]
                # cells kx0..kx1 of this row are contiguous in the sorted order
                for s in range(cell_start[base + kx0], cell_start[base + kx1 + 1]):
                    j = order[s]
                    r2 = _r2(xi0, xi1, xi2, x, j, dim)
                    if m < cap:
                        slab[i, m] = j
                    m += (r2 < r2max) & (j != i)
        count[i] = m
        for a in range(1, min(m, cap)):     # insertion sort: the row is nearly sorted
            v = slab[i, a]
            k = a
            while k > 0 and slab[i, k - 1] > v:
                slab[i, k] = slab[i, k - 1]
                k -= 1
            slab[i, k] = v


@pjit
def _compact(x, h, a, kind, slab, start, nbr, W, F):
    """Pass 2: the CSR rows from the slab, with the kernel W and F = (dW/dr)/r of each pair."""
    n, dim = x.shape
    for i in prange(n):
        xi0 = x[i, 0]
        xi1 = x[i, 1] if dim > 1 else 0.0
        xi2 = x[i, 2] if dim > 2 else 0.0
        s0 = start[i]
        for k in range(start[i + 1] - s0):
            j = slab[i, k]
            r2 = _r2(xi0, xi1, xi2, x, j, dim)
            w, f = w_and_f(kind, math.sqrt(r2), h, a)
            nbr[s0 + k] = j
            W[s0 + k] = w
            F[s0 + k] = f


@pjit
def _max_move2(x, x_ref):
    """max_i |x_i - x_ref_i|^2."""
    n, dim = x.shape
    m = np.zeros(n)
    for i in prange(n):
        r2 = 0.0
        for d in range(dim):
            t = x[i, d] - x_ref[i, d]
            r2 += t * t
        m[i] = r2
    return m.max() if n else 0.0


@njit(inline="always")
def _count_row(i, x, h, slab, ccount):
    """How many of row i's candidates (``slab[i, :ccount[i]]``) lie within 2h."""
    dim = x.shape[1]
    r2max = 4.0 * h * h
    xi0 = x[i, 0]
    xi1 = x[i, 1] if dim > 1 else 0.0
    xi2 = x[i, 2] if dim > 2 else 0.0
    m = 0
    for k in range(ccount[i]):
        if _r2(xi0, xi1, xi2, x, slab[i, k], dim) < r2max:
            m += 1
    return m


@pjit
def _filter_count(x, h, slab, ccount, count):
    """The candidates of each row (``slab[i, :ccount[i]]``) within 2h: their number."""
    for i in prange(x.shape[0]):
        count[i] = _count_row(i, x, h, slab, ccount)


@njit(inline="always")
def _pack_row(i, x, h, a, kind, slab, ccount, start, nbr, W, F):
    """Row i of the CSR from its candidates within 2h (order kept), with W and F of each pair.
    Returns whether the row's neighbour indices were these already (only W and F changed)."""
    dim = x.shape[1]
    r2max = 4.0 * h * h
    xi0 = x[i, 0]
    xi1 = x[i, 1] if dim > 1 else 0.0
    xi2 = x[i, 2] if dim > 2 else 0.0
    s = start[i]
    same = True
    for k in range(ccount[i]):
        j = slab[i, k]
        r2 = _r2(xi0, xi1, xi2, x, j, dim)
        if r2 < r2max:
            w, f = w_and_f(kind, math.sqrt(r2), h, a)
            if nbr[s] != j:
                same = False
            nbr[s] = j
            W[s] = w
            F[s] = f
            s += 1
    return same


@pjit
def _filter_pack(x, h, a, kind, slab, ccount, start, nbr, W, F):
    """The CSR rows from the candidates within 2h (order kept), with W and F of each pair."""
    for i in prange(x.shape[0]):
        _pack_row(i, x, h, a, kind, slab, ccount, start, nbr, W, F)


def _csr_arrays(out, npair):
    if out.get("nbr") is None or out["nbr"].shape[0] < npair:
        size = int(npair * 1.1) + 16             # grows rarely: the pair count drifts slowly
        out["nbr"] = np.empty(size, np.int32)
        out["W"] = np.empty(size)
        out["F"] = np.empty(size)
    return out["nbr"], out["W"], out["F"]


def build(x, h, kernel_kind, alpha_value, out=None, skin=0.0, ids=None):
    """Neighbour pairs of all particles within 2h.

    Returns ``(start, nbr, W, F)``: CSR row pointers (n+1,), neighbour indices (int32, each row
    ascending), kernel values and F = (dW/dr)/r per pair. ``out`` (a dict) lets the caller reuse
    the arrays between steps: they grow when needed and are never shrunk. One search pass
    writes each row's indices into a slab of ``cap`` columns (cap: the largest count seen so
    far plus a margin; a row that overflows grows it and repeats the pass), a second pass packs
    them into CSR with their kernel values (the search's distance tests are not repeated).

    ``skin`` > 0 (a length; needs ``out`` and ``ids``, the particles' identities, to tell that
    the arrays still hold the same particles): the search collects the candidates within
    2h + skin and later builds reuse it while no particle has moved more than skin/2; the
    result is the same either way. ``out["searches"]`` and ``out["reuses"]`` count both kinds.
    """
    if out is None:
        out = {}
    n = x.shape[0]
    out["builds"] = out.get("builds", 0) + 1
    out["changed"], out["same_pattern"] = None, False     # (``_filter`` may narrow it)
    if skin > 0.0 and ids is not None:
        ref = out.get("x_ref")
        if (ref is not None and ref.shape == x.shape and out.get("skin") == skin
                and out.get("h") == h and np.array_equal(out["ids_ref"], ids)
                and _max_move2(x, ref) <= (0.5 * skin * (1.0 - 1e-6)) ** 2):
            # the 1e-6 margin: a pair searched at 2h + skin, its ends moved by exactly skin/2
            # towards each other, could otherwise fall inside 2h by a rounding error
            out["reuses"] = out.get("reuses", 0) + 1
            return _filter(x, h, kernel_kind, alpha_value, out, n)
        out["filt_key"] = None                    # new candidates: filter them all
        out["ccount"] = _search_slab(x, h + 0.5 * skin, kernel_kind, out, n)
        out["x_ref"], out["ids_ref"] = x.copy(), np.array(ids, copy=True)
        out["skin"], out["h"] = skin, h
        return _filter(x, h, kernel_kind, alpha_value, out, n)
    out.pop("x_ref", None)
    out["filt_key"] = None
    count = _search_slab(x, h, kernel_kind, out, n)
    start = np.zeros(n + 1, np.int64)
    np.cumsum(count, out=start[1:])
    npair = int(start[-1])
    nbr, W, F = _csr_arrays(out, npair)
    _compact(x, h, alpha_value, kernel_kind, out["slab"], start, nbr, W, F)
    return start, nbr[:npair], W[:npair], F[:npair]


@njit
def _moved(x, x_last, mark):
    """mark[i] = 1 where x_i differs from x_last_i (bit for bit), else 0; returns how many."""
    n, dim = x.shape
    m = 0
    for i in range(n):
        mk = 0
        for d in range(dim):
            if x[i, d] != x_last[i, d]:
                mk = 1
        mark[i] = mk
        m += mk
    return m


@njit
def _refilter(x, h, a, kind, slab, ccount, start, nbr, W, F, mark, dirty):
    """Rows ``_filter`` would change when only the particles marked moved: those of the moved
    particles and of their candidates (candidacy is symmetric), filtered again in place.
    Returns (the number of those rows, listed in ``dirty``, whether each keeps its neighbours'
    indices: only W and F changed); (-1, False), with nothing written, when one of them gains
    or loses a pair (the CSR layout changes: filter them all)."""
    n = x.shape[0]
    nd = 0
    for i in range(n):
        if mark[i] == 1:
            mark[i] = 2                     # (a candidate marked 3 is not expanded)
            dirty[nd] = i
            nd += 1
            for k in range(ccount[i]):
                j = slab[i, k]
                if mark[j] == 0:
                    mark[j] = 3             # a candidate of a moved particle: its row changes
                    dirty[nd] = j
                    nd += 1
    for q in range(nd):
        i = dirty[q]
        if _count_row(i, x, h, slab, ccount) != start[i + 1] - start[i]:
            return -1, False
    same = True
    for q in range(nd):
        if not _pack_row(dirty[q], x, h, a, kind, slab, ccount, start, nbr, W, F):
            same = False
    return nd, same


#: the partial re-filter applies while at most this fraction of the particles moved
REFILTER_FRACTION = 0.125


def _filter(x, h, kernel_kind, alpha_value, out, n):
    """CSR rows within 2h from the candidate slab of the last search.

    When the last filter ran on the same candidates and only a few particles moved since (an
    implicit coupling's repeated step: the fluid restored bit for bit, the wall moved by
    microns), only their rows and their candidates' rows are filtered again, in place; the
    result is the same as a full filter's.

    What changed since the last filter is left in ``out`` for a caller that keeps per-row
    results (``fluid.solver``'s repeated steps): ``out["changed"]`` is None (any row may have
    changed) or the rows filtered again (empty: none), and ``out["same_pattern"]`` tells
    whether those kept their neighbours' indices (``build``, the only caller, resets both
    and counts its calls in ``out["builds"]``)."""
    ccount = out["ccount"]
    last = out.get("x_filt")
    if (last is not None and last.shape == x.shape
            and out.get("filt_key") == (h, kernel_kind, alpha_value)):
        mark = out["mark"]
        moved = _moved(x, last, mark)
        start = out["start_filt"]
        npair = int(start[-1])
        nbr, W, F = out["nbr"], out["W"], out["F"]
        if moved == 0:
            out["changed"], out["same_pattern"] = out["dirty"][:0], True
            return start, nbr[:npair], W[:npair], F[:npair]
        if moved <= REFILTER_FRACTION * n:
            nd, same = _refilter(x, h, alpha_value, kernel_kind, out["slab"], ccount, start,
                                 nbr, W, F, mark, out["dirty"])
            if nd >= 0:
                out["refilters"] = out.get("refilters", 0) + 1
                out["changed"], out["same_pattern"] = out["dirty"][:nd], same
                last[:] = x
                return start, nbr[:npair], W[:npair], F[:npair]
    count = np.empty(n, np.int64)
    _filter_count(x, h, out["slab"], ccount, count)
    start = np.zeros(n + 1, np.int64)
    np.cumsum(count, out=start[1:])
    npair = int(start[-1])
    nbr, W, F = _csr_arrays(out, npair)
    _filter_pack(x, h, alpha_value, kernel_kind, out["slab"], ccount, start, nbr, W, F)
    if last is not None and last.shape == x.shape:      # the buffers kept while n holds
        last[:] = x
    else:
        out["x_filt"] = x.copy()
        out["mark"], out["dirty"] = np.empty(n, np.int8), np.empty(n, np.int64)
    out["start_filt"] = start
    out["filt_key"] = (h, kernel_kind, alpha_value)
    return start, nbr[:npair], W[:npair], F[:npair]


def _search_slab(x, h, kernel_kind, out, n):
    """Pass 1 into ``out["slab"]`` (grown until every row fits); returns the counts."""
    out["searches"] = out.get("searches", 0) + 1
    cell = 2.0 * h        # 3 cells a row (finer ones: docs/decisions/0010-finer-neighbour-cells.md)
    lo, ncell, cid, cell_start, order = cell_sort(x, cell)
    count = np.empty(n, np.int64)
    cap = out.get("cap", 32 if x.shape[1] == 2 else 96)
    while True:
        slab = out.get("slab")
        if slab is None or slab.shape[0] < n or slab.shape[1] != cap:
            slab = np.empty((max(n, 16), cap), np.int32)
            out["slab"] = slab
        _search(x, h, ncell, cid, cell_start, order, cap, count, slab)
        most = int(count.max()) if n else 0
        if most <= cap:
            break
        cap = most + 8
        out["cap"] = cap
        out["slab"] = None
    out["cap"] = cap
    return count
