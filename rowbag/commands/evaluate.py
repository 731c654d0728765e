"""``rowbag evaluate``: thesis metrics from the GPS track against a geo-referenced row."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rowbag import verbosity
from rowbag.commands.options import (
    ConfigOption,
    ExecutorOption,
    GpsTopicOption,
    JobsOption,
    OdomTopicOption,
    RayAddressOption,
    apply_topic_overrides,
    executor_settings,
)
from rowbag.config import load_config
from rowbag.errors import InputError, ProcessingError


def register(app: typer.Typer) -> None:
    @app.command("evaluate")
    def evaluate_cmd(
        bags: list[Path] = typer.Argument(..., metavar="BAG", help="Bags (MCAP, ROS 1 .bag, ROS 2 directory) of runs along the same row, or directories searched recursively."),
        out: Path = typer.Option(..., "--out", "-o", help="Output directory (report.json, report.md, *.png, runs.parquet, runs.csv)."),
        utm_row: Optional[str] = typer.Option(None, "--utm-row", help="Row centre line start and end in UTM: E1,N1,E2,N2 (m)."),
        row_latlon: Optional[str] = typer.Option(None, "--row-latlon", help="Row centre line in WGS84: lat1,lon1,lat2,lon2."),
        row_file: Optional[Path] = typer.Option(None, "--row-file", help="GeoJSON with the row as a LineString or two Points."),
        utm_zone: Optional[str] = typer.Option(None, "--utm-zone", help="UTM zone such as 32N (default: zone of the first fix)."),
        lane: Optional[str] = typer.Option(None, "--lane", help="Desired path: center | right | left (default from config)."),
        row_width: Optional[float] = typer.Option(None, "--row-width", help="Row width (m) for the right/left lane."),
        replay: Optional[list[Path]] = typer.Option(None, "--replay", help="A replay output dir per bag: adds commanded-vs-actual statistics."),
        config: ConfigOption = None,
        gps_topic: GpsTopicOption = None,
        odom_topic: OdomTopicOption = None,
        no_plots: bool = typer.Option(False, "--no-plots", help="Skip the PNG plots."),
        jobs: JobsOption = 0,
        executor: ExecutorOption = None,
        ray_address: RayAddressOption = None,
    ) -> None:
        """Thesis metrics (6.2) of each bag's GPS track against the row: clearance time, v_avg, heading, ω std, MAE, MSE."""
        from rowbag.evaluate import RowSpec, evaluate_bags, report_markdown
        from rowbag.fleet.atomic import staged_output
        from rowbag.fleet.discovery import find_bags
        from rowbag.fleet.evaluate_run import EvaluateMapper, describe_evaluation
        from rowbag.fleet.executor import executor_session
        from rowbag.fleet.progress import FleetProgress, display_name
        from rowbag.fleet.runs_table import write_runs_table
        from rowbag.fleet.tasks import BagJob
        from rowbag.geo import LANES, UtmZone
        from rowbag.identity import bag_size

        cfg = load_config(config)
        ev = {}
        if lane is not None:
            if lane not in LANES:
                raise InputError(f"--lane must be one of {', '.join(LANES)}, got '{lane}'")
            ev["lane"] = lane
        if row_width is not None:
            if row_width <= 0:
                raise InputError(f"--row-width must be > 0, got {row_width}")
            ev["row_width"] = row_width
        cfg = apply_topic_overrides(cfg.replace(evaluate=ev) if ev else cfg, gps=gps_topic, odom=odom_topic)
        found = find_bags(list(bags))
        settings = executor_settings(cfg, executor, ray_address, jobs)
        spec = RowSpec(utm_row=utm_row, row_latlon=row_latlon, geojson=row_file)
        zone = UtmZone.parse(utm_zone) if utm_zone else None
        with executor_session(settings), FleetProgress(describe_evaluation, "evaluate") as progress:
            if len(found) > 1 or settings.kind == "ray":
                progress.begin([BagJob("evaluate", str(f.path), f.name, "", cfg, bag_size(f.path)) for f in found])
            mapper = EvaluateMapper({f.path: f.name for f in found}, settings, progress if progress.total else None)
            with staged_output(out) as work:  # the report appears complete or not at all
                report = evaluate_bags([f.path for f in found], spec, cfg, work, zone, list(replay) if replay else None,
                                       plots=not no_plots, map_bags=mapper)
        write_runs_table(mapper.table_rows(), out)
        typer.echo(report_markdown(report), nl=False)
        if verbosity.level() > verbosity.QUIET:
            for line in damaged_data_warnings(report):
                typer.echo(f"rowbag: warning: {line}", err=True)
            typer.echo(f"wrote {out / 'report.json'}, {out / 'report.md'}, {out / 'runs.parquet'}", err=True)
        if mapper.failed:
            raise ProcessingError(f"{len(mapper.failed)} of {len(found)} bags failed (left out of the report): "
                                  + ", ".join(f"{display_name(r['name'], r['path'])} ({r['error']})" for r in mapper.failed))


def damaged_data_warnings(report: dict) -> list[str]:
    """One line per run whose bag had undecodable messages or malformed fixes (left out of the metrics)."""
    out = []
    for run in report["runs"]:
        bad_fixes, failures = run["fixes"]["rejected_other"], run["decode_failures"]
        if bad_fixes or failures:
            out.append(f"{run['bag']}: left out {failures} undecodable messages and {bad_fixes} fixes with "
                       "non-finite coordinates or duplicated stamps")
    return out
