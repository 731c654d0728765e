"""A replay over many bags, as ``rowbag replay`` runs it: discovery, one job per bag, the
executor, the progress display and the runs table."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rowbag import verbosity
from rowbag.config import Config
from rowbag.fleet.discovery import find_bags, names_a_directory
from rowbag.fleet.executor import ExecutorSettings, run_jobs
from rowbag.fleet.progress import FleetProgress
from rowbag.fleet.runs_table import write_runs_table
from rowbag.fleet.tasks import BagJob


@dataclass
class FleetResult:
    rows: list[dict[str, Any]]  # executor rows in bag order
    single: bool  # one bag named on its own: its outputs are ``out`` itself
    tables: tuple[Path, Path] | None  # runs.parquet, runs.csv (None: nothing written)

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] == "failed"]


def summary_line(s: dict[str, Any]) -> str:
    """'120 frames (97 with both rows), 3.2x real time; warnings: truncated 1'."""
    ok = s.get("row_status", {}).get("ok", 0)
    rt = (s.get("timing") or {}).get("realtime_factor")
    speed = f", {rt:.1f}x real time" if rt else ""
    warnings = s.get("warnings") or {}
    counted = "; warnings: " + ", ".join(f"{k} {n}" for k, n in sorted(warnings.items())) if warnings else ""
    return f"{s.get('frames', 0)} frames ({ok} with both rows){speed}{counted}"


def describe_replay(row: dict[str, Any]) -> str:
    if row["status"] == "skipped":
        return "skipped (complete, same bag content and config hash; --force redoes it)"
    return summary_line(row.get("summary") or {}) + f" in {row.get('duration_s') or 0:.1f} s"


def replay_jobs(inputs: list[Path], out: Path, cfg: Config, settings: ExecutorSettings, *,
                start: float | None = None, end: float | None = None, timings: bool = True, mcap: bool = True,
                force: bool = False) -> tuple[list[BagJob], bool]:
    """One replay job per bag found under ``inputs``, and whether it is a single named bag
    (outputs into ``out``; else into ``out/<name>/``)."""
    from rowbag.identity import bag_size

    found = find_bags(inputs)
    single = len(found) == 1 and not names_a_directory(inputs)
    in_process = single and settings.kind == "local"
    options = {"start": start, "end": end, "timings": timings, "mcap": mcap, "force": force,
               # one bag in this process keeps its per-frame bar and the auto pipeline; across
               # bags the CPUs are already busy
               "progress": in_process and verbosity.level() > verbosity.QUIET,
               "pipeline": None if in_process else False, "since": time.time()}
    jobs = [BagJob("replay", str(f.path), f.name, str(out if single else out / f.name), cfg, bag_size(f.path), options)
            for f in found]
    return jobs, single


def replay_fleet(inputs: list[Path], out: Path, cfg: Config, settings: ExecutorSettings | None = None, *,
                 start: float | None = None, end: float | None = None, timings: bool = True, mcap: bool = True,
                 force: bool = False) -> FleetResult:
    """Replay every bag of ``inputs`` (files, ROS 2 bag directories, directory trees) into
    ``out`` and write ``out/runs.parquet`` and ``out/runs.csv`` (for a single bag only when it
    succeeded: a failed bag leaves no ``out``)."""
    settings = settings or ExecutorSettings.from_config(cfg.executor)
    jobs, single = replay_jobs(inputs, out, cfg, settings, start=start, end=end, timings=timings, mcap=mcap, force=force)
    if single:  # the command reports the bag itself
        rows = run_jobs(jobs, settings)
    else:
        with FleetProgress(describe_replay, "replay") as progress:
            progress.begin(jobs)
            rows = run_jobs(jobs, settings, progress.on_done)
    tables = None
    if not single or rows[0]["status"] != "failed":
        tables = write_runs_table(rows, out)
    return FleetResult(rows, single, tables)
