"""The output folder every workflow writes (see README, "Reading the outputs").

``RunOutput`` owns the folder: ``config.toml`` (the resolved config), ``summary.json``, and the
time series as CSV files that are flushed as they grow (the header at once, then at least once a
second of wall time), so a run that stops early (divergence, Ctrl-C, SIGTERM, a dead peer, or
killed outright) keeps every row computed up to its last second. The folder is checked before
anything runs (:func:`check_output_dir`); files that are rewritten (the summary, the config)
are replaced atomically: written beside, synced, renamed.
"""
from __future__ import annotations

import csv
import errno
import json
import math
import os
import sys
import time
from array import array
from pathlib import Path
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from workflows.config import ConfigError, write_toml


@dataclass(frozen=True)
class OutputConfig:
    """The ``[output]`` section, the same keys in every scene. Units: ``snapshot_dt``,
    ``xdmf_dt`` and ``checkpoint_every`` in s of flow; ``sample_every`` in loop units (fluid
    steps in a fluid-only scene, coupling windows in a coupled one)."""
    snapshots: bool = True         # particles.h5 / particles.xdmf
    png: bool = True               # a PNG per particle snapshot, and plots at the end
    progress: bool = True          # progress on the terminal (a line every 5 % in a log)
    sample_every: int = 1          # loop units between samples of the series (>= 1)
    snapshot_dt: float = 0.05      # s of flow between particle snapshots (0: none)
    checkpoint_every: float = 0.0  # s of flow between checkpoints (0: none; --checkpoint-every)
    xdmf_dt: float = 0.05          # s between structure.xdmf frames (0: first and last only;
    #                                coupled scenes: a fluid-only scene has no structure)

    #: the keys fluid-only scene files of earlier versions set in ``[run]``
    RUN_KEYS = ("progress", "snapshot_dt", "sample_every", "checkpoint_every")

    def __post_init__(self):
        if not self.checkpoint_every >= 0:
            raise ConfigError(f"output.checkpoint_every = {self.checkpoint_every}: must be >= 0 "
                              f"(s of flow between checkpoints; 0: none)")
        if self.sample_every < 1:
            raise ConfigError(f"output.sample_every = {self.sample_every}: must be >= 1")
        for k in ("snapshot_dt", "xdmf_dt"):
            if not getattr(self, k) >= 0:
                raise ConfigError(f"output.{k} = {getattr(self, k)}: must be >= 0 (0: off)")

    @classmethod
    def move_run_keys(cls, data: dict) -> dict:
        """One source's ``{section: table}`` with the ``[run]`` keys of earlier scene files
        moved into ``[output]`` (where ``[output]`` does not set them already); ``"none"``,
        which earlier config.toml files wrote for an unset key, is dropped."""
        run, out = data.get("run"), data.get("output")
        if out is not None and not isinstance(out, dict) or run is not None and not isinstance(run, dict):
            return data                      # not tables: load_sections says so
        out = {k: v for k, v in (out or {}).items() if v != "none"}
        run = dict(run or {})
        for k in cls.RUN_KEYS:
            if k in run:
                out.setdefault(k, run.pop(k))
        d = dict(data)
        if out or "output" in data:
            d["output"] = out
        if "run" in data:
            d["run"] = run
        return d


#: test hook: ``FSI_INJECT_WRITE_FAULT=N`` makes the N-th row written in this process fail as
#: a full disk does (ENOSPC), for the fault tests
_FAULT_AT = int(os.environ.get("FSI_INJECT_WRITE_FAULT", "0") or 0)
_rows_written = 0


def _inject_write_fault(path: Path) -> None:
    global _rows_written
    _rows_written += 1
    if _FAULT_AT and _rows_written >= _FAULT_AT:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))


class TimeSeries:
    """A CSV file with a header row, one row per call to :meth:`append`. Line-buffered: each
    row reaches the file system whole as it is appended (a process killed at any moment leaves
    whole rows only); :meth:`flush` also syncs the file to disk, at least every ``flush_s``
    seconds of wall time."""

    def __init__(self, path: Path, columns: Sequence[str], header_comment: str = "",
                 flush_s: float = 1.0, resume: bool = False):
        self.path = Path(path)
        self.columns = list(columns)
        self._values = array("d")     # the rows, flat: 8 bytes a value (a long run keeps them)
        self._flush_s = flush_s
        self._last = time.monotonic()
        if resume and self.path.is_file():      # a restart: append to the rows kept
            for ln in self.path.read_text().splitlines()[1:]:
                if ln and not ln.startswith("#") and ln != ",".join(self.columns):
                    self._values.extend([float(v) if v else math.nan for v in ln.split(",")])
            self._f = open(self.path, "a", newline="", buffering=1)
            self._w = csv.writer(self._f)
            return
        self._f = open(self.path, "w", newline="", buffering=1)
        if header_comment:
            for line in header_comment.splitlines():
                self._f.write(f"# {line}\n")
        self._w = csv.writer(self._f)
        self._w.writerow(self.columns)
        self._f.flush()

    def append(self, row: Sequence[float]) -> None:
        if len(row) != len(self.columns):
            raise ValueError(f"{self.path.name}: {len(row)} values for {len(self.columns)} columns")
        vals = [float(v) for v in row]
        if _FAULT_AT:
            _inject_write_fault(self.path)
        self._values.extend(vals)
        self._w.writerow([("" if math.isnan(v) else repr(v)) for v in vals])
        now = time.monotonic()
        if now - self._last >= self._flush_s:
            self.flush()
            self._last = now

    def array(self) -> np.ndarray:
        """The rows so far, (rows, columns) float64 (a copy)."""
        return np.array(self._values, dtype=float).reshape(-1, len(self.columns))

    def flush(self) -> None:
        if not self._f.closed:
            self._f.flush()
            os.fsync(self._f.fileno())

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()


def _jsonable(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, Path):
        return str(v)
    return v


#: file systems that hold no user files (a run there is refused)
PSEUDO_FS = {"proc", "sysfs", "devtmpfs", "devpts", "cgroup", "cgroup2", "debugfs", "tracefs",
             "securityfs", "pstore", "bpf", "configfs", "fusectl", "mqueue", "hugetlbfs"}


def _mount_type(path: Path) -> str | None:
    """The file-system type of the mount that holds ``path`` (from /proc/mounts; None where
    that cannot be read)."""
    try:
        mounts = [ln.split() for ln in Path("/proc/mounts").read_text().splitlines()]
    except OSError:
        return None
    p = str(path.resolve())
    best, kind = "", None
    for m in mounts:
        if len(m) >= 3:
            mp = m[1].replace("\\040", " ")
            if (p == mp or p.startswith(mp.rstrip("/") + "/")) and len(mp) > len(best):
                best, kind = mp, m[2]
    return kind


def check_output_dir(directory: str | Path) -> Path:
    """The run's output folder, made if missing and proven writable, before anything runs.
    Raises :class:`workflows.config.ConfigError` (one line: which folder, what is wrong) for a
    path that exists and is not a folder, a folder on a pseudo or read-only file system, one
    the user may not write, or one that cannot be made."""
    from workflows.config import ConfigError
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise ConfigError(f"--output-dir {d}: exists and is not a folder")
    probe = d
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    kind = _mount_type(probe)
    if kind in PSEUDO_FS:
        raise ConfigError(f"--output-dir {d}: on a {kind} pseudo file system, which holds no "
                          f"files; choose a folder on a disk")
    try:
        d.mkdir(parents=True, exist_ok=True)
        test = d / f".write_test_{os.getpid()}"
        with open(test, "w") as f:
            f.write("ok")
            f.flush()
            os.fsync(f.fileno())
        test.unlink()
    except OSError as e:
        why = {errno.EROFS: "the file system is read-only", errno.EACCES: "permission denied",
               errno.EPERM: "permission denied", errno.ENOSPC: "the disk is full",
               errno.ENOTDIR: "a part of the path is not a folder"}.get(e.errno, e.strerror)
        raise ConfigError(f"--output-dir {d}: cannot write there: {why}") from None
    return d


def machine() -> str:
    """One line naming this machine: host, CPU model, cores, Python (for generated tables)."""
    import platform
    cpu = "?"
    try:
        for ln in open("/proc/cpuinfo"):
            if ln.startswith("model name"):
                cpu = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.node()}, {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def code_state(root: Path | None = None) -> str:
    """The commit of the code a table was made with and its uncommitted source files (fluid/,
    structure/, coupling/, meshes/, common/, workflows/), for generated tables; "unknown"
    outside a git checkout."""
    import subprocess
    root = Path(root) if root else Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, text=True,
                              capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--short", "--", "fluid", "structure",
                                "coupling", "meshes", "common", "workflows"], cwd=root,
                               text=True, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    dirty = [ln[3:] for ln in dirty.split("\n") if ln.strip()]
    return f"commit {head}" + (f" with uncommitted changes to {', '.join(dirty)}" if dirty else "")


def save_figure(fig, path, dpi: int = 90) -> Path:
    """A matplotlib figure laid out, written to ``path`` (PNG) and closed."""
    import matplotlib.pyplot as plt
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)


def replace_atomically(path: Path, data: str | bytes) -> Path:
    """Write ``data`` (text or bytes) to ``path`` through a temporary file beside it (synced,
    then renamed over it): a reader sees the old file or the new one, never a part; no
    temporary file is left behind, also when the write fails."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb" if isinstance(data, bytes) else "w") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


class RunOutput:
    """One run's output folder (checked by :func:`check_output_dir` when made)."""

    def __init__(self, directory: str | Path):
        self.dir = check_output_dir(directory)
        self.series: dict[str, TimeSeries] = {}

    def path(self, name: str) -> Path:
        return self.dir / name

    def write_config(self, sections: Mapping[str, Any], header: str = "") -> Path:
        p = self.path("config.toml")
        write_toml(p, sections, header or "resolved configuration of this run")
        return p

    def timeseries(self, name: str, columns: Sequence[str], header_comment: str = "",
                   resume: bool = False) -> TimeSeries:
        """A time series CSV in the folder; ``resume``: append to the one there (a restart)."""
        ts = TimeSeries(self.path(name), columns, header_comment, resume=resume)
        self.series[name] = ts
        return ts

    def write_summary(self, summary: Mapping[str, Any]) -> Path:
        return replace_atomically(self.path("summary.json"),
                                  json.dumps(_jsonable(summary), indent=2, sort_keys=False) + "\n")

    def save_summary(self, summary: Mapping[str, Any], t: float) -> bool:
        """Every scene's summary writer: ``summary.json``, or (a full disk, a read-only folder)
        one error line saying where the series up to ``t`` [s] are. Returns whether it was
        written."""
        try:
            self.write_summary(summary)
            return True
        except OSError as e:
            print(f"error: summary.json could not be written: {e.strerror}; the time series up to "
                  f"t = {t:.6g} s are in {self.dir}", file=sys.stderr)
            return False

    def flush(self) -> None:
        for ts in self.series.values():
            ts.flush()

    def close(self) -> None:
        for ts in self.series.values():
            ts.close()
