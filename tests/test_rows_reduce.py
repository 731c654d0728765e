"""Reduction (thesis 5.2.1 steps 1-7): voxel hash equals open3d, reference count, outliers."""

from __future__ import annotations

import numpy as np
import pytest

from rowbag.config import RowsConfig
from rowbag.o3d import o3d
from rowbag.perceive import reduce

BOX = reduce.VoxelBox.from_config(RowsConfig(min_height=0.2))  # the geometry the clouds below are drawn for


def _cloud(n=20000, seed=0):
    """Random points kept away from voxel faces (float32 rounding there is a coin toss)."""
    rng = np.random.default_rng(seed)
    cells = rng.integers([-40, -120, -14], [160, 120, 46], (n, 3))
    return ((cells + rng.uniform(0.05, 0.95, (n, 3))) * 0.05 + [0.0, 0.0, 0.2]).astype(np.float32)


def test_box_geometry():
    assert BOX.shape == (120, 160, 32) and BOX.origin == (-1.0, -4.0, 0.2)


def test_voxel_centroids_match_open3d_on_the_box():
    pts = _cloud()
    t = np.eye(4)
    lo, hi = np.array(BOX.origin), np.array(BOX.origin) + np.array(BOX.shape) * BOX.resolution
    # open3d anchors its lattice at min_bound - size / 2: make the first voxel's centre the
    # minimum of the cloud (an anchor there, no other point in the first layer of any axis)
    pts = pts[~((pts >= lo) & (pts < lo + BOX.resolution)).any(axis=1)]
    anchor = np.array(BOX.origin) + BOX.resolution / 2
    pts = np.vstack([pts, anchor]).astype(np.float32)
    inside = pts[((pts >= lo) & (pts < hi)).all(axis=1)]
    vox = reduce.voxelise(pts, t, 1.0, BOX, with_z=True)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(inside.astype(np.float64)))
    ref = np.asarray(pc.voxel_down_sample(BOX.resolution).points)
    ours = np.column_stack([vox.xy, vox.z])
    assert ours.shape == ref.shape
    def key(a):
        return np.lexsort(np.floor((a - lo) / BOX.resolution).T)

    np.testing.assert_allclose(ours[key(ours)], ref[key(ref)], atol=1e-4)


def test_reference_count_is_distinct_voxels_of_the_whole_cloud():
    pts = _cloud()
    pts = np.vstack([pts, [[80.0, -70.0, 30.0], [80.01, -70.01, 30.01], [-200.0, 0.0, 0.0]]]).astype(np.float32)
    vox = reduce.voxelise(pts, np.eye(4), 1.0, BOX)
    keys = np.floor((pts.astype(np.float64) - np.array(BOX.origin)) / BOX.resolution).astype(np.int64)
    assert vox.n_reference == len({tuple(k) for k in keys})


def test_scale_transform_and_nan_points():
    t = np.eye(4)
    t[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # optical -> rover
    t[:3, 3] = [0.3, 0.0, 0.5]
    mm = np.array([[0.0, 0.0, 2000.0], [np.nan, 1.0, 1.0], [np.inf, 0, 0], [100.0, -200.0, 3000.0]], np.float32)
    vox = reduce.voxelise(mm, t, 0.001, BOX, with_z=True)
    got = np.column_stack([vox.xy, vox.z])
    np.testing.assert_allclose(got, [[2.3, 0.0, 0.5], [3.3, -0.1, 0.7]], atol=1e-5)
    assert vox.n_reference == 2


def test_lattice_outlier_removal_drops_isolated_voxels_only():
    yy, zz = np.meshgrid(np.arange(40) * 0.05, np.arange(20) * 0.05)
    wall = np.column_stack([np.full(yy.size, 2.02), yy.ravel() - 1.0, zz.ravel() + 0.31])
    lone = np.array([[4.02, 3.0, 1.5], [0.52, -3.5, 0.3]])
    vox = reduce.voxelise(np.vstack([wall, lone]).astype(np.float32), np.eye(4), 1.0, BOX, with_z=True)
    keep = reduce.lattice_inliers(vox.index, BOX, 2.0)
    ref = reduce.open3d_inliers(np.column_stack([vox.xy, vox.z]), 16, 2.0)
    assert abs(int(keep.sum()) - int(ref.sum())) <= 0.02 * keep.size  # agrees with open3d
    assert keep.sum() >= 0.95 * wall.shape[0]
    dropped = vox.xy[~keep]
    assert any(np.allclose(d, [4.02, 3.0], atol=1e-4) for d in dropped)
    assert any(np.allclose(d, [0.52, -3.5], atol=1e-4) for d in dropped)


def test_open3d_outlier_removal_agrees_on_isolated_points():
    yy, zz = np.meshgrid(np.arange(40) * 0.05, np.arange(20) * 0.05)
    wall = np.column_stack([np.full(yy.size, 2.0), yy.ravel(), zz.ravel() + 0.3])
    pts = np.vstack([wall, [[4.0, 3.0, 1.5]]])
    keep = reduce.open3d_inliers(pts, 16, 2.0)
    assert not keep[-1] and keep[:-1].mean() > 0.9


def test_empty_rule():
    cfg = RowsConfig()
    assert reduce.is_empty(10, 100, cfg)  # below min_points
    assert reduce.is_empty(40, 1000, cfg)  # below 5 %
    assert not reduce.is_empty(60, 1000, cfg)


def _reference_voxelise(xyz: np.ndarray, t: np.ndarray, scale: float, box: reduce.VoxelBox):
    """Straightforward voxeliser: floor of the same voxel coordinates, ``np.unique`` rows,
    float64 means; (box index, centroids, reference count) of the whole finite cloud."""
    q = reduce.voxel_units(xyz, t, scale, box).reshape(-1, 3).astype(np.float64)
    q = q[np.isfinite(q).all(axis=1)]
    cells, inverse = np.unique(np.floor(q), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    counts = np.bincount(inverse, minlength=len(cells))
    sums = np.stack([np.bincount(inverse, q[:, k], minlength=len(cells)) for k in range(3)], axis=1)
    centroids = (sums / counts[:, None] - reduce._OFFSET) * box.resolution + np.array(box.origin)
    rel = cells - reduce._OFFSET
    inside = ((rel >= 0) & (rel < np.array(box.shape))).all(axis=1)
    index = np.ravel_multi_index(rel[inside].astype(np.int64).T, box.shape)
    order = np.argsort(index)
    return index[order], centroids[inside][order], len(cells)


def _random_cloud(seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Points in and around the box, on voxel faces, far beyond the packed range, NaN and inf
    (every third seed: only points near the box, the one-pass case)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 3000))
    box = rng.uniform([-1.0, -5.0, -0.5], [6.0, 5.0, 2.5], (n, 3))
    faces = rng.integers([-5, -90, -5], [110, 90, 40], (n // 4, 3)) * 0.05 + [0.0, -4.0, 0.2]  # on faces
    dup = box[rng.integers(0, max(n, 1), n // 2)] if n else np.zeros((0, 3))  # many points per voxel
    dup = dup + rng.normal(0.0, 0.004, dup.shape)
    far = rng.choice([-1.0, 1.0], (n // 8, 3)) * rng.uniform(40.0, 3e4, (n // 8, 3))  # past ±51 m / ±12.8 m
    edge = np.array([[-51.2, 0.0, 0.5], [-51.21, 0.0, 0.5], [-51.19, 0.0, 0.5], [0.1, 0.1, -12.6], [0.1, 0.1, 13.5]])
    bad = rng.uniform(-3.0, 3.0, (n // 10, 3))
    bad[rng.random(bad.shape) < 0.4] = np.nan
    bad[rng.random(bad.shape) < 0.2] = np.inf
    bad[rng.random(bad.shape) < 0.1] = 1e30
    pts = np.vstack([box, faces, dup] if seed % 3 == 2 else [box, faces, dup, far, edge, bad])  # all near / not
    pts = pts[rng.permutation(len(pts))]
    t = np.eye(4)
    if seed % 2:  # a rotated, translated sensor in millimetres
        a = rng.uniform(-0.3, 0.3)
        t[:3, :3] = [[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]]
        t[:3, 3] = rng.uniform(-0.5, 0.5, 3)
        return (pts * 1000.0).astype(np.float32), t, 0.001
    return pts.astype(np.float32), t, 1.0


@pytest.mark.parametrize("seed", range(12))
def test_voxelise_equals_a_straightforward_reference(seed, monkeypatch):
    if seed % 4 == 3:  # many chunks, the last one partial
        monkeypatch.setattr(reduce, "_CHUNK", 64)
    xyz, t, scale = _random_cloud(seed)
    vox = reduce.voxelise(xyz, t, scale, BOX, with_z=True)
    index, centroids, n_reference = _reference_voxelise(xyz, t, scale, BOX)
    assert vox.n_reference == n_reference
    np.testing.assert_array_equal(vox.index, index)
    assert vox.index.dtype == np.int64 and vox.xy.dtype == np.float32 and vox.z.dtype == np.float32
    np.testing.assert_allclose(np.column_stack([vox.xy, vox.z]), centroids, rtol=0, atol=2e-6)
    again = reduce.voxelise(xyz, t, scale, BOX)  # deterministic, z only on request
    assert again.z is None and again.xy.tobytes() == vox.xy.tobytes()


def test_voxelise_empty_and_all_invalid_clouds():
    for pts in (np.zeros((0, 3), np.float32), np.full((5, 3), np.nan, np.float32)):
        vox = reduce.voxelise(pts, np.eye(4), 1.0, BOX, with_z=True)
        assert vox.index.size == 0 and vox.xy.shape == (0, 2) and vox.z.shape == (0,) and vox.n_reference == 0


def test_box_larger_than_the_packed_block_is_refused():
    with pytest.raises(ValueError, match="at most 1024 x 1024 x 256"):
        reduce.VoxelBox.from_config(RowsConfig(voxel_size=0.005))


@pytest.mark.parametrize("seed", range(3))
def test_lattice_statistic_is_the_26_neighbour_count(seed):
    rng = np.random.default_rng(seed)
    nx, ny, nz = BOX.shape
    dense = rng.integers([0, 0, 0], [20, 30, 12], (2500, 3))  # a half-filled block at the corner
    dense = np.ravel_multi_index(dense.T, BOX.shape)
    lone = rng.integers(0, nx * ny * nz, 200)
    index = np.unique(np.r_[dense, lone, nx * ny * nz - 1, nz - 1])  # other corners of the box too
    occ = np.zeros((nx + 2, ny + 2, nz + 2), int)
    cells = np.column_stack(np.unravel_index(index, BOX.shape)) + 1
    occ[tuple(cells.T)] = 1
    offsets = np.array(list(np.ndindex(3, 3, 3))) - 1
    count = sum(occ[tuple((cells + d).T)] for d in offsets)  # the voxel itself and its 26 neighbours
    spacing = 1.0 / np.sqrt(count.astype(np.float32))
    want = spacing <= spacing.mean() + 1.0 * spacing.std()
    assert 0 < want.sum() < want.size
    np.testing.assert_array_equal(reduce.lattice_inliers(index, BOX, 1.0), want)


def test_footprint_reference_counts_only_the_box_columns():
    inside = np.array([[1.0, 0.0, 1.0], [2.0, 1.0, 1.0]], np.float32)
    below = np.array([[1.0, 0.0, 0.05], [3.0, -1.0, 0.1]], np.float32)  # ground under the box: counted
    far = np.array([[40.0, 0.0, 0.0], [0.0, 30.0, 0.0], [60.0, 5.0, 0.0]], np.float32)  # beyond its (x, y)
    xyz = np.vstack([inside, below, far])
    cloud = reduce.voxelise(xyz, np.eye(4), 1.0, BOX)
    footprint = reduce.voxelise(xyz, np.eye(4), 1.0, BOX, footprint=True)
    assert cloud.index.size == footprint.index.size == 2
    assert cloud.n_reference == 7 and footprint.n_reference == 4


def _reference_footprint_count(xyz: np.ndarray, t: np.ndarray, scale: float, box: reduce.VoxelBox) -> int:
    """Reference count with ``footprint``: distinct voxels of the finite points over the box's
    (x, y) extent, at the heights of the packed near block (+-256 voxels about the box's floor)."""
    q = reduce.voxel_units(xyz, t, scale, box).reshape(-1, 3).astype(np.float64)
    rel = np.floor(q[np.isfinite(q).all(axis=1)]) - reduce._OFFSET
    keep = ((rel[:, :2] >= 0) & (rel[:, :2] < np.array(box.shape[:2]))).all(axis=1)
    keep &= (rel[:, 2] >= -256) & (rel[:, 2] < 256)
    return int(np.unique(rel[keep], axis=0).shape[0])


@pytest.mark.parametrize("seed", range(12))
def test_footprint_voxelise_equals_the_cloud_one_and_a_reference_count(seed, monkeypatch):
    """``footprint`` takes its own per-point path (z-major keys): the same voxels and centroids bit
    for bit as the whole-cloud path, and the reference count of the box's columns."""
    if seed % 4 == 3:
        monkeypatch.setattr(reduce, "_CHUNK", 64)
    xyz, t, scale = _random_cloud(seed)
    if seed % 3 == 0:  # dense ground under the box: the bitmap count of the outside voxels
        rng = np.random.default_rng(seed)
        ground = rng.uniform([0.0, -3.0, -0.6], [5.0, 3.0, 0.15], (20000, 3)).astype(np.float32)
        xyz = np.vstack([xyz, ground / np.float32(scale)])
        xyz = xyz[rng.permutation(len(xyz))]
    cloud = reduce.voxelise(xyz, t, scale, BOX, with_z=True)
    foot = reduce.voxelise(xyz, t, scale, BOX, with_z=True, footprint=True)
    assert foot.index.tobytes() == cloud.index.tobytes() and foot.index.dtype == np.int64
    assert foot.xy.tobytes() == cloud.xy.tobytes() and foot.z.tobytes() == cloud.z.tobytes()
    assert foot.n_reference == _reference_footprint_count(xyz, t, scale, BOX)


@pytest.mark.parametrize("seed", range(6))
def test_distinct_count_bitmap_and_sort_agree(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4096, 40000))
    spread = [100, n, 4 * n, 9 * n, 2**30][seed % 5]  # dense (bitmap) and sparse (sort) key ranges
    keys = (rng.integers(0, spread, n) + int(rng.integers(-(2**30), 2**30 - spread))).astype(np.int32)
    assert reduce._distinct(keys.copy()) == np.unique(keys).size


@pytest.mark.parametrize("n", [1, 50, 3000, 40000])
def test_compact_sort_and_bitmap_paths_agree(n):
    rng = np.random.default_rng(n)
    cells = BOX.cells
    lin = rng.integers(0, cells if n < 40000 else 5000, n).astype(np.int32)  # sparse: sort; dense: bitmap
    occupied, rank = reduce._compact(lin, cells)
    want, inverse = np.unique(lin, return_inverse=True)
    np.testing.assert_array_equal(occupied, want)
    np.testing.assert_array_equal(rank, inverse.ravel())
    assert rank.dtype == np.intp
