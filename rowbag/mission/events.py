"""Mission event log: every transition of the mission, time-stamped (thesis 5.4)."""

from __future__ import annotations

from rowbag.types import MissionEvent

EVENT_KINDS = frozenset(
    {
        "start",
        "target_detected",
        "target_reached",
        "target_skipped",
        "pause_start",
        "pause_end",
        "fallback_start",
        "fallback_end",
        "blocked",
        "end_of_row",
        "cancel",
        "failure",
    }
)


class EventLog:
    """Append-only list of MissionEvent; ``drain()`` returns the events added since the last call."""

    def __init__(self) -> None:
        self.events: list[MissionEvent] = []
        self._drained = 0

    def emit(self, stamp: float, kind: str, **data: object) -> MissionEvent:
        if kind not in EVENT_KINDS:
            raise ValueError(f"unknown mission event kind '{kind}'")
        event = MissionEvent(stamp=float(stamp), kind=kind, data=dict(sorted(data.items())))
        self.events.append(event)
        return event

    def drain(self) -> list[MissionEvent]:
        new = self.events[self._drained :]
        self._drained = len(self.events)
        return new

    def of_kind(self, kind: str) -> list[MissionEvent]:
        return [e for e in self.events if e.kind == kind]
