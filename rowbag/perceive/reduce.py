"""Point-cloud reduction (thesis 5.2.1, first list): metres, rover frame, voxels, crop, outliers.

The crop box is voxel-aligned, so "voxelise, then crop" equals "crop the points, voxelise the
inside" (a voxel is either wholly inside or wholly outside the box); we crop first and voxelise
only the inside: a bitmap over the box's lattice finds the occupied voxels and ``np.bincount``
sums their points, no sort and no hash map (open3d's ``voxel_down_sample`` takes ~3x as long
on 300k points). The reference count of step 4 (all voxels of the full cloud) is the inside
voxels plus the distinct voxels of the outside points (a sort of packed 31-bit keys; with
``empty_reference: footprint``, z-major keys over the box's columns, counted on a bitmap of their
range where they are dense).

Per point there are only OpenCV calls (affine map, range masks, key packing) and cheap numpy
ones, run over cache-sized chunks of the cloud; boolean masks are applied to 1-D arrays only
(row-indexing an (N, 3) array by a mask is several times slower).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from rowbag.config import RowsConfig

# Points are mapped to voxel units plus this offset, so that truncation to int32 is floor for
# everything in front of the box's corner down to -_OFFSET voxels (-51 m at 5 cm).
_OFFSET = 1024
VOXEL_OFFSET = _OFFSET  # the offset of ``voxel_units`` (for stages reading the units)
# Points in the "near" block (x, y in [1, 2^11), z in [_OFFSET - 256, _OFFSET + 256) voxels:
# ±51 m, ±12.8 m at 5 cm) get one packed 31-bit key (11 | 11 | 9 bits); the box lies inside it
# (``_MAX_BOX``), so the key also gives the box index. The rest is counted exactly but slowly.
_NEAR_LO = (1, 1, _OFFSET - 256)
_NEAR_HI = (2**11 - 1, 2**11 - 1, _OFFSET + 255)
_KEY_SHIFT = (20, 9)
_NEAR_KEY = np.array([[2.0**20, 2.0**9, 1.0, -(2.0**20 * _NEAR_LO[0] + 2.0**9 * _NEAR_LO[1] + _NEAR_LO[2])]])
_MAX_BOX = tuple(h + 1 - _OFFSET for h in _NEAR_HI)  # voxels per axis: 1024, 1024, 256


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
        if any(n > m for n, m in zip(shape, _MAX_BOX)):
            raise ValueError(
                f"rows: the crop box is {' x '.join(map(str, shape))} voxels, at most "
                f"{' x '.join(map(str, _MAX_BOX))} (x, y, z): use a larger voxel_size or a smaller box"
            )
        return cls(origin=lo, shape=shape, resolution=r)  # type: ignore[arg-type]

    @property
    def cells(self) -> int:
        return math.prod(self.shape)


@dataclass
class Voxels:
    """Occupied voxels inside the box, one centroid each, sorted by linear index (x, y, z)."""

    index: np.ndarray  # (M,) int64 linear index ((ix * ny) + iy) * nz + iz
    xy: np.ndarray  # (M, 2) float32 centroid x, y
    z: np.ndarray | None  # (M,) float32 centroid z, only when asked for
    n_reference: int  # thesis step 4: voxels of the whole cloud (inside + outside the box)


def voxel_units(xyz_sensor: np.ndarray, sensor_to_base: np.ndarray, scale: float, box: VoxelBox) -> np.ndarray:
    """(N, 1, 3) float32 rover-frame coordinates in voxels from the box corner, plus ``_OFFSET``:
    one affine pass (OpenCV) for metres, rover frame and lattice. ``floor`` of it is the voxel."""
    p = np.ascontiguousarray(xyz_sensor, dtype=np.float32).reshape(-1, 1, 3)  # a view for float32 input
    t = np.asarray(sensor_to_base, dtype=np.float64)
    affine = np.empty((3, 4))
    affine[:, :3] = t[:3, :3] * (scale / box.resolution)
    affine[:, 3] = (t[:3, 3] - np.asarray(box.origin)) / box.resolution + _OFFSET
    return cv2.transform(p, affine.astype(np.float32))


# Points per pass of the per-point steps after the affine map: a chunk's arrays (~1 MB) stay in
# the L2 cache, ~15 % faster than whole-cloud passes. (The map itself is one whole-cloud call:
# OpenCV rounds the last few points of a call differently, so chunking it would move voxels.)
_CHUNK = 32768


@dataclass
class _Split:
    """One chunk's points sorted into the box, the rest of the near block, and beyond it."""

    inside_key: np.ndarray  # (I,) int32 near keys of the points inside the box (footprint: z-major box index)
    inside_q: np.ndarray  # (I, 3) float32 voxel units of those points
    outside_key: np.ndarray  # (O,) int32 near keys of the other near points (footprint: footprint keys)
    far_q: np.ndarray  # (F, 3) float32 voxel units of the other points (non-finite ones included)


_INT_MIN, _INT_MAX = -(2**31) + 1, 2**31 - 1


def _split(q: np.ndarray, box: VoxelBox) -> _Split:
    """``q``: (n, 1, 3) voxel units (``voxel_units``); the other points: the whole cloud's
    (``_split_footprint``: only those above or below the box)."""
    with np.errstate(invalid="ignore"):  # NaN/inf -> INT_MIN: outside every range below
        qi = q.astype(np.int32)  # truncation == floor: q >= 1 wherever it is used
    nx, ny, nz = box.shape
    inside = cv2.inRange(qi, (_OFFSET,) * 3, (_OFFSET + nx - 1, _OFFSET + ny - 1, _OFFSET + nz - 1)).ravel() != 0
    key = cv2.transform(qi, _NEAR_KEY).ravel()  # exact: OpenCV computes integer transforms in double
    q = q.reshape(-1, 3)
    inside_q = _points(q, inside)
    near = _near(qi)
    if near is None:  # every point is finite and near
        return _Split(key[inside], inside_q, key[~inside], q[:0])
    return _Split(key[inside], inside_q, key[near & ~inside], np.compress(~near, q, axis=0))


def _footprint_key(box: VoxelBox) -> np.ndarray:
    """Affine map of integer voxel units to the footprint key (iz - z0) * cells + (ix, iy)'s cell,
    z0 the near block's floor: z-major, so that the box is one key range, and unique over the
    near block's heights above the box's (x, y) extent."""
    nx, ny, _ = box.shape
    cells = nx * ny
    return np.array([[ny, 1.0, cells, -(_OFFSET * ny + _OFFSET + _NEAR_LO[2] * cells)]])


def _split_footprint(q: np.ndarray, box: VoxelBox, key_map: np.ndarray) -> _Split:
    """``_split`` for ``footprint``: one (x, y) range test and two on the footprint key (the box,
    and the near block's heights), instead of two 3-channel ones and the near test. The inside
    keys are z-major box indices (``_z_major``), the outside ones footprint keys."""
    with np.errstate(invalid="ignore"):  # NaN/inf -> INT_MIN: outside every range below
        qi = q.astype(np.int32)
    nx, ny, nz = box.shape
    cells = nx * ny
    in_xy = cv2.inRange(qi, (_OFFSET, _OFFSET, _INT_MIN), (_OFFSET + nx - 1, _OFFSET + ny - 1, _INT_MAX)).ravel()
    key = cv2.transform(qi, key_map).ravel()  # exact (integer transforms run in double); saturates
    z0 = (_OFFSET - _NEAR_LO[2]) * cells  # the box's bottom layer
    in_z = cv2.inRange(key, z0, z0 + nz * cells - 1).ravel()
    near = cv2.inRange(key, 0, (_NEAR_HI[2] + 1 - _NEAR_LO[2]) * cells - 1).ravel()
    inside = (in_xy & in_z) != 0
    other = (in_xy & near & ~in_z) != 0
    q = q.reshape(-1, 3)
    return _Split(key[inside] - z0, _points(q, inside), key[other], q[:0])


def _points(q: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``q[mask]`` of an (n, 3) float32 array, gathered as 12-byte items: ~2x faster than the
    row index, and than gathering the x and y columns apart (benchmarks/rows.py)."""
    items = np.ascontiguousarray(q).view(np.dtype((np.void, 12))).reshape(-1)
    return items[mask].view(np.float32).reshape(-1, 3)


def _z_major(occupied: np.ndarray, box: VoxelBox) -> np.ndarray:
    """Linear box indices ((ix * ny) + iy) * nz + iz of z-major ones (iz * nx * ny + ix * ny + iy)."""
    nx, ny, nz = box.shape
    iz, cell = np.divmod(occupied, nx * ny)
    return cell * nz + iz


def voxelise(
    xyz_sensor: np.ndarray, sensor_to_base: np.ndarray, scale: float, box: VoxelBox, with_z: bool = False,
    units: np.ndarray | None = None, footprint: bool = False,
) -> Voxels:
    """Steps 1-5: scale to metres, map into the rover frame, voxel-down-sample, crop to ``box``.

    Centroids are the mean of the points in each voxel, as open3d's ``voxel_down_sample``.
    Non-finite points are ignored. ``units``: ``voxel_units`` of the same input, if already computed.
    ``footprint``: the reference count (step 4) takes only voxels above or below the box's (x, y)
    extent besides the box's own, not the whole cloud (a 360-degree LIDAR sees ground to 100 m).
    """
    q = voxel_units(xyz_sensor, sensor_to_base, scale, box) if units is None else units
    if footprint:
        key_map = _footprint_key(box)
        parts = [_split_footprint(q[i : i + _CHUNK], box, key_map) for i in range(0, q.shape[0], _CHUNK)]
    else:
        parts = [_split(q[i : i + _CHUNK], box) for i in range(0, q.shape[0], _CHUNK)]
    if not parts:
        return _no_voxels(0, with_z)
    n_outside = _distinct(np.concatenate([c.outside_key for c in parts]))
    n_outside += _distinct_far(np.concatenate([c.far_q for c in parts]))
    lin = np.concatenate([c.inside_key for c in parts])
    lin = lin if footprint else _box_index(lin, box)
    if lin.size == 0:
        return _no_voxels(n_outside, with_z)
    occupied, voxel = _compact(lin, box.cells)
    order = None
    if footprint:  # z-major voxels: sums per voxel as before (same points, same order), then reordered
        occupied = _z_major(occupied, box)
        order = np.argsort(occupied, kind="stable")  # distinct keys: the same order; ~2x faster on these runs
        occupied = occupied[order]
    counts = np.bincount(voxel, minlength=occupied.size)
    inside_q = np.concatenate([c.inside_q for c in parts])

    def centroid(axis: int) -> np.ndarray:
        units = inside_q[:, axis]
        mean = np.bincount(voxel, units, minlength=occupied.size) / counts  # float64 sums
        mean = mean if order is None else mean[order]
        return ((mean - _OFFSET) * box.resolution + box.origin[axis]).astype(np.float32)

    xy = np.column_stack([centroid(0), centroid(1)])
    z = centroid(2) if with_z else None
    return Voxels(occupied.astype(np.int64, copy=False), xy, z, n_outside + occupied.size)


def _no_voxels(n_reference: int, with_z: bool) -> Voxels:
    z = np.zeros(0, np.float32) if with_z else None
    return Voxels(np.zeros(0, np.int64), np.zeros((0, 2), np.float32), z, n_reference)


def _compact(lin: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Sorted distinct values of ``lin`` (in ``[0, cells)``) and each element's rank among them
    (intp: ``np.bincount`` converts any other index type first, ~2x its own time)."""
    sparse = lin.size * 16 < cells  # few points (a LIDAR's): a sort beats the pass over the box's bitmap
    if sparse:
        s = np.sort(lin)  # before the cast below: int32 sorts ~2x faster than int64
        occupied = s[np.concatenate(([True], s[1:] != s[:-1]))].astype(np.intp)
    lin = lin.astype(np.intp, copy=False)  # an int32 index costs numpy's scatter / take more than the cast
    if not sparse:
        seen = np.zeros(cells, bool)
        seen[lin] = True
        occupied = np.flatnonzero(seen)
    rank = np.empty(cells, np.intp)  # only the occupied entries are written and read
    rank[occupied] = np.arange(occupied.size, dtype=np.intp)
    return occupied, np.take(rank, lin)  # np.take: ~2x faster than rank[lin]


def _box_index(key: np.ndarray, box: VoxelBox) -> np.ndarray:
    """Linear box index ((ix * ny) + iy) * nz + iz of the near keys of points inside the box."""
    sx, sy = _KEY_SHIFT
    ix = (key >> sx) + (_NEAR_LO[0] - _OFFSET)
    iy = ((key >> sy) & (2 ** (sx - sy) - 1)) + (_NEAR_LO[1] - _OFFSET)
    iz = (key & (2**sy - 1)) + (_NEAR_LO[2] - _OFFSET)
    _, ny, nz = box.shape
    return (ix * ny + iy) * nz + iz


def _near(qi: np.ndarray) -> np.ndarray | None:
    """Mask of the points in the near block, or None when all are (one min/max pass decides
    that for clouds within the block's tightest axis range, ±12.8 m at 5 cm: camera clouds)."""
    lo, hi, _, _ = cv2.minMaxLoc(qi.reshape(1, -1))  # NaN/inf points are INT_MIN
    if lo >= max(_NEAR_LO) and hi <= min(_NEAR_HI):
        return None
    return cv2.inRange(qi, _NEAR_LO, _NEAR_HI).ravel() != 0


def _distinct(keys: np.ndarray) -> int:
    """Number of distinct values of int32 ``keys`` (may sort them in place). Many keys over a
    short range (a camera's ground under the box): a bitmap of the range, ~25 % faster than the
    sort (benchmarks/rows.py, library_vs_ours_ms)."""
    if keys.size >= 4096:
        lo, hi, _, _ = cv2.minMaxLoc(keys.reshape(1, -1))
        if hi - lo < 8 * keys.size:
            seen = np.zeros(int(hi - lo) + 1, bool)
            seen[np.subtract(keys, np.intp(lo), dtype=np.intp)] = True  # intp: ~25 % faster scatter
            return int(np.count_nonzero(seen))
    keys.sort()
    return int(keys.size and 1 + np.count_nonzero(keys[1:] != keys[:-1]))


def _distinct_far(q: np.ndarray) -> int:
    """Distinct voxels of the finite points among ``q`` (N, 3): exact floor, distinct rows."""
    f = q[np.isfinite(q).all(axis=1)]  # NaN rows of organized clouds end here
    return int(np.unique(np.floor(f), axis=0).shape[0]) if f.shape[0] else 0


def lattice_inliers(index: np.ndarray, box: VoxelBox, std_ratio: float) -> np.ndarray:
    """Statistical outlier removal on the voxel lattice (step 6), as a bool keep-mask.

    open3d's rule (drop points whose mean k-NN distance exceeds mean + std_ratio * std over the
    cloud) with the k-NN distance replaced by its lattice estimate: on a foliage surface the
    neighbour spacing scales as density^-1/2, so each voxel's statistic is
    1 / sqrt(1 + occupied voxels among its 26 neighbours). O(box) work (an OpenCV box filter),
    no k-d tree.
    """
    if index.size == 0:
        return np.zeros(0, bool)
    nx, ny, nz = box.shape
    occ = np.zeros((nx, ny, nz + 2), np.uint8)  # z padded; x, y padded by the filter's border
    # flat index of each voxel's layer below in the padded array: cell * (nz + 2) + iz
    flat = index + 2 * (index // nz)
    occ.reshape(-1)[flat + 1] = 1
    # 3 x 3 sums over (x, y), one channel per z layer (OpenCV: up to 512 channels), then over z
    s = cv2.boxFilter(occ, -1, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT).reshape(-1)
    n = s[flat] + s[flat + 1] + s[flat + 2]  # <= 27: no uint8 overflow
    spacing = _INV_SQRT[n]  # 1 / sqrt(n) (the sum includes the voxel itself), the same float32 values
    return spacing <= spacing.mean() + std_ratio * spacing.std()


# 1 / sqrt(n) for the 1..27 voxels a 3 x 3 x 3 neighbourhood holds ([0] is never read)
_INV_SQRT = np.concatenate([[np.float32(np.inf)], 1.0 / np.sqrt(np.arange(1, 28, dtype=np.float32))])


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
