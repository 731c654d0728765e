"""``rowbag info BAG``: format, duration, topics with type/count/rate/role, GPS fix quality."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import typer

from rowbag.commands.options import (
    CameraInfoTopicOption,
    CloudTopicOption,
    CmdVelTopicOption,
    ConfigOption,
    DepthTopicOption,
    GpsTopicOption,
    OdomTopicOption,
    RgbTopicOption,
    apply_topic_overrides,
)
from rowbag.config import load_config
from rowbag.errors import InputError
from rowbag.io.decode import navsatfix_to_fix
from rowbag.io.reader import Bag, open_bag
from rowbag.io.roles import ROLE_NAMES, Roles, detect_roles, require

GPS_STATUS = {-1: "no_fix", 0: "fix", 1: "sbas_fix", 2: "gbas_fix"}


def gps_summary(bag: Bag, topic: str | None) -> dict[str, Any] | None:
    """Fix-quality summary of a NavSatFix topic: counts per status and the fractions with a fix.
    Unreadable fixes and fixes claiming a fix at a non-finite position are skipped and counted."""
    if topic is None:
        return None
    counts = {name: 0 for name in GPS_STATUS.values()}
    decoded = 0
    for m in bag.messages([topic]):
        try:
            fix = navsatfix_to_fix(m.msg)
        except (ValueError, AttributeError) as exc:
            bag.warnings.warn(f"decode:{topic}", f"{topic}: a NavSatFix could not be read ({exc}); skipped")
            continue
        if fix.status >= 0 and not (math.isfinite(fix.latitude) and math.isfinite(fix.longitude)):
            bag.warnings.warn(f"position:{topic}", f"{topic}: a NavSatFix with a fix status has a non-finite "
                              "latitude/longitude; skipped")
            continue
        decoded += 1
        counts[GPS_STATUS.get(fix.status, "no_fix" if fix.status < 0 else "gbas_fix")] += 1
    with_fix = decoded - counts["no_fix"]
    return {
        "topic": topic,
        "messages": bag.topics[topic].count,
        "decoded": decoded,
        "status_counts": counts,
        "fix_fraction": with_fix / decoded if decoded else 0.0,
        "rtk_fraction": counts["gbas_fix"] / decoded if decoded else 0.0,
    }


def bag_info(bag: Bag, roles: Roles) -> dict[str, Any]:
    """The ``rowbag info --json`` document (schemas/info.schema.json)."""
    gps = gps_summary(bag, roles.gps)
    return {
        "path": str(bag.path),
        "format": bag.format,
        "start_time": bag.start_time,
        "end_time": bag.end_time,
        "duration_s": bag.duration,
        "message_count": bag.message_count,
        "truncated": bag.truncated,
        "integrity": bag.integrity,
        "topics": [
            {"name": t.name, "type": t.msgtype, "count": t.count, "rate_hz": round(t.rate_hz, 6),
             "role": roles.role_of(t.name), "known": t.known}
            for t in bag.topics.values()
        ],
        "roles": roles.as_dict(),
        "role_notes": list(roles.notes),
        "gps": gps,
        "warnings": bag.warnings.summary(),
    }


def _print_table(info: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    if not console.is_terminal:  # piped / captured: don't fold topic names at 80 columns
        console = Console(width=200)
    console.print(f"[bold]{info['path']}[/bold]  {info['format']}  {info['duration_s']:.2f} s  "
                  f"{info['message_count']} messages" + ("  [yellow](truncated)[/yellow]" if info["truncated"] else ""))
    integrity = info["integrity"]
    colour = {"all": "green", "partial": "yellow", "none": "yellow"}[integrity["checksums"]]
    console.print(f"[{colour}]integrity:[/{colour}] {integrity['note']}")
    table = Table(show_header=True, header_style="bold")
    table.add_column("topic", overflow="fold")
    table.add_column("type", overflow="fold")  # shown without "/msg/" to save width
    table.add_column("count", justify="right", no_wrap=True)
    table.add_column("rate Hz", justify="right", no_wrap=True)
    table.add_column("role", no_wrap=True)
    for t in info["topics"]:
        table.add_row(t["name"], t["type"].replace("/msg/", "/") + ("" if t["known"] else " [red](unknown)[/red]"),
                      str(t["count"]), f"{t['rate_hz']:.2f}", t["role"] or "")
    console.print(table)
    for note in info["role_notes"]:
        console.print(f"[dim]roles: {note}[/dim]")
    gps = info["gps"]
    if gps:
        c = gps["status_counts"]
        console.print(f"GPS {gps['topic']}: {gps['fix_fraction']:.1%} with fix, {gps['rtk_fraction']:.1%} RTK "
                      f"(no fix {c['no_fix']}, fix {c['fix']}, SBAS {c['sbas_fix']}, GBAS/RTK {c['gbas_fix']})")
    if info["warnings"]:
        console.print("[yellow]warnings:[/yellow] " + ", ".join(f"{w['key']} {w['count']}" for w in info["warnings"]))


def register(app: typer.Typer) -> None:
    @app.command("info")
    def info_cmd(
        bag_path: Path = typer.Argument(..., metavar="BAG", help="MCAP file, ROS 1 .bag or ROS 2 bag directory."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON (schemas/info.schema.json)."),
        config: ConfigOption = None,
        require_roles: list[str] = typer.Option([], "--require", help="Fail (exit 2) unless the bag has a topic of this role; repeatable."),
        cloud_topic: CloudTopicOption = None,
        rgb_topic: RgbTopicOption = None,
        depth_topic: DepthTopicOption = None,
        camera_info_topic: CameraInfoTopicOption = None,
        gps_topic: GpsTopicOption = None,
        odom_topic: OdomTopicOption = None,
        cmd_vel_topic: CmdVelTopicOption = None,
    ) -> None:
        """Show a bag's format, duration, topics (type, count, rate, detected role) and GPS fix quality."""
        for role in require_roles:
            if role not in ROLE_NAMES:
                raise InputError(f"--require {role}: unknown role; roles are {', '.join(ROLE_NAMES)}")
        overrides = apply_topic_overrides(load_config(config), cloud=cloud_topic, rgb=rgb_topic, depth=depth_topic,
                                          camera_info=camera_info_topic, gps=gps_topic, odom=odom_topic,
                                          cmd_vel=cmd_vel_topic).topics
        with open_bag(bag_path) as bag:
            roles = detect_roles(bag.topics, overrides)
            for role in require_roles:
                require(roles, role, bag)
            info = bag_info(bag, roles)
        if as_json:
            typer.echo(json.dumps(info, indent=2))
        else:
            _print_table(info)
