"""Simulated worlds: vine CSV → rows, layouts, determinism, the surveyed Riseholme vineyard."""

from __future__ import annotations

import numpy as np
import pytest

from rowbag.config import SimConfig
from rowbag.errors import InputError
from rowbag.sim.geo_origin import GeoOrigin
from rowbag.sim.mesh import Kind
from rowbag.sim.vines import centroid_origin, read_vines_csv, row_spacings, rows_from_vines
from rowbag.sim.world import arc_lengths, build_world

SMALL = SimConfig(rows=3, row_length=8.0)


def _csv(tmp_path, rows: int = 3, vines: int = 5, spacing: float = 2.0, heading_deg: float = 30.0):
    """A synthetic survey: rows ``spacing`` apart, vines 1.5 m apart, along ``heading_deg`` (from east)."""
    origin = GeoOrigin(45.0, 7.0)
    h = np.radians(heading_deg)
    d, n = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
    lines = ["Vine ID,Latitude,Longitude,Vine Row,Variety"]
    for r in range(rows):
        for k in range(vines):
            x, y = d * 1.5 * k + n * spacing * r
            lat, lon = origin.world_to_latlon(x, y)
            lines.append(f"R{r + 1}V{k + 1},{float(lat):.9f},{float(lon):.9f},row_{r + 1},Pinot")
    p = tmp_path / "vines.csv"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_vine_csv_rows_spacing_and_heading(tmp_path):
    vines = read_vines_csv(_csv(tmp_path))
    rows = rows_from_vines(vines, centroid_origin(vines))
    assert [r.name for r in rows] == ["row_1", "row_2", "row_3"]
    np.testing.assert_allclose(row_spacings(rows), 2.0, atol=0.01)
    assert all(abs(r.vine_spacing() - 1.5) < 0.01 for r in rows)
    heading = np.degrees(np.arctan2(rows[0].direction[1], rows[0].direction[0]))
    assert abs(heading - 30.0) < 1.0  # grid vs true north differ by the meridian convergence only


def test_vine_csv_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_vines_csv(tmp_path / "missing.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("Vine ID,Lat,Lon\nA,1,2\n")
    with pytest.raises(InputError, match="lacks column"):
        read_vines_csv(bad)
    bad.write_text("Vine ID,Latitude,Longitude,Vine Row\nA,north,2,row_1\n")
    with pytest.raises(InputError, match="line 2"):
        read_vines_csv(bad)


def test_straight_world_layout_and_determinism():
    a = build_world("straight", SMALL, seed=3, targets=2, decoys=1, obstacles=1)
    b = build_world("straight", SMALL, seed=3, targets=2, decoys=1, obstacles=1)
    c = build_world("straight", SMALL, seed=4, targets=2, decoys=1, obstacles=1)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.colours, b.colours)
    assert not np.array_equal(a.vertices, c.vertices)
    assert len(a.lanes) == 2 and all(abs(ln.width - SMALL.row_spacing) < 1e-9 for ln in a.lanes)
    kinds = set(np.unique(a.kinds).tolist())
    assert {Kind.GROUND, Kind.TRUNK, Kind.POLE, Kind.FOLIAGE, Kind.TARGET, Kind.DECOY, Kind.OBSTACLE} <= kinds
    assert Kind.CANOPY not in kinds
    # fruit boxes sit beside the driven lane, inside it, not on the centre line
    lane_y = a.lane.polyline[0, 1]
    for t in a.targets:
        assert 0.3 < abs(t.centre[1] - lane_y) < SMALL.row_spacing / 2
    assert a.targets[0].colour == (255, 110, 0)


def test_curved_and_pergola_worlds():
    cfg = SimConfig(rows=4, row_length=10.0, curve_radius=15.0)
    w = build_world("curved", cfg, seed=0)
    lane = w.lane.polyline
    assert abs(arc_lengths(lane)[-1] - 10.0) < 0.05
    radius = np.linalg.norm(lane - np.array([0.0, 15.0]), axis=1)
    np.testing.assert_allclose(radius, 15.0, atol=0.01)  # the middle lane has the configured radius
    p = build_world("pergola", SimConfig(rows=3, row_length=6.0), seed=0)
    assert p.pergola and (p.kinds == Kind.CANOPY).any()
    assert abs(p.lane.width - 4.0) < 1e-9


def test_bad_world_options():
    with pytest.raises(InputError, match="unknown world"):
        build_world("moon", SMALL, 0)
    with pytest.raises(InputError, match="--vines"):
        build_world("riseholme", SMALL, 0)
    with pytest.raises(InputError, match="out of range"):
        build_world("straight", SMALL, 0, lane=7)


def test_riseholme_world_from_survey(riseholme_dir):
    csv = riseholme_dir / "vines_latlon.csv"
    vines = read_vines_csv(csv)
    assert len(vines) == 120
    rows = rows_from_vines(vines, centroid_origin(vines))
    assert len(rows) == 10
    spacing = row_spacings(rows)
    assert abs(float(np.median(spacing)) - 2.5) < 0.05 and spacing.min() > 2.4 and spacing.max() < 2.6
    assert abs(float(np.median([r.vine_spacing() for r in rows])) - 1.4) < 0.05
    assert all(14.5 < r.length < 16.5 for r in rows)
    w = build_world("riseholme", SimConfig(), seed=0, vines_csv=csv)
    assert w.origin.utm_zone == "30N" and len(w.lanes) == 9
    assert abs(float(np.median([ln.width for ln in w.lanes])) - 2.5) < 0.05
    d = w.lane.polyline[-1] - w.lane.polyline[0]
    compass = np.degrees(np.arctan2(d[0], d[1])) % 180.0  # rows run ≈ 170 / 350 deg
    assert abs(compass - 170.0) < 3.0


def test_simulate_riseholme_from_vines_csv(riseholme_dir, tmp_path):
    import json

    from rowbag.config import Config
    from rowbag.sim.simulate import SimOptions, simulate

    opts = SimOptions(world="riseholme", vines=riseholme_dir / "vines_latlon.csv", sensor="vlp16", duration=2.0,
                      sensor_rate=2.0, targets=0, seed=0)
    result = simulate(opts, Config(sim=SimConfig(lidar_azimuth_res=4.0)), tmp_path / "rh.mcap")
    truth = json.loads(result.truth.read_text())
    assert truth["geo_origin"]["utm_zone"] == "30N" and truth["scenario"]["vines"] == "vines_latlon.csv"
    import pyproj

    vines = read_vines_csv(riseholme_dir / "vines_latlon.csv")
    e, n = pyproj.Transformer.from_crs(4326, 32630, always_xy=True).transform(
        np.mean([v.longitude for v in vines]), np.mean([v.latitude for v in vines]))
    lanes = np.vstack([np.array(ln["utm"]) for ln in truth["lanes"]])
    assert np.hypot(lanes[:, 0].mean() - e, lanes[:, 1].mean() - n) < 1.0  # the lanes sit on the surveyed field
