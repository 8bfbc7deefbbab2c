"""Kernel, neighbour search and the SPH operators of the PPE, on small particle sets."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from fluid import kernels, neighbors, sph, sph2d
from fluid.config import FluidConfig
from fluid.geometry import SceneBuilder, lattice
from fluid.kinds import DIVERGENCE_FORMS
from fluid.solver import SPHSolver


@pytest.mark.parametrize("kind", [kernels.WENDLAND, kernels.CUBIC])
@pytest.mark.parametrize("dim", [2, 3])
def test_kernel_normalisation_and_gradient(kind, dim):
    h = 0.7
    a = kernels.alpha(kind, h, dim)
    r = np.linspace(0, 2 * h, 20001)
    W = np.array([kernels.w_and_f(kind, ri, h, a)[0] for ri in r])
    shell = 2 * np.pi * r if dim == 2 else 4 * np.pi * r ** 2
    assert np.trapz(W * shell, r) == pytest.approx(1.0, rel=1e-6)
    # F = (dW/dr)/r against a central difference
    for ri in (0.1, 0.5, 0.9, 1.3):
        e = 1e-6
        dW = (kernels.w_and_f(kind, ri + e, h, a)[0] - kernels.w_and_f(kind, ri - e, h, a)[0]) / (2 * e)
        assert kernels.w_and_f(kind, ri, h, a)[1] * ri == pytest.approx(dW, rel=1e-6)


@pytest.mark.parametrize("dim,clump", [(2, 0), (3, 0), (2, 120)])
def test_neighbours_match_brute_force(dim, clump):
    """Random particles (unsorted: the rows come out of order and are sorted); ``clump`` more
    packed within h of one point overflow the search's row capacity, which grows."""
    rng = np.random.default_rng(1)
    n = 1500 if dim == 2 else 1200
    x = rng.random((n, dim))
    h = 0.03 if dim == 2 else 0.06
    if clump:
        x = np.vstack([x, 0.5 + h * (rng.random((clump, dim)) - 0.5)])
        n = x.shape[0]
    x = np.ascontiguousarray(x)
    start, nbr, W, F = neighbors.build(x, h, kernels.WENDLAND, kernels.alpha(0, h, dim))
    pairs = cKDTree(x).query_pairs(2 * h, output_type="ndarray")
    ref = [set() for _ in range(n)]
    for i, j in pairs:
        ref[i].add(j)
        ref[j].add(i)
    for i in range(n):
        row = nbr[start[i]:start[i + 1]]
        assert np.all(np.diff(row) > 0), "rows must be sorted"
        assert set(row.tolist()) == ref[i]
    if clump:
        assert np.diff(start).max() > 32 + 8      # past the first row capacity (2-D: 32)
    # cached kernel values
    i = 7
    row = nbr[start[i]:start[i + 1]]
    r = np.linalg.norm(x[i] - x[row], axis=1)
    a = kernels.alpha(0, h, dim)
    assert np.allclose(W[start[i]:start[i + 1]], [kernels.w_and_f(0, ri, h, a)[0] for ri in r])


def test_neighbour_refilter_of_a_few_moved_particles_gives_the_same_pairs():
    """Within one search's skin, a build where only a few particles moved since the last
    filter (an implicit coupling's repeated step) filters only the rows they touch, in place,
    and returns what a fresh search returns; a move that makes or breaks a pair, or one of
    many particles, filters all rows; no move returns the last rows."""
    rng = np.random.default_rng(5)
    n, h, skin = 1200, 0.03, 0.01
    x = np.ascontiguousarray(rng.random((n, 2)))
    ids = np.arange(n)
    a = kernels.alpha(0, h, 2)
    out = {}
    fresh = lambda y: [c.copy() for c in neighbors.build(y, h, kernels.WENDLAND, a)]
    same = lambda got, y: all(np.array_equal(g, f) for g, f in zip(got, fresh(y)))
    neighbors.build(x, h, kernels.WENDLAND, a, out, skin=skin, ids=ids)
    y = x.copy()
    for trial in range(3):                     # a few particles move by microns
        k = rng.choice(n, 20, replace=False)
        y[k] += 1e-6 * rng.normal(size=(20, 2))
        got = neighbors.build(y, h, kernels.WENDLAND, a, out, skin=skin, ids=ids)
        assert same(got, y) and out["refilters"] == trial + 1
    got = [c.copy() for c in neighbors.build(y, h, kernels.WENDLAND, a, out, skin=skin, ids=ids)]
    assert same(got, y) and out["refilters"] == 3          # nothing moved
    # a particle moved just inside the 2h circle of one just outside it (by under skin/2): a
    # new pair
    t = cKDTree(y)
    band = t.query_pairs(2 * h + 0.25 * skin) - t.query_pairs(2 * h)
    i, j = min(band)
    dij = np.linalg.norm(y[j] - y[i])
    y[i] += (dij - 2 * h + 1e-5) * (y[j] - y[i]) / dij
    assert np.linalg.norm(y[i] - y[j]) < 2 * h
    got = neighbors.build(y, h, kernels.WENDLAND, a, out, skin=skin, ids=ids)
    assert same(got, y) and out["refilters"] == 3 and out["searches"] == 1
    y[:n // 2] += 1e-7                          # many moved: a full filter
    got = neighbors.build(y, h, kernels.WENDLAND, a, out, skin=skin, ids=ids)
    assert same(got, y) and out["refilters"] == 3 and out["searches"] == 1
    k = rng.choice(n, 5, replace=False)         # and the partial path again after it
    y[k] -= 1e-6
    got = neighbors.build(y, h, kernels.WENDLAND, a, out, skin=skin, ids=ids)
    assert same(got, y) and out["refilters"] == 4


def test_neighbour_skin_reuses_the_search_and_gives_the_same_pairs():
    """A Verlet skin: a build after moves of under skin/2 reuses the last search (filtering its
    candidates again) and returns exactly what a fresh search returns; a larger move, or the
    same particles in another order, searches again."""
    rng = np.random.default_rng(3)
    n, h = 1500, 0.03
    x = np.ascontiguousarray(rng.random((n, 2)))
    ids = np.arange(n)
    a = kernels.alpha(0, h, 2)
    skin = 0.01
    out = {}
    fresh = lambda y: [c.copy() for c in neighbors.build(y, h, kernels.WENDLAND, a)]
    got = [c.copy() for c in neighbors.build(x, h, kernels.WENDLAND, a, out, skin=skin, ids=ids)]
    assert all(np.array_equal(g, f) for g, f in zip(got, fresh(x)))
    assert (out["searches"], out.get("reuses", 0)) == (1, 0)
    for scale, searches, reuses in [(0.49, 1, 1), (0.49, 1, 2), (2.0, 2, 2)]:
        d = rng.normal(size=x.shape)
        d *= scale * skin / np.linalg.norm(d, axis=1).max()   # the largest move: scale * skin
        y = np.ascontiguousarray(out["x_ref"] + d)
        got = neighbors.build(y, h, kernels.WENDLAND, a, out, skin=skin, ids=ids)
        assert all(np.array_equal(g, f) for g, f in zip(got, fresh(y)))
        assert (out["searches"], out["reuses"]) == (searches, reuses)
    # a pair just outside 2h + skin whose ends move by exactly skin/2 towards each other lands
    # just inside 2h by rounding: the margin on the reuse test makes this a new search
    h2, sk, a0, R = 0.028934538190418555, 0.008333597680689142, 0.15539047259862082, 0.06620267406152623
    xr = np.array([[a0, 0.0], [a0 + R, 0.0], [a0 + 1.0, 0.5]])
    xm = xr.copy()
    xm[0, 0] += 0.5 * sk
    xm[1, 0] -= 0.5 * sk
    o2, a2 = {}, kernels.alpha(0, h2, 2)
    neighbors.build(xr, h2, kernels.WENDLAND, a2, o2, skin=sk, ids=np.arange(3))
    got = neighbors.build(xm, h2, kernels.WENDLAND, a2, o2, skin=sk, ids=np.arange(3))
    ref = neighbors.build(xm, h2, kernels.WENDLAND, a2)
    assert ref[1].size == 2 and all(np.array_equal(g, f) for g, f in zip(got, ref))
    perm = rng.permutation(n)                 # the same positions, reordered: a new search
    neighbors.build(np.ascontiguousarray(y[perm]), h, kernels.WENDLAND, a, out, skin=skin, ids=ids[perm])
    assert out["searches"] == 3


def _interior(s):
    """Particles whose kernel support lies wholly inside the block (geometric test)."""
    lo, hi = s.x.min(axis=0), s.x.max(axis=0)
    m = np.all((s.x - lo > 2 * s.h) & (hi - s.x > 2 * s.h), axis=1)
    assert m.sum() > 50
    return m


def _block_solver(n_side=24, **kw):
    dx = 0.01
    cfg = FluidConfig(dx=dx, **kw)
    sb = SceneBuilder(dx)
    sb.fluid_block((0, 0), (n_side * dx, n_side * dx))
    return SPHSolver(cfg, sb.build(), domain=((-1, -1), (1, 1)))


def _geometry(s):
    n = s.n_particles
    out = dict(vstar=np.zeros((n, 2)), divr=np.zeros(n), L=np.zeros((n, 2, 2)), rho=np.zeros(n),
               gradC=np.zeros((n, 2)))
    sph.predictor(particles=s.particles, pairs=s.pairs, V=s.V, rho0=1000.0, nu=0.0,
                  nu_t=np.zeros(n), eta2=1e-6, g=np.zeros(2), dt=1e-3, w_dx=s.w_dx, W0=s.W0,
                  correct=False, gscale=1.0, out=sph.PredictorOut(**out))
    return out


def _div(s, u, form):
    geo = _geometry(s)
    row_of = np.arange(s.n_particles)
    out = np.zeros(s.n_particles)
    sph.divergence(particles=s.particles, vstar=np.ascontiguousarray(u), row_of=row_of,
                   pairs=s.pairs, L=geo["L"], V=s.V, form=DIVERGENCE_FORMS[form], out=out)
    return out, geo


def test_divergence_of_linear_field_interior_and_near_free_surface():
    """The corrected consistent divergence is exact for u = G x everywhere, also where the
    kernel support is cut by the free surface; the seed's printed form (8) is not even zero for
    a uniform field there: the reason for the default (fluid.config.FluidConfig.divergence)."""
    s = _block_solver()
    G = np.array([[0.3, -0.2], [0.5, 0.7]])
    u = s.x @ G.T
    div, geo = _div(s, u, "corrected")
    surface_band = geo["divr"] < 0.75 * 2  # particles whose support is cut
    near = ~_interior(s) & ~surface_band
    assert near.sum() > 20 and surface_band.sum() > 20
    np.testing.assert_allclose(div, np.trace(G), rtol=0, atol=1e-9)
    # the uncorrected difference form is exact only in the interior (lattice sum ~0.974)
    div_d, _ = _div(s, u, "difference")
    interior = _interior(s)
    assert np.all(np.abs(div_d[interior] / np.trace(G) - 1) < 0.05)
    assert np.max(np.abs(div_d[surface_band] / np.trace(G) - 1)) > 0.2
    # printed (8): a uniform field is not divergence-free near the surface
    uni = np.tile([0.4, -0.3], (s.n_particles, 1))
    div_p, _ = _div(s, uni, "printed")
    div_c, _ = _div(s, uni, "corrected")
    assert np.max(np.abs(div_p[surface_band])) > 1.0
    assert np.max(np.abs(div_c)) < 1e-9


def _ppe_matrix(s, normalise=True):
    """The real PPE assembly with every particle a row (no Dirichlet rows): (A, S)."""
    from scipy.sparse import csr_matrix
    n = s.n_particles
    row_of = np.arange(n, dtype=np.int64)
    counts = np.empty(n, np.int64)
    sph.ppe_count(s.kind, row_of, s.start, s.nbr, counts)
    indptr = np.zeros(n + 1, np.int32)
    np.cumsum(counts, out=indptr[1:])
    indices = np.empty(indptr[-1], np.int32)
    data = np.empty(indptr[-1])
    scale = np.ones(n)
    state = sph.Particles(s.x, s.v, np.zeros(n), s.kind)
    sph.ppe_fill(particles=state, row_of=row_of, pairs=s.pairs, V=s.V, rho0=1000.0, dt=1e-3,
                 div=np.zeros(n), rho=np.full(n, 1000.0), alpha=0.0, normalise=normalise,
                 system=sph.PPESystem(indptr, indices, data, np.empty(n)), scale=scale)
    return csr_matrix((data, indices, indptr), shape=(n, n)), scale


def _laplacian(s, q):
    """-(A q)/S: eq. (7), normalised, from the real PPE assembly."""
    A, scale = _ppe_matrix(s)
    assert abs(A - A.T).max() < 1e-12 * abs(A).max(), "the PPE matrix must be symmetric"
    return -(A @ q) / scale


def test_laplacian_exact_on_quadratic_in_the_interior():
    s = _block_solver()
    geo = _geometry(s)
    x, y = s.x[:, 0], s.x[:, 1]
    interior = _interior(s)
    for q, lap in ((x ** 2 + y ** 2, 4.0), (3 * x ** 2 - x * y + 2 * y ** 2 + x, 10.0)):
        got = _laplacian(s, q)
        np.testing.assert_allclose(got[interior], lap, rtol=1e-9)
    # near the free surface (support cut), eq. (7) is not consistent: the error is O(1) there,
    # which is why free-surface particles are Dirichlet rows and the next layer is measured here
    near = ~interior & (geo["divr"] > 1.5)
    assert near.sum() > 20
    err = np.abs(_laplacian(s, x ** 2 + y ** 2)[near] / 4.0 - 1)
    assert 0.01 < np.median(err) < 2.0


def test_seed_laplacian_off_by_lattice_sum():
    """Unnormalised eq. (7) on the lattice is off by the lattice moment (documented)."""
    s = _block_solver(laplacian="seed")
    geo = _geometry(s)
    x, y = s.x[:, 0], s.x[:, 1]
    interior = _interior(s)
    A, _ = _ppe_matrix(s, normalise=False)
    lap = -(A @ (x ** 2 + y ** 2))
    ratio = np.median(lap[interior]) / 4.0
    assert ratio == pytest.approx(np.median(geo["divr"][interior]) / 2.0, rel=1e-9)
    assert abs(ratio - 1) > 0.01


def test_eddy_viscosity_exact_on_shear_and_zero_on_rigid_motion():
    """SPS (Smagorinsky) nu_t = (C_s dx)^2 |S|: |S| = gamma for the simple shear u = (gamma y, 0)
    wherever the support is full or cut (corrected gradient), 0 for a rigid rotation."""
    s = _block_solver(turbulence="sps")
    fl = s.kind == 0
    cs_dx2 = (0.12 * s.dx) ** 2
    out = np.empty(s.n_particles)
    gamma = 3.0
    s.v[:] = 0.0
    s.v[:, 0] = gamma * s.x[:, 1]
    sph.eddy_viscosity(s.x, s.v, s.kind, s.start, s.nbr, s.F, s.V, cs_dx2, out)
    assert np.allclose(out[fl], cs_dx2 * gamma, rtol=1e-9)       # interior, edges and corners
    omega = 2.0
    s.v[:, 0] = -omega * s.x[:, 1]
    s.v[:, 1] = omega * s.x[:, 0]
    sph.eddy_viscosity(s.x, s.v, s.kind, s.start, s.nbr, s.F, s.V, cs_dx2, out)
    assert np.abs(out[fl]).max() < 1e-9 * cs_dx2 * omega


@pytest.mark.parametrize("correct", [False, True])
def test_2d_sweeps_equal_the_general_kernels_bit_for_bit(correct):
    """fluid.sph2d (scalar 2-D sweeps) against fluid.sph's general *_nd kernels, on a dam
    break a few steps in (walls, a free surface, moving particles, random pressures and
    velocities, the wall-gap guard acting): every output equal bit for bit."""
    cfg = FluidConfig(dx=0.02, dt=2e-3, expected_speed=1.0)
    sb = SceneBuilder(0.02)
    sb.fluid_block((0, 0), (0.2, 0.3))
    sb.fluid_block((0.45, 0.3), (0.47, 0.32))     # a lone drop: the identity-L branch
    sb.tank(0.6, 0.4, cfg.wall_layers)
    s = SPHSolver(cfg, sb.build())
    for _ in range(10):
        s.step()
    rng = np.random.default_rng(5)
    n, V, dt = s.n_particles, s.V, 2e-3
    x, kind, st, nb, W, F = s.x, s.kind, s.start, s.nbr, s.W, s.F
    v = np.ascontiguousarray(s.v + rng.normal(scale=1.0, size=s.v.shape))
    p = np.ascontiguousarray(1e3 * rng.random(n))
    nu_t = 1e-5 * rng.random(n)
    g = np.array([0.0, -9.81])

    def run(fn, *outs):
        res = [np.zeros_like(o) for o in outs]
        fn(*res)
        return res

    pred = lambda f: (lambda *o: f(x, v, p, kind, st, nb, W, F, V, 1000.0, 1e-6, nu_t, 1e-6, g, dt, s.w_dx, s.W0,
                                   correct, s.gscale, *o))
    shapes = (np.zeros((n, 2)), np.zeros(n), np.zeros((n, 2, 2)), np.zeros(n), np.zeros((n, 2)))
    a, b = run(pred(sph2d.predictor), *shapes), run(pred(sph.predictor_nd), *shapes)
    assert all(np.array_equal(u, w) for u, w in zip(a, b))
    vstar, divr, L, rho, gradC = a
    fluid = kind == 0
    assert any(np.array_equal(L[i], np.eye(2)) for i in np.nonzero(fluid)[0]), "no identity-L row"
    row_of = np.full(n, -1, np.int64)
    surface, nrow = sph.classify(kind, divr, 0.75 * 2, s._wet, row_of)   # dry walls drop out
    assert 0 < nrow < n and surface.any()
    for form in (0, 1, 2):
        d2, dn = np.zeros(n), np.zeros(n)
        sph2d.divergence(x, vstar, kind, row_of, st, nb, F, L, V, form, d2)
        sph.divergence_nd(x, vstar, kind, row_of, st, nb, F, L, V, form, dn)
        assert np.array_equal(d2, dn)
    counts = np.empty(nrow, np.int64)
    sph.ppe_count(kind, row_of, st, nb, counts)
    indptr = np.zeros(nrow + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    for normalise in (False, True):
        uterms = []
        for fn in (sph2d.uniform_terms, sph.uniform_terms_nd):
            un, S = np.zeros((n, 2)), np.zeros(n)
            fn(x, kind, st, nb, F, L, V, s.gscale, correct, normalise, un, S)
            uterms.append((un, S))
        assert all(np.array_equal(u, w) for u, w in zip(*uterms))
        for with_uni in (False, True):
            un, S = uterms[0] if with_uni else (np.zeros((1, 2)), np.zeros(1))
            outs = []
            for fn in (sph2d.ppe_fill, sph.ppe_fill_nd):
                ix, da = np.empty(indptr[-1], np.int64), np.empty(indptr[-1])
                bb, sc = np.empty(nrow), np.empty(n)
                fn(x, p, kind, row_of, st, nb, F, V, 1000.0, dt, d2, rho, 0.05, normalise, un, S,
                   with_uni, indptr, ix, da, bb, sc)
                outs.append((ix, da, bb, sc[row_of >= 0]))
            assert all(np.array_equal(u, w) for u, w in zip(*outs))
            if with_uni:     # the scale uniform_terms gives is the one the fill computes
                assert np.array_equal(uterms[0][1][row_of >= 0], outs[0][3])
    assert (s._wet[kind != 0] == 0).any()
    pc = np.ascontiguousarray(100 * rng.normal(size=n))
    for shift, gap in [(0.5, 0.5), (0.0, 0.0)]:
        outs = []
        for fn in (sph2d.corrector, sph.corrector_nd):
            pp, xn, vn, gd = p.copy(), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n, np.int8)
            # a large dt against the fast random velocities: the wall-gap guard acts
            fn(x, v, vstar, pp, pc, kind, row_of, surface, st, nb, F, L, V, 1000.0, 0.02, s.h, correct,
               s.gscale, True, gradC, shift, s.dx, gap, xn, vn, gd)
            outs.append((pp, xn, vn, gd))
        assert all(np.array_equal(u, w) for u, w in zip(*outs))
        assert (outs[0][3].sum() > 0) == (gap > 0)


def test_log_law_friction_velocity():
    """u_tau solves U/u_tau = ln(E y u_tau/nu)/kappa above y+ = 11.53 and is the laminar
    sqrt(nu U / y) below; the two meet there (u+ = y+ = 11.53 on both branches)."""
    nu = 1.0e-6
    for U, y in [(1.5, 7e-4), (0.3, 2e-3), (3.0, 1.4e-3)]:
        ut = sph.log_law_utau(U, y, nu)
        assert y * ut / nu > sph.LAM_YPLUS
        assert U / ut == pytest.approx(np.log(sph.LOG_E * y * ut / nu) / sph.KAPPA, rel=1e-10)
    U, y = 1e-3, 5e-4                                   # y+ ~ 0.7: viscous sublayer
    assert sph.log_law_utau(U, y, nu) == pytest.approx(np.sqrt(nu * U / y), rel=1e-14)
    assert np.log(sph.LOG_E * sph.LAM_YPLUS) / sph.KAPPA == pytest.approx(sph.LAM_YPLUS, rel=2e-3)
    assert sph.log_law_utau(0.0, y, nu) == 0.0


def test_log_law_wall_function_shears_only_the_first_layer():
    """A water layer sliding at U over the bed: the first particle row (y = dx/2) loses
    dt u_tau^2/dx (its laminar wall-pair viscous term replaced), the rows above keep the
    predictor's value; a bed moving with the water exerts no shear."""
    dx, U, dt, nu = 0.002, 1.2, 1e-4, 1e-6
    cfg = FluidConfig(dx=dx, nu=nu, wall_model="log-law")
    sb = SceneBuilder(dx)
    sb.tank(0.2, 0.04, cfg.wall_layers)
    sb.fluid_block((0.0, 0.0), (0.2, 0.02))
    s = SPHSolver(cfg, sb.build(), domain=((-1, -1), (1, 1)))
    n = s.n_particles
    fl = s.kind == 0
    s.v[:] = 0.0
    s.v[fl, 0] = U
    eta2 = 0.01 * s.h ** 2
    v_nu, v_0 = _geometry_nu(s, nu, dt, eta2), _geometry_nu(s, 0.0, dt, eta2)
    out = v_nu.copy()
    tau = np.empty(n)
    sph.wall_function(s.x, s.v, s.kind, s.start, s.nbr, s.W, s.F, s.V, nu, np.zeros(n), eta2,
                      dx, dt, out, tau)
    mid = fl & (np.abs(s.x[:, 0] - 0.1) < 0.05)         # away from the side walls
    first = mid & (np.abs(s.x[:, 1] - 0.5 * dx) < 1e-9)
    above = mid & (s.x[:, 1] > dx)
    assert first.sum() > 20 and above.sum() > 100
    ut = sph.log_law_utau(U, 0.5 * dx, nu)
    assert np.allclose(tau[first], ut ** 2, rtol=1e-12)
    assert np.allclose(out[first, 0], v_0[first, 0] - dt * ut ** 2 / dx, rtol=0, atol=1e-13)
    assert np.allclose(out[first, 1], v_0[first, 1], rtol=0, atol=1e-13)
    assert np.array_equal(out[above], v_nu[above]) and not tau[above].any()
    assert not np.allclose(v_nu[first, 0], v_0[first, 0], rtol=0, atol=1e-12)  # there was a laminar term
    s.v[~fl, 0] = U                                     # the bed moves with the water
    out = _geometry_nu(s, nu, dt, eta2)
    sph.wall_function(s.x, s.v, s.kind, s.start, s.nbr, s.W, s.F, s.V, nu, np.zeros(n), eta2,
                      dx, dt, out, tau)
    assert not tau[first].any()


def _geometry_nu(s, nu, dt, eta2):
    n = s.n_particles
    vs = np.zeros((n, 2))
    sph.predictor(particles=s.particles, pairs=s.pairs, V=s.V, rho0=1000.0, nu=nu,
                  nu_t=np.zeros(n), eta2=eta2, g=np.zeros(2), dt=dt, w_dx=s.w_dx, W0=s.W0,
                  correct=False, gscale=1.0,
                  out=sph.PredictorOut(vs, np.zeros(n), np.zeros((n, 2, 2)), np.zeros(n),
                                       np.zeros((n, 2))))
    return vs
