"""``rowbag replay``: stream a bag through rows → NMPC → mission in open loop.

One pass over the bag in log-time order; nothing grows with the bag's length except the few
scalars per frame kept for summary.json. Per message:

- odometry → ``Navigator.on_odometry``; start / cancel topics → ``on_start`` / ``on_cancel``;
- ``/tf``, ``/tf_static`` → the TF tree (the sensor → base_link transform of each cloud);
- a PointCloud2 → ``on_cloud``; without a PointCloud2 topic, each depth image (with the latest
  CameraInfo) is back-projected into a cloud (rowbag.perceive.depth);
- an RGB image and a depth image within ``RGBD_SYNC_S`` of each other → ``on_rgbd`` (targets).

Recorded ``cmd_vel`` and the odometry twist are aligned to each frame by zero-order hold on log
time: the latest message received before the cloud, if at most ``evaluate.max_align_gap`` old.

Pipelined (``replay.pipeline``, rowbag.replay_prefetch): worker processes read, decode and
reduce the chunks of an indexed MCAP bag ahead of this loop, which then does only the stateful
work; the outputs are byte-identical to the serial replay.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rowbag.config import Config
from rowbag.errors import InputError
from rowbag.role_messages import decode_role_message, malformed_warning, scaled
from rowbag.types import CameraIntrinsics, Cloud, ColorImage, DepthImage, MissionEvent, Pose2D

RGBD_SYNC_S = 0.02  # s; RGB and depth frames this close in stamp form a pair (< half a 30 Hz period)
DEPTH_STRIDE = 2  # pixel stride when a depth image becomes the cloud (5 cm voxels need no more)

_CMD_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")


@dataclass
class ReplayFrame:
    """One replayed cloud frame with what the rover actually did at that time."""

    result: Any  # rowbag.pipeline.FrameResult
    log_time: float
    rec_cmd: tuple[float, float]  # recorded cmd_vel (v, w), NaN when none within the gap
    odom_twist: tuple[float, float]  # odometry (v, w), NaN when none within the gap
    pose: Pose2D | None  # latest odometry pose
    cloud: Cloud  # with ``finite_clouds=False`` xyz only, non-finite points kept (see Replayer)
    sensor_to_base: np.ndarray
    rgbd_events: list[MissionEvent] = field(default_factory=list)  # target events since the last frame


@dataclass
class _Held:
    """The latest value of a stream, with its log time."""

    value: Any = None
    log_time: float = -math.inf

    def get(self, now: float, max_gap: float) -> Any:
        return self.value if now - self.log_time <= max_gap else None


class _ReplayRows:
    """Wraps a RowDetector for the navigator: ``debug`` fills RowResult.debug on every call (for
    the Rerun view); a cloud whose steps 1-6 a prefetch worker did is queued with
    ``use(reduced)`` before ``Navigator.on_cloud`` and finished by ``detect_reduced``."""

    def __init__(self, inner: Any, debug: bool = False) -> None:
        self.inner = inner
        self.debug = debug
        self._reduced: Any = None

    def use(self, reduced: Any) -> None:
        self._reduced = reduced

    def detect(self, xyz_sensor: np.ndarray, sensor_to_base: np.ndarray, stamp: float, debug: bool = False,
               motion: Any = None, rgb: np.ndarray | None = None, attitude: tuple[float, float] | None = None) -> Any:
        debug = debug or self.debug
        reduced, self._reduced = self._reduced, None
        if reduced is None:
            return self.inner.detect(xyz_sensor, sensor_to_base, stamp, debug=debug, motion=motion, rgb=rgb,
                                     attitude=attitude)
        return self.inner.detect_reduced(reduced, sensor_to_base, stamp, debug=debug, motion=motion, attitude=attitude)

    def reset(self) -> None:
        self._reduced = None
        self.inner.reset()


def idle_cpus(interval: float = 0.1) -> float | None:
    """CPUs idle over the next ``interval`` seconds (Linux ``/proc/stat``); None where unknown."""

    def sample() -> tuple[int, int]:
        with open("/proc/stat") as f:
            ticks = [int(v) for v in f.readline().split()[1:9]]  # user nice system idle iowait irq softirq steal
        return ticks[3] + ticks[4], sum(ticks)

    try:
        idle0, total0 = sample()
        time.sleep(interval)
        idle1, total1 = sample()
    except (OSError, ValueError, IndexError):
        return None
    if total1 <= total0:
        return None
    return (os.cpu_count() or 1) * (idle1 - idle0) / (total1 - total0)


def no_cloud_message(path: Path, bag: Any) -> str:
    from rowbag.io.reader import topic_list

    return (f"{path}: no point cloud to replay (needs a sensor_msgs/PointCloud2 topic, or a depth image "
            f"with sensor_msgs/CameraInfo); the bag has: {topic_list(bag.topics)}")


class Replayer:
    """Iterates the frames of one bag (``with Replayer(bag, cfg) as rep: for frame in rep.frames(): ...``).

    ``finite_clouds`` (default: ``debug``) decodes each PointCloud2 fully (finite points, rgb,
    intensity); otherwise the cloud handed to the navigator is a zero-copy x, y, z view that may
    hold NaN / inf points, which the row detector's crop drops (rowbag.perceive.reduce) — the
    same row results, without the finiteness pass, the gather copy and the colour unpacking.

    ``pipeline`` (default ``cfg.replay.pipeline``: "auto" | "on" | "off", or True / False):
    prefetch worker processes (rowbag.replay_prefetch); only for indexed MCAP bags with a
    PointCloud2 topic, without ``debug``, ``finite_clouds`` or an injected navigator. A
    pipelined frame's ``cloud`` holds no points (its steps 1-6 ran in a worker) and its
    ``timings_ms`` "rows" / "total" include the worker's share. The workers are started here
    (they boot while the NMPC is built); ``close()`` (or the context manager) stops them.
    """

    def __init__(self, bag: Any, cfg: Config, *, start: float | None = None, end: float | None = None,
                 debug: bool = False, navigator: Any = None, finite_clouds: bool | None = None,
                 pipeline: bool | str | None = None) -> None:
        from rowbag.io.roles import detect_roles
        from rowbag.io.stamps import StampGuard
        from rowbag.io.tf import TfTree

        self.bag = bag
        self.cfg = cfg
        self.start, self.end = start, end
        self.roles = detect_roles(bag.topics, cfg.topics)
        self.use_depth_cloud = not self.roles.cloud
        if self.use_depth_cloud and not (self.roles.depth and self.roles.camera_info):
            raise InputError(no_cloud_message(bag.path, bag))
        self.finite_clouds = debug if finite_clouds is None else finite_clouds
        self.tf = TfTree()
        self._stamps = StampGuard(cfg.frames.max_stamp_offset, bag.warnings.warn)
        self._static_tf = self._load_static_tf()
        self.prefetcher: Any = None  # rowbag.replay_prefetch.ChunkPrefetcher when pipelined
        self.prefetch_misses = 0  # pipelined clouds the main process had to reduce itself
        self._rows: _ReplayRows | None = None
        if navigator is None:
            from rowbag.perceive.rows import RowDetector

            self._rows = _ReplayRows(RowDetector(cfg.rows), debug=debug)
            if not debug and self._pipelined(pipeline):  # debug frames need the points
                self.prefetcher = self._start_prefetch()  # the workers boot while the NMPC is built
            try:
                navigator = self._navigator(self._rows)
            except BaseException:  # a bad config, Ctrl-C: no worker outlives the failure
                self.close(wait=False)
                raise
        self.nav = navigator
        self._paired: tuple[float, float] = (math.nan, math.nan)  # stamps of the last RGB-D pair used
        self.cloud_source = "depth" if self.use_depth_cloud else "pointcloud2"

    def _navigator(self, rows: Any) -> Any:
        from rowbag.control.nmpc import NmpcController
        from rowbag.pipeline import Navigator

        nmpc = NmpcController(self.cfg.nmpc, compiled=self._nmpc_compiled())
        nmpc.warm_up(full=False)  # the NLPs of a first start; re-solve and backup NLPs when first needed
        return Navigator(self.cfg, wait_for_start=bool(self.roles.start) or self.cfg.mission.start_on_topic,
                         row_detector=rows, nmpc=nmpc)

    @property
    def topics(self) -> list[str]:
        r = self.roles
        names = [r.cloud, r.depth, r.camera_info, r.rgb, r.odom, r.cmd_vel, r.tf, r.start, r.cancel]
        return sorted({n for n in names if n})

    def _nmpc_compiled(self) -> str:
        """``replay.nmpc_compile`` for NmpcController: auto compiles (in the background) only for
        bags of at least ``nmpc_compile_min_frames`` frames, and otherwise uses what is cached."""
        mode = self.cfg.replay.nmpc_compile
        if mode == "auto":
            return "on" if self.expected_frames >= self.cfg.replay.nmpc_compile_min_frames else "cached"
        return mode

    @property
    def expected_frames(self) -> int:
        topic = self.roles.depth if self.use_depth_cloud else self.roles.cloud
        return self.bag.topics[topic].count

    @property
    def pipelined(self) -> bool:
        return self.prefetcher is not None

    def _load_static_tf(self) -> list[Any]:
        from rowbag.io.decode import tf_to_transforms

        if not self.roles.tf_static:
            return []
        static = []
        for bm in self.bag.messages(topics=[self.roles.tf_static]):
            for tr in tf_to_transforms(bm.msg, static=True):
                self.tf.add(tr)
                static.append(tr)
        return static

    # ------------------------------------------------------------------------------ pipelining
    def _pipelined(self, requested: bool | str | None) -> bool:
        """Whether to prefetch: the requested mode, where the bag allows it ("auto": by size)."""
        from rowbag.io.reader import McapBag

        mode = self.cfg.replay.pipeline if requested is None else requested
        mode = {True: "on", False: "off"}.get(mode, mode)  # type: ignore[call-overload]
        if mode not in ("auto", "on", "off"):
            raise InputError(f"replay pipeline must be auto, on or off, got {mode!r}")
        possible = (isinstance(self.bag, McapBag) and self.bag.indexed and not self.use_depth_cloud
                    and not self.finite_clouds and self.cfg.replay.workers > 0)
        if mode == "off" or not possible:
            return False
        if mode == "on":
            return True
        rc = self.cfg.replay
        if (os.cpu_count() or 1) < 2 or sum(ci.uncompressed_size for ci in self._chunk_plan.chunks) / 1e6 < rc.pipeline_min_mb:
            return False
        idle = idle_cpus() if rc.pipeline_min_idle_cpus > 0 else None
        return idle is None or idle >= rc.pipeline_min_idle_cpus

    @functools.cached_property
    def _chunk_plan(self) -> Any:
        """The chunks ``frames()`` reads (rowbag.io.reader.ChunkPlan; indexed MCAP bags only)."""
        return self.bag.chunk_plan(self.topics, self.start, self.end)

    def _start_prefetch(self) -> Any:
        from rowbag.replay_prefetch import ChunkPrefetcher, PrefetchSpec

        spec = PrefetchSpec(str(self.bag.path), self.cfg, self.roles, self._chunk_plan, tuple(self._static_tf))
        return ChunkPrefetcher(spec, self.cfg.replay.workers, self.cfg.replay.prefetch_chunks, local_bag=self.bag)

    def close(self, wait: bool = True) -> None:
        """Stop the prefetch workers (no-op for a serial replay)."""
        if self.prefetcher is not None:
            self.prefetcher.close(wait=wait)

    def __enter__(self) -> Replayer:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: Any) -> None:
        self.close(wait=exc_type is None)

    # ---------------------------------------------------------------------------------- frames
    def _values(self) -> Iterator[tuple[str, float, Any]]:
        """(topic, log time, rowbag value) of every usable message, in log-time order; skipped
        messages are counted in ``bag.warnings`` (identically on both paths)."""
        warn = self.bag.warnings.warn
        if self.prefetcher is None:
            for bm in self.bag.messages(topics=self.topics, start=self.start, end=self.end):
                try:
                    value = decode_role_message(self.roles, bm.topic, bm.msgtype, bm.msg, bm.log_time, self.finite_clouds)
                except ValueError as exc:  # a malformed message: counted, the replay goes on
                    warn(*malformed_warning(bm.topic, exc))
                    continue
                yield bm.topic, bm.log_time, value
            return
        seen = dict.fromkeys(self.topics, 0)
        for m in self.prefetcher.messages(warn):
            seen[m.topic] += 1
            for key, message in m.warnings:
                warn(key, message)
            if m.ok:
                yield m.topic, m.log_time, m.value
        self.bag.check_counts(seen, self.start, self.end)

    def frames(self) -> Iterator[ReplayFrame]:
        from rowbag.perceive.depth import depth_to_points

        r, nav, gap = self.roles, self.nav, self.cfg.evaluate.max_align_gap
        warn = self.bag.warnings.warn
        cmd, odom = _Held(), _Held()
        intr: CameraIntrinsics | None = None
        rgb: ColorImage | None = None
        depth: DepthImage | None = None
        pending: list[MissionEvent] = []
        pose: Pose2D | None = None
        for topic, now, value in self._values():
            if topic in (r.odom, r.cloud, r.depth, r.rgb) and value is not None:
                value = self._restamp(topic, value, now)
            if topic == r.odom:
                nav.on_odometry(value)
                odom.value, odom.log_time, pose = value, now, value.pose
            elif topic == r.cmd_vel:
                cmd.value, cmd.log_time = value, now
            elif topic == r.tf:
                for tr in value:
                    self.tf.add(tr)
            elif topic == r.start:
                nav.on_start(now)
            elif topic == r.cancel:
                nav.on_cancel(now)
            elif topic == r.camera_info:
                intr = value
            elif topic == r.rgb:
                rgb = value
                pending += self._rgbd(rgb, depth, intr)
            elif topic == r.depth:
                depth = value
                pending += self._rgbd(rgb, depth, intr)
                if self.use_depth_cloud:
                    if intr is None:
                        warn("replay:no_camera_info", "depth image before any CameraInfo: frame skipped")
                        continue
                    xyz = depth_to_points(depth, intr, stride=DEPTH_STRIDE)
                    yield self._frame(Cloud(depth.stamp, depth.frame_id or intr.frame_id, xyz), now, cmd, odom, pose, pending, gap)
                    pending = []
            elif topic == r.cloud:
                yield self._frame(value, now, cmd, odom, pose, pending, gap)
                pending = []

    def _restamp(self, topic: str, value: Any, now: float) -> Any:
        """``value`` on the time line rowbag.io.stamps chooses (its header stamp or its log time)."""
        t = self._stamps(topic, value.stamp, now)
        return value if t == value.stamp else dataclasses.replace(value, stamp=t)

    def _rgbd(self, rgb: ColorImage | None, depth: DepthImage | None, intr: CameraIntrinsics | None) -> list[MissionEvent]:
        if rgb is None or depth is None or intr is None or abs(rgb.stamp - depth.stamp) > RGBD_SYNC_S:
            return []
        if rgb.stamp == self._paired[0] or depth.stamp == self._paired[1]:
            return []  # each image is used in one pair only
        self._paired = (rgb.stamp, depth.stamp)
        cam_to_base = self._sensor_to_base(depth.frame_id or intr.frame_id, depth.stamp)
        events = self.nav.on_rgbd(rgb, depth, intr, cam_to_base)
        return list(events)

    def _sensor_to_base(self, frame_id: str, stamp: float) -> np.ndarray:
        from rowbag.io.tf import fallback_sensor_to_base

        frames = self.cfg.frames
        m = self.tf.lookup(frames.base_frame, frame_id, stamp)
        if m is not None:
            return m
        self.bag.warnings.warn(f"tf:{frame_id}", f"frame '{frame_id}' is not connected to {frames.base_frame} by the "
                               f"bag's TF; using the configured mounting frames.sensor_translation "
                               f"{list(frames.sensor_translation)}, frames.sensor_rpy {list(frames.sensor_rpy)}")
        return fallback_sensor_to_base(frames)

    def _frame(self, value: Any, now: float, cmd: _Held, odom: _Held, pose: Pose2D | None,
               pending: list[MissionEvent], gap: float) -> ReplayFrame:
        s2b = self._sensor_to_base(value.frame_id, value.stamp)  # a re-read cloud has the same frame and stamp
        if not isinstance(value, Cloud):  # a PrefetchedCloud (pipelined replay: self._rows is set)
            if value.reduced is not None and np.array_equal(s2b, value.sensor_to_base):
                cloud = Cloud(value.stamp, value.frame_id, np.zeros((0, 3), np.float32))
                self._rows.use(value.reduced)  # type: ignore[union-attr]
                result = self.nav.on_cloud(cloud, s2b)
                worker_ms = sum(value.reduced.step_ms.values())
                result.timings_ms["rows"] += worker_ms
                result.timings_ms["total"] += worker_ms
                return self._record(result, cloud, s2b, now, cmd, odom, pose, pending, gap)
            self.prefetch_misses += 1  # the worker guessed another transform: detect here
            value = dataclasses.replace(self._reread(value), stamp=value.stamp)
        cloud = scaled(value, self.cfg.frames.cloud_scale)
        result = self.nav.on_cloud(cloud, s2b)
        return self._record(result, cloud, s2b, now, cmd, odom, pose, pending, gap)

    def _reread(self, item: Any) -> Cloud:
        """The cloud of a prefetched frame, read again (pipelined replays never use finite_clouds)."""
        from rowbag.io.decode import pointcloud2_to_xyz_cloud
        from rowbag.replay_prefetch import reread_cloud

        return pointcloud2_to_xyz_cloud(reread_cloud(self.bag, self._chunk_plan, item))

    @staticmethod
    def _record(result: Any, cloud: Cloud, s2b: np.ndarray, now: float, cmd: _Held, odom: _Held, pose: Pose2D | None,
                pending: list[MissionEvent], gap: float) -> ReplayFrame:
        c, o = cmd.get(now, gap), odom.get(now, gap)
        return ReplayFrame(
            result=result, log_time=now,
            rec_cmd=(c.v, c.w) if c is not None else (math.nan, math.nan),
            odom_twist=(o.v, o.w) if o is not None else (math.nan, math.nan),
            pose=pose, cloud=cloud, sensor_to_base=s2b, rgbd_events=list(pending),
        )


def replay_bag(path: Path, outdir: Path, cfg: Config, *, start: float | None = None, end: float | None = None,
               timings: bool = True, mcap: bool = True, progress: bool = True,
               pipeline: bool | str | None = None) -> Summary:
    """Replay one bag into ``outdir`` (frames.csv, events.jsonl, summary.json, replay.mcap),
    written beside it and moved into place only when complete (rowbag.fleet.atomic): a failed
    or interrupted replay leaves no ``outdir``. ``pipeline``: see ``Replayer`` (default
    ``cfg.replay.pipeline``); the outputs are the same."""
    from rowbag.fleet.atomic import staged_output

    with staged_output(Path(outdir)) as work:
        return _replay_into(Path(path), work, cfg, start=start, end=end, timings=timings, mcap=mcap,
                            progress=progress, pipeline=pipeline)


class Summary(dict):  # type: ignore[type-arg]
    """The summary.json document of one replay (a dict, schemas/summary.schema.json)."""

    @property
    def frames(self) -> int:
        return int(self["frames"])

    @property
    def config_hash(self) -> str:
        return str(self["config_hash"])

    @property
    def bag_sha256(self) -> str:
        return str(self["bag"]["sha256"])


def _replay_into(path: Path, outdir: Path, cfg: Config, *, start: float | None, end: float | None,
                 timings: bool, mcap: bool, progress: bool, pipeline: bool | str | None) -> Summary:
    from rowbag.identity import bag_sha256, bag_size
    from rowbag.io.reader import open_bag
    from rowbag.outputs.events_jsonl import EventsJsonlWriter
    from rowbag.outputs.frames_csv import FramesCsvWriter, frame_record
    from rowbag.outputs.replay_mcap import ReplayMcapWriter
    from rowbag.outputs.summary import SummaryAccumulator, build_summary, write_json

    # Ctrl-C is deferred to frame boundaries from here on, setup included (a Ctrl-C 1 s into the
    # setup was lost before; raised inside an NMPC solve, casadi swallows it)
    with FrameBoundaryInterrupts() as interrupts, open_bag(path) as bag, \
            Replayer(bag, cfg, start=start, end=end, pipeline=pipeline) as rep:
        interrupts.check()  # one during the setup
        wall0 = time.perf_counter()  # throughput excludes imports and building the NMPC
        t0 = bag.start_time
        acc = SummaryAccumulator()
        with FramesCsvWriter(outdir / "frames.csv", timings=timings) as fw, \
                EventsJsonlWriter(outdir / "events.jsonl") as ew, \
                (ReplayMcapWriter(outdir / "replay.mcap", cfg.frames.base_frame, line_length=cfg.rows.max_range)
                 if mcap else _NullWriter()) as mw, \
                ProgressBar(progress, rep.expected_frames, Path(path).name) as advance:
            for fr in rep.frames():
                rec = frame_record(fr.result, t0, fr.rec_cmd, fr.odom_twist)
                fw.write(rec)
                acc.add(rec, fr.result.timings_ms)
                events = sorted(fr.rgbd_events + list(fr.result.events), key=lambda e: e.stamp)
                for ev in events:
                    ew.write(ev, t0)
                mw.write_frame(fr.result, fr.log_time, events, fr.pose, fr.sensor_to_base, fr.cloud.frame_id)
                advance()
                interrupts.check()
        replayed = _replayed_duration(bag, start, end)
        never = None if getattr(rep.nav, "waits_for_start_topic", True) else acc.never_started()
        if never:  # waiting for a start topic is the user's choice; waiting for trusted rows is not
            bag.warnings.warn("mission: never started", never)
        warnings = dict(bag.warnings.counts)
        warnings.update({f"pipeline: {k}": v for k, v in getattr(rep.nav, "warnings", {}).items()})
        summary = build_summary(
            acc,
            bag={"name": Path(path).name, "sha256": bag_sha256(path), "size_bytes": bag_size(path),
                 "format": bag.format, "start_time": bag.start_time,
                 "duration_s": bag.duration, "replayed_s": replayed, "cloud_source": rep.cloud_source, "integrity": bag.integrity,
                 "window": {"start_s": start, "end_s": end}},
            roles=dict(sorted(rep.roles.as_dict().items())),
            config_hash=cfg.hash(), events=ew.kinds, warnings=warnings, max_lag_s=cfg.evaluate.max_lag,
            min_lag_correlation=cfg.evaluate.lag_min_correlation,
            wall_s=time.perf_counter() - wall0, replayed_duration_s=replayed,
        )
    # execution facts, beside the wall-clock figures (outputs do not depend on them)
    pf = rep.prefetcher
    summary["timing"]["pipeline"] = {"workers": cfg.replay.workers if pf else 0,
                                     "clouds_redone_in_main": rep.prefetch_misses,
                                     "worker_cpu_s": round(pf.startup_cpu_s + pf.chunk_cpu_s, 3) if pf else 0.0,
                                     "worker_peak_rss_mb": round(pf.peak_rss_mb, 1) if pf else 0.0,
                                     "chunks_read_in_main": pf.chunks_read_in_main if pf else 0}
    if acc.frames == 0:
        raise InputError(f"{path}: no cloud frame could be replayed in the selected time range")
    write_json(outdir / "summary.json", summary)
    return Summary(summary)


def _replayed_duration(bag: Any, start: float | None, end: float | None) -> float:
    s = max(0.0, start or 0.0)
    e = min(bag.duration, end if end is not None else bag.duration)
    return max(0.0, e - s)


class FrameBoundaryInterrupts:
    """Ctrl-C during a replay stops it between two frames (KeyboardInterrupt from ``check()``).

    Raised at once, the KeyboardInterrupt may land inside an NMPC solve, where casadi catches
    it, reports an interrupted solve and the replay goes on with a failed frame. A second
    Ctrl-C raises at once. Only in the main thread, and only over Python's default handler (or
    the CLI's, rowbag.cli.Interrupts)."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None

    def __enter__(self) -> FrameBoundaryInterrupts:
        current = signal.getsignal(signal.SIGINT)
        if threading.current_thread() is threading.main_thread() and \
                (current is signal.default_int_handler or getattr(current, "rowbag_default", False)):
            self._previous = signal.signal(signal.SIGINT, self._on_sigint)
        return self

    def _on_sigint(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def check(self) -> None:
        if self.requested:
            raise KeyboardInterrupt

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


class _NullWriter:
    """ReplayMcapWriter's interface, writing nothing (``mcap=False``)."""

    def write_frame(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __enter__(self) -> _NullWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


class ProgressBar:
    """A rich progress bar on stderr (a no-op when disabled); yields an ``advance()`` callable."""

    def __init__(self, enabled: bool, total: int, name: str) -> None:
        self.enabled, self.total, self.name = enabled, total, name
        self._p: Any = None

    def __enter__(self) -> Callable[[], None]:
        if not self.enabled:
            return lambda: None
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self._p = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                           TimeRemainingColumn(), console=Console(stderr=True), transient=True)
        self._p.start()
        task = self._p.add_task(f"replay {self.name}", total=self.total or None)
        return lambda: self._p.advance(task)

    def __exit__(self, *exc: object) -> None:
        if self._p is not None:
            self._p.stop()
