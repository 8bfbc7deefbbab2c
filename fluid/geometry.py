"""Building particle scenes: fluid blocks on a lattice, wall layers, boundary bodies.

Particles sit at lattice-cell centres, spacing dx. A wall is ``layers`` rows of particles
behind its face (enough to cover the kernel support 2h). The *first* layer behind a wetted face
carries the face's area (dx per unit width in 2-D) and the face's unit normal pointing into the
fluid: the pressure force on that particle is ``-p * area * normal`` (the fluid pushes the wall
along the outward normal of the fluid). Deeper layers and corners carry zero area.

Kinds: FLUID, WALL (fixed), MOVING (positions and velocities set from outside each step, e.g.
the wetted surface of an elastic structure). Every wall particle belongs to a named boundary.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FLUID, WALL, MOVING = 0, 1, 2


@dataclass
class SceneBuilder:
    dx: float
    dim: int = 2
    _x: list = field(default_factory=list)
    _kind: list = field(default_factory=list)
    _tag: list = field(default_factory=list)
    _area: list = field(default_factory=list)
    _normal: list = field(default_factory=list)
    boundaries: list = field(default_factory=list)

    def _tag_of(self, name: str) -> int:
        if name not in self.boundaries:
            self.boundaries.append(name)
        return self.boundaries.index(name)

    def add(self, x, kind, boundary=None, area=None, normal=None):
        x = np.asarray(x, float).reshape(-1, self.dim)
        n = x.shape[0]
        self._x.append(x)
        self._kind.append(np.full(n, kind, np.int8))
        self._tag.append(np.full(n, -1 if boundary is None else self._tag_of(boundary), np.int32))
        self._area.append(np.zeros(n) if area is None else np.broadcast_to(area, (n,)).astype(float))
        nrm = np.zeros((n, self.dim)) if normal is None else np.broadcast_to(normal, (n, self.dim))
        self._normal.append(np.array(nrm, float))
        return n

    # -- fluid ----------------------------------------------------------------------------
    def fluid_block(self, lo, hi):
        """Fluid particles filling the box lo..hi on the lattice (cell centres)."""
        return self.add(lattice(lo, hi, self.dx), FLUID)

    # -- walls ----------------------------------------------------------------------------
    def box(self, lo, hi, boundary, kind=WALL, faces=None):
        """Solid particles filling lo..hi; ``faces`` maps face names ('x-', 'x+', 'y-', 'y+')
        to wetted status: the outermost particle row on a wetted face gets area and normal."""
        x = lattice(lo, hi, self.dx)
        area = np.zeros(len(x))
        normal = np.zeros((len(x), self.dim))
        lo = np.asarray(lo, float)
        hi = np.asarray(hi, float)
        for face in faces or ():
            d = "xyz".index(face[0])
            sign = 1.0 if face[1] == "+" else -1.0
            edge = hi[d] if sign > 0 else lo[d]
            first = np.abs(x[:, d] - (edge - sign * 0.5 * self.dx)) < 0.25 * self.dx
            area[first] = self.dx ** (self.dim - 1)
            normal[first, d] = sign
        return self.add(x, kind, boundary, area, normal)

    def tank(self, length, height, layers, boundaries=("left_wall", "bed", "right_wall"),
             x0=0.0, open_left=False):
        """An open-top 2-D tank x0..x0+length, 0..height: left wall, bed, right wall, each
        ``layers`` thick; the corners below the bed belong to the side walls (not wetted).
        ``open_left``: no left wall (a flume outlet: water runs off the bed's end at x0)."""
        t = layers * self.dx
        left, bed, right = boundaries
        if not open_left:
            self.box((x0 - t, 0.0), (x0, height), left, faces=["x+"])
            self.box((x0 - t, -t), (x0, 0.0), left)
        self.box((x0, -t), (x0 + length, 0.0), bed, faces=["y+"])
        self.box((x0 + length, 0.0), (x0 + length + t, height), right, faces=["x-"])
        self.box((x0 + length, -t), (x0 + length + t, 0.0), right)

    def build(self):
        x = np.ascontiguousarray(np.concatenate(self._x)) if self._x else np.zeros((0, self.dim))
        return dict(
            x=x,
            kind=np.concatenate(self._kind),
            tag=np.concatenate(self._tag),
            area=np.concatenate(self._area),
            normal=np.ascontiguousarray(np.concatenate(self._normal)),
            boundaries=list(self.boundaries),
        )


def lattice(lo, hi, dx):
    """Cell centres of a dx-lattice filling the box lo..hi (rounded to whole cells)."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    counts = np.maximum(np.rint((hi - lo) / dx).astype(int), 0)
    axes = [lo[d] + (np.arange(counts[d]) + 0.5) * dx for d in range(lo.size)]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)
