"""Border points that have left the sensor's view, carried with the rover's odometry.

A forward camera sees a border only from ~1.5 m ahead (D435 at 1 m beside the row), so the
lane line at the rover is an extrapolation of a 2-3 m fit, and one canopy bulge at the far end
of the view tilts it by several degrees: a 5° slope error is 0.13 m at the rover. The border
points the previous frames saw just before they left the view are where the rover now is; with
them the fit interpolates. Each place is kept once, from the last frame that saw it: a frame
adds the previous frame's points that now lie nearer than its own nearest border point, and
drops kept points that are back in its view (after reversing or turning).
"""

from __future__ import annotations

import math

import numpy as np

from rowbag.perceive.lines import BorderFit
from rowbag.perceive.tracking import LEFT, RIGHT, Motion

_SIDES = (LEFT, RIGHT)


def _empty() -> np.ndarray:
    return np.zeros((0, 2), np.float32)


def moved(points: np.ndarray, m: Motion) -> np.ndarray:
    """Points of the previous rover frame in the current one (the rover moved by ``m``)."""
    if points.shape[0] == 0:
        return points
    c, s = math.cos(m.dyaw), math.sin(m.dyaw)
    px, py = points[:, 0] - np.float32(m.dx), points[:, 1] - np.float32(m.dy)
    return np.column_stack([c * px + s * py, -s * px + c * py]).astype(np.float32)


class BorderMemory:
    """Per side: the remembered points (out of view, rover frame) and the last frame's points."""

    def __init__(self, behind: float, cell: float = 0.05) -> None:
        self.behind = behind  # m behind base_link beyond which remembered points are dropped
        self.cell = cell  # m, the grid row a border point stands for (rows.voxel_size)
        self.kept: dict[str, np.ndarray] = {s: _empty() for s in _SIDES}
        self.last: dict[str, np.ndarray] = {s: _empty() for s in _SIDES}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BorderMemory):
            return NotImplemented
        return self.behind == other.behind and self.cell == other.cell and all(
            np.array_equal(self.kept[s], other.kept[s]) and np.array_equal(self.last[s], other.last[s]) for s in _SIDES)

    __hash__ = None  # type: ignore[assignment]  # mutable state

    def reset(self) -> None:
        for s in _SIDES:
            self.kept[s], self.last[s] = _empty(), _empty()

    def move(self, m: Motion | None) -> None:
        """Carry everything into the current frame; a motion that odometry did not measure (or
        none) is too coarse to place points by: forget them."""
        if m is None or not m.measured:
            self.reset()
            return
        for s in _SIDES:
            self.kept[s], self.last[s] = moved(self.kept[s], m), moved(self.last[s], m)

    def with_remembered(self, side: str, points: np.ndarray, min_points: int = 0) -> np.ndarray:
        """This frame's border points of ``side`` plus the remembered ones nearer than its nearest
        point (only when the frame has more than ``min_points``: memory never makes a border by
        itself); the last frame's points that now lie there join the memory. Call once per side
        and frame, after ``move``; ``commit`` then says which sides this frame may hand on."""
        last, kept = self.last[side], self.kept[side]
        # the frame's nearest point stands for its grid row: memory only below that row
        edge = float(points[:, 0].min()) - 0.5 * self.cell if points.shape[0] else math.inf
        if last.shape[0]:
            kept = np.concatenate([kept, last[last[:, 0] < edge]])
        # kept points back in the view (the rover reversed or turned) are this frame's to stand for
        kept = kept[(kept[:, 0] >= -self.behind) & (kept[:, 0] < edge)]
        self.kept[side], self.last[side] = kept, points.astype(np.float32, copy=False)
        return np.concatenate([points, kept]) if kept.shape[0] and points.shape[0] > min_points else points

    def commit(self, accepted: dict[str, bool], fits: dict[str, BorderFit]) -> None:
        """A side whose border the track did not accept this frame hands on no points; an
        accepted one only its fit's inliers (within 2.5 robust sigmas, as ``lines.robust_fit``
        counts them): a grass tuft or stray branch rejected while in view stays out."""
        for s in _SIDES:
            fit = fits.get(s)
            if not accepted.get(s, False) or fit is None:
                self.last[s] = _empty()
                continue
            p = self.last[s]
            r = p[:, 1] - (fit.line.a * p[:, 0] + fit.line.b)
            self.last[s] = p[np.abs(r) <= 2.5 * fit.sigma]
