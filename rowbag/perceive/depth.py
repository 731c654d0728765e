"""Depth image → point cloud in the camera optical frame (thesis 3.4, pinhole back-projection).

The per-pixel rays ``((u - cx) / fx, (v - cy) / fy)`` depend only on the intrinsics and the
stride, so they are computed once and cached; a frame then costs one multiply per coordinate.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from rowbag.types import CameraIntrinsics, DepthImage


@lru_cache(maxsize=16)
def _ray_grid(
    width: int, height: int, fx: float, fy: float, cx: float, cy: float, stride: int
) -> tuple[np.ndarray, np.ndarray]:
    """Normalised image-plane coordinates (x/z, y/z) of the sampled pixels, float32, read-only."""
    u = (np.arange(0, width, stride, dtype=np.float64) - cx) / fx
    v = (np.arange(0, height, stride, dtype=np.float64) - cy) / fy
    rx = np.broadcast_to(u.astype(np.float32)[None, :], (v.size, u.size))
    ry = np.broadcast_to(v.astype(np.float32)[:, None], (v.size, u.size))
    return rx, ry


def depth_to_points(
    depth: DepthImage,
    intr: CameraIntrinsics,
    stride: int = 1,
    mask: np.ndarray | None = None,
    max_depth: float = float("inf"),
) -> np.ndarray:
    """Back-project a depth image to (N, 3) float32 points, optical frame (x right, y down, z fwd).

    ``stride`` samples every n-th row and column; ``mask`` (H, W) bool keeps only its True pixels;
    pixels with NaN, infinite, non-positive or beyond-``max_depth`` depth are dropped. Row-major pixel order.
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    z_full = np.asarray(depth.depth_m)
    if z_full.ndim != 2:
        raise ValueError(f"depth image must be 2-D, got shape {z_full.shape}")
    h, w = z_full.shape
    if (w, h) != (intr.width, intr.height):
        raise ValueError(
            f"depth image is {w}x{h} but the camera info says {intr.width}x{intr.height}"
        )
    z = z_full[::stride, ::stride].astype(np.float32, copy=False)
    with np.errstate(invalid="ignore"):
        # NaN compares False; +inf (no return on some drivers) is dropped even with max_depth=inf
        valid = (z > 0) & ((z <= max_depth) if np.isfinite(max_depth) else (z < np.inf))
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != z_full.shape:
            raise ValueError(f"mask shape {m.shape} differs from the depth image {z_full.shape}")
        valid &= m[::stride, ::stride]
    rx, ry = _ray_grid(w, h, float(intr.fx), float(intr.fy), float(intr.cx), float(intr.cy), stride)
    zv = z[valid]
    out = np.empty((zv.size, 3), np.float32)
    out[:, 0] = rx[valid] * zv
    out[:, 1] = ry[valid] * zv
    out[:, 2] = zv
    return out
