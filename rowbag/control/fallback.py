"""Fallback controller (thesis 5.1): back to the last good lane centre, then turn to the row.

A proportional controller on odometry poses. Phase ``approach`` drives (forwards or in reverse,
whichever faces the goal) to the goal position, turning on the spot first when the heading error
is large so the rover does not arc into the vines; phase ``align`` rotates in place to the row
yaw. ``done`` when both tolerances hold; ``failed`` after ``timeout`` seconds. The mission tree's
Fallback leaf (rowbag.mission.tree) starts it (rows misaligned / lost) and stops it (``cancel``) when rows are seen.
"""

from __future__ import annotations

import math

import numpy as np

from rowbag.geometry import wrap_angle
from rowbag.config import FallbackConfig
from rowbag.types import Line, Pose2D

IDLE, APPROACH, ALIGN, DONE, FAILED = "idle", "approach", "align", "done", "failed"


def lane_centre_pose(lane_left: Line, lane_right: Line, rover_pose: Pose2D) -> Pose2D:
    """The point of the lane mid line closest to the rover, with the row yaw, in the rover pose's frame.

    Mid line y = a x + b with a, b the means of the two lane lines (rover frame); its foot point
    from the origin is (-a b, b) / (1 + a^2); the row yaw is atan(a) (rows point away from the
    rover). ``rover_pose`` is the odometry pose at the lines' stamp.
    """
    a = (lane_left.a + lane_right.a) / 2.0
    b = (lane_left.b + lane_right.b) / 2.0
    fx, fy = -a * b / (1.0 + a * a), b / (1.0 + a * a)
    c, s = math.cos(rover_pose.yaw), math.sin(rover_pose.yaw)
    return Pose2D(
        rover_pose.x + c * fx - s * fy,
        rover_pose.y + s * fx + c * fy,
        wrap_angle(rover_pose.yaw + math.atan(a)),
    )


class FallbackController:
    """``start(goal, now, stamp)`` then ``step(now, stamp) -> (v, w, done)`` until done or failed."""

    def __init__(self, cfg: FallbackConfig | None = None):
        self.cfg = cfg or FallbackConfig()
        self.phase = IDLE
        self.goal: Pose2D | None = None
        self._t_start: float | None = None
        self._elapsed = 0.0

    @property
    def active(self) -> bool:
        return self.phase in (APPROACH, ALIGN)

    @property
    def failed(self) -> bool:
        return self.phase == FAILED

    def start(self, goal: Pose2D, now: Pose2D, stamp: float | None = None) -> None:
        """Begin a recovery towards ``goal`` (odometry frame) from the current pose ``now``."""
        self.goal = goal
        self._t_start = stamp
        self._elapsed = 0.0
        self.phase = APPROACH if self._distance(now) > self.cfg.position_tolerance else ALIGN

    def cancel(self) -> None:
        """Hand control back (rows visible again)."""
        self.phase = IDLE
        self.goal = None

    def step(self, now: Pose2D, stamp: float | None = None, dt: float = 0.0) -> tuple[float, float, bool]:
        """One control step. Time for the timeout comes from ``stamp`` (seconds) when given, else
        from accumulating ``dt``. Returns ``(0, 0, True)`` when done or failed (see ``failed``)."""
        if not self.active or self.goal is None:
            return 0.0, 0.0, self.phase in (DONE, FAILED)
        if stamp is not None and self._t_start is None:
            self._t_start = stamp
        self._elapsed = (stamp - self._t_start) if (stamp is not None and self._t_start is not None) else self._elapsed + dt
        if self._elapsed > self.cfg.timeout:
            self.phase = FAILED
            return 0.0, 0.0, True
        if self.phase == APPROACH:
            if self._distance(now) <= self.cfg.position_tolerance:
                self.phase = ALIGN
            else:
                v, w = self._approach(now)
                return v, w, False
        yaw_err = wrap_angle(self.goal.yaw - now.yaw)
        if abs(yaw_err) <= self.cfg.yaw_tolerance:
            self.phase = DONE
            return 0.0, 0.0, True
        return 0.0, self._clip_w(self.cfg.k_ang * yaw_err), False

    # ------------------------------------------------------------------ internals
    def _distance(self, now: Pose2D) -> float:
        assert self.goal is not None
        return math.hypot(self.goal.x - now.x, self.goal.y - now.y)

    def _approach(self, now: Pose2D) -> tuple[float, float]:
        assert self.goal is not None
        dx, dy = self.goal.x - now.x, self.goal.y - now.y
        dist = math.hypot(dx, dy)
        err = wrap_angle(math.atan2(dy, dx) - now.yaw)
        reverse = abs(err) > math.pi / 2.0
        axis_err = wrap_angle(err - math.pi) if reverse else err  # error of the axis we drive along
        w = self._clip_w(self.cfg.k_ang * axis_err)
        if abs(axis_err) > self.cfg.turn_in_place:
            return 0.0, w
        v = float(np.clip(self.cfg.k_lin * dist * math.cos(axis_err), 0.0, self.cfg.v_max))
        return (-v if reverse else v), w

    def _clip_w(self, w: float) -> float:
        return float(np.clip(w, -self.cfg.w_max, self.cfg.w_max))
