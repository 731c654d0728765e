"""The mission behaviour tree in closed loop: a kinematic rover, ray-cast RGB-D frames, lane lines
from the true pose (FakeRowDetector) and a proportional lane keeper (FakeNmpc); the real
FallbackController. Odometry drifts (scale and gyro bias), images arrive late and are dropped."""

from __future__ import annotations

import math

import pytest

from rowbag.config import Config
from rowbag.control.fallback import FallbackController
from rowbag.pipeline import Navigator
from rowbag.types import RowStatus
from tests.synthetic_rgbd import BLUE, Box, FakeNmpc, FakeRowDetector, Scene, StraightRow, drive, intrinsics

FRUIT = (0.6, 0.4, 0.3)
BOX_X = (4.0, 8.0, 12.0)
BOXES = [
    Box((BOX_X[0], 1.05, 0.15), FRUIT),
    Box((BOX_X[1], -1.05, 0.15), FRUIT),
    Box((BOX_X[2], 1.05, 0.15), FRUIT),
    Box((6.0, 1.05, 0.15), FRUIT, BLUE),  # another colour: ignored
]
CFG = Config().replace(targets={"min_pixels": 20})  # small test images
SCENE = Scene(BOXES)
INTR = intrinsics()


def navigator(cfg=CFG, status_override=None, wait_for_start=None):
    rows = FakeRowDetector(StraightRow(), status_override)
    nav = Navigator(cfg, row_detector=rows, nmpc=FakeNmpc(), fallback=FallbackController(cfg.fallback), wait_for_start=wait_for_start)
    return nav, rows


def kinds(events):
    return [e.kind for e in events]


def frame_at(run, stamp):
    return next(i for i, f in enumerate(run.frames) if f.stamp == stamp)


@pytest.fixture(scope="module")
def row_run():
    """The whole row with drift, 1/3 of the images dropped, 0.1 s image latency and a 2 s camera
    blackout while box 1 is in view."""
    nav, rows = navigator()
    blackout = lambda k, t: k % 3 == 1 or 2.0 <= t <= 4.0  # noqa: E731
    run = drive(nav, rows, SCENE, INTR, 60.0, odom_scale=1.02, gyro_bias=0.001, image_latency=0.1, drop_image=blackout)
    return nav, run


def test_three_boxes_three_targets_three_stops_beside_each_box(row_run):
    nav, run = row_run
    assert [t.id for t in nav.tracker.targets] == [1, 2, 3]  # the blue box is never a target
    assert [e.data["id"] for e in run.events if e.kind == "target_detected"] == [1, 2, 3]
    reached = [e for e in run.events if e.kind == "target_reached"]
    assert [e.data["id"] for e in reached] == [1, 2, 3]  # one stop per box, in row order
    for e, box_x in zip(reached, BOX_X):
        assert abs(run.true_poses[frame_at(run, e.stamp)].x - box_x) < 0.3
    assert all(t.approached for t in nav.tracker.targets)


def test_pauses_command_zero_for_the_configured_time(row_run):
    _, run = row_run
    starts = [e for e in run.events if e.kind == "pause_start"]
    ends = [e for e in run.events if e.kind == "pause_end"]
    assert len(starts) == len(ends) == 3
    for s, e in zip(starts, ends):
        assert e.stamp - s.stamp == pytest.approx(CFG.mission.pause_s, abs=0.1)
        paused = [f for f in run.frames if s.stamp <= f.stamp < e.stamp]
        assert paused and all(f.command.v == 0.0 and f.command.w == 0.0 for f in paused)
        assert {f.mission_state for f in paused} == {"paused"} and {f.control.source for f in paused} == {"pause"}
        resumed = run.frames[frame_at(run, e.stamp)]
        assert resumed.mission_state == "navigating" and resumed.command.v > 0


def test_box_seen_again_after_the_blackout_keeps_its_label(row_run):
    nav, _ = row_run
    first = nav.tracker.targets[0]
    assert first.first_seen < 2.0 and first.last_seen > 4.0


def test_end_of_row_then_idle(row_run):
    _, run = row_run
    ks = kinds(run.events)
    assert ks[0] == "start" and ks.count("end_of_row") == 1 and ks[-1] == "end_of_row"
    i = frame_at(run, run.events[-1].stamp)
    assert run.true_poses[i].x == pytest.approx(StraightRow().x_end + CFG.mission.end_of_row_distance, abs=0.2)
    after = run.frames[i:]
    assert {f.mission_state for f in after} == {"idle"} and all(f.command.v == f.command.w == 0.0 for f in after)
    states = [f.mission_state for f in run.frames]
    assert {"navigating", "approaching", "paused", "idle"} <= set(states)
    assert "fallback" not in states


def test_cancel_mid_row_stops_the_mission():
    nav, rows = navigator()

    def cancel_at_10s(nav, k, t):
        if t == pytest.approx(10.0):
            nav.on_cancel(t)

    run = drive(nav, rows, SCENE, INTR, 15.0, on_frame=cancel_at_10s)
    cancel = [e for e in run.events if e.kind == "cancel"]
    assert len(cancel) == 1 and cancel[0].stamp == pytest.approx(10.0)
    assert all(e.stamp <= cancel[0].stamp or e.kind in ("target_detected",) for e in run.events)
    after = [f for f in run.frames if f.stamp >= cancel[0].stamp]
    assert {f.mission_state for f in after} == {"cancelled"} and all(f.command.v == 0.0 for f in after)
    assert run.true_poses[-1].x == pytest.approx(run.true_poses[frame_at(run, cancel[0].stamp)].x)


def test_cancel_during_a_pause_ends_the_pause():
    nav, rows = navigator()
    state = {}

    def cancel_when_paused(nav, k, t):
        if nav.mission_state == "paused" and "t" not in state:
            state["t"] = t
            nav.on_cancel(t)

    run = drive(nav, rows, SCENE, INTR, 14.0, on_frame=cancel_when_paused)
    ks = kinds(run.events)
    i = ks.index("cancel")
    assert ks[i - 1 : i + 2] == ["pause_start", "pause_end", "cancel"] or ks[i : i + 2] == ["cancel", "pause_end"]
    assert [e.data.get("interrupted") for e in run.events if e.kind == "pause_end"] == [True]
    assert run.frames[-1].mission_state == "cancelled"


def test_waits_for_the_start_topic():
    nav, rows = navigator(wait_for_start=True)
    run = drive(nav, rows, SCENE, INTR, 4.0, on_frame=lambda nav, k, t: nav.on_start(t) if k == 30 else None)
    assert [f.mission_state for f in run.frames[:30]] == ["waiting"] * 30
    assert all(f.command.v == 0.0 for f in run.frames[:30]) and run.true_poses[29].x == 0.0
    start = [e for e in run.events if e.kind == "start"]
    assert len(start) == 1 and start[0].stamp == run.frames[30].stamp and start[0].data["trigger"] == "topic"
    assert run.frames[-1].mission_state in ("navigating", "approaching") and run.true_poses[-1].x > 0.5


def test_misaligned_rows_run_the_fallback_then_hand_back_to_the_row():
    window = lambda t: RowStatus.MISALIGNED if 5.0 <= t < 6.0 else None  # noqa: E731
    nav, rows = navigator(status_override=window)
    run = drive(nav, rows, SCENE, INTR, 8.0)
    ks = kinds(run.events)
    assert ks.count("fallback_start") == 1 and ks.count("fallback_end") == 1 and "failure" not in ks
    start = next(e for e in run.events if e.kind == "fallback_start")
    hold = CFG.mission.fallback_after_s
    assert start.stamp == pytest.approx(5.0 + hold, abs=0.07) and start.data["status"] == "misaligned"
    held = [f for f in run.frames if 5.0 <= f.stamp < start.stamp]
    assert held and all(f.control.source == "hold" and f.command.v == f.command.w == 0.0 for f in held)
    # goal: the last good lane centre, in the odometry frame, along the row
    gx, gy, gyaw = start.data["goal"]
    assert abs(gy) < 0.05 and abs(gyaw) < 0.05 and gx == pytest.approx(rows_x_before(run, 5.0), abs=0.05)
    during = [f for f in run.frames if start.stamp <= f.stamp < 6.0]
    assert {f.mission_state for f in during} == {"fallback"} and {f.control.source for f in during} == {"fallback"}
    assert run.frames[-1].mission_state in ("navigating", "approaching")


def test_short_misaligned_blip_holds_still_without_fallback():
    nav, rows = navigator(status_override=lambda t: RowStatus.TOO_NARROW if 3.0 <= t < 3.1 else None)
    run = drive(nav, rows, SCENE, INTR, 4.0)
    assert "fallback_start" not in kinds(run.events)
    blip = [f for f in run.frames if 3.0 <= f.stamp < 3.1]
    assert blip and all(f.control.source == "hold" and f.mission_state in ("navigating", "approaching") for f in blip)
    assert run.frames[-1].control.source == "nmpc"


def rows_x_before(run, stamp):
    return max((p.x for f, p in zip(run.frames, run.true_poses) if f.stamp < stamp), default=0.0)


def test_rows_never_usable_again_is_a_mission_failure():
    nav, rows = navigator(status_override=lambda t: RowStatus.MISALIGNED if t >= 3.0 else None)
    run = drive(nav, rows, SCENE, INTR, 30.0)
    failure = [e for e in run.events if e.kind == "failure"]
    assert len(failure) == 1 and kinds(run.events).count("fallback_start") == 1
    assert run.frames[-1].mission_state == "failed" and run.frames[-1].command.v == 0.0


def test_tree_has_the_branches_of_fig_5_3():
    nav, _ = navigator()
    text = nav.mission.ascii()
    for name in ("Topics2BB", "Start?", "Cancel?", "Navigate?", "End of row?", "Resume row", "Approach", "Pause", "Row navigation", "Fallback", "Idle"):
        assert name in text


def test_fallback_goal_is_the_last_lane_centre_in_the_odometry_frame():
    """Tree only: the lane centre seen at pose (10, 5, 90°) 0.25 m to the rover's right is
    odometry (10.25, 5) facing +y; the fallback then drives the displaced rover back to it."""
    from rowbag.mission.events import EventLog
    from rowbag.mission.tracker import TargetTracker
    from rowbag.mission.tree import Mission, MissionInput
    from rowbag.types import Line, Pose2D, RowResult

    cfg = CFG
    mission = Mission(cfg.mission, FakeNmpc(), FallbackController(cfg.fallback), TargetTracker(cfg.targets), EventLog())
    good = RowResult(0.0, RowStatus.OK, Line(0, 1.25), Line(0, -1.75), Line(0.0, 1.0), Line(0.0, -1.5), 3.0)
    assert mission.tick(MissionInput(0.0, good, Pose2D(10.0, 5.0, math.pi / 2))).state == "navigating"
    displaced = Pose2D(10.4, 5.6, math.pi / 2 + 0.8)
    outs = [mission.tick(MissionInput(t, RowResult(t, RowStatus.MISALIGNED), displaced)) for t in (0.1, 0.2, 0.35)]
    assert [o.control.source for o in outs] == ["hold", "hold", "fallback"]
    start = mission.events.of_kind("fallback_start")[0]
    assert start.data["goal"] == pytest.approx([10.25, 5.0, math.pi / 2], abs=1e-6)
    # the goal is behind-right of a rover yawed 0.8 rad to the left: turn right (or reverse)
    assert outs[-1].control.w < 0 or outs[-1].control.v < 0


def test_rover_turned_around_on_usable_rows_falls_back_to_the_row_direction():
    """Lane lines still fit, but the rover faces back down the row (beyond
    mission.max_heading_error_deg from the row frame): not drivable → hold, then fallback."""
    from rowbag.mission.events import EventLog
    from rowbag.mission.tracker import TargetTracker
    from rowbag.mission.tree import Mission, MissionInput
    from rowbag.types import Line, Pose2D, RowResult

    mission = Mission(CFG.mission, FakeNmpc(), FallbackController(CFG.fallback), TargetTracker(CFG.targets), EventLog())
    ok = RowResult(0.0, RowStatus.OK, Line(0, 1.25), Line(0, -1.25), Line(0.0, 0.95), Line(0.0, -0.95), 2.5)
    assert mission.tick(MissionInput(0.0, ok, Pose2D(0.0, 0.0, 0.0))).control.source == "nmpc"
    outs = [mission.tick(MissionInput(t, ok, Pose2D(0.5, 0.0, 2.8))) for t in (0.1, 0.2, 0.35)]
    assert [o.control.source for o in outs] == ["hold", "hold", "fallback"]
    start = mission.events.of_kind("fallback_start")[0]
    assert start.data["heading_ok"] is False and start.data["goal"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)


def test_missions_do_not_leak_blackboard_variables():
    import gc

    import py_trees

    before = len(py_trees.blackboard.Blackboard.storage)
    nav, rows = navigator()
    drive(nav, rows, SCENE, INTR, 0.5)
    ns = nav.mission.namespace
    assert any(k.startswith(ns + "/") for k in py_trees.blackboard.Blackboard.storage)
    del nav, rows
    gc.collect()
    assert not any(k.startswith(ns + "/") for k in py_trees.blackboard.Blackboard.storage)
    assert len(py_trees.blackboard.Blackboard.storage) <= before
