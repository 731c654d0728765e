"""``rowbag viz``: a Rerun recording of the replay (like the thesis' Fig. 5.2), on the bag's time
line (``bag_time``, absolute stamps) plus a ``frame`` sequence.

Entity paths (3D ones in the rover frame, base_link):
  world/raw_points, world/kept_points, world/grid, world/rows/{left,right},
  world/lanes/{left,right}, world/obstacles, world/nmpc/predicted, world/targets,
  gps/utm_track (metres relative to the first fix), plots/v/{cmd,recorded,actual},
  plots/w/{cmd,recorded,actual}, timings/<stage>, events (TextLog).
"""

from __future__ import annotations

import math
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from rowbag.outputs.replay_mcap import line_points, target_of
from rowbag.types import Pose2D

TIMELINE = "bag_time"
MAX_RAW_POINTS = 30_000  # raw cloud is strided down to this many points per frame (file size)
_LINE_COLORS = {"rows/left": (30, 100, 255), "rows/right": (255, 80, 30),
                "lanes/left": (100, 200, 255), "lanes/right": (255, 180, 80)}


def recording_id(bag_name: str) -> str:
    """Deterministic recording id derived from the bag name."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"rowbag:{bag_name}"))


class RerunRecorder:
    """Thin wrapper over one ``rr.RecordingStream``."""

    def __init__(self, bag_name: str, path: Path | None = None, spawn: bool = False, line_length: float = 5.0) -> None:
        self.stream = rr.RecordingStream("rowbag", recording_id=recording_id(bag_name))
        if spawn:
            rr.spawn(connect=False)  # start a viewer, then stream to it (and to the file) via sinks
        sinks: list[Any] = []
        if spawn:
            sinks.append(rr.GrpcSink())
        if path is not None:
            sinks.append(rr.FileSink(str(path)))
        self.stream.set_sinks(*sinks)
        self.line_length = line_length
        self._frame = 0
        self._targets: dict[int, tuple[float, float, float]] = {}
        for name in ("v", "w"):
            for src, color in (("cmd", (0, 160, 0)), ("recorded", (140, 140, 140)), ("actual", (220, 50, 50))):
                self.stream.log(f"plots/{name}/{src}", rr.SeriesLines(colors=[color], names=[f"{name} {src}"]), static=True)

    def set_time(self, stamp: float) -> None:
        self.stream.set_time(TIMELINE, timestamp=stamp)
        self.stream.set_time("frame", sequence=self._frame)

    def log_frame(self, frame: Any) -> None:
        """One ReplayFrame (rowbag.replay) with RowResult.debug filled."""
        res = frame.result
        self.set_time(res.stamp)
        self._frame += 1
        log = self.stream.log
        xyz = np.asarray(frame.cloud.xyz, np.float32)
        if xyz.shape[0] > MAX_RAW_POINTS:
            xyz = xyz[:: math.ceil(xyz.shape[0] / MAX_RAW_POINTS)]
        m = frame.sensor_to_base
        log("world/raw_points", rr.Points3D(xyz @ m[:3, :3].T.astype(np.float32) + m[:3, 3].astype(np.float32),
                                            colors=[(150, 150, 150)], radii=0.01))
        dbg = res.row.debug
        if dbg is not None and dbg.kept_points is not None:
            log("world/kept_points", rr.Points3D(dbg.kept_points, colors=[(40, 200, 40)], radii=0.02))
        if dbg is not None and dbg.grid is not None:
            log("world/grid", rr.Points3D(grid_cells(dbg.grid, dbg.grid_origin, dbg.grid_resolution),
                                          colors=[(90, 90, 200)], radii=dbg.grid_resolution / 2))
        for name, attr in (("rows/left", "left"), ("rows/right", "right"), ("lanes/left", "lane_left"), ("lanes/right", "lane_right")):
            line = getattr(res.row, attr)
            if line is None:
                log(f"world/{name}", rr.Clear(recursive=False))
            else:
                strip = np.column_stack([line_points(line, self.line_length), np.zeros(2)])
                log(f"world/{name}", rr.LineStrips3D([strip], colors=[_LINE_COLORS[name]], radii=0.02))
        obs = np.asarray(res.row.obstacles, np.float32).reshape(-1, 2)
        log("world/obstacles", rr.Points3D(np.column_stack([obs, np.zeros(len(obs), np.float32)]),
                                           colors=[(255, 0, 0)], radii=0.06))
        pred = np.asarray(res.control.predicted, np.float32).reshape(-1, 3)
        log("world/nmpc/predicted", rr.LineStrips3D([np.column_stack([pred[:, :2], np.zeros(len(pred))])],
                                                     colors=[(255, 220, 0)], radii=0.02))
        self._log_targets(frame.rgbd_events + list(res.events), frame.pose)
        for q, i in (("v", 0), ("w", 1)):
            cmd = (res.command.v, res.command.w)[i]
            for src, value in (("cmd", cmd), ("recorded", frame.rec_cmd[i]), ("actual", frame.odom_twist[i])):
                if math.isfinite(value):
                    log(f"plots/{q}/{src}", rr.Scalars(float(value)))
        for stage, ms in sorted((res.timings_ms or {}).items()):
            log(f"timings/{stage}", rr.Scalars(float(ms)))

    def _log_targets(self, events: list[Any], pose: Pose2D | None) -> None:
        for ev in events:
            self.stream.log("events", rr.TextLog(f"{ev.kind} {dict(ev.data)}", level="INFO"))
            tid, pos = target_of(ev)
            if tid is not None and pos is not None:
                self._targets[tid] = pos
        if not self._targets or pose is None:
            return
        ids = sorted(self._targets)
        odom_xy = np.array([self._targets[i][:2] for i in ids], float)
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        rel = odom_xy - (pose.x, pose.y)
        rover = np.column_stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], np.zeros(len(ids))])
        self.stream.log("world/targets", rr.Points3D(rover, colors=[(255, 140, 0)], radii=0.15,
                                                     labels=[f"target {i}" for i in ids]))

    def log_gps(self, t_abs: np.ndarray, en: np.ndarray, zone_label: str) -> None:
        """The GPS track in UTM as a growing line, relative to the first fix."""
        if len(en) == 0:
            return
        rel = np.column_stack([en - en[0], np.zeros(len(en))]).astype(np.float32)
        self.stream.log("gps/utm_track", rr.TextDocument(f"UTM {zone_label}, origin E {en[0, 0]:.2f} N {en[0, 1]:.2f}"), static=True)
        step = max(1, len(en) // 500)  # at most ~500 updates of the line
        for k in range(step, len(en) + step, step):
            k = min(k, len(en))
            self.stream.set_time(TIMELINE, timestamp=float(t_abs[k - 1]))
            self.stream.log("gps/utm_track", rr.LineStrips3D([rel[:k]], colors=[(255, 0, 255)], radii=0.03))

    def close(self) -> None:
        self.stream.flush()
        self.stream.disconnect()


def grid_cells(grid: np.ndarray, origin: tuple[float, float], resolution: float) -> np.ndarray:
    """Rover-frame centres (z = 0) of the occupied cells; row i ↔ x, column j ↔ y."""
    i, j = np.nonzero(grid)
    x = origin[0] + (i + 0.5) * resolution
    y = origin[1] + (j + 0.5) * resolution
    return np.column_stack([x, y, np.zeros_like(x)]).astype(np.float32)


def viz_bag(path: Path, out: Path | None, cfg: Any, *, start: float | None = None, end: float | None = None,
            spawn: bool = False, progress: bool = True) -> int:
    """Write the Rerun recording of ``path``; returns the number of frames logged."""
    from rowbag.errors import InputError
    from rowbag.evaluate import gps_track
    from rowbag.geo import latlon_to_utm, zone_for
    from rowbag.io.decode import navsatfix_to_fix
    from rowbag.io.reader import open_bag
    from rowbag.replay import FrameBoundaryInterrupts, ProgressBar, Replayer

    if out is None and not spawn:
        raise InputError("give -o FILE.rrd and/or --spawn")
    rec = RerunRecorder(Path(path).name, out, spawn, line_length=cfg.rows.max_range)
    n = 0
    # Ctrl-C stops between frames, as in replay (raised inside an NMPC solve, casadi swallows it)
    with FrameBoundaryInterrupts() as interrupts, open_bag(path) as bag:
        rep = Replayer(bag, cfg, start=start, end=end, debug=True)
        interrupts.check()
        with ProgressBar(progress, rep.expected_frames, Path(path).name) as advance:
            for fr in rep.frames():
                rec.log_frame(fr)
                n += 1
                advance()
                interrupts.check()
        if rep.roles.gps:
            fixes = []
            for bm in bag.messages(topics=[rep.roles.gps], start=start, end=end):
                try:
                    fixes.append(navsatfix_to_fix(bm.msg))
                except (ValueError, AttributeError, TypeError) as exc:  # counted, as in evaluate
                    bag.warnings.warn(f"decode:{bm.topic}", f"{bm.topic}: skipped an undecodable NavSatFix ({exc})")
            track = gps_track(fixes, 0.0, cfg.evaluate.min_fix_status, cfg.evaluate.max_fix_sigma)  # t: absolute stamps
            if track.t.size:
                zone = zone_for(float(track.lat[0]), float(track.lon[0]))
                rec.log_gps(track.t, latlon_to_utm(track.lat, track.lon, zone), zone.label)
    rec.close()
    return n
