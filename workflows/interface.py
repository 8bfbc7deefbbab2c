"""The wetted interface of a coupled scene: the fluid's boundary-particle body on the structure's
face (:func:`boundary_body`), the structure's free end (:func:`tip_index`, :class:`FreeEnd`,
its CSV columns) and the watch points on the interface (:func:`watch_points`)."""
from __future__ import annotations

import numpy as np

from workflows.scene import InputError


def boundary_body(builder, name: str, face_x: float, y0: float, length: float, columns: int,
                  side: int, kind=None) -> tuple[int, float]:
    """A MOVING boundary-particle body behind a vertical wetted face at x = ``face_x`` spanning
    y0..y0+length exactly: ``columns`` columns, dx apart, on the side away from the fluid
    (``side`` = +1: the fluid is at x > face_x; -1: at x < face_x), and n = round(length/dx)
    rows, spaced dy = length/n (within dx/(2n) of dx), so the particles cover the structure's
    wetted face end to end and none projects beyond its ends. The outer column carries the
    area dy and the unit normal into the fluid. Returns (rows, dy)."""
    from fluid.geometry import MOVING
    dx = builder.dx
    n = max(1, int(round(length / dx)))
    dy = length / n
    ys = y0 + (np.arange(n) + 0.5) * dy
    xs = face_x - side * (np.arange(columns) + 0.5) * dx
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    x = np.c_[X.ravel(), Y.ravel()]
    area = np.where(np.abs(x[:, 0] - xs[0]) < 0.25 * dx, dy, 0.0)
    normal = np.zeros_like(x)
    normal[area > 0, 0] = float(side)
    builder.add(x, MOVING if kind is None else kind, name, area, normal)
    return n, dy


def watch_points(ccfg, itf, dx: float, out, resume: bool = False):
    """``coupling.watch_points`` on the interface ``itf`` ({"nodes", "facets"}): the
    :class:`coupling.WatchPoints` and their ``watchpoints.csv`` series (``t``, then
    ``<name>_ux, <name>_uy``), or (None, None). A point farther than 2 dx from the interface is
    a bad input (InputError naming it)."""
    if itf is None or not ccfg.watch_points:
        return None, None
    from coupling.mapping import WatchPoints
    try:
        watch = WatchPoints(ccfg.watch_points, itf["nodes"], itf["facets"], 2.0 * dx)
    except ValueError as e:
        raise InputError(f"coupling.watch_points: {e}") from e
    ts = out.timeseries("watchpoints.csv", ["t"] + watch.columns(),
                        "displacement of the watch points (coupling.watch_points, on the "
                        "structure's interface) [m]; t [s]", resume=resume)
    return watch, ts


def tip_index(nodes: np.ndarray, which: str) -> int:
    """The interface node at the structure's free end: lowest (``min_y``) or highest (``max_y``)
    node of the wet face (ties: the one nearest the mean x of the interface)."""
    y = nodes[:, 1]
    target = y.min() if which == "min_y" else y.max()
    cand = np.flatnonzero(np.abs(y - target) <= 1e-9 * max(1.0, abs(target)))
    xm = nodes[:, 0].mean()
    return int(cand[np.argmin(np.abs(nodes[cand, 0] - xm))])


class FreeEnd:
    """The free end of a plate-like structure seen from its wetted face: the interface node at
    the end (``tip_index``) and the point of the plate's mid-surface behind it, half the
    ``thickness`` in along the face's inward normal, which turns with the end facet's tangent
    (plane sections stay plane): ``displacements(u)`` -> (ux, uy, ux_mid, uy_mid)."""

    def __init__(self, nodes: np.ndarray, facets: np.ndarray, which: str, thickness: float):
        self.nodes = np.asarray(nodes, float)
        self.i = tip_index(self.nodes, which)
        ends = np.asarray(facets)[:, :2]
        rows = np.flatnonzero((ends == self.i).any(axis=1))
        f = np.asarray(facets)[rows[0]] if rows.size else None
        self.f = None if f is None else (int(f[0]), int(f[1]))
        self.half = 0.5 * float(thickness)
        self.mid0 = self._mid(np.zeros_like(self.nodes))

    def _mid(self, u):
        x = self.nodes + u
        if self.f is None or self.nodes.shape[1] != 2:
            return x[self.i]
        t = x[self.f[1]] - x[self.f[0]]
        n = np.array([t[1], -t[0]]) / max(float(np.hypot(*t)), 1e-300)   # outward (solver's rule)
        return x[self.i] - self.half * n

    def displacements(self, u) -> list[float]:
        m = self._mid(u) - self.mid0
        return [float(u[self.i, 0]), float(u[self.i, 1]), float(m[0]), float(m[1])]


TIP_COLUMNS = ["t", "ux", "uy", "ux_mid", "uy_mid"]
TIP_COMMENT = ("displacement of the structure's free end [m]: ux, uy of the interface node at the "
               "end of the wetted face; ux_mid, uy_mid of the plate's mid-surface at the end "
               "(half the thickness in from that node, turning with the end facet); t [s]")
