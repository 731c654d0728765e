"""Obstacle points: occupied points of solid bodies inside the lane, for the NMPC's avoidance
constraints.

Solidity (issue 8): tall grass reaches above ``rows.min_height`` as scattered blade tips, one or
two voxels each, which the NMPC would swerve or stop for. A body is a connected zone of the
occupancy grid (8-connected columns of the voxel lattice); it is an obstacle when it is wide
(the larger side of its bounding box) or tall (the vertical extent of its voxels), else it is
taken for vegetation. A box or a person is wide, a post or a trunk seen edge-on is tall; a blade
tip is neither. Unlike an opening, this keeps every voxel of a kept body, thin edges included.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from rowbag.perceive.grid import morphology, occupancy_grid
from rowbag.types import Line


def cells_for(length: float, resolution: float) -> int:
    """Whole lattice steps needed to span ``length`` metres (0 for ``length`` <= 0)."""
    return max(0, math.ceil(length / resolution - 1e-6))


def solid_bodies(index: np.ndarray, shape: tuple[int, int, int], min_extent: int, min_rise: int) -> np.ndarray:
    """Mask of the voxels (linear ``index`` in a box of ``shape``) that belong to a solid body.

    Bodies are the 8-connected zones of the occupancy grid. A body is solid when its bounding
    box spans at least ``min_extent`` cells along x or y, or its voxels span at least
    ``min_rise`` layers in z (top minus bottom layer plus one). Either <= 1 keeps every voxel
    (every body spans at least one cell and one layer).
    """
    if index.size == 0 or min_extent <= 1 or min_rise <= 1:
        return np.ones(index.shape, bool)
    # labels only: connectedComponentsWithStats costs 10x as much on a 120 x 160 grid (0.13 vs
    # 0.012 ms), and the bodies' bounding boxes come from the voxels' own segment reductions
    # (benchmarks/rows.py, library_vs_ours_ms)
    n, labels = cv2.connectedComponents(occupancy_grid(index, shape), connectivity=8, ltype=cv2.CV_32S)
    labels = labels.ravel()
    extent, bottom, top = _body_extents(index, shape, labels, n)
    solid = (extent >= min_extent) | (top - bottom + 1 >= min_rise)
    return solid[labels[index // shape[2]]]


def body_layers(index: np.ndarray, nz: int, cell_label: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest z layer of the voxels (linear ``index``, ``nz`` layers per cell) of each
    of the ``n`` bodies (``cell_label``: body of each grid cell); (nz, -1) for a body without voxels.

    Sorted voxel indices list each cell's layers in ascending order, so a cell's first and last
    voxel are its bottom and top; the bodies' extremes are then segment reductions over the cells
    grouped by body (no scatter ``ufunc.at``: 4x faster on a D435 frame).
    """
    _, bottom, top = _body_extents(index, (0, 0, nz), cell_label, n)
    return bottom, top


def _body_extents(index: np.ndarray, shape: tuple[int, int, int], cell_label: np.ndarray,
                  n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per body: the larger side (cells) of its bounding box on the (nx, ny) grid (what
    ``connectedComponentsWithStats`` gives as max(width, height); 0 without voxels), and
    ``body_layers``' bottom and top layers."""
    _, ny, nz = shape
    s = index if index.size < 2 or bool((index[1:] > index[:-1]).all()) else np.sort(index)  # Voxels come sorted
    cell = s // nz
    brk = np.flatnonzero(cell[1:] != cell[:-1])
    first, last = np.concatenate(([0], brk + 1)), np.append(brk, s.size - 1)  # np.r_: ~10 us a call
    cells = cell[first]
    body = cell_label[cells]
    order = np.argsort(body, kind="stable")
    body = body[order]
    starts = np.flatnonzero(np.concatenate(([True], body[1:] != body[:-1])))
    ids = body[starts]
    bottom = np.full(n, nz, np.int64)
    top = np.full(n, -1, np.int64)
    bottom[ids] = np.minimum.reduceat((s[first] % nz)[order], starts)
    top[ids] = np.maximum.reduceat((s[last] % nz)[order], starts)
    extent = np.zeros(n, np.int64)
    if ny > 0:
        i, j = np.divmod(cells[order], ny)
        extent[ids] = np.maximum(np.maximum.reduceat(i, starts) - np.minimum.reduceat(i, starts),
                                 np.maximum.reduceat(j, starts) - np.minimum.reduceat(j, starts)) + 1
    return extent, bottom, top


def solid_cells(index: np.ndarray, shape: tuple[int, int, int], size: int) -> np.ndarray:
    """Mask of the voxels (linear ``index`` in a box of ``shape``) whose grid cell survives a
    morphological opening with a ``size`` x ``size`` square: parts of bodies at least that wide,
    not scattered blades or single noisy voxels. ``size`` <= 1 keeps every voxel."""
    if size <= 1 or index.size == 0:
        return np.ones(index.shape, bool)
    opened = morphology(occupancy_grid(index, shape), close=1, open_=size)  # opening only
    return opened.ravel()[index // shape[2]].astype(bool)


def obstacle_voxels(
    index: np.ndarray, shape: tuple[int, int, int], resolution: float,
    min_extent: float, min_rise: float, open_size: int,
) -> np.ndarray:
    """Mask of the voxels that may be obstacles: in a solid body (``min_extent``, ``min_rise``
    in metres, see ``solid_bodies``) and, if ``open_size`` > 1, surviving ``solid_cells``."""
    keep = solid_bodies(index, shape, cells_for(min_extent, resolution), cells_for(min_rise, resolution))
    if open_size > 1:
        keep &= solid_cells(index, shape, open_size)
    return keep


def inside_lane_mask(xy: np.ndarray, left: Line, right: Line, margin: float, kappa: float = 0.0,
                     chord: float = 0.0) -> np.ndarray:
    """Mask of the points at least ``margin`` metres inside both border lines (perpendicular
    distance). ``kappa``: the borders are a row curving by that much, the lines their chords over
    x in [0, ``chord``]; each point is first moved by how far the curved border lies off its chord
    at the point's x, so that a curve's inner wall far ahead is not "in the lane"."""
    x, y = xy[:, 0].astype(np.float64), xy[:, 1].astype(np.float64)
    if kappa != 0.0:
        y = y - kappa * (0.5 * x * x - 0.5 * chord * x + chord * chord / 12.0)
    nl = np.sqrt(1.0 + left.a * left.a)
    nr = np.sqrt(1.0 + right.a * right.a)
    below_left = (left.a * x + left.b - y) / nl >= margin
    above_right = (y - right.a * x - right.b) / nr >= margin
    return below_left & above_right


def in_path_mask(xy: np.ndarray, reach: float, half_width: float) -> np.ndarray:
    """Mask of the points on the rover's straight path: 0 <= x <= ``reach``, |y| <= ``half_width``
    (base_link): the path guard's region, which needs no lane lines."""
    return (xy[:, 0] >= 0.0) & (xy[:, 0] <= reach) & (np.abs(xy[:, 1]) <= half_width)


def inside_lane(xy: np.ndarray, left: Line, right: Line, margin: float, kappa: float = 0.0,
                chord: float = 0.0) -> np.ndarray:
    """Points at least ``margin`` metres inside both border lines (see ``inside_lane_mask``)."""
    return np.compress(inside_lane_mask(xy, left, right, margin, kappa, chord), xy, axis=0)  # ~10x xy[mask]


def thin_nearest(points: np.ndarray, max_count: int) -> np.ndarray:
    """At most ``max_count`` points: the nearest half exactly, the rest evenly by distance rank.

    Deterministic; the output is sorted by distance from the rover origin.
    """
    order = np.argsort(np.hypot(points[:, 0], points[:, 1]), kind="stable")
    if points.shape[0] <= max_count:
        return np.take(points, order, axis=0)  # ~10x points[order]
    if max_count <= 0:
        return points[:0]
    near = (max_count + 1) // 2
    rest = order[near:]
    picks = rest[np.linspace(0, rest.size - 1, max_count - near).round().astype(np.int64)]
    return np.take(points, np.concatenate([order[:near], picks]), axis=0)


def lane_obstacles(xy: np.ndarray, left: Line, right: Line, margin: float, max_count: int, kappa: float = 0.0,
                   chord: float = 0.0) -> np.ndarray:
    """(M, 2) float32 obstacle points inside the lane (``inside_lane_mask``), M <= max_count, nearest first."""
    return thin_nearest(inside_lane(xy, left, right, margin, kappa, chord), max_count).astype(np.float32)
