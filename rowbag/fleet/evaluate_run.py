"""``evaluate`` over many bags: ``evaluate_bag`` as one job per bag on the executor, for
``rowbag.evaluate.evaluate_bags(map_bags=...)``; failed bags become rows of the runs table."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rowbag.config import Config
from rowbag.fleet.executor import ExecutorSettings, run_jobs
from rowbag.fleet.progress import FleetProgress
from rowbag.fleet.tasks import BagJob, bag_error


def describe_evaluation(row: dict[str, Any]) -> str:
    track = row.get("evaluation")
    fixes = getattr(track, "fixes", None) or {}
    return f"{fixes.get('valid', 0)} valid fixes"


class EvaluateMapper:
    """Callable as ``map_tracks`` of ``rowbag.evaluate.evaluate_bags``: reads each bag's track as
    one job (names: bag path → name) and keeps every row for the runs table, to which
    ``add_runs`` (the ``on_runs`` callback) attaches the bag's evaluated passes. A single bag on
    the local executor that fails raises its own error (exit code as the bag's)."""

    def __init__(self, names: dict[Path, str], settings: ExecutorSettings, progress: FleetProgress | None) -> None:
        self.names, self.settings, self.progress = names, settings, progress
        self.rows: list[dict[str, Any]] = []
        self._runs: dict[str, list[dict[str, Any]]] = {}

    def __call__(self, bags: list[Path], cfg: Config, zone: Any) -> list[Any]:
        from rowbag.identity import bag_size

        jobs = [BagJob("evaluate", str(bag), self.names.get(bag, bag.name), "", cfg, bag_size(bag), {"zone": zone})
                for bag in bags]
        rows = run_jobs(jobs, self.settings, self.progress.on_done if self.progress else None)
        self.rows += rows
        if len(self.names) == 1 and rows[0]["status"] == "failed":
            raise bag_error(rows[0])
        return [r["evaluation"] if r["status"] == "ok" else None for r in rows]

    def add_runs(self, path: Path, runs: list[dict[str, Any]]) -> None:
        self._runs[str(path)] = runs

    def table_rows(self) -> list[dict[str, Any]]:
        """Rows for the runs table: per bag, the first pass's metrics and every pass's."""
        out = []
        for r in self.rows:
            runs = self._runs.get(str(r.get("path")), [])
            evaluation = {"metrics": runs[0].get("metrics"), "fixes": runs[0].get("fixes"), "passes": runs} if runs else None
            out.append({**r, "evaluation": evaluation})
        return out

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] == "failed"]
