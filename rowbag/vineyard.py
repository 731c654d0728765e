"""A surveyed vineyard for ``rowbag evaluate --vines``: each vine row as a smooth polyline through
its vines, and the row gaps (the lanes a rover drives) between neighbouring rows, in UTM.

All rows share one axis (the mean direction of the rows' total-least-squares lines); each row's
cross-axis offset is smoothed along the axis by a Gaussian-weighted local linear fit of its vines
(bandwidth ``evaluate.vine_smoothing``), so a curved row stays curved and survey noise of single
vines is averaged out. A gap's centre line is the mean of its two rows where both are surveyed;
its width is their distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rowbag.errors import InputError
from rowbag.geo import RowLine, UtmZone, latlon_to_utm, zone_for


@dataclass(frozen=True)
class VineyardRow:
    name: str
    vines: np.ndarray  # (K, 2) UTM easting, northing of the row's vines, ordered along the axis
    line: RowLine  # smooth polyline through the vines


@dataclass(frozen=True)
class RowGap:
    """The free space between two neighbouring vine rows."""

    name: str  # "row_3|row_4"
    centre: RowLine  # centre line, directed along the vineyard's axis
    width: float  # m; median vine-row to vine-row distance
    left_row: str
    right_row: str

    @property
    def bounds(self) -> tuple[RowLine, RowLine]:
        """The two vine rows' lines as seen from the centre line (left, right)."""
        return self.centre.offset(self.width / 2.0), self.centre.offset(-self.width / 2.0)


@dataclass(frozen=True)
class Vineyard:
    zone: UtmZone
    rows: list[VineyardRow]
    gaps: list[RowGap]


def natural_key(name: str) -> tuple[int, str]:
    """Sort key: the number in a row name first ("row_2" before "row_10")."""
    digits = "".join(ch for ch in name if ch.isdigit())
    return (int(digits) if digits else -1, name)


def _local_linear(s_query: np.ndarray, s: np.ndarray, d: np.ndarray, bandwidth: float) -> np.ndarray:
    """Gaussian-weighted local linear regression of d(s) at ``s_query`` (all queries at once)."""
    w = np.exp(-0.5 * ((s_query[:, None] - s[None, :]) / bandwidth) ** 2)  # (Q, K)
    sw = w.sum(1)
    ms = (w * s).sum(1) / sw
    md = (w * d).sum(1) / sw
    cov = (w * (s - ms[:, None]) * (d - md[:, None])).sum(1)
    var = (w * (s - ms[:, None]) ** 2).sum(1)
    slope = np.where(var > 1e-12, cov / np.where(var > 1e-12, var, 1.0), 0.0)
    return md + slope * (s_query - ms)


def build_vineyard(path: str | Path, zone: UtmZone | None, smoothing: float, step: float) -> Vineyard:
    """Rows and gaps of a vine CSV (columns ``Vine ID, Latitude, Longitude, Vine Row``) in ``zone``
    (default: the zone of the first vine). ``smoothing``: bandwidth (m) of the smooth row lines;
    ``step``: their vertex spacing (m)."""
    from rowbag.sim.vines import read_vines_csv

    vines = read_vines_csv(path)
    zone = zone or zone_for(vines[0].latitude, vines[0].longitude)
    names = sorted({v.row for v in vines}, key=natural_key)
    xy = {n: latlon_to_utm(np.array([v.latitude for v in vines if v.row == n]),
                           np.array([v.longitude for v in vines if v.row == n]), zone) for n in names}
    xy = {n: p for n, p in xy.items() if len(p) >= 2}
    if len(xy) < 2:
        raise InputError(f"vine CSV {path}: fewer than two rows with two or more vines (no row gap)")
    dirs = []
    for p in xy.values():
        _, _, vt = np.linalg.svd(p - p.mean(0))
        dirs.append(vt[0])
    ref = dirs[0]
    axis = np.mean([d if d @ ref >= 0 else -d for d in dirs], axis=0)
    axis /= np.linalg.norm(axis)
    normal = np.array([-axis[1], axis[0]])
    origin = np.mean(np.vstack(list(xy.values())), axis=0)
    curves = {}
    for n, p in xy.items():
        s, d = (p - origin) @ axis, (p - origin) @ normal
        order = np.argsort(s, kind="stable")
        curves[n] = (s[order], d[order], p[order])
    names = sorted(curves, key=lambda n: float(np.mean(curves[n][1])))  # right to left across the axis

    def line(s_lo: float, s_hi: float, offsets: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray]:
        q = np.linspace(s_lo, s_hi, max(2, int(np.ceil((s_hi - s_lo) / step)) + 1))
        ds = [_local_linear(q, s, d, smoothing) for s, d in offsets]
        return q, np.mean(ds, axis=0) if len(ds) > 1 else ds[0]

    rows, gaps = [], []
    for n in names:
        s, d, p = curves[n]
        q, dq = line(s[0], s[-1], ((s, d),))
        rows.append(VineyardRow(n, p, RowLine(tuple(map(tuple, origin + np.outer(q, axis) + np.outer(dq, normal))), zone, n)))
    for a, b in zip(names, names[1:]):
        (sa, da, _), (sb, db, _) = curves[a], curves[b]
        lo, hi = max(sa[0], sb[0]), min(sa[-1], sb[-1])
        if hi - lo < step:
            continue  # the rows do not overlap along the axis
        q, dc = line(lo, hi, ((sa, da), (sb, db)))
        width = float(np.median(_local_linear(q, sb, db, smoothing) - _local_linear(q, sa, da, smoothing)))
        name = "|".join(sorted((a, b), key=natural_key))
        centre = RowLine(tuple(map(tuple, origin + np.outer(q, axis) + np.outer(dc, normal))), zone, name)
        gaps.append(RowGap(name, centre, width, left_row=b, right_row=a))
    if not gaps:
        raise InputError(f"vine CSV {path}: no two neighbouring rows overlap (no row gap)")
    return Vineyard(zone, rows, gaps)


def gap_of_fixes(en: np.ndarray, gaps: list[RowGap]) -> tuple[np.ndarray, np.ndarray]:
    """Index of the gap each (N, 2) UTM fix is in (-1: none) — between the gap's rows and within
    its surveyed length — and each fix's distance (m) to the nearest gap."""
    label = np.full(len(en), -1)
    best = np.full(len(en), np.inf)
    nearest = np.full(len(en), np.inf)
    for i, g in enumerate(gaps):
        along, lateral = g.centre.project(en)
        inside = (np.abs(lateral) < g.width / 2.0) & (along >= 0.0) & (along <= g.centre.length)
        take = inside & (np.abs(lateral) < best)
        label[take] = i
        best[take] = np.abs(lateral[take])
        nearest = np.minimum(nearest, g.centre.distance(en))
    return label, nearest
