import math

import numpy as np
import pytest

from rowbag.control import unicycle as uc


def test_rhs_matches_eq_5_11():
    x = np.array([1.0, 2.0, math.cos(0.3), math.sin(0.3)])
    d = uc.rhs(x, np.array([0.5, 0.2]))
    th = 0.6
    assert d[0] == pytest.approx(0.5 * math.cos(th))
    assert d[1] == pytest.approx(0.5 * math.sin(th))
    assert d[2] == pytest.approx(-0.2 * x[3] / 2)
    assert d[3] == pytest.approx(0.2 * x[2] / 2)


def test_casadi_and_numpy_steps_agree():
    F = uc.rk4_function(0.2)
    rng = np.random.default_rng(0)
    for _ in range(10):
        x = uc.state_from_pose(*rng.uniform(-2, 2, 3))
        u = rng.uniform([-0.4, -1.0], [0.4, 1.0])
        np.testing.assert_allclose(np.asarray(F(x, u)).ravel(), uc.rk4_step(x, u, 0.2), atol=1e-12)


def test_constant_command_follows_exact_arc_and_stays_unit():
    v, w, dt, n = 0.4, 0.5, 0.1, 100
    states = uc.simulate(uc.IDENTITY_STATE, np.tile([v, w], (n, 1)), dt)
    t = n * dt
    r = v / w
    np.testing.assert_allclose(states[-1, :2], [r * math.sin(w * t), r * (1 - math.cos(w * t))], atol=1e-6)
    assert uc.states_to_poses(states)[-1, 2] == pytest.approx(math.atan2(math.sin(w * t), math.cos(w * t)), abs=1e-6)
    np.testing.assert_allclose(np.hypot(states[:, 2], states[:, 3]), 1.0, atol=1e-12)


def test_batch_step_matches_single():
    x = np.stack([uc.state_from_pose(0, 0, 0.1), uc.state_from_pose(1, 2, -2.0)], axis=1)
    u = np.array([[0.3, 0.1], [0.5, -0.7]])
    out = uc.rk4_step(x, u, 0.2)
    for i in range(2):
        np.testing.assert_allclose(out[:, i], uc.rk4_step(x[:, i], u[:, i], 0.2), atol=1e-14)


def test_to_frame_of_expresses_states_relative_to_origin():
    origin = uc.state_from_pose(1.0, 2.0, math.pi / 2)
    s = uc.state_from_pose(1.0, 3.0, math.pi / 2 + 0.2)
    rel = uc.to_frame_of(s[None], origin)[0]
    np.testing.assert_allclose(rel[:2], [1.0, 0.0], atol=1e-12)
    assert uc.yaw_of(rel[2], rel[3]) == pytest.approx(0.2)
    np.testing.assert_allclose(uc.to_frame_of(origin[None], origin)[0], uc.IDENTITY_STATE, atol=1e-12)


def test_yaw_roundtrip_covers_all_quadrants():
    for yaw in np.linspace(-3.1, 3.1, 13):
        s = uc.state_from_pose(0, 0, yaw)
        assert uc.states_to_poses(s[None])[0, 2] == pytest.approx(yaw)
