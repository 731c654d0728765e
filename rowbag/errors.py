"""Exceptions that the CLI turns into one-line messages and exit codes.

Exit codes: 0 ok, 1 failure (a processing step failed), 2 usage / input problem.
"""

from __future__ import annotations


class RowbagError(Exception):
    """Base class; ``exit_code`` is what the CLI returns."""

    exit_code = 1


class InputError(RowbagError):
    """Bad or unusable input: missing file, not a bag, corrupt data, missing topic, bad option."""

    exit_code = 2


class ConfigError(InputError):
    """Invalid configuration file or value."""


class ProcessingError(RowbagError):
    """A processing step failed in a way that leaves no usable result."""

    exit_code = 1
