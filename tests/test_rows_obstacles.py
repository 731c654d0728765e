"""Obstacle solidity (issue 8): blade tips of tall grass are not obstacles, solid bodies are."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rowbag.config import RowsConfig
from rowbag.perceive import RowDetector, obstacles
from rowbag.perceive.reduce import VoxelBox
from rowbag.types import RowStatus

from tests.synthetic_rows import D435_QUARTER, Box, d435_cloud, vineyard, vlp16_cloud

CFG = RowsConfig()
BOX = VoxelBox.from_config(CFG)  # 5 cm lattice, z from min_height 0.45 m
RES = BOX.resolution
EXTENT = obstacles.cells_for(CFG.obstacle_min_extent, RES)
RISE = obstacles.cells_for(CFG.obstacle_min_rise, RES)


def lattice(*voxels: np.ndarray) -> np.ndarray:
    """Sorted distinct linear indices of (K, 3) integer voxel coordinates (ix, iy, iz)."""
    _, ny, nz = BOX.shape
    v = np.vstack(voxels).astype(np.int64)
    return np.unique((v[:, 0] * ny + v[:, 1]) * nz + v[:, 2])


def cell_of(x: float, y: float) -> tuple[int, int]:
    return int((x - BOX.origin[0]) / RES), int((y - BOX.origin[1]) / RES)


def column(ix: int, iy: int, layers: range) -> np.ndarray:
    return np.array([(ix, iy, iz) for iz in layers])


def blade_tips(n: int, seed: int = 0, away_from: np.ndarray | None = None) -> np.ndarray:
    """``n`` blade tips in the lane, 1-2 voxels high, at least 3 cells apart (no two touch) and
    not touching the voxels ``away_from`` (a body they would merge with)."""
    rng = np.random.default_rng(seed)
    ix, iy = cell_of(0.5, -0.9)
    cells = np.array([(ix + 3 * i, iy + 3 * j) for i in range(30) for j in range(12)])
    if away_from is not None:
        gap = np.abs(cells[:, None, :] - away_from[None, :, :2]).max(axis=2).min(axis=1)
        cells = cells[gap >= 2]
    picks = cells[rng.choice(len(cells), n, replace=False)]
    heights = rng.integers(1, 3, n)
    return np.vstack([column(cx, cy, range(h)) for (cx, cy), h in zip(picks, heights)])


def solid(index: np.ndarray) -> np.ndarray:
    return obstacles.solid_bodies(index, BOX.shape, EXTENT, RISE)


def test_defaults_are_whole_cells():
    assert (EXTENT, RISE) == (6, 6)
    assert obstacles.cells_for(0.0, RES) == 0 and obstacles.cells_for(0.051, RES) == 2


def test_scattered_blade_tips_are_not_obstacles():
    index = lattice(blade_tips(120))
    assert index.size > 120
    assert not solid(index).any()


def test_thin_post_is_kept_whole():
    ix, iy = cell_of(2.0, 0.1)  # 0.1 m post: 2 x 2 cells, 1.0 m above min_height
    post = np.vstack([column(ix + i, iy + j, range(20)) for i in range(2) for j in range(2)])
    index = lattice(post, blade_tips(60, seed=1, away_from=post))
    keep = solid(index)
    assert keep[np.isin(index, lattice(post))].all()
    assert keep.sum() == lattice(post).size  # the tips stay out


def test_post_seen_edge_on_by_a_lidar_is_kept():
    ix, iy = cell_of(3.0, 0.0)  # one cell wide, one voxel every 3 layers (sparse rings)
    index = lattice(np.array([(ix, iy, iz) for iz in range(0, 24, 3)]))
    assert solid(index).all()


def test_low_box_face_one_voxel_high_is_kept():
    ix, iy = cell_of(2.5, -0.2)  # 0.5 m wide face, a single lattice layer above min_height
    face = np.array([(ix, iy + j, 0) for j in range(10)])
    assert solid(lattice(face)).all()


def test_person_sized_cylinder_is_kept_with_its_nearest_voxel():
    cx, cy = cell_of(2.0, 0.0)  # 0.5 m diameter, 1.75 m tall: its near half-arc
    a = np.linspace(np.pi / 2, 3 * np.pi / 2, 40)
    arc = np.unique(np.column_stack([cx + 5 + 5 * np.cos(a), cy + 5 * np.sin(a)]).round().astype(int), axis=0)
    body = np.vstack([column(i, j, range(26)) for i, j in arc])
    index = lattice(body, blade_tips(60, seed=2, away_from=body))
    keep = solid(index)
    body_index = lattice(body)
    assert keep[np.isin(index, body_index)].all()
    assert not keep[~np.isin(index, body_index)].any()


def test_small_low_clump_is_vegetation_but_wide_or_tall_is_not():
    ix, iy = cell_of(2.0, 0.0)
    clump = np.array([(ix + i, iy + j, k) for i in range(3) for j in range(3) for k in range(3)])
    assert not solid(lattice(clump)).any()  # 0.15 m wide, 0.15 m high
    wide = np.array([(ix + i, iy, 0) for i in range(EXTENT)])
    tall = column(ix, iy, range(RISE))
    assert solid(lattice(wide)).all() and solid(lattice(tall)).all()
    assert not solid(lattice(wide[:-1])).any() and not solid(lattice(tall[:-1])).any()


def test_zero_thresholds_keep_everything():
    index = lattice(blade_tips(30))
    assert obstacles.solid_bodies(index, BOX.shape, 0, 0).all()
    assert obstacles.solid_bodies(np.zeros(0, np.int64), BOX.shape, EXTENT, RISE).shape == (0,)


def test_opening_composes_with_solidity():
    ix, iy = cell_of(2.5, -0.2)
    face = lattice(np.array([(ix, iy + j, 0) for j in range(10)]))  # one cell thick
    assert obstacles.obstacle_voxels(face, BOX.shape, RES, 0.3, 0.3, 1).all()
    assert not obstacles.obstacle_voxels(face, BOX.shape, RES, 0.3, 0.3, 2).any()


def grass_scene(n: int, seed: int, extra: tuple[Box, ...] = ()):
    """Blades (3 x 1 cm, 0.47-0.62 m tall) scattered in the lane, plus ``extra`` boxes."""
    rng = np.random.default_rng(seed)
    xy = np.column_stack([rng.uniform(1.0, 4.0, n), rng.uniform(-0.7, 0.7, n)])
    h = rng.uniform(0.47, 0.62, n)
    blades = tuple(Box((x, y, 0.0), (x + 0.03, y + 0.01, z)) for (x, y), z in zip(xy, h))
    return vineyard(width=2.5, boxes=blades + extra)


@pytest.mark.parametrize("sensor", ["d435", "vlp16"])
def test_detector_drops_grass_but_keeps_a_post(sensor):
    post = Box((2.5, -0.05, 0.0), (2.6, 0.05, 1.2))
    scene = grass_scene(30, seed=3, extra=(post,))
    xyz, t = d435_cloud(scene, intr=D435_QUARTER) if sensor == "d435" else vlp16_cloud(scene)
    base = dataclasses.replace(CFG, obstacle_low=False)  # the solidity test alone over min_height (issue 8)
    off = dataclasses.replace(base, obstacle_min_extent=0.0, obstacle_min_rise=0.0, max_obstacles=100_000)  # all points
    res_off = RowDetector(off).detect(xyz, t, 0.0)
    res = RowDetector(base).detect(xyz, t, 0.0)
    assert res.status is RowStatus.OK and res_off.status is RowStatus.OK
    on_post = (res.obstacles[:, 0] > 2.45) & (res.obstacles[:, 0] < 2.65) & (np.abs(res.obstacles[:, 1]) < 0.1)
    off_obs = res_off.obstacles
    on_post_off = (off_obs[:, 0] > 2.45) & (off_obs[:, 0] < 2.65) & (np.abs(off_obs[:, 1]) < 0.1)
    assert (~on_post_off).sum() >= 3  # without the test, blade tips are obstacles
    assert on_post.all() and on_post.sum() > 0  # with it, only the post
    # nearest first, and the nearest post point survives
    d = np.hypot(res.obstacles[:, 0], res.obstacles[:, 1])
    d_off = np.hypot(*off_obs[on_post_off].T)
    assert d[0] == pytest.approx(d_off.min(), abs=1e-6)


def test_detector_keeps_a_box_among_grass():
    box = Box((2.0, -0.3, 0.0), (2.4, 0.3, 0.6))  # 0.6 m fruit-box stack in the lane
    scene = grass_scene(30, seed=4, extra=(box,))
    xyz, t = d435_cloud(scene, intr=D435_QUARTER)
    res = RowDetector(CFG).detect(xyz, t, 0.0)
    assert res.status is RowStatus.OK
    obs = res.obstacles
    on_box = (obs[:, 0] > 1.95) & (obs[:, 0] < 2.45) & (np.abs(obs[:, 1]) < 0.35)
    assert obs.shape[0] > 0 and on_box.all()
    assert obs[0, 0] < 2.1  # the near face is there


@pytest.mark.parametrize("sensor", ["d435", "vlp16"])
def test_path_guard_reports_a_trunk_ahead_without_lane_lines(sensor):
    """Two trunks and nothing else in view (a bare orchard seen by a camera): no lane lines, but
    the trunk on the rover's straight path is a path obstacle (it stops a coast or the fallback);
    the one 1 m to the side is not."""
    ahead = Box((1.5, -0.08, 0.0), (1.66, 0.08, 1.8))
    aside = Box((1.5, -1.08, 0.0), (1.66, -0.92, 1.8))
    scene = vineyard(left=False, right=False, neighbours=False, boxes=(ahead, aside))
    xyz, t = d435_cloud(scene, intr=D435_QUARTER) if sensor == "d435" else vlp16_cloud(scene)
    res = RowDetector(CFG).detect(xyz, t, 0.0)
    assert not res.has_lanes and res.obstacles.shape[0] == 0
    p = res.path_obstacles
    assert p.shape[0] > 0 and (np.abs(p[:, 1]) <= CFG.path_guard_half_width).all()
    assert ((p[:, 0] > 1.45) & (p[:, 0] < 1.7)).all()  # the trunk ahead only
    off = RowDetector(dataclasses.replace(CFG, path_guard_reach=0.0)).detect(xyz, t, 0.0)
    assert off.path_obstacles.shape[0] == 0


def test_path_guard_with_lane_lines_leaves_the_lane_obstacles_unchanged():
    box = Box((2.0, -0.3, 0.0), (2.4, 0.3, 0.6))
    scene = grass_scene(30, seed=4, extra=(box,))
    xyz, t = d435_cloud(scene, intr=D435_QUARTER)
    res = RowDetector(CFG).detect(xyz, t, 0.0)
    off = RowDetector(dataclasses.replace(CFG, path_guard_reach=0.0)).detect(xyz, t, 0.0)
    assert res.status is RowStatus.OK
    np.testing.assert_array_equal(res.obstacles, off.obstacles)
    assert res.path_obstacles.shape[0] > 0 and (res.path_obstacles[:, 0] > 1.95).all()
