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


# One module per idea: matrix (the cases), scoring (one run), report (aggregation, checks,
# table), runner (simulate, score, write). The names below are the package's interface.
from rowbag.bench.matrix import (
    CAMERAS,
    CONTROLLERS,
    FULL_ROW_LENGTH,
    LANES,
    REDUCED_ROW_LENGTH,
    REDUCED_TARGET_ROW_LENGTH,
    SENSORS,
    LIDARS,
    REDUCED_SENSORS,
    TILTED,
    TILTED_RPY_DEG,
    TARGET_ROW_LENGTH,
    WORLDS,
    ALL_WORLDS,
    REAL_LIKE_WORLDS,
    Case,
    build_matrix,
    case_dict,
)
from rowbag.bench.report import (
    METRICS,
    THESIS,
    THESIS_TARGETS,
    aggregate,
    aggregate_targets,
    baseline_reason,
    checks,
    failed_checks,
    failure_reason,
    markdown,
)
from rowbag.bench.runner import lane_length, run_bench, run_case, run_duration, scenario_config
from rowbag.bench.scoring import (
    NmpcFrameProbe,
    TargetScore,
    TrackMetrics,
    find_stops,
    free_width,
    lane_perception_error,
    mid_line,
    min_clearance,
    path_obstacle,
    project_onto_polyline,
    score_run,
    score_targets,
    track_metrics,
)

__all__ = [
    "CAMERAS", "CONTROLLERS", "FULL_ROW_LENGTH", "LANES", "REDUCED_ROW_LENGTH", "REDUCED_TARGET_ROW_LENGTH",
    "SENSORS", "LIDARS", "REDUCED_SENSORS", "TILTED", "TILTED_RPY_DEG", "TARGET_ROW_LENGTH", "WORLDS", "ALL_WORLDS",
    "REAL_LIKE_WORLDS", "Case", "build_matrix", "case_dict",
    "METRICS", "THESIS", "THESIS_TARGETS", "aggregate", "aggregate_targets", "baseline_reason", "checks", "failed_checks",
    "failure_reason", "markdown",
    "lane_length", "run_bench", "run_case", "run_duration", "scenario_config",
    "NmpcFrameProbe", "TargetScore", "TrackMetrics", "find_stops", "free_width", "lane_perception_error",
    "mid_line", "min_clearance", "path_obstacle", "project_onto_polyline", "score_run", "score_targets",
    "track_metrics",
]
