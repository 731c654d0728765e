"""``rowbag evaluate``: thesis metrics from the GPS track against a geo-referenced row."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rowbag.config import load_config
from rowbag.errors import InputError


def register(app: typer.Typer) -> None:
    @app.command("evaluate")
    def evaluate_cmd(
        bags: list[Path] = typer.Argument(..., help="One or more bags (MCAP, ROS 2 or ROS 1) of runs along the same row."),
        out: Path = typer.Option(..., "--out", "-o", help="Output directory (report.json, report.md, *.png)."),
        utm_row: Optional[str] = typer.Option(None, "--utm-row", help="Row centre line start and end in UTM: E1,N1,E2,N2 (m)."),
        row_latlon: Optional[str] = typer.Option(None, "--row-latlon", help="Row centre line in WGS84: lat1,lon1,lat2,lon2."),
        row_file: Optional[Path] = typer.Option(None, "--row-file", help="GeoJSON with the row as a LineString or two Points."),
        utm_zone: Optional[str] = typer.Option(None, "--utm-zone", help="UTM zone such as 32N (default: zone of the first fix)."),
        lane: Optional[str] = typer.Option(None, "--lane", help="Desired path: center | right | left (default from config)."),
        row_width: Optional[float] = typer.Option(None, "--row-width", help="Row width (m) for the right/left lane."),
        replay: Optional[list[Path]] = typer.Option(None, "--replay", help="A replay output dir per bag: adds commanded-vs-actual statistics."),
        config: Optional[Path] = typer.Option(None, "--config", "-c", help="YAML configuration file."),
        gps_topic: Optional[str] = typer.Option(None, "--gps-topic", help="NavSatFix topic (default: auto-detect)."),
        odom_topic: Optional[str] = typer.Option(None, "--odom-topic", help="Odometry topic (default: auto-detect)."),
        no_plots: bool = typer.Option(False, "--no-plots", help="Skip the PNG plots."),
    ) -> None:
        """Clearance time, v_avg, heading, ω std, MAE and MSE (thesis 6.2) of each bag's GPS track."""
        from rowbag.evaluate import RowSpec, evaluate_bags, report_markdown
        from rowbag.geo import UtmZone

        cfg = load_config(config)
        ev = {}
        if lane is not None:
            ev["lane"] = lane
        if row_width is not None:
            if row_width <= 0:
                raise InputError(f"--row-width must be > 0, got {row_width}")
            ev["row_width"] = row_width
        topics = {k: v for k, v in (("gps", gps_topic), ("odom", odom_topic)) if v}
        cfg = cfg.replace(evaluate=ev, topics=topics) if (ev or topics) else cfg
        for b in bags:
            if not b.exists():
                raise InputError(f"bag not found: {b}")
        spec = RowSpec(utm_row=utm_row, row_latlon=row_latlon, geojson=row_file)
        zone = UtmZone.parse(utm_zone) if utm_zone else None
        report = evaluate_bags(list(bags), spec, cfg, out, zone, list(replay) if replay else None, plots=not no_plots)
        typer.echo(report_markdown(report), nl=False)
        typer.echo(f"wrote {out / 'report.json'}, {out / 'report.md'}", err=True)
