"""``rowbag regress``: replay stored bags and compare with their expected summaries."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rowbag import verbosity
from rowbag.commands.options import ConfigOption, ExecutorOption, JobsOption, RayAddressOption, executor_settings
from rowbag.config import load_config
from rowbag.errors import ProcessingError


def register(app: typer.Typer) -> None:
    @app.command("regress")
    def regress_cmd(
        directory: Path = typer.Argument(..., metavar="DIR", help="Directory searched recursively for bags, each with BAG.expected.json next to it."),
        update: bool = typer.Option(False, "--update", help="Rewrite the expected files from this replay (keeps tolerances)."),
        create: bool = typer.Option(False, "--create", help="With --update: also create expectations for bags without one."),
        jobs: JobsOption = 0,
        out: Optional[Path] = typer.Option(None, "--out", "-o", help="Keep the replay outputs and runs.parquet / runs.csv here (default: a temporary dir)."),
        executor: ExecutorOption = None,
        ray_address: RayAddressOption = None,
        config: ConfigOption = None,
    ) -> None:
        """Replay every bag in DIR and compare it with its BAG.expected.json; exit 1 on a regression.

        A regression is a key figure beyond its tolerance, or a changed configuration hash.
        The bags replay with each expectation's own config file; --config only sets how they
        run (its executor section).
        """
        from rich.console import Console

        from rowbag.fleet.progress import FleetProgress
        from rowbag.fleet.run import describe_replay
        from rowbag.fleet.runs_table import write_runs_table
        from rowbag.regress import differences_table, expected_path, regress

        console = Console()
        if not console.is_terminal:  # CI logs: do not squeeze the table to 80 columns
            console = Console(width=200)
        settings = executor_settings(load_config(config), executor, ray_address, jobs)
        with FleetProgress(describe_replay, "regress") as progress:
            outcomes, skipped = regress(directory, update=update, create=create and update, out=out,
                                        settings=settings, progress=progress)
        if out is not None:
            write_runs_table([o.row for o in outcomes if o.row is not None], out)
        for b in skipped:
            if verbosity.level() > verbosity.QUIET:
                console.print(f"{b.name}: no {expected_path(b).name}, skipped")
        if update:
            for o in outcomes:
                console.print(f"{o.name}: {'ERROR ' + o.error if o.error else 'wrote ' + o.expected_file.name}")
        elif any(o.differences or o.error for o in outcomes):
            console.print(differences_table(outcomes))
        failed = [o for o in outcomes if o.failed]
        if not update:
            console.print(f"{len(outcomes) - len(failed)} of {len(outcomes)} bags match their expectations")
        if failed:
            raise ProcessingError(f"regression in {len(failed)} of {len(outcomes)} bags: {', '.join(o.name for o in failed)}")
