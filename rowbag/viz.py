"""``rowbag viz``: a Rerun recording of the replay (like the thesis' Fig. 5.2), on the bag's time
line (``bag_time``, absolute stamps) plus a ``frame`` sequence.

Entity paths (world/ in the rover frame, base_link):
  world/raw_points, world/kept_points, world/grid, world/rows/{left,right},
  world/lanes/{left,right}, world/obstacles, world/nmpc/predicted, world/targets,
  odom/trajectory (the odometry path, static) and odom/rover (one point per odometry message),
  gps/utm_track (UTM metres relative to the first fix, static) and gps/utm_fix (one point per fix),
  gps/map/track and gps/map/fix (the same on a map, WGS84), camera/rgb (colour images, at most
  one per IMAGE_PERIOD_S), plots/v/{cmd,recorded,actual}, plots/w/{cmd,recorded,actual},
  timings/<stage>, events (TextLog).

The file carries a blueprint (``blueprint``): the rover-frame 3-D view, the camera, the odometry
trajectory, the GPS map and UTM track, and the v / ω / timing series.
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
IMAGE_PERIOD_S = 0.5  # s; at most one colour image per this period (JPEG, file size)
_LINE_COLORS = {"rows/left": (30, 100, 255), "rows/right": (255, 80, 30),
                "lanes/left": (100, 200, 255), "lanes/right": (255, 180, 80)}


def recording_id(bag_name: str) -> str:
    """Deterministic recording id derived from the bag name."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"rowbag:{bag_name}"))


class RerunRecorder:
    """Thin wrapper over one ``rr.RecordingStream``."""

    def __init__(self, bag_name: str, path: Path | None = None, spawn: bool = False, line_length: float = 5.0,
                 camera: bool = False) -> None:
        self.stream = rr.RecordingStream("rowbag", recording_id=recording_id(bag_name))
        if spawn:
            rr.spawn(connect=False)  # start a viewer, then stream to it (and to the file) via sinks
        sinks: list[Any] = []
        if spawn:
            sinks.append(rr.GrpcSink())
        if path is not None:
            sinks.append(rr.FileSink(str(path)))
        self.stream.set_sinks(*sinks, default_blueprint=blueprint(camera))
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

    def log_gps(self, t_abs: np.ndarray, en: np.ndarray, zone_label: str, latlon: np.ndarray | None = None) -> None:
        """The GPS track: the whole line once (static, UTM relative to the first fix, and on the
        map) and each fix once, at its stamp."""
        if len(en) == 0:
            return
        rel = (en - en[0]).astype(np.float32)
        self.stream.log("gps/utm_track", rr.TextDocument(f"UTM {zone_label}, origin E {en[0, 0]:.2f} N {en[0, 1]:.2f}"), static=True)
        self.stream.log("gps/utm_track", rr.LineStrips2D([rel], colors=[(255, 0, 255)], radii=0.03), static=True)
        times = [rr.TimeColumn(TIMELINE, timestamp=np.asarray(t_abs, float))]
        self.stream.send_columns("gps/utm_fix", indexes=times, columns=rr.Points2D.columns(positions=rel))
        if latlon is not None:
            self.stream.log("gps/map/track", rr.GeoLineStrings(lat_lon=[latlon], colors=[(255, 0, 255)], radii=rr.Radius.ui_points(2.0)), static=True)
            self.stream.send_columns("gps/map/fix", indexes=times, columns=rr.GeoPoints.columns(positions=latlon))

    def log_odometry(self, t_abs: np.ndarray, xy: np.ndarray) -> None:
        """The odometry trajectory (odometry frame): the whole path once, the rover once per message."""
        if len(xy) == 0:
            return
        pts = np.column_stack([xy, np.zeros(len(xy))]).astype(np.float32)
        self.stream.log("odom/trajectory", rr.LineStrips3D([pts], colors=[(0, 180, 255)], radii=0.02), static=True)
        self.stream.send_columns("odom/rover", indexes=[rr.TimeColumn(TIMELINE, timestamp=np.asarray(t_abs, float))],
                                 columns=rr.Points3D.columns(positions=pts))

    def log_image(self, stamp: float, rgb: np.ndarray) -> None:
        self.stream.set_time(TIMELINE, timestamp=stamp)
        self.stream.log("camera/rgb", rr.Image(np.ascontiguousarray(rgb), color_model="RGB").compress(jpeg_quality=75))

    def close(self) -> None:
        self.stream.flush()
        self.stream.disconnect()


def blueprint(camera: bool) -> Any:
    """The viewer layout: the rover-frame 3-D view, camera and odometry beside it, the GPS map and
    UTM track, and the time series."""
    import rerun.blueprint as rrb

    left = [rrb.Spatial3DView(origin="world", name="Rover frame (base_link)")]
    bottom = ([rrb.Spatial2DView(origin="camera", name="Camera")] if camera else []) + [
        rrb.Spatial3DView(origin="odom", name="Odometry trajectory")]
    right = [rrb.MapView(origin="gps/map", name="GPS map"), rrb.Spatial2DView(origin="gps", contents=["gps/utm_track", "gps/utm_fix"], name="GPS (UTM)"),
             rrb.TimeSeriesView(origin="plots/v", name="v [m/s]"), rrb.TimeSeriesView(origin="plots/w", name="ω [rad/s]"),
             rrb.TimeSeriesView(origin="timings", name="timings [ms]")]
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*left, rrb.Horizontal(*bottom), row_shares=[2, 1]),
                                        rrb.Vertical(*right), column_shares=[3, 2]), collapse_panels=False)


def grid_cells(grid: np.ndarray, origin: tuple[float, float], resolution: float) -> np.ndarray:
    """Rover-frame centres (z = 0) of the occupied cells; row i ↔ x, column j ↔ y."""
    i, j = np.nonzero(grid)
    x = origin[0] + (i + 0.5) * resolution
    y = origin[1] + (j + 0.5) * resolution
    return np.column_stack([x, y, np.zeros_like(x)]).astype(np.float32)


def log_side_topics(bag: Any, roles: Any, rec: RerunRecorder, cfg: Any, start: float | None, end: float | None) -> None:
    """GPS, odometry and colour images of the bag, each message once (undecodable ones are
    counted warnings, as in evaluate)."""
    from rowbag.evaluate import gps_track
    from rowbag.geo import latlon_to_utm, zone_for
    from rowbag.io.decode import navsatfix_to_fix, odometry_to_odom
    from rowbag.role_messages import decode_role_message

    wanted = [t for t in (roles.gps, roles.odom, roles.rgb) if t]
    if not wanted:
        return
    fixes, odom, last_image = [], [], -math.inf
    for bm in bag.messages(topics=wanted, start=start, end=end):
        try:
            if bm.topic == roles.gps:
                fixes.append(navsatfix_to_fix(bm.msg))
            elif bm.topic == roles.odom:
                o = odometry_to_odom(bm.msg)
                odom.append((o.stamp, o.pose.x, o.pose.y))
            elif bm.log_time - last_image >= IMAGE_PERIOD_S:
                img = decode_role_message(roles, bm.topic, bag.topics[bm.topic].msgtype, bm.msg, bm.log_time)
                rec.log_image(img.stamp, img.rgb)
                last_image = bm.log_time
        except (ValueError, AttributeError, TypeError) as exc:
            bag.warnings.warn(f"decode:{bm.topic}", f"{bm.topic}: skipped an undecodable message ({exc})")
    track = gps_track(fixes, 0.0, cfg.evaluate.min_fix_status, cfg.evaluate.max_fix_sigma)  # t: absolute stamps
    if track.t.size:
        zone = zone_for(float(track.lat[0]), float(track.lon[0]))
        rec.log_gps(track.t, latlon_to_utm(track.lat, track.lon, zone), zone.label, np.column_stack([track.lat, track.lon]))
    if odom:
        a = np.array(sorted(odom), float)
        rec.log_odometry(a[:, 0], a[:, 1:3])


def viz_bag(path: Path, out: Path | None, cfg: Any, *, start: float | None = None, end: float | None = None,
            spawn: bool = False, progress: bool = True) -> int:
    """Write the Rerun recording of ``path``; returns the number of frames logged."""
    from rowbag.errors import InputError
    from rowbag.io.reader import open_bag
    from rowbag.replay import FrameBoundaryInterrupts, ProgressBar, Replayer

    if out is None and not spawn:
        raise InputError("give -o FILE.rrd and/or --spawn")
    n = 0
    # Ctrl-C stops between frames, as in replay (raised inside an NMPC solve, casadi swallows it)
    with FrameBoundaryInterrupts() as interrupts, open_bag(path) as bag:
        rep = Replayer(bag, cfg, start=start, end=end, debug=True)
        interrupts.check()
        rec = RerunRecorder(Path(path).name, out, spawn, line_length=cfg.rows.max_range, camera=bool(rep.roles.rgb))
        with ProgressBar(progress, rep.expected_frames, Path(path).name) as advance:
            for fr in rep.frames():
                rec.log_frame(fr)
                n += 1
                advance()
                interrupts.check()
        log_side_topics(bag, rep.roles, rec, cfg, start, end)
    rec.close()
    return n
