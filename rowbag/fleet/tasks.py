"""One bag's work as a picklable value and the function that runs it in any worker.

``run_bag_job(job)`` never raises for a bag's own failure (bad input, a bug in a stage): it
returns a ``failed`` row with the one-line error, so one bag cannot stop the others. Only
Ctrl-C and the death of the worker process end it otherwise; the executor retries the latter.
"""

from __future__ import annotations

import resource
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rowbag.config import Config

REPLAY_FILES = ("frames.csv", "events.jsonl", "summary.json")


@dataclass(frozen=True)
class BagJob:
    """What to do with one bag: ``kind`` "replay" (into ``out``) or "evaluate" (returns the run)."""

    kind: str
    path: str
    name: str  # output sub-path and the table's name for the bag
    out: str  # replay: the bag's output directory; evaluate: unused
    config: Config
    size_bytes: int = 0
    # replay: start, end, timings, mcap, force, since (epoch s the run began: a result newer is this run's)
    options: dict[str, Any] = field(default_factory=dict)


def _first_line(text: str) -> str:
    lines = text.strip().splitlines()
    return lines[0] if lines else ""


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def run_bag_job(job: BagJob) -> dict[str, Any]:
    """The job's result row: name, path, status (ok | skipped | failed), error, exit_code,
    duration_s, worker_peak_rss_mb, host and the kind's result (``summary`` or ``evaluation``)."""
    from rowbag.errors import RowbagError

    t0 = time.perf_counter()
    row: dict[str, Any] = {"name": job.name, "path": job.path, "output": job.out, "status": "ok",
                           "error": None, "exit_code": 0, "summary": None, "evaluation": None}
    try:
        if job.kind == "replay":
            row.update(_replay(job))
        elif job.kind == "evaluate":
            row["evaluation"] = _evaluate(job)
        else:
            raise ValueError(f"unknown job kind {job.kind!r}")
    except RowbagError as exc:
        row.update(status="failed", error=_first_line(str(exc)) or type(exc).__name__, exit_code=exc.exit_code)
    except OSError as exc:  # e.g. an unwritable output directory
        row.update(status="failed", error=_first_line(f"{exc.strerror or exc}" + (f": {exc.filename}" if exc.filename else "")),
                   exit_code=1)
    except Exception as exc:  # noqa: BLE001 - a bug on one bag must not stop the fleet
        row.update(status="failed", error=_first_line(f"internal error: {type(exc).__name__}: {exc}"), exit_code=1)
    if row["summary"] is None:  # the content hash of a failed or evaluated bag, for the runs table
        row.update(_identity(job.path))
    row["duration_s"] = time.perf_counter() - t0
    row["worker_peak_rss_mb"] = _peak_rss_mb()
    row["host"] = socket.gethostname()  # which machine of a cluster ran it
    return row


def bag_error(row: dict[str, Any]) -> Exception:
    """The RowbagError (one line, the bag's exit code) of a failed row, for a single-bag command."""
    from rowbag.errors import RowbagError

    err = RowbagError(row["error"])
    err.exit_code = int(row.get("exit_code") or 1)
    return err


def _identity(path: str) -> dict[str, Any]:
    from rowbag.identity import bag_sha256, bag_size

    try:
        return {"sha256": bag_sha256(path), "size_bytes": bag_size(path)}
    except OSError:
        return {"sha256": None, "size_bytes": None}


def _replay(job: BagJob) -> dict[str, Any]:
    from rowbag.fleet.atomic import finished_summary
    from rowbag.replay import replay_bag

    o = job.options
    out = Path(job.out)
    if not o.get("force"):
        files = REPLAY_FILES + (("replay.mcap",) if o.get("mcap", True) else ())
        done = finished_summary(out, Path(job.path), job.config.hash(), files,
                                {"start_s": o.get("start"), "end_s": o.get("end")})
        if done is not None:  # made by an earlier run, or by this run's attempt whose worker then died
            made_now = (out / "summary.json").stat().st_mtime >= o.get("since", float("inf"))
            return {"status": "ok" if made_now else "skipped", "summary": done}
    summary = replay_bag(Path(job.path), out, job.config, start=o.get("start"), end=o.get("end"),
                         timings=o.get("timings", True), mcap=o.get("mcap", True),
                         progress=o.get("progress", False), pipeline=o.get("pipeline", False))
    return {"summary": dict(summary)}


def _evaluate(job: BagJob) -> Any:
    """The bag's GPS track (``rowbag.evaluate.bag_track``): reading the bag is the per-bag work;
    the passes and the report are computed over all tracks together."""
    from rowbag.evaluate import bag_track

    return bag_track(Path(job.path), job.config, job.options.get("zone"))
