"""Geo-referencing for evaluation (thesis 6.4): WGS84 ↔ UTM with pyproj and the row line.

A row is the centre line of the intra-row space as a polyline in one UTM zone (two vertices for a
straight row, every surveyed vertex for a curved one); the direction of travel is first → last
vertex. Stations (along-row coordinates) are arc lengths from the start, lateral offsets are the
signed distance to the polyline, positive to the LEFT of the direction of travel (like the rover
frame's y axis).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from pyproj import Transformer

from rowbag.errors import InputError

LANES = ("center", "right", "left")


@dataclass(frozen=True)
class UtmZone:
    number: int  # 1..60
    north: bool

    @property
    def epsg(self) -> int:
        return (32600 if self.north else 32700) + self.number

    @property
    def label(self) -> str:
        return f"{self.number}{'N' if self.north else 'S'}"

    @classmethod
    def parse(cls, text: str) -> UtmZone:
        """``"32N"``, ``"30n"``, ``"33S"``; also the bare number (northern hemisphere)."""
        m = re.fullmatch(r"\s*(\d{1,2})\s*([NnSs]?)\s*", text or "")
        if not m or not 1 <= int(m.group(1)) <= 60:
            raise InputError(f"invalid UTM zone '{text}' (expected e.g. 32N or 30S, zone 1-60)")
        return cls(int(m.group(1)), m.group(2).upper() != "S")


def zone_for(lat: float, lon: float) -> UtmZone:
    """The standard UTM zone of a WGS84 position (with the Norway / Svalbard exceptions)."""
    if not (math.isfinite(lat) and math.isfinite(lon) and -80.0 <= lat <= 84.0 and -180.0 <= lon <= 180.0):
        raise InputError(f"position {lat}, {lon} is outside the UTM domain")
    number = int((lon + 180.0) // 6.0) % 60 + 1
    if 56.0 <= lat < 64.0 and 3.0 <= lon < 12.0:
        number = 32
    if 72.0 <= lat < 84.0 and lon >= 0.0:
        for lo, hi, z in ((0.0, 9.0, 31), (9.0, 21.0, 33), (21.0, 33.0, 35), (33.0, 42.0, 37)):
            if lo <= lon < hi:
                number = z
    return UtmZone(number, lat >= 0.0)


@lru_cache(maxsize=16)
def _transformers(epsg: int) -> tuple[Transformer, Transformer]:
    fwd = Transformer.from_crs(4326, epsg, always_xy=True)
    inv = Transformer.from_crs(epsg, 4326, always_xy=True)
    return fwd, inv


def latlon_to_utm(lat: np.ndarray | float, lon: np.ndarray | float, zone: UtmZone) -> np.ndarray:
    """(N, 2) easting, northing (m) of WGS84 positions in ``zone``."""
    fwd, _ = _transformers(zone.epsg)
    e, n = fwd.transform(np.atleast_1d(np.asarray(lon, float)), np.atleast_1d(np.asarray(lat, float)))
    return np.column_stack([e, n])


def utm_to_latlon(en: np.ndarray, zone: UtmZone) -> np.ndarray:
    """(N, 2) latitude, longitude of UTM positions in ``zone``."""
    _, inv = _transformers(zone.epsg)
    en = np.atleast_2d(np.asarray(en, float))
    lon, lat = inv.transform(en[:, 0], en[:, 1])
    return np.column_stack([lat, lon])


def project_onto_polyline(xy: np.ndarray, line: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Along-line distance (station), signed distance (left of the line's direction positive)
    and line heading at the foot point, for every point of ``xy`` (N, 2) against the polyline
    ``line`` (M, 2), M >= 2: the nearest point of the polyline, found for all points at once.

    Points beyond the ends are extrapolated along the first / last segment, so a point before the
    start has a negative station. Work is done in blocks of points (memory O(block x segments)).
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    line = np.asarray(line, float)
    seg = np.diff(line, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    keep = seg_len > 1e-9
    seg, seg_len, starts = seg[keep], seg_len[keep], line[:-1][keep]
    cum = np.concatenate(([0.0], np.cumsum(seg_len)))
    lo = np.zeros(seg.shape[0])
    hi = np.ones(seg.shape[0])
    lo[0], hi[-1] = -np.inf, np.inf  # extrapolate before the first and after the last segment
    along = np.empty(xy.shape[0])
    lateral = np.empty(xy.shape[0])
    best_all = np.empty(xy.shape[0], int)
    block = max(1, 1_000_000 // max(seg.shape[0], 1))
    for i0 in range(0, xy.shape[0], block):
        p = xy[i0:i0 + block]
        rel = p[:, None, :] - starts[None, :, :]  # (n, S, 2)
        u = np.clip(np.einsum("nsk,sk->ns", rel, seg) / seg_len**2, lo, hi)
        off = rel - u[..., None] * seg[None]  # point minus foot point
        dist = np.hypot(off[..., 0], off[..., 1])
        best = np.argmin(dist, axis=1)
        n = np.arange(p.shape[0])
        d, r = seg[best], rel[n, best]
        side = np.where(d[:, 0] * r[:, 1] - d[:, 1] * r[:, 0] >= 0.0, 1.0, -1.0)
        along[i0:i0 + block] = cum[best] + u[n, best] * seg_len[best]
        lateral[i0:i0 + block] = side * dist[n, best]
        best_all[i0:i0 + block] = best
    heading = np.arctan2(seg[best_all, 1], seg[best_all, 0])
    return along, lateral, heading


@dataclass(frozen=True)
class RowLine:
    """A directed row centre line in UTM (metres): a polyline of two or more vertices (two for a
    straight row). Stations are arc lengths from the first vertex; lateral offsets are measured
    along the local normal, left of the direction of travel positive."""

    vertices: tuple[tuple[float, float], ...]
    zone: UtmZone
    name: str = "row"

    def __post_init__(self) -> None:
        pts = np.asarray(self.vertices, float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise InputError(f"a row needs two or more (easting, northing) vertices, got {len(self.vertices)}")
        if not np.all(np.isfinite(pts)):
            raise InputError(f"row vertices must be finite numbers, got {self.vertices[:4]}")
        step = np.hypot(*np.diff(pts, axis=0).T)
        if float(step.sum()) < 1e-6:
            raise InputError("row start and end points are equal: the row has no direction")
        kept = pts[np.concatenate(([True], step > 1e-9))]  # repeated vertices carry no direction
        object.__setattr__(self, "vertices", tuple((float(e), float(n)) for e, n in kept))

    @classmethod
    def straight(cls, start: tuple[float, float], end: tuple[float, float], zone: UtmZone, name: str = "row") -> RowLine:
        return cls((tuple(start), tuple(end)), zone, name)

    @property
    def points(self) -> np.ndarray:
        """(M, 2) vertices."""
        return np.asarray(self.vertices, float)

    @property
    def start(self) -> tuple[float, float]:
        return self.vertices[0]

    @property
    def end(self) -> tuple[float, float]:
        return self.vertices[-1]

    @property
    def length(self) -> float:
        """Arc length (m)."""
        return float(np.hypot(*np.diff(self.points, axis=0).T).sum())

    @property
    def direction(self) -> np.ndarray:
        """Unit vector first → last vertex (east, north)."""
        d = np.asarray(self.end) - np.asarray(self.start)
        return d / np.linalg.norm(d)

    @property
    def left_normal(self) -> np.ndarray:
        d = self.direction
        return np.array([-d[1], d[0]])

    @property
    def heading(self) -> float:
        """Overall direction of travel (first → last vertex) as an ENU yaw (rad, counter-clockwise from east)."""
        d = self.direction
        return math.atan2(d[1], d[0])

    def project(self, en: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Station (from the start) and lateral offset (left positive) of (N, 2) UTM points."""
        along, lateral, _ = project_onto_polyline(en, self.points)
        return along, lateral

    def tangent_heading(self, en: np.ndarray) -> np.ndarray:
        """ENU yaw of the row's tangent at the foot point of each (N, 2) UTM point."""
        return project_onto_polyline(en, self.points)[2]

    def distance(self, en: np.ndarray) -> np.ndarray:
        """Distance (m) of each point to the row itself (its segments, not their extensions)."""
        along, lateral = self.project(en)
        beyond = np.maximum(np.maximum(-along, along - self.length), 0.0)
        return np.hypot(lateral, beyond)

    def offset(self, lateral: float) -> RowLine:
        """The parallel polyline ``lateral`` metres to the left (negative: right): each vertex
        moved along the bisector of its segments' normals, scaled so every segment moves by
        exactly ``lateral`` (a mitred offset)."""
        pts = self.points
        d = np.diff(pts, axis=0)
        n = np.column_stack([-d[:, 1], d[:, 0]]) / np.hypot(d[:, 0], d[:, 1])[:, None]
        vn = np.vstack([n[:1], n[:-1] + n[1:], n[-1:]])
        vn /= np.hypot(vn[:, 0], vn[:, 1])[:, None]
        scale = np.ones(len(pts))
        if len(pts) > 2:
            scale[1:-1] = 1.0 / np.maximum(np.einsum("ij,ij->i", vn[1:-1], n[1:]), 0.2)
        moved = pts + lateral * scale[:, None] * vn
        return RowLine(tuple(map(tuple, moved)), self.zone, self.name)

    def reversed(self) -> RowLine:
        """The same row driven the other way."""
        return RowLine(self.vertices[::-1], self.zone, self.name)


def lane_offset(lane: str, row_width: float, margin: float = 0.0) -> float:
    """Lateral offset (left positive) of the desired path from the row centre line.

    The controller's right lane (eq. 5.4 + 5.5) lies between the row centre line and the right
    border moved in by the safety margin R_m, so its centre is ``(W/2 - R_m)/2`` right of the row
    centre (W = border-to-border width of the free space); left mirrors it (eq. 5.6).
    """
    if lane not in LANES:
        raise InputError(f"lane must be one of {', '.join(LANES)}, got '{lane}'")
    if lane == "center":
        return 0.0
    if not (math.isfinite(row_width) and row_width > 0):
        raise InputError(f"the {lane} lane needs a positive row width, got {row_width}")
    if not (math.isfinite(margin) and 0.0 <= margin < row_width / 2):
        raise InputError(f"the {lane} lane needs a safety margin in [0, row width / 2), got {margin}")
    half = (row_width / 2.0 - margin) / 2.0
    return -half if lane == "right" else half


def desired_path(row: RowLine, lane: str, row_width: float, margin: float = 0.0) -> RowLine:
    """Row centre line, or the centre of the right/left lane (see ``lane_offset``)."""
    return row.offset(lane_offset(lane, row_width, margin))


def _numbers(text: str, count: int, what: str) -> list[float]:
    parts = [p.strip() for p in (text or "").split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise InputError(f"{what} must be {count} comma-separated numbers, got '{text}'")
    return values


def parse_utm_row(text: str, zone: UtmZone) -> RowLine:
    """``--utm-row E1,N1,E2,N2``."""
    e1, n1, e2, n2 = _numbers(text, 4, "--utm-row")
    return RowLine.straight((e1, n1), (e2, n2), zone)


def _latlon_polyline(lat: np.ndarray, lon: np.ndarray, zone: UtmZone | None, what: str) -> RowLine:
    lat, lon = np.asarray(lat, float), np.asarray(lon, float)
    bad = ~((lat >= -90.0) & (lat <= 90.0) & (lon >= -180.0) & (lon <= 180.0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{what}: latitude/longitude out of range: {lat[i]}, {lon[i]}")
    zone = zone or zone_for(float(lat[0]), float(lon[0]))
    en = latlon_to_utm(lat, lon, zone)
    return RowLine(tuple(map(tuple, en)), zone)


def _latlon_row(lat1: float, lon1: float, lat2: float, lon2: float, zone: UtmZone | None, what: str) -> RowLine:
    return _latlon_polyline(np.array([lat1, lat2]), np.array([lon1, lon2]), zone, what)


def parse_row_latlon(text: str, zone: UtmZone | None = None) -> RowLine:
    """``--row-latlon lat1,lon1,lat2,lon2`` (zone of the first end point unless given)."""
    lat1, lon1, lat2, lon2 = _numbers(text, 4, "--row-latlon")
    return _latlon_row(lat1, lon1, lat2, lon2, zone, "--row-latlon")


def load_row_file(path: str | Path, zone: UtmZone | None = None) -> RowLine:
    """``--row-file``: a GeoJSON row (see ``load_row_geojson``) or a CSV of its vertices (see
    ``load_row_csv``), told apart by the ``.csv`` suffix."""
    p = Path(path)
    return load_row_csv(p, zone) if p.suffix.lower() == ".csv" else load_row_geojson(p, zone)


_LAT = ("lat", "latitude")
_LON = ("lon", "lng", "long", "longitude")
_EAST = ("e", "easting", "x", "utm_e", "utm_easting")
_NORTH = ("n", "northing", "y", "utm_n", "utm_northing")


def load_row_csv(path: str | Path, zone: UtmZone | None = None) -> RowLine:
    """A CSV of the row's vertices in driving order, with a header naming the columns:
    ``lat, lon`` (WGS84; also ``latitude, longitude``) or ``easting, northing`` (UTM in the
    track's zone or ``--utm-zone``; also ``e, n`` or ``x, y``). Other columns are ignored."""
    import csv

    p = Path(path)
    try:
        with p.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        raise InputError(f"row file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"row file {p} is not a readable CSV: {exc}") from None
    if not rows:
        raise InputError(f"row file {p} is empty")
    header = [h.strip().lower() for h in rows[0]]

    def col(names: tuple[str, ...]) -> int | None:
        return next((header.index(n) for n in names if n in header), None)

    ilat, ilon, ie, inn = col(_LAT), col(_LON), col(_EAST), col(_NORTH)
    pair = (ilat, ilon) if ilat is not None and ilon is not None else (ie, inn)
    if pair[0] is None or pair[1] is None:
        raise InputError(f"row file {p}: the header must name lat,lon or easting,northing columns (has: {', '.join(header)})")
    values = []
    for lineno, rec in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in rec):
            continue
        try:
            values.append((float(rec[pair[0]]), float(rec[pair[1]])))
        except (IndexError, ValueError):
            raise InputError(f"row file {p} line {lineno}: not two numbers in the vertex columns") from None
    if len(values) < 2:
        raise InputError(f"row file {p} holds {len(values)} vertex; a row needs two or more")
    a = np.array(values, float)
    if pair == (ilat, ilon):
        return _latlon_polyline(a[:, 0], a[:, 1], zone, f"row file {p}")
    if zone is None:
        raise InputError(f"row file {p} is in UTM: give its zone with --utm-zone")
    return RowLine(tuple(map(tuple, a)), zone)


def load_row_geojson(path: str | Path, zone: UtmZone | None = None) -> RowLine:
    """A GeoJSON file (RFC 7946: lon, lat) holding the row as one LineString (every vertex, in
    driving order), one MultiLineString (its parts joined in order) or exactly two Points, bare or
    inside a Feature / FeatureCollection."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise InputError(f"row file not found: {p}") from None
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"row file {p} is not valid JSON: {exc}") from None
    geometries = list(_geometries(data))
    lines = [g for g in geometries if g.get("type") in ("LineString", "MultiLineString")]
    points = [g for g in geometries if g.get("type") == "Point"]
    try:
        if len(lines) == 1 and not points:
            g = lines[0]
            coords = g["coordinates"] if g["type"] == "LineString" else [c for part in g["coordinates"] for c in part]
        elif len(points) == 2 and not lines:
            coords = [points[0]["coordinates"], points[1]["coordinates"]]
        else:
            raise InputError(
                f"row file {p} must hold one LineString / MultiLineString or exactly two Points "
                f"(found {len(lines)} line(s), {len(points)} Point(s))"
            )
        lonlat = np.array([(float(c[0]), float(c[1])) for c in coords], float).reshape(-1, 2)
    except (KeyError, IndexError, TypeError, ValueError):
        raise InputError(f"row file {p} has malformed coordinates") from None
    if lonlat.shape[0] < 2:
        raise InputError(f"row file {p}: the line has fewer than two vertices")
    return _latlon_polyline(lonlat[:, 1], lonlat[:, 0], zone, f"row file {p}")


def _geometries(obj: object):
    if not isinstance(obj, dict):
        return
    kind = obj.get("type")
    if kind == "FeatureCollection":
        for f in obj.get("features") or []:
            yield from _geometries(f)
    elif kind == "Feature":
        yield from _geometries(obj.get("geometry"))
    elif kind == "GeometryCollection":
        for g in obj.get("geometries") or []:
            yield from _geometries(g)
    elif kind in ("LineString", "MultiLineString", "Point"):
        yield obj
