"""The geo-origin of a simulated world: the link between world metres and WGS84.

Convention: the world frame ("map") is a local UTM frame. Its x axis points to UTM east, its y
axis to UTM north, its origin is the UTM position of the geo-origin, and z is up (metres above
the origin's altitude). So ``easting = origin_easting + x`` and ``northing = origin_northing + y``
exactly, in the UTM zone of the origin (grid north, not true north; the difference is the
meridian convergence, below 2 degrees inside a zone). The zone and the projections are
rowbag.geo's, so a simulated log is evaluated in the zone its truth sidecar names.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from rowbag.geo import UtmZone, latlon_to_utm, utm_to_latlon, zone_for


@dataclass(frozen=True)
class GeoOrigin:
    """WGS84 position of the world origin (degrees, metres)."""

    latitude: float
    longitude: float
    altitude: float = 0.0

    @cached_property
    def zone(self) -> UtmZone:
        """The standard UTM zone of the origin (rowbag.geo.zone_for)."""
        return zone_for(self.latitude, self.longitude)

    @property
    def epsg(self) -> int:
        return self.zone.epsg

    @property
    def utm_zone(self) -> str:
        """Zone and hemisphere, e.g. ``"30N"``."""
        return self.zone.label

    @cached_property
    def utm(self) -> tuple[float, float]:
        """(easting, northing) of the origin in its zone."""
        e, n = latlon_to_utm(self.latitude, self.longitude, self.zone)[0]
        return float(e), float(n)

    def latlon_to_world(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        """(N, 2) world x, y of WGS84 positions (projected in the origin's zone)."""
        return latlon_to_utm(lat, lon, self.zone) - np.asarray(self.utm)

    def world_to_utm(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) easting, northing of world x, y."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        return xy + np.asarray(self.utm)

    def world_to_latlon(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """WGS84 latitude, longitude (degrees) of world x, y, in the shape of ``x`` / ``y``."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        latlon = utm_to_latlon(np.column_stack([x.ravel(), y.ravel()]) + np.asarray(self.utm), self.zone)
        return latlon[:, 0].reshape(x.shape), latlon[:, 1].reshape(x.shape)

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
