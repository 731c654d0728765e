"""What drives the simulated rover.

A :class:`Driver` is handed every new sensor frame (``on_frame``) and a control tick at the
control rate (``on_tick``); either may return a new command, or ``None`` to keep the last one.

- :class:`ScriptedDriver` follows the true lane centre (or an offset lane) with pure pursuit,
  speed noise and slow deliberate lateral offsets — a stand-in for a teleoperated or GPS-guided
  run. It reads ground truth (the true pose) and says so in its name.
- :class:`RowbagDriver` is rowbag's own pipeline (``rowbag.pipeline.Navigator``) in closed loop.
  It is fed only the simulated sensor frames — the values ``rowbag replay`` decodes from the
  bag — and never sees ground truth.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from rowbag.config import Config, SimConfig
from rowbag.sim.sensors import CloudFrame, OdomFrame, RgbdFrame, SensorFrame
from rowbag.sim.world import arc_lengths, sample_polyline
from rowbag.types import MissionEvent, Pose2D, Twist

DRIVERS = ("scripted", "rowbag")


class Driver(Protocol):
    name: str

    def on_frame(self, frame: SensorFrame) -> Twist | None: ...

    def on_tick(self, t: float) -> Twist | None: ...

    # Optional: ``finished -> bool``, true once the driver will only ever command v = w = 0
    # (the simulator then ends the run early).


def closest_arc_length(path: np.ndarray, xy: np.ndarray) -> float:
    """Arc length of the point of ``path`` (K, 2) closest to ``xy``."""
    a, b = path[:-1], path[1:]
    d = b - a
    length2 = np.maximum(np.sum(d * d, axis=1), 1e-12)
    u = np.clip(np.sum((xy - a) * d, axis=1) / length2, 0.0, 1.0)
    dist = np.linalg.norm(a + u[:, None] * d - xy, axis=1)
    i = int(np.argmin(dist))
    return float(arc_lengths(path)[i] + u[i] * np.sqrt(length2[i]))


def pure_pursuit(pose: Pose2D, target: np.ndarray, v: float) -> float:
    """Yaw rate that steers a unicycle at speed ``v`` through ``target`` (world x, y)."""
    dx, dy = target[0] - pose.x, target[1] - pose.y
    c, s = np.cos(pose.yaw), np.sin(pose.yaw)
    x_r, y_r = c * dx + s * dy, -s * dx + c * dy
    d2 = max(x_r * x_r + y_r * y_r, 1e-6)
    return float(v * 2.0 * y_r / d2)


class ScriptedDriver:
    """Pure pursuit on ``path`` (world polyline) shifted by ``offset`` (m, + = left) plus a slow
    sinusoidal deliberate offset; stops at the path's end."""

    name = "scripted"

    def __init__(self, path: np.ndarray, true_pose: Callable[[], Pose2D], cfg: SimConfig, rng: np.random.Generator,
                 offset: float = 0.0, stop_at: float | None = None) -> None:
        self.path = path
        self.true_pose = true_pose
        self.cfg = cfg
        self.rng = rng
        self.offset = offset
        self.length = arc_lengths(path)[-1] if stop_at is None else stop_at
        self._speed_err = 0.0
        self._phase = rng.uniform(0.0, 2 * np.pi)

    def lateral_offset(self, t: float) -> float:
        cfg = self.cfg
        wobble = cfg.offset_amplitude * np.sin(2 * np.pi * t / cfg.offset_period + self._phase) if cfg.offset_period > 0 else 0.0
        return self.offset + float(wobble)

    def on_frame(self, frame: SensorFrame) -> Twist | None:
        return None

    def on_tick(self, t: float) -> Twist | None:
        cfg = self.cfg
        pose = self.true_pose()
        s = closest_arc_length(self.path, np.array([pose.x, pose.y]))
        if s >= self.length:
            return Twist(t, 0.0, 0.0)
        dt = 1.0 / cfg.control_rate
        self._speed_err += -self._speed_err * dt / 2.0 + cfg.speed_noise * np.sqrt(dt) * self.rng.standard_normal()
        v = max(cfg.speed + self._speed_err, 0.0)
        point, tan = sample_polyline(self.path, np.array([s + cfg.lookahead]))
        target = point[0] + self.lateral_offset(t) * np.array([-tan[0, 1], tan[0, 0]])
        return Twist(t, v, pure_pursuit(pose, target, v))


class RowbagDriver:
    """rowbag's navigation pipeline in closed loop (sensor frames only, no ground truth)."""

    name = "rowbag"

    def __init__(self, cfg: Config) -> None:
        from rowbag.pipeline import Navigator

        self.navigator = Navigator(cfg, wait_for_start=False)
        self.events: list[MissionEvent] = []
        self.states: list[tuple[float, str]] = []  # (stamp, mission state) per cloud frame

    def on_frame(self, frame: SensorFrame) -> Twist | None:
        nav = self.navigator
        if isinstance(frame, OdomFrame):
            nav.on_odometry(frame.odom)
        elif isinstance(frame, RgbdFrame):
            self.events += nav.on_rgbd(frame.rgb, frame.depth, frame.intrinsics, frame.cam_to_base)
        elif isinstance(frame, CloudFrame):
            result = nav.on_cloud(frame.cloud, frame.sensor_to_base)
            self.events += result.events
            self.states.append((result.stamp, result.mission_state))
            return result.command
        return None

    def on_tick(self, t: float) -> Twist | None:
        return None

    @property
    def finished(self) -> bool:
        """The mission is over (end of row, cancelled or failed): only v = w = 0 follows."""
        return self.navigator.mission_finished
