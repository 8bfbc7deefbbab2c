"""Nearest-surface mapping between fluid interface particles and structure interface facets.

Each fluid point is projected onto its nearest facet of the structure's wetted surface; the
facet id, the local coordinate of the foot point and the facet's shape-function values there are
stored. Where the projection falls outside every facet the closest point of the closed facet is
used, which is then a facet node (or, in 3-D, a point on a facet edge): the clipped projection.

* ``consistent(values)``  (m, c) nodal values  -> (n, c) values at the points   (u, v: S -> F)
* ``conservative(forces)`` (n, c) point forces -> (m, c) nodal forces           (F: F -> S)

``conservative`` is the transpose of ``consistent`` (``W.T``), so the total force is preserved
exactly (each row of ``W`` sums to one) and, for points lying on the surface, the moment too
(``sum_a X_a W_ia = x_i`` for isoparametric facets).

Supported facets:

* 2-D, npf = 2: straight segments (P1), local coordinate xi in [0, 1].
* 2-D, npf = 3: quadratic segments (P2) with node order ``[end0, end1, mid]``; the foot point is
  found by Newton's method on the quadratic curve, started from the straight-segment projection.
* 3-D, npf = 3: linear triangles (P1), local coordinates (xi, eta) with N = [1-xi-eta, xi, eta].

Everything is vectorised over points; candidate facets come from a KD-tree over the facet
centres, widened only for the (rare) points whose nearest facet could lie outside the first set.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

__all__ = ["NearestSurfaceMap", "shape_functions"]


def _as2d(a, name: str, dtype=np.float64) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=dtype)
    if a.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D array, got shape {a.shape}")
    return a


def shape_functions(kind: str, local: np.ndarray) -> np.ndarray:
    """Shape-function values (n, npf) at local coordinates (n, l) for a facet kind."""
    if kind == "seg2":
        x = local[:, 0]
        return np.stack([1.0 - x, x], axis=1)
    if kind == "seg3":
        x = local[:, 0]
        return np.stack([(1.0 - x) * (1.0 - 2.0 * x), x * (2.0 * x - 1.0), 4.0 * x * (1.0 - x)], axis=1)
    if kind == "tri3":
        x, y = local[:, 0], local[:, 1]
        return np.stack([1.0 - x - y, x, y], axis=1)
    raise ValueError(f"unknown facet kind {kind!r}")


def _closest_seg2(p, a, b):
    ab = b - a
    L2 = np.einsum("ij,ij->i", ab, ab)
    t = np.einsum("ij,ij->i", p - a, ab) / np.where(L2 > 0, L2, 1.0)
    inside = (t >= 0.0) & (t <= 1.0)
    t = np.clip(t, 0.0, 1.0)
    q = a + t[:, None] * ab
    return q, t[:, None], inside


def _closest_seg3(p, a, b, c, iters: int = 12):
    """Closest point on the quadratic curve x(xi) = N0 a + N1 b + N2 c (c = mid node)."""
    _, t0, _ = _closest_seg2(p, a, b)
    x = t0[:, 0].copy()
    for _ in range(iters):
        N = shape_functions("seg3", x[:, None])
        dN = np.stack([4.0 * x - 3.0, 4.0 * x - 1.0, 4.0 - 8.0 * x], axis=1)
        q = N[:, 0:1] * a + N[:, 1:2] * b + N[:, 2:3] * c
        dq = dN[:, 0:1] * a + dN[:, 1:2] * b + dN[:, 2:3] * c
        d2q = 4.0 * a + 4.0 * b - 8.0 * c
        r = q - p
        f = np.einsum("ij,ij->i", r, dq)
        gn = np.einsum("ij,ij->i", dq, dq)
        fp = gn + np.einsum("ij,ij->i", r, d2q)
        fp = np.where(fp > 0.1 * gn, fp, gn)  # Gauss-Newton where the curvature term misleads
        step = f / np.where(fp > 0, fp, 1.0)
        x_new = np.clip(x - step, 0.0, 1.0)
        # converged: no local coordinate moved by more than 1e-12 (of the facet's length; the
        # step itself stays large at a clipped end, which the old test waited on for all 12)
        done = not np.any(np.abs(x_new - x) > 1e-12)
        x = x_new
        if done:
            break
    N = shape_functions("seg3", x[:, None])
    q = N[:, 0:1] * a + N[:, 1:2] * b + N[:, 2:3] * c
    # the end points are candidates too (the curve's distance function need not be convex)
    for xe, e in ((0.0, a), (1.0, b)):
        de = np.einsum("ij,ij->i", p - e, p - e)
        dq_ = np.einsum("ij,ij->i", p - q, p - q)
        better = de < dq_
        if np.any(better):
            x = np.where(better, xe, x)
            q = np.where(better[:, None], e, q)
    # perpendicular foot: strictly inside, or at an end node where the point does not lie
    # beyond the curve's end (a foot exactly on a node shared by two facets is inside both)
    t0 = -3.0 * a - b + 4.0 * c          # dq/dx at x = 0
    t1 = a + 3.0 * b - 4.0 * c           # dq/dx at x = 1
    tol = 1e-12 * np.einsum("ij,ij->i", t0, t0)
    at0 = (x == 0.0) & (np.einsum("ij,ij->i", p - a, t0) >= -tol)
    at1 = (x == 1.0) & (np.einsum("ij,ij->i", p - b, t1) <= tol)
    inside = ((x > 0.0) & (x < 1.0)) | at0 | at1
    return q, x[:, None], inside


def _closest_tri3(p, a, b, c):
    """Closest point on triangles (Ericson, Real-Time Collision Detection 5.1.5), vectorised."""
    ab, ac, ap = b - a, c - a, p - a
    dot = lambda u, v: np.einsum("ij,ij->i", u, v)  # noqa: E731
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp = p - b
    d3, d4 = dot(ab, bp), dot(ac, bp)
    cp = p - c
    d5, d6 = dot(ab, cp), dot(ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    with np.errstate(divide="ignore", invalid="ignore"):
        v_ab = d1 / (d1 - d3)
        w_ac = d2 / (d2 - d6)
        w_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        den = 1.0 / (va + vb + vc)
        v_in, w_in = vb * den, vc * den
    conds = [
        (d1 <= 0) & (d2 <= 0),
        (d3 >= 0) & (d4 <= d3),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (d6 >= 0) & (d5 <= d6),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),
    ]
    xi = np.select(conds, [0.0, 1.0, v_ab, 0.0, 0.0, 1.0 - w_bc], default=v_in)
    eta = np.select(conds, [0.0, 0.0, 0.0, 1.0, w_ac, w_bc], default=w_in)
    inside = ~np.any(np.stack(conds), axis=0)
    q = a + xi[:, None] * ab + eta[:, None] * ac
    return q, np.stack([xi, eta], axis=1), inside


class NearestSurfaceMap:
    """Projection of ``points`` (n, dim) onto the surface ``nodes`` (m, dim) / ``facets`` (k, npf).

    Attributes after construction (and after each :meth:`update`):

    ``facet`` (n,) int    nearest facet of each point
    ``local`` (n, l)      local coordinate(s) of the foot point on that facet
    ``projected`` (n, dim) the foot points
    ``distance`` (n,)     distance of each point to the surface
    ``outside`` (n,) bool the perpendicular projection fell outside every facet (clipped: foot
                          point on the facet's boundary, a node in 2-D)
    ``weights``           scipy.sparse CSR (n, m): consistent = W @ values
    ``remap_time_s``      wall time of the last (re)mapping
    """

    def __init__(self, nodes, facets, points):
        self.facets = _as2d(facets, "facets", np.int64)
        nodes = _as2d(nodes, "nodes")
        self.dim = nodes.shape[1]
        k, npf = self.facets.shape
        if k == 0:
            raise ValueError("the interface has no facets")
        if self.dim == 2 and npf == 2:
            self.kind = "seg2"
        elif self.dim == 2 and npf == 3:
            self.kind = "seg3"
        elif self.dim == 3 and npf == 3:
            self.kind = "tri3"
        elif self.dim == 3 and npf == 6:
            raise NotImplementedError("P2 (6-node) triangle facets are not supported yet; "
                                      "use P1 interface facets in 3-D")
        else:
            raise ValueError(f"unsupported facets: dim={self.dim}, nodes per facet={npf} "
                             "(2-D: 2 or 3, 3-D: 3)")
        if self.facets.min() < 0 or self.facets.max() >= nodes.shape[0]:
            raise ValueError(f"facets refer to node ids outside 0..{nodes.shape[0] - 1}")
        self.update(nodes, points)

    # -- building --------------------------------------------------------------------------

    def update(self, nodes=None, points=None) -> "NearestSurfaceMap":
        """Re-map after the nodes and/or points moved (facet connectivity unchanged)."""
        t0 = time.perf_counter()
        if nodes is not None:
            self.nodes = _as2d(nodes, "nodes")
            if self.nodes.shape[1] != self.dim:
                raise ValueError(f"nodes: expected dimension {self.dim}, got {self.nodes.shape[1]}")
        if points is not None:
            self.points = _as2d(points, "points")
            if self.points.shape[1] != self.dim:
                raise ValueError(f"points: expected dimension {self.dim}, got {self.points.shape[1]}")
        X = self.nodes[self.facets]  # (k, npf, dim)
        centres = X.mean(axis=1)
        ctrl = X
        if self.kind == "seg3":  # the Bezier control point bounds the curve's bulge
            bez = 2.0 * X[:, 2] - 0.5 * (X[:, 0] + X[:, 1])
            ctrl = np.concatenate([X, bez[:, None, :]], axis=1)
        r_max = float(np.sqrt(((ctrl - centres[:, None, :]) ** 2).sum(-1)).max())
        tree = cKDTree(centres)
        k = centres.shape[0]
        n = self.points.shape[0]
        facet = np.zeros(n, dtype=np.int64)
        local = np.zeros((n, 2 if self.kind == "tri3" else 1))
        proj = np.zeros((n, self.dim))
        dist = np.full(n, np.inf)
        inside = np.zeros(n, dtype=bool)
        todo = np.arange(n)
        K = min(k, 4 if self.dim == 2 else 8)
        while todo.size:
            dc, idx = tree.query(self.points[todo], K)
            dc = dc.reshape(todo.size, K)
            idx = idx.reshape(todo.size, K)
            p = np.repeat(self.points[todo], K, axis=0)
            f = idx.ravel()
            q, loc, ins = self._closest(p, f)
            d = np.sqrt(((p - q) ** 2).sum(-1)).reshape(todo.size, K)
            j = np.argmin(d, axis=1)
            rows = np.arange(todo.size)
            sel = rows * K + j
            facet[todo] = idx[rows, j]
            local[todo] = loc[sel]
            proj[todo] = q[sel]
            dist[todo] = d[rows, j]
            inside[todo] = ins[sel]
            if K >= k:
                break
            # a facet not yet considered could be nearer if its centre is within d + r_max
            todo = todo[dist[todo] > dc[:, -1] - r_max]
            K = min(k, 4 * K)
        self.facet, self.local, self.projected, self.distance = facet, local, proj, dist
        self.offsets = self.points - proj       # foot -> point, carried rigidly by rotation()
        # each point's facet nodes and (P2 segments) the shape functions' derivatives at its
        # foot, for _tangent, which the wall's motion evaluates every sub-iteration
        self._foot_nodes = self.facets[facet]
        if self.kind == "seg3":
            x = local[:, 0]
            self._dN = np.stack([4.0 * x - 3.0, 4.0 * x - 1.0, 4.0 - 8.0 * x], axis=1)
        self._t_ref = self._tangent(self.nodes) if self.dim == 2 else None
        self.outside = ~inside
        N = shape_functions(self.kind, local)
        npf = self.facets.shape[1]
        self.weights = sp.csr_matrix(
            (N.ravel(), self.facets[facet].ravel(), np.arange(0, n * npf + 1, npf)),
            shape=(n, self.nodes.shape[0]))
        self._wt = self.weights.T.tocsr()
        self.remap_time_s = time.perf_counter() - t0
        return self

    def _closest(self, p, f):
        F = self.facets[f]
        a, b, c = self.nodes[F[:, 0]], self.nodes[F[:, 1]], None
        if self.kind == "seg2":
            return _closest_seg2(p, a, b)
        c = self.nodes[F[:, 2]]
        if self.kind == "seg3":
            return _closest_seg3(p, a, b, c)
        return _closest_tri3(p, a, b, c)

    # -- mapping -----------------------------------------------------------------------------

    @property
    def n_points(self) -> int:
        return self.points.shape[0]

    @property
    def n_nodes(self) -> int:
        return self.nodes.shape[0]

    def consistent(self, values) -> np.ndarray:
        """Nodal values (m, c) interpolated at the projected points -> (n, c)."""
        v = np.asarray(values, dtype=np.float64)
        if v.shape[0] != self.n_nodes:
            raise ValueError(f"consistent: expected {self.n_nodes} nodal rows, got {v.shape[0]}")
        return np.ascontiguousarray(self.weights @ v)

    # -- rotation of the layers behind the surface (2-D) ------------------------------------------

    def _tangent(self, values) -> np.ndarray:
        """d/dxi of the nodal field ``values`` at each point's foot (n, 2): linear in values;
        of the nodes, the surface's tangent."""
        X = np.asarray(values, dtype=np.float64)[self._foot_nodes]   # (n, npf, 2)
        if self.kind == "seg2":
            return X[:, 1] - X[:, 0]
        return np.einsum("ij,ijk->ik", self._dN, X)

    def rotation(self, u) -> np.ndarray:
        """The rotation angle (n,) of the surface at each point's foot when the nodes move by
        ``u`` (2-D): the angle from the reference tangent to the displaced one."""
        if self.dim != 2:
            raise NotImplementedError("rotation of the boundary layers: 2-D only")
        t0 = self._t_ref
        t1 = t0 + self._tangent(u)
        return np.arctan2(t0[:, 0] * t1[:, 1] - t0[:, 1] * t1[:, 0], np.einsum("ij,ij->i", t0, t1))

    def angular_velocity(self, u, v) -> np.ndarray:
        """d(rotation)/dt (n,) for nodal displacement ``u`` and velocity ``v`` (2-D)."""
        t = self._t_ref + self._tangent(u)
        td = self._tangent(v)
        return (t[:, 0] * td[:, 1] - t[:, 1] * td[:, 0]) / np.einsum("ij,ij->i", t, t)

    def motion(self, u, v=None):
        """Displacement (and velocity) of the points as if each were rigidly attached to its
        foot: u_p = u(foot) + (R(theta) - I) o, v_p = v(foot) + omega x R(theta) o, with o the
        foot-to-point offset and theta the surface's rotation there. For points on the surface
        (o = 0) it is ``consistent``; for the boundary-particle layers behind a wetted face it
        keeps the layers normal to the face when the structure rotates (translating them, as
        ``consistent`` does, shears them: 30 degrees at the elastic gate's tip). Returns
        (u_p, v_p or None, theta)."""
        u = np.asarray(u, dtype=np.float64)
        th = self.rotation(u)
        c, s_ = np.cos(th), np.sin(th)
        o = self.offsets
        Ro = np.stack([c * o[:, 0] - s_ * o[:, 1], s_ * o[:, 0] + c * o[:, 1]], axis=1)
        up = self.consistent(u) + Ro - o
        vp = None
        if v is not None:
            w = self.angular_velocity(u, v)
            vp = self.consistent(v) + w[:, None] * np.stack([-Ro[:, 1], Ro[:, 0]], axis=1)
        return up, vp, th

    def conservative(self, forces) -> np.ndarray:
        """Point forces (n, c) distributed onto the nodes with W^T -> (m, c); sums preserved."""
        F = np.asarray(forces, dtype=np.float64)
        if F.shape[0] != self.n_points:
            raise ValueError(f"conservative: expected {self.n_points} point rows, got {F.shape[0]}")
        return np.ascontiguousarray(self._wt @ F)


class WatchPoints:
    """preCICE's watch-points: named points on the structure's interface whose displacement is
    logged. Each point is projected onto the interface (reference configuration) once and its
    displacement interpolated consistently from the nodal one, as the fluid's particles are.

    ``points``: {name: [x, y(, z)]}; ``tolerance``: the largest allowed distance of a point from
    the interface (a point farther off is a typo, not a place on the structure)."""

    def __init__(self, points: dict, nodes, facets, tolerance: float):
        nodes = _as2d(nodes, "nodes")
        dim = nodes.shape[1]
        self.names = list(points)
        for n in self.names:
            if len(points[n]) != dim:
                raise ValueError(f"watch point {n!r}: {list(points[n])} has {len(points[n])} "
                                 f"coordinates; the interface is {dim}-D")
        P = np.array([points[n] for n in self.names], dtype=np.float64).reshape(-1, dim)
        self.points = P
        self.map = NearestSurfaceMap(nodes, facets, P) if len(P) else None
        if self.map is not None:
            far = np.flatnonzero(self.map.distance > tolerance)
            if far.size:
                raise ValueError("watch point(s) off the structure's interface: " + "; ".join(
                    f"{self.names[i]!r} at {P[i].tolist()} is {self.map.distance[i]:.3g} m from it "
                    f"(nearest interface point {self.map.projected[i].round(6).tolist()})" for i in far)
                    + f"; allowed: {tolerance:.3g} m")
        self.dim = dim
        self.peak = np.zeros(len(P))

    def columns(self) -> list[str]:
        """CSV columns after ``t``: ``<name>_ux, <name>_uy(, <name>_uz)`` per point."""
        return [f"{n}_u{c}" for n in self.names for c in "xyz"[:self.dim]]

    def values(self, u) -> np.ndarray:
        """The points' displacements from the nodal ones (m, dim), flattened like columns();
        the running peak of |u| per point is kept in ``peak``."""
        if self.map is None:
            return np.zeros(0)
        w = self.map.consistent(u)
        self.peak = np.maximum(self.peak, np.sqrt((w * w).sum(axis=1)))
        return w.ravel()

    def summary(self) -> dict:
        return {n: {"point": self.points[i].tolist(),
                    "distance_to_interface": float(self.map.distance[i]),
                    "peak_displacement": float(self.peak[i])} for i, n in enumerate(self.names)}
