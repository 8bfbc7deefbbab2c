"""Dam break: a water column released in a tank at t = 0.

The column (``column_width`` x ``column_height``) stands against the left wall (x = 0) of a tank
``tank_length`` long; the gate vanishes at t = 0. Presets (``--preset``):

- ``martin-moyce``: Martin & Moyce (1952), a = 0.05715 m, height 2a. ``front.csv`` has
  ``t, x_front`` with x from the column's back wall; the summary compares Z = x/a against
  T = t sqrt(2g/a) with the measured points (tests/reference/martin_moyce/front.csv) and
  reports ``front_rms_rel_error``.
- ``lobovsky``: Lobovsky et al. (2014), pressure gauges P1-P4 on the opposite wall, water-level
  gauges H1-H4, to t = 1.5 s.
- ``seed-size``: ~7,800 particles with walls at 1 cm, dt = 1e-3: the seed's scale.

Run:  python -m workflows.dam_break --preset martin-moyce --dx 0.0028575
"""
from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fluid.geometry import SceneBuilder
from workflows.config import ConfigError
from workflows.fluid_scene import main_for

SCENES = Path(__file__).with_name("scenes")
PRESETS = {p.stem: tomllib.loads(p.read_text()) for p in SCENES.glob("*.toml")
           if p.stem in ("martin-moyce", "lobovsky", "seed-size")}
REFERENCE = Path(__file__).resolve().parent.parent / "tests" / "reference" / "martin_moyce" / "front.csv"


@dataclass(frozen=True)
class Scene:
    tank_length: float = 1.61
    tank_height: float = 0.6
    column_width: float = 0.6
    column_height: float = 0.3
    pressure_gauges: dict = field(default_factory=dict)   # name -> height on the far wall [m]
    level_gauges: dict = field(default_factory=dict)      # name -> x from the back wall [m]
    track_front: bool = True

    def __post_init__(self):
        for k in ("tank_length", "tank_height", "column_width", "column_height"):
            if not getattr(self, k) > 0:
                raise ConfigError(f"scene.{k} = {getattr(self, k)}: must be > 0")
        if self.column_width >= self.tank_length:
            raise ConfigError("scene.column_width must be smaller than scene.tank_length")
        if self.column_height > self.tank_height:
            raise ConfigError("scene.column_height must be <= scene.tank_height")
        for name, y in self.pressure_gauges.items():
            if not (isinstance(y, (int, float)) and 0 <= y <= self.tank_height):
                raise ConfigError(f"scene.pressure_gauges.{name} = {y!r}: a height in [0, tank_height]")
        for name, x in self.level_gauges.items():
            if not (isinstance(x, (int, float)) and 0 <= x <= self.tank_length):
                raise ConfigError(f"scene.level_gauges.{name} = {x!r}: an x in [0, tank_length]")


DEFAULTS = {"scene": {}, "fluid": {"dx": 0.02, "dt": 2e-3}, "run": {"t_end": 1.0, "snapshot_dt": 0.1}}


def build(scene: Scene, fcfg):
    g = float(np.linalg.norm(fcfg.gravity))
    fcfg = dataclasses.replace(fcfg, expected_speed=fcfg.expected_speed
                               or float(np.sqrt(2 * g * scene.column_height)))
    sb = SceneBuilder(fcfg.dx, fcfg.dim)
    sb.fluid_block((0.0, 0.0), (scene.column_width, scene.column_height))
    sb.tank(scene.tank_length, scene.tank_height, fcfg.wall_layers,
            boundaries=("left_wall", "bed", "right_wall"))
    gauges = {k: (scene.tank_length, float(y)) for k, y in scene.pressure_gauges.items()}
    levels = {k: float(x) for k, x in scene.level_gauges.items()}
    front = {"origin": 0.0, "direction": 1.0} if scene.track_front else None
    return sb.build(), gauges, levels, ["left_wall", "right_wall", "bed"], front, fcfg


def front_error(t, x, a, g=9.81, ref_path=REFERENCE):
    """RMS relative error of Z = x/a against Martin & Moyce at their T points."""
    ref = np.loadtxt(ref_path, delimiter=",", comments="#", skiprows=2)
    T = t * np.sqrt(2 * g / a)
    Z = x / a
    keep = ref[:, 0] <= T.max()
    if not keep.any():
        return None, None
    Zs = np.interp(ref[keep, 0], T, Z)
    rel = Zs / ref[keep, 1] - 1.0
    return float(np.sqrt(np.mean(rel ** 2))), float(np.mean(rel))


def finish(summary, outputs, sec):
    sc, f = sec["scene"], sec["fluid"]
    res = {}
    if outputs.front_ts is not None:
        a = outputs.front_ts.array()
        # Martin & Moyce's data (the shipped reference) are for a column 2a high (n^2 = 2):
        # another column's front is not compared with them
        n2 = sc.column_height / sc.column_width
        ref = abs(n2 - 2.0) <= 0.01 * 2.0
        rms, bias = front_error(a[:, 0], a[:, 1], sc.column_width,
                                float(np.linalg.norm(f.gravity))) if ref else (None, None)
        res.update(front_rms_rel_error=rms, front_mean_rel_error=bias,
                   front_final=float(a[-1, 1]),
                   front_reference="Martin & Moyce (1952), n^2 = 2" if ref else
                   f"none: the column is {n2:.3g} a high, Martin & Moyce's data are for 2 a")
        _plot_front(outputs, sc.column_width, ref)
    if sc.pressure_gauges:
        pa = outputs.probes.array()
        res["peak_pressure"] = {k: float(np.nanmax(pa[:, 1 + i])) if np.isfinite(pa[:, 1 + i]).any() else None
                                for i, k in enumerate(sc.pressure_gauges)}
    return res


def _plot_front(outputs, a, with_reference=True):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    d = outputs.front_ts.array()
    ref = np.loadtxt(REFERENCE, delimiter=",", comments="#", skiprows=2)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(d[:, 0] * np.sqrt(2 * 9.81 / a), d[:, 1] / a, label="SMAC-SPH")
    if with_reference:
        ax.plot(ref[:, 0], ref[:, 1], "ko", label="Martin & Moyce (1952)")
    ax.set_xlabel("T = t sqrt(2g/a)")
    ax.set_ylabel("Z = x/a")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(outputs.out.path("front_vs_martin_moyce.png"), dpi=90)
    plt.close(fig)


def main(argv=None):
    return main_for(argv, "dam_break", Scene, build, DEFAULTS, finish, presets=PRESETS)


if __name__ == "__main__":
    raise SystemExit(main())
