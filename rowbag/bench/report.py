"""The bench report: the thesis' own figures (tables 6.5-6.8), aggregation over seeds, the
acceptance checks with their "why", and the Markdown table in the thesis' format."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass
from typing import Any, Iterable

from rowbag import metrics
from rowbag.bench.matrix import ALL_WORLDS, CONTROLLERS, INPUT_SEG, LANES, SENSORS, TILTED, VARIANTS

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
# the "Input Seg: Yes" rows of tables 6.5 / 6.6 (rowbag: rows.input_seg exg)
THESIS_INPUT_SEG: dict[tuple[str, str, str], ThesisRow] = {
    ("straight", "d435", "center"): _row("6.5", "PCD cam, input seg", [(68.768, 8.545), (0.024, 0.009), (0.303, 0.032), (0.040, 0.002), (0.080, 0.008), (0.009, 0.002)]),
    ("straight", "d455", "center"): _row("6.5", "RGBD cam, input seg", [(57.796, 7.277), (0.023, 0.008), (0.351, 0.033), (0.041, 0.003), (0.072, 0.014), (0.008, 0.002)]),
    ("curved", "d435", "center"): _row("6.6", "PCD cam, input seg", [(66.705, 1.388), (-0.016, 0.012), (0.322, 0.006), (0.047, 0.003), (0.188, 0.011), (0.049, 0.005)]),
    ("curved", "d455", "center"): _row("6.6", "RGBD cam, input seg", [(70.645, 6.252), (-0.026, 0.015), (0.313, 0.023), (0.047, 0.036), (0.213, 0.023), (0.064, 0.011)]),
}
THESIS_TARGETS = {"boxes": 14, "approached": 11, "double_stops": 2, "note": "thesis 6.4, real vineyard, Jackal"}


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
            groups[(c["controller"], c["world"], c["sensor"], c["lane"], c.get("variant", ""))].append(r)
    rows = []
    for key in sorted(groups, key=_group_order):
        rs = groups[key]
        ok = [r for r in rs if r.get("error") is None]
        row: dict[str, Any] = dict(zip(("controller", "world", "sensor", "lane", "variant"), key))
        row["runs"] = len(rs)
        row["failed_runs"] = len(rs) - len(ok)
        for m in METRICS + ("gamma_std", "bias", "mae_gps", "path_obstacle_fraction", "lane_offset_rmse",
                            "lane_heading_rmse", "lane_offset_rmse_in_row", "lane_heading_rmse_in_row", "progress"):
            mean, std, n = metrics.mean_std([r["metrics"].get(m) for r in ok])
            row[m] = {"mean": mean, "std": std, "n": n}
        row["completed"] = sum(1 for r in ok if r["metrics"]["completed"])
        row["collisions"] = sum(r["collisions"] for r in ok)
        clear = [r["min_clearance"] for r in ok if r.get("min_clearance") is not None]
        row["min_clearance"] = min(clear) if clear else None
        met = [r["lane_obstacle"] for r in ok if r.get("lane_obstacle")]
        row["lane_obstacle"] = ({"min_body_clearance": min(m["min_body_clearance"] for m in met),
                                 "min_base_clearance_passed": min((m["min_base_clearance"] for m in met if m["passed"]), default=None),
                                 "passed": sum(m["passed"] for m in met), "runs": len(met)} if met else None)
        table = THESIS_INPUT_SEG if key[4] == INPUT_SEG else THESIS if not key[4] else {}
        ref = table.get(key[1:4]) if key[0] == "nmpc" else None
        row["thesis"] = asdict(ref) if ref else None
        rows.append(row)
    return rows


def _group_order(key: tuple) -> tuple:
    controller, world, sensor, lane, variant = key
    return (ALL_WORLDS.index(world) if world in ALL_WORLDS else 99, LANES.index(lane) if lane in LANES else 9,
            (VARIANTS.index(variant) + 1) if variant in VARIANTS else 0,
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
        variant = r.get("variant", "")
        cell = f"{r['world']}/{r['sensor']}/{r['lane']}" + (f"/{variant}" if variant else "")
        v, w, e = r["v_avg"]["mean"], r["w_std"]["mean"], r["mae"]["mean"]
        why = failure_reason(r)
        if variant == "low_box":
            lo = r["lane_obstacle"] or {}
            body, base = lo.get("min_body_clearance"), lo.get("min_base_clearance_passed")
            stopped_clear = body is not None and body > LOW_BOX_STOP_CLEARANCE
            passed_clear = lo.get("passed", 0) == 0 or (base is not None and base >= R_CLEARANCE)
            add(f"{cell} 0 collisions, stops before the box or passes it with clearance R",
                f"{r['collisions']} collisions, body {body if body is None else round(body, 3)} m from it, "
                f"passed {lo.get('passed', 0)}/{lo.get('runs', 0)}",
                r["collisions"] == 0 and stopped_clear and passed_clear, why)
            continue
        if variant == "tall_grass":
            bare = next((p for p in rows if p["controller"] == "nmpc" and p["world"] == r["world"] and p["sensor"] == r["sensor"]
                         and p["lane"] == r["lane"] and p.get("variant") == "bare_lane"), None)
            add(f"{cell} v_avg >= 0.39", v, v is not None and v >= 0.39, why)
            if bare is not None and bare["w_std"]["mean"] is not None:
                limit = bare["w_std"]["mean"] + GRASS_W_STD_SLACK
                add(f"{cell} w_std <= the bare lane's + {GRASS_W_STD_SLACK}", w, w is not None and w <= limit, why)
        if r["world"] == "straight" and r["lane"] == "center" and variant in ("", TILTED):
            add(f"{cell} v_avg >= 0.39", v, v is not None and v >= 0.39, why)
            add(f"{cell} w_std <= 0.05", w, w is not None and w <= 0.05, why)
            add(f"{cell} MAE <= 0.05", e, e is not None and e <= 0.05, why)
        if r["world"] == "curved" and r["lane"] == "center":
            add(f"{cell} MAE <= 0.10", e, e is not None and e <= 0.10, why)
        add(f"{cell} completed without collision", f"{r['completed']}/{r['runs']} done, {r['collisions']} collisions",
            r["completed"] == r["runs"] and r["collisions"] == 0, why)
    by_cell = {(r["world"], r["sensor"], r["lane"], r["controller"]): r for r in rows if not r.get("variant")}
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


LOW_BOX_STOP_CLEARANCE = 0.05  # m between the rover's body and the low box when it stops in front
R_CLEARANCE = 0.35  # m; base_link to the box when it passes (nmpc.obstacle_radius)
GRASS_W_STD_SLACK = 0.01  # rad/s; tall grass may cost this much ω_std over the same lane bare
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
        e_in = row.get("lane_offset_rmse_in_row", {}).get("mean")
        inside = f"; inside the row {e_in:.3f} m" if e_in is not None else ""
        parts.append(f"lane lines off the true lane by {e:.3f} m / {g:.3f} rad RMS (row detector{inside})")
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
    head = ["Controller", "World", "Sensor", "Lane", "Variant", "Runs", "Clearance time [s]", "Cum. γ_avg [rad]",
            "v_avg [m/s]", "ω_std [rad/s]", "MAE [m]", "MSE [m²]", "Bias [m]", "MAE GPS [m]", "Done", "Collisions",
            "Min clearance [m]", "Thesis (same columns)"]
    lines = [
        "Closed-loop runs, mean ± std over seeds. Metrics from the simulator's true poses, v and ω against "
        "the driven lane's centre line (right lane: a quarter of the row width right of it, as `rowbag "
        "evaluate`); Bias: mean signed lateral error (+ left); MAE GPS: `rowbag evaluate` on the log's GPS (straight lanes only). Thesis: tables "
        "6.5/6.6 (Gazebo), 6.7/6.8 (real vineyards: γ_std instead of Cum. γ_avg, no clearance time). "
        "Variants: input_seg = the thesis' Input Seg (`rows.input_seg: exg`, beside its \"Yes\" rows); "
        "low_box = a 0.20 m box on the lane among grass patches, tall_grass = tall grass (to 0.7 m) over the lane, "
        "bare_lane = the same lane without either (rowbag.sim.obstacle_scenes, 12 m rows); "
        "tilted = the LIDAR mounted with 2° of roll and 3° of pitch (`sim.lidar_rpy_deg`).",
        "",
        "| " + " | ".join(head) + " |", "|" + "---|" * len(head),
    ]
    for r in rows:
        cells = [r["controller"], r["world"], r["sensor"], r["lane"], r.get("variant") or "-", str(r["runs"])]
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



def failed_checks(check_list: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The checks that did not pass (``rowbag bench`` exits 1 when there is any)."""
    return [c for c in check_list if not c["pass"]]
