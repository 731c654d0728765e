"""``summary.json``: key figures of one replay.

Everything outside the ``timing`` object is deterministic for a given bag and configuration;
``timing`` holds wall-clock figures (per-stage medians, throughput) and is ignored by regress.
"""

from __future__ import annotations

import json
import math
import re
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from rowbag import __version__
from rowbag.metrics import mean, std, tracking_stats
from rowbag.outputs.frames_csv import FrameRecord
from rowbag.types import RowStatus

SCHEMA_VERSION = 1


def json_safe(x: Any, nd: int = 6) -> Any:
    """JSON-safe copy of a report: floats rounded to ``nd`` decimals (NaN/inf → None), numpy
    scalars → Python (shared by replay summaries, evaluate reports and bench tables)."""
    if isinstance(x, dict):
        return {k: json_safe(v, nd) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v, nd) for v in x]
    if isinstance(x, (float, np.floating)):
        f = float(x)
        return round(f, nd) if math.isfinite(f) else None
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def _reason_kind(reason: str) -> str:
    """A row reason without its figures ("left: too short (0.25 m)" -> "left: too short")."""
    return re.sub(r"\s*\([^)]*\)", "", reason).strip()


class SummaryAccumulator:
    """Collects the few scalars per frame that the summary needs (O(frames) floats)."""

    def __init__(self) -> None:
        self._cols: dict[str, list[float]] = {k: [] for k in ("t", "v_cmd", "w_cmd", "v_rec", "w_rec", "v_odom", "w_odom")}
        self.row_status: Counter[str] = Counter()
        self.solve_status: Counter[str] = Counter()
        self.mission_state: Counter[str] = Counter()
        self.control_source: Counter[str] = Counter()
        self.stage_ms: dict[str, list[float]] = {}
        self.waiting_reasons: Counter[str] = Counter()  # why the rows were not trusted while waiting

    @property
    def frames(self) -> int:
        return len(self._cols["t"])

    def add(self, rec: FrameRecord, timings_ms: dict[str, float] | None = None) -> None:
        for key, value in (("t", rec.t), ("v_cmd", rec.v_cmd), ("w_cmd", rec.w_cmd), ("v_rec", rec.v_rec_cmd),
                           ("w_rec", rec.w_rec_cmd), ("v_odom", rec.v_odom), ("w_odom", rec.w_odom)):
            self._cols[key].append(value)
        self.row_status[rec.row_status] += 1
        self.solve_status[rec.solve_status] += 1
        self.mission_state[rec.mission_state] += 1
        self.control_source[rec.control_source] += 1
        if rec.mission_state == "waiting":
            self.waiting_reasons[_reason_kind(rec.row_reason) or rec.row_status] += 1
        for stage, ms in (timings_ms or {}).items():
            self.stage_ms.setdefault(stage, []).append(float(ms))

    def never_started(self) -> str | None:
        """One line when the mission waited in every frame, with the most frequent reason the
        row lines gave; None otherwise."""
        if not self.frames or self.mission_state.get("waiting", 0) != self.frames:
            return None
        reason, n = self.waiting_reasons.most_common(1)[0]
        hint = ""
        if reason == RowStatus.EMPTY.value:  # no point in the crop box: units, mounting or topic
            hint = ("; no cloud point fell in the crop box: check that the cloud is in metres "
                    "(frames.cloud_scale), the sensor mounting (TF, or frames.sensor_translation / sensor_rpy) "
                    "and the cloud topic")
        return (f"mission: never started: no row lines it could trust in any of the {self.frames} frames "
                f"(most often, {n} frames: {reason}){hint}")

    def command_error(self, max_lag_s: float, min_lag_correlation: float = 0.0) -> dict[str, Any]:
        c = {k: np.asarray(v, float) for k, v in self._cols.items()}
        out: dict[str, Any] = {}
        for q in ("v", "w"):
            out[q] = {
                "vs_odom": tracking_stats(c["t"], c[f"{q}_cmd"], c[f"{q}_odom"], max_lag_s, min_lag_correlation).to_dict(),
                "vs_recorded_cmd": tracking_stats(c["t"], c[f"{q}_cmd"], c[f"{q}_rec"], max_lag_s, min_lag_correlation).to_dict(),
                "recorded_cmd_vs_odom": tracking_stats(c["t"], c[f"{q}_rec"], c[f"{q}_odom"], max_lag_s, min_lag_correlation).to_dict(),
            }
        return out

    def command_stats(self) -> dict[str, float | None]:
        """Mean and std of rowbag's v and ω commands over the frames."""
        out: dict[str, float | None] = {}
        for q in ("v", "w"):
            c = np.asarray(self._cols[f"{q}_cmd"], float)
            out[f"{q}_mean"], out[f"{q}_std"] = mean(c), std(c)
        return out

    def timing(self, wall_s: float, bag_duration_s: float) -> dict[str, Any]:
        medians = {k: float(np.median(v)) for k, v in sorted(self.stage_ms.items()) if v}
        return {
            "stage_median_ms": medians,
            "wall_s": wall_s,
            "realtime_factor": (bag_duration_s / wall_s) if wall_s > 0 else None,
            "frames_per_s": (self.frames / wall_s) if wall_s > 0 else None,
        }


def build_summary(
    acc: SummaryAccumulator,
    *,
    bag: dict[str, Any],
    roles: dict[str, Any],
    config_hash: str,
    events: dict[str, int],
    warnings: dict[str, int],
    max_lag_s: float,
    min_lag_correlation: float = 0.0,
    wall_s: float,
    replayed_duration_s: float,
) -> dict[str, Any]:
    """The summary.json document (schemas/summary.schema.json)."""
    doc = {
        "schema_version": SCHEMA_VERSION,
        "rowbag_version": __version__,
        "config_hash": config_hash,
        "bag": bag,
        "roles": roles,
        "frames": acc.frames,
        "row_status": dict(sorted(acc.row_status.items())),
        "solve_status": dict(sorted(acc.solve_status.items())),
        "control_source": dict(sorted(acc.control_source.items())),
        "mission_state": dict(sorted(acc.mission_state.items())),
        "events": dict(sorted(events.items())),
        "warnings": dict(sorted(warnings.items())),
        "command": acc.command_stats(),
        "command_error": acc.command_error(max_lag_s, min_lag_correlation),
        "timing": acc.timing(wall_s, replayed_duration_s),
    }
    return json_safe(doc)


def write_json(path: str | Path, doc: dict[str, Any]) -> None:
    """Deterministic JSON (sorted keys, fixed separators, trailing newline)."""
    Path(path).write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")


def deterministic_part(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary without its wall-clock ``timing`` object."""
    return {k: v for k, v in summary.items() if k != "timing"}
