"""Time-series measures shared by the workflows' summaries: running means, their peaks, noise.

The series come from the solvers' samples (one a step, or a window): ``t`` ascending, ``y``
NaN where a gauge is dry. Every mean is weighted by the time a sample stands for, so a varying
dt is handled.
"""
from __future__ import annotations

import numpy as np

AVG_WINDOW_S = 0.01   # s, the running mean of the *_avg peaks and of the noise measure


def _weights(t: np.ndarray) -> np.ndarray:
    return np.diff(t, prepend=t[0])          # each sample stands for its step


def running_mean(t, y, window: float = AVG_WINDOW_S, centred: bool = False) -> np.ndarray:
    """The mean of y over the trailing ``window`` seconds up to each sample (``centred``:
    over [t - window/2, t + window/2]); NaN samples are left out (NaN where none is left)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    ok = np.isfinite(y)
    w = np.where(ok, _weights(t), 0.0)
    cw = np.concatenate([[0.0], np.cumsum(w)])
    cy = np.concatenate([[0.0], np.cumsum(np.where(ok, w * y, 0.0))])
    if centred:
        lo = np.searchsorted(t, t - 0.5 * window, side="left")
        hi = np.searchsorted(t, t + 0.5 * window, side="right")
    else:
        lo = np.searchsorted(t, t - window, side="right")
        hi = np.arange(1, t.size + 1)
    den = cw[hi] - cw[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.where(den > 0, (cy[hi] - cy[lo]) / np.where(den > 0, den, 1.0), np.where(ok, y, np.nan))
    return m


def _wet_running_mean(t, y, window: float):
    """(t, y, trailing ``window`` mean) over the finite samples; the mean is None for fewer
    than two."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    ok = np.isfinite(y)
    t, y = t[ok], y[ok]
    return t, y, (running_mean(t, y, window) if t.size >= 2 else None)


def peak_running_mean(t, y, window: float = AVG_WINDOW_S) -> float:
    """max over time of the trailing ``window`` mean of y (dry/NaN samples skipped): how a
    gauge or force meter with a finite response reads an impact."""
    t, y, m = _wet_running_mean(t, y, window)
    if m is None:
        return float(y.max()) if y.size else 0.0
    return float(np.nanmax(m))


def peak_time(t, y, window: float = AVG_WINDOW_S) -> float | None:
    """When the trailing ``window`` mean of y peaks (None: fewer than two wet samples)."""
    t, _, m = _wet_running_mean(t, y, window)
    return None if m is None else float(t[int(np.nanargmax(m))])


def first_wet(t, y, level: float = 0.0) -> float | None:
    """The first time y is finite and above ``level`` (None: never)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    k = np.flatnonzero(np.isfinite(y) & (y > level))
    return float(t[k[0]]) if k.size else None


def noise_rms(t, y, window: float = AVG_WINDOW_S) -> float | None:
    """The high-frequency noise of a series: the RMS of y minus its centred ``window`` running
    mean, from the first wetting (y finite and > 0) on, dry samples left out (None: never wet)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    t0 = first_wet(t, y)
    if t0 is None:
        return None
    m = running_mean(t, y, window, centred=True)
    sel = (t >= t0) & np.isfinite(y) & np.isfinite(m)
    if not sel.any():
        return None
    r = y[sel] - m[sel]
    w = _weights(t)[sel]
    return float(np.sqrt(np.sum(w * r * r) / np.sum(w))) if np.sum(w) > 0 else float(np.sqrt(np.mean(r * r)))
