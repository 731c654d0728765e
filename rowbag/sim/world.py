"""Simulated vineyards as triangle meshes, ray-cast with open3d's RaycastingScene.

Worlds: ``straight`` and ``curved`` (synthetic rows), ``pergola`` (straight, canopy closed
overhead), ``riseholme`` — any survey CSV of vine positions (``rowbag.sim.vines``) — and
``orchard`` (bare trees: trunks and sparse branches, as in a winter orchard scan). Each has
vine trunks, poles, irregular foliage walls (random density, height variation, gaps), tall grass
patches, rough terrain, optional obstacles in the driven lane, and fruit boxes (targets of the
target colour, decoys of another colour) beside it. Everything is drawn from one seeded RNG, so
a world is a pure function of (kind, config, seed, options).

World frame: x east, y north, z up, metres from the geo-origin (``rowbag.sim.geo_origin``).
A row is a line of plants; a lane is the corridor between two adjacent rows, where the rover
drives; its centre line is what the thesis calls "the centre of the row".
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from rowbag.config import SimConfig
from rowbag.errors import InputError
from rowbag.o3d import o3d
from rowbag.sim.geo_origin import GeoOrigin
from rowbag.sim.mesh import SOLID_KINDS, Kind, MeshParts
from rowbag.sim.vines import centroid_origin, read_vines_csv, rows_from_vines
from rowbag.types import Pose2D

WORLDS = ("straight", "curved", "pergola", "riseholme", "orchard")
TARGET_RGB = (255, 110, 0)  # orange: OpenCV HSV (13, 255, 255), inside the detector's default range
DECOY_RGB = (30, 70, 210)  # blue fruit boxes for negative tests
# The simulator's knobs set towards real canopy scans (benchmarks/sim_vs_real.py: edge scatter
# 0.11-0.13 m like the real LFuji rows' 0.13 m): rougher, sparser, stray branches, a side slope.
REAL_LIKE = {"canopy_edge_roughness": 0.15, "stray_branches": 0.5, "foliage_density": 0.6,
             "ground_cross_slope_deg": 3.0}
FRUIT_BOX_SIZE = (0.50, 0.35, 0.30)  # m (along the lane, across, height): a standard grape crate


@dataclass(frozen=True)
class RowLine:
    """A row of plants: centre polyline and vine positions (world x, y)."""

    name: str
    polyline: np.ndarray  # (K, 2)
    vines: np.ndarray  # (M, 2)


@dataclass(frozen=True)
class Lane:
    """The corridor between two rows; ``polyline`` is its centre line in the driving direction."""

    name: str
    polyline: np.ndarray  # (K, 2)
    width: float  # m between the two rows' centre lines
    right_row: str
    left_row: str


@dataclass(frozen=True)
class WorldObject:
    """A box or cylinder placed in the world (targets, decoys, obstacles)."""

    id: str
    kind: str  # "fruit_box" | "decoy_box" | "box" | "person"
    centre: tuple[float, float, float]
    size: tuple[float, float, float]  # along, across, height (cylinder: diameter, diameter, height)
    yaw: float
    colour: tuple[int, int, int]


@dataclass(frozen=True)
class Terrain:
    """Ground z(x, y): a tilted plane plus smooth undulation, a sum of plane waves (metres)."""

    waves: np.ndarray  # (M, 4): kx, ky, phase, amplitude
    tilt: tuple[float, float] = (0.0, 0.0)  # dz/dx, dz/dy of the plane

    def height(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        x, y = np.asarray(x, float), np.asarray(y, float)
        w = self.waves
        plane = self.tilt[0] * x + self.tilt[1] * y
        return plane + np.sum(w[:, 3] * np.sin(np.multiply.outer(x, w[:, 0]) + np.multiply.outer(y, w[:, 1]) + w[:, 2]), axis=-1)

    def gradient(self, x: float, y: float) -> tuple[float, float]:
        w = self.waves
        c = w[:, 3] * np.cos(x * w[:, 0] + y * w[:, 1] + w[:, 2])
        return float(np.sum(c * w[:, 0]) + self.tilt[0]), float(np.sum(c * w[:, 1]) + self.tilt[1])


@dataclass
class World:
    name: str
    origin: GeoOrigin
    rows: list[RowLine]
    lanes: list[Lane]
    drive_lane: int  # index into lanes of the lane the rover drives
    targets: list[WorldObject]
    obstacles: list[WorldObject]
    terrain: Terrain
    pergola: bool
    vertices: np.ndarray = field(repr=False)  # (V, 3) float32
    triangles: np.ndarray = field(repr=False)  # (T, 3) uint32
    colours: np.ndarray = field(repr=False)  # (T, 3) uint8 per triangle
    kinds: np.ndarray = field(repr=False)  # (T,) uint8 Kind per triangle
    normals: np.ndarray = field(init=False, repr=False)  # (T, 3) float32 unit normals

    def __post_init__(self) -> None:
        v = self.vertices.astype(np.float64)
        t = self.triangles.astype(np.int64)
        n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        self.normals = (n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)).astype(np.float32)

    @cached_property
    def scene(self) -> o3d.t.geometry.RaycastingScene:
        """All triangles (what sensors see); primitive ids index ``triangles``."""
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(self.vertices), o3d.core.Tensor(self.triangles))
        return scene

    @cached_property
    def solid_triangle_ids(self) -> np.ndarray:
        return np.flatnonzero(np.isin(self.kinds, [int(k) for k in SOLID_KINDS]))

    @cached_property
    def solid_scene(self) -> o3d.t.geometry.RaycastingScene | None:
        """Only what the rover can collide with (trunks, poles, obstacles, boxes)."""
        ids = self.solid_triangle_ids
        if ids.size == 0:
            return None
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(self.vertices), o3d.core.Tensor(np.ascontiguousarray(self.triangles[ids])))
        return scene

    @property
    def lane(self) -> Lane:
        return self.lanes[self.drive_lane]

    def start_pose(self, backoff: float, lateral: float = 0.0, yaw: float = 0.0) -> Pose2D:
        """Pose ``backoff`` metres before the driven lane's start, ``lateral`` metres left of its
        centre line, heading ``yaw`` rad left of it."""
        p = self.lane.polyline
        d = p[1] - p[0]
        d = d / np.linalg.norm(d)
        start = p[0] - backoff * d + lateral * np.array([-d[1], d[0]])
        return Pose2D(float(start[0]), float(start[1]), float(np.arctan2(d[1], d[0]) + yaw))

    def extended_lane(self, before: float = 5.0, after: float = 10.0) -> np.ndarray:
        """The driven lane's centre line, extended straight at both ends (drivers follow it)."""
        return extend_polyline(self.lane.polyline, before, after)


# ------------------------------------------------------------------------------- polylines


def arc_lengths(poly: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])


def sample_polyline(poly: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 2) and unit tangents (N, 2) at arc lengths ``s`` (clamped to the ends)."""
    cum = arc_lengths(poly)
    s = np.clip(np.asarray(s, float), 0.0, cum[-1])
    seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(poly) - 2)
    d = poly[seg + 1] - poly[seg]
    length = np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    frac = ((s - cum[seg]) / length[:, 0])[:, None]
    return poly[seg] + frac * d, d / length


def resample_polyline(poly: np.ndarray, n: int) -> np.ndarray:
    return sample_polyline(poly, np.linspace(0.0, arc_lengths(poly)[-1], n))[0]


def extend_polyline(poly: np.ndarray, before: float, after: float) -> np.ndarray:
    d0 = poly[1] - poly[0]
    d1 = poly[-1] - poly[-2]
    d0, d1 = d0 / np.linalg.norm(d0), d1 / np.linalg.norm(d1)
    return np.vstack([poly[0] - before * d0, poly, poly[-1] + after * d1])


# --------------------------------------------------------------------------------- layouts


def straight_rows(cfg: SimConfig, spacing: float) -> list[RowLine]:
    """Rows along +x, stacked towards +y (left), centred on y = 0."""
    xs = np.arange(0.0, cfg.row_length + 1e-9, 0.5)
    vines_x = np.arange(cfg.vine_spacing / 2.0, cfg.row_length, cfg.vine_spacing)
    rows = []
    for i in range(cfg.rows):
        y = (i - (cfg.rows - 1) / 2.0) * spacing
        rows.append(RowLine(f"row_{i + 1}", np.column_stack([xs, np.full_like(xs, y)]),
                            np.column_stack([vines_x, np.full_like(vines_x, y)])))
    return rows


def curved_rows(cfg: SimConfig) -> list[RowLine]:
    """Concentric arcs turning left; the field's centre line has radius ``curve_radius``."""
    rc = cfg.curve_radius
    centre = np.array([0.0, rc])
    rows = []
    for i in range(cfg.rows):
        d = (i - (cfg.rows - 1) / 2.0) * cfg.row_spacing
        r = rc - d
        if r <= cfg.row_spacing:
            raise InputError("sim.curve_radius is too small for the number of rows")
        phi_end = cfg.row_length / rc
        phi = np.linspace(0.0, phi_end, max(int(cfg.row_length / 0.5), 2) + 1)
        vine_phi = np.arange(cfg.vine_spacing / 2.0, r * phi_end, cfg.vine_spacing) / r
        arc = lambda a: centre + r * np.column_stack([np.sin(a), -np.cos(a)])  # noqa: E731
        rows.append(RowLine(f"row_{i + 1}", arc(phi), arc(vine_phi)))
    return rows


def surveyed_rows(path: str | Path) -> tuple[list[RowLine], GeoOrigin]:
    vines = read_vines_csv(path)
    origin = centroid_origin(vines)
    rows = []
    for r in rows_from_vines(vines, origin):
        n = max(int(r.length / 0.5), 1) + 1
        rows.append(RowLine(r.name, resample_polyline(np.vstack([r.start, r.end]), n), r.vines))
    if len(rows) < 2:
        raise InputError(f"vine CSV {path}: needs at least two rows to form a lane")
    return rows, origin


def lanes_between(rows: list[RowLine]) -> list[Lane]:
    """Lanes between consecutive rows (rows ordered right to left across the field)."""
    lanes = []
    for i, (a, b) in enumerate(zip(rows, rows[1:])):
        n = max(len(a.polyline), len(b.polyline))
        pa, pb = resample_polyline(a.polyline, n), resample_polyline(b.polyline, n)
        lanes.append(Lane(f"lane_{i + 1}", (pa + pb) / 2.0, float(np.mean(np.linalg.norm(pb - pa, axis=1))), a.name, b.name))
    return lanes


def random_terrain(rng: np.random.Generator, amplitude: float, n_waves: int = 4,
                   tilt: tuple[float, float] = (0.0, 0.0)) -> Terrain:
    wavelength = rng.uniform(2.0, 8.0, n_waves)
    direction = rng.uniform(0.0, np.pi, n_waves)
    k = 2 * np.pi / wavelength
    amp = rng.uniform(0.5, 1.0, n_waves)
    amp = amplitude * amp / amp.sum() if amplitude > 0 else np.zeros(n_waves)
    return Terrain(np.column_stack([k * np.cos(direction), k * np.sin(direction), rng.uniform(0, 2 * np.pi, n_waves), amp]),
                   tilt)


# ---------------------------------------------------------------------------------- content


def _smooth_noise(rng: np.random.Generator, s: np.ndarray, wavelength: float) -> np.ndarray:
    """Smooth noise in [-1, 1] along arc length ``s`` (linear interpolation of random knots)."""
    knots = np.arange(s.min() - wavelength, s.max() + 2 * wavelength, wavelength)
    return np.interp(s, knots, rng.uniform(-1.0, 1.0, knots.size))


def _gap_mask(rng: np.random.Generator, s: np.ndarray, length: float, rate: float, mean_gap: float) -> np.ndarray:
    """True where a gap (missing plant) is, along arc length ``s``."""
    n = rng.poisson(rate * length)
    starts = rng.uniform(0.0, length, n)
    ends = starts + rng.exponential(mean_gap, n).clip(0.3, 3 * mean_gap)
    return np.any((s[:, None] >= starts[None]) & (s[:, None] < ends[None]), axis=1) if n else np.zeros(s.shape, bool)


def _foliage_colours(rng: np.random.Generator, n: int) -> np.ndarray:
    base = np.array([[55, 120, 35], [75, 140, 45], [40, 95, 30], [95, 130, 50], [110, 90, 45]], float)
    pick = rng.choice(len(base), n, p=[0.3, 0.25, 0.25, 0.12, 0.08])
    return base[pick] * rng.uniform(0.85, 1.15, (n, 1))


def add_row(parts: MeshParts, row: RowLine, cfg: SimConfig, terrain: Terrain, rng: np.random.Generator, pergola: bool) -> None:
    """Trunks, poles and the foliage wall of one row."""
    v = row.vines
    zv = terrain.height(v[:, 0], v[:, 1])
    top = cfg.pergola_height if pergola else cfg.foliage_bottom + 0.15
    parts.add_cylinders(np.column_stack([v, zv]), rng.uniform(0.035, 0.06, len(v)), top - rng.uniform(0.0, 0.1, len(v)),
                        np.array([95, 70, 45]) * rng.uniform(0.8, 1.1, (len(v), 1)), Kind.TRUNK, segments=8)
    cum = arc_lengths(row.polyline)
    length = cum[-1]
    n_poles = max(int(round(length / (cfg.pole_every * cfg.vine_spacing))), 1)
    ps, _ = sample_polyline(row.polyline, np.linspace(0.0, length, n_poles + 1))
    pole_h = cfg.pergola_height + 0.1 if pergola else cfg.foliage_top + 0.2
    parts.add_cylinders(np.column_stack([ps, terrain.height(ps[:, 0], ps[:, 1])]), 0.04, pole_h,
                        (150, 150, 145), Kind.POLE, segments=8)
    # foliage wall: clumps on an (along, height) grid, kept with a smoothly varying density
    cell = cfg.foliage_cell
    s = np.arange(0.0, length, cell) + cell / 2
    density = np.clip(cfg.foliage_density + 0.25 * _smooth_noise(rng, s, 2.0), 0.15, 1.0)
    density[_gap_mask(rng, s, length, cfg.gap_rate, cfg.gap_length)] = 0.0
    wall_top = (cfg.pergola_height - 0.1 if pergola else cfg.foliage_top) + cfg.foliage_top_variation * _smooth_noise(rng, s, 3.0)
    if pergola:
        density = density * 0.6
    zs = np.arange(cfg.foliage_bottom, wall_top.max(), cell) + cell / 2
    S, Z = np.meshgrid(np.arange(s.size), zs, indexing="ij")
    keep = (Z < wall_top[S]) & (rng.random(S.shape) < density[S])
    si, z = S[keep], Z[keep]
    n = si.size
    along = s[si] + rng.normal(0.0, cell * 0.2, n)
    pts, tan = sample_polyline(row.polyline, along)
    across = np.column_stack([-tan[:, 1], tan[:, 0]]) * rng.normal(0.0, cfg.canopy_edge_roughness, (n, 1))
    xy = pts + across
    sizes = np.column_stack([cell * rng.uniform(0.9, 1.6, n), cfg.foliage_thickness * rng.uniform(0.6, 1.4, n),
                             cell * rng.uniform(0.8, 1.4, n)])
    ground = terrain.height(xy[:, 0], xy[:, 1])
    parts.add_boxes(np.column_stack([xy, ground + z]), sizes, np.arctan2(tan[:, 1], tan[:, 0]) + rng.normal(0, 0.2, n),
                    _foliage_colours(rng, n), Kind.FOLIAGE)


def add_stray_branches(parts: MeshParts, row: RowLine, cfg: SimConfig, terrain: Terrain, rng: np.random.Generator) -> None:
    """Thin branches (2-4 cm) reaching from the row into both lanes: stray points in the corridor."""
    length = arc_lengths(row.polyline)[-1]
    n = rng.poisson(cfg.stray_branches * length)
    if n == 0:
        return
    at, tan = sample_polyline(row.polyline, rng.uniform(0.0, length, n))
    side = rng.choice([-1.0, 1.0], n)[:, None]
    normal = np.column_stack([-tan[:, 1], tan[:, 0]]) * side
    reach = rng.uniform(0.2, 0.7, n)  # beyond the wall's lane-facing side
    out = cfg.foliage_thickness / 2.0 + reach / 2.0
    xy = at + normal * out[:, None]
    z = terrain.height(xy[:, 0], xy[:, 1]) + rng.uniform(cfg.foliage_bottom, cfg.foliage_top - 0.1, n)
    thick = rng.uniform(0.02, 0.04, n)
    sizes = np.column_stack([thick, cfg.foliage_thickness / 2.0 + reach, thick])
    parts.add_boxes(np.column_stack([xy, z]), sizes, np.arctan2(tan[:, 1], tan[:, 0]) + rng.normal(0.0, 0.3, n),
                    _foliage_colours(rng, n), Kind.FOLIAGE)


def add_bare_trees(parts: MeshParts, row: RowLine, cfg: SimConfig, terrain: Terrain, rng: np.random.Generator) -> None:
    """An orchard row in winter: trunks and sparse branches, no leaves."""
    v = row.vines
    zv = terrain.height(v[:, 0], v[:, 1])
    height = rng.uniform(1.6, 2.4, len(v))
    parts.add_cylinders(np.column_stack([v, zv]), rng.uniform(0.06, 0.11, len(v)), height,
                        np.array([90, 75, 60]) * rng.uniform(0.8, 1.1, (len(v), 1)), Kind.TRUNK, segments=10)
    per_tree = rng.poisson(7, len(v))
    tree = np.repeat(np.arange(len(v)), per_tree)
    n = tree.size
    if n == 0:
        return
    up = rng.uniform(0.6, 1.0, n) * height[tree]  # branch base height on the trunk
    azim = rng.uniform(0.0, 2 * np.pi, n)
    length = rng.uniform(0.4, 1.2, n)
    mid = v[tree] + 0.5 * length[:, None] * np.column_stack([np.cos(azim), np.sin(azim)])
    z = zv[tree] + up + 0.25 * length  # branches rise outwards
    thick = rng.uniform(0.03, 0.06, n)
    parts.add_boxes(np.column_stack([mid, z]), np.column_stack([length, thick, thick]), azim,
                    np.array([100, 85, 65]) * rng.uniform(0.8, 1.1, (n, 1)), Kind.FOLIAGE)


def add_pergola_roof(parts: MeshParts, rows: list[RowLine], cfg: SimConfig, terrain: Terrain, rng: np.random.Generator) -> None:
    """A closed canopy over the whole field at ``pergola_height`` (no sky between the rows)."""
    pts = np.vstack([r.polyline for r in rows])
    lo, hi = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0
    cell = 0.3
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], cell) + cell / 2, np.arange(lo[1], hi[1], cell) + cell / 2)
    keep = rng.random(gx.shape) < 0.97
    x, y = gx[keep], gy[keep]
    n = x.size
    z = terrain.height(x, y) + cfg.pergola_height + rng.uniform(-0.05, 0.2, n)
    sizes = np.column_stack([cell * rng.uniform(1.0, 1.5, n), cell * rng.uniform(1.0, 1.5, n), rng.uniform(0.12, 0.3, n)])
    parts.add_boxes(np.column_stack([x, y, z]), sizes, rng.uniform(0, np.pi, n), _foliage_colours(rng, n), Kind.CANOPY)


def add_grass(parts: MeshParts, lanes: list[Lane], cfg: SimConfig, terrain: Terrain, rng: np.random.Generator) -> None:
    """Tall-grass patches scattered in the lanes (traversable; seen by the sensors)."""
    for lane in lanes:
        length = arc_lengths(lane.polyline)[-1]
        n_patches = rng.poisson(cfg.grass_patches * length)
        if n_patches == 0:
            continue
        centre, tan = sample_polyline(lane.polyline, rng.uniform(0.0, length, n_patches))
        normal = np.column_stack([-tan[:, 1], tan[:, 0]])
        centre = centre + normal * rng.uniform(-0.4, 0.4, (n_patches, 1)) * lane.width
        blades_per = 60
        n = n_patches * blades_per
        r = rng.uniform(0.25, 0.5, n_patches).repeat(blades_per) * np.sqrt(rng.random(n))
        a = rng.uniform(0.0, 2 * np.pi, n)
        xy = centre.repeat(blades_per, axis=0) + np.column_stack([r * np.cos(a), r * np.sin(a)])
        h = np.clip(rng.normal(cfg.grass_height, cfg.grass_height * 0.3, n), 0.05, None)
        zc = terrain.height(xy[:, 0], xy[:, 1]) + h / 2
        colours = np.array([120, 150, 60]) * rng.uniform(0.7, 1.2, (n, 1))
        parts.add_boxes(np.column_stack([xy, zc]), np.column_stack([np.full(n, 0.03), np.full(n, 0.01), h]),
                        rng.uniform(0, np.pi, n), colours, Kind.GRASS)


def place_fruit_boxes(lane: Lane, n: int, kind: str, first_s: float, rng: np.random.Generator,
                      terrain: Terrain, start_index: int = 0) -> list[WorldObject]:
    """``n`` fruit boxes beside the lane (alternating sides), spread along it from ``first_s``."""
    length = arc_lengths(lane.polyline)[-1]
    if n <= 0:
        return []
    s = np.linspace(first_s, max(length - 3.0, first_s), n) + rng.uniform(-0.3, 0.3, n)
    pts, tan = sample_polyline(lane.polyline, s)
    normal = np.column_stack([-tan[:, 1], tan[:, 0]])
    side = np.where((np.arange(n) + start_index) % 2 == 0, 1.0, -1.0)[:, None]
    lateral = lane.width / 2.0 - 0.45
    xy = pts + side * lateral * normal
    h = FRUIT_BOX_SIZE[2]
    colour = TARGET_RGB if kind == "fruit_box" else DECOY_RGB
    out = []
    for i in range(n):
        z = float(terrain.height(xy[i, 0], xy[i, 1])) + h / 2
        out.append(WorldObject(f"{kind}_{i + 1}", kind, (float(xy[i, 0]), float(xy[i, 1]), z), FRUIT_BOX_SIZE,
                               float(np.arctan2(tan[i, 1], tan[i, 0])), colour))
    return out


def place_obstacles(lane: Lane, n: int, rng: np.random.Generator, terrain: Terrain) -> list[WorldObject]:
    """``n`` obstacles on the lane centre line: alternately a 0.5 m box and a person-sized cylinder."""
    if n <= 0:
        return []
    length = arc_lengths(lane.polyline)[-1]
    s = np.linspace(length * 0.35, length * 0.8, n) + rng.uniform(-0.5, 0.5, n)
    pts, tan = sample_polyline(lane.polyline, s)
    out = []
    for i in range(n):
        ground = float(terrain.height(pts[i, 0], pts[i, 1]))
        yaw = float(np.arctan2(tan[i, 1], tan[i, 0]))
        if i % 2 == 0:
            out.append(WorldObject(f"box_{i + 1}", "box", (float(pts[i, 0]), float(pts[i, 1]), ground + 0.25), (0.5, 0.5, 0.5), yaw, (120, 110, 100)))
        else:
            out.append(WorldObject(f"person_{i + 1}", "person", (float(pts[i, 0]), float(pts[i, 1]), ground + 0.875), (0.5, 0.5, 1.75), 0.0, (60, 60, 90)))
    return out


def add_objects(parts: MeshParts, objects: list[WorldObject]) -> None:
    for o in objects:
        kind = {"fruit_box": Kind.TARGET, "decoy_box": Kind.DECOY}.get(o.kind, Kind.OBSTACLE)
        if o.kind == "person":
            base = np.array([[o.centre[0], o.centre[1], o.centre[2] - o.size[2] / 2]])
            parts.add_cylinders(base, o.size[0] / 2, o.size[2], o.colour, kind, segments=16)
        else:
            parts.add_boxes(np.array([o.centre]), np.array([o.size]), np.array([o.yaw]), o.colour, kind)


def add_ground(parts: MeshParts, rows: list[RowLine], terrain: Terrain, rng: np.random.Generator, margin: float = 8.0) -> None:
    pts = np.vstack([r.polyline for r in rows])
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    xs, ys = np.arange(lo[0], hi[0] + 0.5, 0.5), np.arange(lo[1], hi[1] + 0.5, 0.5)
    gx, gy = np.meshgrid(xs, ys)
    n_tri = 2 * (xs.size - 1) * (ys.size - 1)
    colours = np.array([105, 90, 60]) * rng.uniform(0.8, 1.15, (n_tri, 1))
    parts.add_height_field(xs, ys, terrain.height(gx, gy), colours, Kind.GROUND)


# ----------------------------------------------------------------------------------- build


def _ground_tilt(cfg: SimConfig, rows: list[RowLine]) -> tuple[float, float]:
    """(dz/dx, dz/dy) of a field rising ``ground_grade_deg`` along the rows and
    ``ground_cross_slope_deg`` to their left."""
    p = rows[0].polyline
    d = (p[-1] - p[0]) / np.linalg.norm(p[-1] - p[0])
    g, c = np.tan(np.radians(cfg.ground_grade_deg)), np.tan(np.radians(cfg.ground_cross_slope_deg))
    return float(g * d[0] - c * d[1]), float(g * d[1] + c * d[0])


def build_world(kind: str, cfg: SimConfig, seed: int, *, vines_csv: str | Path | None = None, lane: int | None = None,
                targets: int = 1, decoys: int = 0, obstacles: int = 0) -> World:
    """Build a world; ``lane`` picks the driven lane (default: the middle one)."""
    if kind not in WORLDS:
        raise InputError(f"unknown world '{kind}' (one of {', '.join(WORLDS)})")
    rng = np.random.default_rng(seed)
    origin = GeoOrigin(cfg.origin_lat, cfg.origin_lon, cfg.origin_alt)
    if kind == "straight":
        rows = straight_rows(cfg, cfg.row_spacing)
    elif kind == "pergola":
        rows = straight_rows(cfg, cfg.pergola_row_spacing)
    elif kind == "curved":
        rows = curved_rows(cfg)
    elif kind == "orchard":
        rows = straight_rows(dataclasses.replace(cfg, vine_spacing=cfg.orchard_tree_spacing), cfg.orchard_row_spacing)
    else:
        if vines_csv is None:
            raise InputError("the riseholme world needs --vines FILE (a CSV of surveyed vine positions)")
        rows, origin = surveyed_rows(vines_csv)
    if len(rows) < 2:
        raise InputError("a world needs at least two rows (sim.rows >= 2)")
    lanes = lanes_between(rows)
    drive = len(lanes) // 2 if lane is None else lane
    if not 0 <= drive < len(lanes):
        raise InputError(f"--lane {drive} out of range: this world has lanes 0..{len(lanes) - 1}")
    terrain = random_terrain(rng, cfg.terrain_roughness, tilt=_ground_tilt(cfg, rows))
    pergola = kind == "pergola"
    parts = MeshParts()
    add_ground(parts, rows, terrain, rng)
    for row in rows:
        if kind == "orchard":
            add_bare_trees(parts, row, cfg, terrain, rng)
        else:
            add_row(parts, row, cfg, terrain, rng, pergola)
        if cfg.stray_branches > 0:
            add_stray_branches(parts, row, cfg, terrain, rng)
    if pergola:
        add_pergola_roof(parts, rows, cfg, terrain, rng)
    add_grass(parts, lanes, cfg, terrain, rng)
    boxes = place_fruit_boxes(lanes[drive], targets, "fruit_box", 4.0, rng, terrain)
    boxes += place_fruit_boxes(lanes[drive], decoys, "decoy_box", 6.0, rng, terrain, start_index=1)
    obst = place_obstacles(lanes[drive], obstacles, rng, terrain)
    add_objects(parts, boxes + obst)
    v, t, c, k = parts.arrays()
    return World(kind, origin, rows, lanes, drive, boxes, obst, terrain, pergola, v, t, c, k)
