"""TfTree chains, static/dynamic transforms, sensor_to_base with the config fallback."""

from __future__ import annotations

import numpy as np
import pytest

from rowbag.config import FramesConfig
from rowbag.geometry import rpy_matrix
from rowbag.io.tf import TfTree, fallback_sensor_to_base, sensor_to_base
from rowbag.types import Transform
from tests.bags import camera_tf


def test_realsense_chain_maps_optical_forward_to_base_forward():
    tf = TfTree()
    for t in camera_tf():
        tf.add(t)
    m = tf.lookup("base_link", "camera_color_optical_frame")
    # optical z (forward) 1 m → 1 m ahead of the camera; optical x (right) → -y in base_link
    np.testing.assert_allclose(m @ [0, 0, 1, 1], [1.3, 0.015, 0.5, 1], atol=1e-12)
    np.testing.assert_allclose(m[:3, :3] @ [1, 0, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(tf.lookup("camera_color_optical_frame", "base_link") @ m, np.eye(4), atol=1e-12)
    assert tf.lookup("base_link", "gps") is None
    assert "camera_link" in tf.frames


def test_sibling_frames_through_a_common_parent():
    tf = TfTree()
    tf.add(Transform("base_link", "lidar", (0.5, 0, 1.0), (0, 0, 0, 1), static=True))
    tf.add(Transform("base_link", "camera", (0.3, 0, 0.5), (0, 0, 0, 1), static=True))
    np.testing.assert_allclose(tf.lookup("camera", "lidar") @ [0, 0, 0, 1], [0.2, 0, 0.5, 1])


def test_dynamic_transforms_use_latest_sample_at_or_before():
    tf = TfTree(history=3)
    for t, x in [(1.0, 1.0), (3.0, 3.0), (2.0, 2.0), (4.0, 4.0)]:
        tf.add(Transform("odom", "base_link", (x, 0, 0), (0, 0, 0, 1), stamp=t))
    at = lambda s: tf.lookup("odom", "base_link", s)[0, 3]  # noqa: E731
    assert (at(None), at(3.5), at(2.0), at(0.0)) == (4.0, 3.0, 2.0, 2.0)  # history 3 dropped t=1


def test_sensor_to_base_prefers_tf_then_falls_back_to_config():
    frames = FramesConfig()
    tf = TfTree()
    for t in camera_tf():
        tf.add(t)
    np.testing.assert_allclose(sensor_to_base(tf, "camera_color_optical_frame", frames),
                               tf.lookup("base_link", "camera_color_optical_frame"))
    fb = sensor_to_base(TfTree(), "camera_color_optical_frame", frames)
    np.testing.assert_allclose(fb, fallback_sensor_to_base(frames))
    np.testing.assert_allclose(fb[:3, 3], frames.sensor_translation)
    np.testing.assert_allclose(fb[:3, :3] @ [0, 0, 1], [1, 0, 0], atol=1e-12)  # default is an optical frame


def test_rpy_matrix_is_zyx():
    np.testing.assert_allclose(rpy_matrix(0, 0, np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(rpy_matrix(np.pi / 2, 0, 0) @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    r = Transform("a", "b", (0, 0, 0), (0.1, 0.2, 0.3, 0.9)).matrix()[:3, :3]
    roll, pitch, yaw = np.arctan2(r[2, 1], r[2, 2]), -np.arcsin(r[2, 0]), np.arctan2(r[1, 0], r[0, 0])
    np.testing.assert_allclose(rpy_matrix(roll, pitch, yaw), r, atol=1e-12)
    assert pytest.approx(np.linalg.det(r)) == 1.0


def test_matrix_quaternion_equals_scipy():
    """The replay's static TF quaternion (rowbag.geometry, no scipy import) is scipy's, bit for bit."""
    from scipy.spatial.transform import Rotation

    from rowbag.geometry import matrix_quaternion, rpy_matrix

    rng = np.random.default_rng(0)
    mats = [Rotation.random(random_state=i).as_matrix() for i in range(200)]
    mats += [rpy_matrix(*rng.uniform(-3.2, 3.2, 3))[:3, :3] for _ in range(200)]
    mats += [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    for m in mats:
        assert matrix_quaternion(m) == tuple(map(float, Rotation.from_matrix(m).as_quat()))
