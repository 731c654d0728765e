"""depth_to_points: pinhole back-projection, invalid pixels, stride, mask, max depth."""

from __future__ import annotations

import numpy as np
import pytest

from rowbag.perceive.depth import depth_to_points
from rowbag.types import CameraIntrinsics, DepthImage

INTR = CameraIntrinsics(width=8, height=6, fx=4.0, fy=5.0, cx=3.5, cy=2.5, frame_id="cam")


def _depth(z: np.ndarray) -> DepthImage:
    return DepthImage(stamp=1.0, frame_id="cam", depth_m=z.astype(np.float32))


def test_pixels_project_back_onto_their_pixel():
    rng = np.random.default_rng(0)
    z = rng.uniform(0.5, 4.0, (6, 8))
    pts = depth_to_points(_depth(z), INTR)
    assert pts.shape == (48, 3) and pts.dtype == np.float32
    u = INTR.fx * pts[:, 0] / pts[:, 2] + INTR.cx
    v = INTR.fy * pts[:, 1] / pts[:, 2] + INTR.cy
    vv, uu = np.mgrid[0:6, 0:8]
    np.testing.assert_allclose(u, uu.ravel(), atol=1e-4)
    np.testing.assert_allclose(v, vv.ravel(), atol=1e-4)
    np.testing.assert_allclose(pts[:, 2], z.ravel().astype(np.float32))


def test_optical_axes_right_down_forward():
    z = np.full((6, 8), 2.0)
    pts = depth_to_points(_depth(z), INTR).reshape(6, 8, 3)
    assert pts[0, 7, 0] > 0 and pts[0, 0, 0] < 0  # right column → +x
    assert pts[5, 0, 1] > 0 and pts[0, 0, 1] < 0  # bottom row → +y
    assert np.all(pts[..., 2] == 2.0)


def test_invalid_pixels_dropped():
    z = np.full((6, 8), 1.0)
    z[0, 0] = np.nan
    z[1, 1] = 0.0
    z[2, 2] = -1.0
    z[3, 3] = np.inf
    z[4, 4] = 9.0
    assert depth_to_points(_depth(z), INTR).shape == (44, 3)
    assert depth_to_points(_depth(z), INTR, max_depth=5.0).shape == (43, 3)
    assert np.isfinite(depth_to_points(_depth(z), INTR, max_depth=5.0)).all()


def test_stride_and_mask():
    z = np.arange(48, dtype=np.float32).reshape(6, 8) + 1.0
    pts = depth_to_points(_depth(z), INTR, stride=2)
    np.testing.assert_array_equal(pts[:, 2], z[::2, ::2].ravel())
    mask = np.zeros((6, 8), bool)
    mask[2, 4] = True
    mask[3, 4] = True  # dropped by stride 2 (odd row)
    only = depth_to_points(_depth(z), INTR, stride=2, mask=mask)
    assert only.shape == (1, 3) and only[0, 2] == z[2, 4]
    np.testing.assert_allclose(only[0, :2], [(4 - 3.5) / 4.0 * z[2, 4], (2 - 2.5) / 5.0 * z[2, 4]])


def test_empty_and_all_invalid():
    z = np.full((6, 8), np.nan)
    assert depth_to_points(_depth(z), INTR).shape == (0, 3)


def test_bad_shapes_rejected():
    with pytest.raises(ValueError, match="camera info"):
        depth_to_points(_depth(np.ones((5, 8))), INTR)
    with pytest.raises(ValueError, match="mask"):
        depth_to_points(_depth(np.ones((6, 8))), INTR, mask=np.ones((3, 3), bool))
    with pytest.raises(ValueError, match="stride"):
        depth_to_points(_depth(np.ones((6, 8))), INTR, stride=0)
