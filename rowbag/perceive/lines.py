"""Border lines y = a x + b (thesis 5.2.1, third list and closing operations, eq. 5.1-5.6)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rowbag.types import Line


def fit_line(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> Line:
    """Weighted least-squares y = a x + b (``np.polyfit`` with weights sqrt(w))."""
    x = x.astype(np.float64)
    y = y.astype(np.float64)
    w = w.astype(np.float64)
    sw, sx, sy = w.sum(), (w * x).sum(), (w * y).sum()
    sxx, sxy = (w * x * x).sum(), (w * x * y).sum()
    det = sw * sxx - sx * sx
    if det <= 1e-12 * max(1.0, sw * sxx):
        return Line(0.0, float(sy / sw))
    a = (sw * sxy - sx * sy) / det
    return Line(float(a), float((sy - a * sx) / sw))


def distance_to(line: Line, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Perpendicular distance of points from a line."""
    return np.abs(line.a * x - y + line.b) / math.sqrt(1.0 + line.a * line.a)


def shifted(line: Line, offset: float) -> Line:
    """The parallel line ``offset`` metres to the left (+y side) of ``line``."""
    return Line(line.a, line.b + offset * math.sqrt(1.0 + line.a * line.a))


def update_width(width: float, median_width: float, gain: float) -> float:
    """Eq. 5.1 as intended: w_{k+1} = (1 - K) w_k + K median(w) (the seed prints w_{k+1} twice)."""
    return (1.0 - gain) * width + gain * median_width


def left_from_right(right: Line, width: float) -> Line:
    """Eq. 5.2 in its geometric form: a_l = a_r, b_l = b_r + w sqrt(1 + a^2) (seed: a_l + ...)."""
    return shifted(right, width)


def right_from_left(left: Line, width: float) -> Line:
    """Eq. 5.3 in its geometric form: a_r = a_l, b_r = b_l - w sqrt(1 + a^2) (seed: a_l - ...)."""
    return shifted(left, -width)


def with_margin(left: Line, right: Line, margin: float) -> tuple[Line, Line]:
    """Eq. 5.4: move both borders ``margin`` metres towards the lane, directions unchanged."""
    return shifted(left, -margin), shifted(right, margin)


def choose_lane(left: Line, right: Line, lane: str) -> tuple[Line, Line]:
    """Eq. 5.5 / 5.6: "right" replaces the left line by the centre line, "left" the right one."""
    centre = Line((left.a + right.a) / 2.0, (left.b + right.b) / 2.0)
    if lane == "right":
        return centre, right
    if lane == "left":
        return left, centre
    return left, right


def is_misaligned(line: Line, max_angle_deg: float) -> bool:
    """The line makes more than ``max_angle_deg`` with the x axis (direction of motion)."""
    return math.degrees(math.atan(abs(line.a))) > max_angle_deg


@dataclass(frozen=True)
class Weights:
    """Fit weight 1 / (1 + k_range * range + k_width * (w_i - w_hat)^2): the two penalty terms of
    the seed (far points; points whose distance from the other side departs from the tracked
    width) add up in the denominator, so either one alone can discount a point."""

    k_range: float
    k_width: float

    def of(self, x: np.ndarray, y: np.ndarray, width_dev: np.ndarray | None = None) -> np.ndarray:
        p = 1.0 + self.k_range * np.hypot(x, y)
        if width_dev is not None:
            p = p + self.k_width * width_dev * width_dev
        return 1.0 / p


def median_width(left: np.ndarray, right: np.ndarray, weights: Weights) -> float:
    """Median distance of each border's points from the other border's range-weighted line."""
    fl = fit_line(left[:, 0], left[:, 1], weights.of(left[:, 0], left[:, 1]))
    fr = fit_line(right[:, 0], right[:, 1], weights.of(right[:, 0], right[:, 1]))
    w = np.concatenate([distance_to(fr, left[:, 0], left[:, 1]), distance_to(fl, right[:, 0], right[:, 1])])
    return float(median(w))


def _weighted_mean(v: np.ndarray, w: np.ndarray) -> float:
    return float((w * v).sum() / w.sum())


def fit_parallel(left: np.ndarray, wl: np.ndarray, right: np.ndarray, wr: np.ndarray) -> tuple[Line, Line]:
    """Weighted least squares of two parallel lines y = a x + b_l, y = a x + b_r: one slope from
    both borders' points about their own weighted means, so the border whose points spread
    farther along x (and weigh more) sets it."""
    means = []
    sxx = sxy = 0.0
    for pts, w in ((left, wl), (right, wr)):
        x, y, w = pts[:, 0].astype(np.float64), pts[:, 1].astype(np.float64), w.astype(np.float64)
        mx, my = _weighted_mean(x, w), _weighted_mean(y, w)
        sxx += float((w * (x - mx) ** 2).sum())
        sxy += float((w * (x - mx) * (y - my)).sum())
        means.append((mx, my))
    a = sxy / sxx if sxx > 1e-12 else 0.0
    (mxl, myl), (mxr, myr) = means
    return Line(float(a), float(myl - a * mxl)), Line(float(a), float(myr - a * mxr))


def x_spread(x: np.ndarray, w: np.ndarray) -> float:
    """Weighted standard deviation of x: how far along the row a border's (weighted) points
    reach; an evenly covered border of length L has L / sqrt(12)."""
    x, w = x.astype(np.float64), w.astype(np.float64)
    return math.sqrt(_weighted_mean((x - _weighted_mean(x, w)) ** 2, w))


def fit_pair(left: np.ndarray, right: np.ndarray, width: float, weights: Weights, iterations: int,
             max_spread_deg: float = math.inf, short_x_std: float = 0.0) -> tuple[Line, Line]:
    """Both borders with range and width-consistency weights, re-weighted ``iterations`` times.

    Our addition (defaults = the thesis' independent fits): rows are parallel (the tracked width
    and eq. 5.2 / 5.3 rest on it), so when the borders point more than ``max_spread_deg`` apart
    and the shorter one's points spread less than ``short_x_std`` along x (``x_spread``), that
    border cannot hold its own direction: both are refitted as a parallel pair (``fit_parallel``,
    whose slope the longer border sets), re-weighted ``iterations`` times again. At the end of a
    row the last half metre of one row's canopy plus a few tall-grass points beside the rover
    otherwise tilt that border across the lane: the width term gives the grass tiny weights, but
    nothing else supports the short border's slope. Long borders that disagree (both sides of a
    curve) keep their own fits."""
    lx, ly, rx, ry = left[:, 0], left[:, 1], right[:, 0], right[:, 1]
    wl, wr = weights.of(lx, ly), weights.of(rx, ry)
    fl, fr = fit_line(lx, ly, wl), fit_line(rx, ry, wr)
    for _ in range(iterations):
        dev_l = distance_to(fr, lx, ly) - width
        dev_r = distance_to(fl, rx, ry) - width
        wl, wr = weights.of(lx, ly, dev_l), weights.of(rx, ry, dev_r)
        fl, fr = fit_line(lx, ly, wl), fit_line(rx, ry, wr)
    agree = abs(math.atan(fl.a) - math.atan(fr.a)) <= math.radians(max_spread_deg)
    if agree or min(x_spread(lx, wl), x_spread(rx, wr)) >= short_x_std:
        return fl, fr
    for _ in range(max(iterations, 1)):
        dev_l = distance_to(fr, lx, ly) - width
        dev_r = distance_to(fl, rx, ry) - width
        fl, fr = fit_parallel(left, weights.of(lx, ly, dev_l), right, weights.of(rx, ry, dev_r))
    return fl, fr


def fit_single(border: np.ndarray, weights: Weights) -> Line:
    """One border with the range weight only (the one-side case of the seed)."""
    return fit_line(border[:, 0], border[:, 1], weights.of(border[:, 0], border[:, 1]))


@dataclass(frozen=True)
class BorderFit:
    """A robust border fit and how well the points determine it (``robust_fit``)."""

    line: Line
    cov: np.ndarray  # (2, 2) covariance of (a, b)
    sigma: float  # robust residual scale (m), at least the floor given to the fit
    inliers: float  # weighted fraction of the points within 2.5 sigma of the line
    x_lo: float  # x extent of the inliers
    x_hi: float
    n: int  # points fitted
    n_inliers: int  # points within 2.5 sigma
    curve_gain: tuple[float, float] = (0.0, 0.0)  # (d a, d b) / d kappa: see ``curve_gains``


def curve_gains(x: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """How the weighted least-squares line y = a x + b through points at ``x`` (weights ``w``)
    moves per unit curvature of the border they lie on: a border y = kappa x^2 / 2 (tangent at
    the rover along x) gives a = kappa * ga, b = kappa * gb. Over x uniform on [0, L] this is
    (L / 2, -L^2 / 12): a straight fit of a curved row is its chord, not its tangent here."""
    x, w = x.astype(np.float64), w.astype(np.float64)
    sw = float(w.sum())
    if sw <= 1e-12:
        return 0.0, 0.0
    m1, m2, m3 = float(w @ x) / sw, float(w @ (x * x)) / sw, float(w @ (x * x * x)) / sw
    var = m2 - m1 * m1
    if var <= 1e-9:  # all at one x: the tangent there
        return m1, -0.5 * m1 * m1
    ga = 0.5 * (m3 - m1 * m2) / var
    return ga, 0.5 * m2 - ga * m1


def _theil_sen_start(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> Line:
    """A start that stray points cannot tilt: the median slope of the pairs (i, i + n/2) of the
    x-sorted points, and the weighted median intercept."""
    order = np.argsort(x, kind="stable")
    xs, ys = x[order], y[order]
    h = xs.size // 2
    dx = xs[h:2 * h] - xs[:h]
    ok = dx > 1e-6
    a = float(np.median((ys[h:2 * h][ok] - ys[:h][ok]) / dx[ok])) if ok.any() else 0.0
    return Line(a, weighted_median(y - a * x, w))


def weighted_median(v: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(v, kind="stable")
    cw = np.cumsum(w[order])
    return float(v[order][min(int(np.searchsorted(cw, 0.5 * cw[-1])), v.size - 1)])


def median(v: np.ndarray) -> np.floating:
    """``np.median`` of a 1-D float array, the same value and type (the mean of the two middle
    values for even sizes, NaN if any), without its ~10 us of generic overhead a call
    (benchmarks/rows.py, library_vs_ours_ms)."""
    n = v.size
    if n == 0:
        return np.median(v)  # NaN, with numpy's warning
    k = n // 2
    p = np.partition(v, (k - 1, k, n - 1) if n % 2 == 0 else (k, n - 1))
    if np.isnan(p[-1]):
        return p[-1]
    # + 0.0 as np.median's mean (a sum from 0): -0.0 becomes 0.0, every other value stays
    return p[k] + 0.0 if n % 2 else (p[k - 1] + p[k] + 0.0) / 2


def _median(v: np.ndarray) -> float:
    """Median (lower middle for even sizes): one partition, cheaper than np.median on ~100 values."""
    k = (v.size - 1) // 2
    return float(np.partition(v, k)[k])


TUKEY_C = 4.685  # Tukey's biweight constant (95 % efficiency at the normal distribution)


def robust_fit(x: np.ndarray, y: np.ndarray, w: np.ndarray, scale_floor: float, iterations: int = 8,
               start: Line | None = None, tukey_c: float = TUKEY_C, scale: float | None = None) -> BorderFit:
    """Weighted M-estimate of y = a x + b: iteratively re-weighted least squares with Tukey's
    biweight on the residuals (scale: 1.4826 x median |residual|, at least ``scale_floor``), the
    prior weights ``w`` (range, width) multiplied in, until the line moves less than 0.1 mm.
    Starts from ``start`` (e.g. the tracked prediction) or a Theil-Sen estimate, so a few stray
    points in the corridor get weight 0 instead of a say in the slope. ``cov`` is the weighted
    least-squares covariance at the final weights. ``scale``: a fixed residual scale instead
    (with ``start``: the biweight then seeks the line nearest the start, ignoring a second
    structure more than ``tukey_c`` x ``scale`` away), the reported scale being that of the
    points within its support."""
    x, y, w = x.astype(np.float64), y.astype(np.float64), w.astype(np.float64)
    xx, xy = x * x, x * y
    line = start if start is not None else _theil_sen_start(x, y, w)
    a, b = line.a, line.b
    sigma, rw = scale_floor, w
    for _ in range(iterations):
        r = y - (a * x + b)
        sigma = scale if scale is not None else max(1.4826 * _median(np.abs(r)), scale_floor)
        u = r * (1.0 / (tukey_c * sigma))
        u = np.clip(1.0 - u * u, 0.0, None)
        rw = w * (u * u)
        sw, sx, sy, sxx, sxy = rw.sum(), rw @ x, rw @ y, rw @ xx, rw @ xy
        det = sw * sxx - sx * sx
        if sw <= 1e-12 or det <= 1e-12 * max(1.0, sw * sxx):
            rw = w
            break
        a_new = (sw * sxy - sx * sy) / det
        b_new = (sy - a_new * sx) / sw
        done = abs(a_new - a) < 1e-4 and abs(b_new - b) < 1e-4
        a, b = float(a_new), float(b_new)
        if done:
            break
    line = Line(a, b)
    r = y - (a * x + b)
    if scale is not None:
        near = np.abs(r) < tukey_c * scale
        sigma = max(1.4826 * _median(np.abs(r[near])), scale_floor) if near.any() else scale
    inl = np.abs(r) <= 2.5 * sigma
    # covariance of the weighted fit with unit-mean weights: sigma^2 (X^T W X)^-1
    wn = rw * (max(np.count_nonzero(rw), 1) / max(float(rw.sum()), 1e-12))
    sxx, sx, s0 = float(wn @ xx), float(wn @ x), float(wn.sum())
    det = s0 * sxx - sx * sx
    cov = (sigma * sigma / det) * np.array([[s0, -sx], [-sx, sxx]]) if det > 1e-9 else np.diag([1e6, 1e6])
    xi = x[inl] if inl.any() else x
    return BorderFit(line, cov, sigma, float(w[inl].sum() / max(w.sum(), 1e-12)),
                     float(xi.min()), float(xi.max()), int(x.size), int(inl.sum()), curve_gains(x, rw))
