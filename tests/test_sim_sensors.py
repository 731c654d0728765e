"""Simulated sensors: geometry of camera and LIDAR points, colours, GPS through the geo-origin, odometry."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from rowbag.config import SimConfig, TargetsConfig
from rowbag.geo import UtmZone, latlon_to_utm
from rowbag.sim.geo_origin import GeoOrigin
from rowbag.sim.mesh import Kind, MeshParts
from rowbag.geometry import pose_matrix
from rowbag.sim.sensors import D435, Gps, RgbdCamera, Vlp16, WheelImuOdometry, base_to_world, rgbd_to_cloud
from rowbag.sim.world import TARGET_RGB, Terrain, World, build_world
from rowbag.types import Pose2D

NOISELESS = SimConfig(depth_noise=0.0, depth_dropout=0.0, lidar_noise=0.0, lidar_azimuth_res=1.0,
                      gps_sigma_open=0.0, gps_sigma_degraded=0.0, gps_jump_rate=0.0, gps_dropout=0.0,
                      odom_scale_error=0.0, odom_gyro_bias=0.0, odom_gyro_walk=0.0, terrain_roughness=0.0)
FLAT = Terrain(np.zeros((0, 4)))


def wall_world(x_face: float = 2.9, colour=TARGET_RGB) -> World:
    """One box whose front face is the plane x = ``x_face`` (4 m wide, 4 m high), nothing else."""
    parts = MeshParts()
    parts.add_boxes(np.array([[x_face + 0.1, 0.0, 0.0]]), np.array([[0.2, 4.0, 4.0]]), np.zeros(1), colour, Kind.TARGET)
    v, t, c, k = parts.arrays()
    return World("test", GeoOrigin(45.0, 7.0), [], [], 0, [], [], FLAT, False, v, t, c, k)


def test_camera_points_lie_on_the_wall_and_span_the_fov():
    world = wall_world()
    cam = RgbdCamera(D435, NOISELESS, world, np.random.default_rng(0), decimation=4)
    base = pose_matrix(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    frame = cam.render(1.0, base)
    cloud = rgbd_to_cloud(frame)
    assert frame.rgb.rgb.shape == (90, 160, 3) and frame.depth.depth_m.shape == (90, 160)
    pts = cloud.cloud.xyz.astype(np.float64) @ cloud.sensor_to_base[:3, :3].T + cloud.sensor_to_base[:3, 3]
    assert len(pts) == 90 * 160  # every ray hits the wall
    np.testing.assert_allclose(pts[:, 0], 2.9, atol=2e-3)  # mm depth quantisation only
    # the camera looks down by camera_pitch: points at the camera's height appear at v = cy - f tan(pitch)
    intr = frame.intrinsics
    z_centre_column = pts[:, 2].reshape(intr.height, intr.width)[:, intr.width // 2]  # decreasing with v
    v_level = np.interp(NOISELESS.camera_xyz[2], z_centre_column[::-1], np.arange(intr.height)[::-1])
    expected_v = intr.cy - intr.fy * np.tan(NOISELESS.camera_pitch)
    assert abs(v_level - expected_v) < 0.2


def test_level_camera_spans_the_horizontal_fov():
    cfg = dataclasses.replace(NOISELESS, camera_pitch=0.0)
    cam = RgbdCamera(D435, cfg, wall_world(), np.random.default_rng(0), decimation=4)
    cloud = rgbd_to_cloud(cam.render(0.0, np.eye(4)))
    pts = cloud.cloud.xyz.astype(np.float64) @ cloud.sensor_to_base[:3, :3].T + cloud.sensor_to_base[:3, 3]
    half_width = (2.9 - cfg.camera_xyz[0]) * np.tan(np.radians(D435.hfov_deg / 2))
    assert abs(pts[:, 1].max() - half_width) < 0.03 and abs(pts[:, 1].min() + half_width) < 0.03
    np.testing.assert_allclose(pts[:, 0], 2.9, atol=2e-3)
    # camera optical frame: z forward, x right, y down
    assert (cloud.cloud.xyz[:, 2] > 2.5).all()
    right = cloud.cloud.xyz[:, 0] > 0.5
    assert (pts[right, 1] < 0).all()


def test_camera_pose_moves_points_consistently():
    """Rover at (1, 0.5, yaw 0.2): points mapped back to the world still lie on the wall."""
    world = wall_world(x_face=4.0)
    cam = RgbdCamera(D435, NOISELESS, world, np.random.default_rng(0), decimation=8)
    base = pose_matrix(1.0, 0.5, 0.0, 0.0, 0.0, 0.2)
    cloud = rgbd_to_cloud(cam.render(0.0, base))
    cam_world = base @ cloud.sensor_to_base
    pts = cloud.cloud.xyz.astype(np.float64) @ cam_world[:3, :3].T + cam_world[:3, 3]
    assert len(pts) > 1000
    np.testing.assert_allclose(pts[:, 0], 4.0, atol=3e-3)


def test_target_colour_is_in_the_detector_hsv_range():
    world = wall_world()
    cam = RgbdCamera(D435, NOISELESS, world, np.random.default_rng(0), decimation=8)
    rgb = cam.render(0.0, np.eye(4)).rgb.rgb
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    t = TargetsConfig()
    inside = cv2.inRange(hsv, np.array(t.hsv_lower), np.array(t.hsv_upper)) > 0
    assert inside.mean() > 0.99
    blue = RgbdCamera(D435, NOISELESS, wall_world(colour=(30, 70, 210)), np.random.default_rng(0), decimation=8)
    hsv_b = cv2.cvtColor(blue.render(0.0, np.eye(4)).rgb.rgb, cv2.COLOR_RGB2HSV)
    assert not (cv2.inRange(hsv_b, np.array(t.hsv_lower), np.array(t.hsv_upper)) > 0).any()


def test_depth_noise_grows_with_range_and_invalid_pixels_are_nan():
    cfg = dataclasses.replace(NOISELESS, depth_noise=0.01, depth_dropout=0.05)
    errs = []
    for x in (1.5, 4.5):
        cam = RgbdCamera(D435, cfg, wall_world(x_face=x), np.random.default_rng(1), decimation=4)
        frame = cam.render(0.0, np.eye(4))
        clean = RgbdCamera(D435, NOISELESS, wall_world(x_face=x), np.random.default_rng(1), decimation=4).render(0.0, np.eye(4))
        d = frame.depth.depth_m - clean.depth.depth_m
        errs.append(float(np.nanstd(d)))
        assert np.isnan(frame.depth.depth_m).any()
    assert errs[1] > 4 * errs[0]


def test_lidar_points_on_wall_and_rings():
    world = wall_world(x_face=3.0)
    lidar = Vlp16(NOISELESS, world, np.random.default_rng(0))
    frame = lidar.scan(0.0, np.eye(4))
    xyz = frame.cloud.xyz.astype(np.float64)
    pts = xyz @ frame.sensor_to_base[:3, :3].T + frame.sensor_to_base[:3, 3]
    np.testing.assert_allclose(pts[:, 0], 3.0, atol=1e-3)
    elevation = np.degrees(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))
    np.testing.assert_allclose(elevation, -15.0 + 2.0 * frame.ring, atol=0.01)
    assert set(np.unique(frame.ring).tolist()) <= set(range(16)) and frame.cloud.intensity is not None


def test_noiseless_gps_matches_world_pose_through_the_geo_origin():
    cfg = dataclasses.replace(NOISELESS, gps_xyz=[0.0, 0.0, 0.0])
    world = build_world("straight", dataclasses.replace(cfg, rows=3, row_length=6.0), seed=0, targets=0)
    gps = Gps(cfg, world, np.random.default_rng(0))
    zone = UtmZone.parse(world.origin.utm_zone)
    e0, n0 = world.origin.utm
    for i, (x, y) in enumerate([(-1.5, 0.0), (2.0, 1.1), (250.0, -400.0)]):
        sample = gps.sample(float(i), base_to_world(world, Pose2D(x, y, 0.3)))
        en = latlon_to_utm(sample.fix.latitude, sample.fix.longitude, zone).reshape(-1)
        assert abs(en[0] - e0 - x) < 0.01 and abs(en[1] - n0 - y) < 0.01
        assert sample.fix.status == 2


def test_gps_degrades_under_pergola_not_in_the_open():
    cfg = SimConfig(rows=3, row_length=12.0)
    open_world = build_world("straight", cfg, seed=0, targets=0)
    pergola = build_world("pergola", cfg, seed=0, targets=0)
    results = {}
    for name, world in (("open", open_world), ("pergola", pergola)):
        gps = Gps(cfg, world, np.random.default_rng(0))
        samples = [gps.sample(0.2 * k, base_to_world(world, Pose2D(6.0, world.lane.polyline[0, 1], 0.0))) for k in range(150)]
        err = np.array([s.error for s in samples])
        results[name] = (np.sqrt(np.mean(np.sum(err ** 2, axis=1))), [s.fix.status for s in samples])
    assert results["open"][0] < 0.05 and set(results["open"][1]) == {2}
    assert results["pergola"][0] > 0.3 and 2 not in results["pergola"][1] and -1 in results["pergola"][1]


def test_odometry_is_exact_without_noise_and_drifts_with_it():
    exact = WheelImuOdometry(NOISELESS, np.random.default_rng(0))
    drifting = WheelImuOdometry(SimConfig(odom_gyro_bias=0.01), np.random.default_rng(0))
    for _ in range(1000):  # 10 s straight at 0.5 m/s
        exact.step(0.5, 0.0, 0.01)
        drifting.step(0.5, 0.0, 0.01)
    assert abs(exact.pose.x - 5.0) < 1e-9 and abs(exact.pose.y) < 1e-12
    assert abs(drifting.pose.y) > 1e-3 or abs(drifting.pose.x - 5.0) > 1e-3
