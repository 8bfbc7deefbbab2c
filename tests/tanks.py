"""Small fluid scenes the tests share (not a test module)."""
from __future__ import annotations

from fluid.geometry import SceneBuilder
from fluid.solver import SPHSolver


def still_tank(cfg, block, tank, steps=0) -> SPHSolver:
    """Water ``block`` = (width, depth) [m] at rest against the left wall of a tank ``tank`` =
    (length, height) [m], with ``cfg`` (fluid.config.FluidConfig), stepped ``steps`` times."""
    sb = SceneBuilder(cfg.dx, cfg.dim)
    sb.fluid_block((0.0, 0.0), block)
    sb.tank(*tank, cfg.wall_layers)
    s = SPHSolver(cfg, sb.build())
    for _ in range(steps):
        s.step()
    return s
