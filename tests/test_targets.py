"""Target detection (HSV → depth mask → DBSCAN → closest box) and the odometry buffer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rowbag.config import TargetsConfig
from rowbag.mission.odom_buffer import OdomBuffer
from rowbag.mission.targets import TargetDetector, colour_mask
from rowbag.types import Odometry, Pose2D
from tests.synthetic_rgbd import BLUE, CAM_TO_BASE, GREEN, ORANGE, Box, Scene, intrinsics

CFG = TargetsConfig(min_pixels=20)
INTR = intrinsics()
FRUIT = (0.6, 0.4, 0.3)


def detect(boxes, pose=Pose2D(0.0, 0.0, 0.0), cfg=CFG):
    rgb, depth = Scene(boxes).render(pose, INTR, 1.0)
    return TargetDetector(cfg).detect(rgb, depth, INTR, CAM_TO_BASE, pose)


def test_colour_mask_keeps_orange_only():
    img = np.array([[ORANGE, BLUE, GREEN]], np.uint8)
    assert colour_mask(img, CFG.hsv_lower, CFG.hsv_upper).tolist() == [[True, False, False]]


def test_colour_mask_hue_range_wrapping_through_red():
    img = np.array([[(220, 20, 30), (220, 30, 20), (30, 220, 30)]], np.uint8)  # H≈178, H≈2, green
    assert colour_mask(img, [170, 100, 100], [10, 255, 255]).tolist() == [[True, True, False]]


def test_box_position_and_size_in_rover_and_odom_frames():
    det = detect([Box((3.0, 1.0, 0.15), FRUIT)])
    assert det is not None
    x, y, z = det.position_rover
    assert 2.6 < x < 3.1 and abs(y - 1.0) < 0.1 and abs(z - 0.15) < 0.05
    assert abs(det.extent[1] - 0.4) < 0.08 and abs(det.extent[2] - 0.3) < 0.08
    assert det.position_odom == pytest.approx(det.position_rover)
    assert det.stamp == 1.0 and det.n_points >= CFG.min_cluster_points


def test_odom_frame_uses_the_given_pose():
    pose = Pose2D(10.0, 5.0, math.pi / 2)  # facing world +y: rover-frame (3, 0) is world (10, 8)
    det = detect([Box((10.0 - 1.0, 8.0, 0.15), (0.4, 0.6, 0.3))], pose)
    assert det is not None
    assert det.position_odom[0] == pytest.approx(9.0, abs=0.1)
    assert 7.6 < det.position_odom[1] < 8.1
    x_r, y_r, _ = det.position_rover
    assert det.position_odom[0] == pytest.approx(10.0 - y_r) and det.position_odom[1] == pytest.approx(5.0 + x_r)


def test_other_colour_is_ignored():
    assert detect([Box((3.0, 1.0, 0.15), FRUIT, BLUE), Box((2.5, -1.0, 0.15), FRUIT, GREEN)]) is None


def test_closest_of_two_boxes_is_reported():
    det = detect([Box((4.5, -0.8, 0.15), FRUIT), Box((2.5, 0.9, 0.15), FRUIT)])
    assert det is not None and det.position_rover[1] > 0 and det.position_rover[0] < 3.0


def test_box_cut_by_the_image_border_is_not_used():
    # 0.6 m ahead of the camera and 0.8 m to the side: partly outside the field of view
    box = [Box((1.1, 0.8, 0.15), FRUIT)]
    assert detect(box) is None
    assert detect(box, cfg=TargetsConfig(min_pixels=20, border_margin_px=-1e9)) is not None


def test_too_few_pixels_and_beyond_max_depth():
    assert detect([Box((3.0, 1.0, 0.15), FRUIT)], cfg=TargetsConfig(min_pixels=100_000)) is None
    assert detect([Box((6.0, 0.5, 0.15), FRUIT)], cfg=TargetsConfig(min_pixels=5, max_depth=4.0)) is None


def test_missing_pose_gives_nan_odom_position():
    rgb, depth = Scene([Box((3.0, 1.0, 0.15), FRUIT)]).render(Pose2D(0, 0, 0), INTR, 0.0)
    det = TargetDetector(CFG).detect(rgb, depth, INTR, CAM_TO_BASE, None)
    assert det is not None and all(math.isnan(v) for v in det.position_odom)


def test_unaligned_depth_is_rejected():
    rgb, depth = Scene([]).render(Pose2D(0, 0, 0), INTR, 0.0)
    small = type(depth)(0.0, "", depth.depth_m[::2, ::2])
    with pytest.raises(ValueError, match="not aligned"):
        TargetDetector(CFG).detect(rgb, small, INTR, CAM_TO_BASE, None)


@pytest.mark.parametrize("bad", [{"hsv_lower": [5, 150]}, {"hsv_upper": [200, 255, 255]}, {"voxel_size": 0.0}, {"dbscan_min_points": 0}])
def test_bad_target_config_is_a_config_error(bad):
    from rowbag.errors import ConfigError

    with pytest.raises(ConfigError, match="targets."):
        TargetDetector(TargetsConfig(**bad))


# ------------------------------------------------------------------ odometry buffer


def odom(t, x, y=0.0, yaw=0.0, v=0.0, w=0.0):
    return Odometry(t, "odom", "base_link", Pose2D(x, y, yaw), v, w)


def test_pose_interpolated_at_the_stamp_not_the_latest():
    buf = OdomBuffer()
    for t in range(5):
        buf.add(odom(float(t), 0.5 * t))
    assert buf.pose_at(2.25) == Pose2D(1.125, 0.0, 0.0)
    assert buf.latest.pose.x == 2.0


def test_yaw_interpolates_along_the_short_arc():
    buf = OdomBuffer()
    buf.add(odom(0.0, 0.0, yaw=math.pi - 0.1))
    buf.add(odom(1.0, 0.0, yaw=-math.pi + 0.1))
    assert abs(abs(buf.pose_at(0.5).yaw) - math.pi) < 1e-9


def test_out_of_order_and_bounded():
    buf = OdomBuffer(maxlen=3)
    for t in (0.0, 2.0, 1.0, 3.0, 4.0):
        buf.add(odom(t, t))
    assert len(buf) == 3 and buf.pose_at(2.5).x == 2.5
    assert buf.pose_at(1.5, max_gap=0.1) is None  # before the oldest kept message


def test_extrapolation_and_gaps():
    buf = OdomBuffer()
    buf.add(odom(0.0, 0.0, v=1.0))
    buf.add(odom(1.0, 1.0, v=1.0, w=0.0))
    assert buf.pose_at(1.1, max_gap=0.2).x == pytest.approx(1.1)
    assert buf.pose_at(1.5, max_gap=0.2) is None
    assert buf.pose_at(0.5, max_gap=0.2) is None  # bracketing messages 1 s apart
    assert OdomBuffer().pose_at(0.0) is None
    turn = OdomBuffer()
    turn.add(odom(0.0, 0.0, v=1.0, w=math.pi))  # half a circle of radius 1/pi in 1 s
    assert turn.pose_at(1.0, max_gap=1.0).y == pytest.approx(2 / math.pi)


# ------------------------------------------------------------------ truncated views


def test_box_in_open_view_is_whole_although_the_ground_in_front_is_nearer():
    det = detect([Box((3.0, 1.0, 0.15), FRUIT)])
    assert det is not None and not det.truncated


def test_box_partly_hidden_by_a_nearer_plant_is_truncated():
    plant = Box((2.3, 0.85, 0.3), (0.15, 0.25, 0.6), GREEN)  # in front of the box's right half
    whole = detect([Box((3.0, 1.0, 0.15), FRUIT)])
    det = detect([Box((3.0, 1.0, 0.15), FRUIT), plant])
    assert det is not None and det.truncated
    assert det.extent[1] < whole.extent[1] - 0.08  # the hidden part is missing from the extent


def test_surface_behind_the_box_does_not_truncate_it():
    wall = Box((3.6, 1.0, 0.4), (0.1, 1.5, 0.8), GREEN)  # a canopy wall behind the box
    det = detect([Box((3.0, 1.0, 0.15), FRUIT), wall])
    assert det is not None and not det.truncated


def test_box_reaching_the_depth_limit_is_truncated():
    box = [Box((2.6, 1.0, 0.15), FRUIT)]  # its inner side face spans 2.0-2.6 m from the camera
    cut = detect(box, cfg=TargetsConfig(min_pixels=20, max_depth=2.4))
    whole = detect(box, cfg=TargetsConfig(min_pixels=20, max_depth=3.5))
    assert cut.truncated and not whole.truncated
    assert cut.extent[0] < whole.extent[0] - 0.1


@pytest.mark.parametrize("bad", [{"occlusion_margin": 0.0}, {"occlusion_ring_px": 0}, {"occlusion_min_pixels": 0}])
def test_bad_occlusion_config_is_a_config_error(bad):
    from rowbag.errors import ConfigError

    with pytest.raises(ConfigError, match="targets.occlusion"):
        TargetDetector(TargetsConfig(**bad))
