"""2-D occupancy grid of the row (thesis 5.2.1, second list): shadowing, morphology, contours.

Grid layout: ``grid[i, j]`` is the cell with rover-frame x in ``[x0 + i r, x0 + (i + 1) r)`` and
y in ``[y0 + j r, y0 + (j + 1) r)`` (rows along x, columns along y), the (x, y) lattice of the
voxel box, so a voxel's cell is ``index // nz``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np


def occupancy_grid(index: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """(nx, ny) uint8 grid, 1 where any kept voxel of the column is (step 1)."""
    nx, ny, nz = shape
    grid = np.zeros(nx * ny, np.uint8)
    grid[index // nz] = 1
    return grid.reshape(nx, ny)


@dataclass(frozen=True)
class _Rays:
    """Per-cell polar geometry seen from the sensor, for one grid geometry."""

    n_bins: int
    bin_width: float
    centre_bin: np.ndarray  # (nx*ny,) int64 angular bin of each cell centre
    centre_range: np.ndarray  # (nx*ny,) float32 range of each cell centre
    span_lo: np.ndarray  # (nx*ny,) int64 first angular bin the cell covers (may be < 0)
    span_n: np.ndarray  # (nx*ny,) int64 number of bins the cell covers


@lru_cache(maxsize=8)
def _rays(nx: int, ny: int, res: float, x0: float, y0: float, sx: float, sy: float) -> _Rays:
    far = math.hypot(max(abs(x0 - sx), abs(x0 + nx * res - sx)), max(abs(y0 - sy), abs(y0 + ny * res - sy)))
    n_bins = max(64, int(math.ceil(2 * math.pi * far / (0.5 * res))))  # half a cell of arc at the far corner
    width = 2 * math.pi / n_bins
    cx = x0 + (np.arange(nx) + 0.5) * res - sx
    cy = y0 + (np.arange(ny) + 0.5) * res - sy
    dx, dy = np.meshgrid(cx, cy, indexing="ij")
    rng = np.hypot(dx, dy).ravel()
    ang = np.arctan2(dy, dx).ravel() + math.pi  # [0, 2 pi]
    half = np.arcsin(np.minimum(1.0, (res / math.sqrt(2.0)) / np.maximum(rng, 1e-6)))  # cell's half-span
    lo = np.floor((ang - half) / width).astype(np.int64)
    hi = np.floor((ang + half) / width).astype(np.int64)
    return _Rays(
        n_bins=n_bins,
        bin_width=width,
        centre_bin=np.minimum(np.floor(ang / width).astype(np.int64), n_bins - 1),
        centre_range=rng.astype(np.float32),
        span_lo=lo,
        span_n=np.minimum(hi - lo + 1, n_bins),
    )


@dataclass
class Shadow:
    grid: np.ndarray  # (nx, ny) uint8: occupied or behind an occupied cell
    free_range: np.ndarray  # (n_bins,) float32 range to the first occupied cell per bin (inf: none)
    bin_width: float  # rad; bin b covers angles [b w - pi, (b + 1) w - pi) from the sensor


def shadow(grid: np.ndarray, origin: tuple[float, float], res: float, sensor_xy: tuple[float, float]) -> Shadow:
    """Light the grid from the sensor (step 2): every cell behind an occupied cell is occupied.

    Polar re-binning: each occupied cell marks the angular bins its square covers with its range;
    a cell is shadowed when its centre is farther than the nearest occupied cell in its bin.
    """
    nx, ny = grid.shape
    # sensor position rounded to 1 mm so that a jittering extrinsic still hits the cache
    sx, sy = round(float(sensor_xy[0]), 3), round(float(sensor_xy[1]), 3)
    rays = _rays(nx, ny, float(res), float(origin[0]), float(origin[1]), sx, sy)
    occ = np.flatnonzero(grid.ravel() != 0)  # nonzero on a bool array: ~6x faster than on uint8
    free = np.full(rays.n_bins, np.inf, np.float32)
    if occ.size:
        n = rays.span_n[occ]
        first = np.repeat(rays.span_lo[occ] - np.cumsum(n) + n, n)
        bins = (first + np.arange(first.size)) % rays.n_bins
        np.minimum.at(free, bins, np.repeat(rays.centre_range[occ], n))
    behind = rays.centre_range >= free[rays.centre_bin]
    out = (behind.reshape(nx, ny) | (grid > 0)).astype(np.uint8)
    return Shadow(out, free, rays.bin_width)


def morphology(grid: np.ndarray, close: int, open_: int) -> np.ndarray:
    """Close gaps between foliage, then open away isolated noise (step 3); kernel sizes in cells."""
    out = grid
    if close > 1:
        out = cv2.morphologyEx(out, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_RECT, (close, close)))
    if open_ > 1:
        out = cv2.morphologyEx(out, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_RECT, (open_, open_)))
    return out


def contours(grid: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Outer contours of the occupied zones (step 4) and a label image (0 free, k = contour k-1).

    Contours are (K, 2) int arrays of (i, j) = (x index, y index) cells.
    """
    found, _ = cv2.findContours(grid, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    labels = np.zeros(grid.shape, np.int32)
    out = []
    for k, c in enumerate(found):
        cv2.drawContours(labels, [c], -1, k + 1, thickness=cv2.FILLED)
        out.append(c.reshape(-1, 2)[:, ::-1].astype(np.int64))  # OpenCV (col, row) -> (i, j)
    return out, labels
