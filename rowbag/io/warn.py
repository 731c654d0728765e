"""Counted warnings: each kind is logged once, then only counted."""

from __future__ import annotations

import logging

log = logging.getLogger("rowbag")


class WarningCounter:
    """``warn(key, message)`` logs the first message of each ``key`` and counts every call."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self.first: dict[str, str] = {}

    def warn(self, key: str, message: str) -> None:
        if key not in self.counts:
            self.counts[key] = 0
            self.first[key] = message
            log.warning("rowbag: warning: %s", message)
        self.counts[key] += 1

    def summary(self) -> list[dict]:
        """[{"key", "count", "message"}] sorted by key (for JSON reports)."""
        return [{"key": k, "count": self.counts[k], "message": self.first[k]} for k in sorted(self.counts)]

    def __bool__(self) -> bool:
        return bool(self.counts)
