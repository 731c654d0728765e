"""Target tracker: association by position AND volume, persistent labels, weighted estimates."""

from __future__ import annotations

import pytest

from rowbag.config import TargetsConfig
from rowbag.mission.tracker import TargetTracker, box_volume
from rowbag.types import TargetDetection

CFG = TargetsConfig()
BOX = (0.6, 0.4, 0.3)


def det(t, x, y, extent=BOX, rng=2.0):
    return TargetDetection(t, (rng, 0.0, 0.15), (x, y, 0.15), extent, 100)


def test_repeated_views_keep_one_label_and_refine_the_position():
    tr = TargetTracker(CFG)
    t1, new1 = tr.update(det(0.0, 4.1, 1.0, rng=4.0))
    t2, new2 = tr.update(det(0.5, 3.9, 1.0, rng=1.0))
    assert new1 and not new2 and t1 is t2 and len(tr.targets) == 1
    assert t1.n_views == 2 and t1.first_seen == 0.0 and t1.last_seen == 0.5
    # the near view (weight 1/1^2) dominates the far one (1/4^2): 4.1 + (3.9 - 4.1) * 16/17
    assert t1.position_odom[0] == pytest.approx(4.1 - 0.2 * 16 / 17)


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
