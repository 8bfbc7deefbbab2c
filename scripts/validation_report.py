"""Write ``docs/validation.md`` and the README's validation summary from ``make validate``'s
results: every number there typed by this program, with the date and the machine.

    .venv/bin/python scripts/validation_report.py [--results results/validate] [--no-readme]

Reads the summaries and CSV files the validation runs leave under ``--results`` (a check whose
run is missing is listed as not run) and rewrites the block between the markers
``<!-- validation:begin -->`` and ``<!-- validation:end -->`` of README.md.
"""
from __future__ import annotations

import argparse
import csv
import datetime
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BEGIN, END = "<!-- validation:begin -->", "<!-- validation:end -->"
SCENES_BEGIN, SCENES_END = "<!-- scenes:begin -->", "<!-- scenes:end -->"
SEED_BEGIN, SEED_END = "<!-- seed:begin -->", "<!-- seed:end -->"


def scenes_rows(R: Path) -> list[list[str]]:
    """(command, what it shows, how long it took in the validation run) for the README."""
    def took(d: Path, what="") -> str:
        s = summary(d)
        if not s or s.get("wall_time_s") is None:
            return "not run"
        return f"{float(s['wall_time_s']):.0f} s{what}"
    pr = [r for r in rows(R / "pressure" / "pressure_validation.csv")
          if r.get("preset") == "lobovsky" and r.get("resolution") == "60"]
    lob = f"{float(pr[0]['wall_time_s']):.0f} s (H/60)" if pr else "not run"
    return [
        ["`python -m workflows.hydrostatic`", "still water in a tank: bed pressure and wall force against rho g H",
         took(R / "hydrostatic")],
        ["`python -m workflows.dam_break --preset martin-moyce`", "a collapsing column: the surge front against Martin & Moyce (1952)",
         took(R / "martin_moyce_a20", " (a/20)")],
        ["`python -m workflows.dam_break --preset lobovsky`", "a dam break on a wall: pressures against Lobovsky et al. (2014)", lob],
        ["`python -m workflows.cantilever --mode static`", "a clamped beam against beam theory (also `--mode free`, `convergence`)",
         took(R / "cantilever_static")],
        ["`python -m workflows.elastic_gate`", "a rubber gate bent by a water column, two-way FSI, against Antoci et al. (2007)",
         took(R / "gate")],
        ["`python -m workflows.sabo_dam`", "the seed's surge on an elastic check-dam plate (one-way; `--coupling implicit`, `--t-end 20`)",
         took(R / "stability" / "sabo" / "defaults", " (1 s)")],
    ]


sys.path.insert(0, str(ROOT))
from workflows.output import machine  # noqa: E402


def summary(d: Path) -> dict | None:
    try:
        return json.loads((d / "summary.json").read_text())
    except (OSError, ValueError):
        return None


def rows(path: Path) -> list[dict]:
    try:
        with open(path) as f:
            return list(csv.DictReader(ln for ln in f if not ln.startswith("#")))
    except OSError:
        return []


def figure(src: Path, name: str, alt: str) -> str:
    """``src`` (a picture under the results, which git does not keep) copied to docs/img/NAME;
    its Markdown link from docs/, or "" where there is none."""
    if not src.is_file():
        return ""
    dst = ROOT / "docs" / "img" / name
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(src.read_bytes())
    return f"![{alt}](img/{name})"


def pct(x, signed=True) -> str:
    if x in (None, "", "None"):
        return "-"
    return f"{100 * float(x):+.1f} %" if signed else f"{100 * float(x):.1f} %"


def num(x, fmt="{:.3g}") -> str:
    return "-" if x in (None, "", "None") else fmt.format(float(x))


def subsection(title: str, *blocks: str) -> list[str]:
    """A ``### title`` section of blocks (paragraphs, tables, figures), a blank line between."""
    out = ["", f"### {title}"]
    for b in blocks:
        out += ["", b]
    return out


def csv_section(path: Path, title: str, text: str, columns, every: int = 1) -> list[str]:
    """A :func:`subsection` of one CSV's rows (every ``every``-th): ``columns`` are (header,
    cell(row)) pairs; nothing where the CSV is missing or empty."""
    rs = rows(path)
    if not rs:
        return []
    return subsection(title, text, table([h for h, _ in columns],
                                         [[cell(r) for _, cell in columns] for r in rs[::every]]))


def table(head: list[str], body: list[list[str]]) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in body]
    return "\n".join(out)


def summary_rows(R: Path) -> list[list[str]]:
    """(check, result, detail link) for the README."""
    out = []
    s = summary(R / "hydrostatic")
    out.append(["still water: bed pressure against rho g H",
                pct(s and s.get("bed_pressure_rel_error")), "[hydrostatic](docs/validation.md#still-water)"])
    for a in ("a20", "a40"):
        s = summary(R / f"martin_moyce_{a}")
        out.append([f"Martin & Moyce surge front, a/{a[1:]} (RMS of Z)",
                    pct(s.get("front_rms_rel_error"), False) if s else "not run",
                    "[dam break](docs/validation.md#dam-break-front)"])
    pr = [r for r in rows(R / "pressure" / "pressure_validation.csv") if r.get("resolution") == "60"]
    for preset in ("lobovsky", "buchner"):
        sel = [r for r in pr if r["preset"] == preset]
        rise = max((abs(float(r["first_rise_T_error"])) for r in sel if r["first_rise_T_error"] not in ("", "None")), default=None)
        plat = max((abs(float(r["plateau_mean_error"])) for r in sel if r["plateau_mean_error"] not in ("", "None")), default=None)
        out.append([f"{preset.capitalize()} wall pressures, H/60: first rise · plateau (largest error over the sensors)",
                    f"{pct(rise, False)} · {pct(plat, False)}", "[dam break pressures](docs/validation/dam_break_pressure.md)"])
    s = summary(R / "cantilever_static")
    out.append(["cantilever tip deflection against Euler-Bernoulli",
                pct(s and s.get("tip_deflection_rel_error")), "[cantilever](docs/validation.md#cantilever)"])
    s = summary(R / "cantilever_free")
    out.append(["cantilever first frequency", pct(s and s.get("first_frequency_rel_error")),
                "[cantilever](docs/validation.md#cantilever)"])
    s = summary(R / "gate")
    out.append(["elastic gate against Antoci et al. (2007): RMS |ux| · RMS |uy| · peak |ux|",
                f"{pct(s and s.get('experiment_rms_ux'), False)} · {pct(s and s.get('experiment_rms_uy'), False)} · "
                f"{pct(s and s.get('experiment_peak_ux_error'))}", "[elastic gate](docs/validation.md#elastic-gate)"])
    for key, name in (("gate", "elastic gate"), ("sabo", "sabo dam")):
        m = rows(R / "stability" / f"{key}_matrix.csv")
        if m:
            c = {k: sum(r["status"] == k for r in m) for k in ("completed", "refused")}
            bad = len(m) - c["completed"] - c["refused"]
            out.append([f"stability matrix, {name}: completed · refused before the run · stopped",
                        f"{c['completed']} · {c['refused']} · {bad} of {len(m)}",
                        "[stability](docs/validation.md#stability-matrix)"])
    s = summary(R / "soak")
    if s:
        loop = s.get("rss_growth_time_loop")
        out.append([f"soak: the sabo scene two-way to {num(s.get('t_end'), '{:g}')} s, restarted midway: "
                    "RSS growth after 1 s, time loop · with the end-of-run pictures · same answers",
                    f"{pct(loop) if loop is not None else 'not measured'} · {pct(s.get('rss_growth'))} · "
                    f"{'yes' if s.get('same_answers') else 'no'}",
                    "[soak](docs/validation.md#soak-run)"])
    return out


def seed_rows(R: Path) -> list[list[str]]:
    """(question, what was measured) for the README, from scripts/seed_questions.py's CSVs."""
    out = []
    osc = rows(R / "seed" / "oscillation.csv")
    for scene, name, sig in (("sabo", "sabo scene, dx = 1 cm", "gauge_5cm"),
                             ("lobovsky", "Lobovsky, H/60", "P1")):
        sel = {r["method"]: r for r in osc if r["scene"] == scene and r["signal"] == sig}
        seed_, dflt = sel.get("seed"), sel.get("default")
        if not (seed_ and dflt):
            out.append([f"1. pressure oscillation, {name}", "not run"])
            continue
        if seed_["status"] == "completed":
            said = f"seed/default noise {num(dflt.get('noise_ratio_seed_over_default'), '{:.1f}')}x"
        else:
            said = f"the seed's method {seed_['status']} at t = {num(seed_['t_reached'], '{:.3f}')} s"
        conv = dflt.get("plateau_vs_converged")
        conv = ("no finer run to converge against" if conv in ("", None) or float(conv) == 0.0
                else f"plateau {pct(conv)} from the converged value")
        out.append([f"1. pressure oscillation, {name}",
                    f"{said}; the default completes: {sig} noise {num(float(dflt['noise']) / 1e3, '{:.2f}')} kPa, {conv}"])
    dg = [r for r in rows(R / "seed" / "diagnosis.csv") if r["base"] == "default"]
    if dg:
        dead = [r["variant"].split("but ")[-1] for r in dg if r["status"] != "completed"]
        alive = [r for r in dg if r["status"] == "completed" and r.get("P1_noise_ratio") not in ("", None)]
        worst = max(alive, key=lambda r: float(r["P1_noise_ratio"]), default=None)
        out.append(["1. which of the seed's settings matter (the default with one of them)",
                    f"the default diverges with the seed's {', '.join(dead) or 'none'}"
                    + (f"; noisiest: {worst['variant'].split('but ')[-1]} ({num(worst['P1_noise_ratio'], '{:.1f}')}x the P1 noise)"
                       if worst else "")])
    out.append(density_row(rows(R / "seed" / "density.csv")))
    cp = rows(R / "seed" / "coupling.csv")
    out.append(["3. the coupling the plate needs (one-way against implicit, 20 s)",
                "; ".join(f"{r['coupling']}"
                          + ("" if r["status"] == "completed"
                             else f" ({r['status']} at t = {num(r['t_reached'], '{:.3g}')} s)")
                          + f": peak force (10 ms) {num(float(r['peak_force_avg']) / 1e3, '{:.2f}')} kN/m, "
                          f"peak displacement {num(1e3 * float(r['peak_displacement']), '{:.2f}')} mm, "
                          f"{num(r['iterations_mean'], '{:.2f}')} sub-iterations a window"
                          for r in cp) if cp else "not run"])
    return out


def density_row(den: list[dict]) -> list[str]:
    """The README's row of the seed's question 2 from density.csv (one row per dx)."""
    head = "2. denser particles (sabo, dx = 1 cm, 5 mm, 2.5 mm)"
    done = [r for r in den if r["status"] == "completed" or str(r.get("peaks_count")) == "True"]
    if not done:
        return [head, "not run"]
    h = done[0].get("h_factor")
    dxs = ", ".join(f"{num(1e3 * float(r['dx']), '{:g}')}" for r in done)

    def series(key, scale, fmt):
        return " / ".join("-" if r.get(key) in ("", None) else num(float(r[key]) * scale, fmt)
                          for r in done)
    said = (f"dx = {dxs} mm" + (f" (h = {h} dx)" if h not in ("", None) else "") + ": "
            f"gauge peak (10 ms) {series('gauge_peak_avg', 1e-3, '{:.1f}')} kPa, plateau "
            f"{series('gauge_plateau', 1e-3, '{:.2f}')} kPa; force peak "
            f"{series('force_peak_avg', 1e-3, '{:.2f}')} kN/m, plateau "
            f"{series('force_plateau', 1e-3, '{:.3f}')} kN/m; wall time "
            f"{series('wall_time_s', 1.0, '{:.0f}')} s")
    short = [r for r in done if r.get("gauge_plateau") in ("", None)]
    if short:
        said += "; " + ", ".join(f"{num(1e3 * float(r['dx']), '{:g}')} mm run to "
                                 f"{num(r['t_reached'], '{:.2g}')} s"
                                 + (" (stopped: its peaks, no plateau)" if r["status"] == "terminated"
                                    else " (no plateau)") for r in short)
    if len(done) < 3:
        said += f"; {3 - len(done)} of the 3 resolutions not run"
    return [head, said]


def gate_codes_parts(R: Path) -> list[str]:
    """The gate's runs against the published simulations, and the wetted face's pressure."""
    parts = []
    co = rows(R / "gate_study" / "codes.csv")
    if co:
        parts += subsection("Published simulations of the experiment (`scripts/gate_study.py codes`)",
                            "Each model's free end at the experiment's nine instants: RMS differences in fractions "
                            "of the measured peaks.",
                            table(["model", "RMS ux vs experiment", "RMS uy vs experiment", "peak ux [mm]",
                                   "peak time [s]", "RMS ux vs Yang et al. 2012", "RMS ux vs Antoci et al. SPH"],
                                  [[r["model"], pct(r["rms_ux_vs_experiment"], False), pct(r["rms_uy_vs_experiment"], False),
                                    num(1e3 * float(r["peak_ux"]), "{:.1f}"), num(r["peak_time"], "{:.3f}"),
                                    pct(r["rms_ux_vs_yang2012"], False), pct(r["rms_ux_vs_antoci_sph"], False)] for r in co]))
    parts += csv_section(
        R / "gate_study" / "tlsph_bending.csv",
        "An SPH gate's bending stiffness (`scripts/tlsph_bending.py`)",
        "A total-Lagrangian SPH cantilever of the gate's size under a small uniform load: "
        "its free end against Euler-Bernoulli (above 1: softer).",
        [("particles through 5 mm", lambda r: r["particles_through_thickness"]),
         ("h / dp", lambda r: r["h_over_dp"]),
         ("dp [mm]", lambda r: num(1e3 * float(r["dp"]), "{:.3f}")),
         ("free end / Euler-Bernoulli", lambda r: num(r["ratio"], "{:.2f}"))])
    for f in sorted((R / "gate_study").glob("face_*.csv")):
        fr = rows(f)
        if fr:
            parts += subsection(f"The wetted face's pressure (`scripts/gate_study.py face`, {f.stem[5:]})",
                                "Mean pressure next to the face over rho g (eta - y) of the surface eta at the gate.",
                                table(["t [s]", "surface at the gate [m]", "at the far wall [m]", "lowest 2 cm",
                                       "middle", "top", "whole face"],
                                      [[num(r["t"], "{:.2f}"), num(r["surface_at_gate"], "{:.4f}"),
                                        num(r["surface_at_far_wall"], "{:.4f}"), num(r["ratio_lip"], "{:.2f}"),
                                        num(r["ratio_middle"], "{:.2f}"), num(r["ratio_top"], "{:.2f}"),
                                        num(r["ratio_face"], "{:.2f}")] for r in fr[2::4]]))
    return parts


def gate_section(R: Path) -> str:
    parts = ["## Elastic gate", "",
             "Against Antoci et al. (2007) (`tests/reference/antoci_gate/free_end.csv`); the model, "
             "the sources of its values and the measurements behind them: "
             "[docs/method/elastic_gate.md](method/elastic_gate.md)."]
    s = summary(R / "gate")
    if s:
        parts += ["", f"Defaults (`python -m workflows.elastic_gate`): {s.get('status')}, "
                  f"RMS |ux| {pct(s.get('experiment_rms_ux'), False)}, RMS |uy| {pct(s.get('experiment_rms_uy'), False)} "
                  f"of the measured peaks, peak |ux| {pct(s.get('experiment_peak_ux_error'))}, its time "
                  f"{pct(s.get('experiment_peak_time_error'))}, {num(s.get('wall_time_s'), '{:.0f}')} s wall time, "
                  f"{num(s.get('coupling_iterations_mean'), '{:.2f}')} sub-iterations a window, "
                  f"escaped particles {s.get('escaped_particles')}."]
    sa = rows(R / "gate_speed_accuracy" / "gate_speed_accuracy.csv")
    if sa:
        parts += subsection("Speed and accuracy (`scripts/gate_speed_accuracy.py`)",
                            table(["study", "fluid dx [mm]", "dt [s]", "mesh size [mm]", "status", "wall time [s]",
                                   "RMS ux", "RMS uy", "peak ux", "peak time"],
                                  [[r["study"], num(1e3 * float(r["dx"]), "{:g}"), r["dt"], num(1e3 * float(r["mesh_size"]), "{:g}"),
                                    r["status"], num(r["wall_time_s"], "{:.0f}"), pct(r["experiment_rms_ux"], False),
                                    pct(r["experiment_rms_uy"], False), pct(r["experiment_peak_ux_error"]),
                                    pct(r["experiment_peak_time_error"])] for r in sa]),
                            figure(R / "gate_speed_accuracy" / "gate_speed_accuracy.png",
                                   "validation_gate_speed_accuracy.png", "error against wall time"))
    st = rows(R / "gate_study" / "static.csv")
    if st:
        parts += subsection("The structure alone (`scripts/gate_study.py static`)",
                            "The free end at rest under the hydrostatic pressure of a still level (a follower load).",
                            table(["E [MPa]", "nu", "2-D", "bending modulus [MPa]", "level [m]", "ux [mm]", "uy [mm]"],
                                  [[num(float(r["E"]) / 1e6, "{:g}"), r["nu"], r["plane"], num(float(r["bending_modulus"]) / 1e6, "{:.1f}"),
                                    r["level"], num(1e3 * float(r["ux"]), "{:.1f}"), num(1e3 * float(r["uy"]), "{:.1f}")] for r in st]))
    p3 = rows(R / "gate_study" / "plate3d.csv")
    if p3:
        parts += subsection("The 2-D hypothesis (`scripts/gate_study.py plate3d`)",
                            table(["kinematics", "model", "free end ux, mid [mm]", "free end ux, mean [mm]", "mean / plane strain"],
                                  [[r["kinematics"], r["model"], num(1e3 * float(r["ux_free_end_mid"]), "{:.2f}"),
                                    num(1e3 * float(r["ux_free_end_mean"]), "{:.2f}"), num(r["mean_over_plane_strain"], "{:.3f}")]
                                   for r in p3]))
    parts += csv_section(
        R / "gate_study" / "held.csv", "A rigid gate held open (`scripts/gate_study.py held`)",
        "The fluid's force and moment on the gate held in its static shape under the initial "
        "level, against the load that holds that shape (25 ms means).",
        [("t [s]", lambda r: r["t"]), ("Fx [N/m]", lambda r: num(r["Fx"], "{:.1f}")),
         ("of the holding force", lambda r: pct(r["Fx_over_holding"], False)),
         ("moment of the holding moment", lambda r: pct(r["moment_over_holding"], False))],
        every=2)
    parts += gate_codes_parts(R)
    di = sorted((R / "gate_study").glob("diagnose_*.csv"))
    for d in di:
        dr = rows(d)
        if dr:
            parts += ["", f"### The reservoir of a run (`scripts/gate_study.py diagnose`, {d.stem[9:]})", "",
                      table(["t [s]", "surface at the gate [m]", "outflow [m^2/s]", "outflow / (a sqrt(2 g h))",
                             "opening a [mm]", "force / hydrostatic"],
                            [[num(r["t"], "{:.2f}"), num(r["surface_at_gate"], "{:.4f}"), num(r["outflow"], "{:.2e}"),
                              num(r["outflow_over_a_sqrt2gh"], "{:.2f}"), num(1e3 * float(r["opening"]), "{:.1f}"),
                              num(r["force_ratio"], "{:.2f}")] for r in dr[2::4]])]
    return "\n".join(parts)


def stability_section(R: Path) -> str:
    parts = ["## Stability matrix", "", "`scripts/stability_matrix.py`: one setting changed at a time "
             "from the scene's defaults, and the gate's material x 2-D hypothesis x acceleration pairs. "
             "A refused case stops before the run with its reason and the setting that works."]
    for key, name in (("gate", "Elastic gate to 0.4 s"), ("sabo", "Sabo dam to 1 s")):
        m = rows(R / "stability" / f"{key}_matrix.csv")
        if not m:
            parts += ["", f"### {name}", "", "not run"]
            continue
        parts += ["", f"### {name}", "",
                  table(["group", "settings", "status", "t reached [s]", "reason", "wall time [s]",
                         "sub-iterations", "escaped"] + (["RMS ux"] if key == "gate" else []),
                        [[r["group"], r["settings"] or "the defaults", r["status"], num(r["t_end"], "{:.3f}"),
                          (r["reason"] or "")[:None if r["status"] == "diverged" else 140].replace("|", "/"),
                          num(r["wall_time_s"], "{:.0f}"),
                          num(r["iterations_mean"], "{:.2f}"), r["escaped_particles"] or "-"]
                         + ([pct(r["experiment_rms_ux"], False)] if key == "gate" else []) for r in m]),
                  "", figure(R / "stability" / f"{key}_matrix.png", f"validation_{key}_matrix.png", name)]
    return "\n".join(parts)


def other_sections(R: Path) -> str:
    parts = ["## Still water", ""]
    s = summary(R / "hydrostatic")
    parts += [f"`python -m workflows.hydrostatic --dx 0.02 --t-end 1.5`: bed pressure {pct(s and s.get('bed_pressure_rel_error'))} "
              f"against rho g H (its standard deviation in time {pct(s and s.get('bed_pressure_std_rel'), False)}), "
              f"left-wall force {pct(s and s.get('wall_force_rel_error'))} against rho g H^2/2, "
              f"particles through a wall {s and s.get('wall_leaks')}." if s else "not run"]
    parts += ["", "## Dam-break front", ""]
    body = []
    for a in ("a20", "a40"):
        s = summary(R / f"martin_moyce_{a}")
        if s:
            body.append([f"a/{a[1:]}", s.get("status"), pct(s.get("front_rms_rel_error"), False),
                         pct(s.get("front_mean_rel_error")), num(s.get("wall_time_s"), "{:.0f}")])
    parts += [table(["resolution", "status", "RMS of Z", "mean of Z", "wall time [s]"], body) if body else "not run",
              "", "Wall pressures: [docs/validation/dam_break_pressure.md](validation/dam_break_pressure.md)."]
    parts += ["", "## Cantilever", ""]
    s1, s2 = summary(R / "cantilever_static"), summary(R / "cantilever_free")
    parts += [f"Static tip deflection {pct(s1 and s1.get('tip_deflection_rel_error'))} against Euler-Bernoulli; "
              f"first frequency {pct(s2 and s2.get('first_frequency_rel_error'))}, energy drift "
              f"{num(s2 and s2.get('energy_drift_rel'), '{:.1e}')} over the free vibration."]
    s = summary(R / "soak")
    parts += ["", "## Soak run", ""]
    parts += [f"`scripts/soak.py --t-end {num(s.get('t_end'), '{:g}')}`: the sabo scene, two-way implicit, "
              f"to {num(s.get('t_end'), '{:g}')} s (the seed's scene runs 20 s), restarted once from "
              f"a checkpoint at {num(s.get('restart_t'), '{:g}')} s: {s.get('status')}; peak RSS "
              f"{num(s.get('rss_peak_mb'), '{:.0f}')} MB; resident memory after the first second "
              f"({num(s.get('rss_at_1s_mb'), '{:.0f}')} MB) grown by {pct(s.get('rss_growth_time_loop'))} "
              f"while the run advances (to {num(s.get('rss_loop_end_mb'), '{:.0f}')} MB) and by "
              f"{pct(s.get('rss_growth'))} at the peak, while it writes its pictures and summary "
              f"({num(s.get('rss_end_of_run_mb'), '{:.0f}')} MB); "
              f"the restarted run's series equal the uninterrupted run's: {s.get('same_answers')} "
              f"({s.get('same_detail', '')})." if s else "not run"]
    return "\n".join(parts)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", type=Path, default=ROOT / "results" / "validate")
    p.add_argument("--no-readme", action="store_true")
    a = p.parse_args(argv)
    R = a.results
    stamp = f"{datetime.date.today().isoformat()}, {machine()}"
    rows_ = summary_rows(R)
    doc = "\n\n".join([
        "# Validation", "",
        f"Generated by `scripts/validation_report.py` from `make validate`'s results on {stamp}. "
        "Do not edit by hand: rerun `make validate`.", "",
        table(["check", "result", "detail"], rows_), "",
        other_sections(R), gate_section(R), stability_section(R), "",
        "The seed's questions: [docs/validation/seed_questions.md](validation/seed_questions.md).", ""])
    (ROOT / "docs" / "validation.md").write_text(doc.replace("\n\n\n", "\n\n") + "\n")
    if not a.no_readme:
        readme = ROOT / "README.md"
        text = readme.read_text()
        if BEGIN in text and END in text:
            head, rest = text.split(BEGIN, 1)
            _, tail = rest.split(END, 1)
            block = (f"{BEGIN}\n_Generated by `make validate` on {stamp}._\n\n"
                     + table(["check", "result", "detail"], rows_) + f"\n{END}")
            text = head + block + tail
        if SCENES_BEGIN in text and SCENES_END in text:
            head, rest = text.split(SCENES_BEGIN, 1)
            _, tail = rest.split(SCENES_END, 1)
            text = (head + SCENES_BEGIN + "\n" + table(["command", "what it shows", "time (2 cores)"],
                                                        scenes_rows(R)) + "\n" + SCENES_END + tail)
        if SEED_BEGIN in text and SEED_END in text:
            head, rest = text.split(SEED_BEGIN, 1)
            _, tail = rest.split(SEED_END, 1)
            text = (head + SEED_BEGIN + "\n" + table(["question", "measured"], seed_rows(R))
                    + "\n\n![The seed's settings one at a time](docs/img/seed_diagnosis.png)\n"
                    + SEED_END + tail)
        readme.write_text(text)
    print(f"-> {ROOT / 'docs' / 'validation.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
