"""Low obstacles (issue 15): solid bodies from 0.15 m are obstacles for every sensor, grass is not.

Simulated scenes (``rowbag.sim.obstacle_scenes``), a few frames each at 2-3.6 m from the body so
the tests stay fast; the full sweep is ``benchmarks/obstacles.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from rowbag.config import RowsConfig
from rowbag.perceive import RowDetector, low_obstacles
from rowbag.sim.obstacle_scenes import BODY_AT, _to_body, approach_frames, build_scene, score

SENSORS = ("vlp16", "os1", "d435", "d455")
# frames at these distances from the body (base_link): inside every sensor's view of a 0.15 m box
# (the VLP-16's lowest beam reaches 0.15 m above the ground at ~2.2 m)
NEAR, FAR = 2.4, 3.6


def frames(scene, sensor, start=BODY_AT - FAR, stop=BODY_AT - NEAR, step=0.4):
    return list(approach_frames(scene, sensor, start=start, stop=stop, step=step))


@pytest.mark.parametrize("sensor", SENSORS)
@pytest.mark.parametrize("body", ["box_0.15", "box_0.30", "lying_person", "stone", "post"])
def test_low_body_is_an_obstacle(sensor, body):
    scene = build_scene(body, "none", seed=1)
    det = RowDetector(RowsConfig())
    hits = [score(scene, f, det.detect(f.xyz, f.sensor_to_base, f.stamp).obstacles).hit for f in frames(scene, sensor)]
    assert np.mean(hits) >= 0.75, hits


@pytest.mark.parametrize("sensor", SENSORS)
@pytest.mark.parametrize("vegetation", ["short_grass", "tall_grass", "grass_patches"])
def test_vegetation_is_not_an_obstacle(sensor, vegetation):
    scene = build_scene(None, vegetation, seed=1)
    det = RowDetector(RowsConfig())
    fs = frames(scene, sensor, start=1.5, stop=6.3, step=0.6)
    false = [score(scene, f, det.detect(f.xyz, f.sensor_to_base, f.stamp).obstacles).false_on_path for f in fs]
    assert sum(false) <= 1, false


def test_thesis_threshold_is_blind_below_min_height():
    """``obstacle_low: false`` is the thesis' single threshold: a 0.30 m box is not seen."""
    scene = build_scene("box_0.30", "none", seed=1)
    fs = frames(scene, "d435")
    on = RowDetector(RowsConfig())
    off = RowDetector(RowsConfig(obstacle_low=False))
    hit_on = [score(scene, f, on.detect(f.xyz, f.sensor_to_base, f.stamp).obstacles).hit for f in fs]
    hit_off = [score(scene, f, off.detect(f.xyz, f.sensor_to_base, f.stamp).obstacles).hit for f in fs]
    assert all(hit_on) and not any(hit_off)


def test_local_ground_follows_a_slope_and_ignores_a_box_top():
    """A 6 % slope along x with a 0.3 m box top on it: the ground is the slope, the box is not."""
    cfg = RowsConfig()
    rng = np.random.default_rng(0)
    xy = np.column_stack([rng.uniform(0.2, 4.4, 20000), rng.uniform(-1.1, 1.1, 20000)])
    z = 0.06 * xy[:, 0] + rng.normal(0, 0.005, len(xy))
    top = (np.abs(xy[:, 0] - 2.0) < 0.25) & (np.abs(xy[:, 1]) < 0.25)
    z[top] += 0.30
    pts = np.column_stack([xy, z]).astype(np.float32)
    g = low_obstacles.local_ground(pts, cfg, 0.0, -1.2, 4.5, 1.2)
    assert g is not None
    ground = g.at(pts)
    err = ground[~top] - 0.06 * xy[~top, 0]
    assert np.percentile(np.abs(err), 95) < 0.035
    assert np.min(pts[top, 2] - ground[top]) > 0.15  # the box stands out by more than the clearance


def test_a_smooth_face_is_solid_and_scattered_blades_are_not():
    cfg = RowsConfig()
    sensor = np.array([0.1, 0.0, 0.75])
    # a box face at x = 3 m, 0.3 m wide, 0.05-0.25 m high, sampled like a LIDAR ring (0.2 deg)
    az = np.radians(np.arange(-2.8, 2.8, 0.2))
    rows = [np.column_stack([np.full(az.size, 3.0), 2.9 * np.tan(az), np.full(az.size, h)]) for h in (0.08, 0.2)]
    face = np.vstack(rows)
    keep = low_obstacles.solid_faces(face, face[:, 2], sensor, cfg)
    upper = face[:, 2] > cfg.obstacle_min_body_height
    assert keep[upper].mean() > 0.9  # a run is judged by its own front: the 0.08 m ring is too low
    assert not keep[~upper].any()
    # the same ring through blades at random depths (2.5-3.5 m)
    rng = np.random.default_rng(1)
    blades = face.copy()
    blades[:, 0] = rng.uniform(2.5, 3.5, len(blades))
    assert not low_obstacles.solid_faces(blades, blades[:, 2], sensor, cfg).any()


def test_a_bins_front_is_its_first_point_of_equal_range():
    """Of two points at the same range in one bin, the first in the input is the front whose
    height counts (what a stable sort by bin and range gives; the fast path must keep it)."""
    cfg = RowsConfig()
    sensor = np.array([0.1, 0.0, 0.75])
    az = np.radians(np.arange(-2.8, 2.8, 0.2))
    ring = np.column_stack([np.full(az.size, 3.0), 2.9 * np.tan(az), np.full(az.size, 0.2)])
    pts = np.repeat(ring, 2, axis=0)  # each point twice: same bin, same range
    low, high = 0.5 * cfg.obstacle_min_body_height, 2.0 * cfg.obstacle_min_body_height
    assert not low_obstacles.solid_faces(pts, np.tile([low, high], az.size), sensor, cfg).any()
    assert low_obstacles.solid_faces(pts, np.tile([high, low], az.size), sensor, cfg).mean() > 0.9


def test_local_ground_cells_take_their_lowest_point_below_the_top():
    """Each cell's bottom is its lowest point's layer; points above ``top`` never count: a tile
    with one cell of ground and others holding only points above top has no ground estimate."""
    cfg = RowsConfig()
    rng = np.random.default_rng(3)
    xy = rng.uniform([0.0, -1.2], [4.5, 1.2], (6000, 2))
    pts = np.column_stack([xy, rng.uniform(0.0, 0.02, len(xy))]).astype(np.float32)
    high = np.column_stack([rng.uniform([0.0, -1.2], [4.5, 1.2], (3000, 2)), np.full(3000, 0.6)]).astype(np.float32)
    g = low_obstacles.local_ground(np.vstack([pts, high]), cfg, 0.0, -1.2, 4.5, 1.2)
    ref = low_obstacles.local_ground(pts, cfg, 0.0, -1.2, 4.5, 1.2)
    assert g is not None and ref is not None
    assert np.array_equal(g.height, ref.height)  # the points above top change nothing
    assert np.all(np.abs(g.height - 0.0125) < 0.02)  # the lowest layer of flat ground at z 0-0.02
    # one ground cell per 0.3 m tile (its corner), the tile's other cells only above top
    tx, ty = np.meshgrid(np.arange(15) * 0.3, np.arange(8) * 0.3 - 1.2, indexing="ij")
    corners = np.column_stack([tx.ravel() + 0.025, ty.ravel() + 0.025, np.full(tx.size, 0.01)])
    above = np.column_stack([tx.ravel() + 0.175, ty.ravel() + 0.175, np.full(tx.size, 0.6)])
    assert low_obstacles.local_ground(np.vstack([corners, above]).astype(np.float32), cfg, 0.0, -1.2, 4.5, 1.2) is None


@pytest.mark.parametrize("sensor", ["vlp16", "d435"])
def test_view_sees_the_ground_free_and_not_the_box_or_what_is_out_of_view(sensor):
    """The per-frame ``ObstacleView`` (negative evidence for the obstacle memory): the open lane
    before a 0.30 m box is seen free, the box's top is seen but never free, the place hidden
    behind it and the place under the sensor's near limit are not seen."""
    scene = build_scene("box_0.30", "none", seed=1)
    f = frames(scene, sensor, start=BODY_AT - 3.0, stop=BODY_AT - 3.0)[0]
    res = RowDetector(RowsConfig()).detect(f.xyz, f.sensor_to_base, f.stamp)
    v = res.view
    assert v is not None and v.free.sum() > 20 and not (v.free & ~v.seen).any()
    x_face = BODY_AT - float(f.base_to_world[0, 3])  # the box's near face, rover frame
    box = np.array([[x_face + 0.2, 0.0], [x_face + 0.35, 0.1]])
    behind = np.array([[x_face + 0.8, 0.0]])  # the box's shadow on the ground
    near = np.array([[0.6 if sensor == "d435" else 1.2, 0.0]])  # below the view
    xs = np.arange(1.0, x_face - 0.1, 0.05)
    before = np.column_stack([xs, np.zeros_like(xs)])  # the open lane in front of it
    assert not v.shows_free(box).any() and v.shows_free(before).any()
    assert not v.covers(behind).any() and not v.covers(near).any()


def _ring_scan(porous: bool, sensor: np.ndarray, seed: int = 0) -> np.ndarray:
    """A LIDAR scan (rings every 2 deg from -15 deg, 0.2 deg azimuth steps) of flat ground
    (z = 0) with a 0.4 m wide, 0.25 m high front face at x = 3 m, 0.4 m deep. ``porous``: the
    face is a weed clump instead, its leaves in 2 of every 4 azimuth steps, the other rays
    passing through to the ground (or the top) behind."""
    rng = np.random.default_rng(seed)
    el = np.radians(np.arange(-15.0, -4.0, 2.0))[:, None]
    az = np.radians(np.arange(-5.0, 5.0, 0.2))[None, :]
    el, az = np.broadcast_arrays(el, az)
    dx, dy, dz = np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)
    t_face = (3.0 - sensor[0]) / dx
    hit_face = (np.abs(sensor[1] + t_face * dy) <= 0.2) & (sensor[2] + t_face * dz <= 0.25)
    if porous:
        hit_face &= (np.arange(az.shape[1]) % 4 < 2)[None, :]
        t_face = t_face + rng.uniform(0.0, 0.01, t_face.shape)  # leaves at slightly different depths
    t_ground = -sensor[2] / dz
    t_top = (0.25 - sensor[2]) / dz  # the body's top (a clump has leaves up there too)
    on_top = (sensor[0] + t_top * dx >= 3.0) & (sensor[0] + t_top * dx <= 3.4) & (np.abs(sensor[1] + t_top * dy) <= 0.2)
    t = np.where(hit_face & (t_face < t_ground), t_face, np.where(on_top & (t_top < t_ground), t_top, t_ground))
    return (sensor + np.stack([dx, dy, dz], -1) * t[..., None]).reshape(-1, 3).astype(np.float32)


def test_a_face_seen_through_is_a_weed_clump():
    """Rays below a weed clump's leaves reach the ground behind it; a box's face hides that
    ground. The clump's leaves make as continuous a front as the box's in their ring (the
    face test alone, see-through off, takes both), the see-through test keeps the box only."""
    sensor = np.array([0.1, 0.0, 0.75])
    on = RowsConfig()
    off = RowsConfig(obstacle_face_max_see_through=1.0)
    box, clump = _ring_scan(False, sensor), _ring_scan(True, sensor)
    for cfg in (on, off):
        obs = low_obstacles.low_obstacles(box, box[:, 2], sensor, cfg)
        assert len(obs) >= 8 and np.all((obs[:, 0] > 2.95) & (obs[:, 0] < 3.45))  # the face and the top
    assert len(low_obstacles.low_obstacles(clump, clump[:, 2], sensor, off)) >= 4
    assert len(low_obstacles.low_obstacles(clump, clump[:, 2], sensor, on)) == 0


@pytest.mark.parametrize("sensor,seed,start,stop", [("os1", 1, 6.2, 7.6), ("vlp16", 0, 5.9, 7.3)])
def test_weed_clumps_that_were_obstacles_are_not(sensor, seed, start, stop):
    """Weeds (``benchmarks/obstacles.py``'s worst case): frames whose clumps gave obstacle points
    on the path without the see-through test give none with it."""
    scene = build_scene(None, "weeds", seed=seed)
    fs = frames(scene, sensor, start=start, stop=stop, step=0.2)
    on = RowDetector(RowsConfig())
    off = RowDetector(RowsConfig(obstacle_face_max_see_through=1.0))
    false_off = [score(scene, f, off.detect(f.xyz, f.sensor_to_base, f.stamp).obstacles).false_on_path for f in fs]
    false_on = [score(scene, f, on.detect(f.xyz, f.sensor_to_base, f.stamp).obstacles).false_on_path for f in fs]
    assert sum(false_off) >= 2 and not any(false_on), (false_off, false_on)


def _ground_rays(noise, seed=0):
    """A flat ground (z = 0) seen from 0.5 m up through a 0.44 deg pixel grid (a decimated
    D435), ranges 1.3-4.6 m, with a range std of ``noise(r)``."""
    rng = np.random.default_rng(seed)
    az = np.radians(np.arange(-30.0, 30.0, 0.44))
    el = np.radians(np.arange(-np.degrees(np.arctan2(0.5, 1.3)), -np.degrees(np.arctan2(0.5, 4.6)), 0.44))
    A, E = np.meshgrid(az, el)
    dist = 0.5 / np.sin(-E)  # along the ray to the ground
    dist = dist + rng.standard_normal(dist.shape) * noise(dist)
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1) * dist[..., None]
    return (d.reshape(-1, 3) + [0.0, 0.0, 0.5]).astype(np.float32)


def test_range_noise_is_the_range_squared_part_of_the_ground_scatter():
    """Stereo-like noise (std 0.005 r^2) is measured from the cloud; a LIDAR's constant noise
    (1.5 cm), or none, gives 0, so nothing changes for them."""
    cfg = RowsConfig()
    sensor = np.array([0.0, 0.0, 0.5])
    for noise, lo, hi in ((lambda r: 0.005 * r * r, 0.0035, 0.006), (lambda r: 0.015 + 0 * r, 0.0, 0.0),
                          (lambda r: 0 * r, 0.0, 0.0)):
        g = _ground_rays(noise)
        k = low_obstacles.range_noise(g, np.ones(len(g), bool), sensor, cfg)
        assert lo <= k <= hi, (k, lo, hi)


def test_column_median_smooths_a_noisy_face_and_keeps_blades():
    """A face's per-bin noise is averaged down its column; blades at their own depths (one
    depth per column, as vertical blades) keep them; near bins are left alone."""
    rng = np.random.default_rng(0)
    face = 3.7 + 0.07 * rng.standard_normal((8, 30))
    out = low_obstacles._column_median(face, 3, 2.0)
    assert np.abs(np.diff(out, axis=1)).mean() < 0.6 * np.abs(np.diff(face, axis=1)).mean()
    blades = np.repeat(3.5 + rng.uniform(-0.2, 0.2, (1, 30)), 8, axis=0)
    assert np.array_equal(low_obstacles._column_median(blades, 3, 2.0), blades)
    assert np.array_equal(low_obstacles._column_median(face, 3, 4.5), face)


def test_far_stereo_faces_are_obstacles():
    """At 3.3-4 m a D435's depth noise (6-8 cm) breaks a low face into runs too rough for the
    fixed tolerances; with the cloud's own noise estimate (wider tolerances, fronts smoothed down
    their columns) more are solid (seeds 0, 1, a 0.15 m box, a stone and a post: 33 vs 28 of 48
    frames)."""
    off = RowsConfig(obstacle_face_noise_scale=0.0, obstacle_face_smooth_rows=0)
    hits_on = hits_off = 0
    for body in ("box_0.15", "stone", "post"):
        for seed in (0, 1):
            scene = build_scene(body, "none", seed=seed)
            for f in approach_frames(scene, "d435", start=BODY_AT - 4.0, stop=BODY_AT - 3.3, step=0.1, seed=seed):
                det_on, det_off = RowDetector(RowsConfig()), RowDetector(off)
                hits_on += score(scene, f, det_on.detect(f.xyz, f.sensor_to_base, f.stamp).obstacles).hit
                hits_off += score(scene, f, det_off.detect(f.xyz, f.sensor_to_base, f.stamp).obstacles).hit
    assert hits_on >= hits_off + 4 and hits_on >= 32, (hits_on, hits_off)


def test_blind_zone_ground_is_not_a_box_top():
    """A LIDAR's lowest beam lands on a 0.4 m box's top 1.5-1.9 m ahead and reaches the ground
    only from 3 m: the tiles around the box have no data. The ground between it and the footprint
    is bounded from base_link z = 0 (``obstacle_ground_blind_grade``), so the box's top is
    clipped like any tile above its neighbour; without the bound it was the ground."""
    rng = np.random.default_rng(0)
    xy = np.column_stack([rng.uniform(3.0, 4.4, 8000), rng.uniform(-1.1, 1.1, 8000)])
    ground = np.column_stack([xy, rng.normal(0.0, 0.005, len(xy))])
    top = np.column_stack([rng.uniform(1.5, 1.9, 800), rng.uniform(-0.2, 0.2, 800), np.full(800, 0.40)])
    face = np.column_stack([np.full(200, 1.5), rng.uniform(-0.2, 0.2, 200), rng.uniform(0.30, 0.40, 200)])
    pts = np.concatenate([ground, top, face]).astype(np.float32)
    body = slice(len(ground), len(pts))
    h = {}
    for grade in (0.08, -1.0):
        cfg = RowsConfig(obstacle_ground_blind_grade=grade)
        g = low_obstacles.local_ground(pts, cfg, 0.0, -1.2, 4.5, 1.2)
        h[grade] = pts[body, 2] - g.at(pts[body])
        assert np.percentile(np.abs(pts[: len(ground), 2] - g.at(pts[: len(ground)])), 95) < 0.03
    assert np.median(h[0.08]) > 0.15  # the body stands out
    assert np.median(h[-1.0]) < RowsConfig().obstacle_min_body_height  # off: the ground was about its top


@pytest.mark.parametrize("sensor,body,seed,near,far", [("vlp16", "box_0.40", 0, 1.2, 1.6),
                                                         ("vlp16", "box_0.30", 0, 1.6, 1.7)])
def test_a_body_in_the_lidar_blind_zone_is_an_obstacle(sensor, body, seed, near, far):
    """Close in, a VLP-16 on its mast sees no ground beside a box (its lowest beam lands on the
    box): with the blind-zone bound every frame that sees the box finds it, without none did."""
    scene = build_scene(body, "none", seed=seed)
    fs = list(approach_frames(scene, sensor, start=BODY_AT - far, stop=BODY_AT - near, step=0.1, seed=seed))
    hits = {}
    for grade in (0.08, -1.0):
        det = RowDetector(RowsConfig(obstacle_ground_blind_grade=grade))
        s = [score(scene, f, det.detect(f.xyz, f.sensor_to_base, f.stamp).obstacles) for f in fs]
        hits[grade] = [x.hit for x in s if x.body_points >= 3]
    assert hits[0.08] and all(hits[0.08]) and not any(hits[-1.0]), hits


def test_grow_bodies_fills_the_body_and_stops_at_the_grow_distance():
    """A face test that passed only part of a box (a blade in front of it split the run): the
    growth takes the box's other candidates, and along a strip of candidates (grass touching
    the box) it stops ``obstacle_body_grow`` (+ one cell) beyond the face."""
    rng = np.random.default_rng(0)
    box = np.column_stack([rng.uniform(3.0, 3.4, 600), rng.uniform(-0.2, 0.2, 600)])
    strip = np.column_stack([np.linspace(3.4, 4.4, 200), rng.uniform(-0.02, 0.02, 200)])  # touches the box
    alone = np.array([[3.2, 0.6], [3.25, 0.62]])  # candidates 0.4 m off the box: not connected
    xy = np.vstack([box, strip, alone])
    face = np.zeros(len(xy), bool)
    face[: len(box)] = (box[:, 0] < 3.05) & (box[:, 1] < 0.08)  # the piece of front face that passed
    height = np.full(len(xy), 0.2)
    grown = low_obstacles.grow_bodies(xy, height, face, 0.15, 0.05, 0.1)
    assert grown[: len(box)][box[:, 0] < 3.15].all()  # the box's front 0.15 m, across the split
    assert not grown[: len(box)][box[:, 0] > 3.35].any()  # not its back: beyond the grow distance
    along = xy[len(box) : len(box) + len(strip)][grown[len(box) : len(box) + len(strip)], 0]
    assert along.size == 0 or along.max() <= 3.05 + 0.15 + 0.05 * np.sqrt(2) + 0.05 + 1e-9
    assert not grown[-2:].any()
    assert (low_obstacles.grow_bodies(xy, height, face, 0.0, 0.05, 0.1) == face).all()  # 0: off
    assert not low_obstacles.grow_bodies(xy, height, np.zeros(len(xy), bool), 0.15, 0.05, 0.1).any()  # no face
    low = np.where(np.arange(len(xy)) < len(box), 0.08, 0.2)  # the box's other points: ground noise height
    assert (low_obstacles.grow_bodies(xy, low, face, 0.15, 0.05, 0.1)[: len(box)] == face[: len(box)]).all()


def test_obstacle_points_cover_a_box_behind_a_blade():
    """A 0.20 m box among grass patches seen by a D435 from 0.9-2.5 m (seed 1: a blade stands
    in front of its left half): the obstacle points span most of its width, not only the face run
    left of the blade. Without the growth they cover ~60 % (the closed-loop rover then passed
    0.19 m from the box with the NMPC's R = 0.35 m kept to the points it had)."""
    scene = build_scene("box_0.20", "grass_patches", seed=1)
    half = np.asarray(scene.body.size[:2]) / 2

    def cover(grow: float) -> float:
        det = RowDetector(RowsConfig(obstacle_body_grow=grow))
        out = []
        for f in frames(scene, "d435", start=BODY_AT - 2.5, stop=BODY_AT - 0.9, step=0.4):
            o = det.detect(f.xyz, f.sensor_to_base, f.stamp).obstacles
            w = np.column_stack([o, np.zeros(len(o))]) @ f.base_to_world[:3, :3].T + f.base_to_world[:3, 3]
            d = _to_body(scene.body, w)
            on = (np.abs(d[:, 0]) <= half[0] + 0.1) & (np.abs(d[:, 1]) <= half[1] + 0.1)
            out.append(0.0 if not on.any() else
                       (min(d[on, 1].max(), half[1]) - max(d[on, 1].min(), -half[1])) / (2 * half[1]))
        return float(np.median(out))

    assert cover(RowsConfig().obstacle_body_grow) >= 0.85
    assert cover(0.0) < 0.75


def test_an_occluder_is_a_dip_below_both_sides_and_a_bodys_near_corner_is_not():
    """A blade in front of a face is nearer than the fronts on both sides of it; the near corner
    of an oblique stone (a V of fronts, one pixel every 2 bins) is nearer than the farthest front
    within the gap only on one side of each neighbour. Either rule empties the blade; only the
    both-sides rule keeps the corner."""
    e = low_obstacles._EMPTY
    cfg = RowsConfig()
    corner = np.array([[3.42, e, 3.38, e, 3.29, e, 3.36, e, 3.44, e, 3.51]])
    blade = np.array([[3.40, e, 3.41, e, 3.05, e, 3.40, e, 3.42, e, 3.41]])
    for both in (False, True):
        assert low_obstacles._without_occluders(blade, cfg, both_sides=both)[0, 4] == e
    assert low_obstacles._without_occluders(corner, cfg, both_sides=False)[0, 4] == e
    assert low_obstacles._without_occluders(corner, cfg, both_sides=True)[0, 4] == corner[0, 4]


def test_stereo_face_points_are_reported_at_the_smoothed_face():
    """A D435's depth noise at 2.5-4 m scatters a box face's pixels ~0.1 m in front of it; the
    face test's smoothed range puts the reported points back on the face (0.30 m box, seeds 0-1:
    frames with points more than 0.1 m in front of the face 16 -> 1 of 32, p95 0.088 -> 0.057 m)."""
    in_front: dict[bool, list[float]] = {False: [], True: []}
    far_frames = {False: 0, True: 0}
    for seed in (0, 1):
        scene = build_scene("box_0.30", "none", seed=seed)
        half = np.asarray(scene.body.size[:2]) / 2
        dets = {p: RowDetector(RowsConfig(obstacle_face_project=p)) for p in (False, True)}
        for f in approach_frames(scene, "d435", start=BODY_AT - 4.0, stop=BODY_AT - 2.5, step=0.1, seed=seed):
            for p, det in dets.items():
                o = det.detect(f.xyz, f.sensor_to_base, f.stamp).obstacles
                w = np.column_stack([o, np.zeros(len(o))]) @ f.base_to_world[:3, :3].T + f.base_to_world[:3, 3]
                loc = _to_body(scene.body, w)
                ahead = (-loc[:, 0] - half[0])[np.abs(loc[:, 1]) <= half[1]]
                in_front[p] += ahead.tolist()
                far_frames[p] += bool((ahead > 0.1).any())
    assert far_frames[True] <= far_frames[False] // 2, far_frames
    assert np.percentile(in_front[True], 95) < 0.8 * np.percentile(in_front[False], 95)


def _narrow_face_scan(el_offset_deg: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A level VLP-16 (rings at odd whole degrees from -15, plus ``el_offset_deg``; 0.2 deg azimuth
    steps, 1.5 cm range noise) 0.75 m up, seeing flat ground and a post-like face 0.15 m wide and
    0.6 m high 0.7 m ahead of it: close in, only the lowest rings reach it."""
    rng = np.random.default_rng(seed)
    sensor = np.array([0.1, 0.0, 0.75])
    el = np.radians(np.arange(-15.0, -4.0, 2.0) + el_offset_deg)[:, None]
    az = np.radians(np.arange(-30.0, 30.0, 0.2))[None, :]
    el, az = np.broadcast_arrays(el, az)
    dx, dy, dz = np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)
    t_face = 0.7 / dx
    hit = (np.abs(t_face * dy) <= 0.075) & (sensor[2] + t_face * dz <= 0.6)
    t = np.where(hit, t_face, -sensor[2] / dz) + rng.normal(0.0, 0.015, dx.shape)
    return (sensor + np.stack([dx, dy, dz], -1) * t[..., None]).reshape(-1, 3).astype(np.float32), sensor


@pytest.mark.parametrize("el_offset_deg", [0.0, 0.06, -0.06, 0.125, 0.2])
def test_a_narrow_face_close_in_does_not_depend_on_the_bins_phase(el_offset_deg):
    """A ring whose elevation lies on a bin edge was split by round-off over two bin rows, each
    with gaps, and a 0.15 m post 0.7 m ahead of a VLP-16 was missed; with the bin edges put
    between the rings (``_edge_phase``) the face is found wherever the rings fall."""
    pts, sensor = _narrow_face_scan(el_offset_deg)
    obs = low_obstacles.low_obstacles(pts, pts[:, 2], sensor, RowsConfig())
    assert len(obs) >= 4 and np.all(np.abs(obs[:, 0] - 0.8) < 0.1) and np.all(np.abs(obs[:, 1]) < 0.12), obs


def test_a_post_close_in_is_an_obstacle_for_a_vlp16():
    """The VLP-16 approach frames 0.6-1.0 m from the post (its top and upper face in the lowest
    rings) that were missed while the bin edges fell on its rings."""
    scene = build_scene("post", "none", seed=0)
    det = RowDetector(RowsConfig())
    fs = frames(scene, "vlp16", start=BODY_AT - 1.0, stop=BODY_AT - 0.6, step=0.1)
    scores = [score(scene, f, det.detect(f.xyz, f.sensor_to_base, f.stamp).obstacles) for f in fs]
    assert all(s.hit for s in scores if s.body_points >= 3), [(s.body_distance, s.hit) for s in scores]


def test_bin_edges_fall_between_rings():
    step = 0.25
    rings = np.radians(np.arange(-15.0, 16.0, 2.0)) / np.radians(step)  # whole multiples of the bin
    u = np.repeat(rings, 50) + np.random.default_rng(0).normal(0.0, 1e-9, rings.size * 50)
    assert abs(low_obstacles._edge_phase(u) - 0.5) < 0.01
    assert abs(low_obstacles._edge_phase(u + 0.3) - 0.8) < 0.01
    os1 = np.repeat(np.radians(np.linspace(-22.5, 22.5, 64)) / np.radians(step), 20)  # every 7th beam on an edge
    p = low_obstacles._edge_phase(os1)
    frac = (os1 - p) - np.floor(os1 - p)
    assert np.min(np.minimum(frac, 1.0 - frac)) > 0.06  # every beam at least ~0.07 bin from an edge
    spread = np.random.default_rng(1).uniform(-40.0, 0.0, 5000)  # a camera's pixels: edges at 0
    assert low_obstacles._edge_phase(spread) == 0.0


def test_approach_frames_take_a_tilted_lidar_mount():
    scene = build_scene("box_0.30", "none", seed=0)
    level = next(iter(approach_frames(scene, "vlp16", start=4.0, stop=4.0)))
    tilted = next(iter(approach_frames(scene, "vlp16", start=4.0, stop=4.0, lidar_rpy_deg=(2.0, 3.0, 0.0))))
    assert np.allclose(level.sensor_to_base[:3, :3], np.eye(3))
    z_axis = tilted.sensor_to_base[:3, 2]
    assert abs(np.degrees(np.arccos(z_axis[2])) - np.hypot(2.0, 3.0)) < 0.1
    assert z_axis[0] > 0.0  # pitched nose down: the spin axis leans forward
