"""The seed paper's three closing questions, measured (the method: docs/method/seed_questions.md).

    .venv/bin/python scripts/seed_questions.py [--only oscillation|density|coupling] [--quick]
        [--out results/validate/seed] [--doc docs/validation/seed_questions.md] [--rerun]
        [--finest-t-end T]

1. ``oscillation``: the pressure oscillation of the seed's method as printed
   (``--fluid-method seed``) against this project's default, at the same dx: the sabo scene's
   5 cm gauge and plate force (1 cm particles, one-way, adaptive dt, to t = 2.3 s) and the
   Lobovsky dam break's wall sensors P1..P4 (dx = H/60 = 5 mm, to t = 1.3 s).
2. ``density``: the sabo scene (default method, h = 1.6 dx at every dx) at dx = 10, 5 and
   2.5 mm to t = 2.3 s: the peak (of the 10 ms running mean) and the plateau of the gauge and the
   force, their noise, the cost.
3. ``coupling``: one-way against two-way implicit on the sabo plate over the seed's 20 s.

Every run is a subprocess ``python -m workflows.sabo_dam|dam_break ...`` (one at a time) into
``--out/<name>`` with its log in ``run.log``; a run whose ``summary.json`` exists is reused
unless ``--rerun``. ``--only Q`` runs only question Q's missing runs; the tables, the figures and
the page are written from every run that exists. ``--quick``: a short version (t_end 1.3 s for
questions 1 and 2, Lobovsky at H/30 to 1.0 s, no 2.5 mm run, t_end 2.3 s for question 3) under
``--out/quick``, whose page and pictures go there too (not into docs/).

Measures (fluid/signals.py), from probes.csv and force.csv (|F| of the plate meter):

* noise: the series minus its centred 10 ms running mean, RMS (time weighted) from its first
  wetting (first sample > 0) on (``signals.noise_rms``); the "common window" noise ends where
  the shorter run of a comparison ends (20 ms before the end of a diverged one);
* peak: the maximum of the trailing 10 ms running mean (``signals.peak_running_mean``, the
  summaries' ``*_avg``); raw peak: the maximum sample;
* plateau: the time-weighted mean of the centred 10 ms running mean over a late window where
  the load changes slowly: the sabo scene's last second (quick: last 0.5 s), the Lobovsky
  sensors' t sqrt(g/H) in [4.0, 5.0]; the coupling runs' late mean: their second half.
"""
from __future__ import annotations

import argparse
import csv
import datetime
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from types import SimpleNamespace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fluid import signals  # noqa: E402
from workflows.output import code_state, machine, save_figure  # noqa: E402

QUESTIONS = ("oscillation", "density", "coupling")
WINDOW = signals.AVG_WINDOW_S
LOBOVSKY_H = 0.3                 # m, the preset's column height
LOBOVSKY_GAUGES = ("P1", "P2", "P3", "P4")
LOBOVSKY_PLATEAU_T = (4.0, 5.0)  # t sqrt(g/H)
T_TOL = 2e-3                     # s: a run "reaches" t within 2 dt_max (the last window may stop short)
T_DIAG = 0.6                     # s, the diagnostic runs' end (the impact on the far wall ~0.43 s)
LOBOVSKY_REFERENCE = ROOT / "results" / "validate" / "pressure" / "lobovsky_H120"
NOISE_RATIO_TARGET = 5.0         # the default's noise at least 5x below the seed method's
PLATEAU_TARGET = 0.05            # the default's plateau within 5 % of the converged value
SABO_GAUGE = "gauge_5cm"
# question 2 keeps h/dx fixed at every dx (h = DENSITY_H_FACTOR dx), at a kernel width whose
# period-2 gain, measured by scripts/ppe_mode_gain.py, carries the sabo scene down to 2.5 mm
# (docs/decisions/0039-sabo-fine-dx-pressure-oscillation.md)
DENSITY_H_FACTOR = 1.6
SABO_METER = "plate"
QUIET_COUPLED = ["--set", "output.progress=false", "--set", "output.snapshots=false",
                 "--set", "output.png=false"]
QUIET_FLUID = ["--no-progress", "--set", "output.snapshots=false", "--set", "output.png=false"]


# -- the runs ------------------------------------------------------------------------------------

@dataclass
class Run:
    name: str
    workflow: str                 # "sabo_dam" | "dam_break"
    args: list
    label: str = ""
    questions: tuple = ()
    summary: dict | None = None
    meta: dict = field(default_factory=dict)
    dir: Path | None = None

    def command(self) -> list:
        quiet = QUIET_COUPLED if self.workflow == "sabo_dam" else QUIET_FLUID
        return [".venv/bin/python", "-m", f"workflows.{self.workflow}", *self.args,
                "--output-dir", str(self.dir.relative_to(ROOT) if self.dir.is_relative_to(ROOT)
                                    else self.dir), *quiet]


def _mm(dx: float) -> str:
    return f"{1e3 * dx:g}mm"


def plan(quick: bool, finest_t_end: float | None) -> dict:
    """The runs of each question, by name, and the analysis settings."""
    t_sabo = 1.3 if quick else 2.3
    span = 0.5 if quick else 1.0
    lob_n = 30 if quick else 60
    t_lob = 1.0 if quick else 1.3
    t_cpl = 2.3 if quick else 20.0
    dxs = [0.01, 0.005] if quick else [0.01, 0.005, 0.0025]
    runs = {}

    def sabo(method, dx, t_end, coupling="one-way", q=(), h_factor=None):
        name = f"sabo_{method}_{coupling}_dx{_mm(dx)}_t{t_end:g}"
        args = ["--fluid-method", method, "--dx", repr(dx), "--t-end", repr(t_end)]
        label = f"sabo {method}, {coupling}, dx {_mm(dx)}, {t_end:g} s"
        if coupling != "one-way":
            args += ["--coupling", coupling]
        if h_factor is not None:
            name += f"_h{h_factor:g}"
            args += ["--set", f"fluid.h_factor={h_factor!r}"]
            label += f", h = {h_factor:g} dx"
        r = runs.get(name) or Run(name, "sabo_dam", args, label=label)
        r.questions = tuple(sorted(set(r.questions) | set(q)))
        runs[name] = r
        return name

    osc = {m: sabo(m, 0.01, t_sabo, q=("oscillation",)) for m in ("seed", "default")}
    lob = {}
    for m in ("seed", "default"):
        name = f"lobovsky_{m}_H{lob_n}_t{t_lob:g}"
        runs[name] = Run(name, "dam_break",
                         ["--preset", "lobovsky", "--fluid-method", m,
                          "--dx", repr(LOBOVSKY_H / lob_n), "--t-end", repr(t_lob)],
                         label=f"lobovsky {m}, H/{lob_n}, {t_lob:g} s", questions=("oscillation",))
        lob[m] = name
    # why the seed's method diverges: the seed's method with one of its settings set back to the
    # default, on the Lobovsky scene at the same dx, through the impact (t_diag)
    from fluid.config import SEED_METHOD, FluidConfig
    base = FluidConfig()

    def diag_run(name, method, settings, label):
        """A Lobovsky run at H/lob_n to T_DIAG with ``settings`` {key: value} over ``method``."""
        sets = []
        for key, val in settings.items():
            sets += ["--set", f"fluid.{key}=" + (f'"{val}"' if isinstance(val, str) else repr(val))]
        runs[name] = Run(name, "dam_break",
                         ["--preset", "lobovsky", "--fluid-method", method,
                          "--dx", repr(LOBOVSKY_H / lob_n), "--t-end", repr(T_DIAG), *sets],
                         label=label, questions=("oscillation",))
        return name

    diag = {}
    for key in SEED_METHOD:
        val = getattr(base, key)
        diag[key] = (diag_run(f"lobovsky_seed_but_{key}_H{lob_n}_t{T_DIAG:g}", "seed", {key: val},
                              f"lobovsky seed but {key} = {val}"), val)
    # ... both settings that alone break the default (the measured answer of the runs below)
    pair = ("divergence", "pressure_scheme")
    name = diag_run(f"lobovsky_seed_but_{'_and_'.join(pair)}_H{lob_n}_t{T_DIAG:g}", "seed",
                    {k: getattr(base, k) for k in pair}, "lobovsky seed but " + " and ".join(pair))
    diag[" and ".join(pair)] = (name, " and ".join(f"{getattr(base, k)}" for k in pair))
    # ... and the default with one of the seed's settings: which of them alone breaks it
    diag_d = {}
    for key, val in SEED_METHOD.items():
        diag_d[key] = (diag_run(f"lobovsky_default_with_seed_{key}_H{lob_n}_t{T_DIAG:g}", "default",
                                {key: val}, f"lobovsky default with the seed's {key} = {val}"), val)
    dens = []
    for dx in dxs:
        t = t_sabo
        if dx == min(dxs) and finest_t_end is not None:
            t = finest_t_end
        dens.append(sabo("default", dx, t, q=("density",), h_factor=DENSITY_H_FACTOR))
    cpl = {c: sabo("default", 0.01, t_cpl, coupling=c, q=("coupling",))
           for c in ("one-way", "implicit")}
    return dict(runs=runs, osc=osc, lob=lob, lob_n=lob_n, dens=dens, cpl=cpl, diag=diag, diag_d=diag_d,
                sabo_window=(t_sabo - span, t_sabo), t_sabo=t_sabo, t_cpl=t_cpl, quick=quick)


def ensure(run: Run, rerun: bool, may_run: bool) -> None:
    """Run ``run`` unless its summary exists (or ``may_run`` is False); load what is there."""
    d = run.dir
    meta_path = d / "seed_run.json"
    if may_run and (rerun or not (d / "summary.json").is_file()):
        d.mkdir(parents=True, exist_ok=True)
        cmd = run.command()
        print("+ " + " ".join(cmd), flush=True)
        started = datetime.datetime.now().isoformat(timespec="seconds")
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        with open(d / "run.log", "w") as log:
            rc = subprocess.run(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT).returncode
        meta = {"command": " ".join(cmd), "started": started, "load_avg_1min_at_start": load,
                "elapsed_s": time.perf_counter() - t0, "exit_code": rc}
        meta_path.write_text(json.dumps(meta, indent=1))
        print(f"  exit {rc} after {meta['elapsed_s']:.0f} s", flush=True)
    if meta_path.is_file():
        run.meta = json.loads(meta_path.read_text())
    if (d / "summary.json").is_file():
        run.summary = json.loads((d / "summary.json").read_text())


# -- the series and their measures ---------------------------------------------------------------

def read_csv(path: Path) -> dict:
    """A workflow time series ('#' comment lines, a header, rows; empty = NaN) by column."""
    with open(path) as f:
        lines = [ln for ln in f if not ln.startswith("#")]
    cols = lines[0].strip().split(",")
    a = np.genfromtxt(lines[1:], delimiter=",", dtype=float).reshape(-1, len(cols))
    return {c: a[:, k] for k, c in enumerate(cols)}


def sabo_series(run: Run) -> dict:
    """t, the 5 cm gauge [Pa], |F| of the plate [N/m], the crest's ux [m] (where written)."""
    p = read_csv(run.dir / "probes.csv")
    f = read_csv(run.dir / "force.csv")
    out = {"tp": p["t"], "gauge": p[SABO_GAUGE], "tf": f["t"],
           "force": np.hypot(f[f"{SABO_METER}_Fx"], f[f"{SABO_METER}_Fy"])}
    tip = run.dir / "plate_tip.csv"
    if tip.is_file():
        u = read_csv(tip)
        out["tu"], out["ux"] = u["t"], u["ux"]
    return out


def plateau(t, y, window) -> float | None:
    """The time-weighted mean of y's centred 10 ms running mean over ``window`` (None: the run
    does not reach the window's end)."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    if t.size < 3 or t[-1] < window[1] - T_TOL:
        return None
    m = signals.running_mean(t, y, WINDOW, centred=True)
    w = np.diff(t, prepend=t[0])
    sel = (t > window[0]) & (t <= window[1] + 1e-9) & np.isfinite(m)
    if not sel.any() or w[sel].sum() <= 0:
        return None
    return float(np.sum(w[sel] * m[sel]) / np.sum(w[sel]))


def measures(t, y, window, t_common=None) -> dict:
    t, y = np.asarray(t, float), np.asarray(y, float)
    ok = np.isfinite(y)
    r = {"first_wet": signals.first_wet(t, y), "noise": signals.noise_rms(t, y),
         "peak_raw": float(np.nanmax(y)) if ok.any() else None,
         "peak_avg": signals.peak_running_mean(t, y) if ok.any() else None,
         "plateau": plateau(t, y, window), "t_last": float(t[-1]) if t.size else None}
    if t_common is not None:
        k = t <= t_common + 1e-12
        r["noise_common"] = signals.noise_rms(t[k], y[k]) if k.sum() > 2 else None
    return r


def initial_particles(s: dict) -> tuple[int, int]:
    """(all, fluid) particles at t = 0 (a coupled summary's ``particles`` is the count at the end,
    after the overflow has left the flume)."""
    info = s.get("scene_info") or {}
    if "fluid_particles" in info and "wall_particles" in info:
        return info["fluid_particles"] + info["wall_particles"], info["fluid_particles"]
    return s["particles"], s["fluid_particles"]


def t_usable(run: Run) -> float:
    """The end of a run's usable series: its end, 20 ms before it where it diverged."""
    s = run.summary or {}
    t = float(s.get("t_end") or 0.0)
    return t - 0.02 if s.get("status") != "completed" else t


# -- the questions -------------------------------------------------------------------------------

def q_oscillation(P: dict, converged: dict | None, lob_ref: dict | None) -> list:
    rows = []
    runs = P["runs"]
    sab = {m: runs[n] for m, n in P["osc"].items()}
    if all(r.summary for r in sab.values()):
        tc = min(t_usable(r) for r in sab.values())
        ser = {m: sabo_series(r) for m, r in sab.items()}
        for sig, tk, unit in (("gauge", "tp", "Pa"), ("force", "tf", "N/m")):
            got = {m: measures(ser[m][tk], ser[m][sig], P["sabo_window"], tc) for m in sab}
            for m in ("seed", "default"):
                r = dict(scene="sabo", signal=SABO_GAUGE if sig == "gauge" else f"{SABO_METER} |F|",
                         unit=unit, method=m, run=sab[m].name, status=sab[m].summary["status"],
                         t_reached=sab[m].summary["t_end"], t_common=tc,
                         window=f"t in [{P['sabo_window'][0]:g}, {P['sabo_window'][1]:g}] s",
                         **got[m])
                rows.append(_against(r, (converged or {}).get(sig)))
            _ratio(rows[-2:])
    lob = {m: runs[n] for m, n in P["lob"].items()}
    if all(r.summary for r in lob.values()):
        tc = min(t_usable(r) for r in lob.values())
        g = 9.81
        win = tuple(x / math.sqrt(g / LOBOVSKY_H) for x in LOBOVSKY_PLATEAU_T)
        ser = {m: read_csv(r.dir / "probes.csv") for m, r in lob.items()}
        for gauge in LOBOVSKY_GAUGES:
            for m in ("seed", "default"):
                got = measures(ser[m]["t"], ser[m][gauge], win, tc)
                r = dict(scene="lobovsky", signal=gauge, unit="Pa", method=m, run=lob[m].name,
                         status=lob[m].summary["status"], t_reached=lob[m].summary["t_end"],
                         t_common=tc, window=f"t sqrt(g/H) in [{LOBOVSKY_PLATEAU_T[0]:g}, "
                                             f"{LOBOVSKY_PLATEAU_T[1]:g}]", **got)
                rows.append(_against(r, (lob_ref or {}).get(gauge)))
            _ratio(rows[-2:])
    return rows


def _against(r: dict, cv) -> dict:
    """The row ``r`` with its plateau against the converged value ``cv`` (None: none)."""
    r["converged_plateau"] = cv
    r["plateau_vs_converged"] = r["plateau"] / cv - 1.0 if cv and r["plateau"] is not None else None
    return r


def _ratio(pair: list) -> None:
    """seed noise / default noise over the common window, on both rows of a comparison."""
    s, d = pair
    a, b = s.get("noise_common"), d.get("noise_common")
    q = a / b if a is not None and b else None
    for r in pair:
        r["noise_ratio_seed_over_default"] = q


def lobovsky_reference(P: dict) -> tuple[dict | None, str]:
    """The H/120 default run of scripts/pressure_validation.py, if it is there: each sensor's
    centre point (``P1@3`` of 5 points, else ``P1``), its plateau over the same window."""
    d = LOBOVSKY_REFERENCE
    if P["quick"] or not (d / "summary.json").is_file():
        return None, ""
    s = json.loads((d / "summary.json").read_text())
    if s.get("status") != "completed":
        return None, ""
    ser = read_csv(d / "probes.csv")
    win = tuple(x / math.sqrt(9.81 / LOBOVSKY_H) for x in LOBOVSKY_PLATEAU_T)
    ref = {}
    for gauge in LOBOVSKY_GAUGES:
        col = f"{gauge}@3" if f"{gauge}@3" in ser else gauge
        ref[gauge] = plateau(ser["t"], ser[col], win)
    return ref, (f"`{d.relative_to(ROOT)}` (dx = H/120, default method, "
                 f"scripts/pressure_validation.py's run; the sensors' centre points)")


def q_diagnose(P: dict) -> list:
    """The seed's method with one setting set back to the default: where it diverges, and the
    sensors' noise against the default's over the same window (to T_DIAG)."""
    runs = P["runs"]
    ref = runs[P["lob"]["default"]]
    refser = read_csv(ref.dir / "probes.csv") if ref.summary else None
    rows = []
    r = runs[P["lob"]["seed"]]
    if r.summary:
        rows.append(_diag_row("seed", "the seed's method as printed", "", r, refser))
    for key, (name, val) in P["diag"].items():
        r = runs[name]
        if r.summary:
            rows.append(_diag_row("seed", f"seed, but {key}", val, r, refser))
    for key, (name, val) in P["diag_d"].items():
        r = runs[name]
        if r.summary:
            rows.append(_diag_row("default", f"default, but {key}", val, r, refser))
    return rows


def _diag_row(base, variant, val, r: Run, refser) -> dict:
    s = r.summary
    row = dict(base=base, variant=variant, value=val, run=r.name, status=s["status"],
               t_reached=s["t_end"], steps=s["steps"], wall_time_s=s["wall_time_s"],
               error=s.get("error"))
    tc = min(t_usable(r), T_DIAG)
    row["t_common"] = tc
    ser = read_csv(r.dir / "probes.csv")
    for gauge in LOBOVSKY_GAUGES:
        k = ser["t"] <= tc + 1e-12
        a = signals.noise_rms(ser["t"][k], ser[gauge][k]) if k.sum() > 2 else None
        b = None
        if refser is not None:
            kk = refser["t"] <= tc + 1e-12
            b = signals.noise_rms(refser["t"][kk], refser[gauge][kk]) if kk.sum() > 2 else None
        if b is None:            # the default's sensor is not wet yet by tc: nothing to compare
            a = None
        row[f"{gauge}_noise"] = a
        row[f"{gauge}_noise_default"] = b
        row[f"{gauge}_noise_ratio"] = a / b if a is not None and b else None
    return row


def _win_text(win) -> str:
    return f"[{win[0]:g}, {win[1]:g}] s"


def _sabo_runs(P: dict, names):
    """(name, run, summary, series, t reached, t asked for) of each sabo run of ``names``
    that has a summary."""
    for name in names:
        r = P["runs"][name]
        if not r.summary:
            continue
        s = r.summary
        yield (name, r, s, sabo_series(r), float(s["t_end"]),
               float(r.args[r.args.index("--t-end") + 1]))


def q_density(P: dict) -> tuple[list, dict | None]:
    rows = []
    for name, r, s, ser, t_end, t_nom in _sabo_runs(P, P["dens"]):
        win = P["sabo_window"]          # a shorter run (--finest-t-end) has no plateau
        g = measures(ser["tp"], ser["gauge"], win)
        f = measures(ser["tf"], ser["force"], win)
        rows.append(dict(run=name, dx=s["dx"], h_factor=DENSITY_H_FACTOR, status=s["status"],
                         t_reached=t_end, t_asked=t_nom,
                         window=_win_text(win), particles=initial_particles(s)[0],
                         fluid_particles=initial_particles(s)[1], steps=s["steps"],
                         wall_time_s=s["wall_time_s"], ms_per_step=s.get("ms_per_step"),
                         load_avg=r.meta.get("load_avg_1min_at_start"),
                         gauge_first_wet=g["first_wet"], gauge_peak_raw=g["peak_raw"],
                         gauge_peak_avg=g["peak_avg"], gauge_peak_t=signals.peak_time(ser["tp"], ser["gauge"]),
                         gauge_plateau=g["plateau"], gauge_noise=g["noise"],
                         force_peak_raw=f["peak_raw"], force_peak_avg=f["peak_avg"],
                         force_peak_t=signals.peak_time(ser["tf"], ser["force"]),
                         force_plateau=f["plateau"], force_noise=f["noise"]))
    rows.sort(key=lambda r: -r["dx"])
    conv = None
    if rows:
        # a run stopped on purpose (SIGTERM: too long for the machine's session) keeps the
        # peaks it got past: where it ran 0.1 s beyond the completed runs' latest peak
        done = [r for r in rows if r["status"] == "completed"]
        t_peak = max((r[k] for r in done for k in ("gauge_peak_t", "force_peak_t")
                      if r[k] is not None), default=None)
        for r in rows:
            r["peaks_count"] = r["status"] == "completed" or (
                r["status"] == "terminated" and t_peak is not None
                and r["t_reached"] >= t_peak + 0.1)
            if r["status"] != "completed":   # its noise is the impact's alone: not comparable
                r["gauge_noise"] = r["force_noise"] = None
        # each measure against the finest run that has it (a shorter finest run has a peak but
        # no plateau: the plateaus are then against the next coarser)
        for k in ("gauge_peak_avg", "gauge_plateau", "gauge_noise", "force_peak_avg",
                  "force_plateau", "force_noise"):
            ok = (lambda r: r["peaks_count"]) if k.endswith("peak_avg") else \
                (lambda r: r["status"] == "completed")
            have = [r for r in rows if r[k] is not None and ok(r)]
            fin = have[-1] if have else None
            for r in rows:
                a = r[k]
                r[f"{k}_vs_finest"] = (a / fin[k] - 1.0) if fin and a is not None and fin[k] else None
                r[f"{k}_finest_dx"] = fin["dx"] if fin else None
        have = [r for r in rows if r["gauge_plateau"] is not None and r["force_plateau"] is not None
                and r["status"] == "completed"]
        if have:
            fin = have[-1]
            conv = {"gauge": fin["gauge_plateau"], "force": fin["force_plateau"],
                    "dx": fin["dx"], "run": fin["run"]}
    return rows, conv


def q_coupling(P: dict) -> list:
    rows = []
    coupling_of = {name: c for c, name in P["cpl"].items()}
    for name, r, s, ser, t_end, t_nom in _sabo_runs(P, P["cpl"].values()):
        c = coupling_of[name]
        win = (0.5 * t_nom, t_nom)
        f = measures(ser["tf"], ser["force"], win)
        g = measures(ser["tp"], ser["gauge"], win)
        v = s.get("one_way_verdict") or {}
        cs = s.get("coupling_summary") or {}
        ux = ser.get("ux")
        rows.append(dict(run=name, coupling=c, status=s["status"], error=s.get("error"),
                         t_reached=t_end, steps=s["steps"], particles=initial_particles(s)[0],
                         wall_time_s=s["wall_time_s"], load_avg=r.meta.get("load_avg_1min_at_start"),
                         iterations_mean=s.get("coupling_iterations_mean"),
                         iterations_max=s.get("coupling_iterations_max"),
                         unconverged_windows=cs.get("unconverged_windows"),
                         peak_force=s.get("peak_force"), peak_force_avg=s.get("peak_force_avg"),
                         peak_gauge_avg=s.get("peak_gauge_pressure_avg"),
                         force_noise=s.get("force_noise_rms"), gauge_noise=s.get("gauge_noise_rms"),
                         force_late_mean=f["plateau"], gauge_late_mean=g["plateau"],
                         late_window=f"[{win[0]:g}, {win[1]:g}] s",
                         peak_displacement=s.get("peak_displacement"),
                         peak_tip_displacement=s.get("peak_tip_displacement"),
                         peak_tip_ux=float(np.nanmax(np.abs(ux))) if ux is not None and ux.size else None,
                         peak_interface_velocity=s.get("peak_interface_velocity"),
                         one_way_ok=v.get("one_way_ok"),
                         disp_over_dx=v.get("peak_displacement_over_dx"),
                         vel_over_flow=v.get("peak_velocity_over_flow_speed"),
                         added_mass_ratio=v.get("added_mass_ratio"), verdict=v.get("text")))
    return rows


# -- the figures ---------------------------------------------------------------------------------

def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _ylim(ax, series, lo=None):
    """Limits from the running means (the raw spikes clipped, said in the caption)."""
    top = max((np.nanmax(m) for m in series if np.isfinite(m).any()), default=1.0)
    bot = min((np.nanmin(m) for m in series if np.isfinite(m).any()), default=0.0)
    ax.set_ylim(min(0.0, bot) if lo is None else lo, 1.5 * top)


def _mark_end(ax, run: Run, label, k, scale):
    """A dotted line where a run stopped early (diverged)."""
    s = run.summary
    if s["status"] != "completed":
        ax.axvline(scale * s["t_end"], color=f"C{k}", ls=":", lw=1.2,
                   label=f"{label} {s['status']} at t = {s['t_end']:.3g} s")


def fig_oscillation(P, path_sabo, path_lob):
    plt = _plt()
    runs = P["runs"]
    sab = {m: runs[n] for m, n in P["osc"].items()}
    done = []
    if all(r.summary for r in sab.values()):
        fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for ax, (sig, tk, lab, sc) in zip(axes, (("gauge", "tp", "5 cm gauge [kPa]", 1e-3),
                                                 ("force", "tf", "plate |F| [kN/m]", 1e-3))):
            means = []
            for k, m in enumerate(("seed", "default")):
                s = sabo_series(sab[m])
                t, y = s[tk], s[sig] * sc
                mm = signals.running_mean(t, y, WINDOW, centred=True)
                means.append(mm)
                ax.plot(t, y, color=f"C{k}", lw=0.4, alpha=0.3)
                ax.plot(t, mm, color=f"C{k}", lw=1.2,
                        label=f"{m} ({sab[m].summary['status']}), 10 ms mean; light: raw")
                _mark_end(ax, sab[m], m, k, 1.0)
            ax.axvspan(*P["sabo_window"], color="C2", alpha=0.08, lw=0)
            ax.set_xlim(0.0, P["t_sabo"])
            _ylim(ax, means)
            ax.set_ylabel(lab)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper right")
        axes[0].set_title("sabo scene, dx = 1 cm, one-way: the seed's method against the default "
                          "(shaded: the plateau window)", fontsize=9)
        axes[-1].set_xlabel("t [s]")
        save_figure(fig, path_sabo)
        done.append(path_sabo)
    lob = {m: runs[n] for m, n in P["lob"].items()}
    if all(r.summary for r in lob.values()):
        fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
        ts = math.sqrt(9.81 / LOBOVSKY_H)
        for ax, gauge in zip(axes, LOBOVSKY_GAUGES):
            means = []
            for k, m in enumerate(("seed", "default")):
                s = read_csv(lob[m].dir / "probes.csv")
                t, y = s["t"], s[gauge] * 1e-3
                mm = signals.running_mean(t, y, WINDOW, centred=True)
                means.append(mm)
                ax.plot(t * ts, y, color=f"C{k}", lw=0.4, alpha=0.3)
                ax.plot(t * ts, mm, color=f"C{k}", lw=1.2,
                        label=f"{m} ({lob[m].summary['status']}), 10 ms mean; light: raw")
                _mark_end(ax, lob[m], m, k, ts)
            ax.axvspan(*LOBOVSKY_PLATEAU_T, color="C2", alpha=0.08, lw=0)
            ax.set_xlim(0.0, ts * max(r.summary["t_end"] for r in lob.values()))
            _ylim(ax, means)
            ax.set_ylabel(f"{gauge} [kPa]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper right")
        axes[0].set_title(f"Lobovsky dam break, dx = H/{P['lob_n']}: the seed's method against "
                          "the default (shaded: the plateau window)", fontsize=9)
        axes[-1].set_xlabel("t sqrt(g/H)")
        save_figure(fig, path_lob)
        done.append(path_lob)
    return done


def fig_diagnosis(P, path):
    """The Lobovsky sensors P1 and P3 to T_DIAG: the default and each completed variant."""
    runs = P["runs"]
    ref = runs[P["lob"]["default"]]
    got = [(f"default, but {k} = {v}", runs[n]) for k, (n, v) in P["diag_d"].items()
           if runs[n].summary and runs[n].summary["status"] == "completed"]
    got += [(f"seed, but {k}", runs[n]) for k, (n, v) in P["diag"].items()
            if runs[n].summary and runs[n].summary["status"] == "completed"]
    if not ref.summary or not got:
        return []
    plt = _plt()
    ts = math.sqrt(9.81 / LOBOVSKY_H)
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for ax, gauge in zip(axes, ("P1", "P3")):
        for k, (lab, r) in enumerate([("default", ref)] + got):
            s = read_csv(r.dir / "probes.csv")
            sel = s["t"] <= T_DIAG + T_TOL
            t, y = s["t"][sel], s[gauge][sel] * 1e-3
            ax.plot(t * ts, y, color=f"C{k}", lw=0.4, alpha=0.25)
            ax.plot(t * ts, signals.running_mean(t, y, WINDOW, centred=True), color=f"C{k}",
                    lw=1.1, label=f"{lab}, 10 ms mean; light: raw")
        ax.set_ylabel(f"{gauge} [kPa]")
        ax.set_ylim(-2, 40)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_xlim(2.2, T_DIAG * ts)
    axes[0].set_title(f"Lobovsky, dx = H/{P['lob_n']}: the default and the variants that complete "
                      "(one setting of the seed's method each)", fontsize=9)
    axes[-1].set_xlabel("t sqrt(g/H)")
    save_figure(fig, path)
    return [path]


def fig_density(rows, path):
    if len(rows) < 2:
        return []
    plt = _plt()
    dx = np.array([1e3 * r["dx"] for r in rows])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, (sig, lab, sc) in zip(axes, (("gauge", "5 cm gauge [kPa]", 1e-3),
                                         ("force", "plate |F| [kN/m]", 1e-3))):
        for k, (key, txt) in enumerate((("peak_avg", "peak of the 10 ms mean"),
                                        ("plateau", "plateau (last second)"))):
            y = np.array([np.nan if r[f"{sig}_{key}"] is None else sc * r[f"{sig}_{key}"]
                          for r in rows])
            ax.plot(dx, y, "o-", color=f"C{k}", label=txt)
        y = np.array([np.nan if r[f"{sig}_noise"] is None else sc * r[f"{sig}_noise"] for r in rows])
        ax.plot(dx, y, "s--", color="C3", label="noise (rms)")
        ax.set_xscale("log")
        ax.set_xticks(dx)
        ax.set_xticklabels([f"{v:g}" for v in dx])
        ax.minorticks_off()
        ax.invert_xaxis()
        ax.set_xlabel("dx [mm]")
        ax.set_ylabel(lab)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"sabo scene, default method, h = {DENSITY_H_FACTOR:g} dx, one-way: against the "
                 "particle spacing", fontsize=10)
    save_figure(fig, path)
    return [path]


def fig_coupling(P, path):
    runs = {c: P["runs"][n] for c, n in P["cpl"].items()}
    runs = {c: r for c, r in runs.items() if r.summary}
    if not runs:
        return []
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    means = []
    for k, (c, r) in enumerate(runs.items()):
        s = sabo_series(r)
        mm = signals.running_mean(s["tf"], s["force"] * 1e-3, WINDOW, centred=True)
        means.append(mm)
        axes[0].plot(s["tf"], s["force"] * 1e-3, color=f"C{k}", lw=0.4, alpha=0.3)
        axes[0].plot(s["tf"], mm, color=f"C{k}", lw=1.0, label=f"{c}, 10 ms mean; light: raw")
        if "ux" in s:
            axes[1].plot(s["tu"], 1e3 * s["ux"], color=f"C{k}", lw=0.9, label=c)
    _ylim(axes[0], means)
    axes[0].set_ylabel("plate |F| [kN/m]")
    axes[1].set_ylabel("crest ux [mm]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_title("sabo plate, dx = 1 cm, default method: one-way against two-way implicit",
                      fontsize=9)
    save_figure(fig, path)
    return [path]


# -- the tables and the page ---------------------------------------------------------------------

def write_csv(path: Path, rows: list, argv) -> None:
    if not rows:
        return
    cols = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    with open(path, "w", newline="") as f:
        f.write(f"# scripts/seed_questions.py {' '.join(argv)} ({datetime.date.today()})\n")
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(k) is None else (f"{r[k]:.6g}" if isinstance(r[k], float)
                                                      else r[k]) for k in cols])


def f(v, fmt="{:.3g}", scale=1.0):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return fmt.format(scale * v)


def pct(v):
    return "-" if v is None or not math.isfinite(v) else f"{100 * v:+.1f} %"






def _status(r: Run) -> str:
    s = r.summary
    if s is None:
        return "not run" if not r.meta else f"no summary (exit {r.meta.get('exit_code')}, see run.log)"
    if s["status"] == "completed":
        return "completed"
    err = (s.get("error") or "").replace("|", "/")
    return f"**{s['status']}** at t = {s['t_end']:.4g} s: {err}"


def _plateau_cell(r: dict) -> str:
    if r["gauge_plateau"] is not None:
        return r["window"]
    return f"none (run to t = {r['t_reached']:.3g} s)"


def write_page(path: Path, P: dict, osc: list, dens: list, conv, cpl: list, diag: list,
               lob_ref_text: str, figs: dict, argv) -> None:
    rel = lambda p: os.path.relpath(p, path.parent)  # noqa: E731
    today = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    runs = P["runs"]
    L = ["# The seed paper's three closing questions, measured" + (" (quick version)" if P["quick"] else ""),
         "",
         f"Generated by `.venv/bin/python scripts/seed_questions.py {' '.join(argv)}` on {today}, "
         f"{machine()}; code: {code_state()}. Do not edit by hand: rerun the script. Definitions, "
         "what each table shows and the discussion: "
         "[docs/method/seed_questions.md](../method/seed_questions.md).",
         "",
         f"Measures: **noise** = RMS of the series minus its centred {1e3 * WINDOW:g} ms running "
         "mean, from its first wetting on (`fluid.signals.noise_rms`); **peak** = the maximum "
         f"of the trailing {1e3 * WINDOW:g} ms running mean (the summaries' `*_avg`); **plateau** = "
         f"the time-weighted mean of the centred {1e3 * WINDOW:g} ms running mean over the window "
         "named in the table. Force: |F| of the plate's meter, N/m per unit width. The machine "
         "was shared with other developers' runs: wall times are as measured under that load "
         "(the 1-minute load average at each run's start is given).",
         ""]
    ctx = SimpleNamespace(P=P, runs=runs, rel=rel, osc=osc, conv=conv, lob_ref_text=lob_ref_text,
                          figs=figs, diag=diag, dens=dens, cpl=cpl)
    for section in (_page_oscillation, _page_density, _page_coupling, _page_runs):
        L += section(ctx)
    path.write_text("\n".join(L))


def _changes(new: dict, ref: dict, measures) -> list[str]:
    """"NAME +x.x %" of ``new`` against ``ref`` for each (key, NAME) of ``measures`` both have."""
    return [f"{txt} {pct(new[k] / ref[k] - 1.0)}" for k, txt in measures
            if new.get(k) is not None and ref.get(k)]


def _section_head(title: str, items: list[str]) -> list[str]:
    """A section's title and its runs as a list."""
    return [title, ""] + [f"- {it}" for it in items] + [""]


def _page_oscillation(ctx) -> list[str]:
    """Question 1: the oscillation tables and figures, and the diagnosis."""
    P, runs, rel, osc, conv, lob_ref_text, figs, diag = (
        ctx.P, ctx.runs, ctx.rel, ctx.osc, ctx.conv, ctx.lob_ref_text, ctx.figs, ctx.diag)
    L = []
    L += ["## 1. The pressure oscillation: the seed's method against the default", ""]
    for scene, head in (("sabo", f"Sabo scene, dx = 1 cm, one-way, adaptive dt, to t = {P['t_sabo']:g} s"),
                        ("lobovsky", f"Lobovsky dam break, dx = H/{P['lob_n']}, adaptive dt")):
        rr = [r for r in osc if r["scene"] == scene]
        names = P["osc"] if scene == "sabo" else P["lob"]
        L += [f"### {head}", ""]
        for m in ("seed", "default"):
            L.append(f"- {m}: `{runs[names[m]].name}`: {_status(runs[names[m]])}")
        L.append("")
        if not rr:
            L += ["(not run yet)", ""]
            continue
        L += [f"Common window for the noise ratio: from each series' first wetting to t = "
              f"{rr[0]['t_common']:.4g} s. Plateau window: {rr[0]['window']}.", "",
              f"| signal | method | first wet [s] | noise, whole run | noise, common window | "
              f"seed/default noise | peak raw | peak 10 ms | plateau | plateau vs converged | "
              f"targets (noise ratio >= {NOISE_RATIO_TARGET:g}, plateau within "
              f"{100 * PLATEAU_TARGET:g} %) |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rr:
            sc = 1e-3
            u = "kPa" if r["unit"] == "Pa" else "kN/m"
            tgt = ""
            if r["method"] == "default":
                q = r["noise_ratio_seed_over_default"]
                tgt = ("noise " + ("ok" if q is not None and q >= NOISE_RATIO_TARGET else "MISSED")
                       if q is not None else "noise -")
                e = r["plateau_vs_converged"]
                tgt += ", plateau " + ("-" if e is None else ("ok" if abs(e) <= PLATEAU_TARGET
                                                              else "MISSED"))
            L.append(f"| {r['signal']} [{u}] | {r['method']} | {f(r['first_wet'], '{:.4f}')} | "
                     f"{f(r['noise'], scale=sc)} | {f(r['noise_common'], scale=sc)} | "
                     f"{f(r['noise_ratio_seed_over_default'], '{:.2f}')} | "
                     f"{f(r['peak_raw'], scale=sc)} | {f(r['peak_avg'], scale=sc)} | "
                     f"{f(r['plateau'], scale=sc)} | {pct(r['plateau_vs_converged'])} | {tgt} |")
        L.append("")
        if scene == "sabo":
            L.append("Converged value: " + (
                f"the plateau of the dx = {_mm(conv['dx'])} run of question 2 (`{conv['run']}`): "
                f"gauge {f(conv['gauge'], scale=1e-3)} kPa, force {f(conv['force'], scale=1e-3)} kN/m."
                if conv else "not available (question 2's finest run over the same window is "
                "missing)."))
        else:
            L.append("Converged value: " + (
                f"the plateau of {lob_ref_text}." if lob_ref_text else
                "no finer Lobovsky run is available (`-`)."))
        L.append("")
    for k in ("osc_sabo", "osc_lob"):
        if k in figs:
            L += [f"![{k}]({rel(figs[k])})", ""]
    L += ["Figures: raw series light, the centred 10 ms running means bold; the y range is set "
          "by the running means (raw spikes above it are clipped).", ""]
    return L + _page_diagnosis(P, diag, figs, rel)


def _page_diagnosis(P, diag, figs, rel) -> list[str]:
    """Question 1's diagnosis: the seed's settings one at a time (Lobovsky)."""
    L = []
    L += [f"### Why the seed's method diverges: one setting at a time "
          f"(Lobovsky, dx = H/{P['lob_n']}, to t = {T_DIAG:g} s)", "",
          "`seed, but KEY (VALUE)`: the seed's method with KEY set back to the default's VALUE; "
          "`default, but KEY (VALUE)`: the default with the seed's VALUE of KEY (the six keys of "
          "`fluid.config.SEED_METHOD`).", ""]
    if diag:
        L += ["Noise: each sensor's over the common window (its first wetting to the run's end, "
              "20 ms before it where the run diverged, at most t = "
              f"{T_DIAG:g} s), in kPa, and in parentheses against the default method's over the "
              "same window (`-`: a run that diverged before the default's sensor was wet).",
              "",
              "| variant (value) | status | t reached [s] | steps | "
              + " | ".join(f"{g} noise (x default)" for g in LOBOVSKY_GAUGES) + " | error |",
              "|---|---|---|---|" + "---|" * len(LOBOVSKY_GAUGES) + "---|"]
        for r in diag:
            to = f" (`{r['value']}`)" if r["value"] != "" else ""
            cells = [f"{f(r[g + '_noise'], scale=1e-3)} ({f(r[g + '_noise_ratio'], '{:.2f}')})"
                     for g in LOBOVSKY_GAUGES]
            err = (r["error"] or "").replace("|", "/")
            L.append(f"| {r['variant']}{to} | {r['status']} | {r['t_reached']:.4g} | "
                     f"{r['steps']} | " + " | ".join(cells) + f" | {err} |")
        L.append("")
        if "diagnosis" in figs:
            L += [f"![diagnosis]({rel(figs['diagnosis'])})", "",
                  "The y range is cut at 40 kPa (the raw impact spikes go beyond it).", ""]
    else:
        L += ["(not run yet)", ""]
    return L


def _page_density(ctx) -> list[str]:
    """Question 2: the density table and figure."""
    P, runs, rel, figs, dens = ctx.P, ctx.runs, ctx.rel, ctx.figs, ctx.dens
    L = _section_head(f"## 2. Denser particles (sabo scene, default method, h = {DENSITY_H_FACTOR:g} dx, one-way)",
                      [f"`{n}`: {_status(runs[n])}" for n in P["dens"]])
    if dens:
        L += ["| dx | particles at t = 0 (fluid) | steps | wall time [s] | ms/step | load avg | "
              "gauge peak 10 ms [kPa] | gauge plateau [kPa] | gauge noise [kPa] | "
              "force peak 10 ms [kN/m] | force plateau [kN/m] | force noise [kN/m] | plateau window |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in dens:
            cell = lambda k, s=1e-3: f"{f(r[k], scale=s)} ({pct(r.get(k + '_vs_finest'))})"  # noqa: E731
            L.append(f"| {_mm(r['dx'])} | {r['particles']} ({r['fluid_particles']}) | {r['steps']} | "
                     f"{f(r['wall_time_s'], '{:.0f}')} | {f(r['ms_per_step'], '{:.1f}')} | "
                     f"{f(r['load_avg'], '{:.1f}')} | {cell('gauge_peak_avg')} | {cell('gauge_plateau')} | "
                     f"{cell('gauge_noise')} | {cell('force_peak_avg')} | {cell('force_plateau')} | "
                     f"{cell('force_noise')} | {_plateau_cell(r)} |")
        L += ["", "In parentheses: the change against the finest run that has the measure "
              "(a run shorter than the plateau window has no plateau).", ""]
        if len(dens) > 1:
            L.append("Successive changes (coarser against the next finer):")
            L.append("")
            for a, b in zip(dens[:-1], dens[1:]):
                parts = _changes(a, b, (("gauge_peak_avg", "gauge peak"), ("gauge_plateau", "gauge plateau"),
                                        ("force_peak_avg", "force peak"), ("force_plateau", "force plateau")))
                L.append(f"- {_mm(a['dx'])} against {_mm(b['dx'])}: " + ", ".join(parts))
            L.append("")
    return L + _figure(figs, rel, "density", ran=bool(dens))


def _page_coupling(ctx) -> list[str]:
    """Question 3: one-way against implicit."""
    P, runs, rel, figs, cpl = ctx.P, ctx.runs, ctx.rel, ctx.figs, ctx.cpl
    L = _section_head(f"## 3. The coupling the plate needs: one-way against two-way implicit, "
                      f"{P['t_cpl']:g} s",
                      [f"{c}: `{n}`: {_status(runs[n])}" for c, n in P["cpl"].items()])
    if cpl:
        L += ["| coupling | steps | wall time [s] | load avg | sub-iterations (mean, max) | "
              "unconverged windows | peak force raw [kN/m] | peak force 10 ms [kN/m] | "
              "peak gauge 10 ms [kPa] | late mean force [N/m] | peak displacement [mm] | "
              "peak crest ux [mm] | peak interface velocity [m/s] | verdict: one-way ok, disp/dx, "
              "v/flow speed, added-mass ratio |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in cpl:
            L.append(f"| {r['coupling']} | {r['steps']} | {f(r['wall_time_s'], '{:.0f}')} | "
                     f"{f(r['load_avg'], '{:.1f}')} | {f(r['iterations_mean'], '{:.2f}')}, "
                     f"{r['iterations_max']} | {f(r['unconverged_windows'], '{}')} | "
                     f"{f(r['peak_force'], scale=1e-3)} | {f(r['peak_force_avg'], scale=1e-3)} | "
                     f"{f(r['peak_gauge_avg'], scale=1e-3)} | {f(r['force_late_mean'], '{:.0f}')} | "
                     f"{f(r['peak_displacement'], scale=1e3)} | {f(r['peak_tip_ux'], scale=1e3)} | "
                     f"{f(r['peak_interface_velocity'])} | {r['one_way_ok']}, "
                     f"{f(r['disp_over_dx'])}, {f(r['vel_over_flow'])}, {f(r['added_mass_ratio'])} |")
        L += ["", f"Late mean: the plateau measure over the run's second half ({cpl[0]['late_window']})."]
        by = {r["coupling"]: r for r in cpl}
        if "one-way" in by and "implicit" in by:
            a, b = by["one-way"], by["implicit"]
            diffs = _changes(b, a, (("peak_force", "peak force (raw)"), ("peak_force_avg", "peak force (10 ms)"),
                                    ("peak_gauge_avg", "peak gauge (10 ms)"), ("force_late_mean", "late mean force"),
                                    ("peak_displacement", "peak displacement"), ("peak_tip_ux", "peak crest ux")))
            short = [r for r in (a, b) if r["status"] != "completed"]
            L += ["", "Implicit against one-way: " + ", ".join(diffs) + "." + "".join(
                f" (The {r['coupling']} run stopped at t = {r['t_reached']:.3g} s ({r['status']}): "
                f"its peaks are those of its first {r['t_reached']:.3g} s, which hold the impact.)"
                for r in short)]
            if a.get("wall_time_s") and b.get("wall_time_s") and a["t_reached"] and b["t_reached"]:
                L[-1] += (f" Cost per simulated second: "
                          f"{(b['wall_time_s'] / b['t_reached']) / (a['wall_time_s'] / a['t_reached']):.2f}x "
                          f"the one-way run's (the runs shared the machine with other runs: not a benchmark).")
        for r in cpl:
            if r.get("verdict"):
                L += ["", f"The {r['coupling']} run's `one_way_verdict`: \"{r['verdict']}\""]
        L.append("")
    return L + _figure(figs, rel, "coupling", ran=bool(cpl))


def _figure(figs, rel, key, ran: bool) -> list[str]:
    """A section's figure (when drawn), or its "not run yet"."""
    if not ran:
        return ["(not run yet)", ""]
    return [f"![{key}]({rel(figs[key])})", ""] if key in figs else []


def _page_runs(ctx) -> list[str]:
    """Every run with its command."""
    runs = ctx.runs
    L = []
    L += ["## The runs", "",
          "| run | status | steps | particles (t = 0) | wall time [s] | started | load avg | command |",
          "|---|---|---|---|---|---|---|---|"]
    for r in runs.values():
        s = r.summary or {}
        L.append(f"| `{r.name}` | {s.get('status', 'not run')} | {s.get('steps', '-')} | "
                 f"{initial_particles(s)[0] if s else '-'} | {f(s.get('wall_time_s'), '{:.0f}')} | "
                 f"{r.meta.get('started', '-')} | {f(r.meta.get('load_avg_1min_at_start'), '{:.1f}')} | "
                 f"`{r.meta.get('command', ' '.join(r.command()))}` |")
    L.append("")
    return L


# -- main ----------------------------------------------------------------------------------------

def measure_dirs(dirs: list, window) -> int:
    """``--measure``: question 2's measures (10 ms peaks, plateau over ``window``, noise) of any
    sabo run folders, as CSV on stdout."""
    cols = ["run", "status", "t_reached", "gauge_peak_avg", "gauge_plateau", "gauge_noise",
            "force_peak_avg", "force_plateau", "force_noise"]
    print(",".join(cols))
    for d in dirs:
        r = Run(d.name, "sabo_dam", [], dir=d)
        r.summary = json.loads((d / "summary.json").read_text())
        ser = sabo_series(r)
        g = measures(ser["tp"], ser["gauge"], window)
        f_ = measures(ser["tf"], ser["force"], window)
        row = [str(d), r.summary["status"], r.summary["t_end"], g["peak_avg"], g["plateau"],
               g["noise"], f_["peak_avg"], f_["plateau"], f_["noise"]]
        print(",".join("" if v is None else (f"{v:.6g}" if isinstance(v, float) else str(v))
                       for v in row))
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", choices=QUESTIONS, default=None,
                   help="run only this question's missing runs (the page uses every run there)")
    p.add_argument("--out", default="results/validate/seed")
    p.add_argument("--doc", default=None,
                   help="the generated page (default docs/validation/seed_questions.md; quick: "
                        "OUT/quick/seed_questions.md)")
    p.add_argument("--quick", action="store_true", help="a short version (see the docstring)")
    p.add_argument("--rerun", action="store_true", help="run again where a summary exists")
    p.add_argument("--finest-t-end", type=float, default=None,
                   help="question 2: a shorter t_end for the finest dx (if 2.3 s cannot finish)")
    p.add_argument("--no-run", action="store_true", help="run nothing: tables from what exists")
    p.add_argument("--measure", nargs="+", metavar="DIR", default=None,
                   help="print question 2's measures of these sabo run folders; run nothing")
    a = p.parse_args(argv)
    if a.measure:
        return measure_dirs([Path(d) for d in a.measure], plan(a.quick, None)["sabo_window"])
    out = Path(a.out)
    out = out if out.is_absolute() else ROOT / out
    if a.quick:
        out = out / "quick"
    out.mkdir(parents=True, exist_ok=True)
    if a.doc:
        doc = Path(a.doc) if Path(a.doc).is_absolute() else ROOT / a.doc
        img = doc.parent
    elif a.quick:
        doc, img = out / "seed_questions.md", out
    else:
        doc, img = ROOT / "docs" / "validation" / "seed_questions.md", ROOT / "docs" / "img"
    doc.parent.mkdir(parents=True, exist_ok=True)
    img.mkdir(parents=True, exist_ok=True)

    P = plan(a.quick, a.finest_t_end)
    order = {"oscillation": 0, "coupling": 1, "density": 2}    # the brief's order of work
    todo = sorted(P["runs"].values(),
                  key=lambda r: (min(order[q] for q in r.questions), "dx2.5mm" in r.name))
    for r in todo:
        r.dir = out / r.name
    for r in todo:
        may = not a.no_run and (a.only is None or a.only in r.questions)
        ensure(r, a.rerun, may)

    dens, conv = q_density(P)
    lob_ref, lob_ref_text = lobovsky_reference(P)
    osc = q_oscillation(P, conv, lob_ref)
    cpl = q_coupling(P)
    diag = q_diagnose(P)
    write_csv(out / "oscillation.csv", osc, argv)
    write_csv(out / "diagnosis.csv", diag, argv)
    write_csv(out / "density.csv", dens, argv)
    write_csv(out / "coupling.csv", cpl, argv)
    write_csv(out / "runs.csv", [dict(run=r.name, status=(r.summary or {}).get("status"),
                                      error=(r.summary or {}).get("error"),
                                      steps=(r.summary or {}).get("steps"),
                                      particles=(initial_particles(r.summary)[0]
                                                 if r.summary else None),
                                      wall_time_s=(r.summary or {}).get("wall_time_s"),
                                      **r.meta) for r in P["runs"].values()], argv)
    figs = {}
    got = fig_oscillation(P, img / "seed_oscillation_sabo.png", img / "seed_oscillation_lobovsky.png")
    for pth in got:
        figs["osc_sabo" if "sabo" in pth.name else "osc_lob"] = pth
    for pth in fig_diagnosis(P, img / "seed_diagnosis.png"):
        figs["diagnosis"] = pth
    for pth in fig_density(dens, img / "seed_density.png"):
        figs["density"] = pth
    for pth in fig_coupling(P, img / "seed_coupling.png"):
        figs["coupling"] = pth
    write_page(doc, P, osc, dens, conv, cpl, diag, lob_ref_text, figs, argv)
    print(f"wrote {doc} and the tables under {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
