"""How much the commands say on stderr: ``--quiet`` (errors only), default, ``--verbose``.

Set once per command by the CLI (rowbag.cli adds both flags to every command); read by the
progress display and the stderr log handler.
"""

from __future__ import annotations

import logging

QUIET, NORMAL, VERBOSE = -1, 0, 1
_level = NORMAL


def set_level(level: int) -> None:
    global _level
    _level = level
    logging.getLogger("rowbag").setLevel(logging.DEBUG if level >= VERBOSE else logging.NOTSET)


def level() -> int:
    return _level


def log_threshold() -> int:
    """Lowest logging level shown on stderr."""
    return {QUIET: logging.ERROR, NORMAL: logging.WARNING}.get(_level, logging.INFO)
