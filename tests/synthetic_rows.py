"""Synthetic vineyard scenes and sensor clouds with known row geometry (for tests/benchmarks).

A scene lives in the rover frame (x forward, y left, z up, ground at z = 0): foliage walls are
vertical planes ``y = a x + b`` between two heights with optional gaps, plus the ground, an
optional pergola canopy and boxes (obstacles). Sensors ray-cast the scene analytically, so the
true border lines are known exactly:

    scene = vineyard(width=2.5, offset=0.0, yaw_deg=0.0)
    depth, intr, cam_to_base = d435_depth(scene)        # DepthImage + CameraIntrinsics
    xyz, cam_to_base = d435_cloud(scene)                # same, as an (N, 3) optical-frame cloud
    xyz, lidar_to_base = vlp16_cloud(scene)             # VLP-16, sensor frame = rover axes
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rowbag.perceive.depth import depth_to_points
from rowbag.types import CameraIntrinsics, DepthImage, Line

# optical frame (x right, y down, z forward) → rover axes (x forward, y left, z up)
OPTICAL_TO_ROVER = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
D435 = CameraIntrinsics(
    width=640, height=480, fx=383.0, fy=383.0, cx=319.5, cy=239.5, frame_id="camera_depth_optical_frame"
)
# a quarter-resolution D435 keeps the analytic ray casting of many small boxes fast
D435_QUARTER = CameraIntrinsics(
    width=320, height=240, fx=191.5, fy=191.5, cx=159.5, cy=119.5, frame_id="camera_depth_optical_frame"
)


@dataclass(frozen=True)
class Wall:
    """Foliage face on the line y = a x + b, from z_lo to z_hi, minus gaps (x intervals)."""

    line: Line
    z_lo: float = 0.4
    z_hi: float = 1.8
    gaps: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class Box:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclass(frozen=True)
class Scene:
    walls: tuple[Wall, ...]
    boxes: tuple[Box, ...] = ()
    ground: bool = True
    canopy_z: float | None = None  # pergola canopy height (horizontal plane), None = open sky
    left: Line | None = None  # the true lane borders (for assertions)
    right: Line | None = None

    def cast(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Ray parameter t of the first hit per ray (inf for none); ``dirs`` (N, 3)."""
        o = np.asarray(origin, np.float64)
        d = np.asarray(dirs, np.float64)
        best = np.full(d.shape[0], np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            for w in self.walls:
                a, b = w.line.a, w.line.b
                t = (a * o[0] + b - o[1]) / (d[:, 1] - a * d[:, 0])
                x = o[0] + t * d[:, 0]
                z = o[2] + t * d[:, 2]
                ok = (t > 1e-6) & (z >= w.z_lo) & (z <= w.z_hi)
                for g0, g1 in w.gaps:
                    ok &= ~((x >= g0) & (x <= g1))
                best = np.where(ok & (t < best), t, best)
            for h in ([0.0] if self.ground else []) + ([self.canopy_z] if self.canopy_z is not None else []):
                t = (h - o[2]) / d[:, 2]
                best = np.where((t > 1e-6) & (t < best), t, best)
            for bx in self.boxes:
                lo = (np.asarray(bx.lo) - o) / d
                hi = (np.asarray(bx.hi) - o) / d
                t_in = np.nanmax(np.minimum(lo, hi), axis=1)
                t_out = np.nanmin(np.maximum(lo, hi), axis=1)
                ok = (t_out >= t_in) & (t_in > 1e-6)
                best = np.where(ok & (t_in < best), t_in, best)
        return best


def vineyard(
    width: float = 2.5,
    offset: float = 0.0,
    yaw_deg: float = 0.0,
    left_gaps: tuple[tuple[float, float], ...] = (),
    right_gaps: tuple[tuple[float, float], ...] = (),
    left: bool = True,
    right: bool = True,
    neighbours: bool = True,
    canopy_z: float | None = None,
    boxes: tuple[Box, ...] = (),
) -> Scene:
    """A straight row seen by a rover ``offset`` m left of the centre line, yawed ``yaw_deg``
    to the left of the row direction. Gaps are x intervals in the rover frame."""
    a = math.tan(math.radians(-yaw_deg))
    k = math.sqrt(1.0 + a * a)
    centre_b = -offset * k  # the centre line passes ``offset`` to the right of the rover
    ll, rl = Line(a, centre_b + width / 2 * k), Line(a, centre_b - width / 2 * k)
    walls = []
    if left:
        walls.append(Wall(ll, gaps=left_gaps))
    if right:
        walls.append(Wall(rl, gaps=right_gaps))
    if neighbours:
        walls += [Wall(Line(a, ll.b + width * k)), Wall(Line(a, rl.b - width * k))]
    return Scene(tuple(walls), boxes=boxes, canopy_z=canopy_z, left=ll, right=rl)


def camera_to_base(xyz=(0.3, 0.0, 0.5), pitch_deg: float = 0.0) -> np.ndarray:
    """4x4 optical camera → base_link, pitched down by ``pitch_deg``."""
    p = math.radians(pitch_deg)
    pitch = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    t = np.eye(4)
    t[:3, :3] = pitch @ OPTICAL_TO_ROVER
    t[:3, 3] = xyz
    return t


def d435_depth(
    scene: Scene,
    cam_to_base: np.ndarray | None = None,
    intr: CameraIntrinsics = D435,
    noise: float = 0.01,
    max_depth: float = 10.0,
    seed: int = 0,
    stamp: float = 0.0,
) -> tuple[DepthImage, CameraIntrinsics, np.ndarray]:
    """Depth image of the scene (NaN where nothing is hit within ``max_depth``)."""
    t = camera_to_base() if cam_to_base is None else cam_to_base
    v, u = np.mgrid[0 : intr.height, 0 : intr.width]
    rays_cam = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u, float)], -1).reshape(-1, 3)
    z = scene.cast(t[:3, 3], rays_cam @ t[:3, :3].T)  # t along (u', v', 1) is the depth
    rng = np.random.default_rng(seed)
    z = z + rng.normal(0.0, noise, z.shape)
    z[~(z <= max_depth)] = np.nan
    return DepthImage(stamp, intr.frame_id, z.reshape(intr.height, intr.width).astype(np.float32)), intr, t


def d435_cloud(scene: Scene, cam_to_base: np.ndarray | None = None, **kw) -> tuple[np.ndarray, np.ndarray]:
    depth, intr, t = d435_depth(scene, cam_to_base, **kw)
    return depth_to_points(depth, intr), t


def vlp16_cloud(
    scene: Scene,
    lidar_to_base: np.ndarray | None = None,
    noise: float = 0.01,
    azimuth_steps: int = 1800,
    max_range: float = 100.0,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """VLP-16 scan (16 rings, ±15 deg) in the sensor frame, misses dropped."""
    if lidar_to_base is None:
        lidar_to_base = np.eye(4)
        lidar_to_base[:3, 3] = (0.2, 0.0, 0.8)
    el = np.radians(np.linspace(-15.0, 15.0, 16))
    az = np.linspace(-math.pi, math.pi, azimuth_steps, endpoint=False)
    e, a = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)
    r = scene.cast(lidar_to_base[:3, 3], d @ lidar_to_base[:3, :3].T)
    r = r + np.random.default_rng(seed).normal(0.0, noise, r.shape)
    hit = r <= max_range
    return (d[hit] * r[hit, None]).astype(np.float32), lidar_to_base
