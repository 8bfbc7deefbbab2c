"""Nearest-surface mapping: conservation, consistency, off-surface points, re-mapping cost."""
from __future__ import annotations

import time

import numpy as np
import pytest

from coupling import NearestSurfaceMap


def polyline(m=21, L=0.1, curve=0.0):
    s = np.linspace(0.0, L, m)
    nodes = np.c_[0.2 + curve * np.sin(np.pi * s / L), s]
    return nodes, np.c_[np.arange(m - 1), np.arange(1, m)]


def p2_arc(k=8, R=0.05):
    """Quadratic segments on a circular arc (corner nodes and exact mid nodes)."""
    th = np.linspace(0.0, np.pi / 2, 2 * k + 1)
    pts = np.c_[R * np.cos(th), R * np.sin(th)]
    corners = np.arange(0, 2 * k + 1, 2)
    mids = np.arange(1, 2 * k, 2)
    return pts, np.c_[corners[:-1], corners[1:], mids]


def tri_plate(n=6):
    g = np.linspace(0.0, 1.0, n)
    X, Y = np.meshgrid(g, g)
    nodes = np.c_[X.ravel(), Y.ravel(), 0.1 * X.ravel() + 0.05 * Y.ravel()]
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            tris += [[a, a + 1, a + n + 1], [a, a + n + 1, a + n]]
    return nodes, np.array(tris)


def on_surface_points(nodes, facets, n, rng, kind):
    f = rng.integers(0, facets.shape[0], n)
    if kind == "tri3":
        r = rng.uniform(size=(n, 2))
        flip = r.sum(1) > 1
        r[flip] = 1 - r[flip]
        A, B, C = (nodes[facets[f, i]] for i in range(3))
        return A + r[:, :1] * (B - A) + r[:, 1:] * (C - A)
    x = rng.uniform(size=(n, 1))
    return nodes[facets[f, 0]] + x * (nodes[facets[f, 1]] - nodes[facets[f, 0]])


def cross(x, F):
    if x.shape[1] == 2:
        return x[:, 0] * F[:, 1] - x[:, 1] * F[:, 0]
    return np.cross(x, F)


@pytest.mark.parametrize("case", ["seg2", "tri3"])
def test_force_and_moment_conserved_p1(case):
    rng = np.random.default_rng(1)
    nodes, facets = polyline(curve=0.01) if case == "seg2" else tri_plate()
    pts = on_surface_points(nodes, facets, 500, rng, case)
    M = NearestSurfaceMap(nodes, facets, pts)
    assert M.distance.max() < 1e-12
    F = rng.normal(size=pts.shape) * 100.0
    Fn = M.conservative(F)
    tot = F.sum(0)
    assert np.abs(Fn.sum(0) - tot).max() <= 1e-12 * np.abs(F).sum()
    mom_p = cross(pts, F).sum(0)
    mom_n = cross(nodes, Fn).sum(0)
    assert np.all(np.abs(mom_n - mom_p) <= 1e-12 * np.abs(cross(pts, F)).sum(0).max())


def test_p2_force_total_exact_and_points_on_curve():
    nodes, facets = p2_arc()
    rng = np.random.default_rng(2)
    th = rng.uniform(0.0, np.pi / 2, 300)
    pts = np.c_[0.05 * np.cos(th), 0.05 * np.sin(th)] * rng.uniform(0.97, 1.03, (300, 1))
    M = NearestSurfaceMap(nodes, facets, pts)
    F = rng.normal(size=pts.shape)
    assert np.abs(M.conservative(F).sum(0) - F.sum(0)).max() <= 1e-12 * np.abs(F).sum()
    # the foot points lie on the quadratic curve (interpolated by the shape functions) and are
    # the nearest points of it: |p - foot| <= distance to the interpolated curve sampled finely
    foot = M.consistent(nodes)
    assert np.abs(foot - M.projected).max() < 1e-14
    xi = np.linspace(0, 1, 2001)
    N = np.stack([(1 - xi) * (1 - 2 * xi), xi * (2 * xi - 1), 4 * xi * (1 - xi)], 1)
    curve = np.concatenate([N @ nodes[f] for f in facets])
    dmin = np.sqrt(((pts[:, None, :] - curve[None]) ** 2).sum(-1)).min(1)
    assert np.all(M.distance <= dmin + 1e-12)
    assert np.all(M.distance >= dmin - 1e-7)        # sampling resolution of the check
    # P2 projects onto the curve, not the chord: far better than the P1 chord distance
    assert M.distance.max() < 0.031 * 0.05 + 1e-9


@pytest.mark.parametrize("case", ["seg2", "seg3", "tri3"])
def test_linear_field_reproduced_exactly(case):
    rng = np.random.default_rng(3)
    if case == "seg2":
        nodes, facets = polyline(curve=0.01)
    elif case == "seg3":
        nodes, facets = p2_arc()
    else:
        nodes, facets = tri_plate()
    dim = nodes.shape[1]
    pts = nodes[rng.integers(0, len(nodes), 200)] + rng.normal(scale=0.003, size=(200, dim))
    M = NearestSurfaceMap(nodes, facets, pts)
    A = rng.normal(size=(dim, dim))
    b = rng.normal(size=dim)
    u = nodes @ A.T + b
    got = M.consistent(u)
    want = M.projected @ A.T + b            # the linear field at the foot points
    assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max()
    rows = np.asarray(M.weights.sum(axis=1)).ravel()
    assert np.abs(rows - 1.0).max() < 1e-13


def test_points_off_surface_map_to_foot_point():
    dx = 0.005
    nodes, facets = polyline(m=11, L=0.1)          # x = 0.2, y in [0, 0.1]
    y = np.arange(dx / 2, 0.1, dx)
    layers = [np.c_[np.full(y.size, 0.2 + (j + 0.5) * dx), y] for j in range(2)]
    beyond = np.array([[0.2 + dx / 2, 0.1 + dx / 2], [0.2 - dx, -0.5 * dx]])  # past the ends
    pts = np.concatenate(layers + [beyond])
    M = NearestSurfaceMap(nodes, facets, pts)
    n_in = 2 * y.size
    foot = M.projected[:n_in]
    assert np.abs(foot[:, 0] - 0.2).max() < 1e-15
    assert np.abs(foot[:, 1] - pts[:n_in, 1]).max() < 1e-15
    assert np.allclose(M.distance[:y.size], dx / 2, rtol=0, atol=1e-15)
    assert np.allclose(M.distance[y.size:n_in], 1.5 * dx, rtol=0, atol=1e-15)
    assert not M.outside[:n_in].any()
    # beyond the ends: the nearest node
    assert M.outside[n_in:].all()
    assert np.allclose(M.projected[n_in:], [[0.2, 0.1], [0.2, 0.0]], atol=1e-15)
    assert np.allclose(M.consistent(nodes)[n_in:], [[0.2, 0.1], [0.2, 0.0]], atol=1e-15)


def test_far_candidates_are_found():
    """Long and short facets mixed: the nearest facet's centre need not be among the nearest
    centres; the widening search must still find it (checked against brute force)."""
    rng = np.random.default_rng(4)
    y = np.r_[0.0, 1.0, np.linspace(1.001, 1.05, 40)]
    nodes = np.c_[np.zeros(y.size), y]
    facets = np.c_[np.arange(y.size - 1), np.arange(1, y.size)]
    pts = np.c_[rng.uniform(0.001, 0.05, 200), rng.uniform(0.8, 1.06, 200)]
    M = NearestSurfaceMap(nodes, facets, pts)
    a, b = nodes[facets[:, 0]], nodes[facets[:, 1]]
    t = np.clip(((pts[:, None] - a) * (b - a)).sum(-1) / ((b - a) ** 2).sum(-1), 0, 1)
    q = a + t[..., None] * (b - a)
    brute = np.sqrt(((pts[:, None] - q) ** 2).sum(-1)).min(1)
    assert np.abs(M.distance - brute).max() < 1e-15


def test_update_and_remap_cost(capsys):
    rng = np.random.default_rng(5)
    nodes, facets = polyline(m=201, L=1.0, curve=0.02)
    pts = on_surface_points(nodes, facets, 2000, rng, "seg2") + rng.normal(scale=0.002, size=(2000, 2))
    M = NearestSurfaceMap(nodes, facets, pts)
    shift = np.array([0.01, -0.003])
    t0 = time.perf_counter()
    reps = 5
    for _ in range(reps):
        M.update(nodes + shift, pts + shift)
    per = (time.perf_counter() - t0) / reps
    F = rng.normal(size=pts.shape)
    t0 = time.perf_counter()
    for _ in range(100):
        M.conservative(F)
        M.consistent(nodes)
    per_map = (time.perf_counter() - t0) / 100
    with capsys.disabled():
        print(f"\n[mapping] re-map of 2000 points onto 200 segments: {per * 1e3:.2f} ms; "
              f"consistent+conservative: {per_map * 1e6:.1f} us")
    # rigidly translated: same weights, same distances
    M0 = NearestSurfaceMap(nodes, facets, pts)
    assert np.abs(M.distance - M0.distance).max() < 1e-12
    assert np.abs((M.weights - M0.weights).toarray()).max() < 1e-9


def test_bad_input():
    nodes, facets = polyline()
    with pytest.raises(ValueError, match="outside"):
        NearestSurfaceMap(nodes, facets + 100, nodes)
    with pytest.raises(ValueError, match="no facets"):
        NearestSurfaceMap(nodes, np.zeros((0, 2), int), nodes)
    with pytest.raises(ValueError, match="dimension"):
        NearestSurfaceMap(nodes, facets, np.zeros((3, 3)))
    with pytest.raises(NotImplementedError):
        NearestSurfaceMap(np.zeros((6, 3)), np.arange(6)[None], np.zeros((1, 3)))
    M = NearestSurfaceMap(nodes, facets, nodes[:5])
    with pytest.raises(ValueError, match="nodal rows"):
        M.consistent(np.zeros((3, 2)))


def test_p2_foot_on_a_shared_node_is_inside():
    """A point whose perpendicular foot is exactly a node shared by two quadratic facets lies
    on the surface (not 'outside'); a point beyond the interface's end is outside."""
    from coupling.mapping import NearestSurfaceMap
    nodes = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 0.5], [0.0, 2.0], [0.0, 1.5]])
    facets = np.array([[0, 1, 2], [1, 3, 4]])
    pts = np.array([[-0.01, 1.0], [-0.01, 2.3], [-0.01, 0.0]])
    m = NearestSurfaceMap(nodes, facets, pts)
    assert not m.outside[0]
    assert m.outside[1]
    assert not m.outside[2]
    np.testing.assert_allclose(m.projected[0], [0.0, 1.0], atol=1e-12)
