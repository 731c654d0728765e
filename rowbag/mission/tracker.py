"""Target tracker (thesis 5.3 step 5): associate each detection with a known target by position
AND bounding-box volume; a new label only when nothing matches; persistent IDs.

Volumes are compared as intervals. A whole view measures a box's size; a *truncated* view (box
beyond the depth range or partly hidden, ``TargetDetection.truncated``) only bounds it from below,
and so does a target seen only in truncated views so far. Two sizes are consistent when they
are within ``match_volume_ratio`` of each other, or when the smaller one is a lower bound: the
far, half-hidden view of a box and its near, whole view are one target, while a whole view of a
much bigger (or much smaller) object beside a box measured whole is another one. A smaller
fragment inside a known box's footprint also matches that box.

Estimates are running means over the views, weighted by inverse variance: a depth camera's error
grows with range, so a view at range r gets weight 1 / max(r, 0.5 m)^2 and near views (the whole
box in sight, little odometry drift left before the rover reaches it) dominate far ones. The
odometry frame drifts, so a view's position holds only for a while: the weight of the views so
far decays with time constant ``view_memory_s`` before each new one is folded in (exponential
forgetting), and the estimate follows the latest views, those consistent with the current
odometry, in which the approach is driven. Only views of the target's best kind count: the
first whole view replaces an estimate made of truncated ones (their centres are biased towards
the visible part), and later truncated views only refresh ``last_seen``. While a target has
truncated views only, its extent is their element-wise maximum (the tightest lower bound).
"""

from __future__ import annotations

import math

from rowbag.config import TargetsConfig
from rowbag.types import Target, TargetDetection


def box_volume(extent: tuple[float, float, float], floor: float) -> float:
    """Bounding-box volume with each side floored (a face seen head-on has ~zero depth)."""
    return math.prod(max(e, floor) for e in extent)


def volumes_consistent(vol_a: float, a_lower_bound: bool, vol_b: float, b_lower_bound: bool, ratio: float) -> bool:
    """Two box volumes may belong to one object: within ``ratio`` of each other, or the smaller
    one is only a lower bound of its object's volume."""
    small_is_bound = a_lower_bound if vol_a <= vol_b else b_lower_bound
    return small_is_bound or max(vol_a, vol_b) / min(vol_a, vol_b) <= ratio


class TargetTracker:
    """Known targets in the odometry frame, in order of first sighting (id = index + 1)."""

    def __init__(self, cfg: TargetsConfig) -> None:
        self.cfg = cfg
        self.targets: list[Target] = []
        self._weight: dict[int, float] = {}  # target id → sum of the weights of its counted views
        self._whole: dict[int, bool] = {}  # target id → seen in at least one whole view
        self._stamp: dict[int, float] = {}  # target id → stamp of its last counted view

    def reset(self) -> None:
        self.targets = []
        self._weight = {}
        self._whole = {}
        self._stamp = {}

    def seen_whole(self, target: Target) -> bool:
        """The target's size was measured in a whole view (else it is a lower bound)."""
        return self._whole[target.id]

    def match(self, det: TargetDetection) -> tuple[Target | None, bool]:
        """(target, same): the nearest known target within ``match_distance`` (ground plane)
        whose volume is consistent with the detection's (``volumes_consistent``; same = True);
        else the nearest one whose footprint holds the centre of a smaller detection, i.e. a
        fragment of that box (same = False); else (None, False)."""
        floor = self.cfg.min_box_side
        vol = box_volume(det.extent, floor)
        same, same_d, part, part_d = None, math.inf, None, math.inf
        for t in self.targets:
            d = math.hypot(t.position_odom[0] - det.position_odom[0], t.position_odom[1] - det.position_odom[1])
            tv = box_volume(t.extent, floor)
            if d <= self.cfg.match_distance and volumes_consistent(
                vol, det.truncated, tv, not self._whole[t.id], self.cfg.match_volume_ratio
            ):
                if d < same_d:
                    same, same_d = t, d
            elif vol < tv and d <= 0.5 * math.hypot(t.extent[0], t.extent[1]) + self.cfg.voxel_size and d < part_d:
                part, part_d = t, d
        return (same, True) if same is not None else (part, False)

    def update(self, det: TargetDetection) -> tuple[Target, bool]:
        """Fold a detection in; returns (target, is_new). See the module doc for which views move
        the estimate. The detection must have a finite odometry position."""
        if not all(math.isfinite(v) for v in det.position_odom):
            raise ValueError("detection has no odometry-frame position")
        t, same = self.match(det)
        whole = not det.truncated
        if t is None:
            t = Target(
                id=len(self.targets) + 1,
                position_odom=det.position_odom,
                extent=det.extent,
                first_seen=det.stamp,
                last_seen=det.stamp,
            )
            self.targets.append(t)
            self._weight[t.id], self._whole[t.id], self._stamp[t.id] = view_weight(det), whole, det.stamp
            return t, True
        t.first_seen = min(t.first_seen, det.stamp)
        t.last_seen = max(t.last_seen, det.stamp)
        if not same or (self._whole[t.id] and not whole):
            return t, False  # a fragment or a truncated view of a box measured whole
        w = view_weight(det)
        if whole and not self._whole[t.id]:  # first whole view: restart from it
            t.position_odom, t.extent = det.position_odom, det.extent
            self._weight[t.id], self._whole[t.id] = w, True
        else:
            age = max(det.stamp - self._stamp[t.id], 0.0)
            total = self._weight[t.id] * forgetting(age, self.cfg.view_memory_s) + w
            f = w / total
            t.position_odom = _blend(t.position_odom, det.position_odom, f)
            if whole:
                t.extent = _blend(t.extent, det.extent, f)
            else:
                t.extent = _triple(max(a, b) for a, b in zip(t.extent, det.extent))
            self._weight[t.id] = total
        self._stamp[t.id] = max(self._stamp[t.id], det.stamp)
        t.n_views += 1
        return t, False


def forgetting(age: float, memory: float) -> float:
    """Factor on the weight of views ``age`` s old: exp(-age / memory); 1 when memory <= 0."""
    return math.exp(-age / memory) if memory > 0 else 1.0


def view_weight(det: TargetDetection) -> float:
    """Inverse-variance weight of a view: 1 / max(range, 0.5 m)^2, range in the ground plane."""
    r = math.hypot(det.position_rover[0], det.position_rover[1])
    return 1.0 / max(r, 0.5) ** 2


def _triple(values) -> tuple[float, float, float]:
    a, b, c = values
    return (float(a), float(b), float(c))


def _blend(mean: tuple[float, ...], x: tuple[float, ...], f: float) -> tuple[float, float, float]:
    """Incremental weighted mean: mean + f (x - mean), f = w / (sum of weights)."""
    return _triple(m + f * (v - m) for m, v in zip(mean, x))
