"""Geo-referencing for evaluation (thesis 6.4): WGS84 ↔ UTM with pyproj and the row line.

A row is the straight centre line of the intra-row space, from its start ``(E1, N1)`` to its end
``(E2, N2)`` in one UTM zone; the direction of travel is start → end. Along-row coordinates are
measured from the start, lateral ones are positive to the LEFT of the direction of travel (like
the rover frame's y axis).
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


@dataclass(frozen=True)
class RowLine:
    """A directed straight line segment in UTM (metres)."""

    start: tuple[float, float]
    end: tuple[float, float]
    zone: UtmZone

    def __post_init__(self) -> None:
        values = (*self.start, *self.end)
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"row end points must be finite numbers, got {values}")
        if math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1]) < 1e-6:
            raise InputError("row start and end points are equal: the row has no direction")

    @property
    def length(self) -> float:
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    @property
    def direction(self) -> np.ndarray:
        """Unit vector start → end (east, north)."""
        return (np.asarray(self.end) - np.asarray(self.start)) / self.length

    @property
    def left_normal(self) -> np.ndarray:
        d = self.direction
        return np.array([-d[1], d[0]])

    @property
    def heading(self) -> float:
        """Direction of travel as an ENU yaw (rad, counter-clockwise from east)."""
        d = self.direction
        return math.atan2(d[1], d[0])

    def project(self, en: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Along-row (from start) and lateral (left positive) coordinates of (N, 2) UTM points."""
        rel = np.atleast_2d(np.asarray(en, float)) - np.asarray(self.start)
        return rel @ self.direction, rel @ self.left_normal

    def offset(self, lateral: float) -> RowLine:
        """The parallel line ``lateral`` metres to the left (negative: right)."""
        shift = self.left_normal * lateral
        return RowLine(
            (self.start[0] + shift[0], self.start[1] + shift[1]),
            (self.end[0] + shift[0], self.end[1] + shift[1]),
            self.zone,
        )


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
    return RowLine((e1, n1), (e2, n2), zone)


def _latlon_row(lat1: float, lon1: float, lat2: float, lon2: float, zone: UtmZone | None, what: str) -> RowLine:
    for lat, lon in ((lat1, lon1), (lat2, lon2)):
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise InputError(f"{what}: latitude/longitude out of range: {lat}, {lon}")
    zone = zone or zone_for(lat1, lon1)
    en = latlon_to_utm(np.array([lat1, lat2]), np.array([lon1, lon2]), zone)
    return RowLine((float(en[0, 0]), float(en[0, 1])), (float(en[1, 0]), float(en[1, 1])), zone)


def parse_row_latlon(text: str, zone: UtmZone | None = None) -> RowLine:
    """``--row-latlon lat1,lon1,lat2,lon2`` (zone of the first end point unless given)."""
    lat1, lon1, lat2, lon2 = _numbers(text, 4, "--row-latlon")
    return _latlon_row(lat1, lon1, lat2, lon2, zone, "--row-latlon")


def load_row_geojson(path: str | Path, zone: UtmZone | None = None) -> RowLine:
    """A GeoJSON file (RFC 7946: lon, lat) holding the row as one LineString (first and last
    vertex) or as exactly two Points, bare or inside a Feature / FeatureCollection."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise InputError(f"row file not found: {p}") from None
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"row file {p} is not valid JSON: {exc}") from None
    geometries = list(_geometries(data))
    lines = [g for g in geometries if g.get("type") == "LineString"]
    points = [g for g in geometries if g.get("type") == "Point"]
    try:
        if len(lines) == 1 and not points:
            coords = lines[0]["coordinates"]
            ends = [coords[0], coords[-1]]
        elif len(points) == 2 and not lines:
            ends = [points[0]["coordinates"], points[1]["coordinates"]]
        else:
            raise InputError(
                f"row file {p} must hold one LineString or exactly two Points "
                f"(found {len(lines)} LineString(s), {len(points)} Point(s))"
            )
        (lon1, lat1), (lon2, lat2) = [(float(c[0]), float(c[1])) for c in ends]
    except (KeyError, IndexError, TypeError, ValueError):
        raise InputError(f"row file {p} has malformed coordinates") from None
    return _latlon_row(lat1, lon1, lat2, lon2, zone, f"row file {p}")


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
    elif kind in ("LineString", "Point"):
        yield obj
