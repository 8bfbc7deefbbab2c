"""Still water in a tank: the first check of any free-surface solver.

Water of depth H (default 0.4 m) at rest in a tank of width L (0.8 m). Gauges: ``bed`` at the
bed mid-tank and ``mid`` at half depth; force meter ``left_wall``. Exact solution::

    p(y) = rho g (H - y),   p_bed = rho g H,   F_left = rho g H^2 / 2  (per unit width)

Run:  python -m workflows.hydrostatic --dx 0.02 --t-end 1.5

Defaults: depth 0.4 m, tank 0.8 m wide (``scene.depth``, ``scene.width``, ``scene.wall_height``),
dx = 0.02 m, dt = 2e-3 s (fixed), t_end = 1.5 s; every key can be set with ``--set
section.key=value`` or a ``--config`` TOML.

Outputs (``--output-dir``, default ``results/hydrostatic``): ``config.toml``, ``summary.json``
(the time-averaged bed pressure over the second half of the run against rho g H
(``bed_pressure_rel_error``), its standard deviation, the wall force against rho g H^2/2
(``wall_force_rel_error``), fluid particles through a wall (``wall_leaks``, ``escaped_particles``)),
``probes.csv``, ``force.csv``, ``particles.h5/.xdmf``, ``snap_*.png`` and plots.

Exit codes: 0 completed; 1 the run stopped (diverged, Ctrl-C, SIGTERM, a failed write; outputs
kept and the summary says why); 2 bad input, before anything runs.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from fluid.geometry import FLUID, SceneBuilder
from workflows.config import ConfigError
from workflows import runner
from workflows.scene import FluidSetup, Workflow


@dataclass(frozen=True)
class Scene:
    depth: float = 0.4
    width: float = 0.8
    wall_height: float = 0.6

    def __post_init__(self):
        for k in ("depth", "width", "wall_height"):
            if not getattr(self, k) > 0:
                raise ConfigError(f"scene.{k} = {getattr(self, k)}: must be > 0")
        if self.wall_height < self.depth:
            raise ConfigError("scene.wall_height must be >= scene.depth")


DEFAULTS = {"fluid": {"dx": 0.02, "dt": 2e-3}, "run": {"t_end": 1.5},
            "output": {"snapshot_dt": 0.5}}


def build(scene: Scene, fcfg):
    g = float(np.linalg.norm(fcfg.gravity))
    # still water: the speed scale for the dt check and the divergence guard is small
    fcfg = dataclasses.replace(fcfg, expected_speed=fcfg.expected_speed or 0.1 * np.sqrt(2 * g * scene.depth))
    sb = SceneBuilder(fcfg.dx, fcfg.dim)
    sb.fluid_block((0.0, 0.0), (scene.width, scene.depth))
    sb.tank(scene.width, scene.wall_height, fcfg.wall_layers)
    gauges = {"bed": (0.5 * scene.width, 0.0), "mid": (0.5 * scene.width, 0.5 * scene.depth)}
    return FluidSetup(sb.build(), gauges, {}, ["left_wall"], None, fcfg)


def finish(summary, outputs, sec):
    sc, f = sec["scene"], sec["fluid"]
    g = float(np.linalg.norm(f.gravity))
    pref = f.rho0 * g * sc.depth
    fref = 0.5 * f.rho0 * g * sc.depth ** 2
    a = outputs.probes.array()
    fa = outputs.force.array()
    half = a[:, 0] >= 0.5 * a[-1, 0]
    bed = a[half, 1]
    fx = fa[half, 1]
    s = outputs.solver
    x = s.x[s.kind == FLUID]
    leaks = int(np.sum((x[:, 0] < 0) | (x[:, 0] > sc.width) | (x[:, 1] < 0)))
    return dict(
        bed_pressure_mean=float(np.nanmean(bed)), bed_pressure_ref=pref,
        bed_pressure_rel_error=float(np.nanmean(bed) / pref - 1),
        bed_pressure_std_rel=float(np.nanstd(bed) / pref),
        wall_force_mean=float(np.mean(np.abs(fx))), wall_force_ref=fref,
        wall_force_rel_error=float(np.mean(np.abs(fx)) / fref - 1),
        wall_leaks=leaks,
    )


WORKFLOW = Workflow(name="hydrostatic", module="workflows.hydrostatic", doc=__doc__, scene_cls=Scene,
                    setup=lambda sections: build(sections["scene"], sections["fluid"]),
                    structure=False, finish=finish, defaults=DEFAULTS)


def main(argv=None):
    return runner.main(WORKFLOW, argv)


if __name__ == "__main__":
    raise SystemExit(main())
