"""rowbag.geo: UTM zones, row parsing/validation, projection onto the row, lanes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rowbag.errors import InputError
from rowbag.geo import (
    RowLine,
    UtmZone,
    desired_path,
    lane_offset,
    latlon_to_utm,
    load_row_geojson,
    parse_row_latlon,
    parse_utm_row,
    utm_to_latlon,
    zone_for,
)

Z32 = UtmZone(32, True)


def test_zone_parse_and_lookup():
    assert UtmZone.parse("32N") == Z32
    assert UtmZone.parse("30s") == UtmZone(30, False)
    assert UtmZone.parse("32N").epsg == 32632 and UtmZone(33, False).epsg == 32733
    for bad in ("", "0N", "61N", "32X", "N32"):
        with pytest.raises(InputError):
            UtmZone.parse(bad)
    assert zone_for(45.07, 7.69).label == "32N"  # Turin
    assert zone_for(53.268, -0.524).label == "30N"  # Riseholme
    assert zone_for(-33.9, 18.4).label == "34S"
    assert zone_for(60.0, 5.0).number == 32  # Norway exception


def test_utm_round_trip():
    z = zone_for(53.268, -0.524)
    en = latlon_to_utm(np.array([53.268, 53.269]), np.array([-0.524, -0.523]), z)
    back = utm_to_latlon(en, z)
    np.testing.assert_allclose(back, [[53.268, -0.524], [53.269, -0.523]], atol=1e-9)
    same_lon = latlon_to_utm(np.array([53.268, 53.269]), np.array([-0.524, -0.524]), z)
    assert abs((same_lon[1, 1] - same_lon[0, 1]) - 111.25) < 0.5  # 0.001 deg of latitude


def test_parse_utm_row_and_validation():
    row = parse_utm_row("100,200,100,216", Z32)
    assert row.length == pytest.approx(16.0)
    np.testing.assert_allclose(row.direction, [0, 1])
    np.testing.assert_allclose(row.left_normal, [-1, 0])
    for bad in ("1,2,3", "a,b,c,d", "1,2,3,4,5", "1,nan,3,4", ""):
        with pytest.raises(InputError, match="--utm-row"):
            parse_utm_row(bad, Z32)
    with pytest.raises(InputError, match="equal"):
        parse_utm_row("5,5,5,5", Z32)


def test_project_along_and_lateral_left_positive():
    row = RowLine.straight((0.0, 0.0), (10.0, 0.0), Z32)  # heading east
    along, lat = row.project(np.array([[2.0, 0.5], [7.0, -0.25]]))
    np.testing.assert_allclose(along, [2.0, 7.0])
    np.testing.assert_allclose(lat, [0.5, -0.25])  # north of an eastward row is left


def test_lanes_follow_the_controllers_lane_lines():
    row = RowLine.straight((0.0, 0.0), (0.0, 10.0), Z32)  # heading north: right is east
    assert lane_offset("center", 0.0) == 0.0
    right = desired_path(row, "right", 2.5)  # no margin: a quarter of the width
    left = desired_path(row, "left", 2.5)
    assert right.start == pytest.approx((0.625, 0.0))
    assert left.end == pytest.approx((-0.625, 10.0))
    # eq. 5.4/5.5: borders moved in by R_m = 0.3, right lane between them and the centre line
    assert lane_offset("right", 2.5, 0.3) == pytest.approx(-(1.25 - 0.3) / 2)
    assert desired_path(row, "left", 2.5, 0.3).start == pytest.approx((-0.475, 0.0))
    with pytest.raises(InputError):
        lane_offset("right", 0.0)
    with pytest.raises(InputError):
        lane_offset("right", 2.5, 1.3)  # margin beyond half the width
    with pytest.raises(InputError):
        lane_offset("middle", 2.5)


def test_row_latlon_and_geojson(tmp_path):
    row = parse_row_latlon("53.26818,-0.52427,53.26804,-0.52424")
    assert row.zone.label == "30N"
    assert 15.0 < row.length < 16.5
    assert math.degrees(row.heading) == pytest.approx(-80, abs=5)  # ENU yaw of a ~170 deg bearing
    with pytest.raises(InputError):
        parse_row_latlon("95,0,53,0")
    line = {"type": "Feature", "geometry": {"type": "LineString",
            "coordinates": [[-0.52427, 53.26818], [-0.52425, 53.2681], [-0.52424, 53.26804]]}}
    (tmp_path / "line.geojson").write_text(json.dumps(line))
    g = load_row_geojson(tmp_path / "line.geojson")
    assert g.start == pytest.approx(row.start) and g.end == pytest.approx(row.end)
    pts = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [-0.52427, 53.26818]}},
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [-0.52424, 53.26804]}}]}
    (tmp_path / "pts.geojson").write_text(json.dumps(pts))
    assert load_row_geojson(tmp_path / "pts.geojson").end == pytest.approx(row.end)
    pts["features"] = pts["features"][:1]
    (tmp_path / "one.geojson").write_text(json.dumps(pts))
    with pytest.raises(InputError, match="two Points"):
        load_row_geojson(tmp_path / "one.geojson")
    (tmp_path / "bad.geojson").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_row_geojson(tmp_path / "bad.geojson")
    with pytest.raises(InputError, match="not found"):
        load_row_geojson(tmp_path / "missing.geojson")


def test_riseholme_row_spacing(riseholme_dir):
    """Two neighbouring surveyed vine rows are ~2.49 m apart laterally in UTM."""
    import csv

    rows: dict[str, list[tuple[float, float]]] = {}
    with open(riseholme_dir / "vines_latlon.csv") as f:
        for r in csv.DictReader(f):
            rows.setdefault(r["Vine Row"], []).append((float(r["Latitude"]), float(r["Longitude"])))
    r1, r2 = np.array(rows["row_1"]), np.array(rows["row_2"])
    zone = zone_for(*r1[0])
    e1, e2 = latlon_to_utm(r1[:, 0], r1[:, 1], zone), latlon_to_utm(r2[:, 0], r2[:, 1], zone)
    row = RowLine.straight(tuple(e1[0]), tuple(e1[-1]), zone)
    _, lat2 = row.project(e2)
    assert abs(abs(np.median(lat2)) - 2.49) < 0.15
