"""Scoring of one closed-loop run from the simulator's ground truth: the thesis' metrics of the true
trajectory, fruit-box approach counts, obstacle points on the lane path and the lane-perception
error of the NMPC frames, minimum clearance to the solid world."""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rowbag import metrics
from rowbag.bench.matrix import SCENE_VARIANTS, Case, case_dict
from rowbag.config import Config
from rowbag.geo import project_onto_polyline
from rowbag.geometry import pose_matrix, wrap_angle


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
                          offset: float, along: tuple[float, float] | None = None) -> tuple[float | None, float | None]:
    """RMS error (m, rad) of the desired path the NMPC was given, against the truth: per frame
    the path's signed distance (left +) and direction in the rover frame from the lane lines
    (NmpcFrameProbe.lanes) vs. minus the true lateral error from the desired path and the
    lane tangent minus the true yaw, at the frame's stamp. ``along``: only the frames whose true
    position lies in this range of distance along the lane (the row: the thesis metrics' window)."""
    if not lanes:
        return None, None
    stamp, e_seen, g_seen = (np.asarray(v, float) for v in zip(*lanes))
    p = truth["poses"]
    t = np.asarray(p["t"], float)
    xy = np.column_stack([np.interp(stamp, t, p["x"]), np.interp(stamp, t, p["y"])])
    yaw = np.interp(stamp, t, np.unwrap(np.asarray(p["yaw"], float)))
    s, lateral, tangent = project_onto_polyline(xy, centre)
    e_err = e_seen + (lateral - offset)
    g_err = np.asarray(wrap_angle(g_seen - (tangent - yaw)), float)
    if along is not None:
        keep = (s >= along[0]) & (s <= along[1])
        if not keep.any():
            return None, None
        e_err, g_err = e_err[keep], g_err[keep]
    return float(np.sqrt(np.mean(e_err**2))), float(np.sqrt(np.mean(g_err**2)))



def drive_lane(truth: dict[str, Any]) -> dict[str, Any]:
    return next(ln for ln in truth["lanes"] if ln["name"] == truth["drive_lane"])


def score_run(case: Case, truth: dict[str, Any], cfg: Config) -> dict[str, Any]:
    """Metrics, collisions and target counts of one run from its truth sidecar."""
    from rowbag.geo import lane_offset as evaluate_lane_offset

    lane = drive_lane(truth)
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


def gps_evaluate(mcap: Path, truth: dict[str, Any], cfg: Config) -> dict[str, Any] | None:
    """``rowbag evaluate`` on the log's GPS against the truth lane (straight lanes only)."""
    from rowbag.evaluate import RowSpec, evaluate_bag

    lane = drive_lane(truth)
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

    if case.variant in SCENE_VARIANTS:
        world = scene_of(case).world
    else:
        world = build_world(case.sim_world, cfg.sim, case.seed, vines_csv=vines_csv if case.world == "riseholme" else None,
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


def scene_of(case: Case) -> Any:
    """The obstacle scene (rowbag.sim.obstacle_scenes.Scene) of a scene-variant case."""
    from rowbag.sim.obstacle_scenes import build_scene

    body, vegetation = SCENE_VARIANTS[case.variant]
    return build_scene(body, vegetation, case.seed)


def lane_obstacle_clearance(truth: dict[str, Any], obstacle: dict[str, Any]) -> dict[str, Any]:
    """How the rover met a body on its lane (``truth`` poses; ``obstacle``: centre, size, yaw):
    the smallest distance of its body box and of base_link to the body's footprint, and whether
    it passed it (ended beyond its far side along x)."""
    from rowbag.sim.rover import ROVERS, footprint_points

    body = footprint_points(ROVERS[truth["rover"]["name"]])[:, :2]
    p = truth["poses"]
    centre, half = np.asarray(obstacle["centre"][:2], float), np.asarray(obstacle["size"][:2], float) / 2
    cb, sb = math.cos(obstacle["yaw"]), math.sin(obstacle["yaw"])

    def gap(pts: np.ndarray) -> np.ndarray:
        d = pts - centre
        local = np.column_stack([d[..., 0] * cb + d[..., 1] * sb, -d[..., 0] * sb + d[..., 1] * cb])
        return np.linalg.norm(np.maximum(np.abs(local) - half, 0.0), axis=-1)

    x, y, yaw = (np.asarray(p[k], float) for k in ("x", "y", "yaw"))
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    world_body = np.stack([x[:, None] + c * body[None, :, 0] - s * body[None, :, 1],
                           y[:, None] + s * body[None, :, 0] + c * body[None, :, 1]], axis=-1)
    body_gap = gap(world_body.reshape(-1, 2)).reshape(len(x), -1).min(axis=1)
    base_gap = gap(np.column_stack([x, y]))
    return {"min_body_clearance": float(body_gap.min()), "min_base_clearance": float(base_gap.min()),
            "passed": bool(x[-1] > centre[0] + half[0])}
