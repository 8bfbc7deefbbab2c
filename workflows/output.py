"""The output folder every workflow writes (see README, "Reading the outputs").

``RunOutput`` owns the folder: ``config.toml`` (the resolved config), ``summary.json``, and the
time series as CSV files that are flushed as they grow, so a run that stops early (divergence,
Ctrl-C, a dead peer) keeps every row computed so far.
"""
from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from workflows.config import write_toml


class TimeSeries:
    """A CSV file with a header row, one row per call to :meth:`append`, flushed every
    ``flush_every`` rows and on :meth:`flush`/:meth:`close`."""

    def __init__(self, path: Path, columns: Sequence[str], header_comment: str = "",
                 flush_every: int = 50):
        self.path = Path(path)
        self.columns = list(columns)
        self._f = open(self.path, "w", newline="")
        if header_comment:
            for line in header_comment.splitlines():
                self._f.write(f"# {line}\n")
        self._w = csv.writer(self._f)
        self._w.writerow(self.columns)
        self._n = 0
        self._flush_every = flush_every
        self.rows: list[list[float]] = []

    def append(self, row: Sequence[float]) -> None:
        if len(row) != len(self.columns):
            raise ValueError(f"{self.path.name}: {len(row)} values for {len(self.columns)} columns")
        vals = [float(v) for v in row]
        self.rows.append(vals)
        self._w.writerow([("" if math.isnan(v) else repr(v)) for v in vals])
        self._n += 1
        if self._n % self._flush_every == 0:
            self._f.flush()

    def array(self) -> np.ndarray:
        return np.array(self.rows, dtype=float).reshape(-1, len(self.columns))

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


class RunOutput:
    """One run's output folder."""

    def __init__(self, directory: str | Path):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.series: dict[str, TimeSeries] = {}

    def path(self, name: str) -> Path:
        return self.dir / name

    def write_config(self, sections: Mapping[str, Any], header: str = "") -> Path:
        p = self.path("config.toml")
        write_toml(p, sections, header or "resolved configuration of this run")
        return p

    def timeseries(self, name: str, columns: Sequence[str], header_comment: str = "") -> TimeSeries:
        ts = TimeSeries(self.path(name), columns, header_comment)
        self.series[name] = ts
        return ts

    def write_summary(self, summary: Mapping[str, Any]) -> Path:
        p = self.path("summary.json")
        tmp = p.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(_jsonable(summary), indent=2, sort_keys=False) + "\n")
        tmp.replace(p)
        return p

    def flush(self) -> None:
        for ts in self.series.values():
            ts.flush()

    def close(self) -> None:
        for ts in self.series.values():
            ts.close()
