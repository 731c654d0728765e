"""Levelling the crop voxels with the rover's roll / pitch (rowbag.perceive.level) and the
attitude's way from the odometry message to the row detector."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rowbag.config import Config, RowsConfig
from rowbag.geometry import roll_pitch_from_quaternion, rpy_matrix, rpy_quaternion
from rowbag.io import messages as M
from rowbag.io.decode import odometry_to_odom
from rowbag.mission.odom_buffer import OdomBuffer
from rowbag.perceive import RowDetector
from rowbag.perceive.level import gravity_shear, project_voxels
from rowbag.perceive.reduce import VoxelBox
from rowbag.pipeline import Navigator
from rowbag.types import Cloud, Odometry, Pose2D, RowStatus

from tests.synthetic_rows import camera_to_base, d435_cloud, vineyard, vlp16_cloud

LEVEL = RowsConfig(level_with_attitude=True)  # the default since 2026-12-24, explicit here (docs/defaults.md)


def test_gravity_shear_signs():
    # ROS: roll > 0 lifts the left side, so gravity's up leans to +y in base_link
    kx, ky = gravity_shear(math.radians(5.0), 0.0)
    assert kx == pytest.approx(0.0, abs=1e-12) and ky == pytest.approx(math.tan(math.radians(5.0)))
    kx, ky = gravity_shear(0.0, math.radians(4.0))  # nose down: up leans backwards
    assert kx == pytest.approx(-math.tan(math.radians(4.0))) and ky == pytest.approx(0.0, abs=1e-12)


def test_project_voxels_moves_by_height_and_drops_leavers():
    box = VoxelBox.from_config(RowsConfig())
    nx, ny, nz = box.shape
    iz = np.array([0, nz - 1, nz - 1])
    ix, iy = np.array([10, 10, 10]), np.array([ny // 2, ny // 2, ny - 1])
    index = (ix * ny + iy) * nz + iz
    xy = np.column_stack([box.origin[0] + (ix + 0.5) * box.resolution,
                          box.origin[1] + (iy + 0.5) * box.resolution]).astype(np.float32)
    new_index, new_xy = project_voxels(index, xy, box, (0.0, -0.1))  # up leans to -y: feet lie at +y
    z = box.origin[2] + (iz + 0.5) * box.resolution
    assert new_xy.shape == (2, 2)  # the third voxel, at the box's left edge, leaves it
    np.testing.assert_allclose(new_xy[:, 1], xy[:2, 1] + 0.1 * z[:2], atol=1e-6)
    assert np.array_equal(new_index % nz, iz[:2])  # heights kept


def _rolled(scene, roll_deg: float, sensor: str):
    """The cloud of a rover rolled by ``roll_deg`` in a level vineyard: the sensor's pose in the
    level frame is the usual one, base_link is rotated by the roll about x."""
    r = rpy_matrix(math.radians(roll_deg), 0.0, 0.0)
    xyz, level_t = d435_cloud(scene, camera_to_base((0.3, 0.0, 0.6))) if sensor == "d435" else vlp16_cloud(scene)
    to_base = np.eye(4)
    to_base[:3, :3] = r.T
    return xyz, to_base @ level_t


@pytest.mark.parametrize("sensor", ["d435", "vlp16"])
def test_levelled_borders_do_not_lean_with_the_rover(sensor):
    """A 6° roll leans the 0.4-1.8 m walls by ~0.1 m in base_link; levelled, both borders come
    back to where the walls meet the base plane (1.25 / cos(roll) from the rover)."""
    scene = vineyard(width=2.5)
    roll = math.radians(6.0)
    xyz, t = _rolled(scene, 6.0, sensor)
    plain = RowDetector(LEVEL).detect(xyz, t, 0.0)
    levelled = RowDetector(LEVEL).detect(xyz, t, 0.0, attitude=(roll, 0.0))
    want = 1.25 / math.cos(roll)
    assert levelled.status is RowStatus.OK and plain.status is RowStatus.OK
    assert abs(levelled.left.y(2.5) - want) < 0.03 and abs(levelled.right.y(2.5) + want) < 0.03
    mid_plain = 0.5 * (plain.left.y(2.5) + plain.right.y(2.5))
    mid_levelled = 0.5 * (levelled.left.y(2.5) + levelled.right.y(2.5))
    assert mid_plain > 0.06  # the lean the levelling removes (walls lean to +y: left side up)
    assert abs(mid_levelled) < 0.02


def test_levelling_is_on_by_default_and_off_ignores_the_attitude():
    xyz, t = _rolled(vineyard(width=2.5), 6.0, "d435")
    att = (math.radians(6.0), 0.0)
    on = RowDetector(RowsConfig()).detect(xyz, t, 0.0, attitude=att)
    plain = RowDetector(RowsConfig()).detect(xyz, t, 0.0)
    assert on.left != plain.left and on.right != plain.right
    off = RowsConfig(level_with_attitude=False)
    a = RowDetector(off).detect(xyz, t, 0.0, attitude=att)
    b = RowDetector(off).detect(xyz, t, 0.0)
    assert a.left == b.left and a.right == b.right and a.left == plain.left


def test_odometry_attitude_round_trip_and_interpolation():
    roll, pitch, yaw = 0.05, -0.03, 1.2
    assert roll_pitch_from_quaternion(*rpy_quaternion(roll, pitch, yaw)) == pytest.approx((roll, pitch))
    odom = odometry_to_odom(M.odometry(10.0, "odom", "base_link", Pose2D(1.0, 2.0, yaw), 0.4, 0.0, roll, pitch))
    assert (odom.roll, odom.pitch) == pytest.approx((roll, pitch)) and odom.pose.yaw == pytest.approx(yaw)
    planar = odometry_to_odom(M.odometry(10.0, "odom", "base_link", Pose2D(1.0, 2.0, yaw), 0.4, 0.0))
    assert (planar.roll, planar.pitch) == (0.0, 0.0)
    buf = OdomBuffer()
    for t, r in ((0.0, 0.0), (1.0, 0.1)):
        buf.add(Odometry(t, "odom", "base_link", Pose2D(0.0, 0.0, 0.0), 0.0, 0.0, roll=r, pitch=-r))
    assert buf.attitude_at(0.25) == pytest.approx((0.025, -0.025))
    assert buf.attitude_at(5.0, max_gap=1.0) is None


class _Recorder:
    """A row detector that records the attitude it is handed."""

    def __init__(self) -> None:
        self.attitudes: list = []

    def detect(self, xyz_sensor, sensor_to_base, stamp, debug=False, motion=None, rgb=None, attitude=None):
        from rowbag.types import RowResult

        self.attitudes.append(attitude)
        return RowResult(stamp, RowStatus.NO_DATA)

    def reset(self) -> None:
        pass


@pytest.mark.parametrize("roll,expected", [(0.05, (0.05, 0.0)), (0.0, None), (math.radians(40.0), None),
                                           (math.nan, None)])
def test_navigator_hands_the_odometry_attitude_to_the_rows(roll, expected):
    rec = _Recorder()
    nav = Navigator(Config().replace(rows={"level_with_attitude": True}), row_detector=rec, wait_for_start=False)
    for t in (0.0, 0.2):
        nav.on_odometry(Odometry(t, "odom", "base_link", Pose2D(0.0, 0.0, 0.0), 0.0, 0.0, roll=roll))
    nav.on_cloud(Cloud(0.1, "lidar", np.zeros((0, 3), np.float32)), np.eye(4))
    if expected is None:
        assert rec.attitudes == [None]
    else:
        assert rec.attitudes[0] == pytest.approx(expected)
    bad = [k for k in nav.warnings if "level_max_tilt_deg" in k]
    assert bool(bad) == (roll != 0.0 and expected is None)


def test_navigator_hands_no_attitude_when_levelling_is_off():
    rec = _Recorder()
    nav = Navigator(Config().replace(rows={"level_with_attitude": False}), row_detector=rec, wait_for_start=False)
    for t in (0.0, 0.2):
        nav.on_odometry(Odometry(t, "odom", "base_link", Pose2D(0.0, 0.0, 0.0), 0.0, 0.0, roll=0.05))
    nav.on_cloud(Cloud(0.1, "lidar", np.zeros((0, 3), np.float32)), np.eye(4))
    assert rec.attitudes == [None]
