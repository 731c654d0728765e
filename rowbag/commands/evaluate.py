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
    @app.command("evaluate", epilog=EXAMPLES)
    def evaluate_cmd(
        bags: Optional[list[Path]] = typer.Argument(None, metavar="BAG...", help="Bags (MCAP, ROS 1 .bag, ROS 2 directory) to score, or directories searched recursively."),
        out: Path = typer.Option(..., "--out", "-o", help="Output directory (report.json, report.md, fixes.csv, fixes.parquet, *.png, runs.parquet, runs.csv)."),
        utm_row: Optional[str] = typer.Option(None, "--utm-row", help="A straight row's centre line in UTM: E1,N1,E2,N2 (m)."),
        row_latlon: Optional[str] = typer.Option(None, "--row-latlon", help="A straight row's centre line in WGS84: lat1,lon1,lat2,lon2."),
        row_file: Optional[Path] = typer.Option(None, "--row-file", help="The row centre line with every vertex: GeoJSON LineString / MultiLineString (or two Points), or a CSV with lat,lon or easting,northing columns."),
        vines: Optional[Path] = typer.Option(None, "--vines", help="Surveyed vines CSV (Vine ID, Latitude, Longitude, Vine Row): every pass through a row gap is scored."),
        rows_from_track: bool = typer.Option(False, "--rows-from-track", help="No survey: split the track into its passes and score each against a straight row fitted to it."),
        track: Optional[list[Path]] = typer.Option(None, "--track", metavar="FILE.txt", help="A GNSS text log (whitespace columns, UTM; needs --utm-zone); repeat for several."),
        track_columns: str = typer.Option("1,3,4", "--track-columns", help="1-based columns of time (s), easting, northing (m) in --track files."),
        utm_zone: Optional[str] = typer.Option(None, "--utm-zone", help="UTM zone such as 32N (default: zone of the first fix); must contain the track."),
        lane: Optional[str] = typer.Option(None, "--lane", help="Desired path: center | right | left (default from config)."),
        row_width: Optional[float] = typer.Option(None, "--row-width", help="Row width (m) for the right/left lane."),
        replay: Optional[list[Path]] = typer.Option(None, "--replay", metavar="DIR...", help="Replay output directories, one per bag in bag order (--replay dA dB or --replay dA --replay dB): adds commanded-vs-actual statistics."),
        config: ConfigOption = None,
        gps_topic: GpsTopicOption = None,
        odom_topic: OdomTopicOption = None,
        no_plots: bool = typer.Option(False, "--no-plots", help="Skip the PNG plots."),
        jobs: JobsOption = 0,
        executor: ExecutorOption = None,
        ray_address: RayAddressOption = None,
    ) -> None:
        """Thesis metrics (6.2) of each bag's GPS track against the rows, one table row per bag and pass: clearance time, v_avg, heading, ω std, MAE, MSE."""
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
        bag_list, replay_dirs = split_replay_dirs(list(bags or []), list(replay) if replay else None)
        for b in bag_list + list(track or []):
            if not b.exists():
                raise InputError(f"bag not found: {b}" if b in bag_list else f"track not found: {b}")
        if vines is not None and not vines.is_file():
            raise InputError(f"vine CSV not found: {vines}")
        found = find_bags(bag_list) if bag_list else []
        if replay_dirs and len(found) != len(bag_list):
            raise InputError("--replay needs the bags themselves, one directory per bag, not directories of bags")
        settings = executor_settings(cfg, executor, ray_address, jobs)
        spec = RowSpec(utm_row=utm_row, row_latlon=row_latlon, geojson=row_file, vines=vines, from_track=rows_from_track)
        zone = UtmZone.parse(utm_zone) if utm_zone else None
        with executor_session(settings), FleetProgress(describe_evaluation, "evaluate") as progress:
            if len(found) > 1 or (found and settings.kind == "ray"):
                progress.begin([BagJob("evaluate", str(f.path), f.name, "", cfg, bag_size(f.path)) for f in found])
            mapper = EvaluateMapper({f.path: f.name for f in found}, settings, progress if progress.total else None)
            with staged_output(out) as work:  # the report appears complete or not at all
                report = evaluate_bags([f.path for f in found], spec, cfg, work, zone, replay_dirs, plots=not no_plots,
                                       text_tracks=list(track or []), track_columns=parse_columns(track_columns),
                                       map_tracks=mapper, on_runs=mapper.add_runs)
        if found:
            write_runs_table(mapper.table_rows(), out)
        typer.echo(report_markdown(report), nl=False)
        if verbosity.level() > verbosity.QUIET:
            for line in damaged_data_warnings(report):
                typer.echo(f"rowbag: warning: {line}", err=True)
            typer.echo(f"wrote {out / 'report.json'}, {out / 'report.md'}, {out / 'fixes.csv'}, {out / 'fixes.parquet'}"
                       + (f", {out / 'runs.parquet'}" if found else ""), err=True)
        if mapper.failed:
            raise ProcessingError(f"{len(mapper.failed)} of {len(found)} bags failed (left out of the report): "
                                  + ", ".join(f"{display_name(r['name'], r['path'])} ({r['error']})" for r in mapper.failed))

EXAMPLES = """Examples:

  rowbag evaluate run.mcap --utm-row 436838.2,4972153.0,436854.2,4972153.0 -o out/eval

  rowbag evaluate curved.mcap --row-file lane.geojson --replay out/curved -o out/curved-eval

  rowbag evaluate A.mcap B.mcap --replay out/A out/B --vines vines_latlon.csv -o out/vineyard

  rowbag evaluate --track lfuji_gnss_track.txt --utm-zone 31N --rows-from-track -o out/lfuji
"""


def is_replay_dir(path: Path) -> bool:
    """A rowbag replay output directory (not a bag): it holds summary.json and frames.csv."""
    return path.is_dir() and (path / "summary.json").is_file() and (path / "frames.csv").is_file()


def split_replay_dirs(args: list[Path], replay: list[Path] | None) -> tuple[list[Path], list[Path] | None]:
    """Bags and replay directories: with ``--replay dA dB`` the option takes dA and the parser
    leaves dB among the bags; replay output directories among the arguments are therefore taken
    as further --replay directories, in the order given."""
    if not replay:
        return args, None
    extra = [a for a in args if is_replay_dir(a)]
    return [a for a in args if not is_replay_dir(a)], replay + extra


def parse_columns(text: str) -> tuple[int, int, int]:
    """``--track-columns T,E,N`` (1-based)."""
    try:
        cols = tuple(int(x) for x in text.split(","))
    except ValueError:
        cols = ()
    if len(cols) != 3 or min(cols) < 1:
        raise InputError(f"--track-columns must be three 1-based column numbers T,E,N, got '{text}'")
    return cols  # type: ignore[return-value]


def damaged_data_warnings(report: dict) -> list[str]:
    """One line per run whose bag had undecodable messages or malformed fixes (left out of the metrics)."""
    out = []
    seen = set()
    for run in report["runs"]:
        bad_fixes, failures = run["fixes"]["rejected_other"], run["decode_failures"]
        if run["bag"] in seen:
            continue
        seen.add(run["bag"])
        if bad_fixes or failures:
            out.append(f"{run['bag']}: left out {failures} undecodable messages and {bad_fixes} fixes with "
                       "non-finite coordinates or duplicated stamps")
    return out
