"""``rowbag regress DIR``: replay every bag in DIR that has a stored expectation next to it and
compare key figures of its summary within stored tolerances.

The expectation of ``DIR/run.mcap`` is ``DIR/run.expected.json`` (schemas/expected.schema.json):
the rowbag version and exact config hash it was recorded with, an optional config file (relative
to the expectation's directory) to replay with, and ``figures``: ``{"row_status.ok": {"value": 41, "tolerance": 1}, ...}``.
The wall-clock ``timing`` object of the summary is never compared. A different config hash is a
regression in itself (the expectation no longer describes this configuration).
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rowbag import __version__
from rowbag.config import Config, load_config
from rowbag.errors import InputError

EXPECTED_SUFFIX = ".expected.json"
SCHEMA_VERSION = 1
COUNT_GROUPS = ("row_status", "solve_status", "control_source", "mission_state", "events")
FLOAT_TOLERANCE = {"command": 5e-3, "command_error": 1e-2}


def expected_path(bag: Path) -> Path:
    stem = bag.name[: -len(bag.suffix)] if bag.is_file() and bag.suffix else bag.name
    return bag.parent / f"{stem}{EXPECTED_SUFFIX}"


def key_figures(summary: dict[str, Any]) -> dict[str, float | None]:
    """The compared numbers of a summary.json, flattened to dotted names (sorted)."""
    out: dict[str, float | None] = {"frames": summary["frames"]}
    for group in COUNT_GROUPS:
        for k, v in summary.get(group, {}).items():
            out[f"{group}.{k}"] = v
    for k, v in summary.get("command", {}).items():
        out[f"command.{k}"] = v
    for q, pairs in summary.get("command_error", {}).items():
        for pair, stats in pairs.items():
            for stat in ("mae", "rmse", "bias"):
                out[f"command_error.{q}.{pair}.{stat}"] = stats.get(stat)
    return dict(sorted(out.items()))


def default_tolerance(name: str, frames: int) -> float:
    """Counts: 2 % of the frames (at least 1); frames exact; floats by group."""
    if name == "frames":
        return 0.0
    group = name.split(".", 1)[0]
    if group in COUNT_GROUPS:
        return float(max(1, math.ceil(0.02 * frames)))
    return FLOAT_TOLERANCE.get(group, 1e-3)


@dataclass(frozen=True)
class Difference:
    bag: str
    figure: str
    expected: Any
    actual: Any
    tolerance: float | None
    failed: bool


def compare(bag: str, expected: dict[str, Any], summary: dict[str, Any], config_hash: str) -> list[Difference]:
    """Every figure that differs from its expectation (failed when beyond its tolerance), plus a
    config-hash mismatch."""
    diffs = []
    if expected.get("config_hash") != config_hash:
        diffs.append(Difference(bag, "config_hash", expected.get("config_hash"), config_hash, None, True))
    actual = key_figures(summary)
    figures = expected.get("figures", {})
    for name in sorted(set(figures) | set(actual)):
        if name not in figures:
            # a new status / event kind: a regression only if it is not negligible
            value = actual[name]
            tol = default_tolerance(name, summary["frames"])
            if value:
                diffs.append(Difference(bag, name, None, value, tol, abs(value) > tol))
            continue
        exp, tol = figures[name]["value"], float(figures[name]["tolerance"])
        got = actual.get(name, 0 if name.split(".", 1)[0] in COUNT_GROUPS else None)
        if exp is None or got is None:
            if exp != got:
                diffs.append(Difference(bag, name, exp, got, tol, True))
        elif got != exp:
            diffs.append(Difference(bag, name, exp, got, tol, abs(got - exp) > tol + 1e-12))
    return diffs


def expectation(summary: dict[str, Any], config_hash: str, config: str | None,
                previous: dict[str, Any] | None = None) -> dict[str, Any]:
    """A new expected.json document; tolerances of figures already present are kept."""
    old = (previous or {}).get("figures", {})
    figures = {}
    for name, value in key_figures(summary).items():
        tol = old[name]["tolerance"] if name in old else default_tolerance(name, summary["frames"])
        figures[name] = {"value": value, "tolerance": tol}
    return {"schema_version": SCHEMA_VERSION, "rowbag_version": __version__, "config_hash": config_hash,
            "config": config, "figures": figures}


def load_expected(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable expectation file ({exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("figures"), dict):
        raise InputError(f"{path}: not a rowbag expectation file (no 'figures' mapping)")
    return doc


def config_for(directory: Path, expected: dict[str, Any] | None) -> Config:
    name = (expected or {}).get("config")
    return load_config(directory / name) if name else Config()


@dataclass
class BagOutcome:
    bag: Path
    expected_file: Path
    differences: list[Difference]
    error: str | None = None
    updated: bool = False
    row: dict[str, Any] | None = None  # the executor's row (rowbag.fleet.tasks), for the runs table

    @property
    def failed(self) -> bool:
        return self.error is not None or any(d.failed for d in self.differences)

    @property
    def name(self) -> str:
        return str((self.row or {}).get("name") or self.bag.name)


def regress(directory: Path, *, update: bool = False, create: bool = False, jobs: int = 0,
            out: Path | None = None, settings: Any = None, progress: Any = None,
            ) -> tuple[list[BagOutcome], list[Path]]:
    """Replay and compare (or with ``update`` rewrite the expectations of) the bags found under
    ``directory`` (recursively); returns the outcomes and the bags skipped for lack of an
    expectation. ``settings``: rowbag.fleet.executor.ExecutorSettings (default: local);
    ``progress``: a rowbag.fleet.progress.FleetProgress. Bags are always replayed (never skipped as done:
    regress exists to see what the current code makes of them)."""
    from rowbag.fleet.discovery import find_bags
    from rowbag.fleet.executor import ExecutorSettings, run_jobs
    from rowbag.fleet.tasks import BagJob
    from rowbag.identity import bag_size
    from rowbag.outputs.summary import write_json

    if not directory.is_dir():
        raise InputError(f"not a directory: {directory}")
    found = find_bags([directory])
    chosen, skipped = [], []
    for f in found:
        ep = expected_path(f.path)
        if ep.is_file() or create:
            chosen.append((f, ep, load_expected(ep) if ep.is_file() else None))
        else:
            skipped.append(f.path)
    if not chosen:
        raise InputError(f"no bag in {directory} has a {EXPECTED_SUFFIX[1:]} expectation next to it "
                         f"({len(found)} bags; 'rowbag regress DIR --update --create' records them)")
    settings = settings or ExecutorSettings(jobs=jobs)
    outcomes = []
    configs: dict[tuple[Path, str | None], Config] = {}
    with tempfile.TemporaryDirectory(prefix="rowbag-regress-") as tmp:
        base = out or Path(tmp)
        options = {"timings": False, "mcap": False, "force": True, "pipeline": False}
        bag_jobs = []
        for f, ep, exp in chosen:
            key = (ep.parent, (exp or {}).get("config"))  # the config file is relative to the expectation
            if key not in configs:
                configs[key] = config_for(ep.parent, exp)
            bag_jobs.append(BagJob("replay", str(f.path), f.name, str(base / f.name), configs[key],
                                   bag_size(f.path), options))
        if progress is not None:
            progress.begin(bag_jobs)
        rows = run_jobs(bag_jobs, settings, progress.on_done if progress is not None else None)
        for (f, ep, exp), job, row in zip(chosen, bag_jobs, rows):
            summary, err = row.get("summary"), row.get("error")
            if err is not None or summary is None:
                outcome = BagOutcome(f.path, ep, [], err or "replay failed", row=row)
            elif update:
                write_json(ep, expectation(summary, job.config.hash(), exp.get("config") if exp else None, exp))
                outcome = BagOutcome(f.path, ep, [], None, True, row=row)
            else:
                assert exp is not None
                outcome = BagOutcome(f.path, ep, compare(f.path.name, exp, summary, job.config.hash()), row=row)
            row["regress_status"] = ("failed" if outcome.error else "updated" if update
                                     else "regression" if outcome.failed else "match")
            row["differences"] = len(outcome.differences)
            outcomes.append(outcome)
    return sorted(outcomes, key=lambda o: o.name), skipped


def differences_table(outcomes: list[BagOutcome]) -> Any:
    """A rich Table of every difference (failed ones marked)."""
    from rich.table import Table

    table = Table(title="rowbag regress: differences from the stored expectations", show_lines=False)
    for col in ("bag", "figure", "expected", "actual", "diff", "tolerance", "status"):
        table.add_column(col, justify="right" if col in ("expected", "actual", "diff", "tolerance") else "left")
    for o in outcomes:
        if o.error:
            table.add_row(o.bag.name, "replay", "", "", "", "", f"[red]ERROR {o.error}[/red]")
        for d in o.differences:
            diff = ""
            if isinstance(d.expected, (int, float)) and isinstance(d.actual, (int, float)):
                diff = f"{d.actual - d.expected:+.6g}"
            table.add_row(d.bag, d.figure, _s(d.expected), _s(d.actual), diff,
                          "" if d.tolerance is None else f"{d.tolerance:.6g}",
                          "[red]FAIL[/red]" if d.failed else "[yellow]within tol.[/yellow]")
    return table


def _s(x: Any) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.6g}"
    return str(x)
