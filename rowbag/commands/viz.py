"""``rowbag viz``: a Rerun recording of the replay."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rowbag.config import load_config


def register(app: typer.Typer) -> None:
    @app.command("viz")
    def viz_cmd(
        bag: Path = typer.Argument(..., help="Bag (MCAP, ROS 2, ROS 1)."),
        out: Optional[Path] = typer.Option(None, "--out", "-o", help="Rerun recording to write (FILE.rrd)."),
        spawn: bool = typer.Option(False, "--spawn", help="Also stream to a newly started Rerun viewer."),
        config: Optional[Path] = typer.Option(None, "--config", "-c", help="YAML configuration file."),
        start: Optional[float] = typer.Option(None, "--start", help="Seconds from the bag start."),
        end: Optional[float] = typer.Option(None, "--end", help="Seconds from the bag start."),
        cloud_topic: Optional[str] = typer.Option(None, "--cloud-topic", help="PointCloud2 topic."),
        odom_topic: Optional[str] = typer.Option(None, "--odom-topic", help="Odometry topic."),
        gps_topic: Optional[str] = typer.Option(None, "--gps-topic", help="NavSatFix topic."),
    ) -> None:
        """Points, occupancy grid, rows, lanes, obstacles, NMPC path, targets, GPS and v/ω plots in Rerun."""
        from rowbag.commands.replay import check_range, with_topic_overrides
        from rowbag.errors import InputError
        from rowbag.viz import viz_bag

        check_range(start, end)
        if not bag.exists():
            raise InputError(f"bag not found: {bag}")
        cfg = with_topic_overrides(load_config(config), cloud=cloud_topic, odom=odom_topic, gps=gps_topic)
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
        n = viz_bag(bag, out, cfg, start=start, end=end, spawn=spawn)
        typer.echo(f"{bag.name}: {n} frames" + (f" → {out}" if out else ""), err=True)
