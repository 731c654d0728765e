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


def _track(world, sensor: str, cfg: RowsConfig, frames: int = 12):
    """Tracked results along the lane centre, 4 cm per frame, and the lane direction."""
    sim_cfg = SimConfig()
    p = world.lane.polyline
    d = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    rng = np.random.default_rng(0)
    det, out = RowDetector(cfg), []
    for k in range(frames):
        at = p[0] + (4.0 + 0.04 * k) * d
        base = sim_sensors.base_to_world(world, sim_world.Pose2D(float(at[0]), float(at[1]), float(math.atan2(d[1], d[0]))))
        if sensor == "vlp16":
            frame = sim_sensors.Vlp16(sim_cfg, world, rng).scan(0.1 * k, base)
        else:
            frame = sim_sensors.rgbd_to_cloud(sim_sensors.RgbdCamera(sim_sensors.D435, sim_cfg, world, rng).render(0.1 * k, base))
        out.append(det.detect(frame.cloud.xyz, frame.sensor_to_base, 0.1 * k, motion=Motion(0.04, 0.0, 0.0, 0.1, True)))
    return out


def _slope_err(res) -> float:
    return max(abs(math.degrees(math.atan(res.left.a))), abs(math.degrees(math.atan(res.right.a))))


def test_bare_tree_orchard_rows_are_tracked_where_the_thesis_fits_swing():
    orchard = sim_world.build_world("orchard", SimConfig(), 0, targets=0)
    tracked = _track(orchard, "vlp16", RowsConfig())
    thesis = _track(orchard, "vlp16", dataclasses.replace(RowsConfig(), tracking="off"))
    assert all(r.status is RowStatus.OK for r in tracked[-5:])
    assert max(_slope_err(r) for r in tracked[-5:]) < 3.0
    assert 3.0 < tracked[-1].width < 4.2 and not tracked[-1].low_confidence  # trunks 4 m apart, branches
    assert max(_slope_err(r) for r in thesis if r.left is not None) > 5.0


def test_real_like_canopy_with_stray_branches_keeps_the_camera_slope():
    cfg = dataclasses.replace(SimConfig(), canopy_edge_roughness=0.15, stray_branches=0.5, foliage_density=0.6,
                              ground_cross_slope_deg=3.0)
    world = sim_world.build_world("straight", cfg, 0, targets=0)
    tracked = _track(world, "d435", RowsConfig())
    thesis = _track(world, "d435", dataclasses.replace(RowsConfig(), tracking="off"))
    err_on = np.median([_slope_err(r) for r in tracked if r.left is not None])
    err_off = np.median([_slope_err(r) for r in thesis if r.left is not None])
    assert err_on < 4.0 and err_on < err_off
