"""scripts/validation_report.py: the README's numbers come from the validation runs' files."""
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
import validation_report as vr  # noqa: E402


def test_summary_rows_read_the_runs_and_mark_what_did_not_run(tmp_path):
    (tmp_path / "hydrostatic").mkdir()
    (tmp_path / "hydrostatic" / "summary.json").write_text(json.dumps({"bed_pressure_rel_error": 0.0037}))
    (tmp_path / "gate").mkdir()
    (tmp_path / "gate" / "summary.json").write_text(json.dumps(
        {"experiment_rms_ux": 0.18, "experiment_rms_uy": 0.28, "experiment_peak_ux_error": -0.08}))
    (tmp_path / "stability").mkdir()
    (tmp_path / "stability" / "gate_matrix.csv").write_text(
        "# x\ncase,group,settings,status,t_end,reason\na,g,,completed,0.4,\nb,g,,refused,0,why\n"
        "c,g,,diverged,0.1,what\n")
    (tmp_path / "soak").mkdir()
    (tmp_path / "soak" / "summary.json").write_text(json.dumps(
        {"t_end": 20.0, "rss_growth_time_loop": 0.041, "rss_growth": 0.13, "same_answers": True}))
    rows = {r[0]: r[1] for r in vr.summary_rows(tmp_path)}
    assert rows["soak: the sabo scene two-way to 20 s, restarted midway: RSS growth after 1 s, "
                "time loop · with the end-of-run pictures · same answers"] == "+4.1 % · +13.0 % · yes"
    assert rows["still water: bed pressure against rho g H"] == "+0.4 %"
    assert rows["elastic gate against Antoci et al. (2007): RMS |ux| · RMS |uy| · peak |ux|"] == \
        "18.0 % · 28.0 % · -8.0 %"
    assert rows["stability matrix, elastic gate: completed · refused before the run · stopped"] == "1 · 1 · 1 of 3"
    assert rows["Martin & Moyce surge front, a/20 (RMS of Z)"] == "not run"


def test_seed_rows_say_where_the_seed_method_stopped_and_what_was_not_run(tmp_path):
    d = tmp_path / "seed"
    d.mkdir()
    (d / "oscillation.csv").write_text(
        "# x\nscene,signal,method,status,t_reached,noise,plateau_vs_converged,noise_ratio_seed_over_default\n"
        "sabo,gauge_5cm,seed,diverged,0.0703,,,\n"
        "sabo,gauge_5cm,default,completed,2.3,604.5,0,\n"
        "lobovsky,P1,seed,completed,1.3,9000,0.5,6.5\n"
        "lobovsky,P1,default,completed,1.3,1380,-0.04,6.5\n")
    (d / "diagnosis.csv").write_text(
        "# x\nbase,variant,status,P1_noise_ratio\n"
        "default,\"default, but divergence\",diverged,\n"
        "default,\"default, but laplacian\",completed,13.7\n"
        "default,\"default, but density_relaxation\",completed,17.4\n")
    r = vr.seed_rows(tmp_path)
    assert r[0][1].startswith("the seed's method diverged at t = 0.070 s")
    assert "no finer run to converge against" in r[0][1]            # its own reference
    assert r[1][1].startswith("seed/default noise 6.5x") and "plateau -4.0 %" in r[1][1]
    assert "the default diverges with the seed's divergence" in r[2][1]
    assert "noisiest: density_relaxation (17.4x" in r[2][1]
    assert r[3][1] == "not run" and r[4][1] == "not run"


def test_density_row_lists_each_dx_and_says_which_has_no_plateau():
    den = [dict(dx="0.01", h_factor="1.6", status="completed", t_reached="2.3", gauge_peak_avg="36700",
                gauge_plateau="3078", force_peak_avg="4679", force_plateau="632.4", wall_time_s="94"),
           dict(dx="0.005", h_factor="1.6", status="completed", t_reached="2.3", gauge_peak_avg="40300",
                gauge_plateau="3046", force_peak_avg="9153", force_plateau="625.1", wall_time_s="430"),
           dict(dx="0.0025", h_factor="1.6", status="completed", t_reached="1.3", gauge_peak_avg="41000",
                gauge_plateau="", force_peak_avg="9000", force_plateau="", wall_time_s="2000")]
    head, said = vr.density_row(den)
    assert said.startswith("dx = 10, 5, 2.5 mm (h = 1.6 dx): gauge peak (10 ms) 36.7 / 40.3 / 41.0 kPa")
    assert "plateau 3.08 / 3.05 / - kPa" in said and "plateau 0.632 / 0.625 / - kN/m" in said
    assert said.endswith("2.5 mm run to 1.3 s (no plateau)")
    den[2].update(status="terminated", peaks_count="True")
    assert vr.density_row(den)[1].endswith("2.5 mm run to 1.3 s (stopped: its peaks, no plateau)")
    den[2]["peaks_count"] = "False"
    assert "2.5 mm" not in vr.density_row(den)[1].split(":")[0]
    den[1]["status"] = "diverged"
    assert vr.density_row(den)[1].endswith("2 of the 3 resolutions not run")


def test_a_bar_inside_a_cell_does_not_split_the_table():
    t = vr.table(["check", "result"], [["RMS |ux|", "1 %"]])
    assert t.splitlines()[2] == "| RMS \\|ux\\| | 1 % |"
