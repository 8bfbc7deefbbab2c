"""Bad input is refused with the key in the message, before anything runs."""
import pytest

from structure.config import StructureConfig, check_dt, time_parameters
from workflows.config import ConfigError, from_dict


@pytest.mark.parametrize("key,value", [("E", 0.0), ("E", -1.0), ("nu", 0.5), ("nu", -1.0),
                                       ("rho", 0.0), ("rho_inf", 1.5), ("rho_inf", -0.1),
                                       ("degree", 3), ("rayleigh_beta", -1.0),
                                       ("petsc_prefix", "-bad"), ("gravity", [0.0])])
def test_non_physical_rejected(key, value):
    with pytest.raises(ConfigError, match=key):
        from_dict(StructureConfig, {key: value}, "structure")


def test_unknown_key_and_choices():
    with pytest.raises(ConfigError, match="youngs"):
        from_dict(StructureConfig, {"youngs": 1.0}, "structure")
    with pytest.raises(ConfigError, match="scheme"):
        from_dict(StructureConfig, {"scheme": "euler"}, "structure")


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), float("inf")])
def test_bad_dt(dt):
    with pytest.raises(ConfigError, match="dt"):
        check_dt(dt)


def test_generalized_alpha_parameters():
    am, af, gamma, beta = time_parameters("generalized-alpha", 1.0)
    assert (am, af, gamma, beta) == pytest.approx((0.5, 0.5, 0.5, 0.25))
    assert time_parameters("newmark", 0.3) == (0.0, 0.0, 0.5, 0.25)
    cfg = StructureConfig(E=1e9, nu=0.25, plane="stress")
    mu, lmbda = cfg.lame("stress")
    assert lmbda == pytest.approx(2 * mu * 0.25 / (1 - 0.25))    # E nu / (1 - nu^2)
