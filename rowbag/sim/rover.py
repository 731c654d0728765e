"""Rover kinematics: a unicycle with velocity/acceleration limits, actuator lag and wheel slip.

Presets from the seed's tables 6.1 (Jackal) and 6.2 (Husky): footprint and maximum speed.
Acceleration limits, yaw-rate limits and actuator time constants are not in the tables; ours
are documented on the presets. The rover rides on the terrain: z, roll and pitch follow the
ground slope under base_link.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rowbag.sim.world import Terrain
from rowbag.types import Pose2D


@dataclass(frozen=True)
class RoverSpec:
    name: str
    length: float  # m (table 6.1 / 6.2 external dimensions)
    width: float  # m
    height: float  # m
    v_max: float  # m/s (table "max speed")
    w_max: float  # rad/s (ours)
    a_max: float  # m/s^2 (ours)
    alpha_max: float  # rad/s^2 (ours)
    tau: float  # s, first-order actuator lag (ours)


JACKAL = RoverSpec("jackal", 0.508, 0.430, 0.250, v_max=2.0, w_max=4.0, a_max=2.0, alpha_max=6.0, tau=0.12)
HUSKY = RoverSpec("husky", 0.990, 0.670, 0.390, v_max=1.0, w_max=2.0, a_max=1.0, alpha_max=3.0, tau=0.25)
ROVERS = {r.name: r for r in (JACKAL, HUSKY)}


@dataclass(frozen=True)
class RoverState:
    t: float
    x: float
    y: float
    yaw: float
    v_wheel: float  # actuated forward speed (what wheel encoders measure)
    w_wheel: float  # actuated yaw rate
    v: float  # true forward speed over ground (with slip)
    w: float  # true yaw rate

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x, self.y, self.yaw)


class Rover:
    """Integrates commands into true motion; ``slip_sigma`` is the relative slip noise."""

    def __init__(self, spec: RoverSpec, start: Pose2D, terrain: Terrain, rng: np.random.Generator,
                 slip_sigma: float, t0: float = 0.0) -> None:
        self.spec = spec
        self.terrain = terrain
        self.rng = rng
        self.slip_sigma = slip_sigma
        self._slip = np.zeros(2)  # Ornstein-Uhlenbeck slip state (relative v, w error)
        self.state = RoverState(t0, start.x, start.y, start.yaw, 0.0, 0.0, 0.0, 0.0)

    def step(self, v_cmd: float, w_cmd: float, dt: float) -> RoverState:
        s, spec = self.state, self.spec
        v_target = float(np.clip(v_cmd, -spec.v_max, spec.v_max))
        w_target = float(np.clip(w_cmd, -spec.w_max, spec.w_max))
        k = 1.0 - np.exp(-dt / spec.tau)
        v = s.v_wheel + float(np.clip(k * (v_target - s.v_wheel), -spec.a_max * dt, spec.a_max * dt))
        w = s.w_wheel + float(np.clip(k * (w_target - s.w_wheel), -spec.alpha_max * dt, spec.alpha_max * dt))
        theta = 1.0  # s, correlation time of the slip
        self._slip += -self._slip * dt / theta + self.slip_sigma * np.sqrt(2 * dt / theta) * self.rng.standard_normal(2)
        v_true = v * (1.0 + self._slip[0])
        w_true = w * (1.0 + self._slip[1])
        yaw_mid = s.yaw + 0.5 * w_true * dt
        x = s.x + v_true * dt * np.cos(yaw_mid)
        y = s.y + v_true * dt * np.sin(yaw_mid)
        yaw = float(np.arctan2(np.sin(s.yaw + w_true * dt), np.cos(s.yaw + w_true * dt)))
        self.state = RoverState(s.t + dt, float(x), float(y), yaw, v, w, float(v_true), float(w_true))
        return self.state

    def attitude(self) -> tuple[float, float, float]:
        """(z, roll, pitch) of base_link on the terrain (ROS: pitch > 0 is nose down)."""
        s = self.state
        return body_attitude(self.terrain, s.x, s.y, s.yaw)


def body_attitude(terrain: Terrain, x: float, y: float, yaw: float) -> tuple[float, float, float]:
    gx, gy = terrain.gradient(x, y)
    forward = gx * np.cos(yaw) + gy * np.sin(yaw)
    left = -gx * np.sin(yaw) + gy * np.cos(yaw)
    return float(terrain.height(x, y)), float(np.arctan(left)), float(-np.arctan(forward))


def footprint_points(spec: RoverSpec, spacing: float = 0.1, heights: tuple[float, ...] = (0.08, 0.2)) -> np.ndarray:
    """(N, 3) sample points filling the rover's body box in base_link (for collision queries)."""
    xs = np.linspace(-spec.length / 2, spec.length / 2, max(int(np.ceil(spec.length / spacing)), 1) + 1)
    ys = np.linspace(-spec.width / 2, spec.width / 2, max(int(np.ceil(spec.width / spacing)), 1) + 1)
    zs = np.array([h for h in heights if h <= spec.height] + [spec.height])
    g = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    return g
