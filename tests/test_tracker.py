"""Target tracker: association by position AND volume, persistent labels, weighted estimates."""

from __future__ import annotations

import math

import pytest

from rowbag.config import TargetsConfig
from rowbag.mission.tracker import TargetTracker, box_volume, volumes_consistent
from rowbag.types import TargetDetection

CFG = TargetsConfig()
BOX = (0.6, 0.4, 0.3)


def det(t, x, y, extent=BOX, rng=2.0):
    return TargetDetection(t, (rng, 0.0, 0.15), (x, y, 0.15), extent, 100)


def cut(t, x, y, extent, rng=4.0):
    """A truncated view (beyond the depth range or partly hidden): extent is a lower bound."""
    return TargetDetection(t, (rng, 0.0, 0.15), (x, y, 0.15), extent, 40, truncated=True)


def test_repeated_views_keep_one_label_and_refine_the_position():
    tr = TargetTracker(CFG)
    t1, new1 = tr.update(det(0.0, 4.1, 1.0, rng=4.0))
    t2, new2 = tr.update(det(0.5, 3.9, 1.0, rng=1.0))
    assert new1 and not new2 and t1 is t2 and len(tr.targets) == 1
    assert t1.n_views == 2 and t1.first_seen == 0.0 and t1.last_seen == 0.5
    # the near view (weight 1/1^2) dominates the far one (1/4^2, decayed over 0.5 s of drift)
    w_far = math.exp(-0.5 / CFG.view_memory_s) / 16
    assert t1.position_odom[0] == pytest.approx(4.1 - 0.2 / (1 + w_far))


def test_old_views_fade_so_the_estimate_follows_the_current_odometry():
    def final_x(cfg):
        tr = TargetTracker(cfg)
        for t, x in ((0.0, 4.0), (0.1, 4.0), (10.0, 4.3)):  # same range; 10 s later the odometry has drifted
            box, _ = tr.update(det(t, x, 1.0))
        return box.position_odom[0]

    assert final_x(TargetsConfig(view_memory_s=0.0)) == pytest.approx(4.1)  # plain mean of 3 views
    old = 0.25 * (math.exp(-0.1 / CFG.view_memory_s) + 1.0) * math.exp(-9.9 / CFG.view_memory_s)
    assert final_x(CFG) == pytest.approx(4.0 + 0.3 * 0.25 / (old + 0.25)) and final_x(CFG) > 4.25


def test_far_apart_detections_get_new_labels_in_order():
    tr = TargetTracker(CFG)
    ids = [tr.update(det(float(i), x, 1.0))[0].id for i, x in enumerate([4.0, 8.0, 4.1, 12.0, 8.1])]
    assert ids == [1, 2, 1, 3, 2]


def test_nearby_object_of_very_different_volume_is_a_new_target():
    tr = TargetTracker(CFG)
    tr.update(det(0.0, 4.0, 1.0))
    big, is_new = tr.update(det(1.0, 4.2, 1.0, extent=(1.5, 1.2, 1.0)))
    assert is_new and big.id == 2
    # ... and the first target still matches its own size
    assert tr.update(det(2.0, 4.05, 1.0))[0].id == 1


def test_face_seen_head_on_still_matches_the_whole_box():
    tr = TargetTracker(CFG)
    tr.update(det(0.0, 4.0, 1.0, extent=(0.05, 0.4, 0.3)))  # only the rear face in view
    assert not tr.update(det(1.0, 4.2, 1.0))[1]
    assert box_volume((0.05, 0.4, 0.3), CFG.min_box_side) == pytest.approx(0.2 * 0.4 * 0.3)


def test_box_seen_again_after_a_gap_keeps_its_label():
    tr = TargetTracker(CFG)
    first, _ = tr.update(det(0.0, 4.0, -1.0))
    again, is_new = tr.update(det(30.0, 4.3, -1.1))
    assert again is first and not is_new and first.last_seen == 30.0 and first.first_seen == 0.0


def test_detection_without_odometry_position_is_rejected():
    with pytest.raises(ValueError):
        TargetTracker(CFG).update(det(0.0, float("nan"), 1.0))


def test_fragment_of_a_known_box_is_not_a_new_target_and_does_not_move_it():
    tr = TargetTracker(CFG)
    box, _ = tr.update(det(0.0, 4.0, 1.05))
    sliver, is_new = tr.update(det(1.0, 4.26, 0.88, extent=(0.06, 0.05, 0.29), rng=1.0))
    assert sliver is box and not is_new and len(tr.targets) == 1
    assert box.position_odom == (4.0, 1.05, 0.15) and box.n_views == 1 and box.last_seen == 1.0
    # a small object beside, outside the box's footprint, is a target of its own
    assert tr.update(det(2.0, 4.0, 1.6, extent=(0.06, 0.05, 0.29)))[1]


# ------------------------------------------------------------------ truncated views (issue 6)
# The closed-loop failure: a box's far views (its rear beyond max depth, half hidden by a vine)
# measured 0.27 x 0.30 x 0.28 m, its near whole view 0.56 x 0.32 x 0.31 m, centres 0.38-0.48 m
# apart in the drifting odometry frame: volume ratio > 4 → a second label → a second stop.
FAR_PARTIAL = (0.17, 0.19, 0.27)
NEAR_WHOLE = (0.56, 0.36, 0.31)


def test_volume_intervals():
    assert volumes_consistent(1.0, False, 3.9, False, 4.0) and not volumes_consistent(1.0, False, 4.1, False, 4.0)
    assert volumes_consistent(1.0, True, 10.0, False, 4.0)  # the smaller is a lower bound
    assert not volumes_consistent(1.0, False, 10.0, True, 4.0)  # the bigger is: no information
    assert volumes_consistent(10.0, False, 1.0, True, 4.0) and volumes_consistent(1.0, True, 10.0, True, 4.0)


def test_far_partial_views_and_the_near_whole_view_are_one_target():
    tr = TargetTracker(CFG)
    assert box_volume(NEAR_WHOLE, CFG.min_box_side) / box_volume(FAR_PARTIAL, CFG.min_box_side) > CFG.match_volume_ratio
    first, new = tr.update(cut(0.0, 8.09, -0.35, FAR_PARTIAL))
    tr.update(cut(0.5, 8.15, -0.30, (0.27, 0.30, 0.28)))
    assert new and not tr.seen_whole(first)
    assert first.extent == (0.27, 0.30, 0.28)  # element-wise maximum: the tightest lower bound
    near, is_new = tr.update(det(9.0, 8.39, 0.02, NEAR_WHOLE))
    assert near is first and not is_new and len(tr.targets) == 1 and tr.seen_whole(first)
    # the whole view replaces the estimate (truncated centres lean towards the visible part)
    assert first.position_odom == (8.39, 0.02, 0.15) and first.extent == NEAR_WHOLE
    assert first.first_seen == 0.0 and first.last_seen == 9.0 and first.n_views == 3


def test_truncated_view_of_a_box_measured_whole_refreshes_it_only():
    tr = TargetTracker(CFG)
    box, _ = tr.update(det(0.0, 4.0, 1.0, NEAR_WHOLE))
    again, is_new = tr.update(cut(1.0, 4.3, 1.2, (0.1, 0.2, 0.28), rng=1.5))
    assert again is box and not is_new and len(tr.targets) == 1
    assert box.position_odom == (4.0, 1.0, 0.15) and box.extent == NEAR_WHOLE and box.n_views == 1
    assert box.last_seen == 1.0


def test_truncated_view_much_bigger_than_a_box_measured_whole_is_another_object():
    tr = TargetTracker(CFG)
    tr.update(det(0.0, 4.0, 1.0))  # a 0.6 x 0.4 x 0.3 box seen whole
    crate, is_new = tr.update(cut(1.0, 4.3, 1.0, (1.5, 1.2, 1.0)))  # even its cut view is far bigger
    assert is_new and crate.id == 2
    # a whole view of a small box next to a crate known only from a cut view matches the box
    assert tr.update(det(2.0, 4.02, 1.0))[0].id == 1
