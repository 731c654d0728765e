"""Simulated sensors: RealSense-like RGB-D camera, VLP-16 and Ouster OS1-64 LIDARs, GPS and odometry.

Each sensor returns rowbag typed values (``rowbag.types``) — the same values ``rowbag.io.decode``
yields from the written messages — wrapped in a small frame object that also carries the sensor
pose in base_link where the consumer needs it.

Frames: the camera's optical frame (z forward, x right, y down) is ``camera_color_optical_frame``,
a child of ``camera_link`` (x forward, y left, z up), a child of ``base_link``. Depth is aligned to
colour (one set of intrinsics). The LIDAR frame is ``velodyne``; the GPS antenna frame ``gps``.
"""

from __future__ import annotations

import math

from dataclasses import dataclass

import numpy as np

from rowbag.geometry import pose_matrix, rpy_quaternion
from rowbag.config import SimConfig
from rowbag.o3d import o3d
from rowbag.sim.geo_origin import GeoOrigin
from rowbag.sim.mesh import REFLECTIVITY
from rowbag.sim.world import World
from rowbag.types import CameraIntrinsics, Cloud, ColorImage, DepthImage, GpsFix, Odometry, Pose2D, Transform

CAMERA_LINK = "camera_link"
OPTICAL_FRAME = "camera_color_optical_frame"
VELODYNE_FRAME = "velodyne"
OUSTER_FRAME = "os_sensor"
GPS_FRAME = "gps"
BASE_FRAME = "base_link"
ODOM_FRAME = "odom"
# camera_link (x fwd, y left, z up) -> optical (z fwd, x right, y down)
OPTICAL_ROTATION = (-0.5, 0.5, -0.5, 0.5)
SKY_RGB = np.array([175, 205, 235], np.float64)
SUN = np.array([0.35, 0.25, 0.90]) / np.linalg.norm([0.35, 0.25, 0.90])


@dataclass(frozen=True)
class RgbdSpec:
    """A RealSense model (seed tables 6.3 / 6.4)."""

    name: str
    hfov_deg: float  # horizontal FOV of the colour stream the depth is aligned to
    min_depth: float  # m, minimum depth distance
    ideal_max: float  # m, end of the ideal range
    ref_range: float  # m, range at which the accuracy is specified (<2 %)
    max_depth: float  # m, beyond this the stereo matcher returns nothing (ours: 2 x ideal)


D435 = RgbdSpec("d435", hfov_deg=69.0, min_depth=0.28, ideal_max=3.0, ref_range=2.0, max_depth=6.0)
D455 = RgbdSpec("d455", hfov_deg=90.0, min_depth=0.52, ideal_max=6.0, ref_range=4.0, max_depth=12.0)
CAMERAS = {c.name: c for c in (D435, D455)}


# ----------------------------------------------------------------------------------- frames


@dataclass(frozen=True)
class RgbdFrame:
    rgb: ColorImage
    depth: DepthImage
    intrinsics: CameraIntrinsics
    cam_to_base: np.ndarray  # 4x4 optical frame -> base_link


@dataclass(frozen=True)
class CloudFrame:
    cloud: Cloud
    sensor_to_base: np.ndarray  # 4x4
    ring: np.ndarray | None = None  # (N,) uint16 for LIDAR clouds


@dataclass(frozen=True)
class GpsFrame:
    fix: GpsFix


@dataclass(frozen=True)
class OdomFrame:
    odom: Odometry


SensorFrame = RgbdFrame | CloudFrame | GpsFrame | OdomFrame


def camera_transforms(cfg: SimConfig) -> list[Transform]:
    """Static base_link -> camera_link -> camera_color_optical_frame."""
    return [
        Transform(BASE_FRAME, CAMERA_LINK, tuple(float(v) for v in cfg.camera_xyz), rpy_quaternion(0.0, cfg.camera_pitch, 0.0), static=True),
        Transform(CAMERA_LINK, OPTICAL_FRAME, (0.0, 0.0, 0.0), OPTICAL_ROTATION, static=True),
    ]


def lidar_transform(cfg: SimConfig, frame_id: str = VELODYNE_FRAME) -> Transform:
    roll, pitch, yaw = (math.radians(float(v)) for v in cfg.lidar_rpy_deg)
    return Transform(BASE_FRAME, frame_id, tuple(float(v) for v in cfg.lidar_xyz), rpy_quaternion(roll, pitch, yaw),
                     static=True)


def gps_transform(cfg: SimConfig) -> Transform:
    return Transform(BASE_FRAME, GPS_FRAME, tuple(float(v) for v in cfg.gps_xyz), (0.0, 0.0, 0.0, 1.0), static=True)


def camera_to_base(cfg: SimConfig) -> np.ndarray:
    a, b = camera_transforms(cfg)
    return a.matrix() @ b.matrix()


def base_to_world(world: World, pose: Pose2D) -> np.ndarray:
    """4x4 base_link -> world on the terrain (z, roll, pitch from the ground slope)."""
    from rowbag.sim.rover import body_attitude

    z, roll, pitch = body_attitude(world.terrain, pose.x, pose.y, pose.yaw)
    return pose_matrix(pose.x, pose.y, z, roll, pitch, pose.yaw)


def cast(scene: o3d.t.geometry.RaycastingScene, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hit distance (in direction-length units, inf if none) and triangle id of each ray."""
    rays = np.concatenate([np.broadcast_to(origins, directions.shape), directions], axis=-1).astype(np.float32)
    out = scene.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays)))
    return out["t_hit"].numpy(), out["primitive_ids"].numpy().astype(np.int64)


# ------------------------------------------------------------------------------------- RGB-D


def camera_intrinsics(spec: RgbdSpec, cfg: SimConfig, decimation: int) -> CameraIntrinsics:
    """Pinhole intrinsics of the aligned stream after RealSense-style decimation (square pixels)."""
    w, h = cfg.camera_width // decimation, cfg.camera_height // decimation
    f = (w / 2.0) / np.tan(np.radians(spec.hfov_deg) / 2.0)
    return CameraIntrinsics(w, h, float(f), float(f), (w - 1) / 2.0, (h - 1) / 2.0, OPTICAL_FRAME)


class RgbdCamera:
    """Aligned colour + depth by ray casting; depth noise std = k * z^2 (stereo error model)."""

    def __init__(self, spec: RgbdSpec, cfg: SimConfig, world: World, rng: np.random.Generator, decimation: int = 1) -> None:
        self.spec, self.cfg, self.world, self.rng = spec, cfg, world, rng
        self.intrinsics = camera_intrinsics(spec, cfg, decimation)
        self.cam_to_base = camera_to_base(cfg)
        i = self.intrinsics
        u, v = np.meshgrid(np.arange(i.width), np.arange(i.height))
        self._dirs = np.stack([(u - i.cx) / i.fx, (v - i.cy) / i.fy, np.ones_like(u, float)], axis=-1)  # (H, W, 3)
        # depth std = noise_k * z^2, with std = depth_noise * ref_range at ref_range
        self.noise_k = cfg.depth_noise / spec.ref_range

    def render(self, stamp: float, base_world: np.ndarray) -> RgbdFrame:
        cam_world = base_world @ self.cam_to_base
        r, t = cam_world[:3, :3], cam_world[:3, 3]
        dirs_w = (self._dirs @ r.T).astype(np.float32)
        z, tri = cast(self.world.scene, t, dirs_w)
        hit = np.isfinite(z)
        z0 = np.where(hit, z, np.float32(0.0))
        tri_safe = np.where(hit, tri, 0)
        normals = self.world.normals[tri_safe]
        f32 = np.float32
        # RGB: Lambert shading (two-sided) under a fixed sun, sky where nothing is hit
        shade = f32(0.55) + f32(0.45) * np.abs(normals @ SUN.astype(f32))
        if self.world.pergola:
            shade *= f32(0.8)
        rgb = np.where(hit[..., None], self.world.colours[tri_safe] * shade[..., None], SKY_RGB.astype(f32))
        rgb += self.rng.standard_normal(rgb.shape, dtype=f32) * f32(2.5)
        rgb = np.clip(rgb, 0, 255).astype(np.uint8)
        # depth: range-growing noise, invalid pixels (too near/far, grazing, random dropouts), mm quantisation
        cos_inc = np.abs(np.einsum("ijk,ijk->ij", normals, dirs_w)) / np.linalg.norm(dirs_w, axis=-1)
        noisy = z0 + self.rng.standard_normal(z.shape, dtype=f32) * f32(self.noise_k) * z0 * z0
        p_drop = f32(self.cfg.depth_dropout / self.spec.ref_range**2) * z0 * z0
        invalid = (~hit | (noisy < self.spec.min_depth) | (noisy > self.spec.max_depth) | (cos_inc < 0.08)
                   | (self.rng.random(z.shape, dtype=f32) < p_drop))
        mm = np.where(invalid, 0, np.round(noisy * f32(1000.0))).astype(np.uint16)
        depth_m = mm.astype(np.float32) * np.float32(1e-3)  # exactly what rowbag.io.decode yields from 16UC1
        depth_m[mm == 0] = np.nan
        return RgbdFrame(ColorImage(stamp, OPTICAL_FRAME, rgb), DepthImage(stamp, OPTICAL_FRAME, depth_m), self.intrinsics, self.cam_to_base)


def rgbd_to_cloud(frame: RgbdFrame, stride: int = 1) -> CloudFrame:
    """The RealSense ``pointcloud`` filter: valid depth pixels as xyz + rgb in the optical frame."""
    i = frame.intrinsics
    d = frame.depth.depth_m[::stride, ::stride]
    u, v = np.meshgrid(np.arange(0, i.width, stride), np.arange(0, i.height, stride))
    ok = np.isfinite(d)
    z = d[ok]
    xyz = np.column_stack([(u[ok] - i.cx) / i.fx * z, (v[ok] - i.cy) / i.fy * z, z]).astype(np.float32)
    rgb = frame.rgb.rgb[::stride, ::stride][ok]
    return CloudFrame(Cloud(frame.depth.stamp, OPTICAL_FRAME, xyz, rgb=rgb), frame.cam_to_base)


# -------------------------------------------------------------------------------------- LIDAR


@dataclass(frozen=True)
class LidarSpec:
    """A spinning multi-beam LIDAR: beam elevations and the azimuth step of one revolution."""

    name: str
    frame_id: str
    elevations_deg: tuple[float, ...]  # one per ring, ring 0 first
    azimuth_res_deg: float | None  # None: sim.lidar_azimuth_res (the VLP-16's rate-dependent step)
    min_range: float  # m; nearer returns are dropped (blind zone)
    noise: float | None  # m range std; None: sim.lidar_noise


VLP16 = LidarSpec("vlp16", VELODYNE_FRAME, tuple(np.arange(-15.0, 15.1, 2.0).tolist()), None, 0.4, None)
# Ouster OS1-64 (rev. 6 datasheet): 45 deg vertical FOV in 64 evenly spaced beams, 1024 columns
# per revolution at 10 Hz, 0.5 m minimum range, ~±3 cm precision at short range.
OS1 = LidarSpec("os1", OUSTER_FRAME, tuple(np.linspace(-22.5, 22.5, 64).tolist()), 360.0 / 1024, 0.5, 0.01)
LIDARS = {s.name: s for s in (VLP16, OS1)}


class Lidar:
    """Rings at ``spec.elevations_deg``; one revolution per frame (no motion skew)."""

    def __init__(self, cfg: SimConfig, world: World, rng: np.random.Generator, spec: LidarSpec = VLP16) -> None:
        self.cfg, self.world, self.rng, self.spec = cfg, world, rng, spec
        self.sensor_to_base = lidar_transform(cfg, spec.frame_id).matrix()
        elev = np.radians(np.asarray(spec.elevations_deg))
        azim = np.radians(np.arange(0.0, 360.0, spec.azimuth_res_deg or cfg.lidar_azimuth_res))
        a, e = np.meshgrid(azim, elev, indexing="ij")  # firing order: azimuth-major, ring-minor
        self._dirs = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(-1, 3)
        self._ring = np.tile(np.arange(elev.size, dtype=np.uint16), azim.size)
        self.noise = cfg.lidar_noise if spec.noise is None else spec.noise

    def scan(self, stamp: float, base_world: np.ndarray) -> CloudFrame:
        s_world = base_world @ self.sensor_to_base
        dirs_w = self._dirs @ s_world[:3, :3].T
        rng_hit, tri = cast(self.world.scene, s_world[:3, 3], dirs_w)
        ok = np.isfinite(rng_hit) & (rng_hit < self.cfg.lidar_max_range) & (rng_hit > self.spec.min_range)
        r = rng_hit[ok] + self.rng.normal(0.0, self.noise, int(ok.sum()))
        xyz = (self._dirs[ok] * r[:, None]).astype(np.float32)
        t = tri[ok]
        cos_inc = np.abs(np.sum(self.world.normals[t] * dirs_w[ok], axis=-1))
        intensity = (REFLECTIVITY[self.world.kinds[t]] * (0.4 + 0.6 * cos_inc) + self.rng.normal(0, 2.0, t.size)).clip(0, 255)
        cloud = Cloud(stamp, self.spec.frame_id, xyz, intensity=intensity.astype(np.float32))
        return CloudFrame(cloud, self.sensor_to_base, self._ring[ok])


Vlp16 = Lidar  # the default spec is the VLP-16


# ---------------------------------------------------------------------------------------- GPS


def sky_directions(min_elevation_deg: float = 15.0) -> np.ndarray:
    """Fixed upper-hemisphere directions (elevation 15..85 deg, every 30 deg of azimuth)."""
    e = np.radians(np.arange(min_elevation_deg, 86.0, 10.0))
    a = np.radians(np.arange(0.0, 360.0, 30.0))
    E, A = np.meshgrid(e, a, indexing="ij")
    return np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)


@dataclass(frozen=True)
class GpsSample:
    fix: GpsFix | None  # None: no message this period
    blocked: float  # fraction of the sky blocked at the antenna
    degraded: bool
    error: tuple[float, float]  # published minus true antenna position (east, north), m


class Gps:
    """RTK-like fixes in the open; under canopy: larger noise, a biased random walk with jumps,
    dropouts (status NO_FIX) — as the seed's section 6.4 reports under a pergola.

    The canopy is measured physically: the fraction of fixed sky directions that hit the mesh
    from the antenna.
    """

    def __init__(self, cfg: SimConfig, world: World, rng: np.random.Generator) -> None:
        self.cfg, self.world, self.rng = cfg, world, rng
        self.origin: GeoOrigin = world.origin
        self._sky = sky_directions()
        self._bias = np.zeros(2)
        self._last_t: float | None = None

    def sky_blocked(self, antenna: np.ndarray) -> float:
        t, _ = cast(self.world.scene, antenna + np.array([0.0, 0.0, 0.05]), self._sky)
        return float(np.mean(np.isfinite(t)))

    def sample(self, stamp: float, base_world: np.ndarray) -> GpsSample:
        cfg = self.cfg
        antenna = (base_world @ np.array([*cfg.gps_xyz, 1.0]))[:3]
        dt = 0.0 if self._last_t is None else stamp - self._last_t
        self._last_t = stamp
        blocked = self.sky_blocked(antenna)
        degraded = blocked > cfg.gps_blocked_threshold
        self._bias *= np.exp(-dt / cfg.gps_bias_tau) if cfg.gps_bias_tau > 0 else 0.0
        if degraded:
            if self.rng.random() < cfg.gps_jump_rate * dt:
                self._bias += self.rng.normal(0.0, cfg.gps_jump_size, 2)
            sigma = cfg.gps_sigma_degraded * min(1.0, blocked)
            status = 0  # plain GNSS fix, RTK lost
        else:
            sigma = cfg.gps_sigma_open
            status = 2  # GBAS-augmented: RTK fix
        err = self._bias + self.rng.normal(0.0, 1.0, 2) * sigma
        if degraded and self.rng.random() < cfg.gps_dropout:
            status = -1
        lat, lon = self.origin.world_to_latlon(antenna[0] + err[0], antenna[1] + err[1])
        alt = self.origin.altitude + antenna[2] + float(self.rng.normal(0.0, 2.0 * sigma))
        var = max(sigma, 1e-4) ** 2
        fix = GpsFix(stamp, float(lat), float(lon), alt, status, (var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, 4.0 * var))
        return GpsSample(fix, blocked, degraded, (float(err[0]), float(err[1])))


# ----------------------------------------------------------------------------------- odometry


class WheelImuOdometry:
    """Dead reckoning from wheel speed (scale error) and a gyro (bias random walk): drifts."""

    def __init__(self, cfg: SimConfig, rng: np.random.Generator) -> None:
        self.cfg, self.rng = cfg, rng
        self.scale = 1.0 + rng.normal(0.0, cfg.odom_scale_error)
        self.bias = rng.normal(0.0, cfg.odom_gyro_bias)
        self.pose = Pose2D(0.0, 0.0, 0.0)
        self.v = 0.0
        self.w = 0.0
        self._attitude_bias: np.ndarray | None = None  # (roll, pitch) error of this run, rad

    def step(self, v_wheel: float, w_true: float, dt: float) -> None:
        self.bias += self.cfg.odom_gyro_walk * np.sqrt(dt) * self.rng.standard_normal()
        self.v = v_wheel * self.scale
        self.w = w_true + self.bias
        p = self.pose
        yaw_mid = p.yaw + 0.5 * self.w * dt
        yaw = float(np.arctan2(np.sin(p.yaw + self.w * dt), np.cos(p.yaw + self.w * dt)))
        self.pose = Pose2D(p.x + self.v * dt * float(np.cos(yaw_mid)), p.y + self.v * dt * float(np.sin(yaw_mid)), yaw)

    def read(self, stamp: float, roll: float = 0.0, pitch: float = 0.0,
             attitude_rng: np.random.Generator | None = None) -> Odometry:
        """The dead-reckoned pose and twist; with ``cfg.odom_attitude``, the body's true roll /
        pitch plus a per-run bias and per-message noise drawn from ``attitude_rng`` (an IMU's
        gravity reference does not drift), else a planar orientation."""
        if not self.cfg.odom_attitude or attitude_rng is None:
            return Odometry(stamp, ODOM_FRAME, BASE_FRAME, self.pose, float(self.v), float(self.w))
        if self._attitude_bias is None:
            self._attitude_bias = attitude_rng.normal(0.0, math.radians(self.cfg.odom_attitude_bias_deg), 2)
        noise = attitude_rng.normal(0.0, math.radians(self.cfg.odom_attitude_noise_deg), 2) + self._attitude_bias
        return Odometry(stamp, ODOM_FRAME, BASE_FRAME, self.pose, float(self.v), float(self.w),
                        roll=float(roll + noise[0]), pitch=float(pitch + noise[1]))
