"""A small transform tree from /tf and /tf_static, and the sensor → base_link extrinsics.

Static transforms are kept once; dynamic ones keep a bounded history per edge and a lookup at a
time uses the latest sample at or before it (the earliest when all are later) — no interpolation.
"""

from __future__ import annotations

import bisect
from collections import deque

import numpy as np

from rowbag.geometry import rpy_matrix
from rowbag.config import FramesConfig
from rowbag.types import Transform


class TfTree:
    """Frames linked child → parent; ``lookup(target, source)`` maps source points into target."""

    def __init__(self, history: int = 1000) -> None:
        self.history = history
        self._static: dict[str, Transform] = {}
        self._dynamic: dict[str, deque[Transform]] = {}

    def add(self, t: Transform) -> None:
        if t.static:
            self._static[t.child] = t
            return
        q = self._dynamic.setdefault(t.child, deque(maxlen=self.history))
        if q and t.stamp < q[-1].stamp:  # out of order: keep the deque sorted
            items = sorted([*q, t], key=lambda x: x.stamp)
            q.clear()
            q.extend(items[-self.history:])
        else:
            q.append(t)

    @property
    def frames(self) -> set[str]:
        edges = [*self._static.values(), *(q[-1] for q in self._dynamic.values() if q)]
        return {e.child for e in edges} | {e.parent for e in edges}

    def _edge(self, child: str, stamp: float | None) -> Transform | None:
        if child in self._static:
            return self._static[child]
        q = self._dynamic.get(child)
        if not q:
            return None
        if stamp is None:
            return q[-1]
        i = bisect.bisect_right(q, stamp, key=lambda x: x.stamp) - 1  # no per-lookup stamp list
        return q[max(i, 0)]

    def _to_root(self, frame: str, stamp: float | None) -> tuple[str, np.ndarray]:
        """(root frame, matrix mapping ``frame`` points into the root) following parent links."""
        chain, acc = [frame], np.eye(4)
        while (e := self._edge(chain[-1], stamp)) is not None and e.parent not in chain:
            chain.append(e.parent)
            acc = e.matrix() @ acc
        return chain[-1], acc

    def lookup(self, target_frame: str, source_frame: str, stamp: float | None = None) -> np.ndarray | None:
        """4x4 matrix mapping points in ``source_frame`` into ``target_frame``; None if unconnected."""
        target_frame, source_frame = target_frame.lstrip("/"), source_frame.lstrip("/")
        if target_frame == source_frame:
            return np.eye(4)
        s_root, root_from_source = self._to_root(source_frame, stamp)
        t_root, root_from_target = self._to_root(target_frame, stamp)
        if s_root != t_root:
            return None
        return np.linalg.inv(root_from_target) @ root_from_source


def fallback_sensor_to_base(frames: FramesConfig) -> np.ndarray:
    """The configured sensor pose in base_link (sensor_translation, sensor_rpy) as a 4x4 matrix."""
    m = np.eye(4)
    m[:3, :3] = rpy_matrix(*frames.sensor_rpy)
    m[:3, 3] = frames.sensor_translation
    return m


def sensor_to_base(tf: TfTree, sensor_frame: str, frames: FramesConfig, stamp: float | None = None) -> np.ndarray:
    """base_link ← sensor matrix from the bag's transforms, else the FramesConfig fallback."""
    m = tf.lookup(frames.base_frame, sensor_frame, stamp)
    return fallback_sensor_to_base(frames) if m is None else m
