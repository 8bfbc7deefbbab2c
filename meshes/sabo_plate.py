"""The sabo-dam check plate: a 2-D plate standing on the bed, clamped at its foot, loaded on its
upstream face by the surge.

Coordinates: the plate occupies x in [x0, x0 + thickness], y in [0, height]; the bottom edge
y = 0 is ``clamped``; the ``interface`` is the upstream face: x = x0 when the flow comes from
the left (``upstream="left"``, default), x = x0 + thickness when it comes from the right; the
crest y = height is added with ``wet_top=True`` (overtopping).
"""
from __future__ import annotations

from pathlib import Path

from meshes.beam import rectangle


def build(path, size: float = 0.0025, thickness: float = 0.015, height: float = 0.15,
          x0: float = 0.0, upstream: str = "left", wet_top: bool = False,
          structured: bool = True) -> Path:
    if upstream not in ("left", "right"):
        raise ValueError(f"upstream {upstream!r}: expected 'left' or 'right'")
    interface = (upstream, "top") if wet_top else (upstream,)
    return rectangle(path, x0=x0, y0=0.0, lx=thickness, ly=height, size=size,
                     clamped=("bottom",), interface=interface, structured=structured,
                     name="sabo_plate")
