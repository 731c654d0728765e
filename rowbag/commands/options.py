"""Command-line options shared by several commands, and how they are applied.

Each option is an ``Annotated`` type, so a command declares ``config: ConfigOption = None`` and
every command spells a flag, its short form and its help text the same way. Topic overrides from
flags go through ``apply_topic_overrides`` (they win over the config file's ``topics`` section,
which wins over auto-detection), the time window through ``check_time_range``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from rowbag.config import Config
from rowbag.errors import InputError

ConfigOption = Annotated[Optional[Path], typer.Option(
    "--config", "-c", help="YAML file overlaid on the defaults (any subset of 'rowbag config' output).")]
StartOption = Annotated[Optional[float], typer.Option(
    "--start", help="Window start, seconds from the bag start (default: 0).")]
EndOption = Annotated[Optional[float], typer.Option(
    "--end", help="Window end, seconds from the bag start (default: the bag end).")]
JobsOption = Annotated[int, typer.Option(
    "--jobs", "-j", min=0, help="Parallel processes for several bags (0 = CPU count).")]

_DETECT = " (default: auto-detect)."
CloudTopicOption = Annotated[Optional[str], typer.Option("--cloud-topic", help="PointCloud2 topic" + _DETECT)]
RgbTopicOption = Annotated[Optional[str], typer.Option("--rgb-topic", help="Colour image topic" + _DETECT)]
DepthTopicOption = Annotated[Optional[str], typer.Option("--depth-topic", help="Depth image topic" + _DETECT)]
CameraInfoTopicOption = Annotated[Optional[str], typer.Option("--camera-info-topic", help="CameraInfo topic" + _DETECT)]
GpsTopicOption = Annotated[Optional[str], typer.Option("--gps-topic", help="NavSatFix topic" + _DETECT)]
OdomTopicOption = Annotated[Optional[str], typer.Option("--odom-topic", help="Odometry topic" + _DETECT)]
CmdVelTopicOption = Annotated[Optional[str], typer.Option(
    "--cmd-vel-topic", help="Recorded velocity command topic" + _DETECT)]


def apply_topic_overrides(cfg: Config, **topics: Optional[str]) -> Config:
    """``cfg`` with its ``topics`` section overridden by the flags that were given (non-empty),
    e.g. ``apply_topic_overrides(cfg, cloud="/points", gps=None)``; role names as in TopicsConfig."""
    given = {role: topic for role, topic in topics.items() if topic}
    return cfg.replace(topics=given) if given else cfg


def check_time_range(start: Optional[float], end: Optional[float]) -> None:
    """InputError unless 0 <= --start < --end (either may be absent)."""
    for flag, value in (("--start", start), ("--end", end)):
        if value is not None and not value >= 0:  # also rejects NaN
            raise InputError(f"{flag} must be >= 0 s from the bag start, got {value:g}")
        if value is not None and not math.isfinite(value):
            raise InputError(f"{flag} must be a finite number of seconds, got {value:g} (leave it out for the bag's end)")
    if start is not None and end is not None and end <= start:
        raise InputError(f"--end ({end:g} s) must be after --start ({start:g} s)")

ExecutorOption = Annotated[Optional[str], typer.Option(
    "--executor", metavar="local|ray",
    help="Where the bags run: local processes, or one Ray task per bag (config executor.kind; default local).")]
RayAddressOption = Annotated[Optional[str], typer.Option(
    "--ray-address", metavar="ADDRESS",
    help="With --executor ray: join this cluster (HOST:6379, see 'ray start --head'); default: a local Ray instance.")]
ForceOption = Annotated[bool, typer.Option(
    "--force", help="Redo bags whose outputs are complete and made from the same bag content and config hash.")]


def executor_settings(cfg: Config, executor: Optional[str], ray_address: Optional[str], jobs: int) -> Any:
    """The run's rowbag.fleet.executor.ExecutorSettings: config ``executor`` with the flags' overrides."""
    from rowbag.fleet.executor import ExecutorSettings

    return ExecutorSettings.from_config(cfg.executor, kind=executor, ray_address=ray_address, jobs=jobs)
