"""The memory a series picture costs against the series' length, drawn whole or thinned
(``fluid.output.envelope``): the measurement behind docs/decisions/0040-long-run-memory.md.

    .venv/bin/python scripts/picture_memory.py [--rows 8000 80000] [--repeat 3]

For each length, in a fresh process each: a series of three columns (one with dry NaN
stretches) at dt = 2.5e-4 s is drawn ``--repeat`` times by ``fluid.output.plot_series`` with
its 10 ms mean, once with the thinning and once with it switched off; prints the peak
resident memory over the drawing above the resident memory before it (after matplotlib is
imported and one small picture drawn), what stays resident after it, and what importing
matplotlib's pyplot added.
"""
from __future__ import annotations

import argparse
import gc
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def rss_mb() -> float:
    for ln in open("/proc/self/status"):
        if ln.startswith("VmRSS:"):
            return int(ln.split()[1]) / 1024.0
    return float("nan")


class _Series:
    def __init__(self, a, columns):
        self.a, self.columns = a, columns

    def array(self):
        return self.a


def peak_mb() -> float:
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure(rows: int, thin: bool, repeat: int) -> tuple[float, float, float]:
    """(peak RSS over the drawing, RSS after it) above the RSS before it, and what importing
    pyplot added [MB], for ``repeat`` pictures of a ``rows``-row series (in this process)."""
    import numpy as np
    sys.path.insert(0, str(ROOT))
    import fluid.output as fo
    before = rss_mb()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401
    import_mb = rss_mb() - before
    if not thin:
        fo.envelope = lambda t, y, bins=0: (t, y)
    rng = np.random.default_rng(0)
    t = np.arange(1, rows + 1) * 2.5e-4
    a = np.column_stack([t, np.sin(40 * t) + 0.1 * rng.random(rows), np.cos(30 * t),
                         np.where(t % 3 < 1, np.nan, t)])
    cols = ["t", "a", "b", "c"]
    with tempfile.TemporaryDirectory() as d:
        fo.plot_series(Path(d, "warm.png"), _Series(a[:100], cols), ["a"], "y", mean_window=0.01)
        gc.collect()
        r0 = rss_mb()
        p0 = peak_mb()
        for k in range(repeat):
            fo.plot_series(Path(d, f"p{k}.png"), _Series(a, cols), cols[1:], "y", mean_window=0.01)
        gc.collect()
        return max(peak_mb(), p0) - max(p0, r0), rss_mb() - r0, import_mb


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, nargs="+", default=[8000, 80000])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--child", nargs=2, metavar=("ROWS", "MODE"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        peak, kept, import_mb = measure(int(a.child[0]), a.child[1] == "thinned", a.repeat)
        print(f"{peak:.1f},{kept:.1f},{import_mb:.1f}")
        return 0
    print("rows,drawn,peak_over_start_mb,kept_after_mb,matplotlib_import_mb")
    for rows in a.rows:
        for mode in ("whole", "thinned"):
            r = subprocess.run([sys.executable, __file__, "--child", str(rows), mode,
                                "--repeat", str(a.repeat)], capture_output=True, text=True,
                               check=True)
            print(f"{rows},{mode},{r.stdout.strip()}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
