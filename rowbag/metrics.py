"""The thesis' navigation metrics (seed 6.2) and commanded-vs-actual statistics: pure functions
on numpy arrays. NaN samples are ignored; a statistic without enough samples is ``None``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np



def _finite(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, float)
    return x[np.isfinite(x)]


def _opt(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def mae(errors: np.ndarray) -> float | None:
    """Eq. 6.1: mean |y_rover - y_wanted(x_rover)|."""
    e = _finite(errors)
    return _opt(np.mean(np.abs(e))) if e.size else None


def mse(errors: np.ndarray) -> float | None:
    """Eq. 6.2: mean (y_rover - y_wanted(x_rover))^2."""
    e = _finite(errors)
    return _opt(np.mean(e * e)) if e.size else None


def std(values: np.ndarray) -> float | None:
    """Population standard deviation (None below two samples)."""
    v = _finite(values)
    return _opt(np.std(v)) if v.size >= 2 else None


def mean(values: np.ndarray) -> float | None:
    v = _finite(values)
    return _opt(np.mean(v)) if v.size else None


def cumulative_average(values: np.ndarray) -> np.ndarray:
    """Running mean; its last value is the thesis' cumulative average (Cum. γ_avg)."""
    v = np.asarray(values, float)
    return np.cumsum(v) / np.arange(1, v.size + 1)


def clearance_window(
    t: np.ndarray, along: np.ndarray, row_length: float, speed: np.ndarray, min_speed: float
) -> tuple[int, int] | None:
    """First and last sample index (inclusive) at which the rover is inside the row
    (0 <= along <= length) and moving faster than ``min_speed``; None when it never is."""
    along = np.asarray(along, float)
    moving = np.asarray(speed, float) > min_speed
    inside = (along >= 0.0) & (along <= row_length)
    idx = np.flatnonzero(inside & moving)
    if idx.size < 2 or t[idx[-1]] <= t[idx[0]]:
        return None
    return int(idx[0]), int(idx[-1])


def track_speed(t: np.ndarray, en: np.ndarray) -> np.ndarray:
    """Speed (m/s) of a track by central differences (np.gradient); (N,) for (N, 2) positions."""
    t = np.asarray(t, float)
    if t.size < 2:
        return np.zeros(t.size)
    ve = np.gradient(en[:, 0], t)
    vn = np.gradient(en[:, 1], t)
    return np.hypot(ve, vn)


def chord_speed(t: np.ndarray, en: np.ndarray, span: float) -> np.ndarray:
    """Speed (m/s) per sample over the chord between the track's (interpolated) positions
    ``span`` seconds apart, centred on the sample (clipped at the track's ends).

    Fix-to-fix differences turn centimetre GPS noise into a speed well above a standstill
    threshold (1.5 cm at 5 Hz reads as ~0.1 m/s); over a 1 s chord the same noise is ~0.02 m/s.
    """
    t = np.asarray(t, float)
    if t.size < 2:
        return np.zeros(t.size)
    lo = np.clip(t - span / 2.0, t[0], t[-1])
    hi = np.clip(t + span / 2.0, t[0], t[-1])
    de = np.interp(hi, t, en[:, 0]) - np.interp(lo, t, en[:, 0])
    dn = np.interp(hi, t, en[:, 1]) - np.interp(lo, t, en[:, 1])
    dt = hi - lo
    return np.where(dt > 0, np.hypot(de, dn) / np.where(dt > 0, dt, 1.0), 0.0)


def heading_relative_to_row(along: np.ndarray, lateral: np.ndarray, min_step: float) -> np.ndarray:
    """Heading γ of the track relative to the row (rad, left positive), one value per sample.

    Consecutive GPS fixes are centimetres apart, so their noise would dominate a per-fix
    heading; each sample's heading is taken over the chord to the first later sample at least
    ``min_step`` metres further along the row. Samples without such a partner are NaN.
    """
    along = np.asarray(along, float)
    lateral = np.asarray(lateral, float)
    n = along.size
    out = np.full(n, np.nan)
    if n < 2:
        return out
    progress = np.maximum.accumulate(along)
    j = np.searchsorted(progress, along + min_step, side="left")
    ok = j < n
    i = np.flatnonzero(ok)
    jj = j[ok]
    out[i] = np.arctan2(lateral[jj] - lateral[i], along[jj] - along[i])
    return out


def heading_rate(t: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Yaw rate (rad/s) from a heading series, wrapping-safe; NaN where undefined."""
    t = np.asarray(t, float)
    h = np.asarray(heading, float)
    ok = np.isfinite(h)
    out = np.full(h.size, np.nan)
    if ok.sum() < 2:
        return out
    hu = np.unwrap(h[ok])
    out[ok] = np.gradient(hu, t[ok])
    return out


@dataclass(frozen=True)
class TrackingStats:
    """Error statistics of ``actual - commanded``."""

    n: int
    mae: float | None
    rmse: float | None
    bias: float | None  # mean(actual - commanded)
    correlation: float | None  # Pearson r
    lag_s: float | None  # actual ≈ commanded delayed by lag_s (cross-correlation peak); None when the peak is weak
    lag_correlation: float | None = None  # normalised cross-correlation at that peak

    def to_dict(self) -> dict:
        return asdict(self)


def tracking_stats(
    t: np.ndarray, commanded: np.ndarray, actual: np.ndarray, max_lag_s: float = 2.0, min_lag_correlation: float = 0.0
) -> TrackingStats:
    """MAE, RMSE, bias, correlation and lag between a commanded and an actual series; the lag
    only when the cross-correlation at its peak reaches ``min_lag_correlation`` (a delay read off
    a flat or uncorrelated correlation curve means nothing)."""
    t = np.asarray(t, float)
    c = np.asarray(commanded, float)
    a = np.asarray(actual, float)
    ok = np.isfinite(t) & np.isfinite(c) & np.isfinite(a)
    t, c, a = t[ok], c[ok], a[ok]
    n = int(t.size)
    if n == 0:
        return TrackingStats(0, None, None, None, None, None, None)
    e = a - c
    corr = None
    if n >= 3 and np.std(c) > 1e-12 and np.std(a) > 1e-12:
        corr = _opt(np.corrcoef(c, a)[0, 1])
    lag = lag_peak(t, c, a, max_lag_s)
    meaningful = lag is not None and lag[1] >= min_lag_correlation
    return TrackingStats(
        n=n,
        mae=_opt(np.mean(np.abs(e))),
        rmse=_opt(np.sqrt(np.mean(e * e))),
        bias=_opt(np.mean(e)),
        correlation=corr,
        lag_s=lag[0] if meaningful else None,
        lag_correlation=_opt(lag[1]) if lag is not None else None,
    )


def estimate_lag(t: np.ndarray, commanded: np.ndarray, actual: np.ndarray, max_lag_s: float) -> float | None:
    """Delay (s) that maximises the normalised cross-correlation of ``actual`` against
    ``commanded`` (see ``lag_peak``); None for too short or constant series."""
    peak = lag_peak(np.asarray(t, float), np.asarray(commanded, float), np.asarray(actual, float), max_lag_s)
    return None if peak is None else peak[0]


def lag_peak(t: np.ndarray, commanded: np.ndarray, actual: np.ndarray, max_lag_s: float) -> tuple[float, float] | None:
    """(delay s, normalised cross-correlation there) of the cross-correlation peak of ``actual``
    against ``commanded`` after resampling both onto a uniform grid at the median sample
    interval; None for too short or constant series."""
    order = np.argsort(t, kind="stable")
    t, c, a = t[order], commanded[order], actual[order]
    if t.size < 8:
        return None
    dts = np.diff(t)
    dt = float(np.median(dts[dts > 0])) if np.any(dts > 0) else 0.0
    if dt <= 0:
        return None
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    cg = np.interp(grid, t, c)
    ag = np.interp(grid, t, a)
    cg = cg - cg.mean()
    ag = ag - ag.mean()
    if np.std(cg) < 1e-12 or np.std(ag) < 1e-12:
        return None
    max_k = int(min(round(max_lag_s / dt), grid.size // 2))
    best_k, best_r = 0, -np.inf
    for k in range(-max_k, max_k + 1):  # one vector product per lag, not per sample
        if k >= 0:
            x, y = cg[: grid.size - k], ag[k:]
        else:
            x, y = cg[-k:], ag[: grid.size + k]
        den = np.sqrt(np.dot(x, x) * np.dot(y, y))
        r = np.dot(x, y) / den if den > 0 else -np.inf
        if r > best_r + 1e-12:
            best_k, best_r = k, r
    return float(best_k * dt), float(best_r)


def align_to(t_query: np.ndarray, t_src: np.ndarray, values: np.ndarray, max_gap: float) -> np.ndarray:
    """Sample ``values`` (at sorted ``t_src``) at ``t_query`` by zero-order hold on the latest
    sample at or before each query time; NaN when there is none within ``max_gap`` seconds."""
    t_query = np.asarray(t_query, float)
    t_src = np.asarray(t_src, float)
    values = np.asarray(values, float)
    out = np.full(t_query.size, np.nan)
    if t_src.size == 0:
        return out
    i = np.searchsorted(t_src, t_query, side="right") - 1
    ok = (i >= 0) & (t_query - t_src[np.clip(i, 0, None)] <= max_gap)
    out[ok] = values[i[ok]]
    return out


def mean_std(values: list[float | None]) -> tuple[float | None, float | None, int]:
    """Mean, population std and count of the non-None finite values (for multi-run tables)."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], float)
    if v.size == 0:
        return None, None, 0
    return float(v.mean()), float(v.std()), int(v.size)
