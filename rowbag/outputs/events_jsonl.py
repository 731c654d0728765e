"""``events.jsonl``: one mission event per line, in stamp order of occurrence."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return _plain(x.item())
    if isinstance(x, float):
        return round(x, 6) if math.isfinite(x) else None
    if hasattr(x, "value") and isinstance(getattr(x, "value"), str):
        return x.value
    return x


def event_record(event: Any, t0: float) -> dict[str, Any]:
    return {"t": round(float(event.stamp - t0), 6), "stamp": round(float(event.stamp), 6),
            "kind": str(event.kind), "data": _plain(dict(event.data))}


class EventsJsonlWriter:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = open(self.path, "w")  # noqa: SIM115 - closed in close()
        self.kinds: dict[str, int] = {}

    def write(self, event: Any, t0: float) -> None:
        rec = event_record(event, t0)
        self._file.write(json.dumps(rec, sort_keys=True, separators=(",", ":")) + "\n")
        self.kinds[rec["kind"]] = self.kinds.get(rec["kind"], 0) + 1

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> EventsJsonlWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
