"""Which time a message is put on: its header stamp, or its log time where the stamp cannot be trusted.

Rules, per topic in reading order (``StampGuard``). A header stamp is not trusted when it is

- zero (unset) or not finite,
- more than ``frames.max_stamp_offset`` seconds from the message's log time (another clock: sim
  time, a sensor that was never synchronised, a bag re-recorded later), or
- earlier than the time given to the previous message of the same topic (a clock running backwards);

such a message is put on its log time instead, with a counted warning naming the topic and the
reason. Trusted stamps are used as they are (they are what the sensor measured).
"""

from __future__ import annotations

import math
from collections.abc import Callable


class StampGuard:
    """``guard(topic, stamp, log_time)`` → the time to use (see the module rules)."""

    def __init__(self, max_offset: float, warn: Callable[[str, str], None]) -> None:
        self.max_offset = max_offset
        self.warn = warn
        self._last: dict[str, float] = {}

    def __call__(self, topic: str, stamp: float, log_time: float) -> float:
        last = self._last.get(topic, -math.inf)
        reason = None
        if not math.isfinite(stamp) or stamp == 0.0:
            reason = "header stamp is 0 (unset)" if stamp == 0.0 else "header stamp is not finite"
        elif abs(stamp - log_time) > self.max_offset:
            reason = f"header stamp is {stamp - log_time:+.3g} s from the log time (limit frames.max_stamp_offset {self.max_offset:g} s)"
        elif stamp < last:
            reason = f"header stamp runs backwards ({stamp - last:+.3g} s)"
        if reason is None:
            self._last[topic] = stamp
            return stamp
        self.warn(f"stamp:{topic}", f"{topic}: {reason}; such messages are put on their log time")
        self._last[topic] = max(last, log_time)
        return log_time
