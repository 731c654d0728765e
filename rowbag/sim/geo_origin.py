"""The geo-origin of a simulated world: the link between world metres and WGS84.

Convention: the world frame ("map") is a local UTM frame. Its x axis points to UTM east, its y
axis to UTM north, its origin is the UTM position of the geo-origin, and z is up (metres above
the origin's altitude). So ``easting = origin_easting + x`` and ``northing = origin_northing + y``
exactly, in the UTM zone of the origin (grid north, not true north; the difference is the
meridian convergence, below 2 degrees inside a zone).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pyproj


def utm_epsg(lat: float, lon: float) -> int:
    """EPSG code of the WGS84 / UTM zone holding (lat, lon) (326xx north, 327xx south)."""
    zone = int(np.floor((lon + 180.0) / 6.0)) % 60 + 1
    return (32600 if lat >= 0.0 else 32700) + zone


@dataclass(frozen=True)
class GeoOrigin:
    """WGS84 position of the world origin (degrees, metres)."""

    latitude: float
    longitude: float
    altitude: float = 0.0

    @property
    def epsg(self) -> int:
        return utm_epsg(self.latitude, self.longitude)

    @property
    def utm_zone(self) -> str:
        """Zone and hemisphere, e.g. ``"30N"``."""
        return f"{self.epsg % 100}{'N' if self.epsg < 32700 else 'S'}"

    @cached_property
    def _to_utm(self) -> pyproj.Transformer:
        return pyproj.Transformer.from_crs(4326, self.epsg, always_xy=True)

    @cached_property
    def _to_wgs84(self) -> pyproj.Transformer:
        return pyproj.Transformer.from_crs(self.epsg, 4326, always_xy=True)

    @cached_property
    def utm(self) -> tuple[float, float]:
        """(easting, northing) of the origin in its zone."""
        e, n = self._to_utm.transform(self.longitude, self.latitude)
        return float(e), float(n)

    def latlon_to_world(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        """(N, 2) world x, y of WGS84 positions (projected in the origin's zone)."""
        e, n = self._to_utm.transform(np.asarray(lon, float), np.asarray(lat, float))
        e0, n0 = self.utm
        return np.column_stack([np.atleast_1d(e) - e0, np.atleast_1d(n) - n0])

    def world_to_utm(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) easting, northing of world x, y."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        return xy + np.asarray(self.utm)

    def world_to_latlon(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """WGS84 latitude, longitude (degrees) of world x, y."""
        e0, n0 = self.utm
        lon, lat = self._to_wgs84.transform(np.asarray(x, float) + e0, np.asarray(y, float) + n0)
        return np.asarray(lat), np.asarray(lon)

    def to_dict(self) -> dict:
        e, n = self.utm
        return {
            "latitude": self.latitude,
            "longitude": self.longitude,
            "altitude": self.altitude,
            "utm_zone": self.utm_zone,
            "utm_epsg": self.epsg,
            "easting": round(e, 4),
            "northing": round(n, 4),
            "convention": "world x = UTM easting - easting, world y = UTM northing - northing, z up",
        }
