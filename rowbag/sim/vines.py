"""Surveyed vine positions (a CSV in WGS84) turned into vine rows in the world frame.

The CSV has at least the columns ``Vine ID, Latitude, Longitude, Vine Row`` (extra columns are
ignored), like ``shared/field/riseholme/vines_latlon.csv``. Each row's vines are projected to UTM
(pyproj, through the world's geo-origin), a line is fitted through them by total least squares,
and the vines are ordered along it. Lanes (the corridors a rover drives) lie between adjacent rows.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rowbag.errors import InputError
from rowbag.sim.geo_origin import GeoOrigin

REQUIRED_COLUMNS = ("Vine ID", "Latitude", "Longitude", "Vine Row")


@dataclass(frozen=True)
class Vine:
    vine_id: str
    latitude: float
    longitude: float
    row: str


@dataclass(frozen=True)
class VineRow:
    """One row of plants in the world frame."""

    name: str
    vines: np.ndarray  # (K, 2) world x, y of the vines, ordered along the row
    start: np.ndarray  # (2,) fitted centre line: projection of the first vine
    end: np.ndarray  # (2,) ... and of the last vine

    @property
    def direction(self) -> np.ndarray:
        d = self.end - self.start
        return d / np.linalg.norm(d)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.end - self.start))

    def vine_spacing(self) -> float:
        """Median distance between consecutive vines (m)."""
        return float(np.median(np.linalg.norm(np.diff(self.vines, axis=0), axis=1)))


def read_vines_csv(path: str | Path) -> list[Vine]:
    """Vines of a survey CSV; raises InputError naming the problem."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"vine CSV not found: {p}")
    with p.open(newline="", encoding="utf-8-sig") as fh:
        reader = csv.DictReader(fh)
        header = [h.strip() for h in (reader.fieldnames or [])]
        missing = [c for c in REQUIRED_COLUMNS if c not in header]
        if missing:
            raise InputError(f"vine CSV {p} lacks column(s) {', '.join(missing)} (has: {', '.join(header)})")
        vines = []
        for lineno, rec in enumerate(reader, start=2):
            rec = {k.strip(): (v or "").strip() for k, v in rec.items() if k is not None}
            try:
                lat, lon = float(rec["Latitude"]), float(rec["Longitude"])
            except ValueError:
                raise InputError(f"vine CSV {p} line {lineno}: latitude/longitude is not a number") from None
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                raise InputError(f"vine CSV {p} line {lineno}: latitude/longitude out of range")
            vines.append(Vine(rec["Vine ID"], lat, lon, rec["Vine Row"]))
    if not vines:
        raise InputError(f"vine CSV {p} holds no vines")
    return vines


def centroid_origin(vines: list[Vine]) -> GeoOrigin:
    """A geo-origin at the mean position of the vines (rounded to 1e-7 deg for stable output)."""
    lat = round(float(np.mean([v.latitude for v in vines])), 7)
    lon = round(float(np.mean([v.longitude for v in vines])), 7)
    return GeoOrigin(lat, lon, 0.0)


def fit_row(name: str, xy: np.ndarray) -> VineRow:
    """Total-least-squares line through one row's vines; vines ordered along it."""
    centre = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - centre)
    direction = vt[0]
    s = (xy - centre) @ direction
    order = np.argsort(s, kind="stable")
    return VineRow(name, xy[order], centre + direction * s[order[0]], centre + direction * s[order[-1]])


def rows_from_vines(vines: list[Vine], origin: GeoOrigin) -> list[VineRow]:
    """Vine rows in the world frame, ordered across the field, all pointing the same way.

    Rows with fewer than two vines are skipped (a line needs two points).
    """
    names = sorted({v.row for v in vines}, key=_natural_key)
    rows = []
    for name in names:
        sel = [v for v in vines if v.row == name]
        if len(sel) < 2:
            continue
        xy = origin.latlon_to_world(np.array([v.latitude for v in sel]), np.array([v.longitude for v in sel]))
        rows.append(fit_row(name, xy))
    if not rows:
        raise InputError("vine CSV: no row has two or more vines")
    ref = rows[0].direction
    rows = [r if r.direction @ ref >= 0 else VineRow(r.name, r.vines[::-1], r.end, r.start) for r in rows]
    normal = np.array([-ref[1], ref[0]])
    offsets = [float((r.start + r.end) @ normal / 2.0) for r in rows]
    return [rows[i] for i in np.argsort(offsets, kind="stable")]


def row_spacings(rows: list[VineRow]) -> np.ndarray:
    """Perpendicular distance between consecutive rows' centre lines (m)."""
    out = []
    for a, b in zip(rows, rows[1:]):
        n = np.array([-a.direction[1], a.direction[0]])
        out.append(abs(float(((b.start + b.end) / 2.0 - (a.start + a.end) / 2.0) @ n)))
    return np.array(out)


def _natural_key(name: str) -> tuple:
    digits = "".join(ch for ch in name if ch.isdigit())
    return (int(digits) if digits else -1, name)
