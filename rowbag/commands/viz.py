"""``rowbag viz``: a Rerun recording of the replay."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rowbag.commands.options import (
    CloudTopicOption,
    ConfigOption,
    EndOption,
    GpsTopicOption,
    OdomTopicOption,
    StartOption,
    apply_topic_overrides,
    check_time_range,
)
from rowbag.config import load_config
from rowbag.errors import InputError


def register(app: typer.Typer) -> None:
    @app.command("viz")
    def viz_cmd(
        bag: Path = typer.Argument(..., metavar="BAG", help="MCAP file, ROS 1 .bag or ROS 2 bag directory."),
        out: Optional[Path] = typer.Option(None, "--out", "-o", help="Rerun recording to write (FILE.rrd); give -o and/or --spawn."),
        spawn: bool = typer.Option(False, "--spawn", help="Also stream to a newly started Rerun viewer."),
        config: ConfigOption = None,
        start: StartOption = None,
        end: EndOption = None,
        cloud_topic: CloudTopicOption = None,
        odom_topic: OdomTopicOption = None,
        gps_topic: GpsTopicOption = None,
    ) -> None:
        """Replay a bag into Rerun: points, occupancy grid, rows, lanes, obstacles, NMPC path, targets, GPS, v/ω."""
        from rowbag.viz import viz_bag

        check_time_range(start, end)
        if not bag.exists():
            raise InputError(f"bag not found: {bag}")
        cfg = apply_topic_overrides(load_config(config), cloud=cloud_topic, odom=odom_topic, gps=gps_topic)
        if out is not None and out.is_dir():
            raise InputError(f"-o {out} is a directory; give the Rerun recording's file name (FILE.rrd)")
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
        n = viz_bag(bag, out, cfg, start=start, end=end, spawn=spawn)
        typer.echo(f"{bag.name}: {n} frames" + (f" → {out}" if out else ""), err=True)
