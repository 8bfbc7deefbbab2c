"""fluid.solver: a divergence after a step-by-step alternation of the fluid's mean pressure is
named as the period-2 mode of docs/decisions/0039, with the setting that damped it."""
import numpy as np
import pytest

from fluid.config import FluidConfig
from fluid.geometry import SceneBuilder
from fluid.kinds import FLUID
from fluid.solver import FluidDivergence, SPHSolver, period_two_growth


def test_period_two_growth_finds_a_growing_alternation_only():
    grow = [7e3 + 1e3 * (-1.3) ** k for k in range(8)]
    assert period_two_growth(grow) == pytest.approx(1.3 ** 2)
    assert period_two_growth([7e3 + 1e3 * (-0.8) ** k for k in range(8)]) is None   # decaying
    assert period_two_growth(np.linspace(0, 7e3, 8)) is None                           # smooth
    assert period_two_growth([1.0, 2.0, 1.0]) is None                                 # too short
    # the sabo scene at dx = 5 mm (decision 0039): the last two steps blew up
    sabo = [332614, -389729, 453391, -514011, 583329, -586454, 1517305, 67422410]
    assert period_two_growth(sabo) == pytest.approx((1517305 + 586454) / (583329 + 514011))


def _block(h_factor=1.3):
    sb = SceneBuilder(0.02)
    sb.fluid_block((0, 0), (0.2, 0.2))
    return SPHSolver(FluidConfig(dx=0.02, expected_speed=1.0, h_factor=h_factor), sb.build(),
                     domain=((-1, -1), (1, 1)))


@pytest.mark.parametrize("h_factor, wider", [(1.3, "1.5"), (1.4, "1.6")])
def test_divergence_message_names_the_period_two_mode(h_factor, wider):
    s = _block(h_factor)
    s.step()
    s._mean_p = {k: 7e3 + 1e3 * (-1.2) ** k for k in range(8)}
    s.v[np.argmax(s.kind == FLUID)] = (100.0, 0.0)      # far past 20x the expected 1 m/s
    with pytest.raises(FluidDivergence,
                       match=rf"alternated step by step.*fluid.ppe_uniform_term=true.*"
                             rf"fluid.h_factor={wider}\)$"):
        s._check_health()


def test_a_plain_divergence_has_no_period_two_hint():
    s = _block()
    s.step()
    s.v[np.argmax(s.kind == FLUID)] = (100.0, 0.0)
    with pytest.raises(FluidDivergence) as e:
        s._check_health()
    assert "alternated" not in str(e.value)
