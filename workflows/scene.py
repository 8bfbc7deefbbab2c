"""The scene API: what every scene hands to the one runner (:mod:`workflows.runner`).

A scene module (``workflows.hydrostatic``, ``dam_break``, ``elastic_gate``, ``sabo_dam``)
defines a frozen ``[scene]`` dataclass, a ``setup(sections)`` that builds the scene from the
resolved sections, an optional ``finish`` that adds the scene's own results to the summary, and
one :class:`Workflow` naming them. ``setup`` returns a :class:`FluidSetup` (a fluid-only scene:
particles, gauges, force meters, a surge front) or a :class:`SceneSetup` (a coupled scene: the
same, and where its structure is). Its ``main(argv)`` is ``runner.main(WORKFLOW, argv)``.
``workflows.cantilever``, a structure without water, gives its own flags, sections and run.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

from workflows.config import ConfigError

#: the exit codes of every scene: completed; stopped (outputs kept); bad input, before any step
EXIT_OK, EXIT_FAILED, EXIT_INPUT = 0, 1, 2
#: the ``--coupling`` values (coupling.config.scheme_from_cli maps them onto coupling.scheme)
CLI_COUPLING = ("none", "one-way", "explicit", "implicit")


class InputError(Exception):
    """Bad input found before the run (exit code 2)."""


@dataclass(frozen=True)
class RunConfig:
    """A fluid-only scene's ``[run]`` section: how far the run goes (a coupled scene says it in
    ``[scene]``). Its other keys of earlier versions are ``[output]``'s
    (:class:`workflows.output.OutputConfig`)."""
    t_end: float = 1.0                # s of flow
    max_steps: Optional[int] = None   # steps of this invocation (none: no limit)

    def __post_init__(self):
        if not self.t_end > 0:
            raise ConfigError(f"run.t_end = {self.t_end}: must be > 0")
        if self.max_steps is not None and self.max_steps < 0:
            raise ConfigError(f"run.max_steps = {self.max_steps}: must be >= 0")


@dataclass
class FluidSetup:
    """What a fluid-only scene's ``setup`` hands to the runner."""
    particles: dict                    # fluid.geometry.SceneBuilder.build()
    gauges: dict                       # name -> (x, y): pressure gauges (probes.csv)
    levels: dict                       # name -> x: water-level gauges (probes.csv)
    meters: list                       # boundary names whose force force.csv records
    front: dict | None                 # the surge front to track (front.csv), or None
    fluid: Any                         # the fluid.config.FluidConfig the scene runs with


@dataclass
class SceneSetup:
    """What a coupled scene's ``setup`` hands to the runner."""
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
    """One scene, as the runner sees it.

    ``structure`` (and ``fluid``, water): whether the scene has one (a coupled scene, ``setup`` returning a
    :class:`SceneSetup`, its sections ``[scene] [fluid] [structure] [coupling] [output]`` and
    its preset ``workflows/scenes/<name>.toml``); without, a fluid-only scene (``setup``
    returning a :class:`FluidSetup`, its sections ``[scene] [fluid] [run] [output]``, its
    defaults ``defaults`` and its named ``presets``). ``finish``: the scene's own results,
    ``finish(summary, outputs, sections)`` for a fluid-only scene (``outputs``: its
    fluid.output.FluidOutputs) and ``finish(summary, series, sections, out)`` for a coupled one
    (``series``: {"tip": the tip CSV's rows}; it may draw its own plots into ``out``). A scene
    without water (``fluid = False``) gives its own flags, sections and run (``add_args``,
    ``sections``, ``run``) on the same command line, config plumbing and error path.
    """
    name: str                          # "sabo_dam"
    module: str                        # "workflows.sabo_dam"
    doc: str
    scene_cls: type
    setup: Callable[[dict], Any] | None
    structure: bool = True
    fluid: bool = True                 # whether the scene has water (the cantilever has not)
    default_coupling: str = "none"     # the --coupling value when none is given
    speed_scale: Callable[[Any, Any], float] | None = None   # (scene, fluid cfg) -> m/s
    replay: bool = False               # offers --replay
    prog: str = ""
    finish: Callable[..., dict] | None = None
    defaults: dict = field(default_factory=dict)    # fluid-only: the sections' defaults
    presets: dict = field(default_factory=dict)     # fluid-only: --preset NAME -> sections
    # a scene with neither kind's run (the cantilever: the structure alone) gives its own:
    add_args: Callable | None = None   # add_args(parser): its own flags
    sections: Callable | None = None   # sections(args) -> {section: dataclass}
    run: Callable | None = None        # run(wf, sections, setup, args, restart) -> exit code

    @property
    def coupled(self) -> bool:
        """Water and a structure: the coupled scenes."""
        return self.structure and self.fluid

    @property
    def preset(self) -> Path:
        """A coupled scene's preset TOML."""
        return Path(__file__).with_name("scenes") / f"{self.name}.toml"
