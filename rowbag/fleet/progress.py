"""One overall progress display for a run over many bags, on stderr.

On a terminal: a rich progress bar (bags done of all, frames replayed, elapsed, ETA weighted
by bag size); failed bags, and with ``--verbose`` every bag, are printed above it. Not on a
terminal (CI logs, ``2> file``): one plain line per finished bag. ``--quiet``: nothing (errors
are reported by the command at the end).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from pathlib import Path

from rowbag import verbosity
from rowbag.fleet.discovery import BAG_SUFFIXES
from rowbag.fleet.tasks import BagJob


def display_name(name: str, path: str) -> str:
    """A bag's output name with its file suffix (``2024-06-03/robotA/x.mcap``)."""
    suffix = Path(path).suffix
    return name + suffix if suffix in BAG_SUFFIXES and not name.endswith(suffix) else name


class FleetProgress:
    """``with FleetProgress(describe) as p: p.begin(jobs); run_jobs(jobs, ..., on_done=p.on_done)``;
    ``describe(row)`` is the text after the bag's name in its line."""

    def __init__(self, describe: Callable[[dict[str, Any]], str], verb: str = "replay") -> None:
        self.describe, self.verb = describe, verb
        self.jobs: list[BagJob] = []
        self.total = self.done = self.frames = self.failed = 0
        self._p: Any = None
        self._task: Any = None
        self.level = verbosity.level()
        self.terminal = sys.stderr.isatty()

    def __enter__(self) -> FleetProgress:
        return self

    def begin(self, jobs: list[BagJob]) -> None:
        """Show the bar for these jobs (on a terminal, unless quiet)."""
        self.jobs, self.total = jobs, len(jobs)
        if self.level > verbosity.QUIET and self.terminal:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

            self._p = Progress(TextColumn("{task.description}"), BarColumn(),
                               TextColumn("{task.fields[bags]} bags · {task.fields[frames]} frames · {task.fields[failed]} failed"),
                               TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                               console=Console(stderr=True), transient=False)
            self._p.start()
            total = sum(max(j.size_bytes, 1) for j in self.jobs)
            self._task = self._p.add_task(f"{self.verb} {self.total} bags", total=total,
                                          bags=f"0/{self.total}", frames=0, failed=0)

    def on_done(self, job: BagJob, row: dict[str, Any]) -> None:
        self.done += 1
        self.frames += int((row.get("summary") or {}).get("frames") or 0)
        failed = row.get("status") == "failed"
        self.failed += failed
        line = (f"{display_name(job.name, job.path)}: " + (f"error: {row.get('error')}" if failed else self.describe(row))
                + f" [{self.done}/{self.total}]")
        if self._p is not None:
            if failed or self.level >= verbosity.VERBOSE:
                self._p.console.print(line, markup=False, highlight=False)
            self._p.update(self._task, advance=max(job.size_bytes, 1), bags=f"{self.done}/{self.total}",
                           frames=self.frames, failed=self.failed)
        elif self.level > verbosity.QUIET:
            print(line, file=sys.stderr, flush=True)

    def __exit__(self, *exc: object) -> None:
        if self._p is not None:
            self._p.stop()
