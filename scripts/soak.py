"""The soak run of ``make validate``: the seed's 20 s sabo-dam scene two-way (implicit), its
memory sampled through the run, killed once midway and restarted from its checkpoint, against
the same run uninterrupted.

    .venv/bin/python scripts/soak.py [--t-end 20] [--kill-at 10] [--parallel]
        [--out results/validate/soak] [--rss-only]

Writes ``summary.json`` into ``--out``: ``status``, ``rss_peak_mb``, ``rss_growth`` (the peak
RSS after the first simulated second over the RSS at that second, minus 1),
``rss_growth_time_loop`` (the same over the samples taken while the run advances, before its
series reach ``t_end``), ``rss_loop_end_mb`` (the last of those) and ``rss_end_of_run_mb``
(the peak while the run writes its pictures and summary after the loop), ``restart_t``
(the checkpoint's time), ``same_answers`` (whether the restarted run's series equal the
uninterrupted run's byte for byte) and ``same_detail``; ``rss.csv`` holds the samples.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from workflows import checkpoint  # noqa: E402

SERIES = ("probes.csv", "force.csv", "plate_tip.csv", "coupling.csv")
LOOP_END_TOL = 1e-3    # s of flow: a sample this close to t_end is taken after the time loop


def rss_mb(pid: int) -> float | None:
    try:
        for ln in open(f"/proc/{pid}/status"):
            if ln.startswith("VmRSS:"):
                return int(ln.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def sim_time(d: Path) -> float:
    try:
        lines = (d / "force.csv").read_text().splitlines()
        return float(lines[-1].split(",")[0]) if len(lines) > 2 else 0.0
    except (OSError, ValueError):
        return 0.0


def run(cmd, out: Path, kill_at: float | None, samples: list, poll_s: float = 1.0,
        env=None) -> int:
    out.mkdir(parents=True, exist_ok=True)
    with open(out.parent / f"{out.name}.stderr.log", "a") as log:   # a pipe left unread fills
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log, text=True, env=env)
        return _watch(p, out, kill_at, samples, poll_s)


def _watch(p, out: Path, kill_at: float | None, samples: list, poll_s: float) -> int:
    while p.poll() is None:
        t = sim_time(out)
        r = rss_mb(p.pid)
        if r is not None:
            samples.append((time.time(), t, r))
        if kill_at is not None and t >= kill_at and checkpoint.latest(out) is not None:
            p.send_signal(signal.SIGKILL)
            p.wait()
            return -9
        time.sleep(poll_s)
    return p.returncode


def rss_measures(samples, t_end: float) -> dict:
    """The summary's ``rss_*`` keys from the samples (wall time, simulated time, RSS [MB])."""
    after = [r for _, t, r in samples if t >= 1.0]
    at1 = after[0] if after else None
    # the time loop: the samples before the series reach t_end; after them the run writes its
    # pictures and summary (a cost of its own, the same for a short run as a long one)
    loop = [r for _, t, r in samples if 1.0 <= t < t_end - LOOP_END_TOL]
    end = [r for _, t, r in samples if t >= t_end - LOOP_END_TOL]
    return {"rss_peak_mb": max((r for _, _, r in samples), default=None),
            "rss_at_1s_mb": at1, "rss_growth": (max(after) / at1 - 1.0) if at1 else None,
            "rss_growth_time_loop": (max(loop) / at1 - 1.0) if at1 and loop else None,
            "rss_loop_end_mb": loop[-1] if loop else None,
            "rss_end_of_run_mb": max(end) if end else None}


def remeasure(out: Path) -> int:
    """``--rss-only``: the ``rss_*`` keys of ``out/summary.json`` again from ``out/rss.csv``
    (a soak run's samples kept), nothing run."""
    summ = json.loads((out / "summary.json").read_text())
    with open(out / "rss.csv") as f:
        rows = [r for r in csv.reader(ln for ln in f if not ln.startswith("#"))][1:]
    samples = [(float(w), float(t), float(r)) for w, t, r in rows]
    summ.update(rss_measures(samples, float(summ["t_end"])))
    summ["rss_remeasured_from_samples"] = True
    (out / "summary.json").write_text(json.dumps(summ, indent=2) + "\n")
    print(json.dumps(summ, indent=2))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=20.0)
    ap.add_argument("--kill-at", type=float, default=10.0, help="simulated s at which to kill")
    ap.add_argument("--checkpoint-every", type=float, default=1.0)
    ap.add_argument("--out", type=Path, default=Path("results/validate/soak"))
    ap.add_argument("--parallel", action="store_true",
                    help="run the uninterrupted run beside the killed-and-restarted one, one "
                         "Numba thread each (about half the wall time on two cores)")
    ap.add_argument("--rss-only", action="store_true",
                    help="recompute the summary's rss_* keys from --out's rss.csv; run nothing")
    a = ap.parse_args(argv)
    if a.rss_only:
        return remeasure(a.out)
    a.out.mkdir(parents=True, exist_ok=True)
    base = [sys.executable, "-m", "workflows.sabo_dam", "--coupling", "implicit", "--t-end", str(a.t_end),
            "--checkpoint-every", str(a.checkpoint_every), "--set", "output.progress=false",
            "--set", "output.png=false", "--set", "output.snapshots=false"]
    whole, cut = a.out / "whole", a.out / "cut"
    for d in (whole, cut):
        shutil.rmtree(d, ignore_errors=True)
        (a.out / f"{d.name}.stderr.log").unlink(missing_ok=True)
    samples: list = []
    env = dict(os.environ, NUMBA_NUM_THREADS="1") if a.parallel else None
    result: dict = {}

    def uninterrupted():
        result["rc"] = run(base + ["--output-dir", str(whole)], whole, None, samples, env=env)

    def killed_and_restarted():
        result["rc_kill"] = run(base + ["--output-dir", str(cut)], cut, a.kill_at, [], env=env)
        result["checkpoints"] = checkpoint.all_checkpoints(cut)
        result["rc_restart"] = run([sys.executable, "-m", "workflows.sabo_dam", "--restart",
                                    str(cut)], cut, None, [], env=env)

    if a.parallel:
        threads = [threading.Thread(target=f) for f in (uninterrupted, killed_and_restarted)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    else:
        uninterrupted()
        killed_and_restarted()
    rc, rc_kill, rc_restart = result["rc"], result["rc_kill"], result["rc_restart"]
    ck = result["checkpoints"]
    same = {n: (whole / n).is_file() and (cut / n).is_file()
            and (whole / n).read_bytes() == (cut / n).read_bytes() for n in SERIES}
    with open(a.out / "rss.csv", "w", newline="") as f:
        f.write("# the uninterrupted run's resident memory: wall-clock time [s], simulated time [s], RSS [MB]\n")
        w = csv.writer(f)
        w.writerow(["wall", "t", "rss_mb"])
        w.writerows(samples)
    rss = rss_measures(samples, a.t_end)
    s_whole = json.loads((whole / "summary.json").read_text()) if (whole / "summary.json").is_file() else {}
    s_cut = json.loads((cut / "summary.json").read_text()) if (cut / "summary.json").is_file() else {}
    res = {"status": "completed" if rc == 0 and rc_restart == 0 and all(same.values()) else "failed",
           "uninterrupted_rc": rc, "killed_rc": rc_kill, "restart_rc": rc_restart,
           "restart_t": (s_cut.get("restarted_from") or {}).get("t"),
           "checkpoints_kept": [p.name for p in ck],
           **rss,
           "same_answers": all(same.values()),
           "same_detail": ", ".join(f"{n} {'equal' if v else 'DIFFERENT'}" for n, v in same.items()),
           "wall_time_s": s_whole.get("wall_time_s"), "t_end": a.t_end}
    (a.out / "summary.json").write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return 0 if res["status"] == "completed" else 1


if __name__ == "__main__":
    raise SystemExit(main())
