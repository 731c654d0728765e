"""Target tracker (thesis 5.3 step 5): associate each detection with a known target by position
AND bounding-box volume; a new label only when nothing matches (a smaller fragment inside a
known box's footprint matches that box); persistent IDs; the position and
size estimates are running means over the views, weighted by inverse variance: a depth camera's
error grows with range, so a view at range r gets weight 1 / max(r, 0.5 m)^2. Near views (the
whole box in sight, little odometry drift left before the rover reaches it) dominate far ones."""

from __future__ import annotations

import math

from rowbag.config import TargetsConfig
from rowbag.types import Target, TargetDetection


def box_volume(extent: tuple[float, float, float], floor: float) -> float:
    """Bounding-box volume with each side floored (a face seen head-on has ~zero depth)."""
    return math.prod(max(e, floor) for e in extent)


class TargetTracker:
    """Known targets in the odometry frame, in order of first sighting (id = index + 1)."""

    def __init__(self, cfg: TargetsConfig) -> None:
        self.cfg = cfg
        self.targets: list[Target] = []
        self._weight: dict[int, float] = {}  # target id → sum of view weights

    def reset(self) -> None:
        self.targets = []
        self._weight = {}

    def match(self, det: TargetDetection) -> tuple[Target | None, bool]:
        """(target, whole): the nearest known target within ``match_distance`` (ground plane)
        whose box volume is within ``match_volume_ratio`` of the detection's (whole = True);
        else the nearest one whose footprint holds the centre of a much smaller detection, i.e.
        a fragment of that box (whole = False); else (None, False)."""
        floor = self.cfg.min_box_side
        vol = box_volume(det.extent, floor)
        whole, whole_d, part, part_d = None, math.inf, None, math.inf
        for t in self.targets:
            d = math.hypot(t.position_odom[0] - det.position_odom[0], t.position_odom[1] - det.position_odom[1])
            tv = box_volume(t.extent, floor)
            if d <= self.cfg.match_distance and max(vol, tv) / min(vol, tv) <= self.cfg.match_volume_ratio:
                if d < whole_d:
                    whole, whole_d = t, d
            elif vol < tv and d <= 0.5 * math.hypot(t.extent[0], t.extent[1]) + self.cfg.voxel_size and d < part_d:
                part, part_d = t, d
        return (whole, True) if whole is not None else (part, False)

    def update(self, det: TargetDetection) -> tuple[Target, bool]:
        """Fold a detection in; returns (target, is_new). A fragment of a known box (partly
        hidden or cut) only refreshes ``last_seen``; it neither moves the estimate nor gets a
        label of its own. The detection must have a finite odometry position."""
        if not all(math.isfinite(v) for v in det.position_odom):
            raise ValueError("detection has no odometry-frame position")
        t, whole = self.match(det)
        if t is None:
            t = Target(
                id=len(self.targets) + 1,
                position_odom=det.position_odom,
                extent=det.extent,
                first_seen=det.stamp,
                last_seen=det.stamp,
            )
            self.targets.append(t)
            self._weight[t.id] = view_weight(det)
            return t, True
        t.first_seen = min(t.first_seen, det.stamp)
        t.last_seen = max(t.last_seen, det.stamp)
        if not whole:
            return t, False
        w = view_weight(det)
        total = self._weight[t.id] + w
        f = w / total
        t.position_odom = _blend(t.position_odom, det.position_odom, f)
        t.extent = _blend(t.extent, det.extent, f)
        self._weight[t.id] = total
        t.n_views += 1
        return t, False


def view_weight(det: TargetDetection) -> float:
    """Inverse-variance weight of a view: 1 / max(range, 0.5 m)^2, range in the ground plane."""
    r = math.hypot(det.position_rover[0], det.position_rover[1])
    return 1.0 / max(r, 0.5) ** 2


def _blend(mean: tuple[float, ...], x: tuple[float, ...], f: float) -> tuple[float, float, float]:
    """Incremental weighted mean: mean + f (x - mean), f = w / (sum of weights)."""
    a, b, c = (m + f * (v - m) for m, v in zip(mean, x))
    return (a, b, c)
