"""The command-line flags every workflow shares.

``--dx``, ``--t-end``, ``--dt``, ``--max-steps``, ``--output-dir``, ``--config FILE`` and
``--set section.key=value`` (repeatable). :func:`build_parser` adds a scene's own flags and
:func:`resolve` reads its sections from its sources in order.
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from coupling.config import CouplingConfig, normalise_keys, scheme_from_cli
from fluid.config import FluidConfig, apply_method
from structure.config import StructureConfig
from workflows import checkpoint
from workflows.config import ConfigError, apply_overrides, load_sections, merge, read_toml
from workflows.output import OutputConfig
from workflows.scene import CLI_COUPLING, RunConfig


def add_common_args(p: argparse.ArgumentParser, *, default_output: str,
                    fluid: bool = True) -> argparse.ArgumentParser:
    p.add_argument("--dx", type=float, default=None, help="particle spacing / element size [m]")
    p.add_argument("--t-end", type=float, default=None, help="end time [s]")
    p.add_argument("--dt", type=float, default=None, help="time step [s]; implies fluid.dt_mode = \"fixed\"")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many steps")
    p.add_argument("--output-dir", default=default_output, help="output folder (created)")
    p.add_argument("--config", default=None, metavar="FILE", help="scene TOML file")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE", help="override one config key (repeatable)")
    if fluid:
        p.add_argument("--fluid-method", dest="fluid_method", choices=("seed", "default"),
                       default=None, help="the SPH method: 'default' (this project's) or 'seed' "
                       "(the seed paper's as printed: fluid.method in the scene TOML)")
        p.add_argument("--checkpoint-every", dest="checkpoint_every", type=float, default=None,
                       metavar="T", help="write a checkpoint every T s of flow into the output "
                       "folder (the newest two are kept; 0: none)")
        p.add_argument("--restart", default=None, metavar="DIR",
                       help="continue the run in DIR from its newest checkpoint, with the "
                       "config.toml it wrote there (no other flag)")
    return p


def apply_restart(p: argparse.ArgumentParser, args, hidden=("role", "mesh_file", "restart_from")):
    """``--restart DIR``: the run continues in DIR with DIR/config.toml, so ``args.config`` and
    ``args.output_dir`` become those; returns the newest checkpoint there (None without
    ``--restart``). Another flag beside it, or a folder without a checkpoint, is a ConfigError."""
    if not getattr(args, "restart", None):
        return None
    d = Path(args.restart)
    defaults = vars(p.parse_args([]))
    given = sorted(k for k, v in vars(args).items()
                   if k not in ("restart",) + tuple(hidden) and v != defaults.get(k))
    if given:
        raise ConfigError(f"--restart {d}: continues with {d / 'config.toml'}; give no other flag "
                          f"(got {', '.join('--' + g.replace('_', '-') for g in given)}): change "
                          f"that file instead")
    if not (d / "config.toml").is_file():
        raise ConfigError(f"--restart {d}: no config.toml there (not a run's output folder)")
    for stray in d.glob("*.tmp"):            # a write the kill cut short
        stray.unlink(missing_ok=True)
    ck = checkpoint.latest(d)
    if ck is None:
        raise ConfigError(f"--restart {d}: no checkpoint there (write them with --checkpoint-every T)")
    args.config, args.output_dir = str(d / "config.toml"), str(d)
    return ck


# --- the command line and the resolved sections of every scene --------------------------------

def build_parser(wf) -> argparse.ArgumentParser:
    """The flags of the scene ``wf`` (a :class:`workflows.scene.Workflow`): the common ones,
    ``--no-progress``, ``--preset`` where it has presets, the coupling's where it has a
    structure."""
    p = argparse.ArgumentParser(prog=wf.prog or f"python -m {wf.module}", description=wf.doc,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common_args(p, default_output=f"results/{wf.name}", fluid=wf.fluid)
    if wf.add_args is not None:
        wf.add_args(p)
    if wf.presets:
        p.add_argument("--preset", choices=sorted(wf.presets), default=None,
                       help="a named scene preset (TOML under workflows/scenes/)")
    if wf.fluid:
        p.add_argument("--no-progress", action="store_true", help="no progress bar "
                       "(output.progress = false)")
    if not wf.coupled:
        return p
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


def _flag_values(wf, args) -> dict:
    """The flags given, as ``{section: {key: value}}``: how far the run goes in ``[run]`` (a
    fluid-only scene) or ``[scene]`` (a coupled one)."""
    reach = "scene" if wf.coupled else "run"
    flags: dict = {}
    pairs = [(args.dx, "fluid", "dx"), (args.dt, "fluid", "dt"), (args.t_end, reach, "t_end"),
             (args.max_steps, reach, "max_steps"), (args.fluid_method, "fluid", "method"),
             (args.checkpoint_every, "output", "checkpoint_every"),
             (False if args.no_progress else None, "output", "progress")]
    if wf.coupled:
        pairs += [(args.mesh, "scene", "mesh"), (args.transport, "coupling", "transport"),
                  (args.solid_ranks, "coupling", "solid_ranks"),
                  (scheme_from_cli(args.coupling) if args.coupling else None, "coupling", "scheme")]
    for value, sec, key in pairs:
        if value is not None:
            flags.setdefault(sec, {})[key] = value
    if args.dt is not None:      # --dt X is a fixed step X (--set fluid.dt_mode=... can override)
        flags["fluid"]["dt_mode"] = "fixed"
    return flags


def resolve(wf, args) -> dict:
    """The scene's sections, ``{section: dataclass}``, from its sources in order (each one
    overriding the last): the defaults or the preset, ``--config FILE``, the flags, ``--set
    section.key=value``. Every error is a ConfigError, before anything runs. (A scene without
    water reads its own: ``Workflow.sections``.)"""
    if wf.sections is not None:
        return wf.sections(args)

    def norm(d: dict) -> dict:       # one source, in the current spelling
        if not wf.coupled:
            return OutputConfig.move_run_keys(d)
        if isinstance(d.get("coupling"), dict):
            d["coupling"] = normalise_keys(d["coupling"])
        return d
    if wf.coupled:
        sources = [read_toml(wf.preset)]
    else:
        sources = [wf.defaults] + ([wf.presets[args.preset]] if getattr(args, "preset", None) else [])
    if args.config:
        sources.append(read_toml(args.config))
    data: dict = {}
    for src in sources:
        data = merge(data, norm(src))
    if wf.coupled:
        for sec in ("scene", "fluid", "structure", "coupling", "output"):
            data.setdefault(sec, {})
            if not isinstance(data[sec], dict):
                raise ConfigError(f"[{sec}] must be a table")
        data["coupling"].setdefault("scheme", scheme_from_cli(wf.default_coupling))
    data = merge(data, _flag_values(wf, args))
    data = merge(data, norm(apply_overrides({}, args.overrides)))
    data["fluid"] = apply_method(data.get("fluid"))
    if not wf.coupled:
        return load_sections({"fluid": FluidConfig, "run": RunConfig, "scene": wf.scene_cls,
                              "output": OutputConfig}, data)
    data["coupling"] = normalise_keys(data.get("coupling"))
    s = load_sections({"scene": wf.scene_cls, "fluid": FluidConfig, "structure": StructureConfig,
                       "coupling": CouplingConfig, "output": OutputConfig}, data)
    if s["fluid"].dim != 2:
        raise ConfigError(f"fluid.dim = {s['fluid'].dim}: the {wf.name} scene is 2-D")
    if not s["fluid"].expected_speed > 0:   # divergence detection on the scene's speed scale
        s["fluid"] = dataclasses.replace(s["fluid"],
                                         expected_speed=wf.speed_scale(s["scene"], s["fluid"]))
    return s
