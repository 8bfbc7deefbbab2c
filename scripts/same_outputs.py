"""Whether a change left every workflow's outputs as they were: tiny runs of the five workflows
at a base revision and in the working tree, their CSVs compared byte for byte and their
summaries compared less the keys that time the run.

    .venv/bin/python scripts/same_outputs.py [--base HEAD] [--out /tmp/same_outputs]

The base is checked out into a temporary git worktree (removed afterwards); both sides run with
this checkout's ``.venv``. Prints each file that differs and exits 1 if any does, 0 if none.
Runs: ``hydrostatic`` (dx 5 cm, 0.05 s), ``dam_break`` (seed size, 60 steps), ``cantilever``
(static, and free for 20 steps), ``elastic_gate`` (60 steps), ``sabo_dam`` one-way (40 steps) and implicit (20 steps).
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUNS = {
    "hydrostatic": ["workflows.hydrostatic", "--dx", "0.05", "--t-end", "0.05", "--no-progress"],
    "dam_break": ["workflows.dam_break", "--preset", "seed-size", "--max-steps", "60",
                  "--no-progress"],
    "cantilever": ["workflows.cantilever", "--mode", "static"],
    "cantilever_free": ["workflows.cantilever", "--mode", "free", "--max-steps", "20"],
    "gate": ["workflows.elastic_gate", "--max-steps", "60", "--set", "output.progress=false"],
    "sabo": ["workflows.sabo_dam", "--max-steps", "40", "--set", "output.progress=false"],
    "sabo_implicit": ["workflows.sabo_dam", "--max-steps", "20", "--coupling", "implicit",
                      "--set", "output.progress=false"],
}
# summary keys that time the run or name where it ran
TIMING = ("wall", "time_s", "ms_per", "first_step", "first_window", "per_s", "timing", "date",
          "code", "host", "machine", "python", "output_dir", "threads", "rss")


def run_all(tree: Path, out: Path) -> dict[str, int]:
    py = str(ROOT / ".venv" / "bin" / "python")
    codes = {}
    for name, args in RUNS.items():
        p = subprocess.run([py, "-m", *args, "--output-dir", str(out / name)], cwd=tree,
                           capture_output=True, text=True)
        codes[name] = p.returncode
    return codes


def strip(d: dict) -> dict:
    return {k: v for k, v in d.items() if not any(t in k for t in TIMING)}


def differences(a: Path, b: Path) -> list[str]:
    found = []
    for fa in sorted(a.rglob("*")):
        if not fa.is_file():
            continue
        rel = fa.relative_to(a)
        fb = b / rel
        if fa.suffix == ".csv":
            if not fb.is_file() or fa.read_bytes() != fb.read_bytes():
                found.append(str(rel))
        elif fa.name == "summary.json":
            sa = strip(json.loads(fa.read_text()))
            sb = strip(json.loads(fb.read_text())) if fb.is_file() else {}
            if sa != sb:
                keys = sorted(k for k in set(sa) | set(sb) if sa.get(k) != sb.get(k))
                found.append(f"{rel} ({', '.join(keys)})")
    return found


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--base", default="HEAD", help="the revision to compare against")
    p.add_argument("--out", type=Path, default=Path(tempfile.gettempdir()) / "same_outputs")
    a = p.parse_args(argv)
    shutil.rmtree(a.out, ignore_errors=True)
    wt = a.out / "base_tree"
    subprocess.run(["git", "worktree", "add", "--detach", str(wt), a.base], cwd=ROOT, check=True,
                   capture_output=True)
    try:
        base_codes = run_all(wt, a.out / "base")
        new_codes = run_all(ROOT, a.out / "new")
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(wt)], cwd=ROOT,
                       capture_output=True)
    found = differences(a.out / "base", a.out / "new")
    for name in RUNS:
        if base_codes[name] != new_codes[name]:
            found.append(f"{name}: exit {base_codes[name]} at {a.base}, {new_codes[name]} now")
    for f in found:
        print(f"differs: {f}")
    print(f"{len(found)} file(s) differ from {a.base} ({', '.join(RUNS)})")
    return 1 if found else 0


if __name__ == "__main__":
    raise SystemExit(main())
