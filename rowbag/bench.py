"""``rowbag bench``: the thesis' experiments (tables 6.5-6.8) re-run in closed loop.

A matrix of worlds × sensors × lanes × seeds is simulated with rowbag's own simulator
(rowbag.sim) driven by a controller — the thesis' pipeline (``nmpc``: rowbag.pipeline.Navigator,
``rowbag simulate --driver rowbag``) or the peer baseline (``segmin``: rowbag.baselines.segmin,
camera sensors only, centre lane only since it has no lane selection). Every run is scored from
the simulator's ground-truth sidecar with rowbag.metrics (the thesis' sim tables come from
Gazebo ground truth too) and, when available, with ``rowbag evaluate`` on the log's GPS. The
table is written in the thesis' format, the thesis' own figures beside the matching rows.

NMPC runs also record the fraction of their frames with obstacle points on the lane path
(``path_obstacle_fraction``, :class:`NmpcFrameProbe`): the worlds place no obstacle in the
lanes, so these are the row detector's false positives (tall grass, canopy, noise), which the
NMPC detours or slows for. A failed check cites it, and the other figures that explain it, as
its "why" (:func:`failure_reason`, :func:`baseline_reason`).

Target-approach runs (rows with fruit boxes and odometry drift) count boxes approached /
missed / double stops from the true trajectory: a stop is the rover standing still inside the
row; it belongs to the box whose along-row position is nearest.
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from rowbag import __version__, metrics
from rowbag.geometry import pose_matrix, wrap_angle
from rowbag.outputs.summary import json_safe
from rowbag.config import Config

WORLDS = ("straight", "curved", "pergola", "riseholme")
SENSORS = ("vlp16", "d435", "d455")
CAMERAS = ("d435", "d455")
LANES = ("center", "right")
CONTROLLERS = ("nmpc", "segmin")

# ------------------------------------------------------------------------- thesis' own figures
# Tables 6.5-6.8 of the seed, in the order (clearance time, Cum. γ_avg, v_avg, ω_std, MAE, MSE),
# each (mean, std) or None where the thesis has no figure. Tables 6.7/6.8 (real vineyards) give
# γ_std instead of Cum. γ_avg and no clearance time. Sensor mapping (ours): vlp16 → "LIDAR",
# d435 (camera point cloud) → "PCD cam", d455 → "RGBD cam", both without input segmentation.
METRICS = ("clearance_time", "cum_gamma_avg", "v_avg", "w_std", "mae", "mse")


@dataclass(frozen=True)
class ThesisRow:
    table: str  # "6.5" ...
    label: str  # the thesis' row name
    figures: dict[str, tuple[float, float | None] | None]
    note: str = ""


def _row(table: str, label: str, values: Iterable[tuple[float, float | None] | None], note: str = "",
         names: tuple[str, ...] = METRICS) -> ThesisRow:
    return ThesisRow(table, label, dict(zip(names, values)), note)


_REAL = ("clearance_time", "gamma_std", "v_avg", "w_std", "mae", "mse")
THESIS: dict[tuple[str, str, str], ThesisRow] = {
    ("straight", "vlp16", "center"): _row("6.5", "LIDAR", [(49.528, 0.167), (0.036, 0.001), (0.395, 0.002), (0.034, 0.001), (0.034, 0.001), (0.001, 0.000)]),
    ("straight", "d435", "center"): _row("6.5", "PCD cam, no seg", [(52.586, 4.130), (0.045, 0.001), (0.377, 0.019), (0.038, 0.001), (0.048, 0.005), (0.003, 0.001)]),
    ("straight", "d455", "center"): _row("6.5", "RGBD cam, no seg", [(49.321, 0.356), (0.011, 0.005), (0.395, 0.001), (0.046, 0.004), (0.104, 0.011), (0.018, 0.004)]),
    ("curved", "vlp16", "center"): _row("6.6", "LIDAR", [(52.080, 0.220), (-0.024, 0.001), (0.397, 0.001), (0.036, 0.001), (0.102, 0.001), (0.015, 0.000)]),
    ("curved", "d435", "center"): _row("6.6", "PCD cam, no seg", [(52.157, 0.673), (0.002, 0.002), (0.393, 0.002), (0.041, 0.003), (0.068, 0.004), (0.007, 0.001)]),
    ("curved", "d455", "center"): _row("6.6", "RGBD cam, no seg", [(51.763, 0.228), (-0.011, 0.002), (0.394, 0.001), (0.056, 0.007), (0.188, 0.005), (0.051, 0.003)]),
    ("riseholme", "d435", "center"): _row("6.7", "PCD camera, centered, v_max 0.4 (real)", [None, (0.031, 0.007), (0.399, 0.000), (0.042, 0.002), (0.165, 0.007), (0.035, 0.000)], names=_REAL),
    ("riseholme", "d435", "right"): _row("6.7", "PCD camera, right lane, v_max 0.5 (real)", [None, (0.388, 0.395), (0.488, 0.007), (0.184, 0.108), (0.204, 0.098), (0.070, 0.044)], "thesis at v_max 0.5", names=_REAL),
    ("riseholme", "vlp16", "right"): _row("6.7", "LIDAR, right lane, v_max 0.5 (real)", [None, (0.0153, None), (0.4989, None), (0.0271, None), (0.1519, None), (0.0294, None)], "thesis at v_max 0.5", names=_REAL),
    ("pergola", "d435", "center"): _row("6.8", "PCD camera, centered (real)", [None, (0.122, None), (0.399, None), (0.063, None), (0.313, None), (0.129, None)], names=_REAL),
    ("pergola", "d435", "right"): _row("6.8", "PCD camera, right lane (real)", [None, (0.047, None), (0.399, None), (0.04, None), (0.092, None), (0.011, None)], names=_REAL),
}
THESIS_TARGETS = {"boxes": 14, "approached": 11, "double_stops": 2, "note": "thesis 6.4, real vineyard, Jackal"}


# ------------------------------------------------------------------------------------ the matrix
@dataclass(frozen=True)
class Case:
    """One closed-loop run."""

    controller: str  # "nmpc" | "segmin"
    world: str
    sensor: str
    lane: str  # "center" | "right"
    seed: int
    row_length: float  # m
    n_boxes: int = 0  # fruit boxes in the row (target-approach runs)
    odom_drift: bool = False

    @property
    def name(self) -> str:
        kind = f"-boxes{self.n_boxes}" if self.n_boxes else ""
        return f"{self.controller}-{self.world}-{self.sensor}-{self.lane}{kind}-s{self.seed}"

    @property
    def group(self) -> tuple[str, str, str, str]:
        return (self.controller, self.world, self.sensor, self.lane)


FULL_ROW_LENGTH = 20.0  # m; the simulator's default row (thesis' Gazebo rows: ≈ 20 m at 0.4 m/s)
REDUCED_ROW_LENGTH = 6.0  # m; the test-suite matrix
TARGET_ROW_LENGTH = 16.0  # m; rows with 3-5 fruit boxes need room (boxes from 4 m to L - 3 m)
REDUCED_TARGET_ROW_LENGTH = 12.0  # m; 3 boxes 2.5 m apart


def build_matrix(seeds: int = 5, row_length: float | None = None, reduced: bool = False,
                 worlds: Iterable[str] = WORLDS, controllers: Iterable[str] = CONTROLLERS,
                 target_runs: bool = True, lanes: Iterable[str] = LANES) -> list[Case]:
    """The navigation matrix plus the target-approach runs, in a fixed order.

    SegMin runs only with camera sensors (it needs a depth image) and in the centre lane (it has
    no lane selection). ``reduced``: one seed per cell (the test-suite matrix). Target runs: NMPC,
    D435, straight rows with 3, 4, 5, 3 boxes (15 in all) and odometry drift; one row when reduced.
    ``worlds`` / ``controllers`` / ``lanes`` select cells (matrix order is kept).
    """
    if reduced:
        seeds = 1
    if row_length is None:
        row_length = REDUCED_ROW_LENGTH if reduced else FULL_ROW_LENGTH
    controllers = [c for c in CONTROLLERS if c in set(controllers)]
    cases: list[Case] = []
    for world in [w for w in WORLDS if w in set(worlds)]:
        for lane in [ln for ln in LANES if ln in set(lanes)]:
            for sensor in SENSORS:
                for controller in controllers:
                    if controller == "segmin" and (sensor not in CAMERAS or lane != "center"):
                        continue
                    for seed in range(seeds):
                        cases.append(Case(controller, world, sensor, lane, seed, row_length))
    if target_runs and "nmpc" in controllers:
        boxes = (3,) if reduced else (3, 4, 5, 3)
        length = max(row_length, REDUCED_TARGET_ROW_LENGTH if reduced else TARGET_ROW_LENGTH)
        for i, n in enumerate(boxes):
            cases.append(Case("nmpc", "straight", "d435", "center", 100 + i, length, n_boxes=n, odom_drift=True))
    return cases


# ---------------------------------------------------------------------------- track geometry
def project_onto_polyline(xy: np.ndarray, line: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Along-line distance, signed lateral offset (left positive) and line heading at the foot
    point, for every point of ``xy`` (N, 2) against the polyline ``line`` (M, 2), M >= 2.

    Points beyond the ends are extrapolated along the first / last segment, so a rover before the
    row start has a negative along coordinate.
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    line = np.asarray(line, float)
    seg = np.diff(line, axis=0)  # (M-1, 2)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    keep = seg_len > 1e-9
    seg, seg_len, starts = seg[keep], seg_len[keep], line[:-1][keep]
    cum = np.concatenate(([0.0], np.cumsum(seg_len)))
    rel = xy[:, None, :] - starts[None, :, :]  # (N, S, 2)
    u = np.einsum("nsk,sk->ns", rel, seg) / seg_len**2
    lo = np.zeros_like(u)
    hi = np.ones_like(u)
    lo[:, 0] = -np.inf  # extrapolate before the first and after the last segment
    hi[:, -1] = np.inf
    uc = np.clip(u, lo, hi)
    foot = starts[None] + uc[..., None] * seg[None]
    dist = np.hypot(*(xy[:, None, :] - foot).transpose(2, 0, 1))
    best = np.argmin(dist, axis=1)
    n = np.arange(xy.shape[0])
    ub = uc[n, best]
    d = seg[best]
    r = rel[n, best]
    along = cum[best] + ub * seg_len[best]
    lateral = (d[:, 0] * r[:, 1] - d[:, 1] * r[:, 0]) / seg_len[best]
    heading = np.arctan2(d[:, 1], d[:, 0])
    return along, lateral, heading


# ------------------------------------------------------------------------------ run scoring
@dataclass
class TrackMetrics:
    """The thesis' metrics (seed 6.2) of one run; None where undefined."""

    clearance_time: float | None
    cum_gamma_avg: float | None
    gamma_std: float | None
    v_avg: float | None
    w_std: float | None
    mae: float | None
    mse: float | None
    bias: float | None  # mean signed lateral error (m, + = left of the desired path)
    completed: bool  # the rover covered the row (reached row_length - tolerance)
    progress: float  # furthest along-row position reached (m)


def track_metrics(t: np.ndarray, xy: np.ndarray, yaw: np.ndarray, centre_line: np.ndarray,
                  desired_offset: float, row_length: float, min_speed: float = 0.05,
                  end_tolerance: float = 1.0, v: np.ndarray | None = None,
                  w: np.ndarray | None = None) -> TrackMetrics:
    """Score a true trajectory against the row centre line (or a lane parallel to it).

    ``v``/``w``: the true speed and yaw rate per sample (the simulator's); without them they are
    differentiated from the positions and the heading.
    """
    t = np.asarray(t, float)
    along, lateral, tangent = project_onto_polyline(xy, centre_line)
    speed = metrics.track_speed(t, np.asarray(xy, float)) if v is None else np.asarray(v, float)
    progress = float(np.max(along)) if along.size else 0.0
    completed = progress >= row_length - end_tolerance
    win = metrics.clearance_window(t, along, row_length, speed, min_speed)
    if win is None:
        return TrackMetrics(None, None, None, None, None, None, None, None, completed, progress)
    i, j = win
    sl = slice(i, j + 1)
    gamma = np.asarray(wrap_angle(np.asarray(yaw, float)[sl] - tangent[sl]), float)
    w = metrics.heading_rate(t[sl], np.asarray(yaw, float)[sl]) if w is None else np.asarray(w, float)[sl]
    err = lateral[sl] - desired_offset
    cum = metrics.cumulative_average(gamma)
    return TrackMetrics(
        clearance_time=float(t[j] - t[i]),
        cum_gamma_avg=float(cum[-1]) if cum.size else None,
        gamma_std=metrics.std(gamma),
        v_avg=metrics.mean(speed[sl]),
        w_std=metrics.std(w),
        mae=metrics.mae(err),
        mse=metrics.mse(err),
        bias=metrics.mean(err),
        completed=completed,
        progress=progress,
    )


@dataclass
class TargetScore:
    boxes: int
    approached: int  # boxes with at least one stop
    missed: int  # boxes with no stop
    double_stops: int  # boxes with more than one stop
    spurious_stops: int  # stops not near any box
    stop_errors: list[float] = field(default_factory=list)  # along-row stop - box position (m)


def find_stops(t: np.ndarray, speed: np.ndarray, stop_speed: float = 0.02, min_duration: float = 1.0) -> list[tuple[int, int]]:
    """Index ranges (inclusive) where the rover stands still for at least ``min_duration`` s;
    a standstill lasting until the end of the run (the mission's final stop) is excluded."""
    still = np.asarray(speed, float) < stop_speed
    edges = np.diff(np.concatenate(([0], still.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    out = []
    for a, b in zip(starts, ends):
        if b >= len(t) - 1 or a == 0:
            continue  # before the start or the final stop
        if t[b] - t[a] >= min_duration:
            out.append((int(a), int(b)))
    return out


def score_targets(t: np.ndarray, xy: np.ndarray, centre_line: np.ndarray, boxes_xy: np.ndarray,
                  match_distance: float = 1.0, stop_speed: float = 0.02, min_stop_s: float = 1.0,
                  speed: np.ndarray | None = None) -> TargetScore:
    """Boxes approached / missed / double stops from the true trajectory (see module doc)."""
    boxes_xy = np.asarray(boxes_xy, float).reshape(-1, 2)
    t = np.asarray(t, float)
    along, _, _ = project_onto_polyline(xy, centre_line)
    speed = metrics.track_speed(t, np.asarray(xy, float)) if speed is None else np.abs(np.asarray(speed, float))
    box_along = project_onto_polyline(boxes_xy, centre_line)[0] if len(boxes_xy) else np.zeros(0)
    stops_per_box: dict[int, list[float]] = defaultdict(list)
    spurious = 0
    for a, b in find_stops(t, speed, stop_speed, min_stop_s):
        pos = float(np.mean(along[a : b + 1]))
        if box_along.size == 0:
            spurious += 1
            continue
        k = int(np.argmin(np.abs(box_along - pos)))
        if abs(box_along[k] - pos) <= match_distance:
            stops_per_box[k].append(pos - float(box_along[k]))
        else:
            spurious += 1
    approached = sum(1 for k in range(len(box_along)) if stops_per_box.get(k))
    return TargetScore(
        boxes=int(len(box_along)),
        approached=approached,
        missed=int(len(box_along)) - approached,
        double_stops=sum(1 for v in stops_per_box.values() if len(v) > 1),
        spurious_stops=spurious,
        stop_errors=[round(v[0], 4) for _, v in sorted(stops_per_box.items())],
    )


# ----------------------------------------------------------------------------- aggregation
def _fmt(mean: float | None, std: float | None, digits: int = 3) -> str:
    if mean is None:
        return "-"
    return f"{mean:.{digits}f} ± {std:.{digits}f}" if std is not None else f"{mean:.{digits}f}"


def aggregate(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One summary row per (controller, world, sensor, lane) over seeds: mean ± std per metric,
    collisions summed, minimum clearance minimised, completion counted."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in records:
        if r["case"]["n_boxes"] == 0:
            c = r["case"]
            groups[(c["controller"], c["world"], c["sensor"], c["lane"])].append(r)
    rows = []
    for key in sorted(groups, key=_group_order):
        rs = groups[key]
        ok = [r for r in rs if r.get("error") is None]
        row: dict[str, Any] = dict(zip(("controller", "world", "sensor", "lane"), key))
        row["runs"] = len(rs)
        row["failed_runs"] = len(rs) - len(ok)
        for m in METRICS + ("gamma_std", "bias", "mae_gps", "path_obstacle_fraction", "lane_offset_rmse",
                            "lane_heading_rmse", "progress"):
            mean, std, n = metrics.mean_std([r["metrics"].get(m) for r in ok])
            row[m] = {"mean": mean, "std": std, "n": n}
        row["completed"] = sum(1 for r in ok if r["metrics"]["completed"])
        row["collisions"] = sum(r["collisions"] for r in ok)
        clear = [r["min_clearance"] for r in ok if r.get("min_clearance") is not None]
        row["min_clearance"] = min(clear) if clear else None
        ref = THESIS.get(key[1:]) if key[0] == "nmpc" else None
        row["thesis"] = asdict(ref) if ref else None
        rows.append(row)
    return rows


def _group_order(key: tuple) -> tuple:
    controller, world, sensor, lane = key
    return (WORLDS.index(world) if world in WORLDS else 99, LANES.index(lane) if lane in LANES else 9,
            SENSORS.index(sensor) if sensor in SENSORS else 9, CONTROLLERS.index(controller))


def aggregate_targets(records: list[dict[str, Any]]) -> dict[str, Any]:
    rs = [r for r in records if r["case"]["n_boxes"] > 0]
    ok = [r for r in rs if r.get("error") is None and r.get("targets")]
    tot = {k: sum(r["targets"][k] for r in ok) for k in ("boxes", "approached", "missed", "double_stops", "spurious_stops")}
    errs = [e for r in ok for e in r["targets"]["stop_errors"]]
    mean, std, _ = metrics.mean_std(errs)
    return {"runs": len(rs), "failed_runs": len(rs) - len(ok), **tot,
            "stop_error": {"mean": mean, "std": std, "max_abs": max(map(abs, errs)) if errs else None},
            "collisions": sum(r["collisions"] for r in ok), "thesis": THESIS_TARGETS}


def checks(rows: list[dict[str, Any]], targets: dict[str, Any]) -> list[dict[str, Any]]:
    """The issue's acceptance figures, evaluated on this run's own output."""
    out: list[dict[str, Any]] = []

    def add(name: str, value: Any, passed: bool, why: str | None = None) -> None:
        item: dict[str, Any] = {"check": name, "value": value, "pass": bool(passed)}
        if not passed and why:
            item["why"] = why
        out.append(item)

    for r in rows:
        if r["controller"] != "nmpc":
            continue
        cell = f"{r['world']}/{r['sensor']}/{r['lane']}"
        v, w, e = r["v_avg"]["mean"], r["w_std"]["mean"], r["mae"]["mean"]
        why = failure_reason(r)
        if r["world"] == "straight" and r["lane"] == "center":
            add(f"{cell} v_avg >= 0.39", v, v is not None and v >= 0.39, why)
            add(f"{cell} w_std <= 0.05", w, w is not None and w <= 0.05, why)
            add(f"{cell} MAE <= 0.05", e, e is not None and e <= 0.05, why)
        if r["world"] == "curved" and r["lane"] == "center":
            add(f"{cell} MAE <= 0.10", e, e is not None and e <= 0.10, why)
        add(f"{cell} completed without collision", f"{r['completed']}/{r['runs']} done, {r['collisions']} collisions",
            r["completed"] == r["runs"] and r["collisions"] == 0, why)
    by_cell = {(r["world"], r["sensor"], r["lane"], r["controller"]): r for r in rows}
    for (world, sensor, lane, ctrl), r in sorted(by_cell.items()):
        if ctrl != "segmin" or (world, sensor, lane, "nmpc") not in by_cell:
            continue
        n = by_cell[(world, sensor, lane, "nmpc")]
        for m in ("mae", "w_std"):
            a, b = n[m]["mean"], r[m]["mean"]
            add(f"{world}/{sensor}/{lane} NMPC {m} < SegMin {m}", {"nmpc": a, "segmin": b},
                a is not None and (b is None or a < b), baseline_reason(n, m))
    if targets["runs"]:
        add("every box approached exactly once",
            f"{targets['approached']}/{targets['boxes']} approached, {targets['double_stops']} double stops",
            targets["boxes"] >= 1 and targets["approached"] == targets["boxes"] and targets["double_stops"] == 0)
    return out


PATH_OBSTACLE_NOTE = 0.05  # fraction of NMPC frames with obstacle points on the lane path worth citing


def failure_reason(row: dict[str, Any]) -> str | None:
    """What the run's own figures say about a cell that misses a check: obstacle points on the
    lane path (the bench worlds place none: tall-grass blades above rows.min_height, canopy or
    depth noise reported by the row detector, for which the NMPC detours or stops), the straight
    lane-line model cutting a curve (signed bias), lane lines far off the true lane (RMS error of
    the path the NMPC was given), an unfinished row (progress)."""
    parts = []
    p = row.get("path_obstacle_fraction", {}).get("mean")
    if p is not None and p >= PATH_OBSTACLE_NOTE:
        parts.append(f"obstacle points on the lane path in {100 * p:.0f}% of NMPC frames (no obstacle is placed: "
                     "grass / canopy points from the row detector; the NMPC detours or stops for them)")
    bias, mae = row.get("bias", {}).get("mean"), row.get("mae", {}).get("mean")
    if row["world"] == "curved" and bias is not None and mae and abs(bias) > 0.5 * mae:
        parts.append(f"straight lane lines on a curve: mean lateral bias {bias:+.3f} m (thesis: 'cuts curves')")
    e, g = row.get("lane_offset_rmse", {}).get("mean"), row.get("lane_heading_rmse", {}).get("mean")
    if e is not None and g is not None and (e > 0.05 or g > 0.05):
        parts.append(f"lane lines off the true lane by {e:.3f} m / {g:.3f} rad RMS (row detector)")
    prog = row.get("progress", {}).get("mean")
    if row["completed"] < row["runs"] and prog is not None:
        parts.append(f"{row['runs'] - row['completed']} of {row['runs']} runs unfinished (mean progress {prog:.1f} m)")
    return "; ".join(parts) or None


BEST_THESIS = {"mae": 0.034, "w_std": 0.034}  # the thesis' best simulated figures (table 6.5, LIDAR)


def baseline_reason(nmpc_row: dict[str, Any], metric: str) -> str | None:
    """Why the NMPC may trail SegMin on ``metric`` in a cell, from the NMPC row's own figures:
    it detours / slows for obstacle points on the lane path, which SegMin (no obstacle handling)
    drives through; the error of the lane lines it follows; its figure already within the
    thesis' best."""
    parts = []
    p = nmpc_row.get("path_obstacle_fraction", {}).get("mean")
    if p is not None and p >= PATH_OBSTACLE_NOTE:
        parts.append(f"the NMPC avoids obstacle points on the lane path in {100 * p:.0f}% of its frames "
                     "(none is placed); SegMin has no obstacle handling and drives through them")
    e, g = nmpc_row.get("lane_offset_rmse", {}).get("mean"), nmpc_row.get("lane_heading_rmse", {}).get("mean")
    if e is not None and g is not None:
        parts.append(f"the lane lines the NMPC follows are off the true lane by {e:.3f} m / {g:.3f} rad RMS "
                     "(row detector), SegMin steers on its own depth-histogram estimate")
    a = nmpc_row[metric]["mean"]
    if a is not None and a <= BEST_THESIS[metric]:
        parts.append(f"the NMPC's {metric} is within the thesis' best ({BEST_THESIS[metric]})")
    return "; ".join(parts) or None


def markdown(rows: list[dict[str, Any]], targets: dict[str, Any], check_list: list[dict[str, Any]]) -> str:
    """The summary in the thesis' table format, the thesis' figures in the last column."""
    head = ["Controller", "World", "Sensor", "Lane", "Runs", "Clearance time [s]", "Cum. γ_avg [rad]",
            "v_avg [m/s]", "ω_std [rad/s]", "MAE [m]", "MSE [m²]", "Bias [m]", "MAE GPS [m]", "Done", "Collisions",
            "Min clearance [m]", "Thesis (same columns)"]
    lines = [
        "Closed-loop runs, mean ± std over seeds. Metrics from the simulator's true poses, v and ω against "
        "the driven lane's centre line (right lane: a quarter of the row width right of it, as `rowbag "
        "evaluate`); Bias: mean signed lateral error (+ left); MAE GPS: `rowbag evaluate` on the log's GPS (straight lanes only). Thesis: tables "
        "6.5/6.6 (Gazebo), 6.7/6.8 (real vineyards: γ_std instead of Cum. γ_avg, no clearance time).",
        "",
        "| " + " | ".join(head) + " |", "|" + "---|" * len(head),
    ]
    for r in rows:
        cells = [r["controller"], r["world"], r["sensor"], r["lane"], str(r["runs"])]
        cells += [_fmt(r[m]["mean"], r[m]["std"], 2 if m == "clearance_time" else 3) for m in METRICS + ("bias", "mae_gps")]
        cells += [f"{r['completed']}/{r['runs']}", str(r["collisions"]),
                  "-" if r["min_clearance"] is None else f"{r['min_clearance']:.3f}", _thesis_cell(r["thesis"])]
        lines.append("| " + " | ".join(cells) + " |")
    t = targets
    lines += ["", "Target approach (straight rows, D435, odometry drift):", "",
              "| Runs | Boxes | Approached | Missed | Double stops | Spurious stops | Stop error [m] | Collisions | Thesis |",
              "|---|---|---|---|---|---|---|---|---|",
              f"| {t['runs']} | {t['boxes']} | {t['approached']} | {t['missed']} | {t['double_stops']} | "
              f"{t['spurious_stops']} | {_fmt(t['stop_error']['mean'], t['stop_error']['std'])} | {t['collisions']} | "
              f"{THESIS_TARGETS['approached']}/{THESIS_TARGETS['boxes']}, {THESIS_TARGETS['double_stops']} double |"]
    lines += ["", "Checks:", ""] + [f"- [{'x' if c['pass'] else ' '}] {c['check']}: {c['value']}"
                                    + (f" — why: {c['why']}" if c.get("why") else "") for c in check_list]
    return "\n".join(lines) + "\n"


def _thesis_cell(ref: dict | None) -> str:
    if not ref:
        return ""
    names = {"clearance_time": "t", "cum_gamma_avg": "γ̄", "gamma_std": "γ_std", "v_avg": "v", "w_std": "ω",
             "mae": "MAE", "mse": "MSE"}
    parts = [f"{names[k]} {_fmt(v[0], v[1])}" for k, v in ref["figures"].items() if v is not None]
    note = f" ({ref['note']})" if ref["note"] else ""
    return f"T{ref['table']} {ref['label']}: " + ", ".join(parts) + note


# ---------------------------------------------------------------------------------- running
def case_dict(case: Case) -> dict[str, Any]:
    return {**asdict(case), "name": case.name}


def run_bench(cases: list[Case], outdir: Path, cfg: Config, jobs: int = 1, vines_csv: Path | None = None,
              keep_logs: bool = False, progress: bool = False) -> dict[str, Any]:
    """Run every case (``jobs`` processes), score, write ``bench.json`` + ``bench.md``.

    Returns the report document plus its ``markdown``. Records are in case order whatever the
    completion order; wall-clock figures are only in the fields named ``wall_s``.
    """
    outdir = Path(outdir)
    (outdir / "runs").mkdir(parents=True, exist_ok=True)
    cfg_dict = cfg.to_dict()
    args = [(c, str(outdir / "runs"), cfg_dict, None if vines_csv is None else str(vines_csv), keep_logs) for c in cases]
    t0 = time.perf_counter()
    records: list[dict[str, Any]] = [{} for _ in cases]
    if jobs <= 1:
        for i, a in enumerate(_progress(args, progress, len(args))):
            records[i] = _run_case_safe(*a)
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = {pool.submit(_run_case_safe, *a): i for i, a in enumerate(args)}
            for fut in _progress(as_completed(futures), progress, len(args)):
                records[futures[fut]] = fut.result()
    rows = aggregate(records)
    targets = aggregate_targets(records)
    check_list = checks(rows, targets)
    doc = {
        "rowbag_version": __version__,
        "config_hash": cfg.hash(),
        "runs": len(records),
        "table": rows,
        "targets": targets,
        "checks": check_list,
        "records": records,
        "wall_s": round(time.perf_counter() - t0, 3),
    }
    md = markdown(rows, targets, check_list)
    (outdir / "bench.json").write_text(json.dumps(json_safe(doc), indent=1, sort_keys=False) + "\n")
    (outdir / "bench.md").write_text(md)
    return {**doc, "markdown": md}


def _progress(items: Iterable, enabled: bool, total: int) -> Iterable:
    if not enabled:
        yield from items
        return
    from rich.progress import Progress

    with Progress(transient=True) as bar:
        task = bar.add_task("closed-loop runs", total=total)
        for item in items:
            yield item
            bar.advance(task)


def _run_case_safe(case: Case, runs_dir: str, cfg_dict: dict, vines_csv: str | None, keep_logs: bool) -> dict[str, Any]:
    """``run_case`` that turns a failure into a record with ``error`` (one line) instead of raising."""
    t0 = time.perf_counter()
    try:
        rec = run_case(case, Path(runs_dir), Config.from_dict(cfg_dict), None if vines_csv is None else Path(vines_csv), keep_logs)
    except Exception as exc:  # noqa: BLE001 - one failed run must not abort the matrix
        rec = {"case": case_dict(case), "metrics": {}, "collisions": 0, "min_clearance": None, "targets": None,
               "error": f"{type(exc).__name__}: {exc}".splitlines()[0]}
    rec["wall_s"] = round(time.perf_counter() - t0, 3)
    return rec


def scenario_config(case: Case, cfg: Config) -> Config:
    """The configuration of one case: lane choice for the NMPC and the evaluation, row length,
    stronger odometry drift for target runs (gyro bias and wheel-scale error x2.5)."""
    sim = {"row_length": case.row_length}
    if case.odom_drift:
        sim.update(odom_gyro_bias=2.5 * cfg.sim.odom_gyro_bias, odom_scale_error=2.5 * cfg.sim.odom_scale_error)
    return cfg.replace(rows={"lane": "middle" if case.lane == "center" else case.lane},
                       evaluate={"lane": case.lane}, sim=sim)


def lane_length(case: Case, cfg: Config, vines_csv: Path | None) -> float:
    """Length (m) of lane the run drives and is scored on: the simulator builds synthetic rows of
    ``case.row_length``; a surveyed lane has its own length, of which the first
    ``case.row_length`` metres are used when it is longer (short rows of the reduced matrix)."""
    if case.world != "riseholme":
        return case.row_length
    from rowbag.sim.world import arc_lengths, build_world

    world = build_world("riseholme", cfg.sim, case.seed, vines_csv=vines_csv, targets=0)
    return min(float(arc_lengths(world.lane.polyline)[-1]), case.row_length)


def run_duration(length: float, case: Case, cfg: Config) -> float:
    """Simulated seconds: from the start pose to 0.5 m past the row's end at 90 % of v_max (a run
    counts as completed from 1 m before the end), plus each box's pause and 3 s to stop and go;
    NMPC runs also get the longest standstill recovery of the mission (mission.blocked_after_s
    of standing still, then a fallback of at most fallback.timeout): a run that needed one is
    slower (clearance time, v_avg), not cut off."""
    v = 0.9 * min(cfg.nmpc.v_max, cfg.baseline.v_max)
    recovery = cfg.mission.blocked_after_s + cfg.fallback.timeout if case.controller == "nmpc" and cfg.mission.blocked_after_s > 0 else 0.0
    return round((cfg.sim.start_backoff + length + 0.5) / v + case.n_boxes * (cfg.mission.pause_s + 3.0) + recovery, 1)


def run_case(case: Case, runs_dir: Path, cfg: Config, vines_csv: Path | None, keep_logs: bool) -> dict[str, Any]:
    """Simulate one case in closed loop and score it (see module doc)."""
    from rowbag.sim import simulate as sim_mod

    cfg = scenario_config(case, cfg)
    if case.world == "riseholme" and vines_csv is None:
        raise ValueError("the riseholme world needs a vines CSV")
    length = lane_length(case, cfg, vines_csv)
    needs_images = case.controller == "segmin" or case.n_boxes > 0
    opts = sim_mod.SimOptions(
        world=case.world, vines=vines_csv if case.world == "riseholme" else None, sensor=case.sensor,
        driver="rowbag" if case.controller == "nmpc" else "scripted", duration=run_duration(length, case, cfg),
        seed=case.seed, targets=case.n_boxes, image_mode="both" if needs_images else "cloud",
    )
    out = runs_dir / f"{case.name}.mcap"
    probe = NmpcFrameProbe(cfg)
    factory = _segmin_factory(cfg) if case.controller == "segmin" else _nmpc_factory(cfg, probe)
    result = sim_mod.simulate(opts, cfg, out, driver_factory=factory)
    truth = json.loads(result.truth.read_text())
    record = score_run(case, truth, cfg)
    if case.controller == "nmpc":
        record["metrics"]["path_obstacle_fraction"] = probe.fraction
        e, g = lane_perception_error(probe.lanes, truth, np.asarray(_drive_lane(truth)["world"], float),
                                     record["desired_offset"])
        record["metrics"]["lane_offset_rmse"], record["metrics"]["lane_heading_rmse"] = e, g
    record["sim"] = {"duration_s": result.sim_seconds, "messages": sum(result.messages.values()),
                     "gps_degraded_fraction": result.gps_degraded_fraction}
    record["gps_evaluate"] = _gps_evaluate(out, truth, cfg) if case.world != "curved" else None
    if record["gps_evaluate"]:
        record["metrics"]["mae_gps"] = record["gps_evaluate"].get("mae")
    record["min_clearance"] = min_clearance(case, truth, cfg, vines_csv)
    if not keep_logs:
        out.unlink(missing_ok=True)
        result.truth.unlink(missing_ok=True)
    return record


def mid_line(lane_left: Any, lane_right: Any) -> tuple[float, float]:
    """(a, b) of the mid line y = a x + b between the two lane lines (rover frame)."""
    return (lane_left.a + lane_right.a) / 2.0, (lane_left.b + lane_right.b) / 2.0


def path_obstacle(lane_left: Any, lane_right: Any, obstacles: np.ndarray, radius: float, reach: float) -> bool:
    """Whether an obstacle point lies on the lane's path ahead: within ``radius`` of the mid
    line between the lane lines (y = a_avg x + b_mid, rover frame) and ``0 < x < reach``, i.e.
    where the NMPC cannot drive the lane centre without a detour or a stop."""
    pts = np.asarray(obstacles, float).reshape(-1, 2)
    if lane_left is None or lane_right is None or len(pts) == 0:
        return False
    a, b = mid_line(lane_left, lane_right)
    lateral = np.abs(pts[:, 1] - a * pts[:, 0] - b) / np.hypot(1.0, a)
    return bool(np.any((pts[:, 0] > 0) & (pts[:, 0] < reach) & (lateral < radius)))


class NmpcFrameProbe:
    """Per run: the NMPC frames, those with an obstacle point on the lane's path
    (:func:`path_obstacle`; the bench worlds place no obstacles in the lanes, so these points are
    what the row detector reports from tall grass, canopy or noise) and the desired path each
    frame was given (for :func:`lane_perception_error`)."""

    def __init__(self, cfg: Config) -> None:
        from rowbag.control.nmpc import reach_radius

        self.radius = cfg.nmpc.obstacle_radius
        self.reach = reach_radius(cfg.nmpc)
        self.frames = 0
        self.blocked = 0
        self.lanes: list[tuple[float, float, float]] = []  # (stamp, path offset, path heading) per NMPC frame

    def add(self, frame: Any) -> None:
        """One pipeline FrameResult; only frames the NMPC drove count."""
        if frame is None or frame.control.source != "nmpc":
            return
        self.frames += 1
        row = frame.row
        self.blocked += path_obstacle(row.lane_left, row.lane_right, row.obstacles, self.radius, self.reach)
        a, b = mid_line(row.lane_left, row.lane_right)
        self.lanes.append((frame.stamp, b / np.hypot(1.0, a), float(np.arctan(a))))

    @property
    def fraction(self) -> float | None:
        return self.blocked / self.frames if self.frames else None


def lane_perception_error(lanes: list[tuple[float, float, float]], truth: dict[str, Any], centre: np.ndarray,
                          offset: float) -> tuple[float | None, float | None]:
    """RMS error (m, rad) of the desired path the NMPC was given, against the truth: per frame
    the path's signed distance (left +) and direction in the rover frame from the lane lines
    (NmpcFrameProbe.lanes) vs. minus the true lateral error from the desired path and the
    lane tangent minus the true yaw, at the frame's stamp."""
    if not lanes:
        return None, None
    stamp, e_seen, g_seen = (np.asarray(v, float) for v in zip(*lanes))
    p = truth["poses"]
    t = np.asarray(p["t"], float)
    xy = np.column_stack([np.interp(stamp, t, p["x"]), np.interp(stamp, t, p["y"])])
    yaw = np.interp(stamp, t, np.unwrap(np.asarray(p["yaw"], float)))
    _, lateral, tangent = project_onto_polyline(xy, centre)
    e_err = e_seen + (lateral - offset)
    g_err = np.asarray(wrap_angle(g_seen - (tangent - yaw)), float)
    return float(np.sqrt(np.mean(e_err**2))), float(np.sqrt(np.mean(g_err**2)))


def _nmpc_factory(cfg: Config, probe: NmpcFrameProbe) -> Callable[..., Any]:
    """``rowbag simulate --driver rowbag``'s driver, with ``probe`` fed every cloud frame."""
    from rowbag.sim.drivers import RowbagDriver
    from rowbag.sim.sensors import CloudFrame

    class ProbedRowbagDriver(RowbagDriver):
        def on_frame(self, frame: Any) -> Any:
            command = super().on_frame(frame)
            if isinstance(frame, CloudFrame):
                probe.add(self.navigator.last_frame)
            return command

    return lambda opts, cfg_, *args, **kwargs: ProbedRowbagDriver(cfg_)


def _segmin_factory(cfg: Config) -> Callable[..., Any]:
    from rowbag.baselines.segmin import SegMinDriver

    return lambda *args, **kwargs: SegMinDriver(cfg.baseline)


def _drive_lane(truth: dict[str, Any]) -> dict[str, Any]:
    return next(ln for ln in truth["lanes"] if ln["name"] == truth["drive_lane"])


def score_run(case: Case, truth: dict[str, Any], cfg: Config) -> dict[str, Any]:
    """Metrics, collisions and target counts of one run from its truth sidecar."""
    from rowbag.geo import lane_offset as evaluate_lane_offset

    lane = _drive_lane(truth)
    centre = np.asarray(lane["world"], float)
    p = truth["poses"]
    t = np.asarray(p["t"], float) - float(truth["start_time"])
    xy = np.column_stack([p["x"], p["y"]]).astype(float)
    length = min(float(np.sum(np.hypot(*np.diff(centre, axis=0).T))), case.row_length)
    # the controller's lane (eq. 5.4/5.5) on the free width between the canopy walls, the
    # width the row detector tracks: same desired path as `rowbag evaluate` with that width
    offset = evaluate_lane_offset(case.lane, free_width(float(lane["width"]), cfg), cfg.rows.safety_margin)
    tm = track_metrics(t, xy, np.asarray(p["yaw"], float), centre, offset, length, cfg.evaluate.min_speed,
                       v=np.asarray(p["v"], float), w=np.asarray(p["w"], float))
    record: dict[str, Any] = {"case": case_dict(case), "metrics": asdict(tm), "row_length": length,
                              "desired_offset": offset, "collisions": len(truth["collisions"]),
                              "collision_kinds": sorted({c["kind"] for c in truth["collisions"]}),
                              "targets": None, "error": None}
    if case.n_boxes:
        boxes = np.array([o["centre"][:2] for o in truth["targets"] if o["kind"] == "fruit_box"], float)
        score = score_targets(t, xy, centre, boxes, speed=np.asarray(p["v"], float))
        record["targets"] = asdict(score)
        record["targets"]["reached_events"] = sum(1 for e in truth["mission_events"] if e["kind"] == "target_reached")
    return record


def free_width(row_spacing: float, cfg: Config) -> float:
    """Border-to-border free width of a simulated lane: row spacing minus one canopy thickness
    (half a wall on each side)."""
    return row_spacing - cfg.sim.foliage_thickness


def _gps_evaluate(mcap: Path, truth: dict[str, Any], cfg: Config) -> dict[str, Any] | None:
    """``rowbag evaluate`` on the log's GPS against the truth lane (straight lanes only)."""
    from rowbag.evaluate import RowSpec, evaluate_bag

    lane = _drive_lane(truth)
    (e1, n1), (e2, n2) = lane["utm"][0], lane["utm"][-1]
    ecfg = cfg.replace(evaluate={"row_width": free_width(float(lane["width"]), cfg)})
    run, _, _ = evaluate_bag(mcap, RowSpec(utm_row=f"{e1},{n1},{e2},{n2}"), ecfg)
    return run["metrics"]


def min_clearance(case: Case, truth: dict[str, Any], cfg: Config, vines_csv: Path | None) -> float | None:
    """Smallest distance (m) between the rover body and any solid mesh (trunks, poles, boxes,
    obstacles) over the run; the world is rebuilt from its seed (worlds are deterministic)."""
    from rowbag.o3d import o3d
    from rowbag.sim.rover import ROVERS, footprint_points
    from rowbag.sim.world import build_world

    world = build_world(case.world, cfg.sim, case.seed, vines_csv=vines_csv if case.world == "riseholme" else None,
                        targets=case.n_boxes)
    scene = world.solid_scene
    if scene is None:
        return None
    body = footprint_points(ROVERS[truth["rover"]["name"]])
    p = truth["poses"]
    mats = [pose_matrix(*v) for v in zip(p["x"], p["y"], p["z"], p["roll"], p["pitch"], p["yaw"])]
    pts = np.concatenate([body @ m[:3, :3].T + m[:3, 3] for m in mats]).astype(np.float32)
    d = scene.compute_distance(o3d.core.Tensor(pts)).numpy()
    return float(d.min()) if d.size else None
