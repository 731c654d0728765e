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
from tests.synthetic_rgbd import BLUE, GREEN, Box, FakeNmpc, FakeRowDetector, Scene, StraightRow, drive, intrinsics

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


@pytest.mark.parametrize("past", [1.0, -1.0])
def test_rows_lost_before_their_end_end_the_row_past_the_last_point_seen(past):
    """A camera-like view: borders measured up to 4 m ahead, rows lost 2 m before their end. The
    end of row waits until the rover is ``end_of_row_past_reach`` past the farthest row point
    seen (the row's end), not end_of_row_distance after the rows dropped out (off: < 0)."""
    cfg = CFG.replace(mission={"end_of_row_past_reach": past})
    rows = FakeRowDetector(StraightRow(), view_range=4.0, min_ahead=2.0)
    nav = Navigator(cfg, row_detector=rows, nmpc=FakeNmpc(), fallback=FallbackController(cfg.fallback))
    run = drive(nav, rows, Scene([]), INTR, 60.0)
    ends = [e for e in run.events if e.kind == "end_of_row"]
    assert len(ends) == 1
    x_end = run.true_poses[frame_at(run, ends[0].stamp)].x
    row = StraightRow()
    expected = row.x_end + past if past >= 0 else row.x_end - 2.0 + cfg.mission.end_of_row_distance
    assert x_end == pytest.approx(expected, abs=0.1)
    assert ends[0].data["absent_m"] == pytest.approx(expected - (row.x_end - 2.0), abs=0.1)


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


# ------------------------------------------------------------------ issue 6: one stop per box under drift
PLANT = Box((6.9, -0.9, 0.3), (0.1, 0.25, 0.6), GREEN)  # hides part of box 2 from its far views
DRIFT = {"odom_scale": 1.03, "gyro_bias": 0.015, "image_latency": 0.1, "drop_image": lambda k, t: k % 3 == 1}


def drift_drive(cfg=CFG):
    """The row with a strong gyro bias (0.015 rad/s: the odometry frame turns 0.5 rad over the
    row) and a plant in front of box 2 (its far views are partial: without truncation marks the
    tracker labelled it twice)."""
    nav, rows = navigator(cfg)
    return nav, drive(nav, rows, Scene(BOXES + [PLANT]), INTR, 42.0, **DRIFT)


@pytest.fixture(scope="module")
def drift_run():
    return drift_drive()


def test_strong_drift_and_a_half_hidden_box_still_one_label_and_one_stop_per_box(drift_run):
    nav, run = drift_run
    assert [e.data["id"] for e in run.events if e.kind == "target_detected"] == [1, 2, 3]
    reached = [e for e in run.events if e.kind == "target_reached"]
    assert [e.data["id"] for e in reached] == [1, 2, 3] and kinds(run.events).count("pause_start") == 3
    for e, box_x in zip(reached, BOX_X):
        assert abs(run.true_poses[frame_at(run, e.stamp)].x - box_x) < 0.3
    assert "target_skipped" not in kinds(run.events)  # the tracker alone kept one label per box


def test_row_frame_fixed_at_the_row_start_stops_off_the_box_under_drift():
    """The thesis' fixed row frame (row_heading_tau <= 0): by box 3 the odometry frame has turned
    ~0.5 rad, the along-row test is skewed and the stop misses the box by more than 0.3 m."""
    nav, run = drift_drive(CFG.replace(mission={"row_heading_tau": 0.0}))
    reached = {e.data["id"]: e for e in run.events if e.kind == "target_reached"}
    assert abs(run.true_poses[frame_at(run, reached[3].stamp)].x - BOX_X[2]) > 0.3


def test_row_frame_follows_the_row_direction():
    from rowbag.mission.approach import RowFrame, lanes_agree
    from rowbag.mission.tree import heading_gain
    from rowbag.types import Line

    frame = RowFrame(1.0, 2.0, 0.0).follow(0.4, 0.25)
    assert (frame.x0, frame.y0, frame.heading) == (1.0, 2.0, pytest.approx(0.1))
    assert RowFrame(0.0, 0.0, 3.1).follow(-3.1, 0.5).heading == pytest.approx(math.pi)  # short arc
    assert heading_gain(0.1, 2.0) == pytest.approx(1 - math.exp(-0.05)) and heading_gain(0.1, 0.0) == 0.0
    assert lanes_agree(Line(0.02, 1.0), Line(-0.03, -1.0), 5.0) and not lanes_agree(Line(0.0, 1.0), Line(-0.2, -1.0), 5.0)


def test_target_where_the_rover_already_stopped_is_not_approached_again():
    """Tree only: two labels 0.2 m apart along the row (one box labelled twice, or two boxes
    facing each other): one approach and one pause, the second label is skipped."""
    from rowbag.mission.events import EventLog
    from rowbag.mission.tracker import TargetTracker
    from rowbag.mission.tree import Mission, MissionInput
    from rowbag.types import Line, Pose2D, RowResult, TargetDetection

    tracker = TargetTracker(CFG.targets)
    for t, (x, y) in enumerate([(2.0, 1.0), (2.2, -1.0), (4.0, 1.0)]):
        tracker.update(TargetDetection(0.0, (x, y, 0.15), (x, y, 0.15), FRUIT, 100))
    mission = Mission(CFG.mission, FakeNmpc(), FallbackController(CFG.fallback), tracker, EventLog())
    ok = RowResult(0.0, RowStatus.OK, Line(0, 1.25), Line(0, -1.25), Line(0.0, 0.95), Line(0.0, -0.95), 2.5)
    pose, dt = Pose2D(0.0, 0.0, 0.0), 1.0 / 15.0
    for k in range(int(25.0 / dt)):
        out = mission.tick(MissionInput(k * dt, ok, pose))
        pose = Pose2D(pose.x + out.control.v * dt, 0.0, 0.0)
    ev = mission.events.events
    assert [(e.kind, e.data["id"]) for e in ev if e.kind in ("target_reached", "target_skipped")] == [
        ("target_reached", 1), ("target_skipped", 2), ("target_reached", 3)]
    assert next(e for e in ev if e.kind == "target_skipped").data["same_stop_as"] == 1
    assert kinds(ev).count("pause_start") == 2 and all(t.approached for t in tracker.targets)


# ------------------------------------------------------------------ issue 6/8: no silent standstills, no coasting into poles
def bare_mission(cfg=CFG, nmpc=None):
    from rowbag.mission.events import EventLog
    from rowbag.mission.tracker import TargetTracker
    from rowbag.mission.tree import Mission

    return Mission(cfg.mission, nmpc or FakeNmpc(), FallbackController(cfg.fallback), TargetTracker(cfg.targets), EventLog())


class RejectingNmpc(FakeNmpc):
    """FakeNmpc that rejects lines (bad_input, the NMPC's decayed safe command) while ``reject``."""

    def __init__(self) -> None:
        super().__init__()
        self.reject = False
        self.calls = 0

    def solve(self, lane_left, lane_right, obstacles=None, last_cmd=(0.0, 0.0), pose=None, view=None):
        from rowbag.types import ControlResult, SolveStatus

        self.calls += 1
        if self.reject:
            return ControlResult(0.5 * last_cmd[0], 0.5 * last_cmd[1], SolveStatus.BAD_INPUT, source="safe")
        return super().solve(lane_left, lane_right, obstacles, last_cmd)


def ok_rows(stamp=0.0, left=None, right=None, status=RowStatus.OK):
    from rowbag.types import Line, RowResult

    left, right = left or Line(0.0, 1.25), right or Line(0.0, -1.25)
    return RowResult(stamp, status, left, right, Line(left.a, left.b - 0.3), Line(right.a, right.b + 0.3), 2.5)


def crossed_rows(stamp=0.0):
    """Status ok, but the 'left' lane line lies right of the right one: the NMPC rejects them."""
    from rowbag.types import Line

    return ok_rows(stamp, Line(0.0, 0.4), Line(0.0, 0.9))


def test_single_bad_input_frame_keeps_the_nmpc_safe_command_without_fallback():
    from rowbag.mission.tree import MissionInput
    from rowbag.types import Pose2D, SolveStatus

    nmpc = RejectingNmpc()
    mission = bare_mission(nmpc=nmpc)
    outs = []
    for k, reject in enumerate([False, True, False, False]):
        nmpc.reject = reject
        outs.append(mission.tick(MissionInput(1.0 + 0.1 * k, ok_rows(), Pose2D(0.04 * k, 0.0, 0.0))))
    assert [o.control.status for o in outs] == [SolveStatus.OK, SolveStatus.BAD_INPUT, SolveStatus.OK, SolveStatus.OK]
    assert outs[1].control.v == pytest.approx(0.2) and outs[1].state == "navigating"  # decayed, not stopped
    assert "fallback_start" not in kinds(mission.events.events) and nmpc.calls == 4  # one solve per frame


def test_run_of_bad_input_starts_the_fallback_towards_the_last_accepted_lane_centre():
    """Accepted lines at x = 0 (lane centre on the rover), then crossed lines whose 'centre' lies
    0.65 m to the left: after mission.fallback_after_s of rejections the fallback takes over,
    towards the accepted centre; accepted lines hand back to the NMPC."""
    from rowbag.mission.tree import MissionInput
    from rowbag.types import Pose2D

    nmpc = RejectingNmpc()
    mission = bare_mission(nmpc=nmpc)
    assert mission.tick(MissionInput(1.0, ok_rows(), Pose2D(0.0, 0.0, 0.0))).control.source == "nmpc"
    nmpc.reject = True
    here = Pose2D(0.3, 0.0, 0.0)
    outs = [mission.tick(MissionInput(t, crossed_rows(t), here)) for t in (1.1, 1.2, 1.35, 1.45)]
    assert [o.control.source for o in outs] == ["safe", "safe", "fallback", "fallback"]
    start = mission.events.of_kind("fallback_start")[0]
    assert start.stamp == 1.35 and start.data["trigger"] == "nmpc_bad_input" and start.data["status"] == "ok"
    assert start.data["goal"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)  # not the rejected centre (0.3, 0.65)
    assert outs[-1].control.v < 0  # reversing to the goal behind
    nmpc.reject = False
    back = mission.tick(MissionInput(1.55, ok_rows(), here))
    assert back.control.source == "nmpc" and back.state == "navigating"
    assert mission.events.of_kind("fallback_end")[-1].data["reason"] == "rows_seen"


def test_bad_input_that_never_clears_is_a_mission_failure_not_a_standstill():
    from rowbag.mission.tree import MissionInput
    from rowbag.types import Pose2D

    nmpc = RejectingNmpc()
    mission = bare_mission(nmpc=nmpc)
    mission.tick(MissionInput(0.0, ok_rows(), Pose2D(0.0, 0.0, 0.0)))
    nmpc.reject = True
    pose, dt = Pose2D(0.0, 0.0, 0.0), 0.1
    outs = []
    for k in range(1, 300):
        out = mission.tick(MissionInput(k * dt, crossed_rows(k * dt), pose))
        outs.append(out)
        pose = Pose2D(pose.x + out.control.v * dt * math.cos(pose.yaw), pose.y + out.control.v * dt * math.sin(pose.yaw), pose.yaw + out.control.w * dt)
    ev = mission.events.events
    assert kinds(ev).count("fallback_start") == 1 and kinds(ev).count("failure") == 1
    failure = mission.events.of_kind("failure")[0]
    assert failure.data["reason"] == "rows still unusable after the fallback manoeuvre"
    assert failure.stamp <= 0.2 + CFG.fallback.timeout + CFG.mission.recovery_wait_s + 0.2
    assert outs[-1].state == "failed" and mission.finished and outs[-1].control.v == 0.0


def test_bad_input_alternating_with_misaligned_rows_still_reaches_the_fallback():
    """One run: a misaligned frame does not restart the count of frames without drivable lines."""
    from rowbag.mission.tree import MissionInput
    from rowbag.types import Pose2D, RowResult

    nmpc = RejectingNmpc()
    mission = bare_mission(nmpc=nmpc)
    mission.tick(MissionInput(0.0, ok_rows(), Pose2D(0.0, 0.0, 0.0)))
    nmpc.reject = True
    rows = [crossed_rows(), RowResult(0.0, RowStatus.MISALIGNED)] * 3
    outs = [mission.tick(MissionInput(0.1 * (k + 1), r, Pose2D(0.0, 0.0, 0.0))) for k, r in enumerate(rows)]
    assert "fallback" in [o.control.source for o in outs]


def test_coast_command_follows_the_row_heading_with_a_bounded_yaw_rate():
    from rowbag.mission.approach import coast_command

    assert coast_command(0.4, -0.1, 0.0, 1.0, 0.3, 0.35) == pytest.approx((0.4, 0.1))
    assert coast_command(0.4, -0.37, 0.0, 1.0, 0.3, 0.35) == pytest.approx((0.0, 0.3))  # turn first
    assert coast_command(0.4, 3.1, -3.1, 1.0, 0.3, 0.35) == pytest.approx((0.4, 2 * math.pi - 6.2))  # short arc
    assert coast_command(0.4, 0.0, 0.0, 1.0, 0.3, 0.35) == (0.4, 0.0)


def test_coasting_after_a_swerve_turns_back_to_the_row_instead_of_driving_on():
    """Rows drop out while the rover points 0.37 rad (21°) right of the row: it turns back to the
    row direction (bounded yaw rate) before coasting on, never straight on at its own heading."""
    from rowbag.mission.tree import MissionInput
    from rowbag.types import Pose2D, RowResult

    mission = bare_mission()
    mission.tick(MissionInput(0.0, ok_rows(), Pose2D(0.0, 0.0, 0.0)))
    cfg = CFG.mission
    out = mission.tick(MissionInput(0.1, RowResult(0.1, RowStatus.EMPTY), Pose2D(0.04, 0.0, -0.37)))
    assert out.control.source == "coast" and out.control.v == 0.0 and out.control.w == pytest.approx(cfg.coast_w_max)
    out = mission.tick(MissionInput(0.2, RowResult(0.2, RowStatus.EMPTY), Pose2D(0.04, 0.0, -0.1)))
    assert out.control.v == pytest.approx(0.4) and out.control.w == pytest.approx(cfg.coast_k_heading * 0.1)


def test_one_sided_lines_do_not_turn_the_row_frame():
    """one_side lines share one slope (they always 'agree'): a wrong border must not drag the
    frame, and with it the heading check, round with the rover."""
    from rowbag.mission.tree import MissionInput
    from rowbag.types import Line, Pose2D

    mission = bare_mission()
    mission.tick(MissionInput(0.0, ok_rows(), Pose2D(0.0, 0.0, 0.0)))
    skew = ok_rows(left=Line(0.4, 1.25), right=Line(0.4, -1.25), status=RowStatus.ONE_SIDE)
    for k in range(1, 40):
        mission.tick(MissionInput(0.1 * k, skew, Pose2D(0.0, 0.0, 0.0)))
    assert mission.mem.row_frame.heading == 0.0


def test_row_frame_turns_at_most_at_the_configured_rate():
    from rowbag.mission.approach import RowFrame
    from rowbag.mission.tree import MissionInput
    from rowbag.types import Line, Pose2D

    assert RowFrame(0.0, 0.0, 0.0).follow(1.0, 0.5, 0.01).heading == pytest.approx(0.01)
    mission = bare_mission(CFG.replace(mission={"row_heading_tau": 0.1}))
    mission.tick(MissionInput(0.0, ok_rows(), Pose2D(0.0, 0.0, 0.0)))
    turned = ok_rows(left=Line(0.2, 1.25), right=Line(0.2, -1.25))  # agree, both borders seen
    for k in range(1, 11):
        mission.tick(MissionInput(0.1 * k, turned, Pose2D(0.0, 0.0, 0.0)))
    assert mission.mem.row_frame.heading == pytest.approx(CFG.mission.row_heading_max_rate * 1.0)


def test_fallback_goal_takes_the_row_heading_and_ignores_lines_far_off_the_row():
    from rowbag.mission.tree import MissionInput
    from rowbag.types import Line, Pose2D, RowResult

    mission = bare_mission()
    mission.tick(MissionInput(0.0, ok_rows(), Pose2D(0.0, 0.0, 0.0)))
    # accepted lines, rover 0.2 rad left of the row and 0.1 m left of the centre: goal on the
    # lane centre, with the row frame's heading (not the lines' own)
    tilted = ok_rows(left=Line(-0.15, 1.15), right=Line(-0.15, -1.35))
    mission.tick(MissionInput(0.1, tilted, Pose2D(0.5, 0.1, 0.2)))
    goal = mission.mem.last_good_goal
    assert goal.yaw == mission.mem.row_frame.heading and abs(goal.y) < 0.05
    # lines 40° off the row (rover 0.2 rad right, lines +0.5 rad): not a goal
    skew = ok_rows(left=Line(0.55, 1.25), right=Line(0.55, -1.25))
    mission.tick(MissionInput(0.2, skew, Pose2D(0.6, 0.0, 0.2)))
    assert mission.mem.last_good_goal == goal
    mission.tick(MissionInput(0.3, RowResult(0.3, RowStatus.MISALIGNED), Pose2D(0.6, 0.0, 0.2)))
    out = mission.tick(MissionInput(0.5, RowResult(0.5, RowStatus.MISALIGNED), Pose2D(0.6, 0.0, 0.2)))
    assert out.control.source == "fallback"
    assert mission.events.of_kind("fallback_start")[0].data["goal"] == pytest.approx([goal.x, goal.y, goal.yaw], abs=1e-6)


def test_fallback_hands_back_only_once_the_rover_faces_along_the_row_again():
    """Hysteresis: after a heading fallback (beyond max_heading_error_deg) the NMPC takes over
    again only within resume_heading_error_deg, not at the edge of the limit."""
    from rowbag.mission.tree import MissionInput
    from rowbag.types import Pose2D

    mission = bare_mission()
    mission.tick(MissionInput(0.0, ok_rows(), Pose2D(0.0, 0.0, 0.0)))
    cfg = CFG.mission
    over, between, near = (math.radians(d) for d in (cfg.max_heading_error_deg + 5, (cfg.max_heading_error_deg + cfg.resume_heading_error_deg) / 2, cfg.resume_heading_error_deg - 5))
    seq = [(0.1, over), (0.2, over), (0.35, over), (0.45, between), (0.55, between), (0.65, near)]
    outs = [mission.tick(MissionInput(t, ok_rows(), Pose2D(0.0, 0.0, yaw))) for t, yaw in seq]
    assert [o.control.source for o in outs] == ["hold", "hold", "fallback", "fallback", "fallback", "nmpc"]
    # without a fallback running, the wide limit applies
    assert mission.tick(MissionInput(0.75, ok_rows(), Pose2D(0.0, 0.0, between))).control.source == "nmpc"


@pytest.mark.parametrize("change", [{"coast_w_max": -0.1}, {"resume_heading_error_deg": 200.0}, {"row_heading_max_rate": -1.0}])
def test_out_of_range_mission_parameters_are_config_errors(change):
    from rowbag.errors import ConfigError

    with pytest.raises(ConfigError, match="mission."):
        bare_mission(CFG.replace(mission=change))


class StuckNmpc(FakeNmpc):
    """FakeNmpc that commands v = 0 (a plan that stops in front of something) while ``stuck``."""

    def __init__(self) -> None:
        super().__init__()
        self.stuck = True

    def solve(self, lane_left, lane_right, obstacles=None, last_cmd=(0.0, 0.0), pose=None, view=None):
        from rowbag.types import ControlResult, SolveStatus

        if self.stuck:
            return ControlResult(0.0, 0.0, SolveStatus.OK, source="nmpc")
        return super().solve(lane_left, lane_right, obstacles, last_cmd)


def _drive(mission, t0, seconds, pose, rows=None):
    """Tick at 10 Hz for ``seconds`` from ``pose``, the rover following each command exactly
    (unicycle); returns (outputs, final pose)."""
    from rowbag.mission.tree import MissionInput
    from rowbag.types import Pose2D

    outs = []
    for k in range(int(round(seconds / 0.1))):
        out = mission.tick(MissionInput(t0 + 0.1 * k, rows or ok_rows(), pose))
        outs.append(out)
        v, w = out.control.v, out.control.w
        pose = Pose2D(pose.x + 0.1 * v * math.cos(pose.yaw), pose.y + 0.1 * v * math.sin(pose.yaw), pose.yaw + 0.1 * w)
    return outs, pose


def _line_in(pose, b):
    from rowbag.types import Line

    return Line(-math.tan(pose.yaw), (b - pose.y) / math.cos(pose.yaw))


def test_standstill_in_row_navigation_is_blocked_then_fallback_then_failure():
    """NMPC at v = 0 on usable lines: after mission.blocked_after_s a counted "blocked" event and
    the fallback (trigger "blocked") backs the rover off by mission.blocked_backoff; standing
    still again fails the mission (one recovery)."""
    from rowbag.types import Pose2D

    mission = bare_mission(nmpc=StuckNmpc())
    after, back = CFG.mission.blocked_after_s, CFG.mission.blocked_backoff
    outs, pose = _drive(mission, 1.0, after - 0.3, Pose2D(0.0, 0.0, 0.0))
    assert {o.state for o in outs} == {"navigating"} and "blocked" not in kinds(mission.events.events)
    outs, pose = _drive(mission, 1.0 + after - 0.3, 12.0, pose)
    ev = mission.events.events
    blocked = [e for e in ev if e.kind == "blocked"]
    assert blocked[0].data == {"count": 1, "recovery": "fallback", "still_s": pytest.approx(after, abs=0.11)}
    start = next(e for e in ev if e.kind == "fallback_start")
    assert start.data["trigger"] == "blocked" and start.stamp == blocked[0].stamp
    assert start.data["goal"] == pytest.approx([-back, 0.0, 0.0], abs=1e-6)
    assert any(o.control.v < 0 for o in outs if o.state == "fallback")  # it reverses
    assert "fallback_end" in kinds(ev) and abs(pose.x + back) < CFG.fallback.position_tolerance + 0.02
    # the NMPC stands still again: the second block fails the mission
    _drive(mission, 1.0 + after + 11.7, after + 1.0, pose)
    ev = mission.events.events
    assert [(e.data["count"], e.data["recovery"]) for e in ev if e.kind == "blocked"] == [(1, "fallback"), (2, "failure")]
    failure = [e for e in ev if e.kind == "failure"]
    assert len(failure) == 1 and failure[0].data["reason"].startswith("blocked")
    assert mission.state == "failed" and mission.finished


def test_blocked_count_resets_after_travel_and_a_disabled_guard_never_blocks():
    from rowbag.types import Pose2D

    nmpc = StuckNmpc()
    mission = bare_mission(nmpc=nmpc)
    after = CFG.mission.blocked_after_s
    _, pose = _drive(mission, 1.0, after + 6.0, Pose2D(0.0, 0.0, 0.0))  # blocked once, backed off (~5 s)
    assert kinds(mission.events.events)[-1] == "fallback_end"
    nmpc.stuck = False  # drives on (FakeNmpc: 0.4 m/s) past blocked_clear_distance from the block
    _, pose = _drive(mission, 1.0 + after + 6.0, 10.0, pose)
    assert pose.x > CFG.mission.blocked_clear_distance
    nmpc.stuck = True
    _drive(mission, 1.0 + after + 16.0, after + 0.5, pose)
    ev = mission.events.events
    assert [e.data["count"] for e in ev if e.kind == "blocked"] == [1, 1]  # a new place: count reset
    assert "failure" not in kinds(ev)
    # disabled guard: standing still stays a plain standstill
    quiet = bare_mission(cfg=CFG.replace(mission={"blocked_after_s": 0.0}), nmpc=StuckNmpc())
    _drive(quiet, 1.0, 3 * after, Pose2D(0.0, 0.0, 0.0))
    assert "blocked" not in kinds(quiet.events.events) and quiet.state == "navigating"


class RecordingStuckNmpc(StuckNmpc):
    def __init__(self) -> None:
        super().__init__()
        self.lanes = []

    def solve(self, lane_left, lane_right, obstacles=None, last_cmd=(0.0, 0.0), pose=None, view=None):
        self.lanes.append((lane_left.b, lane_right.b))
        return super().solve(lane_left, lane_right, obstacles, last_cmd, pose)


def test_blocked_in_the_right_lane_backs_off_to_the_row_gap_centre_and_drives_the_whole_gap():
    """Right lane (lane lines: centre line and right border + 0.3 m, rover on the lane centre):
    the block's fallback goal is the centre of the whole gap (0.475 m left) blocked_backoff
    behind, and the NMPC then gets the lines of the whole gap (both borders + 0.3 m) until the
    rover has travelled blocked_clear_distance from the block."""
    from rowbag.types import Pose2D, RowResult

    def right_lane(pose):  # borders at y = 1.425 and y = -1.075 in the odometry frame
        return RowResult(0.0, RowStatus.OK, _line_in(pose, 1.425), _line_in(pose, -1.075), _line_in(pose, 0.175),
                         _line_in(pose, -0.775), 2.5)

    nmpc = RecordingStuckNmpc()
    mission = bare_mission(nmpc=nmpc)
    after = CFG.mission.blocked_after_s
    pose, t = Pose2D(0.0, -0.3, 0.0), 1.0
    for _ in range(int(round((after + 10.0) / 0.1))):
        (out,), pose = _drive(mission, t, 0.1, pose, right_lane(pose))
        t += 0.1
    ev = mission.events.events
    (blocked,) = [e for e in ev if e.kind == "blocked"]
    assert blocked.data["recovery"] == "full_row"
    start = next(e for e in ev if e.kind == "fallback_start")
    assert start.data["goal"] == pytest.approx([-CFG.mission.blocked_backoff, 0.175, 0.0], abs=1e-6)
    k_block = int(round((blocked.stamp - 1.0) / 0.1))
    assert nmpc.lanes[0] == pytest.approx((0.475, -0.475))
    assert nmpc.lanes[k_block - 1] == pytest.approx((0.475, -0.475))
    b_l, b_r = nmpc.lanes[-1]
    assert b_l - b_r == pytest.approx(1.9, abs=0.01)  # the whole gap: borders 2.5 m apart, 0.3 m in
    nmpc.stuck = False  # it drives on; once blocked_clear_distance from the block, the right lane is back
    for _ in range(100):
        (out,), pose = _drive(mission, t, 0.1, pose, right_lane(pose))
        t += 0.1
    assert pose.x > CFG.mission.blocked_clear_distance
    b_l, b_r = nmpc.lanes[-1]
    assert b_l - b_r == pytest.approx(0.95, abs=0.05)  # the right lane again (not the 1.9 m gap)


def test_row_gap_lanes_undo_the_side_lane_with_the_same_margin():
    from rowbag.mission.approach import row_gap_lanes
    from rowbag.perceive.lines import choose_lane, with_margin
    from rowbag.types import Line

    left, right = Line(0.2, 1.3), Line(0.1, -1.1)
    middle = with_margin(left, right, 0.3)
    for lane in ("right", "left", "middle"):
        wide = row_gap_lanes(left, right, *choose_lane(*middle, lane))
        assert [v for w in wide for v in (w.a, w.b)] == pytest.approx([v for m in middle for v in (m.a, m.b)]), lane


def test_standstill_without_drivable_lines_fails_at_once_without_a_blind_fallback():
    """Stopped, then coasting at v = 0 with the rows out of view: the block fails the mission
    (no lane centre to back off to; the fallback would drive blind)."""
    from rowbag.mission.tree import MissionInput
    from rowbag.types import Pose2D, RowResult

    mission = bare_mission(nmpc=StuckNmpc())
    here = Pose2D(0.0, 0.0, 0.0)
    for k in range(10):
        mission.tick(MissionInput(1.0 + 0.1 * k, ok_rows(), here))
    for k in range(int(round(CFG.mission.blocked_after_s / 0.1)) + 2):
        out = mission.tick(MissionInput(2.0 + 0.1 * k, RowResult(2.0 + 0.1 * k, RowStatus.EMPTY), here))
    ev = mission.events.events
    (blocked,) = [e for e in ev if e.kind == "blocked"]
    assert blocked.data["recovery"] == "failure" and "fallback_start" not in kinds(ev)
    (failure,) = [e for e in ev if e.kind == "failure"]
    assert failure.data["reason"] == "blocked: standing still without drivable lane lines"
    assert out.state == "failed" and out.control.v == 0.0


def test_fallback_frames_pause_the_standstill_clock():
    """3 s standing still in row navigation, 4 s of fallback frames, then standing still again:
    only the row-navigation frames count, so the block comes 2 s after the fallback, not in it
    (a clock started with the standstill would fire 2 s into the fallback)."""
    from rowbag.mission.tree import MissionOutput, command

    mission = bare_mission(nmpc=StuckNmpc())
    mem, row = mission.mem, ok_rows()
    mem.row_ok = True
    t = 1.0

    def frames(n: int, state: str, v: float = 0.0) -> list[bool]:
        nonlocal t
        fired = []
        for _ in range(n):
            mem.output = MissionOutput(command(v, 0.0, "nmpc" if state == "navigating" else state), state)
            mem.track_standstill(t, None)
            fired.append(mem.check_blocked(t, row, None))
            t += 0.1
        return fired

    assert not any(frames(31, "navigating"))  # 3.0 s counted
    assert not any(frames(40, "fallback"))
    assert mem.still_s == pytest.approx(3.0)
    fired = frames(21, "navigating")
    assert fired.index(True) == 20  # 3.0 s + 20 frames of 0.1 s
    (blocked,) = [e for e in mission.events.events if e.kind == "blocked"]
    assert blocked.data["still_s"] == pytest.approx(CFG.mission.blocked_after_s)
    mem.blocked = False
    assert not any(frames(10, "navigating", v=0.3)) and mem.still_s == 0.0  # moving ends the run
