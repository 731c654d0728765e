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


# Border points of a frame of the target run seed 100 (D435, 2.9 m before the end of a 20 m
# row; rover frame, m): five tall-grass points 1 m ahead, then the left row's last 0.45 m of
# canopy, whose edge curves outwards; the right row is long and straight.
ROW_END_LEFT = np.array([
    [0.86, 0.14], [0.94, 0.39], [0.96, 0.39], [1.03, 0.38], [1.05, 0.34],
    [2.18, 1.25], [2.23, 1.27], [2.30, 1.25], [2.30, 1.23], [2.36, 1.25], [2.42, 1.28], [2.45, 1.30],
    [2.57, 1.36], [2.63, 1.39]])
ROW_END_RIGHT = np.array([
    [1.49, -0.81], [1.54, -0.80], [1.60, -0.78], [1.63, -0.78], [1.68, -0.77], [1.75, -0.69], [1.77, -0.69],
    [1.84, -0.69], [1.87, -0.68], [1.91, -0.69], [1.96, -0.70], [2.05, -0.67], [2.08, -0.68], [2.12, -0.68],
    [2.16, -0.68], [2.24, -0.59], [2.29, -0.58], [2.30, -0.59], [2.36, -0.65], [2.43, -0.69], [2.48, -0.68],
    [2.53, -0.68], [2.58, -0.66], [2.64, -0.64], [2.70, -0.56], [2.75, -0.55], [2.77, -0.57], [2.83, -0.55],
    [2.89, -0.56], [2.91, -0.56], [2.98, -0.58]])


def test_parallel_fit_takes_the_slope_from_the_longer_border():
    x = np.linspace(0.5, 4.5, 30)
    right = np.column_stack([x, 0.1 * x - 1.0])
    left = np.array([[2.0, 1.0], [2.2, 1.08], [2.4, 1.16]])  # short stub with slope 0.4
    fl, fr = lines.fit_parallel(left, np.ones(3), right, np.ones(30))
    assert fl.a == fr.a
    assert fl.a == pytest.approx(0.1, abs=0.02) and fr.b == pytest.approx(-1.0, abs=0.01)
    assert fl.y(2.2) == pytest.approx(1.08, abs=0.01)  # through the stub's weighted mean


def test_row_end_stub_and_grass_do_not_tilt_the_left_border():
    w = lines.Weights(0.3, 200.0)
    thesis_l, thesis_r = lines.fit_pair(ROW_END_LEFT, ROW_END_RIGHT, 1.83, w, 2)
    assert thesis_l.a > 0.5 and thesis_r.a == pytest.approx(0.164, abs=0.01)  # seed: left tilts
    alone = lines.fit_single(ROW_END_RIGHT, w)
    left, right = lines.fit_pair(ROW_END_LEFT, ROW_END_RIGHT, 1.83, w, 2, max_spread_deg=5.0, short_x_std=0.35)
    assert left.a == right.a and abs(left.a - alone.a) < 0.06 and left.a < 0.21
    assert left.y(2.3) == pytest.approx(1.25, abs=0.06)  # on the canopy, not the grass
    assert right.y(2.2) == pytest.approx(alone.y(2.2), abs=0.03)  # through the right row
    # the same borders, both long (the two sides of a curve): each keeps its own fit
    kept, _ = lines.fit_pair(ROW_END_LEFT, ROW_END_RIGHT, 1.83, w, 2, max_spread_deg=5.0, short_x_std=0.1)
    assert kept.a == pytest.approx(thesis_l.a)


def test_x_spread_is_the_weighted_std_of_x():
    x = np.linspace(0.0, 1.2, 121)
    assert lines.x_spread(x, np.ones_like(x)) == pytest.approx(1.2 / math.sqrt(12), rel=0.02)
    assert lines.x_spread(np.r_[x, 9.0], np.r_[np.ones_like(x), 0.0]) == pytest.approx(1.2 / math.sqrt(12), rel=0.02)


def test_borders_that_agree_keep_their_own_fits():
    w = lines.Weights(0.3, 200.0)
    x = np.linspace(1.0, 5.0, 30)
    left, right = np.column_stack([x, 1.0 + 0.05 * x]), np.column_stack([x, -1.0 + 0.02 * x])  # 1.7 deg apart
    fl, fr = lines.fit_pair(left, right, 2.0, w, 2, max_spread_deg=5.0, short_x_std=10.0)
    assert fl.a == pytest.approx(0.05) and fr.a == pytest.approx(0.02)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_median_is_numpy_median_bit_for_bit(dtype):
    rng = np.random.default_rng(7)
    for n in [*range(1, 30), 999, 1000]:
        for _ in range(20):
            v = rng.normal(size=n).astype(dtype)
            if rng.random() < 0.3:
                v = np.round(v, 1)  # ties
            if rng.random() < 0.3:
                v[rng.random(n) < 0.5] = -0.0  # signed zeros: np.median gives +0.0
            if rng.random() < 0.1:
                v[rng.integers(n)] = np.nan
            want, got = np.median(v), lines.median(v)
            assert type(got) is type(want)
            assert got == want or (np.isnan(got) and np.isnan(want))
            assert np.signbit(got) == np.signbit(want)
