"""Synthetic RGB-D frames of coloured boxes on a ground plane, ray-cast with open3d.

A world is a list of axis-aligned ``Box`` es (world frame, z up) plus a grey ground plane. The
camera sits at ``cam_to_base`` on a rover at a planar ``Pose2D``; ``render`` returns a colour
image and a registered depth image (z along the optical axis, NaN where nothing is hit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rowbag.o3d import o3d
from rowbag.types import CameraIntrinsics, ColorImage, DepthImage, Pose2D

ORANGE = (235, 110, 20)  # inside the default TargetsConfig HSV range (H ≈ 13)
BLUE = (30, 60, 200)
GREEN = (40, 140, 40)
GROUND = (110, 100, 90)

# Optical frame (x right, y down, z forward) 0.3 m ahead and 0.5 m above base_link.
CAM_TO_BASE = np.array(
    [[0.0, 0.0, 1.0, 0.3], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.5], [0.0, 0.0, 0.0, 1.0]]
)


@dataclass(frozen=True)
class Box:
    centre: tuple[float, float, float]  # world frame (m)
    size: tuple[float, float, float]  # x, y, z extents (m)
    colour: tuple[int, int, int] = ORANGE


def intrinsics(width: int = 160, height: int = 120, hfov_deg: float = 87.0) -> CameraIntrinsics:
    """A pinhole camera with the horizontal field of view of a RealSense D435."""
    fx = 0.5 * width / math.tan(math.radians(hfov_deg) / 2.0)
    return CameraIntrinsics(width, height, fx, fx, (width - 1) / 2.0, (height - 1) / 2.0, "camera_optical")


def base_matrix(pose: Pose2D) -> np.ndarray:
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = [pose.x, pose.y]
    return m


class Scene:
    """A ray-casting scene; build once, render many frames."""

    def __init__(self, boxes: list[Box], ground_size: float = 60.0) -> None:
        self.scene = o3d.t.geometry.RaycastingScene()
        self.colours = []
        ground = o3d.geometry.TriangleMesh.create_box(ground_size, ground_size, 0.01)
        ground.translate((-ground_size / 2, -ground_size / 2, -0.01))
        self._add(ground, GROUND)
        for b in boxes:
            mesh = o3d.geometry.TriangleMesh.create_box(*b.size)
            mesh.translate(tuple(c - s / 2 for c, s in zip(b.centre, b.size)))
            self._add(mesh, b.colour)
        self.palette = np.array(self.colours + [(0, 0, 0)], np.uint8)  # last: sky / miss

    def _add(self, mesh: o3d.geometry.TriangleMesh, colour: tuple[int, int, int]) -> None:
        self.scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
        self.colours.append(colour)

    def render(
        self, pose: Pose2D, intr: CameraIntrinsics, stamp: float, cam_to_base: np.ndarray = CAM_TO_BASE
    ) -> tuple[ColorImage, DepthImage]:
        cam_world = base_matrix(pose) @ cam_to_base
        k = np.array([[intr.fx, 0, intr.cx], [0, intr.fy, intr.cy], [0, 0, 1]])
        rays = self.scene.create_rays_pinhole(
            o3d.core.Tensor(k), o3d.core.Tensor(np.linalg.inv(cam_world)), intr.width, intr.height
        )
        hit = self.scene.cast_rays(rays)
        t = hit["t_hit"].numpy()
        ids = hit["geometry_ids"].numpy().astype(np.int64)
        dirs = rays.numpy()[..., 3:]
        z = (t * (dirs @ cam_world[:3, 2])).astype(np.float32)
        miss = ~np.isfinite(t)
        z[miss] = np.nan
        ids[miss] = len(self.colours)
        rgb = self.palette[ids]
        return ColorImage(stamp, intr.frame_id, rgb), DepthImage(stamp, intr.frame_id, z)


# ------------------------------------------------------------------ a straight row, driven closed loop


@dataclass
class StraightRow:
    """A row along world +x between ``x_start`` and ``x_end``, borders at y = +-half_width."""

    half_width: float = 1.25
    x_end: float = 16.0
    margin: float = 0.30  # safety margin: the lane lines sit this far inside the borders


def line_in_rover(c: float, pose: Pose2D):
    """World line y = c as y = a x + b in the rover frame (rover not perpendicular to it)."""
    from rowbag.types import Line

    return Line(-math.tan(pose.yaw), (c - pose.y) / math.cos(pose.yaw))


class FakeRowDetector:
    """Lane lines straight from the true pose (the harness sets ``pose`` before each frame).
    ``status_override(stamp)`` may return a RowStatus to force (e.g. misaligned). With
    ``view_range`` the borders are measured up to that far ahead (``RowResult.reach``) and the
    rows drop out once less than ``min_ahead`` of them lies ahead, like a camera's."""

    def __init__(self, row: StraightRow, status_override=None, view_range: float | None = None,
                 min_ahead: float = 0.0) -> None:
        self.row = row
        self.pose = Pose2D(0.0, 0.0, 0.0)
        self.status_override = status_override
        self.view_range, self.min_ahead = view_range, min_ahead

    def reset(self) -> None:
        pass

    def detect(self, xyz_sensor, sensor_to_base, stamp, debug=False, motion=None, attitude=None):
        from rowbag.types import RowResult, RowStatus

        forced = self.status_override(stamp) if self.status_override else None
        if forced is not None:
            return RowResult(stamp, forced)
        if self.pose.x > self.row.x_end - self.min_ahead:
            return RowResult(stamp, RowStatus.EMPTY)
        hw, m = self.row.half_width, self.row.margin
        left, right = line_in_rover(hw, self.pose), line_in_rover(-hw, self.pose)
        reach = min(self.view_range, self.row.x_end - self.pose.x) if self.view_range is not None else math.nan
        return RowResult(
            stamp, RowStatus.OK, left, right, line_in_rover(hw - m, self.pose), line_in_rover(-hw + m, self.pose), 2 * hw,
            n_points=500, reach=reach,
        )


class FakeNmpc:
    """Proportional lane keeping at constant speed (a stand-in with the NMPC's interface)."""

    def __init__(self, v: float = 0.4) -> None:
        self.v = v

    def reset(self, keep_obstacles: bool = False) -> None:
        pass

    def free_distance(self, pose, seen=None) -> float:
        """No obstacle memory: only this frame's ``seen`` points (the real NMPC's guard radius)."""
        from rowbag.config import NmpcConfig
        from rowbag.control.obstacle_memory import straight_free_distance

        if seen is None or len(seen) == 0:
            return math.inf
        return straight_free_distance(np.asarray(seen, float).reshape(-1, 2), NmpcConfig().guard_radius)

    def solve(self, lane_left, lane_right, obstacles=None, last_cmd=(0.0, 0.0), pose=None, view=None):
        from rowbag.types import ControlResult, SolveStatus

        b = 0.5 * (lane_left.b + lane_right.b)
        a = 0.5 * (lane_left.a + lane_right.a)
        w = float(np.clip(1.0 * b + 1.5 * math.atan(a), -1.0, 1.0))
        return ControlResult(self.v, w, SolveStatus.OK)


def unicycle(p: Pose2D, v: float, w: float, dt: float) -> Pose2D:
    return Pose2D(p.x + v * dt * math.cos(p.yaw), p.y + v * dt * math.sin(p.yaw), p.yaw + w * dt)


@dataclass
class Drive:
    """What a closed-loop run produced."""

    frames: list  # FrameResult per cloud frame
    true_poses: list  # Pose2D per frame (at the frame stamp)
    events: list  # all MissionEvent in order


def drive(
    nav,
    fake_rows: FakeRowDetector,
    scene: Scene,
    intr: CameraIntrinsics,
    duration: float,
    rate: float = 15.0,
    odom_scale: float = 1.0,
    gyro_bias: float = 0.0,
    image_latency: float = 0.05,
    drop_image=lambda k, t: False,
    on_frame=lambda nav, k, t: None,
    start=Pose2D(0.0, 0.0, 0.0),
) -> Drive:
    """Kinematic rover in closed loop with a Navigator: odometry at 2x the frame rate (scaled and
    biased: drift), RGB-D frames rendered at ``t - image_latency`` from the true pose, then a cloud
    frame at ``t``; the command of each frame drives the rover until the next one."""
    from rowbag.types import Cloud, Odometry

    dt = 1.0 / rate
    true, odom = start, start
    prev_true = true
    cmd = (0.0, 0.0)
    frames, poses = [], []
    empty = np.zeros((0, 3), np.float32)
    for k in range(int(duration * rate)):
        t = k * dt
        if k > 0:
            prev_true = true
            for i in (1, 2):
                true = unicycle(true, cmd[0], cmd[1], dt / 2)
                odom = unicycle(odom, cmd[0] * odom_scale, cmd[1] + gyro_bias, dt / 2)
                stamp = t - dt / 2 * (2 - i)
                nav.on_odometry(Odometry(stamp, "odom", "base_link", odom, cmd[0] * odom_scale, cmd[1] + gyro_bias))
        else:
            nav.on_odometry(Odometry(t, "odom", "base_link", odom, 0.0, 0.0))
        on_frame(nav, k, t)
        t_img = t - image_latency
        if k > 0 and not drop_image(k, t):
            f = 1.0 - image_latency / dt
            at = Pose2D(prev_true.x + f * (true.x - prev_true.x), prev_true.y + f * (true.y - prev_true.y), prev_true.yaw + f * (true.yaw - prev_true.yaw))
            rgb, depth = scene.render(at, intr, t_img)
            nav.on_rgbd(rgb, depth, intr, CAM_TO_BASE)
        fake_rows.pose = true
        result = nav.on_cloud(Cloud(t, "camera", empty), np.eye(4))
        cmd = (result.command.v, result.command.w)
        frames.append(result)
        poses.append(true)
    return Drive(frames, poses, list(nav.events.events))
