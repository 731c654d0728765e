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
    ExecutorOption,
    ForceOption,
    JobsOption,
    OdomTopicOption,
    RayAddressOption,
    RgbTopicOption,
    StartOption,
    apply_topic_overrides,
    check_time_range,
    executor_settings,
)
from rowbag import verbosity
from rowbag.config import load_config
from rowbag.errors import ProcessingError
from rowbag.fleet.tasks import bag_error


def register(app: typer.Typer) -> None:
    @app.command("replay")
    def replay_cmd(
        bags: list[Path] = typer.Argument(..., metavar="BAG", help="MCAP files, ROS 1 .bag files, ROS 2 bag directories, or directories searched recursively for bags."),
        out: Path = typer.Option(..., "--out", "-o", help="Output directory (one sub-directory per bag, by its path under the directory given, when several); runs.parquet / runs.csv."),
        config: ConfigOption = None,
        start: StartOption = None,
        end: EndOption = None,
        jobs: JobsOption = 0,
        executor: ExecutorOption = None,
        ray_address: RayAddressOption = None,
        force: ForceOption = False,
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
        """Replay bags in open loop (rows → NMPC → mission): frames.csv, events.jsonl, summary.json, replay.mcap.

        A bag whose outputs are complete and were made from the same bag content and config hash
        is skipped (--force redoes it); outputs appear only when complete.
        """
        from rowbag.fleet.progress import display_name
        from rowbag.fleet.run import replay_fleet, summary_line

        check_time_range(start, end)
        cfg = apply_topic_overrides(load_config(config), cloud=cloud_topic, depth=depth_topic, rgb=rgb_topic,
                                    camera_info=camera_info_topic, odom=odom_topic, cmd_vel=cmd_vel_topic, gps=gps_topic)
        if pipeline is not None:
            cfg = cfg.replace(replay={"pipeline": pipeline})  # validated like the YAML key
        settings = executor_settings(cfg, executor, ray_address, jobs)
        result = replay_fleet(list(bags), out, cfg, settings, start=start, end=end, timings=not no_timings,
                              mcap=not no_mcap, force=force)
        if result.single:
            row = result.rows[0]
            if row["status"] == "failed":
                raise bag_error(row)
            if verbosity.level() > verbosity.QUIET:
                what = ("skipped (complete, same bag content and config hash; --force redoes it)"
                        if row["status"] == "skipped" else summary_line(row["summary"]))
                typer.echo(f"{Path(row['path']).name}: {what} → {out}", err=True)
            return
        failed = result.failed
        if verbosity.level() > verbosity.QUIET:
            n = len(result.rows)
            skipped = sum(r["status"] == "skipped" for r in result.rows)
            typer.echo(f"{n - len(failed) - skipped} replayed, {skipped} skipped, {len(failed)} failed of {n} bags; "
                       f"table {result.tables[0] if result.tables else '-'}", err=True)
        if failed:
            names = ", ".join(display_name(r["name"], r["path"]) for r in failed)
            raise ProcessingError(f"{len(failed)} of {len(result.rows)} bags failed: {names}")

