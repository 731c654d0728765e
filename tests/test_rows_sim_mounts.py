"""Row tracking on simulated views the way real runs see rows: a LIDAR mounted with pitch and
roll, a start off the lane centre and turned (rowbag.sim start_lateral / start_yaw_deg)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

sim_world = pytest.importorskip("rowbag.sim.world")
sim_sensors = pytest.importorskip("rowbag.sim.sensors")

from rowbag.config import RowsConfig, SimConfig  # noqa: E402
from rowbag.perceive import RowDetector  # noqa: E402
from rowbag.perceive.tracking import Motion  # noqa: E402
from rowbag.types import RowStatus  # noqa: E402


@pytest.fixture(scope="module")
def world():
    return sim_world.build_world("straight", SimConfig(), 2, targets=0)


def test_start_pose_off_the_centre_and_turned(world):
    straight = world.start_pose(1.5)
    off = world.start_pose(1.5, lateral=0.4, yaw=math.radians(15.0))
    d = np.array([math.cos(straight.yaw), math.sin(straight.yaw)])
    left = np.array([-d[1], d[0]])
    assert np.dot([off.x - straight.x, off.y - straight.y], left) == pytest.approx(0.4, abs=1e-9)
    assert off.yaw - straight.yaw == pytest.approx(math.radians(15.0))


@pytest.mark.parametrize("rpy", [(0.0, 8.0, 0.0), (5.0, -4.0, 0.0), (0.0, 0.0, 90.0)])
def test_tilted_or_turned_lidar_mount_still_gives_the_row(world, rpy):
    """The row in the rover frame, whatever the mount (the TF carries it), off-centre and turned."""
    cfg = dataclasses.replace(SimConfig(), lidar_rpy_deg=list(rpy))
    lateral, yaw = 0.35, math.radians(12.0)
    p = world.lane.polyline
    d = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    det = RowDetector(RowsConfig())
    lidar = sim_sensors.Vlp16(cfg, world, np.random.default_rng(1))
    for k in range(5):
        at = p[0] + (5.0 + 0.04 * k) * d + lateral * np.array([-d[1], d[0]])
        pose = sim_world.Pose2D(float(at[0]), float(at[1]), float(math.atan2(d[1], d[0]) + yaw))
        frame = lidar.scan(0.1 * k, sim_sensors.base_to_world(world, pose))
        res = det.detect(frame.cloud.xyz, frame.sensor_to_base, 0.1 * k,
                         motion=Motion(0.04 * math.cos(yaw), -0.04 * math.sin(yaw), 0.0, 0.1, True))
    assert res.status in (RowStatus.OK, RowStatus.ONE_SIDE)
    # rows run at -yaw in the rover frame; the lane centre lies `lateral` to the right
    for line in (res.left, res.right):
        assert abs(math.degrees(math.atan(line.a)) + 12.0) < 3.0, line
    centre = 0.5 * (res.left.b + res.right.b) * math.cos(math.atan(res.left.a))
    assert centre == pytest.approx(-lateral, abs=0.15)
