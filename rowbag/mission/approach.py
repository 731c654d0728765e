"""Target approach geometry (thesis 5.3): the row frame and the reached test.

The row frame is fixed at the start of the row: origin at the rover's odometry pose, x axis along
the detected row direction (mean slope of the two lane lines, rotated into the odometry frame).
A target is reached when ``x_rover >= x_target + offset`` in that frame, i.e. the rover is side by
side with (or slightly past) the target. The last part of an approach relies on odometry alone,
as the target has left the camera's field of view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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

    def to_row(self, x: float, y: float) -> tuple[float, float]:
        """Odometry-frame point → (along-row, across-row) coordinates."""
        dx, dy = x - self.x0, y - self.y0
        c, s = math.cos(self.heading), math.sin(self.heading)
        return c * dx + s * dy, -s * dx + c * dy

    def reached(self, rover: Pose2D, target_xy: tuple[float, float], offset: float = 0.0) -> bool:
        """True when the rover is abeam or past the target: x_rover >= x_target + offset."""
        return self.to_row(rover.x, rover.y)[0] >= self.to_row(*target_xy)[0] + offset
