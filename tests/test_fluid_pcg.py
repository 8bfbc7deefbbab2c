"""The PPE's own CG (fluid.pcg): IC(0) against PETSc's icc, what deflation, blocks and the drop
tolerance do to the iterations and the tolerance, a singular cluster, thread independence."""
import numba
import numpy as np
import pytest
import scipy.sparse as sp
from petsc4py import PETSc
from scipy.spatial import cKDTree

from fluid.pcg import DeflatedICC


def _sph_like_laplacian(nx=80, ny=40, dx=0.01, dirichlet_top=True, seed=1):
    """An M-matrix shaped like the PPE: particles on a jittered lattice, couplings
    -w(r) within 2.6 dx (a kernel-like weight), rows summing to zero but for a Dirichlet
    top row (the free surface) when ``dirichlet_top``."""
    rng = np.random.default_rng(seed)
    ij = np.array([(i, j) for j in range(ny) for i in range(nx)], float)
    x = (ij + 0.1 * rng.uniform(-1, 1, ij.shape)) * dx
    R = 2.6 * dx
    d = cKDTree(x).sparse_distance_matrix(cKDTree(x), R, output_type="coo_matrix")
    off = d.row != d.col
    r = d.data[off] / R
    w = sp.csr_matrix(((1 - r) ** 4 * (1 + 4 * r) / dx ** 2, (d.row[off], d.col[off])),
                      shape=(len(x), len(x)))
    diag = np.asarray(w.sum(axis=1)).ravel()
    if dirichlet_top:
        diag[ij[:, 1] == ny - 1] *= 2
    A = (sp.diags(diag) - w).tocsr()
    A.sort_indices()
    return A, x


def _petsc_icc(A, b, rtol):
    n = A.shape[0]
    M = PETSc.Mat().createAIJWithArrays((n, n), (A.indptr.astype(PETSc.IntType),
                                                  A.indices.astype(PETSc.IntType), A.data.copy()),
                                        comm=PETSc.COMM_SELF)
    ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
    ksp.setType("cg")
    ksp.getPC().setType("icc")
    ksp.setTolerances(rtol=rtol, atol=0.0, max_it=1000)
    ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    ksp.setOperators(M)
    x = np.zeros(n)
    ksp.solve(PETSc.Vec().createWithArray(b.copy()), PETSc.Vec().createWithArray(x))
    its = ksp.getIterationNumber()
    ksp.destroy()
    M.destroy()
    return x, its


def _solve(A, x, b, H, rtol=1e-6, **kw):
    s = DeflatedICC(rtol, 0.0, 1000, **kw)
    sol = np.zeros(len(b))
    its, res, ok = s.solve(A.indptr, A.indices, A.data, b, sol, x, np.arange(len(b)), H)
    return sol, its, res, ok, s


def test_plain_ic0_cg_is_petsc_icc_cg():
    """No deflation, no drop tolerance, one block: the same algorithm as PETSc's CG + icc."""
    A, x = _sph_like_laplacian()
    b = np.random.default_rng(2).normal(size=A.shape[0])
    ref, its_ref = _petsc_icc(A, b, 1e-6)
    sol, its, res, ok, _ = _solve(A, x, b, 0.0, theta=0.0, blocks=1)
    assert ok and abs(its - its_ref) <= 1
    assert np.linalg.norm(sol - ref) <= 1e-9 * np.linalg.norm(ref)


@pytest.mark.parametrize("theta, blocks", [(0.0, 1), (0.02, 2), (0.05, 4)])
def test_deflation_cuts_the_iterations_and_meets_the_tolerance(theta, blocks):
    """A smooth right side (as the PPE's: gravity and the large-scale flow) from a zero guess:
    the slow, smooth error is what the aggregates remove."""
    A, x = _sph_like_laplacian()
    b = 1.0 + np.sin(3 * x[:, 0]) * x[:, 1]
    _, its_plain, _, ok0, _ = _solve(A, x, b, 0.0, theta=theta, blocks=blocks)
    sol, its, res, ok, s = _solve(A, x, b, 0.05, theta=theta, blocks=blocks)
    assert ok0 and ok and s.k > 1
    assert its < 0.6 * its_plain          # measured: 31 -> 16 (theta 0, 1 block), 62 -> 20 (the defaults)
    true_res = np.linalg.norm(b - A @ sol)
    assert true_res <= 1e-6 * np.linalg.norm(b) * 1.01          # the stop test is honest
    assert abs(true_res - res) <= 1e-3 * true_res + 1e-14


def test_too_many_aggregates_coarsen():
    A, x = _sph_like_laplacian()
    b = np.ones(A.shape[0])
    *_, ok, s = _solve(A, x, b, 0.03, max_aggregates=20)
    assert ok and 1 < s.k <= 20


def test_a_cluster_no_surface_pins_is_reported_singular():
    """Pure Neumann rows (no free surface): z^T A z = 0 for the constant vector, the coarse
    matrix shows it and the solve fails instead of returning p + an arbitrary constant."""
    A, x = _sph_like_laplacian(nx=12, ny=10, dirichlet_top=False)
    b = np.random.default_rng(4).normal(size=A.shape[0])
    b -= b.mean()
    *_, ok, s = _solve(A, x, b, 0.05)
    assert not ok and s.singular


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="one core: one thread count")
def test_results_do_not_depend_on_the_thread_count():
    A, x = _sph_like_laplacian()
    b = np.random.default_rng(5).normal(size=A.shape[0])
    threads = numba.get_num_threads()
    try:
        out = []
        for t in (1, 2):
            numba.set_num_threads(t)
            out.append(_solve(A, x, b, 0.08, blocks=4)[0])
    finally:
        numba.set_num_threads(threads)
    assert np.array_equal(out[0], out[1])


def test_a_bad_matrix_fails_at_once_and_names_why():
    A, x = _sph_like_laplacian(nx=10, ny=10)
    b = np.ones(A.shape[0])
    Z = A.tolil()
    Z[5, 5] = 0.0
    Z = Z.tocsr()
    Z.sort_indices()
    sol, its, res, ok, s = _solve(Z, x, b, 0.05)
    assert not ok and its == 0 and "diagonal" in s.reason and s.singular   # no retry mends it
    b[3] = np.nan
    *_, ok, s = _solve(A, x, b, 0.05)
    assert not ok and "NaN" in s.reason and s.nan and not s.singular


def test_a_pattern_that_is_not_symmetric_does_not_overrun_the_factor():
    """Explicit zeros stored below the diagonal only: more lower entries than (nnz - n)/2 + n
    (the factor is sized from its own pattern, not from A's entry count)."""
    n = 200
    lower = sp.tril(sp.csr_matrix(np.ones((n, n))), k=-1).tocoo()
    A = sp.csr_matrix((np.r_[np.full(n, 4.0), np.zeros(lower.nnz)],
                       (np.r_[np.arange(n), lower.row], np.r_[np.arange(n), lower.col])),
                      shape=(n, n))
    A.sort_indices()
    x = np.c_[np.arange(n) * 0.01, np.zeros(n)]
    b = np.ones(n)
    sol, its, res, ok, s = _solve(A, x, b, 0.0, theta=0.0, blocks=1)
    assert ok and np.allclose(sol, 0.25)


def test_three_d_still_water_agrees_with_petsc_icc():
    """The solver in 3-D (27-wide coarse rows): 20 steps of still water in a box, against
    PETSc's icc on the same scene (measured: 1.2e-4 of the peak pressure apart, the peak
    0.6 % under rho g H)."""
    from fluid.config import FluidConfig, PPEConfig
    from fluid.geometry import SceneBuilder
    from fluid.solver import SPHSolver

    def run(pc):
        cfg = FluidConfig(dim=3, dx=0.01, dt=1e-3, gravity=(0.0, 0.0, -9.81),
                          ppe=PPEConfig(pc=pc, deflation_spacing=3.0))
        L, H, t = 0.08, 0.06, cfg.wall_layers * cfg.dx
        sb = SceneBuilder(cfg.dx, 3)
        sb.fluid_block((0, 0, 0), (L, L, H))
        sb.box((-t, -t, -t), (L + t, L + t, 0), "bed", faces=["z+"])
        sb.box((-t, -t, 0), (0, L + t, H + 2 * cfg.dx), "wall", faces=["x+"])
        sb.box((L, -t, 0), (L + t, L + t, H + 2 * cfg.dx), "wall", faces=["x-"])
        sb.box((0, -t, 0), (L, 0, H + 2 * cfg.dx), "wall", faces=["y+"])
        sb.box((0, L, 0), (L, L + t, H + 2 * cfg.dx), "wall", faces=["y-"])
        s = SPHSolver(cfg, sb.build())
        for _ in range(20):
            s.step()
        return s, s.p[s.kind == 0]
    s, p = run("deflated-icc")
    _, ref = run("icc")
    assert s._dicc.k > 1
    rho_g_H = 1000 * 9.81 * 0.06
    assert abs(p.max() - rho_g_H) < 0.03 * rho_g_H
    assert np.abs(p - ref).max() < 1e-3 * rho_g_H


def test_a_repeated_solve_reuses_the_preconditioner_only_for_the_same_pattern():
    """``reuse``: a matrix with the last solve's pattern and slightly changed values (a wall
    moved by microns) is preconditioned by the last factor and coarse space, and still meets
    the tolerance on its own true residual; another pattern, or no ``reuse``, sets up afresh."""
    A, x = _sph_like_laplacian()
    b = 1.0 + np.sin(3 * x[:, 0]) * x[:, 1]
    s = DeflatedICC(1e-6, 0.0, 1000)
    rows = np.arange(len(b))
    sol = np.zeros(len(b))
    its0, _, ok = s.solve(A.indptr, A.indices, A.data, b, sol, x, rows, 0.05, reuse=True)
    assert ok and not s.reused                        # nothing to reuse yet
    # the couplings changed by ~1e-4 (symmetric), the diagonal as before: an M-matrix still
    D = sp.diags(A.diagonal())
    Wt = (D - A).tocsr()
    Wt.data *= 1.0 + 1e-4 * np.random.default_rng(5).normal(size=Wt.data.size)
    Wt = (Wt + Wt.T) * 0.5
    A2 = (sp.diags(A.diagonal() + np.asarray((Wt - (D - A)).sum(axis=1)).ravel()) - Wt).tocsr()
    A2.sort_indices()
    assert np.array_equal(A2.indptr, A.indptr) and np.array_equal(A2.indices, A.indices)
    sol2 = np.zeros(len(b))
    its, res, ok = s.solve(A2.indptr, A2.indices, A2.data, b, sol2, x, rows, 0.05, reuse=True)
    assert ok and s.reused
    assert np.linalg.norm(b - A2 @ sol2) <= 1e-6 * np.linalg.norm(b) * 1.01
    assert its <= its0 + 2                            # the old factor serves as well
    fresh = np.zeros(len(b))
    its_f, _, _ = s.solve(A2.indptr, A2.indices, A2.data, b, fresh, x, rows, 0.05)
    assert not s.reused
    assert np.linalg.norm(sol2 - fresh) <= 1e-4 * np.linalg.norm(fresh)
    # another pattern (an entry dropped): set up afresh
    A3 = A2.tolil()
    A3[0, 1] = 0.0
    A3[1, 0] = 0.0
    A3 = A3.tocsr()
    A3.eliminate_zeros()
    A3.sort_indices()
    s.solve(A3.indptr, A3.indices, A3.data, b, np.zeros(len(b)), x, rows, 0.05, reuse=True)
    assert not s.reused
