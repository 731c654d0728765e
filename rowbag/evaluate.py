"""``rowbag evaluate``: the thesis' navigation metrics (seed 6.2, tables 6.5-6.8) from the GPS
track of one or more bags, against a geo-referenced row (seed 6.4).

Per bag: NavSatFix → UTM (rowbag.geo); fixes below ``evaluate.min_fix_status`` (no fix) are
rejected and counted; the desired path is the row centre line or the centre of the chosen lane.
Metrics are taken over the *clearance window*: from the first to the last fix at which the rover
is inside the row (0 <= along <= length) and moving. v and ω come from the odometry twist when
the bag has odometry (GPS speed and heading rate otherwise; the source is reported).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rowbag import __version__
from rowbag.config import Config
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
    zone_for,
)
from rowbag.metrics import (
    chord_speed,
    clearance_window,
    cumulative_average,
    heading_rate,
    heading_relative_to_row,
    mae,
    mean,
    mean_std,
    mse,
    std,
    tracking_stats,
)
from rowbag.outputs.summary import json_safe

SCHEMA_VERSION = 1
METRICS = ("clearance_time_s", "cum_heading_avg", "heading_std", "v_avg", "w_std", "mae", "mse", "max_abs_error")


@dataclass
class GpsTrack:
    """Valid fixes of one bag, sorted by stamp (seconds since bag start)."""

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    total: int  # fixes read
    rejected_status: int  # no valid fix status
    rejected_other: int  # non-finite coordinates or duplicated stamps
    rejected_sigma: int = 0  # reported horizontal std above evaluate.max_fix_sigma


@dataclass
class Series:
    """A time series (seconds since bag start) of (v, w)."""

    t: np.ndarray
    v: np.ndarray
    w: np.ndarray


@dataclass
class RowSpec:
    """How the user gave the row; resolved to a RowLine once the UTM zone is known."""

    utm_row: str | None = None
    row_latlon: str | None = None
    geojson: Path | None = None

    def validate(self, zone: UtmZone | None) -> None:
        """Fail on a malformed row before any bag is read (the UTM zone does not matter here)."""
        self.resolve(zone or UtmZone(31, True), zone_given=zone is not None)

    def resolve(self, zone: UtmZone, zone_given: bool = True) -> RowLine:
        """The row in ``zone``; lat/lon rows use the zone of their first end when not ``zone_given``."""
        given = [x for x in (self.utm_row, self.row_latlon, self.geojson) if x]
        if len(given) != 1:
            raise InputError("give the row exactly once: --utm-row E1,N1,E2,N2, --row-latlon lat1,lon1,lat2,lon2 or --row-file ROW.geojson")
        if self.utm_row:
            return parse_utm_row(self.utm_row, zone)
        if self.row_latlon:
            return parse_row_latlon(self.row_latlon, zone if zone_given else None)
        return load_row_geojson(self.geojson, zone if zone_given else None)  # type: ignore[arg-type]


def horizontal_sigma(fix: Any) -> float:
    """sqrt of the mean east/north variance a fix reports; NaN when it reports none."""
    c = fix.covariance
    return math.sqrt(max(0.5 * (c[0] + c[4]), 0.0)) if len(c) == 9 else math.nan


def gps_track(fixes: list[Any], t0: float, min_status: int, max_sigma: float = 0.0) -> GpsTrack:
    """Filter decoded GpsFix values: valid status, reported std within ``max_sigma`` (0 = any),
    finite lat/lon, unique stamps; sorted by stamp."""
    total = len(fixes)
    ok_status = [f for f in fixes if f.status >= min_status]
    precise = [f for f in ok_status if not (max_sigma > 0 and horizontal_sigma(f) > max_sigma)]
    good = [f for f in precise if math.isfinite(f.latitude) and math.isfinite(f.longitude)
            and -90 <= f.latitude <= 90 and -180 <= f.longitude <= 180]
    good.sort(key=lambda f: f.stamp)
    t = np.array([f.stamp - t0 for f in good], float)
    keep = np.ones(t.size, bool)
    if t.size > 1:
        keep[1:] = np.diff(t) > 0
    lat = np.array([f.latitude for f in good], float)[keep]
    lon = np.array([f.longitude for f in good], float)[keep]
    return GpsTrack(t[keep], lat, lon, total, total - len(ok_status), len(precise) - int(keep.sum()),
                    len(ok_status) - len(precise))


def moving_speed(t: np.ndarray, en: np.ndarray, odom: Series | None, span: float) -> np.ndarray:
    """Speed per fix for the clearance window: the odometry's |v| at the fix stamps when the
    odometry covers them, else the GPS track's speed over a ``span``-second chord (standstill
    GPS noise must not read as motion)."""
    if odom is not None and odom.t.size >= 2 and odom.t[0] <= t[0] and odom.t[-1] >= t[-1]:
        return np.abs(np.interp(t, odom.t, odom.v))
    return chord_speed(t, en, span)


def evaluate_track(
    t: np.ndarray, en: np.ndarray, row: RowLine, offset: float, odom: Series | None, cfg: Config
) -> dict[str, Any]:
    """Metrics of one UTM track (seconds, (N, 2) metres) against ``row`` and a desired path
    ``offset`` metres to its left. Returns the run's ``window``, ``metrics``, ``sources`` and
    the per-fix ``series`` used by the plots."""
    ev = cfg.evaluate
    along, lateral = row.project(en)
    error = lateral - offset
    speed = moving_speed(t, en, odom, ev.speed_span)
    window = clearance_window(t, along, row.length, speed, ev.min_speed)
    series = {"t": t, "along": along, "lateral": lateral, "error": error, "en": en, "in_window": np.zeros(t.size, bool)}
    if window is None:
        return {"window": None, "metrics": {k: None for k in METRICS}, "sources": {}, "fixes_used": 0, "series": series}
    i0, i1 = window
    sl = slice(i0, i1 + 1)
    series["in_window"][sl] = True
    t0, t1 = float(t[i0]), float(t[i1])
    heading = heading_relative_to_row(along[sl], lateral[sl], ev.heading_step)
    cum = cumulative_average(heading[np.isfinite(heading)])
    sources: dict[str, str] = {}
    odom_in = None
    if odom is not None and odom.t.size:
        mask = (odom.t >= t0) & (odom.t <= t1)
        if mask.sum() >= 2:
            odom_in = (odom.v[mask], odom.w[mask])
    if odom_in is not None:
        v_avg, w_std = mean(odom_in[0]), std(odom_in[1])
        sources = {"v_avg": "odometry", "w_std": "odometry"}
    else:
        v_avg = float((along[i1] - along[i0]) / (t1 - t0))
        w_std = std(heading_rate(t[sl], heading))
        sources = {"v_avg": "gps", "w_std": "gps"}
    metrics = {
        "clearance_time_s": t1 - t0,
        "cum_heading_avg": float(cum[-1]) if cum.size else None,
        "heading_std": std(heading),
        "v_avg": v_avg,
        "w_std": w_std,
        "mae": mae(error[sl]),
        "mse": mse(error[sl]),
        "max_abs_error": float(np.max(np.abs(error[sl]))),
    }
    series["heading"] = np.concatenate([np.full(i0, np.nan), heading, np.full(t.size - i1 - 1, np.nan)])
    return {"window": {"t_start": t0, "t_end": t1}, "metrics": metrics, "sources": sources,
            "fixes_used": i1 - i0 + 1, "series": series}


def command_stats_from_frames(frames_csv: Path, max_lag_s: float) -> dict[str, Any]:
    """Commanded-vs-actual statistics of a replay's frames.csv (``--replay OUTDIR``)."""
    from rowbag.outputs.frames_csv import float_column, read_frames_csv

    if not frames_csv.is_file():
        raise InputError(f"replay output not found: {frames_csv} (run 'rowbag replay' first)")
    cols = read_frames_csv(frames_csv)
    if "t" not in cols or "v_cmd" not in cols:
        raise InputError(f"{frames_csv} is not a rowbag frames.csv (no t / v_cmd column)")
    c = {k: np.asarray(float_column(cols, k)) for k in ("t", "v_cmd", "w_cmd", "v_odom", "w_odom", "v_rec_cmd", "w_rec_cmd")}
    return {q: {"vs_odom": tracking_stats(c["t"], c[f"{q}_cmd"], c[f"{q}_odom"], max_lag_s).to_dict(),
                "vs_recorded_cmd": tracking_stats(c["t"], c[f"{q}_cmd"], c[f"{q}_rec_cmd"], max_lag_s).to_dict()}
            for q in ("v", "w")}


def read_bag_tracks(path: Path, cfg: Config) -> tuple[list[Any], Series | None, Series | None, dict[str, Any]]:
    """Decoded fixes, the odometry and recorded cmd_vel (v, w) series and bag facts; InputError
    when there is no GPS."""
    from rowbag.io.decode import navsatfix_to_fix, odometry_to_odom, twist_to_twist
    from rowbag.io.reader import open_bag
    from rowbag.io.roles import detect_roles

    with open_bag(path) as bag:
        roles = detect_roles(bag.topics, cfg.topics)
        if not roles.gps:
            listing = ", ".join(f"{n} ({i.msgtype})" for n, i in sorted(bag.topics.items())) or "none"
            raise InputError(f"{path}: no GPS (sensor_msgs/NavSatFix) topic; topics: {listing}")
        wanted = [t for t in (roles.gps, roles.odom, roles.cmd_vel) if t]
        fixes: list[Any] = []
        series: dict[str, list[tuple[float, float, float]]] = {"odom": [], "cmd": []}
        decode_failures = 0
        for bm in bag.messages(topics=wanted):
            try:
                if bm.topic == roles.gps:
                    fixes.append(navsatfix_to_fix(bm.msg))
                elif bm.topic == roles.odom:
                    o = odometry_to_odom(bm.msg)
                    series["odom"].append((o.stamp - bag.start_time, o.v, o.w))
                else:
                    c = twist_to_twist(bm.msg, bm.log_time)
                    series["cmd"].append((c.stamp - bag.start_time, c.v, c.w))
            except (ValueError, AttributeError, TypeError):
                decode_failures += 1
        facts = {"bag": Path(path).name, "format": bag.format, "start_time": bag.start_time,
                 "duration_s": bag.duration, "gps_topic": roles.gps, "odom_topic": roles.odom,
                 "decode_failures": decode_failures}
    return fixes, _series(series["odom"]), _series(series["cmd"]), facts


def _series(rows: list[tuple[float, float, float]]) -> Series | None:
    if not rows:
        return None
    a = np.array(sorted(rows), float)
    return Series(a[:, 0], a[:, 1], a[:, 2])


def evaluate_bag(
    path: Path, spec: RowSpec, cfg: Config, zone: UtmZone | None = None, replay_dir: Path | None = None
) -> tuple[dict[str, Any], RowLine, dict[str, Any]]:
    """One run of the report, the resolved row and the plot series."""
    fixes, odom, recorded_cmd, facts = read_bag_tracks(path, cfg)
    track = gps_track(fixes, facts["start_time"], cfg.evaluate.min_fix_status, cfg.evaluate.max_fix_sigma)
    if track.t.size < 2:
        raise InputError(f"{path}: fewer than two valid GPS fixes on {facts['gps_topic']} "
                         f"({track.total} read, {track.rejected_status} without a valid fix)")
    zone = zone or zone_for(float(track.lat[0]), float(track.lon[0]))
    row = spec.resolve(zone)
    offset = lane_offset(cfg.evaluate.lane, effective_row_width(cfg), cfg.rows.safety_margin)
    en = latlon_to_utm(track.lat, track.lon, zone)
    result = evaluate_track(track.t, en, row, offset, odom, cfg)
    run = {
        **facts,
        "zone": zone.label,
        "fixes": {"total": track.total, "valid": int(track.t.size), "rejected_status": track.rejected_status,
                  "rejected_sigma": track.rejected_sigma, "rejected_other": track.rejected_other,
                  "used": result["fixes_used"]},
        "window": result["window"],
        "metrics": result["metrics"],
        "sources": result["sources"],
        "commands": command_stats_from_frames(replay_dir / "frames.csv", cfg.evaluate.max_lag) if replay_dir else None,
    }
    series = result["series"]
    series["odom"] = odom
    series["recorded_cmd"] = recorded_cmd
    series["frames"] = replay_dir / "frames.csv" if replay_dir else None
    return run, row, series


def effective_row_width(cfg: Config) -> float:
    return cfg.evaluate.row_width if cfg.evaluate.row_width > 0 else cfg.rows.width_init


def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean ± std (population) of each metric over the runs that have it."""
    out = {}
    for k in METRICS:
        m, s, n = mean_std([r["metrics"].get(k) for r in runs])
        out[k] = {"mean": m, "std": s, "n": n}
    return out


def build_report(runs: list[dict[str, Any]], row: RowLine, cfg: Config) -> dict[str, Any]:
    """The report.json document (schemas/report.schema.json)."""
    width = effective_row_width(cfg)
    desired = desired_path(row, cfg.evaluate.lane, width, cfg.rows.safety_margin)
    doc = {
        "schema_version": SCHEMA_VERSION,
        "rowbag_version": __version__,
        "config_hash": cfg.hash(),
        "row": {"zone": row.zone.label, "start": list(row.start), "end": list(row.end), "length_m": row.length,
                "bearing_deg": (90.0 - math.degrees(row.heading)) % 360.0},
        "desired": {"lane": cfg.evaluate.lane, "row_width_m": width,
                    "offset_m": lane_offset(cfg.evaluate.lane, width, cfg.rows.safety_margin),
                    "start": list(desired.start), "end": list(desired.end)},
        "runs": runs,
        "aggregate": aggregate(runs),
    }
    return json_safe(doc)


# Columns of the Markdown table, in the order of the thesis' tables 6.5-6.8.
TABLE_COLUMNS = (
    ("clearance_time_s", "Clearance time [s]"),
    ("cum_heading_avg", "Cum. γ_avg [rad]"),
    ("heading_std", "γ_std [rad]"),
    ("v_avg", "v_avg [m/s]"),
    ("w_std", "ω_std [rad/s]"),
    ("mae", "MAE [m]"),
    ("mse", "MSE [m²]"),
)


def _cell(x: float | None) -> str:
    return "–" if x is None else f"{x:.3f}"


def report_markdown(report: dict[str, Any]) -> str:
    """A Markdown table like the thesis' tables 6.5-6.8: one row per bag, then mean ± std."""
    lane = {"center": "Centered", "right": "Right lane", "left": "Left lane"}[report["desired"]["lane"]]
    head = ["Bag", "Position"] + [title for _, title in TABLE_COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "| :--- | :---: | " + " | ".join(":---:" for _ in TABLE_COLUMNS) + " |"]
    for run in report["runs"]:
        lines.append("| " + " | ".join([run["bag"], lane] + [_cell(run["metrics"][k]) for k, _ in TABLE_COLUMNS]) + " |")
    if len(report["runs"]) > 1:
        agg = report["aggregate"]
        cells = [("–" if agg[k]["mean"] is None else f"{agg[k]['mean']:.3f} ± {agg[k]['std']:.3f}") for k, _ in TABLE_COLUMNS]
        lines.append("| " + " | ".join([f"mean ± std ({len(report['runs'])} runs)", lane] + cells) + " |")
    row = report["row"]
    caption = (f"Row {row['start'][0]:.2f},{row['start'][1]:.2f} → {row['end'][0]:.2f},{row['end'][1]:.2f} "
               f"(UTM {row['zone']}, {row['length_m']:.2f} m); desired path: {lane.lower()} "
               f"(offset {report['desired']['offset_m']:+.3f} m, row width {report['desired']['row_width_m']:.2f} m).")
    notes = []
    for run in report["runs"]:
        f = run["fixes"]
        notes.append(f"- {run['bag']}: {f['valid']}/{f['total']} fixes valid ({f['rejected_status']} without a fix, "
                     f"{f['rejected_sigma']} too imprecise, {f['rejected_other']} malformed/duplicate), "
                     + (f"{f['used']} in the clearance window; v/ω from {run['sources'].get('v_avg', 'n/a')}."
                        if run["window"] else "no valid fix inside the row while moving: no metrics."))
    return "\n".join(lines) + "\n\n" + caption + "\n\n" + "\n".join(notes) + "\n"


BagCall = tuple[Path, "Path | None"]  # (bag, its replay directory)
Evaluated = tuple[dict[str, Any], RowLine, dict[str, Any]]  # what evaluate_bag returns


def evaluate_serially(calls: list[BagCall], spec: RowSpec, cfg: Config, zone: UtmZone | None) -> list[Evaluated | None]:
    """``evaluate_bag`` of each call in this process (the default of ``evaluate_bags``)."""
    return [evaluate_bag(bag, spec, cfg, zone, replay_dir) for bag, replay_dir in calls]


def evaluate_bags(
    bags: list[Path], spec: RowSpec, cfg: Config, outdir: Path, zone: UtmZone | None = None,
    replay_dirs: list[Path] | None = None, plots: bool = True,
    map_bags: Callable[[list[BagCall], RowSpec, Config, UtmZone | None], list[Evaluated | None]] = evaluate_serially,
) -> dict[str, Any]:
    """Evaluate every bag against the same row, write report.json, report.md and plots.
    ``map_bags`` runs ``evaluate_bag`` over the bags (rowbag.fleet: processes or Ray tasks),
    None for a bag that failed (left out of the report); the first bag runs alone first, its
    UTM zone is the others' (as in one loop)."""
    from rowbag.outputs.plots import plot_commands, plot_lateral_error, plot_track
    from rowbag.outputs.summary import write_json

    if replay_dirs and len(replay_dirs) != len(bags):
        raise InputError(f"--replay given {len(replay_dirs)} times for {len(bags)} bags (give one per bag, same order)")
    spec.validate(zone)
    calls: list[BagCall] = [(bag, replay_dirs[i] if replay_dirs else None) for i, bag in enumerate(bags)]
    results = map_bags(calls[:1], spec, cfg, zone)
    if results[0] is not None and zone is None:
        zone = results[0][1].zone
    results += map_bags(calls[1:], spec, cfg, zone) if len(calls) > 1 else []
    if all(r is None for r in results):
        raise InputError("no bag could be evaluated")
    outdir.mkdir(parents=True, exist_ok=True)
    runs, all_series, row = [], [], None
    for (bag, _), result in zip(calls, results):
        if result is None:
            continue
        run, r, series = result
        if row is not None and r.zone != row.zone:
            raise InputError(f"{bag}: its fixes are in UTM zone {r.zone.label}, the first bag's in {row.zone.label}; give --utm-zone")
        zone = r.zone
        row = r
        runs.append(run)
        all_series.append((run["bag"], series))
    assert row is not None
    report = build_report(runs, row, cfg)
    write_json(outdir / "report.json", report)
    (outdir / "report.md").write_text(report_markdown(report))
    if plots:
        desired = desired_path(row, cfg.evaluate.lane, effective_row_width(cfg), cfg.rows.safety_margin)
        plot_track(outdir / "track_utm.png", row, desired, all_series)
        plot_lateral_error(outdir / "lateral_error.png", all_series, row.length)
        if any(s.get("frames") or s.get("odom") is not None or s.get("recorded_cmd") is not None for _, s in all_series):
            plot_commands(outdir / "commands.png", all_series)
    return report
