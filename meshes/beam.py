"""A 2-D rectangle with tagged sides: the cantilever beam, and the helper behind the gate and
the sabo-dam plate.

The cantilever (``build``) occupies x in [0, length], y in [-thickness/2, thickness/2]:
clamped at x = 0, ``interface`` on the free end x = length (where the tip load acts), or on the
top face (``load_face="top"``, for a distributed load).

With ``structured=True`` (default) the rectangle is meshed with a transfinite grid of
ceil(lx/size) x max(2, ceil(ly/size)) cells, each split into two triangles: regular elements
through the thickness are what bending accuracy needs.
"""
from __future__ import annotations

import contextlib
import math
from pathlib import Path

from meshes.names import CLAMPED, DOMAIN, INTERFACE

SIDES = ("bottom", "right", "top", "left")


@contextlib.contextmanager
def gmsh_model(name: str):
    """A fresh gmsh model in a session of its own (gmsh 4.8 cannot tell whether it is already
    initialised, so the builders own the session: initialise quietly, finalise at the end)."""
    import gmsh
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add(name)
    try:
        yield gmsh
    finally:
        gmsh.finalize()


def add_group(gmsh, dim: int, tags, name: str) -> int:
    """A named physical group (gmsh 4.8 has no ``name=`` argument: tag, then name it)."""
    tag = gmsh.model.addPhysicalGroup(dim, list(tags))
    gmsh.model.setPhysicalName(dim, tag, name)
    return tag


def rectangle(path, *, x0: float, y0: float, lx: float, ly: float, size: float,
              clamped: tuple[str, ...], interface: tuple[str, ...], structured: bool = True,
              name: str = "rectangle") -> Path:
    """Mesh [x0, x0+lx] x [y0, y0+ly] with triangles; tag the named sides; write ``path``."""
    for s in (*clamped, *interface):
        if s not in SIDES:
            raise ValueError(f"side {s!r}: expected one of {SIDES}")
    if set(clamped) & set(interface):
        raise ValueError(f"a side cannot be both clamped and interface: {set(clamped) & set(interface)}")
    if min(lx, ly, size) <= 0:
        raise ValueError("lengths and the element size must be positive")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with gmsh_model(name) as gmsh:
        geo = gmsh.model.geo
        p = [geo.addPoint(x0, y0, 0, size), geo.addPoint(x0 + lx, y0, 0, size),
             geo.addPoint(x0 + lx, y0 + ly, 0, size), geo.addPoint(x0, y0 + ly, 0, size)]
        # lines in the order of SIDES: bottom, right, top, left (counter-clockwise)
        lines = [geo.addLine(p[i], p[(i + 1) % 4]) for i in range(4)]
        loop = geo.addCurveLoop(lines)
        surf = geo.addPlaneSurface([loop])
        if structured:
            nx = max(1, math.ceil(lx / size - 1e-9))
            ny = max(2, math.ceil(ly / size - 1e-9))
            for i, n in zip(range(4), (nx, ny, nx, ny)):
                geo.mesh.setTransfiniteCurve(lines[i], n + 1)
            geo.mesh.setTransfiniteSurface(surf, "Left", p)
        geo.synchronize()
        side = dict(zip(SIDES, lines))
        add_group(gmsh, 2, [surf], DOMAIN)
        add_group(gmsh, 1, [side[s] for s in clamped], CLAMPED)
        add_group(gmsh, 1, [side[s] for s in interface], INTERFACE)
        gmsh.model.mesh.generate(2)
        gmsh.write(str(path))
    return path


def build(path, size: float = 0.0125, length: float = 1.0, thickness: float = 0.05,
          load_face: str = "tip", structured: bool = True) -> Path:
    """Cantilever x in [0, length], y in [-t/2, t/2]; clamped at x = 0; interface at the tip."""
    faces = {"tip": ("right",), "top": ("top",)}
    if load_face not in faces:
        raise ValueError(f"load_face {load_face!r}: expected 'tip' or 'top'")
    return rectangle(path, x0=0.0, y0=-thickness / 2, lx=length, ly=thickness, size=size,
                     clamped=("left",), interface=faces[load_face], structured=structured,
                     name="beam")
