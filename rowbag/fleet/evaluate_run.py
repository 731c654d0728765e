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
    run = (row.get("evaluation") or ({}, None, None))[0]
    mae = (run.get("metrics") or {}).get("mae")
    return f"{(run.get('fixes') or {}).get('valid', 0)} valid fixes, MAE " + ("–" if mae is None else f"{mae:.3f} m")


class EvaluateMapper:
    """Callable as ``map_bags``: runs the calls as jobs named by ``names`` (bag path → name);
    keeps every row (``rows``) for the runs table. A single bag on the local executor that fails
    raises its own error (exit code as the bag's)."""

    def __init__(self, names: dict[Path, str], settings: ExecutorSettings, progress: FleetProgress | None) -> None:
        self.names, self.settings, self.progress = names, settings, progress
        self.rows: list[dict[str, Any]] = []

    def __call__(self, calls: list[tuple[Path, Path | None]], spec: Any, cfg: Config, zone: Any) -> list[Any]:
        from rowbag.identity import bag_size

        jobs = [BagJob("evaluate", str(bag), self.names.get(bag, bag.name), "", cfg, bag_size(bag),
                       {"spec": spec, "zone": zone, "replay_dir": str(rd) if rd else None}) for bag, rd in calls]
        rows = run_jobs(jobs, self.settings, self.progress.on_done if self.progress else None)
        self.rows += rows
        if len(self.names) == 1 and rows[0]["status"] == "failed":
            raise bag_error(rows[0])
        return [r["evaluation"] if r["status"] == "ok" else None for r in rows]

    def table_rows(self) -> list[dict[str, Any]]:
        """Rows for the runs table: the evaluation's run (a dict) instead of (run, row, series)."""
        return [{**r, "evaluation": r["evaluation"][0] if r.get("evaluation") else None} for r in self.rows]

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] == "failed"]
