"""Point-cloud reduction (thesis 5.2.1, first list): metres, rover frame, voxels, crop, outliers.

The crop box is voxel-aligned, so "voxelise, then crop" equals "crop the points, voxelise the
inside" (a voxel is either wholly inside or wholly outside the box); we crop first and voxelise
only the inside with a sort-based voxel hash, which is much faster than open3d's hash map on
300k points. The reference count of step 4 (all voxels of the full cloud) is the inside voxels
plus the distinct voxels of the outside points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from rowbag.config import RowsConfig

_INDEX_BITS = 24  # point index packed under the voxel key while sorting: clouds up to 16.7M points


@dataclass(frozen=True)
class VoxelBox:
    """The voxel-aligned crop box in the rover frame; its (x, y) lattice is the 2-D grid.

    The lattice is anchored at the box corner (open3d anchors at the cloud's minimum), and the far
    faces are rounded up to whole voxels."""

    origin: tuple[float, float, float]  # rover-frame corner (x_min, y_min, z_min)
    shape: tuple[int, int, int]  # voxels along x, y, z
    resolution: float

    @classmethod
    def from_config(cls, cfg: RowsConfig) -> VoxelBox:
        r = cfg.voxel_size
        lo = (cfg.min_x, -cfg.max_lateral, cfg.min_height)
        hi = (cfg.max_range, cfg.max_lateral, cfg.max_height)
        if r <= 0 or any(h <= l for l, h in zip(lo, hi)):
            raise ValueError("rows: need voxel_size > 0, max_range > min_x, max_lateral > 0, max_height > min_height")
        shape = tuple(max(1, math.ceil((h - l) / r - 1e-9)) for l, h in zip(lo, hi))
        return cls(origin=lo, shape=shape, resolution=r)  # type: ignore[arg-type]


@dataclass
class Voxels:
    """Occupied voxels inside the box, one centroid each, sorted by linear index (x, y, z)."""

    index: np.ndarray  # (M,) int64 linear index ((ix * ny) + iy) * nz + iz
    xy: np.ndarray  # (M, 2) float32 centroid x, y
    z: np.ndarray | None  # (M,) float32 centroid z, only when asked for
    n_reference: int  # thesis step 4: voxels of the whole cloud (inside + outside the box)


def voxelise(
    xyz_sensor: np.ndarray, sensor_to_base: np.ndarray, scale: float, box: VoxelBox, with_z: bool = False
) -> Voxels:
    """Steps 1-5: scale to metres, map into the rover frame, voxel-down-sample, crop to ``box``.

    Centroids are the mean of the points in each voxel, as open3d's ``voxel_down_sample``.
    Non-finite points are ignored. One affine pass (OpenCV) maps points straight into voxel
    units, offset so that truncation is floor for everything within ±51 m of the box.
    """
    p = np.ascontiguousarray(xyz_sensor, dtype=np.float32).reshape(-1, 1, 3)
    res = box.resolution
    t = np.asarray(sensor_to_base, dtype=np.float64)
    affine = np.empty((3, 4))
    affine[:, :3] = t[:3, :3] * (scale / res)
    affine[:, 3] = (t[:3, 3] - np.asarray(box.origin)) / res + _KEY_OFFSET
    q = cv2.transform(p, affine.astype(np.float32)).reshape(-1, 3)  # voxel units + offset
    with np.errstate(invalid="ignore"):  # NaN/inf -> INT_MIN: fails every range test below
        qi = q.astype(np.int32).view(np.uint32)
    ux, uy, uz = qi[:, 0], qi[:, 1], qi[:, 2]
    nx, ny, nz = box.shape
    off = np.uint32(_KEY_OFFSET)
    ix, iy, iz = ux - off, uy - off, uz - off  # uint32 wrap: negatives become huge
    inside = (ix < nx) & (iy < ny) & (iz < nz)
    n_outside = _distinct_outside(q, ux, uy, uz, inside)
    idx_in = np.flatnonzero(inside)
    if idx_in.size == 0:
        z0 = np.zeros(0, np.float32) if with_z else None
        return Voxels(np.zeros(0, np.int64), np.zeros((0, 2), np.float32), z0, n_outside)
    if idx_in.size >= 1 << _INDEX_BITS:
        raise ValueError(f"cloud too large to voxelise ({idx_in.size} points)")
    lin = (ix[idx_in].astype(np.int64) * ny + iy[idx_in]) * nz + iz[idx_in]
    packed = np.sort((lin << _INDEX_BITS) | np.arange(idx_in.size, dtype=np.int64))
    lin_sorted = packed >> _INDEX_BITS
    order = idx_in[packed & ((1 << _INDEX_BITS) - 1)]
    starts = np.flatnonzero(np.diff(lin_sorted)) + 1
    starts = np.concatenate([np.zeros(1, np.int64), starts])
    counts = np.diff(starts, append=lin_sorted.size).astype(np.float32)
    r32 = np.float32(res)

    def centroid(axis: int) -> np.ndarray:
        mean = np.add.reduceat(q[order, axis], starts) / counts
        return mean * r32 + np.float32(box.origin[axis] - _KEY_OFFSET * res)

    xy = np.column_stack([centroid(0), centroid(1)])
    z = centroid(2) if with_z else None
    return Voxels(lin_sorted[starts], xy, z, n_outside + starts.size)


_KEY_OFFSET = 1024  # voxels; packed keys: 11 bits x, y (±51 m at 5 cm), 10 bits z (±25 m)


def _distinct_outside(q: np.ndarray, ux: np.ndarray, uy: np.ndarray, uz: np.ndarray, inside: np.ndarray) -> int:
    """Distinct voxels of the finite points outside the box (for the step-4 reference count)."""
    half = np.uint32(_KEY_OFFSET // 2)
    uzz = uz - half
    near = (ux < 2 * _KEY_OFFSET) & (uy < 2 * _KEY_OFFSET) & (uzz < _KEY_OFFSET)
    keys = np.sort(((ux << 21) | (uy << 10) | uzz)[near & ~inside])
    n = int(keys.size and 1 + np.count_nonzero(keys[1:] != keys[:-1]))
    far = np.flatnonzero(~near)
    if far.size:  # beyond the packed range (or non-finite): exact floor and 64-bit keys
        f = np.take(q, far, axis=0)
        f = f[np.isfinite(f).all(axis=1)]  # NaN rows of organized clouds end here
        if f.shape[0]:
            fk = np.floor(f).astype(np.int64) & 0x1FFFFF  # float32 floor is exact
            k64 = np.sort((fk[:, 0] << 42) | (fk[:, 1] << 21) | fk[:, 2])
            n += int(1 + np.count_nonzero(k64[1:] != k64[:-1]))
    return n


def lattice_inliers(index: np.ndarray, box: VoxelBox, std_ratio: float) -> np.ndarray:
    """Statistical outlier removal on the voxel lattice (step 6), as a bool keep-mask.

    open3d's rule (drop points whose mean k-NN distance exceeds mean + std_ratio * std over the
    cloud) with the k-NN distance replaced by its lattice estimate: on a foliage surface the
    neighbour spacing scales as density^-1/2, so each voxel's statistic is
    1 / sqrt(1 + occupied voxels among its 26 neighbours). O(box) numpy work, no k-d tree.
    """
    if index.size == 0:
        return np.zeros(0, bool)
    nx, ny, nz = box.shape
    occ = np.zeros((nx + 2, ny + 2, nz + 2), np.uint8)
    ix, rem = np.divmod(index, ny * nz)
    iy, iz = np.divmod(rem, nz)
    occ[ix + 1, iy + 1, iz + 1] = 1
    s = occ[:-2] + occ[1:-1] + occ[2:]
    s = s[:, :-2] + s[:, 1:-1] + s[:, 2:]
    s = s[:, :, :-2] + s[:, :, 1:-1] + s[:, :, 2:]
    spacing = 1.0 / np.sqrt(s[ix, iy, iz].astype(np.float32))  # the sum includes the voxel itself
    return spacing <= spacing.mean() + std_ratio * spacing.std()


def open3d_inliers(xyz: np.ndarray, neighbours: int, std_ratio: float) -> np.ndarray:
    """open3d's ``remove_statistical_outlier`` (mean k-NN distance) as a bool keep-mask."""
    from rowbag.o3d import o3d

    keep = np.zeros(xyz.shape[0], bool)
    if xyz.shape[0] <= neighbours:
        keep[:] = True
        return keep
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz.astype(np.float64)))
    _, idx = pc.remove_statistical_outlier(nb_neighbors=neighbours, std_ratio=std_ratio)
    keep[np.asarray(idx, dtype=np.int64)] = True
    return keep


def is_empty(n_kept: int, n_reference: int, cfg: RowsConfig) -> bool:
    """Thesis step 7: too few points left compared with the voxelised cloud."""
    return n_kept < cfg.min_points or n_kept < cfg.empty_fraction * n_reference
