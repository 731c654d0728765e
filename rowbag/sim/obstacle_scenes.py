"""Low obstacles and vegetation on a simulated lane, for obstacle-detection tests and benchmarks.

A scene is a short straight lane (two vine rows, rough terrain) with one body on the lane centre
(``BODIES``: boxes 0.15-0.40 m high, a lying person, a post, a stone) and/or one vegetation case
(``VEGETATION``: short grass, tall grass to 0.7 m, dense patches, weeds). ``approach_frames``
renders the scene from poses driving towards the body (scripted, no controller) with any
simulated sensor; ``score`` tells, per frame, whether the body was visible within range, whether
the detector's obstacle points lie on it, and whether any lie on the rover's path elsewhere.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from rowbag.config import SimConfig
from rowbag.geometry import pose_matrix
from rowbag.sim.geo_origin import GeoOrigin
from rowbag.sim.mesh import Kind, MeshParts
from rowbag.sim.rover import body_attitude
from rowbag.sim.sensors import CAMERAS, LIDARS, Lidar, RgbdCamera, rgbd_to_cloud
from rowbag.sim.world import World, WorldObject, add_ground, add_objects, add_row, lanes_between, random_terrain, straight_rows

SENSORS = ("vlp16", "os1", "d435", "d455")
BODY_AT = 7.0  # m along the lane: where the body stands (its near face)
# name -> (shape, along, across, height, yaw): boxes are boxes, "cylinder" stands, "lying" is a
# person lying across the lane (a box body), "stone" a low irregular block
BODIES: dict[str, tuple[str, float, float, float, float]] = {
    "box_0.15": ("box", 0.40, 0.40, 0.15, 0.0),
    "box_0.20": ("box", 0.40, 0.40, 0.20, 0.0),
    "box_0.25": ("box", 0.40, 0.40, 0.25, 0.0),
    "box_0.30": ("box", 0.40, 0.40, 0.30, 0.0),
    "box_0.40": ("box", 0.40, 0.40, 0.40, 0.0),
    "lying_person": ("box", 0.40, 1.70, 0.30, 0.25),
    "post": ("cylinder", 0.15, 0.15, 0.60, 0.0),
    "stone": ("box", 0.30, 0.25, 0.18, 0.6),
}
VEGETATION = ("none", "short_grass", "tall_grass", "grass_patches", "weeds", "sim_patches")
GRASS_RGB = np.array([120, 150, 60], np.float64)


@dataclass(frozen=True)
class Scene:
    world: World
    body: WorldObject | None
    lane_y: float  # world y of the lane centre line (the lane runs along +x)


def _vegetation(parts: MeshParts, kind: str, world_y: float, terrain, rng: np.random.Generator,
                x_range: tuple[float, float], half_width: float) -> None:
    """Blades (thin boxes, 1-2 cm wide) on the lane: uniform lawns, tall blades, dense patches,
    weed clumps. ``half_width``: how far from the lane centre they grow."""
    x0, x1 = x_range
    area = (x1 - x0) * 2 * half_width
    if kind == "none":
        return
    if kind == "short_grass":  # a lawn: 150 blades / m^2, 5-15 cm
        n = int(150 * area)
        xy = np.column_stack([rng.uniform(x0, x1, n), world_y + rng.uniform(-half_width, half_width, n)])
        h = rng.uniform(0.05, 0.15, n)
    elif kind == "tall_grass":  # scattered tall blades, 25 / m^2, 0.3-0.7 m
        n = int(25 * area)
        xy = np.column_stack([rng.uniform(x0, x1, n), world_y + rng.uniform(-half_width, half_width, n)])
        h = rng.uniform(0.3, 0.7, n)
    elif kind == "sim_patches":  # the simulator's own patches (world.add_grass): 3 x 1 cm blades, N(0.35, 0.1) m
        k = max(1, int(0.6 * area))
        centres = np.column_stack([rng.uniform(x0, x1, k), world_y + rng.uniform(-half_width, half_width, k)])
        n = k * 60
        r = rng.uniform(0.25, 0.5, k).repeat(60) * np.sqrt(rng.random(n))
        a = rng.uniform(0.0, 2 * np.pi, n)
        xy = centres.repeat(60, axis=0) + np.column_stack([r * np.cos(a), r * np.sin(a)])
        h = np.clip(rng.normal(0.35, 0.105, n), 0.05, None)
        zc = terrain.height(xy[:, 0], xy[:, 1]) + h / 2
        parts.add_boxes(np.column_stack([xy, zc]), np.column_stack([np.full(n, 0.03), np.full(n, 0.01), h]),
                        rng.uniform(0, np.pi, n), GRASS_RGB * rng.uniform(0.7, 1.2, (n, 1)), Kind.GRASS)
        return
    elif kind in ("grass_patches", "weeds"):
        # patches: 0.25-0.5 m radius, 60 blades 0.2-0.7 m; weeds: 0.08-0.15 m clumps of 12
        # leaves 0.15-0.45 m, splayed
        per, r_lo, r_hi, h_lo, h_hi, rate = ((60, 0.25, 0.5, 0.2, 0.7, 0.6) if kind == "grass_patches"
                                             else (12, 0.08, 0.15, 0.15, 0.45, 2.0))
        k = max(1, int(rate * area))
        centres = np.column_stack([rng.uniform(x0, x1, k), world_y + rng.uniform(-half_width, half_width, k)])
        n = k * per
        r = rng.uniform(r_lo, r_hi, k).repeat(per) * np.sqrt(rng.random(n))
        a = rng.uniform(0.0, 2 * np.pi, n)
        xy = centres.repeat(per, axis=0) + np.column_stack([r * np.cos(a), r * np.sin(a)])
        h = rng.uniform(h_lo, h_hi, n)
    else:
        raise ValueError(f"unknown vegetation '{kind}' (one of {', '.join(VEGETATION)})")
    width = rng.uniform(0.008, 0.02, n)  # blade / leaf width: at most 2 cm
    zc = terrain.height(xy[:, 0], xy[:, 1]) + h / 2
    colours = GRASS_RGB * rng.uniform(0.7, 1.2, (n, 1))
    parts.add_boxes(np.column_stack([xy, zc]), np.column_stack([width, np.full(n, 0.004), h]),
                    rng.uniform(0, np.pi, n), colours, Kind.GRASS)


def build_scene(body: str | None, vegetation: str, seed: int, roughness: float = 0.05) -> Scene:
    """Two rows 2.5 m apart, 12 m long, on rough ground; ``body`` (a ``BODIES`` key or None) on the
    lane centre at ``BODY_AT``; ``vegetation`` over the whole lane."""
    cfg = SimConfig(rows=2, row_length=12.0, terrain_roughness=roughness, grass_patches=0.0)
    rng = np.random.default_rng(seed)
    rows = straight_rows(cfg, cfg.row_spacing)
    lanes = lanes_between(rows)
    terrain = random_terrain(rng, cfg.terrain_roughness)
    parts = MeshParts()
    add_ground(parts, rows, terrain, rng, margin=4.0)
    for row in rows:
        add_row(parts, row, cfg, terrain, rng, pergola=False)
    lane_y = float(lanes[0].polyline[0, 1])
    _vegetation(parts, vegetation, lane_y, terrain, rng, (0.0, cfg.row_length), 0.9)
    obj = None
    if body is not None:
        shape, along, across, height, yaw = BODIES[body]
        x, y = BODY_AT + along / 2, lane_y
        ground = float(terrain.height(x, y))
        kind = "person" if shape == "cylinder" else "box"  # add_objects draws "person" as a cylinder
        obj = WorldObject(body, kind, (x, y, ground + height / 2), (along, across, height), yaw, (120, 110, 100))
        add_objects(parts, [obj])
    v, t, c, k = parts.arrays()
    origin = GeoOrigin(cfg.origin_lat, cfg.origin_lon, cfg.origin_alt)
    world = World("obstacle_scene", origin, rows, lanes, 0, [], [] if obj is None else [obj], terrain, False, v, t, c, k)
    return Scene(world, obj, lane_y)


@dataclass(frozen=True)
class SensedFrame:
    index: int
    xyz: np.ndarray  # (N, 3) float32 sensor frame
    sensor_to_base: np.ndarray  # 4x4
    base_to_world: np.ndarray  # 4x4
    stamp: float
    rgb: np.ndarray | None = None  # (N, 3) uint8 per point (cameras)
    image: tuple | None = None  # (ColorImage, DepthImage, CameraIntrinsics) for cameras


def approach_frames(scene: Scene, sensor: str, start: float = 1.5, stop: float | None = None, step: float = 0.1,
                    seed: int = 0, decimation: int = 4, lidar_rpy_deg: tuple[float, float, float] | None = None,
                    ) -> Iterator[SensedFrame]:
    """Frames from poses on the lane centre (small lateral and yaw wobble) every ``step`` m from
    x = ``start`` up to ``stop`` (default: 0.5 m before the body, or 10 m without one).
    ``lidar_rpy_deg``: the LIDAR's mount roll, pitch, yaw (default ``sim.lidar_rpy_deg``, level)."""
    sc = SimConfig()
    if lidar_rpy_deg is not None:
        sc.lidar_rpy_deg = [float(v) for v in lidar_rpy_deg]
    rng = np.random.default_rng(seed)
    stop = (BODY_AT - 0.5 if scene.body is not None else 10.0) if stop is None else stop
    if sensor in LIDARS:
        dev = Lidar(sc, scene.world, rng, LIDARS[sensor])
    elif sensor in CAMERAS:
        dev = RgbdCamera(CAMERAS[sensor], sc, scene.world, rng, decimation)
    else:
        raise ValueError(f"unknown sensor '{sensor}' (one of {', '.join(SENSORS)})")
    for i, x in enumerate(np.arange(start, stop + 1e-9, step)):
        y = scene.lane_y + 0.08 * np.sin(0.9 * x)
        yaw = 0.05 * np.cos(0.7 * x)
        z, roll, pitch = body_attitude(scene.world.terrain, float(x), float(y), float(yaw))
        b2w = pose_matrix(float(x), float(y), z, roll, pitch, float(yaw))
        stamp = i * step / 0.4
        if isinstance(dev, Lidar):
            f = dev.scan(stamp, b2w)
            yield SensedFrame(i, f.cloud.xyz, f.sensor_to_base, b2w, stamp)
        else:
            rgbd = dev.render(stamp, b2w)
            c = rgbd_to_cloud(rgbd)
            yield SensedFrame(i, c.cloud.xyz, c.sensor_to_base, b2w, stamp, c.cloud.rgb,
                              (rgbd.rgb, rgbd.depth, rgbd.intrinsics))


@dataclass(frozen=True)
class FrameScore:
    body_distance: float  # m from base_link to the body's nearest footprint point (inf: none)
    body_points: int  # cloud points on the body (its box inflated by 2 cm)
    hit: bool  # an obstacle point lies on the body's footprint (inflated by 0.1 m)
    false_on_path: bool  # an obstacle point on the rover's path (lane |y| < path_half_width, x < reach), off the body


def _to_body(obj: WorldObject, pts_world: np.ndarray) -> np.ndarray:
    c, s = np.cos(obj.yaw), np.sin(obj.yaw)
    d = pts_world[:, :2] - np.asarray(obj.centre[:2])
    return np.column_stack([d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c])


def score(scene: Scene, frame: SensedFrame, obstacles_xy: np.ndarray, reach: float = 4.0,
          path_half_width: float = 0.5) -> FrameScore:
    """Ground-truth judgement of one frame's obstacle points (rover frame (M, 2)). The path is the
    lane's middle 2 x ``path_half_width`` (a Husky is 0.67 m wide; the rows' foliage starts ~0.8 m
    from the centre line), up to ``reach`` ahead of base_link."""
    b2w = frame.base_to_world
    obs = np.column_stack([obstacles_xy, np.zeros(len(obstacles_xy))]) if len(obstacles_xy) else np.zeros((0, 3))
    obs_w = obs @ b2w[:3, :3].T + b2w[:3, 3]
    on_body = np.zeros(len(obs), bool)
    dist, n_body = np.inf, 0
    obj = scene.body
    if obj is not None:
        half = np.asarray(obj.size[:2]) / 2
        local = np.abs(_to_body(obj, obs_w))
        on_body = np.all(local <= half + 0.1, axis=1)
        # nearest footprint point to base_link
        base = _to_body(obj, b2w[None, :3, 3])
        dist = float(np.linalg.norm(np.maximum(np.abs(base) - half, 0.0)))
        s2w = b2w @ frame.sensor_to_base
        pw = frame.xyz.astype(np.float64) @ s2w[:3, :3].T + s2w[:3, 3]
        ground = scene.world.terrain.height(pw[:, 0], pw[:, 1])
        lp = np.abs(_to_body(obj, pw))
        inside = np.all(lp <= half + 0.02, axis=1) & (pw[:, 2] - ground > 0.03) & (pw[:, 2] - ground < obj.size[2] + 0.02)
        n_body = int(inside.sum())
    path = (np.abs(obs_w[:, 1] - scene.lane_y) < path_half_width) & (obs[:, 0] < reach) & ~on_body
    return FrameScore(dist, n_body, bool(on_body.any()), bool(path.any()))
