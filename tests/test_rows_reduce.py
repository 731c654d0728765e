"""Reduction (thesis 5.2.1 steps 1-7): voxel hash equals open3d, reference count, outliers."""

from __future__ import annotations

import numpy as np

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
    assert BOX.shape == (100, 160, 32) and BOX.origin == (0.0, -4.0, 0.2)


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
