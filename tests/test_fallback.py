"""Fallback controller (thesis 5.1) closed loop on a kinematic rover."""

import math

import numpy as np
import pytest

from rowbag.config import FallbackConfig
from rowbag.control.fallback import FallbackController, lane_centre_pose
from rowbag.geometry import wrap_angle
from rowbag.control.unicycle import rk4_step, state_from_pose, yaw_of
from rowbag.types import Line, Pose2D

CFG = FallbackConfig()
DT = 0.1


def _drive(fb: FallbackController, pose: Pose2D, max_steps: int = 400):
    state = state_from_pose(pose.x, pose.y, pose.yaw)
    t = 0.0
    cmds = []
    for _ in range(max_steps):
        now = Pose2D(float(state[0]), float(state[1]), float(yaw_of(state[2], state[3])))
        v, w, done = fb.step(now, stamp=t)
        cmds.append((v, w))
        if done:
            return now, np.array(cmds)
        state = rk4_step(state, np.array([v, w]), DT)
        t += DT
    return None, np.array(cmds)


def test_lane_centre_pose_is_foot_point_with_row_yaw():
    # rover at (2, 1) facing +y; lane mid line in rover frame: y = 0.5 (parallel to rover x)
    g = lane_centre_pose(Line(0.0, 1.5), Line(0.0, -0.5), Pose2D(2.0, 1.0, math.pi / 2))
    assert (g.x, g.y, g.yaw) == pytest.approx((1.5, 1.0, math.pi / 2))
    g = lane_centre_pose(Line(1.0, 1.0), Line(1.0, -1.0), Pose2D(0.0, 0.0, 0.0))
    assert (g.x, g.y, g.yaw) == pytest.approx((0.0, 0.0, math.pi / 4))


def test_recovers_to_goal_behind_then_aligns_with_row():
    # rover drove 0.6 m past the last good centre and turned 60 deg towards the vines
    goal = Pose2D(0.0, 0.0, 0.0)
    start = Pose2D(0.5, 0.3, math.radians(60))
    fb = FallbackController(CFG)
    fb.start(goal, start, stamp=0.0)
    assert fb.active
    end, cmds = _drive(fb, start)
    assert end is not None and not fb.failed and fb.phase == "done"
    assert math.hypot(end.x - goal.x, end.y - goal.y) <= CFG.position_tolerance + 0.02
    assert abs(wrap_angle(end.yaw - goal.yaw)) <= CFG.yaw_tolerance
    assert np.all(np.abs(cmds[:, 0]) <= CFG.v_max + 1e-12) and np.all(np.abs(cmds[:, 1]) <= CFG.w_max + 1e-12)
    assert cmds[:, 0].min() < 0  # it reversed towards the goal behind it


def test_already_at_goal_only_rotates():
    fb = FallbackController(CFG)
    fb.start(Pose2D(0, 0, 0.0), Pose2D(0.02, 0.0, 1.0), stamp=0.0)
    assert fb.phase == "align"
    end, cmds = _drive(fb, Pose2D(0.02, 0.0, 1.0))
    assert end is not None and np.all(cmds[:, 0] == 0.0)


def test_timeout_is_failure():
    fb = FallbackController(FallbackConfig(timeout=1.0))
    fb.start(Pose2D(5.0, 0, 0), Pose2D(0, 0, 0), stamp=10.0)
    assert fb.step(Pose2D(0, 0, 0), stamp=10.5)[2] is False
    v, w, done = fb.step(Pose2D(0, 0, 0), stamp=11.5)
    assert done and fb.failed and (v, w) == (0.0, 0.0) and not fb.active


def test_cancel_and_idle_step():
    fb = FallbackController(CFG)
    assert fb.step(Pose2D(0, 0, 0)) == (0.0, 0.0, False)
    fb.start(Pose2D(1, 0, 0), Pose2D(0, 0, 0))
    fb.cancel()
    assert not fb.active and fb.step(Pose2D(0, 0, 0)) == (0.0, 0.0, False)


def test_timeout_without_stamps_uses_dt():
    fb = FallbackController(FallbackConfig(timeout=0.5))
    fb.start(Pose2D(5.0, 0, 0), Pose2D(0, 0, 0))
    dones = [fb.step(Pose2D(0, 0, 0), dt=0.1)[2] for _ in range(7)]
    assert dones[-1] and fb.failed and not dones[0]
