"""Target approach geometry (thesis 5.3): the row frame and the reached test.

The row frame is fixed at the start of the row: origin at the rover's odometry pose, x axis along
the detected row direction (mean slope of the two lane lines, rotated into the odometry frame).
A target is reached when ``x_rover >= x_target + offset`` in that frame, i.e. the rover is side by
side with (or slightly past) the target. The last part of an approach relies on odometry alone,
as the target has left the camera's field of view.

Odometry yaw drifts (a gyro bias of 0.01 rad/s turns the odometry frame by 0.3 rad over half a
row), so a heading fixed once at the row start no longer points along the row: targets seen later
drift across the frame (a box 0.8 m beside the lane ended 2.9 m "off the row") and along-row
distances shrink. The frame's heading therefore follows the row direction seen in each frame
where both lane lines agree (``follow``); the origin stays, and along-row differences between the
rover and a target, the only thing compared, do not depend on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rowbag.perceive.lines import with_margin
from rowbag.types import Line, Pose2D


def row_heading(pose: Pose2D, lane_left: Line, lane_right: Line) -> float:
    """Row direction in the odometry frame: rover yaw + angle of the mean lane slope."""
    return pose.yaw + math.atan(0.5 * (lane_left.a + lane_right.a))


@dataclass(frozen=True)
class RowFrame:
    """A fixed frame in odometry coordinates: origin (x0, y0), x axis at ``heading``."""

    x0: float
    y0: float
    heading: float

    @classmethod
    def at_row_start(cls, pose: Pose2D, lane_left: Line, lane_right: Line) -> RowFrame:
        return cls(pose.x, pose.y, row_heading(pose, lane_left, lane_right))

    def follow(self, heading: float, gain: float, max_step: float = math.inf) -> RowFrame:
        """The frame turned by ``gain`` (0-1) of the way towards the observed row ``heading``, by
        at most ``max_step`` rad."""
        err = math.remainder(heading - self.heading, 2.0 * math.pi)
        step = max(-max_step, min(max_step, gain * err))
        return RowFrame(self.x0, self.y0, self.heading + step)

    def to_row(self, x: float, y: float) -> tuple[float, float]:
        """Odometry-frame point → (along-row, across-row) coordinates."""
        dx, dy = x - self.x0, y - self.y0
        c, s = math.cos(self.heading), math.sin(self.heading)
        return c * dx + s * dy, -s * dx + c * dy

    def reached(self, rover: Pose2D, target_xy: tuple[float, float], offset: float = 0.0) -> bool:
        """True when the rover is abeam or past the target: x_rover >= x_target + offset."""
        return self.to_row(rover.x, rover.y)[0] >= self.to_row(*target_xy)[0] + offset

    def offset_from(self, rover: Pose2D, target_xy: tuple[float, float]) -> tuple[float, float]:
        """(along, across) position of the target relative to the rover, in row directions."""
        xr, yr = self.to_row(rover.x, rover.y)
        xt, yt = self.to_row(*target_xy)
        return xt - xr, yt - yr


def lanes_agree(lane_left: Line, lane_right: Line, max_spread_deg: float) -> bool:
    """The two lane lines point the same way within ``max_spread_deg``: their mean direction is a
    usable row direction (a line bent by a box or a gap in the canopy is not)."""
    return abs(math.atan(lane_left.a) - math.atan(lane_right.a)) <= math.radians(max_spread_deg)


def coast_command(v: float, yaw: float, row_heading: float, k: float, w_max: float, max_error: float) -> tuple[float, float]:
    """(v, w) to drive on without lane lines along ``row_heading``: w = k * heading error, bounded
    by ``w_max``; v = 0 (turn on the spot) while the error exceeds ``max_error`` rad, so a rover
    that swerved before the rows dropped out does not coast on at its own heading into a post."""
    err = math.remainder(row_heading - yaw, 2.0 * math.pi)
    w = max(-w_max, min(w_max, k * err))
    return (v if abs(err) <= max_error else 0.0), w


def row_gap_lanes(left: Line, right: Line, lane_left: Line, lane_right: Line) -> tuple[Line, Line]:
    """Lane lines spanning the whole row gap: both borders moved in by the safety margin that
    the (side) lane lines keep from their own border (eq. 5.4 / 5.5 / 5.6 undone for the side).
    In the middle lane this returns the lane lines themselves; in the right lane the centre line
    is replaced by the left border moved in by the same margin as the right one (the left lane
    alike). Used to pass an obstacle that blocks a side lane (MissionConfig.blocked_after_s)."""
    m_left = (left.b - lane_left.b) / math.sqrt(1.0 + left.a * left.a)
    m_right = (lane_right.b - right.b) / math.sqrt(1.0 + right.a * right.a)
    return with_margin(left, right, min(m_left, m_right))
