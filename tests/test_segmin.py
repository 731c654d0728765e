"""SegMin peer baseline on synthetic depth images of a vineyard lane (analytic ray casting)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rowbag.baselines.segmin import (
    SegMinController,
    column_histogram,
    crop_mask,
    minimum_column,
    normalised_offset,
    pixel_heights,
    quadratic_law,
)
from rowbag.config import BaselineConfig
from rowbag.errors import ConfigError
from rowbag.types import CameraIntrinsics, ColorImage, DepthImage

W, H = 320, 180
INTR = CameraIntrinsics(W, H, fx=168.0, fy=168.0, cx=(W - 1) / 2, cy=(H - 1) / 2, frame_id="cam")
CAM_HEIGHT = 0.5
# optical (x right, y down, z forward) -> base_link (x forward, y left, z up), 0.3 m ahead
CAM_TO_BASE = np.array(
    [[0, 0, 1, 0.3], [-1, 0, 0, 0.0], [0, -1, 0, CAM_HEIGHT], [0, 0, 0, 1]], dtype=float
)


def render(lateral: float = 0.0, yaw: float = 0.0, half_width: float = 1.25, wall_top: float = 1.8,
           ceiling: float | None = None) -> DepthImage:
    """Depth image of two foliage walls at y = ±half_width (row frame), ground, optional ceiling.

    The camera sits at row-frame y = ``lateral`` with heading ``yaw`` (left positive).
    """
    v, u = np.mgrid[0:H, 0:W].astype(float)
    d_cam = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u)], axis=-1)
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ CAM_TO_BASE[:3, :3]
    d = d_cam @ rot.T
    p = np.array([0.0, lateral, CAM_HEIGHT])
    t = np.full((H, W), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for y_wall in (half_width, -half_width):
            tw = (y_wall - p[1]) / d[..., 1]
            z = p[2] + tw * d[..., 2]
            ok = (tw > 0) & (z >= 0) & (z <= wall_top)
            t = np.where(ok & (tw < t), tw, t)
        tg = -p[2] / d[..., 2]
        t = np.where((tg > 0) & (tg < t), tg, t)
        if ceiling is not None:
            tc = (ceiling - p[2]) / d[..., 2]
            t = np.where((tc > 0) & (tc < t), tc, t)
    depth = np.where(np.isfinite(t) & (t < 10.0), t, np.nan).astype(np.float32)  # z_cam = t
    return DepthImage(0.0, "cam", depth)


@pytest.fixture
def ctrl() -> SegMinController:
    return SegMinController(BaselineConfig())


def test_centre_between_two_walls(ctrl: SegMinController) -> None:
    r = ctrl.step(render(), INTR, CAM_TO_BASE)
    assert r.status == "ok"
    assert abs(r.offset) < 0.02
    assert abs(r.centre_column - (W - 1) / 2) <= 3
    assert abs(r.w) < 1e-3 and r.v == pytest.approx(0.4, abs=1e-3)


@pytest.mark.parametrize("lateral, yaw", [(0.4, 0.0), (0.0, 0.15), (0.3, 0.1)])
def test_turns_right_when_left_of_centre_or_heading_left(ctrl: SegMinController, lateral: float, yaw: float) -> None:
    r = ctrl.step(render(lateral=lateral, yaw=yaw), INTR, CAM_TO_BASE)
    assert r.status == "ok"
    assert r.offset > 0.02 and r.w < 0.0
    mirrored = ctrl.step(render(lateral=-lateral, yaw=-yaw), INTR, CAM_TO_BASE)
    assert mirrored.offset == pytest.approx(-r.offset, abs=0.02)
    assert mirrored.w > 0.0
    assert r.v < 0.4


def test_pergola_no_empty_column_still_centred(ctrl: SegMinController) -> None:
    depth = render(ceiling=1.9, wall_top=1.9)
    cfg = ctrl.cfg
    # below 3 m the canopy fills the top of every column: no column is empty
    mask = crop_mask(depth.depth_m, cfg, pixel_heights(depth.depth_m, INTR, CAM_TO_BASE, cfg.stride))
    assert mask.sum(axis=0).min() > 0
    r = ctrl.step(depth, INTR, CAM_TO_BASE)
    assert r.status == "ok" and abs(r.offset) < 0.03
    off = ctrl.step(render(lateral=0.4, ceiling=1.9, wall_top=1.9), INTR, CAM_TO_BASE)
    assert off.offset > 0.02 and off.w < 0.0


def test_ground_is_not_crop_without_extrinsics_it_is() -> None:
    cfg = BaselineConfig()
    depth = render(half_width=20.0)  # walls out of range: only ground is near
    ctrl = SegMinController(cfg)
    assert ctrl.step(depth, INTR, CAM_TO_BASE).status == "empty"
    assert ctrl.step(depth).status == "ok"  # no extrinsics: ground pixels count as obstacles


def test_no_valid_depth_stops(ctrl: SegMinController) -> None:
    depth = DepthImage(1.0, "cam", np.full((H, W), np.nan, np.float32))
    r = ctrl.step(depth, INTR, CAM_TO_BASE)
    assert r.status == "empty" and r.v == 0.0 and r.w == 0.0 and r.centre_column == -1
    straight = SegMinController(BaselineConfig(empty_action="straight")).step(depth)
    assert straight.v == 0.4 and straight.w == 0.0


def test_color_mask_restricts_to_green() -> None:
    cfg = BaselineConfig(use_color=True)
    depth = render()
    grey = ColorImage(0.0, "cam", np.full((H, W, 3), 128, np.uint8))
    green = ColorImage(0.0, "cam", np.tile(np.array([40, 160, 40], np.uint8), (H, W, 1)))
    ctrl = SegMinController(cfg)
    assert ctrl.step(depth, INTR, CAM_TO_BASE, grey).status == "empty"
    assert ctrl.step(depth, INTR, CAM_TO_BASE, green).status == "ok"


def test_minimum_column_is_centre_of_widest_flat_run() -> None:
    hist = np.array([9, 9, 0, 0, 0, 0, 0, 9, 0, 9], float)
    assert minimum_column(hist, 0.05) == 4.0
    assert minimum_column(column_histogram(np.eye(5, dtype=bool), 0.0), 0.0) == 2.0


def test_quadratic_law_and_offset() -> None:
    cfg = BaselineConfig(k_w=4.0, k_v=1.0, v_max=0.4, w_max=1.0)
    assert normalised_offset(0, 101) == -1.0 and normalised_offset(100, 101) == 1.0
    assert normalised_offset(50, 101) == 0.0
    v, w = quadratic_law(0.25, cfg)
    assert w == pytest.approx(-0.25) and v == pytest.approx(0.4 * (1 - 0.0625))
    v2, w2 = quadratic_law(-0.25, cfg)
    assert w2 == pytest.approx(0.25) and v2 == v
    assert quadratic_law(1.0, cfg)[1] == -1.0  # clipped to w_max
    assert quadratic_law(1.0, cfg)[0] == 0.0


def test_bad_config_rejected() -> None:
    with pytest.raises(ConfigError):
        SegMinController(BaselineConfig(stride=0))
    with pytest.raises(ConfigError):
        SegMinController(BaselineConfig(min_depth=3.0, max_depth=1.0))


def test_coasts_past_the_row_end_then_stops() -> None:
    ctrl = SegMinController(BaselineConfig(empty_grace_s=2.0))
    nothing = np.full((H, W), np.nan, np.float32)
    assert ctrl.step(render(), INTR, CAM_TO_BASE).status == "ok"
    coast = ctrl.step(DepthImage(1.5, "cam", nothing), INTR, CAM_TO_BASE)
    assert coast.status == "coasting" and coast.v == 0.4 and coast.w == 0.0
    stop = ctrl.step(DepthImage(2.5, "cam", nothing), INTR, CAM_TO_BASE)
    assert stop.status == "empty" and stop.v == 0.0
    ctrl.reset()
    assert ctrl.step(DepthImage(2.6, "cam", nothing)).status == "empty"
