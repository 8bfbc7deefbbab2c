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
from tanks import still_tank  # noqa: E402


def _still_tank():
    return still_tank(FluidConfig(dx=0.02, dt=2e-3), (0.8, 0.4), (0.8, 0.6), steps=20)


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


def _jittered_column(uniform_term: bool):
    """A water column 0.1 m wide and 1 m deep at dx = 1 cm, its particles moved at random by up
    to 0.1 dx: a disordered state like a flow's, the kernel sums no longer a lattice's."""
    from fluid.kinds import FLUID
    cfg = FluidConfig(dx=0.01, dt=5e-4, ppe_uniform_term=uniform_term)
    sb = SceneBuilder(cfg.dx, cfg.dim)
    sb.fluid_block((0.0, 0.0), (0.1, 1.0))
    sb.tank(0.1, 1.1, cfg.wall_layers)
    s = SPHSolver(cfg, sb.build())
    fl = s.kind == FLUID
    s.x[fl] += 0.1 * cfg.dx * np.random.default_rng(1).uniform(-1.0, 1.0, size=(fl.sum(), 2))
    return s


def test_the_uniform_term_makes_a_disordered_projection_exact():
    """Without fluid.ppe_uniform_term the symmetric gradient's uniform part makes the correction
    overshoot a mode of the disordered column (an eigenvalue of T far below -1: it would
    alternate and grow); with it the projection is nearly exact and the PPE stays symmetric."""
    lam = {}
    for uniform in (False, True):
        s = _jittered_column(uniform)
        A, idx, order, AinvB, dt = ppe_mode_gain.operators(s)
        assert abs(A - A.T).max() <= 1e-12 * abs(A).max()
        lam[uniform] = _farthest_from_one(AinvB, A.shape[0])
    assert lam[False] < -1.5, lam
    assert abs(lam[True]) < 0.2, lam


def test_the_uniform_term_needs_the_difference_divergence():
    import pytest
    from common.config import ConfigError
    with pytest.raises(ConfigError, match="ppe_uniform_term.*difference"):
        FluidConfig(ppe_uniform_term=True, divergence="printed")
