"""The elastic gate of Antoci, Gallati & Sibilla (2007): a water column held by a rubber gate
clamped at its top; the gate bends and the water flows out beneath it.

    python -m workflows.elastic_gate [--coupling none|one-way|explicit|implicit] [--mesh FILE.msh]
        [--transport inprocess|mpi] [--solid-ranks N] [--dx DX] [--dt DT] [--t-end T]
        [--max-steps N] [--output-dir DIR] [--config FILE.toml] [--set section.key=value ...]

Defaults (``workflows/scenes/elastic_gate.toml``): dx = 2.5 mm, dt = 2e-4 s, two-way implicit
coupling (IQN-IMVJ, the inverse Jacobian carried from window to window, with IQN-ILS and then
Aitken where a step raises the residual; converged to 1e-3 of each window's move), t_end = 0.4 s. Exit codes: 0 done, 1 the run stopped (divergence, no
convergence, a dead peer; outputs flushed), 2 bad config or mesh (before anything runs).

Scene (``[scene]``, metres; x along the tank, y up; the bed is y = 0):

* tank: x in [0, ``tank_length``] = [0, 0.5], walls ``tank_height`` = 0.16 high,
  ``fluid.wall_layers`` particle layers thick (3 at h = 1.3 dx);
* water column: x in [0, ``water_width``] = [0, 0.1], y in [0, ``water_height``] = [0, 0.14];
* the gate: rubber (``[structure]``: rho = 1100, E = 12 MPa, nu = 0.4, plane strain), wetted
  (left) face at x = water_width, ``gate_thickness`` = 0.005 thick, free length
  ``gate_length`` = 0.079, its lower free end ``gate_gap`` above the bed (0: one particle
  spacing dx), clamped at its top edge y = gap + length. Mesh: ``meshes/gate.py`` (element size
  ``mesh_size``), built into the output folder, or ``--mesh FILE`` (``interface`` = the wetted
  face at x = water_width).
* in the fluid the gate is the MOVING boundary ``gate``: max(wall_layers, ceil(t / dx)) columns
  of boundary particles from the wetted face downstream, i.e. where the gate (5 mm) is thinner
  than the wall layers (3 dx = 7.5 mm at dx = 2.5 mm) the particle body extends on into the dry
  side downstream of the gate; only the outer column on the wetted face carries area and normal
  (-x); its rows span the gate's length exactly (round(length/dx) rows, spacing length/rows).
  All its particles follow the wetted face at their projection on it, rotation included
  (``coupling.rotate_layers``).
* above the clamp a fixed wall ``gate_wall`` of the same width, from the gate's top up to the
  tank height, so the water cannot pass over the gate.

Outputs (``--output-dir``, default ``results/elastic_gate``): ``config.toml``, ``summary.json``,
``gate_tip.csv`` (``t, ux, uy``: displacement of the gate's free end, the lowest node of its
wetted face), ``probes.csv`` (gauges on the wetted face: ``scene.gauge_heights``), ``force.csv``
(meter ``gate``: total pressure force, N/m), ``coupling.csv``, ``structure.xdmf``
(displacement, von Mises stress), ``particles.h5/.xdmf``, ``snap_*.png`` and plots.

Status (measured, see README): with the default St Venant-Kirchhoff gate
(``structure.kinematics = "nonlinear"``, generalized-alpha with rho_inf = 0.8) and the implicit
coupling converged against each window's move (``coupling.convergence_measure = "increment"``,
1e-3) the run reaches 0.4 s (38 ms/step, 3.6 sub-iterations); the free end peaks at
ux = 36.4 mm, uy = +8.7 mm at t = 0.109 s and is at 22.2 mm at 0.25 s, the same within 0.2 mm
at dt = 4e-4 and 1e-4 (``scripts/gate_dt_study.py``). With the old measure against
|u| the force on the gate jumped from step to step (the pressure answers an error in the wall's
velocity as 1/dt) and the answer moved with dt (36.4 / 40.1 mm at 4e-4 / 2e-4, divergence at
1e-4). Newmark (rho_inf = 1) agrees up to 0.25 s, then lets a step-to-step oscillation grow at
dt = 1e-4. The linear gate overshoots and its tip moves down. The displacement-consistent wall
velocity (``coupling.wall_velocity``) is needed too: with the structure's Newmark velocity the
force on the gate alternated step by step until the fluid diverged.

Reference: Antoci C., Gallati M., Sibilla S. (2007), Numerical simulation of fluid-structure
interaction by SPH, Computers & Structures 85, 879-890 (experiment and figure of the gate's
free-end displacement). No digitised reference curve is shipped (none reliable to hand).
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field

from workflows.config import ConfigError

from workflows import coupled


@dataclass(frozen=True)
class GateScene:
    tank_length: float = 0.5
    tank_height: float = 0.16
    water_width: float = 0.1
    water_height: float = 0.14
    gate_length: float = 0.079
    gate_thickness: float = 0.005
    gate_gap: float = 0.0              # free end above the bed; 0: one particle spacing dx
    mesh: str = ""                     # "" = build meshes/gate.py in the output folder
    mesh_size: float = 0.0025          # 2 P2 elements through 5 mm (mesh study in the README)
    gauge_heights: dict = field(default_factory=lambda: {"gate_2cm": 0.02})
    t_end: float = 0.4
    max_steps: int = 0

    def __post_init__(self):
        for k in ("tank_length", "tank_height", "water_width", "water_height", "gate_length",
                  "gate_thickness", "mesh_size", "t_end"):
            v = getattr(self, k)
            if not v > 0:
                raise ConfigError(f"scene.{k} = {v!r}: must be > 0 [m or s]")
        if self.gate_gap < 0 or self.max_steps < 0:
            raise ConfigError("scene.gate_gap and scene.max_steps must be >= 0 (0: automatic / no limit)")
        if self.water_width + self.gate_thickness >= self.tank_length:
            raise ConfigError(f"scene.tank_length = {self.tank_length}: leaves no room downstream of the gate")
        if self.water_height >= self.tank_height:
            raise ConfigError(f"scene.tank_height = {self.tank_height}: must exceed water_height = {self.water_height}")
        for name, hgt in self.gauge_heights.items():
            if isinstance(hgt, bool) or not isinstance(hgt, (int, float)) or not 0 <= hgt <= self.water_height:
                raise ConfigError(f"scene.gauge_heights.{name} = {hgt!r}: a height above the bed on "
                                  f"the gate's wetted face, 0..water_height")


def speed_scale(scene: GateScene, fcfg) -> float:
    return math.sqrt(2.0 * math.hypot(*fcfg.gravity) * scene.water_height)


def setup(sections: dict) -> coupled.SceneSetup:
    from fluid.geometry import WALL, SceneBuilder
    sc, f = sections["scene"], sections["fluid"]
    dx, L = f.dx, f.wall_layers
    gap = sc.gate_gap if sc.gate_gap > 0 else dx
    if gap + sc.gate_length >= sc.tank_height:
        raise ConfigError(f"scene.tank_height = {sc.tank_height}: must exceed the gate's top "
                          f"(gap + gate_length = {gap + sc.gate_length:g})")
    xg = sc.water_width
    b = SceneBuilder(dx)
    b.tank(sc.tank_length, sc.tank_height, L)
    b.fluid_block((0.0, 0.0), (xg, sc.water_height))
    ncol = max(L, math.ceil(sc.gate_thickness / dx - 1e-9))
    nrow, dy = coupled.boundary_body(b, "gate", xg, gap, sc.gate_length, ncol, side=-1)
    top = gap + sc.gate_length
    b.box((xg, top), (xg + ncol * dx, sc.tank_height), "gate_wall", kind=WALL, faces=["x-"])
    particles = b.build()
    gauges = {name: (xg, float(h)) for name, h in sc.gauge_heights.items()}

    def build_mesh(path):
        from meshes import gate
        return gate.build(path, size=sc.mesh_size, length=sc.gate_length,
                          thickness=sc.gate_thickness, x0=xg, y0=gap, wet_side="left")

    def extra_png(ax):
        import matplotlib.patches as mp
        ax.add_patch(mp.Rectangle((xg, gap), sc.gate_thickness, sc.gate_length, fill=False,
                                  ec="r", lw=0.8))

    n_fluid = int((particles["kind"] == 0).sum())
    return coupled.SceneSetup(
        particles=particles, boundary="gate", gauges=gauges, build_mesh=build_mesh,
        mesh_name="gate.msh", tip="min_y", tip_file="gate_tip.csv",
        wetted_length=min(sc.gate_length, sc.water_height), thickness=sc.gate_thickness,
        speed_scale=speed_scale(sc, f), extra_png=extra_png,
        info={"dx": dx, "gate_gap": gap, "fluid_particles": n_fluid,
              "wall_particles": len(particles["x"]) - n_fluid, "gate_particle_columns": ncol,
              "gate_particle_rows": nrow, "gate_particle_row_spacing": dy, "gate_body_thickness_in_fluid": ncol * dx})


WORKFLOW = coupled.Workflow(name="elastic_gate", module="workflows.elastic_gate", doc=__doc__,
                            scene_cls=GateScene, setup=setup, default_coupling="implicit",
                            speed_scale=speed_scale)


def main(argv=None) -> int:
    return coupled.main(WORKFLOW, argv)


if __name__ == "__main__":
    sys.exit(main())
