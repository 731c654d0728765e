"""A track split into its passes through the rows: one bag (or one GNSS log) often drives
several rows, up one and down the next; each pass is scored on its own (thesis 6.2 tables: one row
per row driven).

Two ways to find them: through the gaps of a surveyed vineyard (``passes_through_gaps``: the gap
each fix is in, split where the rover turns), or from the track alone (``passes_from_track``:
the stretches between the turning points along the track's dominant axis, each with a straight
row fitted to its own aligned fixes — no survey, so the lateral error is the weave about the
driven line, not the offset from the true row centre).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks

from rowbag.geo import RowLine, UtmZone
from rowbag.vineyard import RowGap, gap_of_fixes

ALIGNED_DEG = 20.0  # a fix belongs to a pass when it moves within this angle of the row axis
MERGE_S = 2.0  # s; a shorter excursion out of a gap (GPS noise near a vine row) does not end a pass


@dataclass(frozen=True)
class Pass:
    """One pass: fixes ``i0..i1`` (inclusive) of the track against ``row`` directed the way the
    rover drove it."""

    index: int  # 1-based, in time order
    i0: int
    i1: int
    row: RowLine
    gap: str  # the gap (or fitted row) the pass drove
    direction: str  # "forward" (along the row's own direction) | "reverse"
    fitted: bool  # row fitted to the pass's own fixes (no survey)


def _runs(label: np.ndarray) -> list[tuple[int, int, int]]:
    """(start, end inclusive, value) of the runs of equal values."""
    if label.size == 0:
        return []
    cut = np.flatnonzero(np.diff(label) != 0) + 1
    starts = np.concatenate(([0], cut))
    ends = np.concatenate((cut - 1, [label.size - 1]))
    return [(int(a), int(b), int(label[a])) for a, b in zip(starts, ends)]


def _fill_short_excursions(t: np.ndarray, label: np.ndarray, max_s: float) -> np.ndarray:
    """Label runs of -1 shorter than ``max_s`` seconds between two runs of the same gap with it."""
    out = label.copy()
    runs = _runs(label)
    for k in range(1, len(runs) - 1):
        a, b, v = runs[k]
        if v < 0 and runs[k - 1][2] == runs[k + 1][2] >= 0 and t[min(b + 1, t.size - 1)] - t[max(a - 1, 0)] <= max_s:
            out[a:b + 1] = runs[k - 1][2]
    return out


def split_at_turns(s: np.ndarray, min_length: float) -> list[tuple[int, int]]:
    """Index ranges (inclusive) between the turning points of the coordinate ``s`` (extrema with a
    prominence of at least ``min_length`` metres): the monotone stretches of a back-and-forth drive."""
    if s.size < 2:
        return []
    turns = np.sort(np.concatenate([find_peaks(s, prominence=min_length)[0], find_peaks(-s, prominence=min_length)[0]]))
    edges = np.concatenate(([0], turns, [s.size - 1]))
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def passes_through_gaps(t: np.ndarray, en: np.ndarray, gaps: list[RowGap], min_length: float) -> list[Pass]:
    """Passes through the gaps of a surveyed vineyard: runs of fixes inside one gap, split where
    the rover turns inside it; runs covering less than ``min_length`` metres of the gap are left out."""
    label, _ = gap_of_fixes(en, gaps)
    label = _fill_short_excursions(t, label, MERGE_S)
    out: list[Pass] = []
    for a, b, g in _runs(label):
        if g < 0:
            continue
        gap = gaps[g]
        s, _ = gap.centre.project(en[a:b + 1])
        for i, j in split_at_turns(s, min_length):
            if abs(s[j] - s[i]) < min_length:
                continue
            forward = s[j] >= s[i]
            out.append(Pass(len(out) + 1, a + i, a + j, gap.centre if forward else gap.centre.reversed(),
                            gap.name, "forward" if forward else "reverse", fitted=False))
    return out


def _chord_velocity(t: np.ndarray, en: np.ndarray, span: float) -> np.ndarray:
    """(N, 2) velocity over a ``span``-second chord centred on each fix (GPS noise averaged)."""
    lo = np.clip(t - span / 2.0, t[0], t[-1])
    hi = np.clip(t + span / 2.0, t[0], t[-1])
    d = np.column_stack([np.interp(hi, t, en[:, k]) - np.interp(lo, t, en[:, k]) for k in (0, 1)])
    dt = np.where(hi - lo > 0, hi - lo, np.inf)
    return d / dt[:, None]


def passes_from_track(t: np.ndarray, en: np.ndarray, zone: UtmZone, min_length: float, min_speed: float,
                      span: float, gap_tolerance: float) -> list[Pass]:
    """Passes found from the track's geometry alone (rows driven up and down): the dominant axis
    of motion, the stretches between turning points along it, and per stretch a straight row
    fitted (total least squares) to its fixes that move along the axis. Passes whose fitted rows
    lie within ``gap_tolerance`` metres of each other across the axis share a gap name
    (``gap_1`` … from right to left of the axis)."""
    if t.size < 3:
        return []
    vel = _chord_velocity(t, en, span)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    moving = speed > min_speed
    if moving.sum() < 2:
        return []
    ang = np.arctan2(vel[moving, 1], vel[moving, 0])
    axis_angle = 0.5 * np.arctan2(np.sum(speed[moving] * np.sin(2 * ang)), np.sum(speed[moving] * np.cos(2 * ang)))
    axis = np.array([np.cos(axis_angle), np.sin(axis_angle)])
    normal = np.array([-axis[1], axis[0]])
    u = en @ axis
    cos_tol = np.cos(np.radians(ALIGNED_DEG))
    found = []
    for i, j in split_at_turns(u, min_length):
        sense = 1.0 if u[j] >= u[i] else -1.0
        sl = slice(i, j + 1)
        aligned = moving[sl] & ((vel[sl] @ (sense * axis)) > cos_tol * np.maximum(speed[sl], 1e-12))
        pts = en[sl][aligned]
        if len(pts) < 2:
            continue
        c = pts.mean(0)
        _, _, vt = np.linalg.svd(pts - c)
        d = vt[0] if vt[0] @ (sense * axis) >= 0 else -vt[0]
        s = (pts - c) @ d
        if s.max() - s.min() < min_length:
            continue
        row = RowLine.straight(tuple(c + s.min() * d), tuple(c + s.max() * d), zone)
        found.append((i, j, row, float(c @ normal), "forward" if sense > 0 else "reverse"))
    order = np.argsort([f[3] for f in found], kind="stable")
    gap_of: dict[int, int] = {}
    last, gap = None, 0
    for k in order:
        if last is None or found[k][3] - last > gap_tolerance:
            gap += 1
        gap_of[int(k)] = gap
        last = found[k][3]
    return [Pass(n + 1, i, j, RowLine(row.vertices, zone, f"gap_{gap_of[n]}"), f"gap_{gap_of[n]}", direction, fitted=True)
            for n, (i, j, row, _, direction) in enumerate(found)]
