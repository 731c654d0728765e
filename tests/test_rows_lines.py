"""Line algebra of thesis 5.2.1: fits, eq. 5.1-5.6, misalignment, obstacle thinning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rowbag.perceive import lines, obstacles
from rowbag.types import Line


def test_weighted_fit_recovers_line_and_ignores_zero_weight_outliers():
    x = np.linspace(0.5, 5.0, 40)
    y = 0.1 * x + 1.2
    y[5] += 3.0
    w = np.ones_like(x)
    w[5] = 0.0
    fit = lines.fit_line(x, y, w)
    assert fit.a == pytest.approx(0.1, abs=1e-9) and fit.b == pytest.approx(1.2, abs=1e-9)


def test_width_update_is_eq_5_1_as_intended():
    assert lines.update_width(2.5, 2.0, 0.1) == pytest.approx(0.9 * 2.5 + 0.1 * 2.0)
    w = 2.5
    for _ in range(200):
        w = lines.update_width(w, 2.2, 0.1)
    assert w == pytest.approx(2.2, abs=1e-6)


@pytest.mark.parametrize("a", [0.0, 0.3, -0.7])
def test_one_side_lines_are_parallel_at_the_tracked_width(a):
    right = Line(a, -1.1)
    left = lines.left_from_right(right, 2.4)  # eq. 5.2, geometric form
    assert left.a == a and left.b > right.b
    assert lines.distance_to(right, np.array([0.0]), np.array([left.b]))[0] == pytest.approx(2.4)
    back = lines.right_from_left(left, 2.4)  # eq. 5.3
    assert back.a == a and back.b == pytest.approx(right.b)


def test_safety_margin_moves_each_border_exactly_rm_towards_the_lane():
    left, right = Line(0.2, 1.3), Line(0.2, -1.2)
    ml, mr = lines.with_margin(left, right, 0.3)  # eq. 5.4
    assert (ml.a, mr.a) == (0.2, 0.2)
    k = math.sqrt(1 + 0.04)
    assert ml.b == pytest.approx(1.3 - 0.3 * k) and mr.b == pytest.approx(-1.2 + 0.3 * k)
    assert lines.distance_to(left, np.array([0.0]), np.array([ml.b]))[0] == pytest.approx(0.3)


def test_lane_choice_eq_5_5_and_5_6():
    left, right = Line(0.1, 1.0), Line(-0.1, -1.0)
    assert lines.choose_lane(left, right, "middle") == (left, right)
    ll, rr = lines.choose_lane(left, right, "right")
    assert rr == right and ll == Line(0.0, 0.0)
    ll, rr = lines.choose_lane(left, right, "left")
    assert ll == left and rr == Line(0.0, 0.0)


def test_misaligned_threshold():
    assert not lines.is_misaligned(Line(math.tan(math.radians(50)), 0), 55.0)
    assert lines.is_misaligned(Line(-math.tan(math.radians(60)), 0), 55.0)


def test_width_weight_discounts_points_off_the_tracked_width():
    w = lines.Weights(k_range=0.3, k_width=50.0)
    x, y = np.array([2.0, 2.0]), np.array([1.0, 1.0])
    on, off = w.of(x, y, np.array([0.0, 0.8]))
    assert on / off > 10


def test_obstacles_inside_lane_with_margin():
    left, right = Line(0.0, 1.0), Line(0.0, -1.0)
    pts = np.array([[1.0, 0.0], [1.0, 0.97], [1.0, -0.97], [1.0, 1.5], [2.0, 0.5]], np.float32)
    out = obstacles.lane_obstacles(pts, left, right, margin=0.05, max_count=10)
    np.testing.assert_allclose(out, [[1.0, 0.0], [2.0, 0.5]])


def test_thinning_is_bounded_keeps_nearest_and_is_deterministic():
    rng = np.random.default_rng(3)
    pts = rng.uniform([0.5, -1], [5, 1], (500, 2)).astype(np.float32)
    out = obstacles.thin_nearest(pts, 20)
    assert out.shape == (20, 2)
    d = np.hypot(pts[:, 0], pts[:, 1])
    nearest = pts[np.argsort(d)[:10]]
    np.testing.assert_array_equal(out[:10], nearest)
    assert np.hypot(out[-1, 0], out[-1, 1]) == pytest.approx(d.max())  # coverage to the far end
    np.testing.assert_array_equal(out, obstacles.thin_nearest(pts, 20))
    assert obstacles.thin_nearest(pts[:5], 20).shape == (5, 2)
