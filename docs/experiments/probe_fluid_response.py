"""Measure the particle fluid's interface response to a wall perturbation on the elastic gate.

Runs serial-implicit to T; from the accepted state takes 4 fluid steps on the linearly
extrapolated path (base), with the wall moved by DELTA (uniform x) in the first step only
(pulse) and in all four (step); prints the change of the total force per step, also as an
added mass -dF dt^2 / DELTA [kg/m] and as L_a = that / (rho x wetted length). Needs no patch.

    .venv/bin/python docs/experiments/probe_fluid_response.py T DELTA    # e.g. 0.05 1e-8
"""
import sys, numpy as np
import coupling.schemes as S
T_PROBE = float(sys.argv[1]) if len(sys.argv) > 1 else 0.05
DELTA = float(sys.argv[2]) if len(sys.argv) > 2 else 1e-6
orig_advance = S.SerialImplicit.advance

def run_path(sch, ups, ths):
    """fluid steps with wall displacements ups[j] (points), starting from the accepted wall."""
    F = []
    prev = sch.u_points
    for up, th in zip(ups, ths):
        vp = (up - prev) / sch.window_dt
        Fp = sch._fluid_window(prev, up, vp, None, th)
        F.append(sch.mapping.conservative(Fp))
        prev = up
    return F

def probe(sch):
    fl = sch.fluid
    cp = fl.save_state()
    rate = sch._du_last / sch._dt_last
    dt = sch.window_dt
    base_u = [sch.u + (j + 1) * dt * rate for j in range(4)]
    mode = np.zeros_like(sch.u); mode[:, 0] = 1.0       # uniform x translation of the nodes
    def path(pert):
        ups, ths = [], []
        for j, u in enumerate(base_u):
            up, _, th = sch._wall(u + pert[j] * DELTA * mode)
            ups.append(up); ths.append(th)
        return ups, ths
    res = {}
    for name, pert in (("base", [0, 0, 0, 0]), ("pulse", [1, 0, 0, 0]), ("step", [1, 1, 1, 1])):
        fl.load_state(cp)
        ups, ths = path(pert)
        res[name] = run_path(sch, ups, ths)
    fl.load_state(cp)
    wet = sch.mapping.conservative(np.abs(np.asarray(fl.solver.boundary_areas(fl.boundary)))[:, None])[:, 0]
    Lw = wet.sum()
    print(f"t = {sch.t:.4f} s, dt {dt}, wetted length {Lw:.4f} m, delta {DELTA:g} m")
    for name in ("pulse", "step"):
        dF = [ (res[name][j] - res["base"][j]) for j in range(4)]
        tot = [d[:, 0].sum() for d in dF]
        Ma = [-t * dt * dt / DELTA for t in tot]
        print(name, "dFx total per step [N/m]:", " ".join(f"{t:.4g}" for t in tot),
              "| as -M dt^2/delta [kg/m]:", " ".join(f"{m:.4g}" for m in Ma),
              "| L_a = M/(rho Lw):", " ".join(f"{m / (1000 * Lw):.4g}" for m in Ma))
    # per-node profile of the pulse response (first step)
    d0 = res["pulse"][0][:, 0] - res["base"][0][:, 0]
    y = sch.mapping.nodes[:, 1]
    o = np.argsort(y)
    print("pulse step-1 dFx per node (sorted by y):", np.round(d0[o], 2).tolist())
    print("wet per node:", np.round(wet[o], 5).tolist())
    raise SystemExit(0)

def advance(self):
    rep = orig_advance(self)
    if self.t >= T_PROBE - 1e-12:
        probe(self)
    return rep
S.SerialImplicit.advance = advance
from workflows.elastic_gate import main
main(["--t-end", str(T_PROBE + 0.01), "--set", "output.png=false", "--set", "output.snapshots=false",
      "--set", "output.progress=false", "--output-dir", "/tmp/probe/out"])
