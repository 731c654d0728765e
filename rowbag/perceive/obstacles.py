"""Obstacle points: occupied points inside the lane, for the NMPC's avoidance constraints."""

from __future__ import annotations

import numpy as np

from rowbag.perceive.grid import morphology, occupancy_grid
from rowbag.types import Line


def solid_cells(index: np.ndarray, shape: tuple[int, int, int], size: int) -> np.ndarray:
    """Mask of the voxels (linear ``index`` in a box of ``shape``) whose grid cell survives a
    morphological opening with a ``size`` x ``size`` square: parts of bodies at least that wide,
    not scattered blades or single noisy voxels. ``size`` <= 1 keeps every voxel."""
    if size <= 1 or index.size == 0:
        return np.ones(index.shape, bool)
    opened = morphology(occupancy_grid(index, shape), close=1, open_=size)  # opening only
    return opened.ravel()[index // shape[2]].astype(bool)


def inside_lane(xy: np.ndarray, left: Line, right: Line, margin: float) -> np.ndarray:
    """Points at least ``margin`` metres inside both border lines (perpendicular distance)."""
    x, y = xy[:, 0].astype(np.float64), xy[:, 1].astype(np.float64)
    nl = np.sqrt(1.0 + left.a * left.a)
    nr = np.sqrt(1.0 + right.a * right.a)
    below_left = (left.a * x + left.b - y) / nl >= margin
    above_right = (y - right.a * x - right.b) / nr >= margin
    return xy[below_left & above_right]


def thin_nearest(points: np.ndarray, max_count: int) -> np.ndarray:
    """At most ``max_count`` points: the nearest half exactly, the rest evenly by distance rank.

    Deterministic; the output is sorted by distance from the rover origin.
    """
    order = np.argsort(np.hypot(points[:, 0], points[:, 1]), kind="stable")
    if points.shape[0] <= max_count:
        return points[order]
    if max_count <= 0:
        return points[:0]
    near = (max_count + 1) // 2
    rest = order[near:]
    picks = rest[np.linspace(0, rest.size - 1, max_count - near).round().astype(np.int64)]
    return points[np.concatenate([order[:near], picks])]


def lane_obstacles(xy: np.ndarray, left: Line, right: Line, margin: float, max_count: int) -> np.ndarray:
    """(M, 2) float32 obstacle points, M <= max_count, nearest first."""
    return thin_nearest(inside_lane(xy, left, right, margin), max_count).astype(np.float32)
