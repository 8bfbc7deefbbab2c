"""The elastic gate's free end at several time steps (the dt study in the README), or at
several values of any other key (``--vary``: the mesh study).

    .venv/bin/python scripts/gate_dt_study.py [--out results/gate_dt] [--dt 4e-4 2e-4 1e-4]
        [--set section.key=value ...]
    .venv/bin/python scripts/gate_dt_study.py --vary scene.mesh_size --dt 0.005 0.0025 0.00125 \
        --out results/gate_mesh

Runs ``python -m workflows.elastic_gate --dt DT`` (or ``--set KEY=VALUE``) for each value (the
scene's defaults otherwise; a run whose ``summary.json`` is already there is reused), then
writes ``gate_dt.png`` (ux and uy of the free end against t, one line per value) and
``gate_dt.csv`` (peak ux, its time, ux at 0.1, 0.25 and 0.4 s, status, sub-iterations and wall
time per run). About 6 minutes for the three default steps on 2 cores.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np


def load_tip(d: Path) -> np.ndarray:
    return np.genfromtxt(d / "gate_tip.csv", delimiter=",", skip_header=1, names=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/gate_dt")
    p.add_argument("--dt", nargs="+", default=["4e-4", "2e-4", "1e-4"],
                   help="the values (of dt, or of the --vary key)")
    p.add_argument("--vary", default="fluid.dt", help="the key the runs differ in (default fluid.dt)")
    p.add_argument("--set", dest="overrides", action="append", default=[])
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4))
    short = a.vary.rsplit(".", 1)[-1]
    for dt in a.dt:
        d = out / f"{short}_{dt}"
        if not (d / "summary.json").is_file():
            how = ["--dt", dt] if a.vary == "fluid.dt" else ["--set", f"{a.vary}={dt}"]
            cmd = [sys.executable, "-m", "workflows.elastic_gate", *how, "--output-dir", str(d),
                   "--set", "output.progress=false", "--set", "output.snapshots=false",
                   "--set", "output.png=false"]
            for o in a.overrides:
                cmd += ["--set", o]
            print(" ".join(cmd), flush=True)
            subprocess.run(cmd, check=False)
        s = json.loads((d / "summary.json").read_text())
        tip = load_tip(d)
        i = int(np.argmax(tip["ux"]))
        at = lambda t: float(np.interp(t, tip["t"], tip["ux"])) if tip["t"][-1] >= t - 1e-9 else float("nan")
        rows.append((dt, tip["ux"][i], tip["t"][i], at(0.1), at(0.25), at(0.4), s["status"],
                     s.get("coupling_iterations_mean", float("nan")), s["wall_time_s"]))
        line, = ax.plot(tip["t"], 1e3 * tip["ux"], label=f"ux, {short} = {dt} ({s['status']})")
        ax.plot(tip["t"], 1e3 * tip["uy"], "--", color=line.get_color(), lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("free-end displacement [mm] (dashed: uy)")
    ax.set_title("elastic gate: the free end at several time steps" if short == "dt"
                 else f"elastic gate: the free end at several {a.vary}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "gate_dt.png", dpi=100)
    with open(out / "gate_dt.csv", "w") as f:
        f.write(f"# elastic gate {short} study: scripts/gate_dt_study.py " + " ".join(argv or sys.argv[1:]) + "\n")
        f.write(f"{short},peak_ux,t_peak,ux_0.1,ux_0.25,ux_0.4,status,iterations_mean,wall_time_s\n")
        for r in rows:
            f.write(",".join(str(x) if isinstance(x, str) else f"{x:.6g}" for x in r) + "\n")
    for r in rows:
        print(short + " %s: peak ux %.1f mm at %.3f s; ux(0.1) %.1f, ux(0.25) %.1f, ux(0.4) %.1f mm; %s, "
              "%.2f sub-iterations, %.0f s" % (r[0], 1e3 * r[1], r[2], 1e3 * r[3], 1e3 * r[4], 1e3 * r[5],
                                              r[6], r[7], r[8]))
    print(f"-> {out / 'gate_dt.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
