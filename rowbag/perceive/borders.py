"""Contours → left / right row borders (thesis 5.2.1, step 4 and 5 of the second list).

- one contour: split it on an evident far hole (the farthest point the sensor sees between the
  crops is the separator); else the side seen in the previous frame; else the cluster's trend;
- two contours: left and right;
- more: the two extreme zones are left and right, the others are merged, one at a time, into the
  closer of the two;
then, per grid row (x), the point of each cluster facing the lane (left: smallest y, right:
largest y) is its border.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from rowbag.perceive.grid import Shadow
from rowbag.perceive.lines import is_misaligned, median
from rowbag.perceive.tracking import through_footprint
from rowbag.types import Line

LEFT, RIGHT, BOTH = "left", "right", "both"


@dataclass
class SideMemory:
    """What the previous frame saw (part of RowState)."""

    last_side: str | None = None  # "left" | "right" | "both" | None
    last_left: Line | None = None
    last_right: Line | None = None


@dataclass(frozen=True)
class PairRule:
    """When two clusters lie on one side of the rover and one line within ``max_angle_deg`` of
    the heading, clear of the footprint (``half_length`` x ``half_width``), runs through both,
    they are one border (rows.tracking: on): e.g. two trunks of one row, the other row out of
    the camera's view, from a turned rover at a row entrance."""

    max_angle_deg: float
    half_length: float
    half_width: float

    def side_of(self, xy: np.ndarray, upper: np.ndarray, lower: np.ndarray) -> str | None:
        """LEFT or RIGHT when the pair is one border on that side, else None."""
        yu, yl = float(xy[upper, 1].mean()), float(xy[lower, 1].mean())
        if (yu > 0) != (yl > 0):
            return None
        pts = np.take(xy, np.concatenate([upper, lower]), axis=0).astype(np.float64)
        if np.ptp(pts[:, 0]) <= 1e-6:
            return None
        a, b = np.polyfit(pts[:, 0], pts[:, 1], 1)
        line, side = Line(float(a), float(b)), (LEFT if yu > 0 else RIGHT)
        if is_misaligned(line, self.max_angle_deg) or through_footprint(line, side, self.half_length, self.half_width):
            return None
        return side


@dataclass
class Sides:
    left: np.ndarray  # indices of the kept points in the left cluster
    right: np.ndarray
    how: str  # "two" | "many" | "hole" | "memory" | "pair" | "trend" | "none"


def facing_border(xy: np.ndarray, row: np.ndarray, idx: np.ndarray, side: str) -> np.ndarray:
    """Indices (subset of ``idx``) of the cluster's lane-facing point in each grid row, in row
    order; ties go to the earlier index in ``idx``. Left faces the lane with its smallest y."""
    if idx.size == 0:
        return idx
    r = row[idx]
    if r.size > 1 and not bool((r[1:] >= r[:-1]).all()):  # the pipeline's clusters come sorted
        order = np.argsort(r, kind="stable")
        r, members = r[order], idx[order]
    else:
        members = idx
    key = xy[members, 1] if side == LEFT else -xy[members, 1]
    starts = np.flatnonzero(np.concatenate(([True], r[1:] != r[:-1])))  # np.r_: ~10 us a call
    best = np.minimum.reduceat(key, starts)
    group = np.repeat(np.arange(starts.size), np.diff(np.append(starts, r.size)))
    hits = np.flatnonzero(key == best[group])
    return members[hits[np.concatenate(([True], group[hits[1:]] != group[hits[:-1]]))]]


def assign_sides(
    xy: np.ndarray,
    row: np.ndarray,
    point_label: np.ndarray,
    contours: list[np.ndarray],
    shadow: Shadow,
    sensor_xy: tuple[float, float],
    memory: SideMemory,
    hole_min_gap: float,
    hole_run_fraction: float,
    min_border_points: int,
    pair_rule: PairRule | None = None,
) -> Sides:
    """Split the kept points into the left and right clusters (labels from ``grid.contours``)."""
    ids = np.flatnonzero(np.bincount(point_label, minlength=len(contours) + 1)[1:]) + 1
    order_by_label = np.argsort(point_label, kind="stable")
    bounds = np.searchsorted(point_label[order_by_label], np.append(ids, ids[-1:] + 1) if ids.size else ids)
    clusters = [np.sort(order_by_label[bounds[i]:bounds[i + 1]]) for i in range(ids.size)]
    empty = np.zeros(0, np.int64)
    if not clusters:
        return Sides(empty, empty, "none")
    if len(clusters) == 1:
        (only,) = clusters
        split = _split_on_hole(xy, row, only, shadow, sensor_xy, hole_min_gap, hole_run_fraction,
                               min_border_points)
        if split is not None:
            return Sides(split[0], split[1], "hole")
        side, how = _side_of_single(np.take(xy, only, axis=0), memory)
        return Sides(only, empty, how) if side == LEFT else Sides(empty, only, how)
    mean_y = np.array([xy[c, 1].mean() for c in clusters])
    order = np.argsort(-mean_y, kind="stable")  # left (largest y) first
    if len(clusters) == 2:
        return _two_sides(xy, clusters[order[0]], clusters[order[1]], memory, pair_rule)
    return _merge_into_extremes(clusters, [contours[k - 1] for k in ids], order)


def _two_sides(xy: np.ndarray, upper: np.ndarray, lower: np.ndarray, memory: SideMemory,
               pair_rule: PairRule | None = None) -> Sides:
    """Two clusters: the seed's left (larger y) and right, unless the previous frame's border
    lines put both nearer the same one; then both are that side (our addition). The rover moves
    centimetres between frames, so the nearer line is the better guess: at the end of a row, with
    the rover turned towards the right row, the right row and a post beyond it were the two
    clusters; the row became the "left" border, memory kept it there and the lane moved into the
    next row gap."""
    if memory.last_left is not None and memory.last_right is not None:
        sides = [_nearer_line(np.take(xy, c, axis=0), memory) for c in (upper, lower)]  # ~10x xy[c]
        if sides[0] == sides[1]:
            return _both_on(sides[0], upper, lower, "memory")
    elif pair_rule is not None:  # no fresh lines to go by: one border when the pair's geometry says so
        side = pair_rule.side_of(xy, upper, lower)
        if side is not None:
            return _both_on(side, upper, lower, "pair")
    return Sides(upper, lower, "two")


def _both_on(side: str, upper: np.ndarray, lower: np.ndarray, how: str) -> Sides:
    """Both clusters as the one border on ``side``."""
    both, empty = np.sort(np.concatenate([upper, lower])), np.zeros(0, np.int64)
    return Sides(both, empty, how) if side == LEFT else Sides(empty, both, how)


def _nearer_line(xy: np.ndarray, memory: SideMemory) -> str:
    """LEFT or RIGHT: which of the previous frame's border lines the points lie nearer (median)."""
    assert memory.last_left is not None and memory.last_right is not None
    dl = median(np.abs(xy[:, 1] - memory.last_left.y(xy[:, 0])))
    dr = median(np.abs(xy[:, 1] - memory.last_right.y(xy[:, 0])))
    return LEFT if dl <= dr else RIGHT


def _merge_into_extremes(clusters: list[np.ndarray], outlines: list[np.ndarray], order: np.ndarray) -> Sides:
    """Seed: "the remaining contours are iteratively united with the closest one" (of the two
    extremes as they grow); distance = nearest pair of outline cells."""
    members = {LEFT: [int(order[0])], RIGHT: [int(order[-1])]}
    reach = {side: OutlineDistance(outlines, members[side][0]) for side in (LEFT, RIGHT)}
    rest = [int(k) for k in order[1:-1]]
    gaps = {(k, side): reach[side].to(outlines[k]) for k in rest for side in (LEFT, RIGHT)}
    while rest:
        k, side = min(((k, side) for k in rest for side in (LEFT, RIGHT)), key=lambda ks: (gaps[ks], ks))
        members[side].append(k)
        rest.remove(k)
        reach[side].add(outlines[k])
        for j in rest:
            gaps[(j, side)] = reach[side].to(outlines[j])
    left = np.sort(np.concatenate([clusters[k] for k in members[LEFT]]))
    right = np.sort(np.concatenate([clusters[k] for k in members[RIGHT]]))
    return Sides(left, right, "many")


class OutlineDistance:
    """Euclidean distance (in cells) from any grid cell to the nearest cell of a growing set of
    outlines: OpenCV's exact distance transform (``DIST_MASK_PRECISE``) over the outlines'
    bounding grid, recomputed when an outline is added. ``to(outline)`` is the nearest pair
    distance between that outline and the set (what a k-d tree query would return, without
    scipy.spatial's 0.4 s import in the middle of a replay)."""

    def __init__(self, outlines: list[np.ndarray], first: int) -> None:
        ij = np.vstack(outlines)
        self._free = np.full(tuple(int(v) for v in ij.max(axis=0) + 1), 255, np.uint8)
        self.add(outlines[first])

    def add(self, outline: np.ndarray) -> None:
        self._free[outline[:, 0], outline[:, 1]] = 0
        self._dist = cv2.distanceTransform(self._free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)

    def to(self, outline: np.ndarray) -> float:
        return float(self._dist[outline[:, 0], outline[:, 1]].min())


def _split_on_hole(
    xy: np.ndarray,
    row: np.ndarray,
    idx: np.ndarray,
    shadow: Shadow,
    sensor_xy: tuple[float, float],
    min_gap: float,
    run_fraction: float,
    min_points: int,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Left/right halves of one contour split by the ray to the farthest visible point, or None.

    The hole is evident when the sensor sees far into the zone (the deepest run of angular bins)
    and, on both sides of that ray, lane-facing borders stand at least ``min_gap`` apart.
    """
    free = shadow.free_range
    finite = np.isfinite(free)
    if not finite.any():
        return None
    depth = np.where(finite, free, -np.inf)
    peak = int(np.argmax(depth))
    lo, hi = _run_around(depth >= run_fraction * depth[peak], peak)
    separator = ((lo + hi + 1) / 2.0) * shadow.bin_width - math.pi
    ang = np.arctan2(xy[idx, 1] - sensor_xy[1], xy[idx, 0] - sensor_xy[0])
    rel = (ang - separator + math.pi) % (2 * math.pi) - math.pi
    left, right = idx[rel > 0], idx[rel <= 0]
    if left.size < min_points or right.size < min_points:
        return None
    bl = facing_border(xy, row, left, LEFT)
    br = facing_border(xy, row, right, RIGHT)
    common, il, ir = np.intersect1d(row[bl], row[br], return_indices=True)
    if common.size < min_points:
        return None
    gap = median(xy[bl[il], 1] - xy[br[ir], 1])
    return (left, right) if gap >= min_gap else None


def _run_around(mask: np.ndarray, at: int) -> tuple[int, int]:
    """First and last index (unwrapped, may leave [0, n)) of the circular True run holding ``at``."""
    n = mask.size
    off = np.flatnonzero(~mask)
    if off.size == 0:
        return at - n // 2, at - n // 2 + n - 1
    k = int(np.searchsorted(off, at))
    hi = (off[k] if k < off.size else off[0] + n) - 1
    lo = (off[k - 1] if k > 0 else off[-1] - n) + 1
    return int(lo), int(hi)


def _side_of_single(xy: np.ndarray, memory: SideMemory) -> tuple[str, str]:
    """Side of a lone cluster: the nearer of the previous frame's two border lines (geometry:
    the rover moves centimetres between frames), else the side seen alone last frame, else the
    sign of the cluster's main trend line at the rover (x = 0).

    The side-seen-alone rule came first before: when the rover turned towards one row and the
    camera lost the other, the next lone cluster (the other row) inherited the wrong side, the
    lines flipped across the rover and it turned into the row (right-lane starts)."""
    if memory.last_left is not None and memory.last_right is not None:
        return _nearer_line(xy, memory), "memory"
    if memory.last_side in (LEFT, RIGHT):
        return memory.last_side, "memory"
    if np.ptp(xy[:, 0]) > 1e-6:
        a, b = np.polyfit(xy[:, 0].astype(np.float64), xy[:, 1].astype(np.float64), 1)
    else:
        b = float(np.mean(xy[:, 1]))
    return (LEFT if b > 0 else RIGHT), "trend"
