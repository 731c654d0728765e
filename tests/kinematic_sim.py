"""A tiny kinematic closed-loop simulator for the control tests (no point clouds).

Lane lines and obstacle points live in the world frame; every step they are transformed into the
rover frame, handed to the controller, and the rover is moved with the controller's command by the
same discrete unicycle model the NMPC predicts with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from rowbag.control.unicycle import rk4_step, state_from_pose, yaw_of
from rowbag.types import Line


@dataclass(frozen=True)
class WorldLine:
    """A straight line in the world frame through ``point`` with direction angle ``angle``."""

    point: tuple[float, float]
    angle: float

    def in_rover_frame(self, pose: np.ndarray) -> Line:
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = self.point[0] - x, self.point[1] - y
        px, py = c * dx + s * dy, -s * dx + c * dy
        a = math.tan(self.angle - yaw)
        return Line(a, py - a * px)


LaneModel = Callable[[np.ndarray], tuple[WorldLine, WorldLine]]  # rover pose (x, y, yaw) -> lane lines


def straight_lane(width: float, centre_y: float = 0.0) -> LaneModel:
    """A lane along world +x: left line y = centre + w/2, right y = centre - w/2."""
    return lambda pose: (WorldLine((0.0, centre_y + width / 2), 0.0), WorldLine((0.0, centre_y - width / 2), 0.0))


def arc_lane(radius: float, width: float) -> LaneModel:
    """A left-turning circular lane: centre line = circle of ``radius`` around (0, radius), starting
    at the origin heading +x. Each step the lane lines are the tangents at the rover's closest
    point (what a straight-line row fit sees), i.e. they are updated every step."""

    def lines(pose: np.ndarray):
        phi = math.atan2(pose[1] - radius, pose[0]) + math.pi / 2  # tangent direction at closest point
        r_hat = np.array([math.sin(phi), -math.cos(phi)])  # outward (right-hand) normal
        c = np.array([0.0, radius])
        left = c + r_hat * (radius - width / 2)
        right = c + r_hat * (radius + width / 2)
        return WorldLine(tuple(left), phi), WorldLine(tuple(right), phi)

    return lines


def box_points(m: int, centre: tuple[float, float], side: float) -> np.ndarray:
    """``m`` points evenly on the perimeter of a square box (a fruit box seen from above)."""
    t = np.arange(m) / max(m, 1) * 4.0
    edge, f = np.floor(t).astype(int), t - np.floor(t)
    h = side / 2
    x = np.choose(edge, [-h + 2 * h * f, np.full(m, h), h - 2 * h * f, np.full(m, -h)])
    y = np.choose(edge, [np.full(m, -h), -h + 2 * h * f, np.full(m, h), h - 2 * h * f])
    return np.column_stack([x + centre[0], y + centre[1]])


def right_half(left: Line, right: Line) -> tuple[Line, Line]:
    """Eq. 5.5: the right lane uses the row mid line as its left line."""
    return Line((left.a + right.a) / 2, (left.b + right.b) / 2), right


@dataclass
class SimLog:
    poses: list[np.ndarray] = field(default_factory=list)  # world x, y, yaw before each step
    commands: list[tuple[float, float]] = field(default_factory=list)
    results: list = field(default_factory=list)

    @property
    def xyyaw(self) -> np.ndarray:
        return np.array(self.poses)


def to_rover(points_world: np.ndarray, pose: np.ndarray) -> np.ndarray:
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(points_world, float) - [x, y]
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def run(controller, lane_model, pose0=(0.0, 0.0, 0.0), steps: int = 50, dt: float = 0.2,
        obstacles_world: np.ndarray | None = None, lane: str = "middle") -> SimLog:
    """Close the loop for ``steps`` steps of ``dt``; returns the log."""
    state = state_from_pose(*pose0)
    last = (0.0, 0.0)
    log = SimLog()
    obst = np.zeros((0, 2)) if obstacles_world is None else np.asarray(obstacles_world, float)
    for _ in range(steps):
        pose = np.array([state[0], state[1], float(yaw_of(state[2], state[3]))])
        wl, wr = lane_model(pose)
        left, right = wl.in_rover_frame(pose), wr.in_rover_frame(pose)
        if lane == "right":
            left, right = right_half(left, right)
        res = controller.solve(left, right, to_rover(obst, pose) if len(obst) else np.zeros((0, 2)), last)
        last = (res.v, res.w)
        log.poses.append(pose)
        log.commands.append(last)
        log.results.append(res)
        state = rk4_step(state, np.array(last), dt)
    return log
