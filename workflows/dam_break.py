"""Dam break: a water column released in a tank at t = 0.

The column (``column_width`` x ``column_height``) stands against the left wall (x = 0) of a tank
``tank_length`` long; the gate vanishes at t = 0. Presets (``--preset``):

- ``martin-moyce``: Martin & Moyce (1952), a = 0.05715 m, height 2a. ``front.csv`` has
  ``t, x_front`` with x from the column's back wall; the summary compares Z = x/a against
  T = t sqrt(2g/a) with the measured points (tests/reference/martin_moyce/front.csv) and
  reports ``front_rms_rel_error``.
- ``lobovsky``: Lobovsky et al. (2014), pressure gauges P1-P4 on the opposite wall, water-level
  gauges H1-H4, to t = 1.5 s.
- ``buchner``: Buchner (2002), H = 0.6 m, column 1.2 m, tank 3.22 m, pressure probes P1 and P2
  on the opposite wall, to t sqrt(g/H) = 7.6.
- ``seed-size``: ~7,800 particles with walls at 1 cm, dt = 1e-3: the seed's scale.

Where the scene has an experiment's geometry and a pressure gauge sits at one of its recorded
sensors (``workflows.pressure_records``), the summary's ``pressure_sensors`` compares the gauge
with the record in the experiment's units (p/(rho g H) against t sqrt(g/H)): ``first_rise_T``,
``plateau_mean``, ``peak``, the record's values (``record_*``) and the relative errors
(``*_error``); ``pressure_vs_record.png`` overlays them. With ``scene.sensor_points`` > 1 a
gauge is the mean over its sensor's face (``scene.sensor_diameter`` of the wall, in 2-D), whose
points are extra probes.csv columns ``NAME@1`` .. ``NAME@n`` after the gauges.

Run:  python -m workflows.dam_break --preset martin-moyce --dx 0.0028575
"""
from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fluid.geometry import SceneBuilder
from workflows import pressure_records
from workflows.config import ConfigError
from workflows import runner
from workflows.scene import FluidSetup, Workflow

SCENES = Path(__file__).with_name("scenes")
PRESETS = {p.stem: tomllib.loads(p.read_text()) for p in SCENES.glob("*.toml")
           if p.stem in ("martin-moyce", "lobovsky", "buchner", "seed-size")}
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
    # the diameter of each pressure gauge's sensing face [m] (>= 0; 0: point gauges): its
    # face is that much of the far wall, centred on the gauge
    sensor_diameter: float = 0.0
    # points across each gauge's face (>= 1): 1 reads the centre only; n > 1 adds the probes.csv
    # columns NAME@1..NAME@n at the mid-points of n equal parts of the face, whose mean (dry
    # points as 0 Pa) is the gauge in summary.json's pressure_sensors; needs sensor_diameter > 0
    sensor_points: int = 1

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
        if not self.sensor_diameter >= 0:
            raise ConfigError(f"scene.sensor_diameter = {self.sensor_diameter}: must be >= 0 [m]")
        if self.sensor_points < 1:
            raise ConfigError(f"scene.sensor_points = {self.sensor_points}: must be >= 1")
        if self.sensor_points > 1:
            if self.sensor_diameter == 0:
                raise ConfigError(f"scene.sensor_points = {self.sensor_points} needs "
                                  f"scene.sensor_diameter > 0 (the face the points spread over)")
            for name, y in self.pressure_gauges.items():
                r = 0.5 * self.sensor_diameter
                if y - r < 0 or y + r > self.tank_height:
                    raise ConfigError(f"scene.sensor_diameter = {self.sensor_diameter}: the face "
                                      f"of gauge {name} (centre {y} m) leaves the wall [0, "
                                      f"tank_height]")


DEFAULTS = {"scene": {}, "fluid": {"dx": 0.02, "dt": 2e-3}, "run": {"t_end": 1.0},
            "output": {"snapshot_dt": 0.1}}


def build(scene: Scene, fcfg):
    g = float(np.linalg.norm(fcfg.gravity))
    fcfg = dataclasses.replace(fcfg, expected_speed=fcfg.expected_speed
                               or float(np.sqrt(2 * g * scene.column_height)))
    sb = SceneBuilder(fcfg.dx, fcfg.dim)
    sb.fluid_block((0.0, 0.0), (scene.column_width, scene.column_height))
    sb.tank(scene.tank_length, scene.tank_height, fcfg.wall_layers,
            boundaries=("left_wall", "bed", "right_wall"))
    gauges = {k: (scene.tank_length, float(y)) for k, y in scene.pressure_gauges.items()}
    if scene.sensor_points > 1:
        dy = pressure_records.face_offsets(scene.sensor_diameter, scene.sensor_points)
        for k, y in scene.pressure_gauges.items():
            gauges.update({f"{k}@{i + 1}": (scene.tank_length, float(y) + float(d))
                           for i, d in enumerate(dy)})
    levels = {k: float(x) for k, x in scene.level_gauges.items()}
    front = {"origin": 0.0, "direction": 1.0} if scene.track_front else None
    return FluidSetup(sb.build(), gauges, levels, ["left_wall", "right_wall", "bed"], front, fcfg)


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
        if outputs.png:
            _plot_front(outputs, sc.column_width, ref)
    if sc.pressure_gauges:
        pa = outputs.probes.array()
        res["peak_pressure"] = {k: float(np.nanmax(pa[:, 1 + i])) if np.isfinite(pa[:, 1 + i]).any() else None
                                for i, k in enumerate(sc.pressure_gauges)}
        g = float(np.linalg.norm(f.gravity))
        exp, ps = pressure_records.compare(sc, f.rho0, g, outputs.probes.columns, pa,
                                           sc.sensor_diameter)
        if ps:
            res["pressure_metrics"] = pressure_records.metric_settings(exp)
            res["pressure_sensors"] = ps
            if outputs.png:
                _plot_pressure(outputs, sc, f.rho0, g, exp, ps)
    return res


def _plot_pressure(outputs, sc, rho0, g, exp, sensors):
    """pressure_vs_record.png: each compared gauge's p* (and its running mean) on its record."""
    pa = outputs.probes.array()
    H = sc.column_height
    panels = []
    for name, e in sensors.items():
        t, p, _, _ = pressure_records.gauge_series(outputs.probes.columns, pa, name)
        panels.append((name, pressure_records.load(exp.key, e["sensor"]),
                       [("SMAC-SPH", t * np.sqrt(g / H), p / (rho0 * g * H))]))
    face = next(iter(sensors.values()))["face"]
    pressure_records.plot(outputs.out.path("pressure_vs_record.png"), exp, panels,
                          f"{exp.title}: dx = {outputs.solver.dx:g} m, {face}")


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


WORKFLOW = Workflow(name="dam_break", module="workflows.dam_break", doc=__doc__, scene_cls=Scene,
                    setup=lambda sections: build(sections["scene"], sections["fluid"]),
                    structure=False, finish=finish, defaults=DEFAULTS, presets=PRESETS)


def main(argv=None):
    return runner.main(WORKFLOW, argv)


if __name__ == "__main__":
    raise SystemExit(main())
