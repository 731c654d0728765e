"""Obstacle points remembered in the odometry frame: persistence while in view, forgotten when
the sensor sees their place free again (issue 15).

The row detector's obstacle points are per frame; a body the sensor stops seeing close in (a
LIDAR's lowest beam, a camera's near limit) must still be avoided, and a blade of grass that
passed the solidity test once must not stop the rover. Each remembered point (one per
``cell`` of the odometry frame) carries

- ``views``: consecutive frames in which it was seen while in view (capped at ``min_views``);
  only points with ``min_views`` views are handed to the NMPC, this frame's included. A point
  whose place is in view but not seen again before it is confirmed is dropped: a body is seen
  in several consecutive frames at the same place.
- ``misses``: frames in which its place was seen free (``ObstacleView.free``: the ground seen
  there and nothing standing on it) and no obstacle point lay within ``confirm`` of it; reset
  when it is seen again. After ``forget_after`` such frames a confirmed point is forgotten. A
  place out of view (behind the sensor's near limit, beyond its field of view, occluded) or
  seen but not free (a body the test did not take for one this frame) gives no evidence
  against it: the point stays until passed or out of reach.

Static world assumed. Without a view (``view=None``) there is no negative evidence: unconfirmed
points wait for their next view, confirmed ones stay until passed.
"""

from __future__ import annotations

import math

import numpy as np

from rowbag.types import ObstacleView, Pose2D


def rover_to_odom(pose: Pose2D) -> tuple[np.ndarray, np.ndarray]:
    """(rotation (2, 2), origin (2,)) of the rover frame at ``pose`` in the odometry frame:
    odom = rover @ rotation.T + origin, rover = (odom - origin) @ rotation."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    return np.array([[c, -s], [s, c]]), np.array([pose.x, pose.y])


def straight_free_distance(points: np.ndarray, radius: float) -> float:
    """How far the rover can drive straight ahead (+x) before one of ``points`` (rover frame,
    (M, 2)) comes within ``radius`` of base_link (inf: none on the way; 0: one already is)."""
    if len(points) and (np.hypot(points[:, 0], points[:, 1]) < radius).any():
        return 0.0
    ahead = points[(points[:, 0] > 0) & (np.abs(points[:, 1]) < radius)]
    if len(ahead) == 0:
        return math.inf
    return max(float(np.min(ahead[:, 0] - np.sqrt(radius**2 - ahead[:, 1] ** 2))), 0.0)


class ObstacleMemory:
    """``update(points (M, 2) rover frame, pose, view) -> (K, 2)`` rover frame: the confirmed
    points (see the module doc), one per grid cell (this frame's first), dropping those behind
    the rover (x < -``behind``) or farther than ``reach``. A point counts as seen again when
    this frame has a point within ``confirm`` = 2 cells of it (sensor noise, odometry)."""

    def __init__(self, cell: float, reach: float, behind: float, min_views: int = 1, forget_after: int = 0):
        self.cell, self.reach, self.behind = cell, reach, behind
        self.min_views = max(int(min_views), 1)
        self.forget_after = int(forget_after)  # 0: never forget on negative evidence
        self.confirm = 2.0 * cell
        self.clear()

    def clear(self) -> None:
        self._world = np.zeros((0, 2))
        self._views = np.zeros(0, np.int64)
        self._misses = np.zeros(0, np.int64)

    def _match(self, current: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(index of the nearest remembered point within ``confirm`` per current point, -1 if
        none; per remembered point: a current point lies within ``confirm``)."""
        nearest = np.full(len(current), -1, np.int64)
        hit = np.zeros(len(self._world), bool)
        if len(current) and len(self._world):
            d = np.linalg.norm(current[:, None, :] - self._world[None, :, :], axis=2)  # (M, K)
            near = d <= self.confirm
            k = np.argmin(d, axis=1)
            ok = near[np.arange(len(current)), k]
            nearest[ok] = k[ok]
            hit = near.any(axis=0)
        return nearest, hit

    def update(self, points: np.ndarray, pose: Pose2D, view: ObstacleView | None = None) -> np.ndarray:
        rot, origin = rover_to_odom(pose)
        current = np.asarray(points, float).reshape(-1, 2) @ rot.T + origin
        nearest, hit = self._match(current)
        cap = self.min_views  # counts above it carry no information
        cur_views = np.ones(len(current), np.int64)
        cur_views[nearest >= 0] += self._views[nearest[nearest >= 0]]
        old_views = np.where(hit, self._views + 1, self._views)
        old_misses = np.where(hit, 0, self._misses)
        old_keep = np.ones(len(self._world), bool)
        if view is not None and len(self._world):
            local_old = (self._world - origin) @ rot
            confirmed = self._views >= self.min_views
            in_view = view.covers(local_old) & ~hit
            old_keep &= ~(in_view & ~confirmed)  # in view, not seen again at the same place: not a body
            free = view.shows_free(local_old) & ~hit
            old_misses = np.where(free, old_misses + 1, old_misses)
            if self.forget_after > 0:
                old_keep &= old_misses < self.forget_after  # its place seen free again and again
        world = np.vstack([current, self._world[old_keep]])
        views = np.minimum(np.concatenate([cur_views, old_views[old_keep]]), cap)
        misses = np.concatenate([np.zeros(len(current), np.int64), old_misses[old_keep]])
        local = (world - origin) @ rot
        keep = (local[:, 0] >= -self.behind) & (np.hypot(local[:, 0], local[:, 1]) <= self.reach)
        world, local, views, misses = world[keep], local[keep], views[keep], misses[keep]
        _, first = np.unique(np.floor(world / self.cell).astype(np.int64), axis=0, return_index=True)
        first = np.sort(first)  # this frame's points first, then memory in insertion order
        self._world, self._views, self._misses = world[first], views[first], misses[first]
        return local[first][views[first] >= self.min_views]

    def free_distance(self, pose: Pose2D, radius: float) -> float:
        """How far the rover at ``pose`` can drive straight ahead before a confirmed point comes
        within ``radius`` of base_link (inf: none; 0: one is already that close)."""
        rot, origin = rover_to_odom(pose)
        return straight_free_distance(((self._world - origin) @ rot)[self._views >= self.min_views], radius)


__all__ = ["ObstacleMemory", "rover_to_odom", "straight_free_distance"]
