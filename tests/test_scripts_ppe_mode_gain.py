"""scripts/ppe_mode_gain.py: the projection's error gain on a state where it is known small."""
import sys
from pathlib import Path

import numpy as np
import scipy.sparse.linalg as sla

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
import ppe_mode_gain  # noqa: E402

from fluid.config import FluidConfig  # noqa: E402
from fluid.geometry import SceneBuilder  # noqa: E402
from fluid.solver import SPHSolver  # noqa: E402


def _still_tank():
    cfg = FluidConfig(dx=0.02, dt=2e-3)
    sb = SceneBuilder(cfg.dx, cfg.dim)
    sb.fluid_block((0.0, 0.0), (0.8, 0.4))
    sb.tank(0.8, 0.6, cfg.wall_layers)
    s = SPHSolver(cfg, sb.build())
    for _ in range(20):
        s.step()
    return s


def _farthest_from_one(AinvB, n):
    op = sla.LinearOperator((n, n), matvec=AinvB, dtype=float)
    nu, _ = sla.eigs(op, k=1, which="LM", tol=1e-8)
    return 1.0 + float(nu[0].real)


def test_still_water_projection_is_nearly_exact():
    """In still water the correction removes the divergence the PPE was given: T ~ 0 (a B of
    the wrong sign or scale would put T's extreme eigenvalue near 2 or far from 0)."""
    s = _still_tank()
    for uniform in (True, False):
        A, idx, order, AinvB, dt = ppe_mode_gain.operators(s, uniform_part=uniform)
        assert A.shape[0] == idx.size == order.size
        assert np.array_equal(np.sort(order), np.arange(A.shape[0]))
        lam = _farthest_from_one(AinvB, A.shape[0])
        assert abs(lam) < 0.2, (uniform, lam)
