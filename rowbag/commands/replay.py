"""``rowbag replay``: open-loop replay of row detection → NMPC → mission on recorded bags."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rowbag.commands.options import (
    CameraInfoTopicOption,
    CloudTopicOption,
    CmdVelTopicOption,
    ConfigOption,
    DepthTopicOption,
    EndOption,
    GpsTopicOption,
    JobsOption,
    OdomTopicOption,
    RgbTopicOption,
    StartOption,
    apply_topic_overrides,
    check_time_range,
)
from rowbag.config import load_config
from rowbag.errors import ProcessingError


def register(app: typer.Typer) -> None:
    @app.command("replay")
    def replay_cmd(
        bags: list[Path] = typer.Argument(..., metavar="BAG", help="MCAP files, ROS 1 .bag files, ROS 2 bag directories, or directories of bags."),
        out: Path = typer.Option(..., "--out", "-o", help="Output directory (one sub-directory per bag when several)."),
        config: ConfigOption = None,
        start: StartOption = None,
        end: EndOption = None,
        jobs: JobsOption = 0,
        cloud_topic: CloudTopicOption = None,
        depth_topic: DepthTopicOption = None,
        rgb_topic: RgbTopicOption = None,
        camera_info_topic: CameraInfoTopicOption = None,
        odom_topic: OdomTopicOption = None,
        cmd_vel_topic: CmdVelTopicOption = None,
        gps_topic: GpsTopicOption = None,
        no_mcap: bool = typer.Option(False, "--no-mcap", help="Do not write replay.mcap."),
        no_timings: bool = typer.Option(False, "--no-timings", help="Leave frames.csv timing columns empty (byte-identical files)."),
        pipeline: Optional[str] = typer.Option(None, "--pipeline", metavar="auto|on|off",
                                               help="Read and reduce clouds ahead in worker processes (replay.pipeline; outputs identical)."),
    ) -> None:
        """Replay bags in open loop (rows → NMPC → mission): frames.csv, events.jsonl, summary.json, replay.mcap."""
        from rowbag.replay import collect_bags, replay_bag, replay_many

        check_time_range(start, end)
        cfg = apply_topic_overrides(load_config(config), cloud=cloud_topic, depth=depth_topic, rgb=rgb_topic,
                                    camera_info=camera_info_topic, odom=odom_topic, cmd_vel=cmd_vel_topic, gps=gps_topic)
        if pipeline is not None:
            cfg = cfg.replace(replay={"pipeline": pipeline})  # validated like the YAML key
        paths = collect_bags(list(bags))
        if len(paths) == 1 and not any(b.is_dir() and not (b / "metadata.yaml").is_file() for b in bags):
            s = replay_bag(paths[0], out, cfg, start=start, end=end, timings=not no_timings, mcap=not no_mcap)
            typer.echo(summary_line(paths[0].name, s) + f" → {out}", err=True)
            return

        def done(path: str, s: dict | None, err: str | None) -> None:
            typer.echo(f"{Path(path).name}: error: {err}" if err else summary_line(Path(path).name, s or {}), err=True)

        results = replay_many(paths, out, cfg, jobs=jobs, start=start, end=end, timings=not no_timings,
                              mcap=not no_mcap, on_done=done)
        failed = [p for p, _, e in results if e]
        if failed:
            raise ProcessingError(f"{len(failed)} of {len(results)} bags failed: {', '.join(Path(p).name for p in failed)}")


def summary_line(name: str, s: dict) -> str:
    """'run.mcap: 120 frames (97 with both rows), 3.2x real time; warnings: truncated 1' for stderr."""
    ok = s.get("row_status", {}).get("ok", 0)
    rt = (s.get("timing") or {}).get("realtime_factor")
    speed = f", {rt:.1f}x real time" if rt else ""
    warnings = s.get("warnings") or {}
    counted = "; warnings: " + ", ".join(f"{k} {n}" for k, n in sorted(warnings.items())) if warnings else ""
    return f"{name}: {s.get('frames', 0)} frames ({ok} with both rows){speed}{counted}"
