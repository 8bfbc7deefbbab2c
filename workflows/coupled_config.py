"""The coupled scenes' checks before a run: the added-mass ratio and the couplings it rules
out (:func:`check_coupling`). The scene API they share with every scene (:class:`Workflow`,
:class:`SceneSetup`, :class:`InputError`, the exit codes) is :mod:`workflows.scene`; their
command line and sections, :func:`workflows.cli.build_parser` and :func:`workflows.cli.resolve`.
"""
from __future__ import annotations

import math

from workflows.output import OutputConfig  # noqa: F401 (the [output] section)
from workflows.scene import (CLI_COUPLING, EXIT_FAILED, EXIT_INPUT, EXIT_OK,  # noqa: F401
                             InputError, SceneSetup, Workflow)


def added_mass_ratio(sections: dict, setup: SceneSetup) -> float:
    """rho_f L / (rho_s t): the fluid's added mass over the structure's mass, per unit area of
    the wetted face (wetted length L, thickness t)."""
    rs = sections["structure"].rho
    return (sections["fluid"].rho0 * setup.wetted_length / (rs * setup.thickness)
            if rs > 0 and setup.thickness > 0 else math.inf)


def check_coupling(sections: dict, setup: SceneSetup) -> None:
    """Refuse, before the run (InputError), couplings the scene's added-mass ratio rules out:
    serial-explicit above ``coupling.explicit_max_added_mass`` (explicit staggering is unstable
    there, whatever the time step: Causin, Gerbeau & Nobile 2005); and serial-implicit with a
    fixed relaxation omega (``constant``, or ``none``: omega = 1) at or above 2/(1 + ratio),
    beyond which a fixed-point iteration on an added-mass interface does not converge (the
    interface map's eigenvalue is about -ratio)."""
    c = sections["coupling"]
    ratio = added_mass_ratio(sections, setup)
    if c.scheme == "serial-explicit" and ratio > c.explicit_max_added_mass:
        raise InputError(
            f"coupling.scheme = \"serial-explicit\": the added-mass ratio rho_f L/(rho_s t) = "
            f"{ratio:.3g} is above coupling.explicit_max_added_mass = {c.explicit_max_added_mass:g}, "
            f"where explicit staggering is unstable: use --coupling implicit (or raise "
            f"coupling.explicit_max_added_mass to run it anyway)")
    if c.scheme == "serial-implicit" and c.acceleration in ("constant", "none"):
        omega = 1.0 if c.acceleration == "none" else c.initial_relaxation
        limit = 2.0 / (1.0 + ratio)
        if omega >= limit:
            raise InputError(
                f"coupling.acceleration = \"{c.acceleration}\": a fixed relaxation omega = "
                f"{omega:g} does not converge on this interface (added-mass ratio rho_f L/(rho_s t)"
                f" = {ratio:.3g}: omega must stay below 2/(1 + ratio) = {limit:.3g}): set "
                f"coupling.initial_relaxation below {limit:.2g} with \"constant\", or use "
                f"\"aitken\", \"iqn-ils\" or \"iqn-imvj\"")
