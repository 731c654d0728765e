"""SegMin: the peer baseline controller of thesis 2.2.2 (its reference [10]).

This is NOT the thesis' controller (point cloud → row lines → NMPC, rowbag.control). It is the
kind of controller the thesis cites as the state of the art, implemented from that description
so ``rowbag bench`` can run both on the same seeds:

1. a binary mask of near crop pixels in the depth image;
2. the column histogram of the mask (how many crop pixels each image column holds), smoothed;
3. the desired centre column is the *minimum* of the histogram — unlike searching for empty
   columns ([11]), this still works under a pergola where no column is empty;
4. the pixel offset of that column from the image centre, normalised to [-1, 1];
5. v and ω follow a quadratic law of the offset: ω = -k_w·sign(e)·e², v = v_max·(1 - k_v·e²).

[10] segments the crops with a MobileNetV3 CNN. No such weights are available offline, so the
mask here is geometric: valid depth within ``max_depth``, above ``min_height`` over the ground
(needs the camera→base_link transform; the CNN would not label the ground as crop either), and
optionally inside an HSV "greenness" range of the RGB image (``use_color``).

Image convention: camera optical frame, x right, y down, z forward; a positive offset means the
free lane lies right of the image centre, so the rover must turn right (ω < 0, REP 103).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from rowbag.config import BaselineConfig
from rowbag.errors import ConfigError
from rowbag.mission.targets import colour_mask
from rowbag.types import CameraIntrinsics, ColorImage, DepthImage, Twist


@dataclass(frozen=True)
class SegMinResult:
    """One SegMin step: the command and what it was computed from."""

    stamp: float
    v: float
    w: float
    offset: float  # normalised column offset e in [-1, 1]; NaN when no crops were seen
    centre_column: int  # desired column in full-resolution pixels; -1 when no crops were seen
    mask_fraction: float  # fraction of (subsampled) pixels in the crop mask
    status: str  # "ok" | "coasting" (no crops, straight on for empty_grace_s) | "empty"
    histogram: np.ndarray  # smoothed column histogram of the subsampled mask


def pixel_heights(depth_m: np.ndarray, intr: CameraIntrinsics, cam_to_base: np.ndarray, stride: int) -> np.ndarray:
    """Height above base_link (z) of every ``stride``-subsampled pixel; NaN where depth is invalid."""
    d = depth_m[::stride, ::stride].astype(np.float64)
    v, u = np.mgrid[0 : depth_m.shape[0] : stride, 0 : depth_m.shape[1] : stride]
    x = (u - intr.cx) / intr.fx * d
    y = (v - intr.cy) / intr.fy * d
    r = cam_to_base[2, :3]
    return (r[0] * x + r[1] * y + r[2] * d + cam_to_base[2, 3]).astype(np.float32)


def crop_mask(
    depth_m: np.ndarray,
    cfg: BaselineConfig,
    heights: np.ndarray | None = None,
    green: np.ndarray | None = None,
) -> np.ndarray:
    """Binary mask of near crop pixels on the ``cfg.stride`` grid.

    ``heights`` (same grid) removes the ground; ``green`` (full resolution) restricts the mask
    to foliage-coloured pixels. Invalid depth (NaN, 0) is never in the mask.
    """
    d = depth_m[:: cfg.stride, :: cfg.stride]
    with np.errstate(invalid="ignore"):
        mask = (d > cfg.min_depth) & (d < cfg.max_depth)
        if heights is not None:
            mask &= heights > cfg.min_height
    if green is not None:
        mask &= green[:: cfg.stride, :: cfg.stride]
    return mask


def column_histogram(mask: np.ndarray, sigma_columns: float) -> np.ndarray:
    """Crop pixels per column, Gaussian-smoothed along the columns (edges replicated)."""
    hist = mask.sum(axis=0).astype(np.float64)
    if sigma_columns > 0 and hist.size:
        hist = gaussian_filter1d(hist, sigma_columns, mode="nearest")
    return hist


def minimum_column(hist: np.ndarray, tolerance: float) -> float:
    """SegMin's desired column: the histogram minimum.

    Columns within ``tolerance * (max - min)`` of the minimum form runs; the centre of the widest
    run is returned (a plain argmin would pick the left edge of a flat empty lane).
    """
    lo, hi = float(hist.min()), float(hist.max())
    near_min = hist <= lo + tolerance * (hi - lo)
    edges = np.diff(np.concatenate(([0], near_min.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    widest = int(np.argmax(ends - starts))
    return 0.5 * (starts[widest] + ends[widest] - 1)


def normalised_offset(column: float, width: int) -> float:
    """Offset of a column from the image centre, -1 at the left edge, +1 at the right edge."""
    half = 0.5 * (width - 1)
    return float(np.clip((column - half) / half, -1.0, 1.0)) if half > 0 else 0.0


def quadratic_law(e: float, cfg: BaselineConfig) -> tuple[float, float]:
    """(v, ω) from the normalised offset: ω = -k_w·sign(e)·e², v = v_max·(1 - k_v·e²)."""
    w = float(np.clip(-cfg.k_w * np.sign(e) * e * e, -cfg.w_max, cfg.w_max))
    v = float(np.clip(cfg.v_max * (1.0 - cfg.k_v * e * e), 0.0, cfg.v_max))
    return v, w


class SegMinController:
    """Depth image (+ optional RGB) → (v, ω) with the SegMin law.

    The only state is when crops were last seen: once they vanish (the row's end is closer than
    the camera's near field) the rover drives straight on for ``empty_grace_s``, then applies
    ``empty_action`` — the counterpart of the thesis' end-of-row rule (MissionConfig).
    """

    def __init__(self, cfg: BaselineConfig) -> None:
        if cfg.stride < 1:
            raise ConfigError("config key 'baseline.stride' must be >= 1")
        if not 0 <= cfg.min_depth < cfg.max_depth:
            raise ConfigError("config keys 'baseline.min_depth' < 'baseline.max_depth' required")
        if not 0 <= cfg.min_tolerance < 1:
            raise ConfigError("config key 'baseline.min_tolerance' must be in [0, 1)")
        self.cfg = cfg
        self._last_seen: float | None = None  # stamp of the last frame with crops in view

    def reset(self) -> None:
        self._last_seen = None

    def step(
        self,
        depth: DepthImage,
        intr: CameraIntrinsics | None = None,
        cam_to_base: np.ndarray | None = None,
        rgb: ColorImage | None = None,
    ) -> SegMinResult:
        """One command from one depth frame. Without ``intr``/``cam_to_base`` the ground is not removed."""
        cfg = self.cfg
        heights = None
        if intr is not None and cam_to_base is not None:
            heights = pixel_heights(depth.depth_m, intr, cam_to_base, cfg.stride)
        green = None
        if cfg.use_color and rgb is not None and rgb.rgb.shape[:2] == depth.depth_m.shape:
            green = colour_mask(rgb.rgb, cfg.hsv_lower, cfg.hsv_upper)
        mask = crop_mask(depth.depth_m, cfg, heights, green)
        fraction = float(mask.mean()) if mask.size else 0.0
        hist = column_histogram(mask, cfg.smooth_sigma * mask.shape[1])
        if fraction < cfg.min_mask_fraction:
            coasting = self._last_seen is not None and depth.stamp - self._last_seen <= cfg.empty_grace_s
            status = "coasting" if coasting else "empty"
            v = cfg.v_max if coasting or cfg.empty_action == "straight" else 0.0
            return SegMinResult(depth.stamp, v, 0.0, float("nan"), -1, fraction, status, hist)
        self._last_seen = depth.stamp
        col = minimum_column(hist, cfg.min_tolerance) * cfg.stride  # full-resolution column
        e = normalised_offset(col, depth.depth_m.shape[1])
        v, w = quadratic_law(e, cfg)
        return SegMinResult(depth.stamp, v, w, e, int(round(col)), fraction, "ok", hist)


class SegMinDriver:
    """The simulator's Driver protocol (rowbag.sim.drivers) around SegMin: every RGB-D frame
    gives a new command; odometry, GPS and clouds are ignored (SegMin uses only the image)."""

    name = "segmin"

    def __init__(self, cfg: BaselineConfig) -> None:
        self.controller = SegMinController(cfg)
        self.frames = 0  # depth frames seen
        self.empty_frames = 0  # ... of which showed no crops (stop / straight command)

    def on_frame(self, frame: object) -> Twist | None:
        depth = getattr(frame, "depth", None)
        if not isinstance(depth, DepthImage):
            return None
        r = self.controller.step(depth, getattr(frame, "intrinsics", None), getattr(frame, "cam_to_base", None),
                                 getattr(frame, "rgb", None))
        self.frames += 1
        self.empty_frames += r.status == "empty"
        return Twist(r.stamp, r.v, r.w)

    def on_tick(self, t: float) -> Twist | None:
        return None
