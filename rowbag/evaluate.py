"""``rowbag evaluate``: the thesis' navigation metrics (seed 6.2, tables 6.5-6.8) from the GPS
track of one or more bags (or GNSS text logs), against geo-referenced rows (seed 6.4).

Per track: NavSatFix → UTM (rowbag.geo); fixes below ``evaluate.min_fix_status`` (no fix) are
rejected and counted. The rows are a polyline given by the user (one row), the gaps of a surveyed
vineyard (``--vines``: every pass through a gap is scored on its own) or straight lines fitted to
the track's own passes (``--rows-from-track``). The desired path is the row centre line or the
centre of the chosen lane, both along the local normal of the polyline. Metrics are taken over the
*clearance window* of each pass: from the first to the last fix at which the rover is inside the
row (0 <= station <= length) and moving. v and ω come from the odometry twist when the bag has
odometry (GPS speed and heading rate otherwise; the source is reported).
"""

from __future__ import annotations

import json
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
    lane_offset,
    latlon_to_utm,
    load_row_file,
    parse_row_latlon,
    parse_utm_row,
    utm_to_latlon,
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

SCHEMA_VERSION = 2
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
    status: np.ndarray | None = None  # NavSatFix status per kept fix (None: the source has none)


@dataclass
class Series:
    """A time series (seconds since bag start) of (v, w)."""

    t: np.ndarray
    v: np.ndarray
    w: np.ndarray


@dataclass
class RowSpec:
    """How the user gave the rows; resolved once the UTM zone is known. Exactly one of: a row
    (``utm_row``, ``row_latlon`` or a ``geojson`` / CSV row file), a ``vines`` survey CSV, or
    ``from_track`` (rows fitted to the track's passes)."""

    utm_row: str | None = None
    row_latlon: str | None = None
    geojson: Path | None = None
    vines: Path | None = None
    from_track: bool = False

    @property
    def kind(self) -> str:
        return "vines" if self.vines else "track" if self.from_track else "row"

    def check_given_once(self) -> None:
        given = [x for x in (self.utm_row, self.row_latlon, self.geojson, self.vines, self.from_track) if x]
        if len(given) != 1:
            raise InputError("give the rows exactly once: --utm-row E1,N1,E2,N2, --row-latlon lat1,lon1,lat2,lon2, "
                             "--row-file ROW.geojson|ROW.csv, --vines VINES.csv or --rows-from-track")

    def validate(self, zone: UtmZone | None) -> None:
        """Fail on malformed rows before any bag is read (the UTM zone does not matter here)."""
        self.check_given_once()
        if self.kind == "row":
            self.resolve(zone or UtmZone(31, True), zone_given=zone is not None)
        elif self.vines and not Path(self.vines).is_file():
            raise InputError(f"vine CSV not found: {self.vines}")

    def resolve(self, zone: UtmZone, zone_given: bool = True) -> RowLine:
        """The one given row in ``zone``; lat/lon rows use the zone of their first end when not
        ``zone_given``."""
        self.check_given_once()
        if self.kind != "row":
            raise InputError("a vine survey or track-fitted rows are not one row")
        if self.utm_row:
            return parse_utm_row(self.utm_row, zone)
        if self.row_latlon:
            return parse_row_latlon(self.row_latlon, zone if zone_given else None)
        return load_row_file(self.geojson, zone if zone_given else None)  # type: ignore[arg-type]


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
    status = np.array([f.status for f in good], int)[keep]
    return GpsTrack(t[keep], lat, lon, total, total - len(ok_status), len(precise) - int(keep.sum()),
                    len(ok_status) - len(precise), status)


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


def command_stats_from_frames(frames_csv: Path, max_lag_s: float, min_lag_correlation: float = 0.0) -> dict[str, Any]:
    """Commanded-vs-actual statistics of a replay's frames.csv (``--replay OUTDIR``)."""
    from rowbag.outputs.frames_csv import float_column, read_frames_csv

    if not frames_csv.is_file():
        raise InputError(f"replay output not found: {frames_csv} (run 'rowbag replay' first)")
    cols = read_frames_csv(frames_csv)
    if "t" not in cols or "v_cmd" not in cols:
        raise InputError(f"{frames_csv} is not a rowbag frames.csv (no t / v_cmd column)")
    c = {k: np.asarray(float_column(cols, k)) for k in ("t", "v_cmd", "w_cmd", "v_odom", "w_odom", "v_rec_cmd", "w_rec_cmd")}
    return {q: {"vs_odom": tracking_stats(c["t"], c[f"{q}_cmd"], c[f"{q}_odom"], max_lag_s, min_lag_correlation).to_dict(),
                "vs_recorded_cmd": tracking_stats(c["t"], c[f"{q}_cmd"], c[f"{q}_rec_cmd"], max_lag_s,
                                                  min_lag_correlation).to_dict()}
            for q in ("v", "w")}


@dataclass
class Track:
    """The valid fixes of one input (bag or GNSS text log) in UTM, with what else it recorded."""

    path: Path
    name: str
    zone: UtmZone
    t: np.ndarray  # s since the input's start
    lat: np.ndarray
    lon: np.ndarray
    en: np.ndarray  # (N, 2) UTM easting, northing
    status: np.ndarray | None  # NavSatFix status per fix (None: a text log has none)
    facts: dict[str, Any]  # bag, format, start_time, duration_s, gps_topic, odom_topic, decode_failures
    fixes: dict[str, int]  # total, valid, rejected_status, rejected_sigma, rejected_other
    odom: Series | None = None
    recorded_cmd: Series | None = None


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


def check_zone(lat: np.ndarray, lon: np.ndarray, zone: UtmZone, what: str) -> None:
    """InputError unless the fixes lie in ``zone``'s hemisphere and within 1° of longitude of its
    band (a neighbour zone is fine near a zone border; a zone on the other side of the world is
    not)."""
    mlat, mlon = float(np.median(lat)), float(np.median(lon))
    lo = -180.0 + 6.0 * (zone.number - 1)
    dlon = (mlon - lo + 180.0) % 360.0 - 180.0  # longitude east of the band's west edge, wrapped
    natural = zone_for(mlat, mlon)
    if natural == zone:  # also the Norway / Svalbard zones, wider than 6°
        return
    if (mlat >= 0.0) != zone.north or not -1.0 <= dlon <= 7.0:
        raise InputError(f"{what}: UTM zone {zone.label} does not contain the track "
                         f"(fixes around lat {mlat:.4f}, lon {mlon:.4f}: zone {natural.label})")


def bag_track(path: Path, cfg: Config, zone: UtmZone | None) -> Track:
    """The GPS track of a bag; InputError without two valid fixes or in a zone not its own."""
    fixes, odom, recorded_cmd, facts = read_bag_tracks(path, cfg)
    tr = gps_track(fixes, facts["start_time"], cfg.evaluate.min_fix_status, cfg.evaluate.max_fix_sigma)
    if tr.t.size < 2:
        raise InputError(f"{path}: fewer than two valid GPS fixes on {facts['gps_topic']} "
                         f"({tr.total} read, {tr.rejected_status} without a valid fix)")
    if zone is not None:
        check_zone(tr.lat, tr.lon, zone, str(path))
    zone = zone or zone_for(float(tr.lat[0]), float(tr.lon[0]))
    counts = {"total": tr.total, "valid": int(tr.t.size), "rejected_status": tr.rejected_status,
              "rejected_sigma": tr.rejected_sigma, "rejected_other": tr.rejected_other}
    return Track(Path(path), facts["bag"], zone, tr.t, tr.lat, tr.lon, latlon_to_utm(tr.lat, tr.lon, zone),
                 tr.status, facts, counts, odom, recorded_cmd)


def text_track(path: Path, zone: UtmZone | None, columns: tuple[int, int, int]) -> Track:
    """A GNSS text log: whitespace-separated numbers, one fix per line, ``columns`` (1-based) the
    time (s), UTM easting and northing (m) in ``zone`` — e.g. the LFuji RTK track (1, 3, 4 in
    zone 31N). Lines starting with ``#`` are skipped; non-finite or repeated stamps are dropped
    and counted."""
    if zone is None:
        raise InputError(f"{path}: a text track is in UTM: give its zone with --utm-zone (e.g. 31N)")
    try:
        a = np.loadtxt(path, comments="#", ndmin=2)
    except FileNotFoundError:
        raise InputError(f"track not found: {path}") from None
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a whitespace-separated numeric track ({str(exc).splitlines()[0]})") from None
    if a.shape[0] == 0 or max(columns) > a.shape[1]:
        raise InputError(f"{path}: needs columns {','.join(map(str, columns))}, has {a.shape[1] if a.size else 0}")
    t, e, n = (a[:, c - 1] for c in columns)
    ok = np.isfinite(t) & np.isfinite(e) & np.isfinite(n)
    order = np.argsort(t[ok], kind="stable")
    t, e, n = t[ok][order], e[ok][order], n[ok][order]
    keep = np.concatenate(([True], np.diff(t) > 0)) if t.size else np.zeros(0, bool)
    t, e, n = t[keep], e[keep], n[keep]
    if t.size < 2:
        raise InputError(f"{path}: fewer than two valid fixes")
    if not (np.all((e > 100_000.0) & (e < 900_000.0)) and np.all((n >= 0.0) & (n <= 10_000_000.0))):
        raise InputError(f"{path}: columns {columns[1]},{columns[2]} are not UTM easting / northing "
                         f"(easting {e.min():.0f}-{e.max():.0f} m, northing {n.min():.0f}-{n.max():.0f} m)")
    en = np.column_stack([e, n])
    latlon = utm_to_latlon(en, zone)
    facts = {"bag": Path(path).name, "format": "text", "start_time": float(t[0]), "duration_s": float(t[-1] - t[0]),
             "gps_topic": f"columns {','.join(map(str, columns))}", "odom_topic": None, "decode_failures": 0}
    counts = {"total": int(a.shape[0]), "valid": int(t.size), "rejected_status": 0, "rejected_sigma": 0,
              "rejected_other": int(a.shape[0] - t.size)}
    return Track(Path(path), facts["bag"], zone, t - t[0], latlon[:, 0], latlon[:, 1], en, None, facts, counts)


def check_replay_dir(replay_dir: Path, bag: Path) -> None:
    """InputError unless ``replay_dir`` holds a replay of this bag (summary.json ``bag.sha256``,
    rowbag.identity); a summary without an identity is accepted (older rowbag)."""
    from rowbag.identity import bag_sha256

    summary = replay_dir / "summary.json"
    if not summary.is_file():
        raise InputError(f"replay output not found: {replay_dir} has no summary.json (run 'rowbag replay {bag} -o {replay_dir}' first)")
    try:
        recorded = json.loads(summary.read_text()).get("bag", {}).get("sha256")
    except (ValueError, AttributeError, UnicodeDecodeError):
        raise InputError(f"--replay {replay_dir}: summary.json is not valid JSON") from None
    if recorded and Path(bag).exists() and recorded != bag_sha256(bag):
        raise InputError(f"--replay {replay_dir} was made from another bag than {bag} (bag sha256 {recorded[:12]}… differs)")


def effective_row_width(cfg: Config) -> float:
    return cfg.evaluate.row_width if cfg.evaluate.row_width > 0 else cfg.rows.width_init


def lane_bounds(cfg: Config) -> tuple[float, float]:
    """Lateral bounds (left +) of the desired lane: the free space's borders moved in by the
    safety margin (eq. 5.4), halved towards the chosen side for a right / left lane (eq. 5.5/5.6)."""
    half = max(effective_row_width(cfg) / 2.0 - cfg.rows.safety_margin, 0.0)
    return {"center": (-half, half), "right": (-half, 0.0), "left": (0.0, half)}[cfg.evaluate.lane]


def find_passes(track: Track, spec: RowSpec, cfg: Config, vineyard: Any = None) -> list[Any]:
    """The passes of a track: along the one given row (split where the rover turns, each pass
    against the row directed the way it drove), through every surveyed gap (``vineyard``), or
    found from the track with fitted rows. InputError when the rows are nowhere near the track
    (says how far)."""
    from rowbag.passes import Pass, passes_from_track, passes_through_gaps, split_at_turns
    from rowbag.vineyard import gap_of_fixes

    ev = cfg.evaluate
    if spec.kind == "row":
        row = spec.resolve(track.zone)
        if row.zone != track.zone:
            raise InputError(f"{track.path}: its fixes are in UTM zone {track.zone.label}, the row in {row.zone.label}; give --utm-zone")
        closest = float(np.min(row.distance(track.en)))
        if closest > ev.max_row_distance:
            raise InputError(f"{track.path}: no fix comes within {ev.max_row_distance:g} m of the row "
                             f"(closest fix {closest:.1f} m away): wrong row, zone or bag?")
        s, _ = row.project(track.en)
        passes = []
        for i, j in split_at_turns(s, min(ev.min_pass_length, 0.5 * row.length)):
            if max(s[i], s[j]) < 0.0 or min(s[i], s[j]) > row.length:
                continue  # a stretch beyond the row's ends (headland)
            forward = s[j] >= s[i]
            passes.append(Pass(len(passes) + 1, i, j, row if forward else row.reversed(), row.name,
                               "forward" if forward else "reverse", fitted=False))
        return passes or [Pass(1, 0, track.t.size - 1, row, row.name, "forward", fitted=False)]
    if spec.kind == "vines":
        passes = passes_through_gaps(track.t, track.en, vineyard.gaps, ev.min_pass_length)
        if not passes:
            _, nearest = gap_of_fixes(track.en, vineyard.gaps)
            raise InputError(f"{track.path}: no pass of at least {ev.min_pass_length:g} m through a gap of the surveyed "
                             f"vineyard (closest fix {float(np.min(nearest)):.1f} m from a gap's centre line)")
        return passes
    passes = passes_from_track(track.t, track.en, track.zone, ev.min_pass_length, ev.min_speed, ev.speed_span,
                               ev.gap_tolerance)
    if not passes:
        raise InputError(f"{track.path}: no straight pass of at least {ev.min_pass_length:g} m found in the track")
    return passes


def evaluate_pass(track: Track, p: Any, offset: float, cfg: Config) -> tuple[dict[str, Any], dict[str, Any]]:
    """Metrics of one pass (rowbag.passes.Pass) and its per-fix series."""
    sl = slice(p.i0, p.i1 + 1)
    result = evaluate_track(track.t[sl], track.en[sl], p.row, offset, track.odom, cfg)
    run = {
        **track.facts,
        "zone": track.zone.label,
        "pass": {"index": p.index, "row": p.gap, "direction": p.direction, "row_fitted": p.fitted,
                 "t_first": float(track.t[p.i0]), "t_last": float(track.t[p.i1])},
        "fixes": {**track.fixes, "used": result["fixes_used"]},
        "window": result["window"],
        "metrics": result["metrics"],
        "sources": result["sources"],
    }
    return run, result["series"]


def total_metrics(runs: list[dict[str, Any]]) -> dict[str, float | None]:
    """The total over several runs (passes), as if their clearance windows were one run:
    clearance times summed; v_avg and ω_std (root mean square) weighted by clearance time; MAE,
    MSE, the heading mean and std pooled over the fixes of the windows (each run weighted by
    its fixes used); the largest error."""
    ok = [r for r in runs if r["window"] is not None]
    if not ok:
        return {k: None for k in METRICS}

    def col(key: str) -> np.ndarray:
        return np.array([np.nan if r["metrics"][key] is None else r["metrics"][key] for r in ok], float)

    n = np.array([r["fixes"]["used"] for r in ok], float)
    time = col("clearance_time_s")

    def weighted(x: np.ndarray, w: np.ndarray) -> float | None:
        keep = np.isfinite(x) & (w > 0)
        return float(np.average(x[keep], weights=w[keep])) if keep.any() else None

    mu, sd = col("cum_heading_avg"), col("heading_std")
    mean_h = weighted(mu, n)
    second = weighted(sd**2 + mu**2, n)
    w_ms = weighted(col("w_std") ** 2, time)
    return {
        "clearance_time_s": float(np.nansum(time)),
        "cum_heading_avg": mean_h,
        "heading_std": float(np.sqrt(max(second - mean_h**2, 0.0))) if second is not None and mean_h is not None else None,
        "v_avg": weighted(col("v_avg"), time),
        "w_std": float(np.sqrt(w_ms)) if w_ms is not None else None,
        "mae": weighted(col("mae"), n),
        "mse": weighted(col("mse"), n),
        "max_abs_error": float(np.nanmax(col("max_abs_error"))) if np.isfinite(col("max_abs_error")).any() else None,
    }


def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean ± std (population) of each metric over the runs that have it."""
    out = {}
    for k in METRICS:
        m, s, n = mean_std([r["metrics"].get(k) for r in runs])
        out[k] = {"mean": m, "std": s, "n": n}
    return out


def row_record(row: RowLine, source: str) -> dict[str, Any]:
    return {"name": row.name, "zone": row.zone.label, "start": list(row.start), "end": list(row.end),
            "length_m": row.length, "bearing_deg": (90.0 - math.degrees(row.heading)) % 360.0,
            "vertices": len(row.vertices), "source": source}


def build_report(runs: list[dict[str, Any]], rows: list[RowLine] | RowLine, cfg: Config, source: str = "given") -> dict[str, Any]:
    """The report.json document (schemas/report.schema.json): one run per bag and pass."""
    rows = [rows] if isinstance(rows, RowLine) else rows
    width = effective_row_width(cfg)
    seen: dict[str, dict[str, Any]] = {}
    for r in rows:
        seen.setdefault(r.name, row_record(r, source))
    doc = {
        "schema_version": SCHEMA_VERSION,
        "rowbag_version": __version__,
        "config_hash": cfg.hash(),
        "rows": list(seen.values()),
        "desired": {"lane": cfg.evaluate.lane, "row_width_m": width,
                    "offset_m": lane_offset(cfg.evaluate.lane, width, cfg.rows.safety_margin)},
        "runs": runs,
        "aggregate": aggregate(runs),
        "total": total_metrics(runs),
        "lag_min_correlation": cfg.evaluate.lag_min_correlation,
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


def _stats_line(label: str, s: dict[str, Any]) -> str:
    lag = "–" if s["lag_s"] is None else f"{s['lag_s']:.2f}"
    peak = "–" if s.get("lag_correlation") is None else f"{s['lag_correlation']:.2f}"
    return f"| {label} | {s['n']} | {_cell(s['mae'])} | {_cell(s['rmse'])} | {_cell(s['bias'])} | {_cell(s['correlation'])} | {lag} | {peak} |"


def commands_markdown(report: dict[str, Any]) -> list[str]:
    """Commanded-vs-actual statistics per bag with a replay (lag only where its peak is strong)."""
    lines: list[str] = []
    done = set()
    for run in report["runs"]:
        c = run.get("commands")
        if not c or run["bag"] in done:
            continue
        done.add(run["bag"])
        lines += ["", f"Commanded (rowbag replay) vs actual, {run['bag']}:", "",
                  "| Series | n | MAE | RMSE | Bias | r | Lag [s] | Peak r |", "| :--- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for q, unit in (("v", "m/s"), ("w", "rad/s")):
            lines.append(_stats_line(f"{q} [{unit}] vs odometry", c[q]["vs_odom"]))
            lines.append(_stats_line(f"{q} [{unit}] vs recorded cmd_vel", c[q]["vs_recorded_cmd"]))
    if lines:
        lines += ["", f"Lag: delay of the actual series behind rowbag's command at the cross-correlation peak, "
                  f"shown only where the peak reaches {report.get('lag_min_correlation', 0.5):g}."]
    return lines


def report_markdown(report: dict[str, Any]) -> str:
    """A Markdown table like the thesis' tables 6.5-6.8: one row per bag and pass, then mean ±
    std and the pooled total over the passes; commanded-vs-actual statistics when replayed."""
    lane = {"center": "Centered", "right": "Right lane", "left": "Left lane"}[report["desired"]["lane"]]
    head = ["Bag", "Pass", "Row", "Position"] + [title for _, title in TABLE_COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "| :--- | :---: | :--- | :---: | " + " | ".join(":---:" for _ in TABLE_COLUMNS) + " |"]
    for run in report["runs"]:
        p = run["pass"]
        arrow = "" if p["direction"] == "forward" else " (reverse)"
        lines.append("| " + " | ".join([run["bag"], str(p["index"]), p["row"] + arrow, lane]
                                       + [_cell(run["metrics"][k]) for k, _ in TABLE_COLUMNS]) + " |")
    n = len(report["runs"])
    if n > 1:
        agg = report["aggregate"]
        cells = [("–" if agg[k]["mean"] is None else f"{agg[k]['mean']:.3f} ± {agg[k]['std']:.3f}") for k, _ in TABLE_COLUMNS]
        lines.append("| " + " | ".join([f"mean ± std ({n} runs)", "", "", lane] + cells) + " |")
        tot = report["total"]
        lines.append("| " + " | ".join([f"total ({n} runs)", "", "", lane] + [_cell(tot[k]) for k, _ in TABLE_COLUMNS]) + " |")
    rows = report["rows"]
    if len(rows) == 1:
        r = rows[0]
        caption = (f"Row {r['name']}: {r['start'][0]:.2f},{r['start'][1]:.2f} → {r['end'][0]:.2f},{r['end'][1]:.2f} "
                   f"(UTM {r['zone']}, {r['length_m']:.2f} m, {r['vertices']} vertices, {r['source']})")
    else:
        caption = f"{len(rows)} rows ({rows[0]['source']}, UTM {rows[0]['zone']}): " + ", ".join(
            f"{r['name']} {r['length_m']:.1f} m" for r in rows)
    caption += (f"; desired path: {lane.lower()} (offset {report['desired']['offset_m']:+.3f} m along the row's normal, "
                f"row width {report['desired']['row_width_m']:.2f} m). Total: clearance times summed, v_avg / ω_std "
                "weighted by clearance time, heading and error statistics over all fixes in the passes' windows.")
    notes, done = [], set()
    for run in report["runs"]:
        if run["bag"] in done:
            continue
        done.add(run["bag"])
        f = run["fixes"]
        used = sum(r["fixes"]["used"] for r in report["runs"] if r["bag"] == run["bag"])
        passes = sum(1 for r in report["runs"] if r["bag"] == run["bag"])
        notes.append(f"- {run['bag']}: {f['valid']}/{f['total']} fixes valid ({f['rejected_status']} without a fix, "
                     f"{f['rejected_sigma']} too imprecise, {f['rejected_other']} malformed/duplicate), "
                     f"{used} in the clearance windows of {passes} pass(es); v/ω from {run['sources'].get('v_avg', 'n/a')}.")
    no_window = [f"{r['bag']} pass {r['pass']['index']}" for r in report["runs"] if r["window"] is None]
    if no_window:
        notes.append(f"- no valid fix inside the row while moving (no metrics): {', '.join(no_window)}.")
    return "\n".join(lines + ["", caption, ""] + notes + commands_markdown(report)) + "\n"


def evaluate_bag(
    path: Path, spec: RowSpec, cfg: Config, zone: UtmZone | None = None, replay_dir: Path | None = None
) -> tuple[dict[str, Any], RowLine, dict[str, Any]]:
    """The first pass of one bag against one row: its run, the row and the plot series (the
    single-row case ``rowbag bench`` uses)."""
    track = bag_track(path, cfg, zone)
    run, p, series = evaluate_tracks([track], spec, cfg, [replay_dir] if replay_dir else None)[0][0]
    return run, p.row, series


def evaluate_tracks(tracks: list[Track], spec: RowSpec, cfg: Config, replay_dirs: list[Path | None] | None = None,
                    vineyard: Any = None) -> list[list[tuple[dict[str, Any], Any, dict[str, Any]]]]:
    """Per track, its passes as (run, pass, series)."""
    offset = lane_offset(cfg.evaluate.lane, effective_row_width(cfg), cfg.rows.safety_margin)
    out = []
    for i, track in enumerate(tracks):
        commands = None
        replay_dir = replay_dirs[i] if replay_dirs else None
        if replay_dir is not None:
            check_replay_dir(replay_dir, track.path)
            commands = command_stats_from_frames(replay_dir / "frames.csv", cfg.evaluate.max_lag,
                                                 cfg.evaluate.lag_min_correlation)
        per = []
        for p in find_passes(track, spec, cfg, vineyard):
            run, series = evaluate_pass(track, p, offset, cfg)
            run["commands"] = commands
            series.update(odom=track.odom, recorded_cmd=track.recorded_cmd,
                          frames=replay_dir / "frames.csv" if replay_dir is not None else None, row=p.row, i0=p.i0)
            per.append((run, p, series))
        out.append(per)
    return out


def read_tracks_serially(bags: list[Path], cfg: Config, zone: UtmZone | None) -> list[Track | None]:
    """``bag_track`` of each bag in this process (the default of ``evaluate_bags``)."""
    return [bag_track(bag, cfg, zone) for bag in bags]


def evaluate_bags(
    bags: list[Path], spec: RowSpec, cfg: Config, outdir: Path, zone: UtmZone | None = None,
    replay_dirs: list[Path] | None = None, plots: bool = True, text_tracks: list[Path] | None = None,
    track_columns: tuple[int, int, int] = (1, 3, 4),
    map_tracks: Callable[[list[Path], Config, UtmZone | None], list[Track | None]] | None = None,
    on_runs: Callable[[Path, list[dict[str, Any]]], None] | None = None,
) -> dict[str, Any]:
    """Evaluate every bag (and GNSS text track) against the rows; write report.json, report.md,
    the per-fix table (fixes.csv, fixes.parquet) and the plots. ``map_tracks`` reads the bags'
    tracks (``bag_track``; rowbag.fleet: processes or Ray tasks), None for a bag that failed (left
    out of the report); the first bag is read alone first, its UTM zone is the others'.
    ``on_runs(path, runs)``: each input's runs (one per pass), e.g. for a table per bag."""
    from rowbag.outputs.fix_table import fix_table, write_fix_table
    from rowbag.outputs.plots import plot_commands, plot_lateral_error, plot_track
    from rowbag.outputs.summary import write_json

    if replay_dirs and len(replay_dirs) != len(bags):
        raise InputError(f"--replay given {len(replay_dirs)} directories for {len(bags)} bags (give one per bag, same order)")
    spec.validate(zone)
    read = map_tracks or read_tracks_serially
    tracks: list[Track] = []
    kept_dirs: list[Path | None] = []
    if bags:
        first = read(bags[:1], cfg, zone)
        zone = zone or (first[0].zone if first[0] is not None else None)
        got = first + (read(bags[1:], cfg, zone) if len(bags) > 1 else [])
        for i, (bag, track) in enumerate(zip(bags, got)):
            if track is None:
                continue
            if zone is not None and track.zone != zone:
                raise InputError(f"{bag}: its fixes are in UTM zone {track.zone.label}, the first bag's in {zone.label}; give --utm-zone")
            zone = zone or track.zone
            tracks.append(track)
            kept_dirs.append(replay_dirs[i] if replay_dirs else None)
        if not tracks and not text_tracks:
            raise InputError("no bag could be evaluated")
    for path in text_tracks or []:
        tracks.append(text_track(path, zone, track_columns))
        kept_dirs.append(None)
    if not tracks:
        raise InputError("no bag or --track given")
    vineyard = None
    if spec.kind == "vines":
        from rowbag.vineyard import build_vineyard

        vineyard = build_vineyard(spec.vines, tracks[0].zone, cfg.evaluate.vine_smoothing, cfg.evaluate.vine_step)  # type: ignore[arg-type]
    per_track = evaluate_tracks(tracks, spec, cfg, kept_dirs if replay_dirs else None, vineyard)
    items = [x for per in per_track for x in per]
    runs = [r for r, _, _ in items]
    source = {"row": "given", "vines": f"vine survey {Path(spec.vines).name}" if spec.vines else "", "track": "fitted to the pass"}[spec.kind]
    rows = [g.centre for g in vineyard.gaps if any(p.gap == g.name for _, p, _ in items)] if vineyard else [p.row for _, p, _ in items]
    report = build_report(runs, rows, cfg, source)
    if on_runs is not None:
        for track, per in zip(tracks, per_track):
            on_runs(track.path, [r for r, _, _ in per])
    outdir.mkdir(parents=True, exist_ok=True)
    write_json(outdir / "report.json", report)
    (outdir / "report.md").write_text(report_markdown(report))
    write_fix_table(outdir, fix_table(tracks, per_track, cfg.evaluate.lane))
    if plots:
        labelled = [(f"{r['bag']} #{r['pass']['index']}" if len(items) > 1 else r["bag"], s) for r, _, s in items]
        plot_track(outdir / "track_utm.png", labelled, offset=report["desired"]["offset_m"],
                   half_width=effective_row_width(cfg) / 2.0, vineyard=vineyard, lane_bounds=lane_bounds(cfg))
        plot_lateral_error(outdir / "lateral_error.png", labelled)
        per_bag = [(per[0][0]["bag"], per[0][2]) for per in per_track if per]
        if any(s.get("frames") or s.get("odom") is not None or s.get("recorded_cmd") is not None for _, s in per_bag):
            plot_commands(outdir / "commands.png", per_bag)
    return report
