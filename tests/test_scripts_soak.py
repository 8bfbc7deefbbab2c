"""scripts/soak.py: the memory measures from the sampled RSS."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
import soak  # noqa: E402


def test_rss_measures_tell_the_time_loop_from_the_end_of_the_run():
    # (wall, simulated t, RSS MB): warm-up, the loop growing 100 -> 104, the pictures at 20 s
    samples = [(0, 0.0, 50.0), (1, 0.5, 90.0), (2, 1.0, 100.0), (3, 10.0, 102.0),
               (4, 19.99, 104.0), (5, 20.0, 104.5), (6, 20.0, 130.0)]
    m = soak.rss_measures(samples, 20.0)
    assert m["rss_at_1s_mb"] == 100.0 and m["rss_peak_mb"] == 130.0
    assert m["rss_growth"] == pytest.approx(0.30)
    assert m["rss_growth_time_loop"] == pytest.approx(0.04)
    assert m["rss_loop_end_mb"] == 104.0 and m["rss_end_of_run_mb"] == 130.0


def test_rss_measures_of_a_run_that_never_reached_one_second():
    m = soak.rss_measures([(0, 0.0, 50.0), (1, 0.5, 60.0)], 20.0)
    assert m["rss_at_1s_mb"] is None and m["rss_growth"] is None
    assert m["rss_growth_time_loop"] is None and m["rss_peak_mb"] == 60.0
