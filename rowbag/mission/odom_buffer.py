"""Time-indexed odometry buffer: the pose at any stamp, interpolated between bracketing messages.

The thesis' double stops (2/14 boxes) came from pairing an image with "the latest" pose instead of
the pose at the image's time stamp; this buffer gives the latter.
"""

from __future__ import annotations

import bisect
import math
from collections import deque

from rowbag.geometry import wrap_angle
from rowbag.types import Odometry, Pose2D


def interpolate_pose(p0: Pose2D, p1: Pose2D, f: float) -> Pose2D:
    """Linear interpolation of position, shortest-arc interpolation of yaw; f in [0, 1]."""
    dyaw = wrap_angle(p1.yaw - p0.yaw)
    return Pose2D(
        p0.x + f * (p1.x - p0.x), p0.y + f * (p1.y - p0.y), wrap_angle(p0.yaw + f * dyaw)
    )


def extrapolate_pose(odom: Odometry, dt: float) -> Pose2D:
    """Unicycle motion at the message's (v, w) for ``dt`` seconds (exact arc integration)."""
    p, v, w = odom.pose, odom.v, odom.w
    if abs(w) < 1e-9:
        return Pose2D(p.x + v * dt * math.cos(p.yaw), p.y + v * dt * math.sin(p.yaw), p.yaw)
    yaw1 = p.yaw + w * dt
    r = v / w
    return Pose2D(p.x + r * (math.sin(yaw1) - math.sin(p.yaw)), p.y - r * (math.cos(yaw1) - math.cos(p.yaw)), wrap_angle(yaw1))


class OdomBuffer:
    """The last ``maxlen`` odometry messages, kept sorted by stamp."""

    def __init__(self, maxlen: int = 2000) -> None:
        self._stamps: deque[float] = deque(maxlen=maxlen)
        self._msgs: deque[Odometry] = deque(maxlen=maxlen)

    def __len__(self) -> int:
        return len(self._msgs)

    def add(self, odom: Odometry) -> None:
        """Insert by stamp (out-of-order messages allowed); a duplicate stamp replaces; a full
        buffer drops its oldest message."""
        stamps, msgs = self._stamps, self._msgs
        i = len(stamps) if not stamps or odom.stamp > stamps[-1] else bisect.bisect_left(stamps, odom.stamp)
        if i < len(stamps) and stamps[i] == odom.stamp:
            msgs[i] = odom
            return
        if len(stamps) == stamps.maxlen:
            if i == 0:
                return  # older than everything a full buffer keeps
            stamps.popleft()
            msgs.popleft()
            i -= 1
        stamps.insert(i, odom.stamp)
        msgs.insert(i, odom)

    @property
    def latest(self) -> Odometry | None:
        return self._msgs[-1] if self._msgs else None

    def _around(self, stamp: float, max_gap: float) -> tuple[Odometry, Odometry | None, float] | None:
        """``(a, b, f)``: the messages bracketing ``stamp`` and its fraction from ``a`` to ``b``;
        ``(a, None, 0)`` for a message at ``stamp`` or an end message within ``max_gap``; None
        when the buffer is empty, the stamp is further than ``max_gap`` from the ends, or the
        bracketing messages are more than ``2 * max_gap`` apart."""
        if not self._msgs:
            return None
        i = bisect.bisect_left(self._stamps, stamp)
        if i < len(self._stamps) and self._stamps[i] == stamp:
            return self._msgs[i], None, 0.0
        if i == 0 or i == len(self._stamps):
            end = self._msgs[0] if i == 0 else self._msgs[-1]
            return (end, None, 0.0) if abs(end.stamp - stamp) <= max_gap else None
        a, b = self._msgs[i - 1], self._msgs[i]
        if b.stamp - a.stamp > 2.0 * max_gap:
            return None
        return a, b, (stamp - a.stamp) / (b.stamp - a.stamp)

    def pose_at(self, stamp: float, max_gap: float = math.inf) -> Pose2D | None:
        """The pose at ``stamp``: interpolated between the bracketing messages; within ``max_gap``
        after the newest message, extrapolated with its velocities; within ``max_gap`` before the
        oldest, the oldest pose. None as ``_around`` says."""
        around = self._around(stamp, max_gap)
        if around is None:
            return None
        a, b, f = around
        if b is not None:
            return interpolate_pose(a.pose, b.pose, f)
        return extrapolate_pose(a, stamp - a.stamp) if stamp > a.stamp else a.pose

    def attitude_at(self, stamp: float, max_gap: float = math.inf) -> tuple[float, float] | None:
        """(roll, pitch) at ``stamp``: interpolated between the bracketing messages, else the
        nearest message's within ``max_gap``; None as ``_around`` says."""
        around = self._around(stamp, max_gap)
        if around is None:
            return None
        a, b, f = around
        if b is None:
            return a.roll, a.pitch
        return a.roll + f * wrap_angle(b.roll - a.roll), a.pitch + f * (b.pitch - a.pitch)
