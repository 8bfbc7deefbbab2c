"""The elastic gate of Antoci, Gallati & Sibilla (2007): a rubber plate 0.079 m long and
0.005 m thick, clamped at its top edge, its lower end free, holding back a water column.

Coordinates: the gate occupies x in [x0, x0 + thickness], y in [y0, y0 + length]; the top edge
y = y0 + length is ``clamped``; the ``interface`` is the wetted face, the face toward the water
column (``wet_side="left"``: x = x0; ``"right"``: x = x0 + thickness), plus the bottom free end
if ``wet_bottom``. Defaults put the gate at the right-hand end of Antoci's 0.1 m water column.
"""
from __future__ import annotations

from pathlib import Path

from meshes.beam import rectangle


def build(path, size: float = 0.00125, length: float = 0.079, thickness: float = 0.005,
          x0: float = 0.1, y0: float = 0.0, wet_side: str = "left", wet_bottom: bool = False,
          structured: bool = True) -> Path:
    if wet_side not in ("left", "right"):
        raise ValueError(f"wet_side {wet_side!r}: expected 'left' or 'right'")
    interface = (wet_side, "bottom") if wet_bottom else (wet_side,)
    return rectangle(path, x0=x0, y0=y0, lx=thickness, ly=length, size=size,
                     clamped=("top",), interface=interface, structured=structured, name="gate")
