"""Lines the mission may trust (issue 14): it starts and fixes the row frame on confident lines
only, drives low-confidence lines for a bounded time and only along the row frame, and stops a
coast or the fallback for what stands on the rover's straight path (the path guard)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rowbag.config import Config
from rowbag.mission.tree import MissionInput
from rowbag.types import Line, Pose2D, RowResult, RowStatus
from tests.test_mission import CFG, bare_mission, kinds, ok_rows


def low(stamp=0.0, a=0.0, status=RowStatus.ONE_SIDE, direction=False):
    """Usable lines below rows.min_confidence, pointing atan(a) off the rover's heading;
    ``direction``: their direction alone is below it too."""
    r = ok_rows(stamp, Line(a, 1.25), Line(a, -1.25), status)
    r.confidence, r.low_confidence, r.low_direction_confidence = 0.03, True, direction
    return r


def trusted(stamp=0.0, a=0.0):
    r = ok_rows(stamp, Line(a, 1.25), Line(a, -1.25))
    r.confidence = 0.8
    return r


def test_the_mission_waits_for_confident_lines_and_fixes_the_row_frame_on_them():
    """A first fit from two trunks 30° off the row must neither start the mission nor set the row
    direction: the rover waits, then starts on the first confident lines, with their heading."""
    mission = bare_mission()
    here = Pose2D(0.0, 0.0, 0.0)
    for k in range(5):
        out = mission.tick(MissionInput(0.1 * k, low(0.1 * k, a=-0.58, status=RowStatus.OK, direction=True), here))
        assert out.state == "waiting" and out.control.v == 0.0
    assert mission.mem.row_frame is None and "start" not in kinds(mission.events.events)
    out = mission.tick(MissionInput(0.5, low(0.5, a=0.05), here))  # one-sided: direction known
    assert out.state == "navigating" and kinds(mission.events.events) == ["start"]
    assert mission.mem.row_frame.heading == pytest.approx(math.atan(0.05))


def test_low_confidence_lines_are_driven_slowly_for_a_bounded_time_then_the_mission_fails():
    mission = bare_mission()
    here = Pose2D(0.0, 0.0, 0.0)
    mission.tick(MissionInput(0.0, trusted(0.0), here))
    limit = CFG.mission.low_confidence_max_s
    outs = [mission.tick(MissionInput(0.1 * k, low(0.1 * k), here)) for k in range(1, int(limit / 0.1) + 4)]
    driven = [o for o in outs if o.control.source == "nmpc"]
    assert len(driven) == pytest.approx(limit / 0.1, abs=1)  # 3 s from the first low frame
    assert all(o.control.v <= CFG.mission.low_confidence_v + 1e-9 for o in driven)
    assert outs[-1].state == "failed" and outs[-1].control.v == 0.0
    (failure,) = [e for e in mission.events.events if e.kind == "failure"]
    assert failure.data["reason"] == f"row lines below rows.min_confidence for {limit:g} s of driving"
    assert "fallback_start" not in kinds(mission.events.events)  # no manoeuvre on doubtful lines


def test_rows_lost_before_a_lane_centre_was_seen_coast_along_the_row_frame_not_fail_the_mission():
    """Started on lines whose direction is confident but whose lane centre is not (one trunk per
    border): a frame without rows has no lane centre to fall back to, but the row frame's
    heading is known, so the rover coasts along it (a camera at a row entrance sees more trees
    from inside the row) and drives on the NMPC when the lines come back."""
    mission = bare_mission()
    here = Pose2D(0.0, 0.0, math.radians(5.0))
    out = mission.tick(MissionInput(0.0, low(0.0, a=-math.tan(math.radians(5.0))), here))
    assert out.state == "navigating" and mission.mem.last_good_goal is None
    assert mission.mem.row_frame is not None and mission.mem.row_frame.heading == pytest.approx(0.0, abs=1e-9)
    v_row = mission.mem.last_row_v
    assert 0.0 < v_row <= CFG.mission.low_confidence_v + 1e-9
    for k in (1, 2, 3):
        out = mission.tick(MissionInput(0.1 * k, RowResult(0.1 * k, RowStatus.NO_ROW), here))
        assert out.state == "navigating" and out.control.source == "coast"
        assert out.control.v == pytest.approx(v_row) and out.control.w < 0.0  # turning back onto the row
    out = mission.tick(MissionInput(0.4, low(0.4), here))
    assert out.control.source == "nmpc" and out.control.v > 0.0
    assert "failure" not in kinds(mission.events.events)


def test_rows_lost_without_a_row_frame_hold_the_rover():
    """Started by the start topic on lines that set no row frame (direction not confident):
    nothing to coast along, so the rover holds still until lines come back."""
    mission = bare_mission(CFG.replace(mission={"start_on_topic": True}))
    here = Pose2D(0.0, 0.0, 0.0)
    mission.request_start()
    out = mission.tick(MissionInput(0.0, low(0.0, direction=True), here))
    assert out.state == "navigating" and mission.mem.row_frame is None
    for k in (1, 2, 3):
        out = mission.tick(MissionInput(0.1 * k, RowResult(0.1 * k, RowStatus.NO_ROW), here))
        assert out.state == "navigating" and out.control.source == "hold" and out.control.v == 0.0
    assert "failure" not in kinds(mission.events.events)


def test_confident_lines_in_between_restart_the_low_confidence_clock():
    mission = bare_mission()
    here = Pose2D(0.0, 0.0, 0.0)
    t = 0.0
    mission.tick(MissionInput(t, trusted(t), here))
    for _ in range(5):  # 2 s low, one confident frame, ... for 10 s: never past the limit
        for _ in range(20):
            t += 0.1
            out = mission.tick(MissionInput(t, low(t), here))
            assert out.control.source == "nmpc"
        t += 0.1
        mission.tick(MissionInput(t, trusted(t), here))
    assert "failure" not in kinds(mission.events.events)


def test_low_confidence_lines_far_off_the_row_frame_are_taken_as_no_row():
    """Lines 25° off the row direction fixed on confident lines (e.g. across the trunks at a row
    end) are not steered along: the rover coasts along the row frame, the end-of-row counters
    run and the low-confidence clock does not; 10° off, they are driven."""
    mission = bare_mission()
    mission.tick(MissionInput(0.0, trusted(0.0), Pose2D(0.0, 0.0, 0.0)))
    out = mission.tick(MissionInput(0.1, low(0.1, a=math.tan(math.radians(25))), Pose2D(0.04, 0.0, 0.0)))
    assert out.control.source == "coast" and out.control.v > 0.0 and out.control.w == pytest.approx(0.0)
    out = mission.tick(MissionInput(0.2, low(0.2, a=math.tan(math.radians(10))), Pose2D(0.08, 0.0, 0.0)))
    assert out.control.source == "nmpc"


def test_doubtful_lines_at_the_row_end_end_the_row_instead_of_failing_the_mission():
    mission = bare_mission()
    mission.tick(MissionInput(0.0, trusted(0.0), Pose2D(0.0, 0.0, 0.0)))
    junk = math.tan(math.radians(-52))
    x = 0.0
    for k in range(1, 120):  # 12 s of junk lines across the row end, coasting at 0.4 m/s
        x += 0.04
        out = mission.tick(MissionInput(0.1 * k, low(0.1 * k, a=junk), Pose2D(x, 0.0, 0.0)))
    ev = kinds(mission.events.events)
    assert "end_of_row" in ev and "failure" not in ev and out.control.v == 0.0


def test_the_fallback_goal_comes_from_trusted_lines_only():
    mission = bare_mission()
    mission.tick(MissionInput(0.0, trusted(0.0), Pose2D(0.0, 0.0, 0.0)))
    goal = mission.mem.last_good_goal
    mission.tick(MissionInput(0.1, low(0.1, a=0.1), Pose2D(0.04, -0.5, 0.0)))
    assert mission.mem.last_good_goal == goal


def test_a_coast_stops_for_a_path_guard_point_ahead():
    """Rows out of view, a trunk 0.6 m ahead on the rover's path (within the guard radius of the
    axis): the coast stops; the same trunk 0.5 m to the side does not stop it."""
    mission = bare_mission()
    here = Pose2D(0.0, 0.0, 0.0)
    mission.tick(MissionInput(0.0, trusted(0.0), here))
    blocked = RowResult(0.1, RowStatus.EMPTY, path_obstacles=np.array([[0.6, 0.1]], np.float32))
    out = mission.tick(MissionInput(0.1, blocked, here))
    assert out.control.source == "coast" and out.control.v == 0.0
    aside = RowResult(0.2, RowStatus.EMPTY, path_obstacles=np.array([[0.6, 0.5]], np.float32))
    out = mission.tick(MissionInput(0.2, aside, here))
    assert out.control.source == "coast" and out.control.v > 0.0


def test_the_fallback_stops_forward_motion_for_a_path_guard_point():
    """The fallback steers by odometry, not by the lane lines: with a trunk just ahead it turns
    on the spot but does not drive on."""
    mission = bare_mission()
    here = Pose2D(0.0, 0.0, 0.0)
    mission.tick(MissionInput(0.0, trusted(0.0), here))
    mission.tick(MissionInput(0.1, trusted(0.1), Pose2D(-1.0, 0.0, 0.0)))  # goal 1 m behind the next pose
    ahead = np.array([[0.5, 0.0]], np.float32)
    outs = []
    for k in range(2, 8):  # misaligned rows: hold, then the fallback towards the goal (ahead)
        row = RowResult(0.1 * k, RowStatus.MISALIGNED, path_obstacles=ahead)
        outs.append(mission.tick(MissionInput(0.1 * k, row, Pose2D(-2.0, 0.0, 0.0))))
    fb = [o for o in outs if o.control.source == "fallback"]
    assert fb and all(o.control.v <= 0.0 for o in fb)


def test_coast_mode_still_takes_low_confidence_lines_as_measured():
    cfg = Config().replace(mission={"low_confidence": "coast"})
    mission = bare_mission(cfg)
    here = Pose2D(0.0, 0.0, 0.0)
    out = mission.tick(MissionInput(0.0, low(0.0, status=RowStatus.OK, direction=True), here))
    assert out.state == "navigating"
    for k in range(1, 50):
        out = mission.tick(MissionInput(0.1 * k, low(0.1 * k), here))
    assert out.control.source == "nmpc" and "failure" not in kinds(mission.events.events)
