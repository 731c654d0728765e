"""The whole per-frame navigation pipeline (thesis Fig. 5.1) behind one object.

``Navigator`` holds all frame-to-frame state (odometry buffer, row-detector state, controllers,
target tracker, behaviour tree) and takes only typed values, so offline replay and the closed-loop
simulator drive it the same way:

    nav.on_odometry(odom)                      # every odometry message
    nav.on_start(stamp) / nav.on_cancel(stamp) # start / cancel topics
    nav.on_rgbd(rgb, depth, intr, cam_to_base) # every aligned RGB-D pair → target events
    result = nav.on_cloud(cloud, sensor_to_base)  # every cloud: rows → BT (NMPC | fallback) → cmd

Poses are looked up in the odometry buffer at each message's own stamp (interpolated), never "the
latest": pairing an image with a mis-timed pose is what labelled one box twice in the thesis.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from rowbag.config import Config
from rowbag.mission.events import EventLog
from rowbag.mission.odom_buffer import OdomBuffer
from rowbag.mission.targets import TargetDetector
from rowbag.mission.tracker import TargetTracker
from rowbag.mission.tree import Mission, MissionInput, RecoveryController, RowController
from rowbag.perceive import level
from rowbag.perceive.tracking import Motion
from rowbag.types import (
    CameraIntrinsics,
    Cloud,
    ColorImage,
    ControlResult,
    DepthImage,
    MissionEvent,
    Odometry,
    Pose2D,
    RowResult,
    Twist,
)


class RowDetecting(Protocol):
    def detect(self, xyz_sensor: np.ndarray, sensor_to_base: np.ndarray, stamp: float, debug: bool = False,
               motion: Motion | None = None, rgb: np.ndarray | None = None,
               attitude: tuple[float, float] | None = None) -> RowResult: ...

    def reset(self) -> None: ...


@dataclass
class FrameResult:
    """Everything one point-cloud frame produced. ``events`` are the mission events of this frame
    (target detections are returned by ``on_rgbd``); ``timings_ms`` is wall time per stage."""

    stamp: float
    row: RowResult
    control: ControlResult
    command: Twist
    mission_state: str
    events: list[MissionEvent] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)


def _default_stages(
    cfg: Config,
    rows: RowDetecting | None = None,
    nmpc: RowController | None = None,
    fallback: RecoveryController | None = None,
) -> tuple[RowDetecting, RowController, RecoveryController]:
    """The injected stages, the real ones built only where none is given."""
    from rowbag.control.fallback import FallbackController
    from rowbag.control.nmpc import NmpcController
    from rowbag.perceive.rows import RowDetector

    return (
        rows if rows is not None else RowDetector(cfg.rows),
        # compiled NLPs where cached (same commands bit for bit): the closed-loop simulator and bench
        nmpc if nmpc is not None else NmpcController(cfg.nmpc, compiled="off" if cfg.replay.nmpc_compile == "off" else "cached"),
        fallback if fallback is not None else FallbackController(cfg.fallback),
    )


class Navigator:
    """Rows → NMPC / fallback → mission, plus targets, for one run (construct a new one per run)."""

    def __init__(
        self,
        cfg: Config,
        *,
        wait_for_start: bool | None = None,
        row_detector: RowDetecting | None = None,
        nmpc: RowController | None = None,
        fallback: RecoveryController | None = None,
        odom_buffer_len: int = 4000,
    ) -> None:
        """``wait_for_start``: wait for ``on_start`` (set it when the bag has a start topic);
        default ``cfg.mission.start_on_topic``. The stages default to the real ones."""
        self.cfg = cfg
        row_detector, nmpc, fallback = _default_stages(cfg, row_detector, nmpc, fallback)
        self.row_detector = row_detector
        self.odom = OdomBuffer(odom_buffer_len)
        self.detector = TargetDetector(cfg.targets)
        self.tracker = TargetTracker(cfg.targets)
        self.events = EventLog()
        self.mission = Mission(cfg.mission, nmpc, fallback, self.tracker, self.events, wait_for_start)
        self.warnings: Counter[str] = Counter()  # counted, never raised: "what → how many"
        self.rgbd_timings_ms: dict[str, float] = {}  # last on_rgbd call
        self.last_frame: FrameResult | None = None  # last on_cloud result (closed-loop diagnostics)
        self._last_pose: Pose2D | None = None  # odometry pose at the previous cloud

    # ------------------------------------------------------------------ inputs
    def on_odometry(self, odom: Odometry) -> None:
        self.odom.add(odom)

    def on_start(self, stamp: float) -> None:
        """Start topic: latched; the ``start`` event carries the next cloud frame's stamp."""
        self.mission.request_start()

    def on_cancel(self, stamp: float) -> None:
        """Cancel topic: latched; the mission cancels at the next cloud frame."""
        self.mission.request_cancel()

    def on_rgbd(
        self, rgb: ColorImage, depth: DepthImage, intr: CameraIntrinsics, cam_to_base: np.ndarray
    ) -> list[MissionEvent]:
        """Detect and track the closest target; returns ``target_detected`` for a new label."""
        t0 = time.perf_counter()
        pose = self.odom.pose_at(depth.stamp, self.cfg.targets.max_pose_age)
        if pose is None:
            self.warnings["targets: no odometry at the image stamp, frame skipped"] += 1
            self.rgbd_timings_ms = {"targets": (time.perf_counter() - t0) * 1e3}
            return []
        try:
            det = self.detector.detect(rgb, depth, intr, cam_to_base, pose)
        except ValueError as exc:
            self.warnings[f"targets: {exc}"] += 1
            det = None
        t1 = time.perf_counter()
        events: list[MissionEvent] = []
        if det is not None:
            target, is_new = self.tracker.update(det)
            if is_new:
                x, y, z = target.position_odom
                events.append(
                    self.events.emit(det.stamp, "target_detected", id=target.id, position_odom=[round(x, 6), round(y, 6), round(z, 6)])
                )
        self.rgbd_timings_ms = {"targets": (t1 - t0) * 1e3, "tracking": (time.perf_counter() - t1) * 1e3}
        self.events.drain()  # these events are reported here, not again with the next frame
        return events

    def on_cloud(self, cloud: Cloud, sensor_to_base: np.ndarray) -> FrameResult:
        """One navigation frame: row detection, the behaviour tree tick, the command."""
        t0 = time.perf_counter()
        pose = self.odom.pose_at(cloud.stamp, self.cfg.targets.max_pose_age)  # same bracketing rule
        kw: dict = {"motion": self._motion(cloud.stamp, pose)}
        if cloud.rgb is not None and self.cfg.rows.input_seg != "off":  # the thesis' "Input Seg"
            kw["rgb"] = cloud.rgb
        if self.cfg.rows.level_with_attitude and pose is not None:
            attitude = self._attitude(cloud.stamp)
            if attitude is not None:
                kw["attitude"] = attitude
        row = self.row_detector.detect(cloud.xyz, sensor_to_base, cloud.stamp, **kw)
        self._last_pose = pose
        t1 = time.perf_counter()
        if pose is None and len(self.odom):
            self.warnings["mission: no odometry at the cloud stamp"] += 1
        out = self.mission.tick(MissionInput(cloud.stamp, row, pose))
        t2 = time.perf_counter()
        control = out.control
        self.last_frame = FrameResult(
            stamp=cloud.stamp,
            row=row,
            control=control,
            command=Twist(cloud.stamp, control.v, control.w),
            mission_state=out.state,
            events=self.events.drain(),
            timings_ms={
                "rows": (t1 - t0) * 1e3,
                "control": out.control_ms,
                "mission": max((t2 - t1) * 1e3 - out.control_ms, 0.0),
                "total": (t2 - t0) * 1e3,
            },
        )
        return self.last_frame

    def _attitude(self, stamp: float) -> tuple[float, float] | None:
        """The odometry's (roll, pitch) at ``stamp`` for levelling the crop voxels; None when it is
        planar (both 0: nothing to level), not finite or beyond ``rows.level_max_tilt_deg``
        (counted: a wrong orientation must not bend the rows)."""
        att = self.odom.attitude_at(stamp, self.cfg.targets.max_pose_age)
        if att is None or att == (0.0, 0.0):
            return None
        if not all(math.isfinite(a) for a in att) or level.tilt_deg(*att) > self.cfg.rows.level_max_tilt_deg:
            self.warnings["rows: odometry roll/pitch not finite or beyond rows.level_max_tilt_deg, frame not levelled"] += 1
            return None
        return att

    def _motion(self, stamp: float, pose: Pose2D | None) -> Motion | None:
        """The rover's motion since the previous cloud: from odometry when both poses are known,
        else the last command held over the interval; None for the first cloud."""
        last = self.last_frame
        if last is None:
            return None
        dt = max(stamp - last.stamp, 0.0)
        if pose is not None and self._last_pose is not None:
            p0 = self._last_pose
            return Motion.between(p0.x, p0.y, p0.yaw, pose.x, pose.y, pose.yaw, dt)
        return Motion.from_twist(last.command.v, last.command.w, dt)

    @property
    def mission_state(self) -> str:
        return self.mission.state

    @property
    def waits_for_start_topic(self) -> bool:
        """The mission starts on the bag's start topic, not on the first trusted lines."""
        return self.mission.mem.wait_for_start

    @property
    def mission_finished(self) -> bool:
        """End of row, cancelled or failed: only v = w = 0 commands follow."""
        return self.mission.finished
