"""The simulation run loop: world + rover + sensors + driver → one MCAP and a truth sidecar.

Time is event-driven on an integer-nanosecond clock: every sensor fires exactly at
``epoch + k / rate``, the rover is integrated between events (at most 1 / physics_rate apart), so
stamps are exact and the output is a pure function of the options (byte-identical reruns).

Topics (RealSense / Velodyne / Clearpath conventions):
  /camera/color/image_raw (rgb8, or .../compressed jpeg), /camera/aligned_depth_to_color/image_raw
  (16UC1 mm), /camera/color/camera_info, /camera/aligned_depth_to_color/camera_info,
  /camera/depth/color/points (xyz + rgb, optical frame), /velodyne_points or /ouster/points (xyz, intensity, ring),
  /gps/fix, /odometry/filtered (odom -> base_link), /cmd_vel (TwistStamped), /tf, /tf_static.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rowbag.config import Config, SimConfig
from rowbag.errors import ConfigError, InputError
from rowbag.io import messages as M
from rowbag.io.mcap_writer import McapWriter
from rowbag.o3d import o3d
from rowbag.sim.drivers import DRIVERS, Driver, RowbagDriver, ScriptedDriver
from rowbag.geometry import pose_matrix
from rowbag.sim.rover import ROVERS, Rover, body_attitude, footprint_points
from rowbag.sim.sensors import (
    BASE_FRAME,
    CAMERAS,
    GPS_FRAME,
    ODOM_FRAME,
    LIDARS,
    Gps,
    GpsFrame,
    Lidar,
    OdomFrame,
    RgbdCamera,
    SensorFrame,
    WheelImuOdometry,
    camera_transforms,
    gps_transform,
    lidar_transform,
    rgbd_to_cloud,
)
from rowbag.sim.world import World, build_world
from rowbag.types import Transform, Twist

SENSORS = ("d435", "d455", "vlp16", "os1")
IMAGE_MODES = ("cloud", "images", "both")
TRUTH_FORMAT = "rowbag-sim-truth"
TRUTH_VERSION = 1

TOPIC_RGB = "/camera/color/image_raw"
TOPIC_DEPTH = "/camera/aligned_depth_to_color/image_raw"
TOPIC_INFO = "/camera/color/camera_info"
TOPIC_DEPTH_INFO = "/camera/aligned_depth_to_color/camera_info"
TOPIC_CAMERA_CLOUD = "/camera/depth/color/points"
TOPIC_LIDAR = "/velodyne_points"
TOPIC_OUSTER = "/ouster/points"
TOPIC_GPS = "/gps/fix"
TOPIC_ODOM = "/odometry/filtered"
TOPIC_CMD = "/cmd_vel"


@dataclass(frozen=True)
class SimOptions:
    """The scenario (CLI flags); physical parameters are in ``Config.sim``."""

    world: str = "straight"
    vines: Path | None = None  # survey CSV for the riseholme world
    sensor: str = "d435"
    driver: str = "scripted"
    rover: str = "jackal"
    duration: float = 30.0  # s of simulated time
    seed: int = 0
    lane: int | None = None  # driven lane index (default: the middle lane)
    targets: int = 1  # orange fruit boxes beside the driven lane
    decoys: int = 0  # blue fruit boxes
    obstacles: int = 0  # boxes / person-sized cylinders on the lane centre
    offset: float = 0.0  # m, scripted driver's constant lateral offset (+ left)
    image_mode: str = "both"  # camera output: point cloud, images, or both
    decimation: int = 4  # RealSense decimation filter factor on the 640x360 aligned stream
    cloud_stride: int = 1  # further pixel stride for the point cloud
    sensor_rate: float | None = None  # Hz of the main sensor; default sim.camera_rate (lidar: sim.lidar_rate)
    compressed: bool = False  # colour as CompressedImage (jpeg) instead of raw rgb8

    def validate(self) -> None:
        checks = [
            (self.sensor in SENSORS, f"--sensor must be one of {', '.join(SENSORS)}"),
            (self.driver in DRIVERS, f"--driver must be one of {', '.join(DRIVERS)}"),
            (self.rover in ROVERS, f"--rover must be one of {', '.join(ROVERS)}"),
            (self.image_mode in IMAGE_MODES, f"--image-mode must be one of {', '.join(IMAGE_MODES)}"),
            (self.duration > 0, "--duration must be > 0"),
            (self.decimation >= 1 and self.cloud_stride >= 1, "--decimation and --cloud-stride must be >= 1"),
            (self.targets >= 0 and self.decoys >= 0 and self.obstacles >= 0, "object counts must be >= 0"),
            (self.sensor_rate is None or self.sensor_rate > 0, "--rate must be > 0"),
            (not (self.driver == "rowbag" and self.sensor in CAMERAS and self.image_mode == "images"),
             "the rowbag driver needs point clouds: use --image-mode cloud or both"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)


@dataclass
class SimResult:
    mcap: Path
    truth: Path
    messages: dict[str, int]
    sim_seconds: float
    collisions: int
    gps_degraded_fraction: float
    events: list[dict] = field(default_factory=list)  # mission events of the rowbag driver


# ------------------------------------------------------------------------------- schedule


class Schedule:
    """Named periodic events on an integer-nanosecond clock; ``due(name, t)`` at exact multiples."""

    def __init__(self, rates: dict[str, float]) -> None:
        self.rates = {k: v for k, v in rates.items() if v > 0}
        self.count = {k: 0 for k in self.rates}

    def next_ns(self, name: str) -> int:
        return int(round(self.count[name] * 1e9 / self.rates[name]))

    def due(self, name: str, t_ns: int) -> bool:
        if name in self.rates and self.next_ns(name) <= t_ns:
            self.count[name] += 1
            return True
        return False

    def earliest(self) -> int:
        return min(self.next_ns(k) for k in self.rates)


# ------------------------------------------------------------------------------- collisions


class CollisionMonitor:
    """Rover body sample points vs the solid meshes (RaycastingScene.compute_closest_points)."""

    def __init__(self, world: World, points_base: np.ndarray, margin: float = 0.02) -> None:
        self.world, self.points, self.margin = world, points_base, margin
        self.intervals: list[dict] = []
        self._open: dict | None = None

    def check(self, t: float, base_world: np.ndarray) -> bool:
        scene = self.world.solid_scene
        if scene is None:
            return False
        pts = (self.points @ base_world[:3, :3].T + base_world[:3, 3]).astype(np.float32)
        out = scene.compute_closest_points(o3d.core.Tensor(pts))
        dist = np.linalg.norm(out["points"].numpy() - pts, axis=1)
        i = int(np.argmin(dist))
        hit = dist[i] < self.margin
        if hit:
            kind = _kind_name(int(self.world.kinds[self.world.solid_triangle_ids[int(out["primitive_ids"].numpy()[i])]]))
            if self._open is None or self._open["kind"] != kind:
                self._close()
                self._open = {"t_start": t, "t_end": t, "kind": kind, "x": float(base_world[0, 3]), "y": float(base_world[1, 3])}
            self._open["t_end"] = t
        else:
            self._close()
        return hit

    def _close(self) -> None:
        if self._open is not None:
            self.intervals.append(self._open)
            self._open = None

    def finish(self) -> list[dict]:
        self._close()
        return self.intervals


def _kind_name(k: int) -> str:
    from rowbag.sim.mesh import Kind

    return Kind(k).name.lower()


# ------------------------------------------------------------------------------------ truth


def _r(a: np.ndarray | float, nd: int = 4) -> list | float:
    return np.round(np.asarray(a, float), nd).tolist()


def _json_default(value: object) -> object:
    """numpy scalars / arrays in mission-event payloads → plain JSON values."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def dump_truth(truth: dict) -> str:
    """JSON with numeric leaf lists on one line (readable and diff-able)."""
    text = json.dumps(truth, indent=2, default=_json_default)
    flat = re.sub(r"\[\s+([-0-9.eE+,\s]+?|(?:true|false|,|\s)+?)\s+\]", lambda m: "[" + re.sub(r"\s+", " ", m.group(1)) + "]", text)
    nested = re.sub(r"\[\s+((?:\[[^\[\]]*\],?\s*)+?)\s*\]", lambda m: "[" + re.sub(r"\],\s+\[", "], [", m.group(1).rstrip()) + "]", flat)
    return nested + "\n"


def world_truth(world: World) -> dict:
    o = world.origin
    utm = o.world_to_utm
    return {
        "geo_origin": o.to_dict(),
        "rows": [{"name": r.name, "world": _r(r.polyline[[0, -1]] if len(r.polyline) == 2 else r.polyline, 3),
                  "utm": _r(utm(r.polyline), 3), "vines_world": _r(r.vines, 3)} for r in world.rows],
        "lanes": [{"name": ln.name, "width": round(ln.width, 4), "right_row": ln.right_row, "left_row": ln.left_row,
                   "world": _r(ln.polyline, 3), "utm": _r(utm(ln.polyline), 3)} for ln in world.lanes],
        "drive_lane": world.lane.name,
        "targets": [_object_truth(world, t) for t in world.targets],
        "obstacles": [_object_truth(world, t) for t in world.obstacles],
    }


def _object_truth(world: World, obj) -> dict:
    e, n = world.origin.world_to_utm(np.array(obj.centre[:2]))[0]
    return {"id": obj.id, "kind": obj.kind, "centre": _r(obj.centre), "utm": [round(float(e), 4), round(float(n), 4)],
            "size": _r(obj.size), "yaw": round(obj.yaw, 5), "colour": list(obj.colour)}


# ------------------------------------------------------------------------------------- run


def make_driver(opts: SimOptions, cfg: Config, world: World, rover: Rover, rng: np.random.Generator) -> Driver:
    if opts.driver == "rowbag":
        return RowbagDriver(cfg)
    lane_len = float(np.sum(np.linalg.norm(np.diff(world.lane.polyline, axis=0), axis=1)))
    path = world.extended_lane(before=cfg.sim.start_backoff + 5.0, after=10.0)
    stop_at = cfg.sim.start_backoff + 5.0 + lane_len + 1.5  # leave the row by 1.5 m, then stop
    return ScriptedDriver(path, lambda: rover.state.pose, cfg.sim, rng, offset=opts.offset, stop_at=stop_at)


def check_sim_config(sc: SimConfig) -> None:
    """Range checks of the ``sim`` section (ConfigError names the key)."""
    positive = ("row_spacing", "pergola_row_spacing", "row_length", "curve_radius", "vine_spacing", "foliage_cell",
                "camera_rate", "lidar_rate", "lidar_azimuth_res", "gps_rate", "odom_rate", "physics_rate", "control_rate")
    for name in positive:
        if not getattr(sc, name) > 0:
            raise ConfigError(f"config key 'sim.{name}' must be > 0")
    for name in ("camera_xyz", "lidar_xyz", "gps_xyz"):
        if len(getattr(sc, name)) != 3:
            raise ConfigError(f"config key 'sim.{name}' must hold 3 numbers (x, y, z in base_link)")
    if sc.rows < 2:
        raise ConfigError("config key 'sim.rows' must be >= 2 (a lane lies between two rows)")
    if sc.camera_width < 8 or sc.camera_height < 8 or sc.pole_every < 1:
        raise ConfigError("config keys 'sim.camera_width/height' must be >= 8 and 'sim.pole_every' >= 1")


def world_for(opts: SimOptions, cfg: Config) -> World:
    """The world of a scenario (raises InputError for bad world options)."""
    check_sim_config(cfg.sim)
    return build_world(opts.world, cfg.sim, opts.seed, vines_csv=opts.vines, lane=opts.lane, targets=opts.targets,
                       decoys=opts.decoys, obstacles=opts.obstacles)


DriverFactory = Callable[[SimOptions, Config, World, Rover, np.random.Generator], Driver]

# Simulated seconds a run goes on after its driver reports ``finished`` (the rover coasts to a
# stop and the log shows the standstill), before the run ends early.
FINISHED_GRACE_S = 2.0


def simulate(opts: SimOptions, cfg: Config, out: str | Path, progress: Callable[[float], None] | None = None,
             world: World | None = None, driver_factory: DriverFactory | None = None) -> SimResult:
    """Run one simulation; writes ``out`` (MCAP) and ``out`` with suffix ``.truth.json``.

    ``world`` may be passed when already built with :func:`world_for` for the same options.
    ``driver_factory`` replaces :func:`make_driver` (same arguments), e.g. for a peer baseline.
    The run ends ``FINISHED_GRACE_S`` after the driver's optional ``finished`` property turns
    true (the rowbag driver: its mission is over), else after ``opts.duration``.
    """
    opts.validate()
    sc = cfg.sim
    out = Path(out)
    truth_path = out.with_suffix(".truth.json")
    world = world if world is not None else world_for(opts, cfg)
    seeds = np.random.SeedSequence(opts.seed).spawn(7)  # spawn keys by index: the first six as before
    rng_rover, rng_cam, rng_gps, rng_odom, rng_drv, rng_lidar, rng_att = (np.random.default_rng(s) for s in seeds)
    spec = ROVERS[opts.rover]
    start = world.start_pose(sc.start_backoff, sc.start_lateral, math.radians(sc.start_yaw_deg))
    rover = Rover(spec, start, world.terrain, rng_rover, sc.slip_sigma)
    odom = WheelImuOdometry(sc, rng_odom)
    gps = Gps(sc, world, rng_gps)
    lidar = Lidar(sc, world, rng_lidar, LIDARS[opts.sensor]) if opts.sensor in LIDARS else None
    camera = RgbdCamera(CAMERAS[opts.sensor], sc, world, rng_cam, opts.decimation) if lidar is None else None
    driver = (driver_factory or make_driver)(opts, cfg, world, rover, rng_drv)
    collisions = CollisionMonitor(world, footprint_points(spec))
    sensor_rate = opts.sensor_rate or (sc.lidar_rate if lidar else sc.camera_rate)
    sched = Schedule({"odom": sc.odom_rate, "gps": sc.gps_rate, "sensor": sensor_rate, "control": sc.control_rate,
                      "truth": sc.control_rate, "physics": sc.physics_rate})
    epoch = sc.epoch
    end_ns = int(round(opts.duration * 1e9))
    finishing = False  # the driver reported finished; end_ns moved to the grace time
    counts: Counter[str] = Counter()
    cmd = Twist(epoch, 0.0, 0.0)
    poses: list[list[float]] = []
    gps_log: list[list[float]] = []

    statics = camera_transforms(sc) if camera else [lidar_transform(sc, lidar.spec.frame_id)]
    statics = [*statics, gps_transform(sc)]
    with McapWriter(out) as w:

        def put(topic: str, msgtype: str, msg, t: float) -> None:
            w.write(topic, msgtype, msg, t)
            counts[topic] += 1

        put("/tf_static", M.TF_MESSAGE, M.tf_message([_stamped(s, epoch) for s in statics]), epoch)
        t_ns = 0
        while t_ns <= end_ns:
            t = epoch + t_ns * 1e-9
            state = rover.state
            z, roll, pitch = body_attitude(world.terrain, state.x, state.y, state.yaw)
            base_world = pose_matrix(state.x, state.y, z, roll, pitch, state.yaw)
            frames: list[SensorFrame] = []
            if sched.due("odom", t_ns):
                o = odom.read(t, roll, pitch, rng_att)
                put(TOPIC_ODOM, M.ODOMETRY, M.odometry(t, ODOM_FRAME, BASE_FRAME, o.pose, o.v, o.w, o.roll, o.pitch), t)
                put("/tf", M.TF_MESSAGE, M.tf_message([Transform(ODOM_FRAME, BASE_FRAME, (o.pose.x, o.pose.y, 0.0),
                                                                 M.attitude_quaternion(o.roll, o.pitch, o.pose.yaw), t)]), t)
                frames.append(OdomFrame(o))
            if sched.due("gps", t_ns):
                g = gps.sample(t, base_world)
                f = g.fix
                put(TOPIC_GPS, M.NAV_SAT_FIX, M.nav_sat_fix(t, GPS_FRAME, f.latitude, f.longitude, f.altitude, f.status, f.covariance), t)
                gps_log.append([t, g.blocked, float(g.degraded), f.status, g.error[0], g.error[1]])
                frames.append(GpsFrame(f))
            if sched.due("sensor", t_ns):
                frames += _sense(opts, camera, lidar, t, base_world, put)
            commands = [driver.on_frame(frame) for frame in frames]
            if sched.due("control", t_ns):
                commands.append(driver.on_tick(t))
            for new in commands:
                if new is not None:
                    cmd = Twist(t, new.v, new.w)
                    put(TOPIC_CMD, M.TWIST_STAMPED, M.twist_stamped(t, BASE_FRAME, cmd.v, cmd.w), t)
            if sched.due("truth", t_ns):
                hit = collisions.check(t, base_world)
                poses.append([t, state.x, state.y, z, roll, pitch, state.yaw, state.v, state.w, float(hit)])
                if progress is not None:
                    progress(t_ns * 1e-9)
            sched.due("physics", t_ns)
            if not finishing and getattr(driver, "finished", False):
                finishing = True
                end_ns = min(end_ns, t_ns + int(round(FINISHED_GRACE_S * 1e9)))
            nxt = min(sched.earliest(), end_ns + 1)
            dt = (nxt - t_ns) * 1e-9
            if dt > 0 and nxt <= end_ns:
                s = rover.step(cmd.v, cmd.w, dt)
                odom.step(s.v_wheel, s.w, dt)
            t_ns = nxt

    events = [{"stamp": e.stamp, "kind": e.kind, **e.data} for e in getattr(driver, "events", [])]
    truth = _truth(opts, cfg, world, start, poses, gps_log, collisions.finish(), events, dict(sorted(counts.items())))
    truth_path.write_text(dump_truth(truth))
    degraded = float(np.mean([g[2] for g in gps_log])) if gps_log else 0.0
    sim_seconds = end_ns * 1e-9
    return SimResult(out, truth_path, dict(sorted(counts.items())), sim_seconds, len(truth["collisions"]), degraded, events)


def sim_config_hash(cfg: Config) -> str:
    """Short hash of the ``sim`` section only: the truth must not change when other stages are tuned."""
    blob = json.dumps(dataclasses.asdict(cfg.sim), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _stamped(t: Transform, stamp: float) -> Transform:
    return Transform(t.parent, t.child, t.translation, t.rotation, stamp, t.static)


def _sense(opts: SimOptions, camera: RgbdCamera | None, lidar: Lidar | None, t: float, base_world: np.ndarray, put) -> list[SensorFrame]:
    """Render the main sensor, publish its messages, return the frames the driver gets."""
    if lidar is not None:
        f = lidar.scan(t, base_world)
        topic = TOPIC_OUSTER if lidar.spec.name == "os1" else TOPIC_LIDAR
        put(topic, M.POINTCLOUD2, M.point_cloud2(t, f.cloud.frame_id, f.cloud.xyz, intensity=f.cloud.intensity, ring=f.ring), t)
        return [f]
    assert camera is not None
    rgbd = camera.render(t, base_world)
    frames: list[SensorFrame] = []
    if opts.image_mode in ("images", "both"):
        frame_id = rgbd.rgb.frame_id
        if opts.compressed:
            put(TOPIC_RGB + "/compressed", M.COMPRESSED_IMAGE, M.compressed_image(t, frame_id, rgbd.rgb.rgb), t)
        else:
            put(TOPIC_RGB, M.IMAGE, M.image(t, frame_id, rgbd.rgb.rgb, "rgb8"), t)
        mm = np.where(np.isfinite(rgbd.depth.depth_m), np.round(np.nan_to_num(rgbd.depth.depth_m) * 1000.0), 0).astype(np.uint16)
        put(TOPIC_DEPTH, M.IMAGE, M.image(t, frame_id, mm, "16UC1"), t)
        put(TOPIC_INFO, M.CAMERA_INFO, M.camera_info(t, frame_id, rgbd.intrinsics), t)
        put(TOPIC_DEPTH_INFO, M.CAMERA_INFO, M.camera_info(t, frame_id, rgbd.intrinsics), t)
        frames.append(rgbd)
    if opts.image_mode in ("cloud", "both"):
        c = rgbd_to_cloud(rgbd, opts.cloud_stride)
        put(TOPIC_CAMERA_CLOUD, M.POINTCLOUD2, M.point_cloud2(t, c.cloud.frame_id, c.cloud.xyz, rgb=c.cloud.rgb), t)
        frames.append(c)
    return frames


def _truth(opts: SimOptions, cfg: Config, world: World, start, poses: list, gps_log: list, collisions: list,
           events: list, counts: dict) -> dict:
    p = np.array(poses, float).reshape(-1, 10)
    utm = world.origin.world_to_utm(p[:, 1:3])
    g = np.array(gps_log, float).reshape(-1, 6)
    spec = ROVERS[opts.rover]
    return {
        "format": TRUTH_FORMAT,
        "version": TRUTH_VERSION,
        "frame_convention": "world frame 'map': x = UTM east, y = UTM north, z up, origin at the geo-origin's UTM position; "
                            "odom frame = base_link pose at t0",
        "scenario": {
            "world": opts.world, "sensor": opts.sensor, "driver": opts.driver, "rover": opts.rover, "seed": opts.seed,
            "duration": opts.duration, "image_mode": opts.image_mode, "decimation": opts.decimation,
            "vines": Path(opts.vines).name if opts.vines else None, "sim_config_hash": sim_config_hash(cfg),
        },
        "rover": {"name": spec.name, "length": spec.length, "width": spec.width, "height": spec.height, "v_max": spec.v_max},
        "start_time": cfg.sim.epoch,
        "odom_origin": {"x": round(start.x, 6), "y": round(start.y, 6), "yaw": round(start.yaw, 6)},
        **world_truth(world),
        "poses": {
            "t": _r(p[:, 0], 3), "x": _r(p[:, 1]), "y": _r(p[:, 2]), "z": _r(p[:, 3]), "roll": _r(p[:, 4], 5),
            "pitch": _r(p[:, 5], 5), "yaw": _r(p[:, 6], 5), "v": _r(p[:, 7]), "w": _r(p[:, 8]),
            "easting": _r(utm[:, 0]), "northing": _r(utm[:, 1]), "colliding": [bool(c) for c in p[:, 9]],
        },
        "gps": {"t": _r(g[:, 0], 3), "sky_blocked": _r(g[:, 1], 3), "degraded": [bool(d) for d in g[:, 2]],
                "status": [int(s) for s in g[:, 3]], "error_east": _r(g[:, 4]), "error_north": _r(g[:, 5])},
        "collisions": [{k: (round(v, 4) if isinstance(v, float) else v) for k, v in c.items()} for c in collisions],
        "mission_events": events,
        "messages": counts,
    }
