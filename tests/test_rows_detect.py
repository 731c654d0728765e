"""RowDetector end to end on synthetic vineyards with known borders (thesis 5.2.1)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rowbag.config import RowsConfig
from rowbag.errors import InputError
from rowbag.perceive import RowDetector
from rowbag.perceive.depth import depth_to_points
from rowbag.types import Line, RowStatus

from tests.synthetic_rows import Box, camera_to_base, d435_cloud, d435_depth, vineyard, vlp16_cloud

OFFSET_TOL = 0.03  # m, issue 4
SLOPE_TOL = 0.02


def assert_line(got: Line | None, want: Line) -> None:
    assert got is not None
    assert abs(got.a - want.a) <= SLOPE_TOL, (got, want)
    # offset: perpendicular distance between the lines at the middle of the crop range
    x = 2.5
    assert abs(got.y(x) - want.y(x)) / math.sqrt(1 + want.a**2) <= OFFSET_TOL, (got, want)
    assert abs(got.b - want.b) <= OFFSET_TOL + 2.5 * SLOPE_TOL, (got, want)


def detect(scene, sensor="d435", frames=1, cfg=None, **kw):
    det = RowDetector(cfg or RowsConfig())
    xyz, t = d435_cloud(scene, **kw) if sensor == "d435" else vlp16_cloud(scene, **kw)
    for k in range(frames):
        res = det.detect(xyz, t, float(k))
    return det, res


@pytest.mark.parametrize("sensor", ["d435", "vlp16"])
@pytest.mark.parametrize("offset,yaw", [(0.0, 0.0), (0.35, 8.0), (-0.3, -12.0)])
def test_borders_recovered(sensor, offset, yaw):
    scene = vineyard(width=2.5, offset=offset, yaw_deg=yaw)
    _, res = detect(scene, sensor)
    assert res.status is RowStatus.OK
    assert_line(res.left, scene.left)
    assert_line(res.right, scene.right)
    assert res.lane_left is not None and res.lane_right is not None
    assert res.lane_left.b < res.left.b and res.lane_right.b > res.right.b
    assert res.n_points > 100 and res.obstacles.shape[1] == 2


def lane_bias(got: Line, want: Line, side: str, x: float = 2.5) -> float:
    """Signed perpendicular error of a border at ``x``, positive into the lane."""
    d = (got.y(x) - want.y(x)) / math.sqrt(1 + want.a**2)
    return -d if side == "left" else d


@pytest.mark.parametrize("sensor", ["d435", "vlp16"])
@pytest.mark.parametrize("offset,yaw", [(0.0, 0.0), (0.013, 0.0), (0.025, 0.0), (0.037, 6.0)])
def test_lane_facing_border_has_no_geometric_bias(sensor, offset, yaw):
    # walls exactly on (offset 0: y = ±1.25 is a voxel face), near and between voxel faces:
    # without sensor noise the borders sit on the walls to a fraction of a millimetre, so
    # neither the cells (centre vs edge) nor the weighted fit shift them
    scene = vineyard(width=2.5, offset=offset, yaw_deg=yaw)
    _, res = detect(scene, sensor, noise=0.0)
    assert res.status is RowStatus.OK
    assert abs(lane_bias(res.left, scene.left, "left")) < 5e-4
    assert abs(lane_bias(res.right, scene.right, "right")) < 5e-4


def test_range_noise_moves_the_lane_facing_border_by_a_fraction_of_sigma():
    # with 1 cm range noise the lane-facing voxel is the front tail of the noisy points: the
    # border moves ~7 mm (0.7 sigma) into the lane; foliage that rays penetrate pulls it the other
    # way (see the issue 4 report), so the lane-facing rule of the seed is kept
    biases = []
    for offset, yaw in [(0.0, 0.0), (0.2, 4.0), (-0.15, -6.0)]:
        scene = vineyard(width=2.5, offset=offset, yaw_deg=yaw)
        _, res = detect(scene, "vlp16", noise=0.01)
        biases += [lane_bias(res.left, scene.left, "left"), lane_bias(res.right, scene.right, "right")]
    assert 0.0 < np.mean(biases) < 0.012 and np.max(np.abs(biases)) < 0.015


def test_gappy_foliage_and_neighbour_rows():
    scene = vineyard(width=2.4, left_gaps=((1.8, 2.3), (3.6, 3.9)), right_gaps=((2.6, 3.1),))
    _, res = detect(scene, "d435")
    assert res.status is RowStatus.OK
    assert_line(res.left, scene.left)
    assert_line(res.right, scene.right)


def test_pergola_canopy_overhead_does_not_break_detection():
    scene = vineyard(width=2.5, canopy_z=2.1)
    xyz, _ = d435_cloud(scene)
    assert (xyz[:, 1] < -1.5).sum() > 10000  # the camera does see the canopy (y is down)
    _, res = detect(scene, "d435")
    assert res.status is RowStatus.OK
    assert_line(res.left, scene.left)
    assert_line(res.right, scene.right)


THESIS = dataclasses.replace(RowsConfig(), tracking="off")  # the thesis' per-frame pipeline


def test_only_right_side_visible_uses_tracked_width():
    both = vineyard(width=2.1, neighbours=False)
    det, res = detect(both, "vlp16", frames=40, cfg=THESIS)
    assert res.status is RowStatus.OK and res.width == pytest.approx(2.1, abs=0.03)
    right_only = vineyard(width=2.1, left=False, neighbours=False)
    xyz, t = vlp16_cloud(right_only, seed=1)
    res = det.detect(xyz, t, 41.0)
    assert res.status is RowStatus.ONE_SIDE
    assert_line(res.right, right_only.right)
    assert_line(res.left, right_only.left)  # placed at the tracked width, eq. 5.2
    assert res.left.a == res.right.a
    assert det.state.memory.last_side == "right"
    res = det.detect(xyz, t, 42.0)  # again alone: the previous side decides
    assert res.status is RowStatus.ONE_SIDE and res.right is not None
    assert_line(res.right, right_only.right)


def test_only_left_side_visible_after_both_uses_previous_lines():
    both = vineyard(width=2.5)
    det, _ = detect(both, "d435", frames=3, cfg=THESIS)
    left_only = vineyard(width=2.5, right=False, neighbours=False, offset=-0.6)
    xyz, t = d435_cloud(left_only)
    res = det.detect(xyz, t, 5.0)
    assert res.status is RowStatus.ONE_SIDE
    assert_line(res.left, left_only.left)
    assert res.right.b == pytest.approx(res.left.b - det.state.width * math.sqrt(1 + res.left.a**2))


def test_single_cluster_without_history_uses_its_trend():
    for side in ("left", "right"):
        scene = vineyard(width=2.5, left=side == "left", right=side == "right", neighbours=False)
        _, res = detect(scene, "vlp16")
        assert res.status is RowStatus.ONE_SIDE
        assert_line(getattr(res, side), getattr(scene, side))


def test_far_hedge_joining_the_rows_is_split_on_the_hole():
    hedge = Box((4.0, -3.0, 0.0), (4.4, 3.0, 1.6))
    scene = vineyard(width=2.5, boxes=(hedge,))
    det = RowDetector()
    xyz, t = d435_cloud(scene)
    res = det.detect(xyz, t, 0.0, debug=True)
    assert len(res.debug.contours) == 1  # one U-shaped zone
    assert res.status is RowStatus.OK
    assert_line(res.left, scene.left)
    assert_line(res.right, scene.right)


def test_obstacle_in_lane_is_reported_and_does_not_bend_borders():
    box = Box((2.0, 0.35, 0.0), (2.3, 0.75, 0.9))
    scene = vineyard(width=2.5, boxes=(box,))
    det, res = detect(scene, "d435", frames=3)
    assert res.status is RowStatus.OK
    assert_line(res.left, scene.left)
    assert_line(res.right, scene.right)
    obs = res.obstacles
    assert 0 < obs.shape[0] <= RowsConfig().max_obstacles
    on_box = (obs[:, 0] > 1.95) & (obs[:, 0] < 2.35) & (obs[:, 1] > 0.3) & (obs[:, 1] < 0.8)
    assert on_box.mean() > 0.9
    assert np.hypot(obs[0, 0], obs[0, 1]) <= np.hypot(obs[:, 0], obs[:, 1]).min() + 1e-6
    assert res.width == pytest.approx(2.5, abs=0.05)


def test_obstacles_are_thinned_to_the_bound():
    boxes = tuple(Box((1.5 + 0.7 * k, -0.6, 0.0), (1.8 + 0.7 * k, 0.6, 1.0)) for k in range(4))
    scene = vineyard(width=2.5, boxes=boxes)
    cfg = dataclasses.replace(RowsConfig(), max_obstacles=12)
    _, res = detect(scene, "vlp16", cfg=cfg)
    assert res.obstacles.shape == (12, 2)


def test_narrow_row_is_too_narrow():
    _, res = detect(vineyard(width=0.6, neighbours=False), "d435")
    assert res.status is RowStatus.TOO_NARROW
    assert not res.status.usable and res.lane_left is None


def test_rover_facing_the_crop_is_misaligned():
    _, res = detect(vineyard(width=2.5, yaw_deg=70.0), "d435")
    assert res.status is RowStatus.MISALIGNED
    assert res.lane_left is None and res.obstacles.shape == (0, 2)


def test_open_field_is_empty():
    det = RowDetector()
    xyz, t = d435_cloud(vineyard(left=False, right=False, neighbours=False))
    assert xyz.shape[0] > 100000  # ground only
    res = det.detect(xyz, t, 0.0)
    assert res.status is RowStatus.EMPTY


@pytest.mark.parametrize("xyz", [np.zeros((0, 3), np.float32), np.full((50, 3), np.nan, np.float32)])
def test_empty_cloud_gives_empty_not_an_exception(xyz):
    res = RowDetector().detect(xyz, np.eye(4), 3.0, debug=True)
    assert res.status is RowStatus.EMPTY and res.stamp == 3.0 and res.debug is not None


def test_nan_points_are_tolerated():
    scene = vineyard(width=2.5)
    xyz, t = vlp16_cloud(scene)
    dirty = xyz.copy()
    dirty[::7] = np.nan
    dirty[3::11, 1] = np.inf
    clean = dirty[np.isfinite(dirty).all(axis=1)]
    a = RowDetector().detect(dirty, t, 0.0)
    b = RowDetector().detect(clean, t, 0.0)
    assert a.status is RowStatus.OK and a.left == b.left and a.right == b.right


def test_depth_image_input_equals_the_equivalent_cloud():
    scene = vineyard(width=2.4, offset=0.2, yaw_deg=5.0)
    depth, intr, t = d435_depth(scene, stamp=7.0)
    from_depth = RowDetector().detect_depth(depth, intr, t)
    v, u = np.indices(depth.depth_m.shape)
    z = depth.depth_m.astype(np.float64)
    ok = np.isfinite(z) & (z > 0)
    cloud = np.column_stack([(u[ok] - intr.cx) / intr.fx * z[ok], (v[ok] - intr.cy) / intr.fy * z[ok], z[ok]])
    from_cloud = RowDetector().detect(cloud.astype(np.float32), t, 7.0)
    assert from_depth.status is from_cloud.status is RowStatus.OK
    for name in ("left", "right", "lane_left", "lane_right"):
        g, w = getattr(from_depth, name), getattr(from_cloud, name)
        assert g.a == pytest.approx(w.a, abs=1e-5) and g.b == pytest.approx(w.b, abs=1e-5)
    assert from_depth.stamp == 7.0
    assert_line(from_depth.left, scene.left)
    assert depth_to_points(depth, intr).shape[0] == ok.sum()


def test_millimetre_clouds_are_scaled():
    scene = vineyard(width=2.5)
    xyz, t = vlp16_cloud(scene)
    res = RowDetector(cloud_scale=0.001).detect(xyz * 1000.0, t, 0.0)
    assert res.status is RowStatus.OK
    assert_line(res.left, scene.left)


def test_lane_choice_right_and_left():
    scene = vineyard(width=2.5)
    for lane in ("right", "left"):
        _, res = detect(scene, "vlp16", cfg=dataclasses.replace(RowsConfig(), lane=lane))
        centre = (res.left.b + res.right.b) / 2
        if lane == "right":
            assert res.lane_left.b == pytest.approx((res.left.b - 0.3 + res.right.b + 0.3) / 2, abs=1e-3)
            assert res.lane_left.b == pytest.approx(centre, abs=1e-3)
        else:
            assert res.lane_right.b == pytest.approx(centre, abs=1e-3)


def test_debug_products_only_on_request():
    scene = vineyard(width=2.5)
    xyz, t = d435_cloud(scene)
    det = RowDetector()
    plain = det.detect(xyz, t, 0.0)
    assert plain.debug is None and det.last_step_ms
    res = RowDetector().detect(xyz, t, 0.0, debug=True)
    d = res.debug
    assert d.kept_points.shape[1] == 3 and d.kept_points.shape[0] == res.n_points
    assert d.grid.shape == det.box.shape[:2] == (120, 160) and d.grid.dtype == np.uint8
    assert len(d.contours) >= 2 and all(c.shape[1] == 2 for c in d.contours)
    assert d.left_border.shape[0] >= 5 and d.right_border.shape[0] >= 5
    assert np.all(d.left_border[:, 1] > 0) and np.all(d.right_border[:, 1] < 0)
    assert set(d.step_ms) >= {"voxel_crop", "outliers", "shadow", "contours", "borders", "lines"}
    assert res.left == plain.left  # debug does not change the result


def test_deterministic_and_reset():
    scene = vineyard(width=2.3)
    xyz, t = d435_cloud(scene)
    det = RowDetector()
    a = det.detect(xyz, t, 0.0)
    w1 = det.state.width
    det.detect(xyz, t, 1.0)
    assert det.state.width != w1
    det.reset()
    assert det.state.width == RowsConfig().width_init and det.state.memory.last_side is None
    b = det.detect(xyz, t, 0.0)
    assert (a.left, a.right, a.width) == (b.left, b.right, b.width)
    np.testing.assert_array_equal(a.obstacles, b.obstacles)


def test_open3d_outlier_method_gives_the_same_borders():
    scene = vineyard(width=2.5)
    cfg = dataclasses.replace(RowsConfig(), outlier_method="open3d")
    _, res = detect(scene, "vlp16", cfg=cfg)
    assert res.status is RowStatus.OK
    assert_line(res.left, scene.left)


def test_bad_input_is_a_clear_error():
    det = RowDetector()
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        det.detect(np.zeros((5, 2)), np.eye(4), 0.0)
    with pytest.raises(InputError, match="4x4"):
        det.detect(np.zeros((5, 3)), np.eye(3), 0.0)


def test_camera_pitch_is_handled_by_the_transform():
    scene = vineyard(width=2.5)
    _, res = detect(scene, "d435", cam_to_base=camera_to_base(pitch_deg=15.0))
    assert res.status is RowStatus.OK
    assert_line(res.left, scene.left)
    assert_line(res.right, scene.right)


def test_bad_config_is_a_config_error():
    from rowbag.errors import ConfigError

    with pytest.raises(ConfigError, match="max_height"):
        RowDetector(dataclasses.replace(RowsConfig(), max_height=0.1))
    with pytest.raises(ConfigError, match="outlier_method"):
        RowDetector(dataclasses.replace(RowsConfig(), outlier_method="median"))
