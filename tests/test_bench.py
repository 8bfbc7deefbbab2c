"""`make bench` pieces on tiny scenes (the real sizes run in `make bench`, not in the suite)."""
import json

from workflows.bench import scaling, time_scene


def test_time_scene_reports_phases():
    r = time_scene(400, 2)
    assert 300 < r["particles"] < 600 and r["steps"] == 2
    assert set(r["phases_ms_per_step"]) == {"neighbours", "predictor", "ppe_assembly", "ppe_solve", "corrector"}
    assert r["ms_per_step"] > 0 and r["particle_steps_per_s"] > 0


def test_scaling_writes_exponent_and_memory(tmp_path):
    r = scaling(tmp_path, [300, 900], 2)
    assert len(r["rows"]) == 2 and r["exponent"] is not None
    d = json.loads((tmp_path / "fluid_scaling.json").read_text())
    assert d["exponent"] == r["exponent"] and "kb_per_particle" in d
    assert (tmp_path / "fluid_scaling.csv").read_text().splitlines()[1] == \
        "particles,ms_per_step,peak_rss_mb,ppe_iterations_mean"
    assert (tmp_path / "fluid_scaling.png").is_file()
