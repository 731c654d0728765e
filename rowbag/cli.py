"""The ``rowbag`` command line: a thin layer over the stages.

Each command lives in ``rowbag/commands/<name>.py`` and registers itself on the Typer app; shared
options are in ``rowbag/commands/options.py``. This module assembles the commands and, in
``RowbagGroup``, turns rowbag's exceptions into one ``rowbag: error: ...`` line on stderr and an
exit code (0 ok, 1 failure, 2 usage / input problem) — for ``python -m rowbag`` and Typer's
CliRunner alike. Counted warnings (``rowbag.io.warn``) go to stderr as ``rowbag: warning: ...``.
Set ``ROWBAG_DEBUG=1`` for full tracebacks.
"""

from __future__ import annotations

import _thread
import copy
import importlib
import logging
import os
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any

import typer
from typer._click.exceptions import ClickException, NoArgsIsHelpError, UsageError  # typer vendors click; no public alias
from typer.core import TyperGroup
from typer.exceptions import TyperException

from rowbag import __version__, verbosity
from rowbag.errors import RowbagError

COMMANDS = ["info", "replay", "evaluate", "viz", "regress", "simulate", "bench", "config"]  # order shown in --help


def error(message: str) -> None:
    """Print a one-line error on stderr."""
    typer.echo(f"rowbag: error: {message}", err=True)


def first_line(text: str) -> str:
    """The first non-empty line of ``text`` (errors are one line)."""
    lines = text.strip().splitlines()
    return lines[0] if lines else ""


class _StderrHandler(logging.Handler):
    """Log records as lines on the *current* stderr (CliRunner swaps it per invocation), from
    the level ``--quiet`` / ``--verbose`` chose."""

    def emit(self, record: logging.LogRecord) -> None:
        if record.levelno >= verbosity.log_threshold():
            typer.echo(self.format(record), err=True)


def _set_quiet(value: bool) -> bool:
    if value:
        verbosity.set_level(verbosity.QUIET)
    return value


def _set_verbose(value: bool) -> bool:
    if value and verbosity.level() != verbosity.QUIET:
        verbosity.set_level(verbosity.VERBOSE)
    return value


_template = typer.Typer(add_completion=False)


@_template.command()
def _verbosity_flags(
    quiet: bool = typer.Option(False, "--quiet", "-q", callback=_set_quiet, help="Errors only on stderr (no progress, no warnings)."),
    verbose: bool = typer.Option(False, "--verbose", "-v", callback=_set_verbose, help="Also every bag's line and informational messages."),
) -> None:
    """Template of the flags every command gets (RowbagGroup)."""


VERBOSITY_PARAMS = [p for p in typer.main.get_command(_template).params if p.name in ("quiet", "verbose")]


class Interrupts:
    """Ctrl-C in every command: KeyboardInterrupt (→ one 'interrupted' line, exit 130), raised
    again every ``RETRY_S`` until it gets through. casadi catches a KeyboardInterrupt raised
    during a solve and carries on, so a single one was lost in a closed-loop run (simulate,
    bench); replay and viz defer it to frame boundaries (rowbag.replay.FrameBoundaryInterrupts,
    which takes over from this handler while it runs)."""

    RETRY_S = 0.25

    def __init__(self) -> None:
        self._previous: Any = None
        self._done = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum: int, frame: Any) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._retry, daemon=True)
            self._thread.start()
        raise KeyboardInterrupt

    _handler.rowbag_default = True  # type: ignore[attr-defined] # FrameBoundaryInterrupts may replace it

    def _retry(self) -> None:
        while not self._done.wait(self.RETRY_S):
            _thread.interrupt_main()

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join()
        if self._previous is not None:
            signal.signal(signal.SIGINT, lambda signum, frame: None)  # a retry still pending lands here
            signal.signal(signal.SIGINT, self._previous)


class RowbagGroup(TyperGroup):
    """The command group; running a command maps exceptions to one line and an exit code.
    Every command gets ``--quiet`` / ``--verbose`` (rowbag.verbosity) unless it declares its own."""

    def __init__(self, **attrs: Any) -> None:
        super().__init__(**attrs)
        for command in self.commands.values():
            taken = {opt for p in command.params for opt in getattr(p, "opts", [])}
            for param in VERBOSITY_PARAMS:
                if not taken & set(param.opts):
                    flag = copy.copy(param)
                    flag.expose_value = False  # the command function does not take it
                    command.params.append(flag)

    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        """Typer's main, but a usage error is one ``rowbag: error:`` line (plus a hint), exit 2."""
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except NoArgsIsHelpError as exc:
            exc.show()
            sys.exit(exc.exit_code)
        except ClickException as exc:
            hint = f" (see '{exc.ctx.command_path} -h')" if isinstance(exc, UsageError) and exc.ctx else ""
            error(first_line(exc.format_message()) + hint)
            sys.exit(exc.exit_code)
        except typer.Abort:
            error("aborted")
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)

    def invoke(self, ctx: Any) -> Any:
        debug = bool(os.environ.get("ROWBAG_DEBUG"))
        verbosity.set_level(verbosity.NORMAL)
        log = logging.getLogger("rowbag")
        handler = _StderrHandler(logging.NOTSET)
        log.addHandler(handler)
        try:
            with Interrupts():
                return super().invoke(ctx)
        except (typer.Exit, typer.Abort, TyperException):  # usage errors: main() prints them, exit 2
            raise
        except RowbagError as exc:
            if debug:
                raise
            error(first_line(str(exc)) or type(exc).__name__)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            error("interrupted")
            raise typer.Exit(130) from None
        except OSError as exc:  # e.g. an unwritable output directory: not a bug, not bad bag input
            if debug:
                raise
            error(first_line(f"{exc.strerror or exc}" + (f": {exc.filename}" if exc.filename else "")))
            raise typer.Exit(1) from None
        except Exception as exc:  # noqa: BLE001 - the CLI never shows a traceback
            if debug:
                raise
            error(first_line(f"internal error: {type(exc).__name__}: {exc}") + " (set ROWBAG_DEBUG=1 for a traceback)")
            raise typer.Exit(1) from None
        finally:
            log.removeHandler(handler)


app = typer.Typer(
    name="rowbag",
    cls=RowbagGroup,
    help="Offline open-loop replay of GPS-free vineyard row navigation on MCAP / ROS 2 / ROS 1 field logs.",
    epilog="Exit codes: 0 ok, 1 failure, 2 usage or input error. ROWBAG_DEBUG=1 shows tracebacks.",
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
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """rowbag — replay, evaluate and visualise vineyard row navigation on field logs."""


for _name in COMMANDS:
    importlib.import_module(f"rowbag.commands.{_name}").register(app)


def main() -> None:
    """Entry point of the ``rowbag`` script and ``python -m rowbag``."""
    app(prog_name="rowbag")


if __name__ == "__main__":  # pragma: no cover
    main()
