"""``frames.csv``: one row per replayed cloud frame."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# Stable column order (the file format). solve_ms / frame_ms are wall-clock timing columns.
FRAME_COLUMNS: tuple[str, ...] = (
    "t",  # s since bag start, from the cloud header stamp
    "stamp",  # s, absolute header stamp
    "v_cmd", "w_cmd",  # rowbag's command
    "v_rec_cmd", "w_rec_cmd",  # recorded cmd_vel, time-aligned (zero-order hold)
    "v_odom", "w_odom",  # recorded odometry twist, time-aligned
    "row_status", "solve_status", "control_source", "mission_state",
    "a_l", "b_l", "a_r", "b_r",  # fitted borders y = a x + b (rover frame)
    "lane_a_l", "lane_b_l", "lane_a_r", "lane_b_r",  # lane lines handed to the NMPC
    "width", "row_confidence", "row_reason",  # row tracking: confidence 0..1, why it is low / borders rejected
    "n_points", "n_obstacles", "n_path_obstacles", "iterations", "n_events",
    "solve_ms", "frame_ms",
)
TIMING_COLUMNS: tuple[str, ...] = ("solve_ms", "frame_ms")


def _fmt(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.6f}"
    return str(value)


@dataclass
class FrameRecord:
    """The values of one frames.csv row (NaN / None = not available)."""

    t: float
    stamp: float
    v_cmd: float
    w_cmd: float
    v_rec_cmd: float
    w_rec_cmd: float
    v_odom: float
    w_odom: float
    row_status: str
    solve_status: str
    control_source: str
    mission_state: str
    a_l: float
    b_l: float
    a_r: float
    b_r: float
    lane_a_l: float
    lane_b_l: float
    lane_a_r: float
    lane_b_r: float
    width: float
    row_confidence: float
    row_reason: str
    n_points: int
    n_obstacles: int
    n_path_obstacles: int  # solid points on the straight path (rows.path_guard_reach): stop a coast / the fallback
    iterations: int
    n_events: int
    solve_ms: float
    frame_ms: float


def _ab(line: Any) -> tuple[float, float]:
    return (float(line.a), float(line.b)) if line is not None else (math.nan, math.nan)


def _value(x: Any) -> str:
    return str(getattr(x, "value", x))


def frame_record(result: Any, t0: float, rec_cmd: tuple[float, float], odom: tuple[float, float]) -> FrameRecord:
    """Flatten a pipeline FrameResult plus the aligned recorded command and odometry twist."""
    row, ctl = result.row, result.control
    a_l, b_l = _ab(row.left)
    a_r, b_r = _ab(row.right)
    la_l, lb_l = _ab(row.lane_left)
    la_r, lb_r = _ab(row.lane_right)
    timings = result.timings_ms or {}
    return FrameRecord(
        t=float(result.stamp - t0), stamp=float(result.stamp),
        v_cmd=float(result.command.v), w_cmd=float(result.command.w),
        v_rec_cmd=float(rec_cmd[0]), w_rec_cmd=float(rec_cmd[1]),
        v_odom=float(odom[0]), w_odom=float(odom[1]),
        row_status=_value(row.status), solve_status=_value(ctl.status), control_source=str(ctl.source),
        mission_state=str(result.mission_state),
        a_l=a_l, b_l=b_l, a_r=a_r, b_r=b_r, lane_a_l=la_l, lane_b_l=lb_l, lane_a_r=la_r, lane_b_r=lb_r,
        width=float(row.width), row_confidence=float(getattr(row, "confidence", math.nan)),
        row_reason=str(getattr(row, "reason", "")), n_points=int(row.n_points), n_obstacles=int(len(row.obstacles)),
        n_path_obstacles=int(len(getattr(row, "path_obstacles", ()))), iterations=int(ctl.iterations), n_events=len(result.events),
        solve_ms=float(ctl.solve_ms), frame_ms=float(timings.get("total", sum(timings.values()))),
    )


class FramesCsvWriter:
    """Streams FrameRecords to CSV; ``timings=False`` leaves the timing columns empty so the file
    is byte-identical across runs."""

    def __init__(self, path: str | Path, timings: bool = True) -> None:
        self.path = Path(path)
        self.timings = timings
        self._file = open(self.path, "w", newline="")  # noqa: SIM115 - closed in close()
        self._csv = csv.writer(self._file, lineterminator="\n")
        self._csv.writerow(FRAME_COLUMNS)

    def write(self, rec: FrameRecord) -> None:
        values = []
        for col in FRAME_COLUMNS:
            v = getattr(rec, col)
            values.append("" if (col in TIMING_COLUMNS and not self.timings) else _fmt(v))
        self._csv.writerow(values)

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> FramesCsvWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_frames_csv(path: str | Path) -> dict[str, list[str]]:
    """Columns of a frames.csv as lists of strings (for evaluate --replay and tests)."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        cols: dict[str, list[str]] = {name: [] for name in reader.fieldnames or []}
        for row in reader:
            for k, v in row.items():
                cols[k].append(v)
    return cols


def float_column(cols: dict[str, list[str]], name: str) -> list[float]:
    return [float(v) if v not in ("", None) else math.nan for v in cols.get(name, [])]
