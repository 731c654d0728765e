"""``runs.parquet`` / ``runs.csv``: one row per bag of a run, for any Parquet reader.

Columns: ``name, path, output, sha256, size_bytes, executor, host, status`` (ok | skipped | failed),
``error, attempts, duration_s, worker_peak_rss_mb``; for a replay ``frames``, the summary's key
figures (status counts ``row_status_ok``…, commanded-vs-actual statistics
``command_error_w_vs_odom_mae``…, command means) and throughput (``realtime_factor``,
``frames_per_s``); for regress ``regress_status`` and ``differences``; for evaluate the thesis
metrics of the bag (``mae``, ``v_avg``…) and of each pass (``pass1_mae``…) when it has passes.
Rows are sorted by name; columns are the fixed ones, then the rest sorted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

FIXED = ("name", "path", "output", "sha256", "size_bytes", "executor", "host", "status", "error", "attempts",
         "duration_s", "worker_peak_rss_mb", "frames")


def _column(name: str) -> str:
    return name.replace(".", "_")


def replay_columns(summary: dict[str, Any]) -> dict[str, Any]:
    """Flat columns of a summary.json: key figures (as regress compares them) and throughput."""
    from rowbag.regress import key_figures

    cols = {_column(k): v for k, v in key_figures(summary).items()}
    timing = summary.get("timing") or {}
    cols.update(realtime_factor=timing.get("realtime_factor"), frames_per_s=timing.get("frames_per_s"),
                replay_wall_s=timing.get("wall_s"))
    bag = summary.get("bag") or {}
    cols.update(sha256=bag.get("sha256"), size_bytes=bag.get("size_bytes"), bag_duration_s=bag.get("duration_s"))
    return cols


def evaluate_columns(run: dict[str, Any]) -> dict[str, Any]:
    """Flat columns of an evaluate run: its metrics, and each pass's as ``pass<N>_<metric>``."""
    cols: dict[str, Any] = {k: v for k, v in (run.get("metrics") or {}).items()}
    passes = run.get("passes")
    if isinstance(passes, list):
        cols["passes"] = len(passes)
        for n, p in enumerate(passes, 1):
            for k, v in ((p or {}).get("metrics") or {}).items():
                cols[f"pass{n}_{k}"] = v
    fixes = run.get("fixes") or {}
    cols.update(fixes_valid=fixes.get("valid"), fixes_total=fixes.get("total"))
    return cols


def table_row(row: dict[str, Any]) -> dict[str, Any]:
    """One table row from an executor row (rowbag.fleet.tasks.run_bag_job)."""
    out = {k: row.get(k) for k in FIXED}
    if row.get("summary"):
        out.update(replay_columns(row["summary"]))
    if row.get("evaluation"):
        out.update(evaluate_columns(row["evaluation"]))
    for k, v in row.items():
        if k.startswith("regress_") or (k in ("differences", "sha256", "size_bytes") and v is not None):
            out[k] = v
    return out


def runs_table(rows: list[dict[str, Any]]) -> Any:
    """A pyarrow Table of ``rows`` (executor rows), one per bag, sorted by name."""
    import pyarrow as pa

    flat = sorted((table_row(r) for r in rows), key=lambda r: r["name"])
    extra = sorted({k for r in flat for k in r} - set(FIXED))
    names = list(FIXED) + extra
    columns = {}
    for n in names:
        values = [r.get(n) for r in flat]
        if any(isinstance(v, float) for v in values):
            values = [float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v for v in values]
        columns[n] = pa.array(values, type=pa.string() if all(v is None for v in values) else None)
    return pa.table(columns)


def write_runs_table(rows: list[dict[str, Any]], outdir: Path) -> tuple[Path, Path]:
    """Write ``outdir/runs.parquet`` and ``outdir/runs.csv``; returns their paths."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    table = runs_table(rows)
    outdir.mkdir(parents=True, exist_ok=True)
    parquet, csv = outdir / "runs.parquet", outdir / "runs.csv"
    tmp_p, tmp_c = outdir / ".runs.parquet.tmp", outdir / ".runs.csv.tmp"
    pq.write_table(table, tmp_p)
    pacsv.write_csv(table, tmp_c)
    tmp_p.replace(parquet)
    tmp_c.replace(csv)
    return parquet, csv
