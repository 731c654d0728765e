"""The ``rowbag`` command line: a thin layer over the stages.

Each command lives in ``rowbag/commands/<name>.py`` and registers itself on the Typer app; this
module only assembles them and turns rowbag's exceptions into one-line errors and exit codes
(0 ok, 1 failure, 2 usage / input problem). Set ``ROWBAG_DEBUG=1`` for full tracebacks.
"""

from __future__ import annotations

import importlib
import os
import sys

import typer

from rowbag import __version__
from rowbag.errors import RowbagError

COMMANDS = ["config", "evaluate", "info", "replay", "viz", "simulate", "regress", "bench"]

app = typer.Typer(
    name="rowbag",
    help="Offline open-loop replay of GPS-free vineyard row navigation on MCAP / ROS 2 / ROS 1 field logs.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"rowbag {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """rowbag — replay, evaluate and visualise vineyard row navigation on field logs."""


for _name in COMMANDS:
    importlib.import_module(f"rowbag.commands.{_name}").register(app)


def error(message: str) -> None:
    """Print a one-line error on stderr."""
    typer.echo(f"rowbag: error: {message}", err=True)


def main() -> None:
    try:
        app()
    except RowbagError as exc:
        if os.environ.get("ROWBAG_DEBUG"):
            raise
        error(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        error("interrupted")
        sys.exit(130)
    except Exception as exc:  # noqa: BLE001 - the CLI never shows a traceback
        if os.environ.get("ROWBAG_DEBUG"):
            raise
        error(f"internal error: {type(exc).__name__}: {exc}".splitlines()[0] + " (set ROWBAG_DEBUG=1 for a traceback)")
        sys.exit(1)


if __name__ == "__main__":  # pragma: no cover
    main()
