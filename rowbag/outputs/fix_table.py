"""The per-fix table of ``rowbag evaluate`` (``fixes.csv`` and ``fixes.parquet``): one row per
valid fix of every input, for scripting. Columns (units in ``COLUMNS``); fixes outside every
pass have an empty ``pass`` (0 in Parquet) and NaN station / errors."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

COLUMNS = (
    ("bag", "input file name"),
    ("t", "s since the input's start"),
    ("lat", "deg WGS84"),
    ("lon", "deg WGS84"),
    ("easting", "m UTM"),
    ("northing", "m UTM"),
    ("zone", "UTM zone"),
    ("fix_status", "NavSatFix status (-1 no fix, 0 fix, 1 SBAS, 2 GBAS/RTK); -9 when the input has none"),
    ("pass", "pass number within the input (0: in no pass)"),
    ("row", "row or row gap of the pass"),
    ("direction", "forward / reverse along the row's own direction"),
    ("station", "m along the row from its start (in the direction of travel)"),
    ("lateral", "m from the row centre line along its local normal, left +"),
    ("lateral_error", "m from the desired path (row centre or lane centre), left +"),
    ("lane", "desired path: center / right / left"),
    ("heading_error", "rad, heading of the track relative to the row's tangent, left +"),
    ("in_window", "fix inside the pass's clearance window"),
)


def fix_table(tracks: list[Any], per_track: list[list[tuple[dict[str, Any], Any, dict[str, Any]]]], lane: str) -> dict[str, np.ndarray]:
    """Column arrays of the table from the tracks (rowbag.evaluate.Track) and their passes."""
    cols: dict[str, list[np.ndarray]] = {name: [] for name, _ in COLUMNS}
    for track, passes in zip(tracks, per_track):
        n = track.t.size
        c = {
            "bag": np.full(n, track.name, object), "t": track.t, "lat": track.lat, "lon": track.lon,
            "easting": track.en[:, 0], "northing": track.en[:, 1], "zone": np.full(n, track.zone.label, object),
            "fix_status": track.status if track.status is not None else np.full(n, -9, int),
            "pass": np.zeros(n, int), "row": np.full(n, "", object), "direction": np.full(n, "", object),
            "station": np.full(n, np.nan), "lateral": np.full(n, np.nan), "lateral_error": np.full(n, np.nan),
            "lane": np.full(n, lane, object), "heading_error": np.full(n, np.nan), "in_window": np.zeros(n, bool),
        }
        for run, p, s in passes:
            sl = slice(p.i0, p.i1 + 1)
            c["pass"][sl] = p.index
            c["row"][sl] = p.gap
            c["direction"][sl] = p.direction
            c["station"][sl] = s["along"]
            c["lateral"][sl] = s["lateral"]
            c["lateral_error"][sl] = s["error"]
            c["in_window"][sl] = s["in_window"]
            if "heading" in s:
                c["heading_error"][sl] = s["heading"]
        for k, v in c.items():
            cols[k].append(np.asarray(v))
    return {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}


def _fmt(x: Any) -> str:
    if isinstance(x, (bool, np.bool_)):
        return "1" if x else "0"
    if isinstance(x, (float, np.floating)):
        return "" if not np.isfinite(x) else f"{x:.9g}"
    return str(x)


def write_fix_table(outdir: Path, table: dict[str, np.ndarray]) -> None:
    """``fixes.csv`` (empty cells for NaN, pass 0 left empty) and ``fixes.parquet`` (pyarrow)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    names = [n for n, _ in COLUMNS]
    n = len(table["t"])
    with (Path(outdir) / "fixes.csv").open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(names)
        cols = [table[k] for k in names]
        ip = names.index("pass")
        for i in range(n):
            row = [_fmt(col[i]) for col in cols]
            if table["pass"][i] == 0:
                row[ip] = ""
            w.writerow(row)
    arrays = {k: pa.array(table[k].tolist() if table[k].dtype == object else table[k]) for k in names}
    schema_meta = {f"unit:{k}": u for k, u in COLUMNS}
    pq.write_table(pa.table(arrays).replace_schema_metadata(schema_meta), Path(outdir) / "fixes.parquet")
