"""Rover kinematics (limits, lag, slip, terrain attitude) and the scripted pure-pursuit driver."""

from __future__ import annotations

import numpy as np

from rowbag.config import SimConfig
from rowbag.sim.drivers import ScriptedDriver, closest_arc_length, pure_pursuit
from rowbag.sim.rover import HUSKY, JACKAL, Rover, body_attitude, footprint_points
from rowbag.sim.world import Terrain
from rowbag.types import Pose2D

FLAT = Terrain(np.zeros((0, 4)))


def test_presets_follow_the_seed_tables():
    assert (JACKAL.length, JACKAL.width, JACKAL.v_max) == (0.508, 0.430, 2.0)
    assert (HUSKY.length, HUSKY.width, HUSKY.v_max) == (0.990, 0.670, 1.0)


def test_speed_and_acceleration_limits_and_lag():
    rover = Rover(HUSKY, Pose2D(0, 0, 0), FLAT, np.random.default_rng(0), slip_sigma=0.0)
    speeds = [rover.step(5.0, 0.0, 0.01).v for _ in range(400)]
    assert max(np.diff([0.0, *speeds])) <= HUSKY.a_max * 0.01 + 1e-12  # acceleration limit
    assert abs(speeds[-1] - HUSKY.v_max) < 1e-6  # saturates at v_max
    lagged = Rover(JACKAL, Pose2D(0, 0, 0), FLAT, np.random.default_rng(0), slip_sigma=0.0)
    v1 = lagged.step(0.2, 0.0, 0.05).v
    assert 0.0 < v1 < 0.2  # first-order lag: not there after one step
    assert abs(rover.state.y) < 1e-12 and rover.state.x > 2.0


def test_slip_perturbs_motion_but_not_wheel_speed():
    rover = Rover(JACKAL, Pose2D(0, 0, 0), FLAT, np.random.default_rng(0), slip_sigma=0.05)
    states = [rover.step(0.5, 0.0, 0.01) for _ in range(500)]
    assert abs(states[-1].v_wheel - 0.5) < 1e-6
    assert np.std([s.v for s in states[200:]]) > 1e-3


def test_attitude_on_a_slope():
    slope = Terrain(np.array([[1e-3, 0.0, 0.0, 100.0]]))  # z ≈ 0.1 x near the origin: climbing east
    z, roll, pitch = body_attitude(slope, 0.0, 0.0, 0.0)
    assert abs(pitch + np.arctan(0.1)) < 1e-6 and abs(roll) < 1e-9  # nose up = negative pitch (REP 103)
    _, roll, pitch = body_attitude(slope, 0.0, 0.0, np.pi / 2)  # heading north: east (right side) is higher
    assert abs(roll + np.arctan(0.1)) < 1e-6 and abs(pitch) < 1e-6


def test_footprint_covers_the_body():
    pts = footprint_points(JACKAL)
    assert np.isclose(pts[:, 0].max(), JACKAL.length / 2) and np.isclose(pts[:, 1].min(), -JACKAL.width / 2)
    assert pts[:, 2].max() == JACKAL.height


def test_pure_pursuit_converges_to_an_offset_lane():
    path = np.array([[0.0, 0.0], [30.0, 0.0]])
    assert abs(closest_arc_length(path, np.array([12.3, 4.0])) - 12.3) < 1e-9
    assert pure_pursuit(Pose2D(0, 0, 0), np.array([1.0, 1.0]), 0.5) > 0  # target on the left: turn left
    cfg = SimConfig(speed_noise=0.0, offset_amplitude=0.0)
    rover = Rover(JACKAL, Pose2D(0.0, 0.5, 0.0), FLAT, np.random.default_rng(0), slip_sigma=0.0)
    driver = ScriptedDriver(path, lambda: rover.state.pose, cfg, np.random.default_rng(0), offset=-0.3)
    for k in range(400):  # 40 s at 10 Hz, 10 physics steps each
        cmd = driver.on_tick(k * 0.1)
        for _ in range(10):
            rover.step(cmd.v, cmd.w, 0.01)
    assert abs(rover.state.y + 0.3) < 0.03 and rover.state.x > 10.0
