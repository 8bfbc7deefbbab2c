"""The coupled scenes' configuration: what a scene hands to the coupled
machinery (:class:`SceneSetup`, :class:`Workflow`), the command line and the resolved sections
(preset TOML <- ``--config FILE`` <- CLI flags <- ``--set section.key=value``), and the couplings
refused before a run (:func:`check_coupling`)."""
from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from workflows.cli import add_common_args
from workflows.config import ConfigError, apply_overrides, load_sections, merge, read_toml
from workflows.output import OutputConfig


CLI_COUPLING = ("none", "one-way", "explicit", "implicit")
EXIT_OK, EXIT_FAILED, EXIT_INPUT = 0, 1, 2


class InputError(Exception):
    """Bad input found before the run (exit code 2)."""



@dataclass
class SceneSetup:
    """What a workflow's ``setup`` hands to the coupled machinery."""
    particles: dict                    # fluid.geometry.SceneBuilder.build()
    boundary: str                      # the MOVING boundary that is the structure's wet face
    gauges: dict                       # name -> (x, y) pressure gauges
    build_mesh: Callable[[Path], Path]  # writes the default structure mesh to a path
    mesh_name: str                     # file name of the default mesh in the output folder
    tip: str                           # "min_y" | "max_y": the free end on the interface
    tip_file: str                      # e.g. "gate_tip.csv"
    wetted_length: float               # for the added-mass ratio rho_f L / (rho_s t)
    thickness: float
    speed_scale: float                 # flow speed scale sqrt(2 g H) [m/s]
    extra_png: Callable | None = None
    info: dict = field(default_factory=dict)   # geometry numbers for the summary


@dataclass
class Workflow:
    name: str                          # "sabo_dam"
    module: str                        # "workflows.sabo_dam"
    doc: str
    scene_cls: type
    setup: Callable[[dict], SceneSetup]
    default_coupling: str              # CLI value
    speed_scale: Callable[[Any, Any], float]   # (scene, fluid cfg) -> m/s, for expected_speed
    replay: bool = False               # offers --replay
    prog: str = ""
    # the scene's own results: finish(summary, series, sections, out) -> extra summary keys
    # (series: {"tip": array of the tip CSV's rows}); it may draw its own plots into out
    finish: Callable[..., dict] | None = None

    @property
    def preset(self) -> Path:
        return Path(__file__).with_name("scenes") / f"{self.name}.toml"


def build_parser(wf: Workflow) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=wf.prog or f"python -m {wf.module}", description=wf.doc,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common_args(p, default_output=f"results/{wf.name}")
    p.add_argument("--coupling", choices=CLI_COUPLING, default=None,
                   help=f"coupling scheme (default {wf.default_coupling})")
    p.add_argument("--mesh", default=None, metavar="FILE",
                   help="structure mesh (gmsh .msh with 'clamped' and 'interface' groups)")
    p.add_argument("--transport", choices=("inprocess", "mpi"), default=None,
                   help="run fluid and structure in one process or as MPI processes")
    p.add_argument("--solid-ranks", dest="solid_ranks", type=int, default=None,
                   help="MPI ranks of the structure process (--transport mpi)")
    if wf.replay:
        p.add_argument("--replay", default=None, metavar="LOADS.h5",
                       help="re-run only the structure from recorded loads (a one-way run's loads.h5)")
    p.add_argument("--role", choices=("fluid", "solid"), default=None, help=argparse.SUPPRESS)
    p.add_argument("--mesh-file", dest="mesh_file", default=None, help=argparse.SUPPRESS)
    p.add_argument("--restart-from", dest="restart_from", default=None, help=argparse.SUPPRESS)
    return p


def resolve(wf: Workflow, args) -> dict:
    """preset <- --config <- CLI flags <- --set; returns {section: dataclass}."""
    from coupling.config import CouplingConfig, normalise_keys, scheme_from_cli
    from fluid.config import FluidConfig, apply_method
    from structure.config import StructureConfig
    def norm(d):
        if isinstance(d.get("coupling"), dict):
            d["coupling"] = normalise_keys(d["coupling"])
        return d
    data = norm(read_toml(wf.preset))
    if args.config:
        data = merge(data, norm(read_toml(args.config)))
    for sec in ("scene", "fluid", "structure", "coupling", "output"):
        data.setdefault(sec, {})
        if not isinstance(data[sec], dict):
            raise ConfigError(f"[{sec}] must be a table")
    if args.coupling is None and "scheme" not in data["coupling"]:
        data["coupling"]["scheme"] = scheme_from_cli(wf.default_coupling)
    for val, sec, key in ((args.dx, "fluid", "dx"), (args.dt, "fluid", "dt"),
                          (args.t_end, "scene", "t_end"), (args.max_steps, "scene", "max_steps"),
                          (getattr(args, "checkpoint_every", None), "output", "checkpoint_every"),
                          (args.mesh, "scene", "mesh"), (args.transport, "coupling", "transport"),
                          (args.solid_ranks, "coupling", "solid_ranks")):
        if val is not None:
            data[sec][key] = val
    if args.dt is not None:      # --dt X is a fixed step X (--set fluid.dt_mode=... can override)
        data["fluid"]["dt_mode"] = "fixed"
    if getattr(args, "fluid_method", None) is not None:
        data["fluid"]["method"] = args.fluid_method
    if args.coupling is not None:
        data["coupling"]["scheme"] = scheme_from_cli(args.coupling)
    # the --set values as a source of their own, normalised like the others before the merge
    # (--set coupling.max-iterations=N overrides the scene's max_iterations)
    data = merge(data, norm(apply_overrides({}, args.overrides)))
    data["coupling"] = normalise_keys(data.get("coupling"))
    data["fluid"] = apply_method(data.get("fluid"))
    schema = {"scene": wf.scene_cls, "fluid": FluidConfig, "structure": StructureConfig,
              "coupling": CouplingConfig, "output": OutputConfig}
    s = load_sections(schema, data)
    if s["fluid"].dim != 2:
        raise ConfigError(f"fluid.dim = {s['fluid'].dim}: the {wf.name} scene is 2-D")
    if not s["fluid"].expected_speed > 0:   # divergence detection on the scene's speed scale
        s["fluid"] = dataclasses.replace(s["fluid"], expected_speed=wf.speed_scale(s["scene"], s["fluid"]))
    return s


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
