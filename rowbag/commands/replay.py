"""``rowbag replay``: open-loop replay of row detection → NMPC → mission on recorded bags."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rowbag.config import Config, load_config
from rowbag.errors import InputError, ProcessingError


def with_topic_overrides(cfg: Config, **topics: Optional[str]) -> Config:
    """``cfg`` with the given (non-empty) topic overrides."""
    given = {k: v for k, v in topics.items() if v}
    return cfg.replace(topics=given) if given else cfg


def check_range(start: Optional[float], end: Optional[float]) -> None:
    if start is not None and start < 0:
        raise InputError(f"--start must be >= 0 s, got {start}")
    if start is not None and end is not None and end <= start:
        raise InputError(f"--end ({end}) must be after --start ({start})")


def register(app: typer.Typer) -> None:
    @app.command("replay")
    def replay_cmd(
        bags: list[Path] = typer.Argument(..., help="Bags (MCAP, ROS 2, ROS 1) or directories of bags."),
        out: Path = typer.Option(..., "--out", "-o", help="Output directory (one sub-directory per bag when several)."),
        config: Optional[Path] = typer.Option(None, "--config", "-c", help="YAML configuration file."),
        start: Optional[float] = typer.Option(None, "--start", help="Seconds from the bag start."),
        end: Optional[float] = typer.Option(None, "--end", help="Seconds from the bag start."),
        jobs: int = typer.Option(0, "--jobs", "-j", help="Parallel processes for several bags (0 = CPU count)."),
        cloud_topic: Optional[str] = typer.Option(None, "--cloud-topic", help="PointCloud2 topic."),
        depth_topic: Optional[str] = typer.Option(None, "--depth-topic", help="Depth image topic."),
        rgb_topic: Optional[str] = typer.Option(None, "--rgb-topic", help="Colour image topic."),
        camera_info_topic: Optional[str] = typer.Option(None, "--camera-info-topic", help="CameraInfo topic."),
        odom_topic: Optional[str] = typer.Option(None, "--odom-topic", help="Odometry topic."),
        cmd_vel_topic: Optional[str] = typer.Option(None, "--cmd-vel-topic", help="Recorded velocity command topic."),
        gps_topic: Optional[str] = typer.Option(None, "--gps-topic", help="NavSatFix topic."),
        no_mcap: bool = typer.Option(False, "--no-mcap", help="Do not write replay.mcap."),
        no_timings: bool = typer.Option(False, "--no-timings", help="Leave frames.csv timing columns empty (byte-identical files)."),
    ) -> None:
        """Replay bags in open loop: frames.csv, events.jsonl, summary.json, replay.mcap."""
        from rowbag.replay import collect_bags, replay_bag, replay_many

        check_range(start, end)
        cfg = with_topic_overrides(load_config(config), cloud=cloud_topic, depth=depth_topic, rgb=rgb_topic,
                                   camera_info=camera_info_topic, odom=odom_topic, cmd_vel=cmd_vel_topic, gps=gps_topic)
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
    ok = s.get("row_status", {}).get("ok", 0)
    rt = (s.get("timing") or {}).get("realtime_factor")
    speed = f", {rt:.1f}x real time" if rt else ""
    return f"{name}: {s.get('frames', 0)} frames ({ok} with both rows){speed}"
