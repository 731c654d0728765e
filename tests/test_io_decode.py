"""Decoders: PointCloud2 layouts, images, compressed (depth) images, navigation messages."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from rowbag.io import decode as D
from rowbag.io import messages as M
from rowbag.io.typestore import convert, ros1_store
from rowbag.types import CameraIntrinsics, Pose2D, Transform
from tests.bags import realsense_cloud, velodyne_cloud

RNG = np.random.default_rng(3)


def test_velodyne_padded_mixed_type_odd_offsets():
    msg, ref = velodyne_cloud(5.25, n=64)
    assert msg.point_step == 22 and msg.row_step == 64 * 22 + 3
    cloud = D.pointcloud2_to_cloud(msg)
    np.testing.assert_array_equal(cloud.xyz, ref["xyz"])
    np.testing.assert_array_equal(cloud.intensity, ref["intensity"])
    assert cloud.xyz.dtype == np.float32 and cloud.xyz.flags.c_contiguous and cloud.rgb is None
    assert cloud.stamp == pytest.approx(5.25) and cloud.frame_id == "velodyne"


@pytest.mark.parametrize("big_endian,float64", [(False, False), (True, False), (False, True), (True, True)])
def test_organized_realsense_cloud_with_nans(big_endian, float64):
    msg, ref = realsense_cloud(1.0, h=12, w=16, big_endian=big_endian, float64=float64)
    assert msg.height == 12 and msg.row_step == 16 * msg.point_step + 8 and not msg.is_dense
    cloud = D.pointcloud2_to_cloud(msg)
    np.testing.assert_array_equal(cloud.xyz, ref["xyz"])
    np.testing.assert_array_equal(cloud.rgb, ref["rgb"])
    assert cloud.xyz.dtype == np.float32


def test_builder_cloud_round_trip_with_packed_float_rgb_intensity_ring():
    xyz = RNG.uniform(-5, 5, (30, 3)).astype(np.float32)
    rgb = RNG.integers(0, 256, (30, 3)).astype(np.uint8)
    msg = M.point_cloud2(2.0, "lidar", xyz, rgb=rgb, intensity=np.arange(30), ring=np.arange(30) % 4, organized=(5, 6))
    cloud = D.pointcloud2_to_cloud(msg)
    np.testing.assert_array_equal(cloud.xyz, xyz)
    np.testing.assert_array_equal(cloud.rgb, rgb)
    np.testing.assert_array_equal(cloud.intensity, np.arange(30, dtype=np.float32))


def test_dense_unpadded_xyz_is_a_zero_copy_view():
    xyz = RNG.uniform(-5, 5, (100, 3)).astype(np.float32)
    msg = M.point_cloud2(0.0, "lidar", xyz)
    cloud = D.pointcloud2_to_cloud(msg)
    assert np.shares_memory(cloud.xyz, msg.data)
    np.testing.assert_array_equal(cloud.xyz, xyz)


def test_field_order_does_not_matter():
    dt = np.dtype({"names": ["intensity", "z", "x", "y"], "formats": ["<f4"] * 4, "offsets": [0, 4, 8, 12], "itemsize": 16})
    pts = np.zeros(4, dt)
    pts["x"], pts["y"], pts["z"], pts["intensity"] = [1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12], [0.5] * 4
    cloud = D.pointcloud2_to_cloud(M.point_cloud2_from_array(0.0, "f", pts))
    np.testing.assert_array_equal(cloud.xyz, np.stack([pts["x"], pts["y"], pts["z"]], 1))


@pytest.mark.parametrize("breakage,match", [
    (lambda m: setattr(m, "data", m.data[:-10]), "bytes, layout needs"),
    (lambda m: setattr(m, "fields", [f for f in m.fields if f.name != "z"]), "no x, y, z"),
    (lambda m: setattr(m, "row_step", 4), "row_step"),
    (lambda m: setattr(m.fields[0], "datatype", 42), "unknown datatype"),
    (lambda m: [setattr(f, "datatype", 42) for f in m.fields], "unknown datatype"),
])
def test_malformed_cloud_raises_value_error(breakage, match):
    msg = M.point_cloud2(0.0, "f", np.ones((4, 3)))
    breakage(msg)
    with pytest.raises(ValueError, match=match):
        D.pointcloud2_to_cloud(msg)


def test_empty_cloud():
    cloud = D.pointcloud2_to_cloud(M.point_cloud2(0.0, "f", np.zeros((0, 3))))
    assert cloud.xyz.shape == (0, 3)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8", "mono8"])
def test_colour_images_come_out_rgb(encoding):
    rgb = RNG.integers(0, 256, (6, 7, 3)).astype(np.uint8)
    src = {"rgb8": rgb, "bgr8": rgb[..., ::-1], "rgba8": np.dstack([rgb, np.full((6, 7), 9, np.uint8)]),
           "bgra8": np.dstack([rgb[..., ::-1], np.full((6, 7), 9, np.uint8)]), "mono8": rgb[..., 0]}[encoding]
    out = D.image_to_color(M.image(1.0, "cam", src, encoding)).rgb
    want = np.repeat(rgb[..., :1], 3, axis=2) if encoding == "mono8" else rgb
    np.testing.assert_array_equal(out, want)


def test_image_step_padding_is_honoured():
    rgb = RNG.integers(0, 256, (3, 4, 3)).astype(np.uint8)
    msg = M.image(0.0, "c", rgb, "rgb8")
    padded = np.zeros((3, 16), np.uint8)
    padded[:, :12] = rgb.reshape(3, 12)
    msg.step, msg.data = 16, padded.reshape(-1)
    np.testing.assert_array_equal(D.image_to_color(msg).rgb, rgb)


def test_depth_images_in_metres_with_nan_for_invalid():
    mm = np.array([[0, 1000], [2500, 65535]], np.uint16)
    d = D.image_to_depth(M.image(0.0, "c", mm, "16UC1")).depth_m
    np.testing.assert_allclose(d, [[np.nan, 1.0], [2.5, 65.535]], rtol=1e-6)
    m = np.array([[0.0, 1.25], [np.inf, -1.0]], np.float32)
    d = D.image_to_depth(M.image(0.0, "c", m, "32FC1")).depth_m
    np.testing.assert_array_equal(np.isnan(d), [[True, False], [True, True]])
    assert d[0, 1] == np.float32(1.25)


def test_big_endian_16uc1():
    msg = M.image(0.0, "c", np.array([[1000, 2000]], np.uint16), "16UC1")
    msg.is_bigendian = 1
    msg.data = np.array([[1000, 2000]], ">u2").view(np.uint8).reshape(-1)
    np.testing.assert_allclose(D.image_to_depth(msg).depth_m, [[1.0, 2.0]])


def test_unsupported_encodings_raise():
    with pytest.raises(ValueError, match="unsupported colour"):
        D.image_to_color(M.image(0.0, "c", np.zeros((2, 2), np.uint16), "16UC1"))
    with pytest.raises(ValueError, match="unsupported depth"):
        D.image_to_depth(M.image(0.0, "c", np.zeros((2, 2, 3), np.uint8), "rgb8"))


@pytest.mark.parametrize("fmt", ["png", "jpeg"])
def test_compressed_colour(fmt):
    rgb = np.zeros((16, 16, 3), np.uint8)
    rgb[:, :8] = (200, 30, 10)
    out = D.compressed_to_color(M.compressed_image(0.0, "c", rgb, fmt)).rgb
    assert out.shape == (16, 16, 3)
    assert np.abs(out.astype(int) - rgb).max() <= (0 if fmt == "png" else 40)


def test_compressed_depth_16uc1_and_32fc1():
    depth = RNG.uniform(0.3, 8.0, (10, 12)).astype(np.float32)
    depth[0, 0] = np.nan
    d16 = D.compressed_to_depth(M.compressed_depth_image(0.0, "c", depth, "16UC1")).depth_m
    np.testing.assert_allclose(d16, np.round(depth * 1000) / 1000, atol=1e-6)
    d32 = D.compressed_to_depth(M.compressed_depth_image(0.0, "c", depth, "32FC1")).depth_m
    assert np.isnan(d32[0, 0]) and np.nanmax(np.abs(d32 - depth) / depth**2) < 1e-3  # quantised inverse depth


def test_plain_16bit_png_depth_and_rvl_rejected():
    mm = np.array([[0, 1200]], np.uint16)
    ok, buf = cv2.imencode(".png", mm)
    msg = M.compressed_image(0.0, "c", np.zeros((1, 2, 3), np.uint8), "png")
    msg.format, msg.data = "16UC1; png compressed", buf.reshape(-1)
    np.testing.assert_allclose(D.compressed_to_depth(msg).depth_m, [[np.nan, 1.2]])
    msg.format = "16UC1; compressedDepth rvl"
    with pytest.raises(ValueError, match="RVL"):
        D.compressed_to_depth(msg)
    with pytest.raises(ValueError, match="depth, not colour"):
        D.compressed_to_color(msg)


def test_camera_info_ros2_and_ros1():
    intr = CameraIntrinsics(640, 480, 615.0, 616.0, 320.5, 240.5, "cam")
    msg = M.camera_info(0.0, "cam", intr)
    assert D.camera_info_to_intrinsics(msg) == intr
    assert D.camera_info_to_intrinsics(convert(msg, ros1_store())) == intr
    msg.k = np.zeros(9)
    with pytest.raises(ValueError, match="camera matrix"):
        D.camera_info_to_intrinsics(msg)


def test_navsatfix_odometry_twist_tf():
    fix = D.navsatfix_to_fix(M.nav_sat_fix(3.5, "gps", 53.1, -0.5, 12.0, 2, [0.01, 0.02, 0.04]))
    assert (fix.latitude, fix.longitude, fix.altitude, fix.status, fix.has_fix) == (53.1, -0.5, 12.0, 2, True)
    assert fix.covariance[0] == 0.01 and fix.covariance[4] == 0.02 and fix.stamp == 3.5
    assert D.navsatfix_to_fix(M.nav_sat_fix(0.0, "gps", 0, 0, 0, -1)).covariance == ()
    assert D.navsatfix_to_fix(M.nav_sat_fix(0.0, "gps", 0, 0, 0, 0, fix.covariance)).covariance == fix.covariance
    assert D.navsatfix_to_fix(M.nav_sat_fix(0.0, "gps", 0, 0, 0, 0, ())).covariance == ()
    for yaw in (-3.0, -0.4, 0.0, 1.2, 3.1):
        odom = D.odometry_to_odom(M.odometry(1.0, "odom", "base_link", Pose2D(1.0, -2.0, yaw), 0.4, -0.2))
        assert odom.pose.yaw == pytest.approx(yaw) and (odom.v, odom.w) == (pytest.approx(0.4), pytest.approx(-0.2))
    assert D.twist_to_twist(M.twist(0.3, 0.1), 7.0) == D.twist_to_twist(M.twist_stamped(7.0, "b", 0.3, 0.1))
    with pytest.raises(ValueError, match="log time"):
        D.twist_to_twist(M.twist(0.3, 0.1))
    tfs = [Transform("base_link", "camera_link", (0.3, 0.0, 0.5), (0.0, 0.0, math.sin(0.2), math.cos(0.2)), 2.0)]
    out = D.tf_to_transforms(M.tf_message(tfs), static=True)
    assert out[0].parent == "base_link" and out[0].child == "camera_link" and out[0].static and out[0].stamp == 2.0
    np.testing.assert_allclose(out[0].matrix(), tfs[0].matrix())


def test_stamp_of():
    assert D.stamp_of(M.twist_stamped(12.5, "b", 0, 0)) == 12.5
    assert D.stamp_of(M.twist(0, 0), fallback=3.0) == 3.0
    with pytest.raises(ValueError):
        D.stamp_of(M.twist(0, 0))
