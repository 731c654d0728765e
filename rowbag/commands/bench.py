"""``rowbag bench``: the thesis' closed-loop experiments (tables 6.5-6.8) against a peer baseline."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rowbag.commands.options import ConfigOption
from rowbag.config import load_config
from rowbag.errors import InputError


def register(app: typer.Typer) -> None:
    @app.command("bench")
    def bench_cmd(
        output: Path = typer.Option(..., "--out", "--output", "-o", help="Output directory (bench.json, bench.md, runs/)."),
        reduced: bool = typer.Option(False, "--reduced", help="One seed per cell and short rows (the test-suite matrix)."),
        seeds: int = typer.Option(5, "--seeds", min=1, help="Seeds per cell of the full matrix."),
        jobs: int = typer.Option(1, "--jobs", "-j", min=1, help="Parallel simulation processes."),
        row_length: Optional[float] = typer.Option(None, "--row-length", help="Row length in metres (default 20, reduced 6)."),
        worlds: str = typer.Option("straight,curved,pergola,riseholme,orchard,real_like", "--worlds", help="Comma-separated worlds (orchard: bare trees; real_like: the straight vineyard set towards real canopy scans)."),
        controllers: str = typer.Option("nmpc,segmin", "--controllers", help="Comma-separated: nmpc, segmin."),
        lanes: str = typer.Option("center,right", "--lanes", help="Comma-separated lanes: center, right."),
        sensors: Optional[str] = typer.Option(None, "--sensors", help="Comma-separated sensors: vlp16, os1, d435, d455 (default all; --reduced: all but os1)."),
        vines: Optional[Path] = typer.Option(None, "--vines", help="Vine-position CSV for the riseholme world (skipped without it)."),
        targets: bool = typer.Option(True, "--targets/--no-targets", help="Also run the fruit-box approach rows."),
        keep_logs: bool = typer.Option(False, "--keep-logs", help="Keep every run's MCAP and truth sidecar."),
        config: ConfigOption = None,
    ) -> None:
        """Closed-loop runs of the thesis' controller and the SegMin baseline; tables in the thesis' format (6.5-6.8). Exits 1 when a check fails."""
        from rowbag import bench

        cfg = load_config(config)
        world_list = _choices(worlds, bench.ALL_WORLDS, "--worlds")
        ctrl_list = _choices(controllers, bench.CONTROLLERS, "--controllers")
        lane_list = _choices(lanes, bench.LANES, "--lanes")
        sensor_list = _choices(sensors, bench.SENSORS, "--sensors") if sensors is not None else None
        if "riseholme" in world_list and vines is None:
            typer.echo("rowbag bench: riseholme skipped (no --vines CSV given)", err=True)
            world_list = [w for w in world_list if w != "riseholme"]
        if vines is not None and not vines.is_file():
            raise InputError(f"vines CSV not found: {vines}")
        length = row_length if row_length is not None else (bench.REDUCED_ROW_LENGTH if reduced else bench.FULL_ROW_LENGTH)
        cases = bench.build_matrix(seeds=seeds, row_length=length, reduced=reduced, worlds=world_list,
                                   controllers=ctrl_list, target_runs=targets, lanes=lane_list, sensors=sensor_list)
        report = bench.run_bench(cases, output, cfg, jobs=jobs, vines_csv=vines, keep_logs=keep_logs, progress=True)
        typer.echo(report["markdown"], nl=False)
        typer.echo(f"wrote {output / 'bench.json'} and {output / 'bench.md'}")
        failed = bench.failed_checks(report["checks"])
        if failed:
            typer.echo(f"rowbag bench: {len(failed)} of {len(report['checks'])} checks failed", err=True)
            raise typer.Exit(1)


def _choices(text: str, allowed: tuple[str, ...], flag: str) -> list[str]:
    items = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in items if s not in allowed]
    if bad or not items:
        raise InputError(f"{flag}: unknown '{bad[0] if bad else text}' (choose from {', '.join(allowed)})")
    return items
