"""rowbag.metrics against synthetic tracks with known errors."""

from __future__ import annotations

import numpy as np
import pytest

from rowbag.geo import RowLine, UtmZone
from rowbag.metrics import (
    align_to,
    clearance_window,
    cumulative_average,
    estimate_lag,
    heading_rate,
    heading_relative_to_row,
    mae,
    mean_std,
    mse,
    std,
    chord_speed,
    track_speed,
    tracking_stats,
)
from rowbag.geometry import wrap_angle


def test_mae_mse_known_lateral_error():
    # a rover 0.1 m left of a tilted row, with a +-0.05 m square wave on top
    row = RowLine.straight((500.0, 100.0), (510.0, 110.0), UtmZone(32, True))
    s = np.linspace(0.5, 13.5, 200)
    e = 0.1 + 0.05 * np.where(np.arange(200) % 2 == 0, 1.0, -1.0)
    pts = np.asarray(row.start) + np.outer(s, row.direction) + np.outer(e, row.left_normal)
    along, lateral = row.project(pts)
    np.testing.assert_allclose(along, s, atol=1e-9)
    assert mae(lateral) == pytest.approx(0.1)
    assert mse(lateral) == pytest.approx(0.5 * 0.15**2 + 0.5 * 0.05**2)
    assert mae(np.array([np.nan, 1.0, -3.0])) == pytest.approx(2.0)
    assert mae(np.array([])) is None and std(np.array([1.0])) is None


def test_clearance_window_trims_stationary_and_outside():
    t = np.arange(0.0, 60.0, 0.5)
    along = np.clip((t - 5.0) * 0.4, -1.0, 20.0) - 1.0  # waits 5 s, drives 0.4 m/s
    speed = np.gradient(along, t)
    w = clearance_window(t, along, 16.0, speed, 0.05)
    assert w is not None
    i0, i1 = w
    assert along[i0] >= 0 and along[i1] <= 16.0
    assert t[i1] - t[i0] == pytest.approx(16.0 / 0.4, abs=1.5)
    assert clearance_window(t, np.full(t.size, -5.0), 16.0, speed, 0.05) is None


def test_heading_relative_to_row_and_cumulative_average():
    s = np.linspace(0, 10, 501)
    lateral = np.tan(0.1) * s + np.random.default_rng(0).normal(0, 0.005, s.size)
    h = heading_relative_to_row(s, lateral, 0.5)
    assert np.nanmean(h) == pytest.approx(0.1, abs=0.01)
    assert np.isnan(h[-1])
    np.testing.assert_allclose(cumulative_average(np.array([1.0, 3.0, 5.0])), [1, 2, 3])


def test_speed_heading_rate_wrap():
    t = np.linspace(0, 10, 101)
    en = np.column_stack([0.4 * t, np.zeros_like(t)])
    np.testing.assert_allclose(track_speed(t, en), 0.4)
    hr = heading_rate(t, wrap_angle(3.0 + 0.2 * t))
    np.testing.assert_allclose(hr, 0.2, atol=1e-9)  # no jump at the +-pi wrap
    assert float(wrap_angle(3 * np.pi)) == pytest.approx(-np.pi)


def test_chord_speed_keeps_gps_noise_at_standstill_below_min_speed():
    """A rover standing 10 s, driving 10 s at 0.4 m/s, standing 10 s, seen by a 5 Hz GPS with
    1.5 cm noise: fix-to-fix speed flags the standstill as motion, the 1 s chord does not."""
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 30.0, 0.2)
    x = 0.4 * np.clip(t - 10.0, 0.0, 10.0)
    en = np.column_stack([x, np.zeros_like(t)]) + rng.normal(0.0, 0.015, (t.size, 2))
    still = (t < 9.0) | (t > 21.0)
    assert (track_speed(t, en)[still] > 0.05).mean() > 0.3  # the old test: standstill "moves"
    v = chord_speed(t, en, 1.0)
    assert (v[still] > 0.05).mean() < 0.05
    assert np.median(v[(t > 11.0) & (t < 19.0)]) == pytest.approx(0.4, abs=0.02)
    window = clearance_window(t, x, 4.0, v, 0.05)
    assert window is not None and t[window[0]] == pytest.approx(10.0, abs=0.6)


def test_tracking_stats_and_lag():
    t = np.arange(0, 30, 1 / 15)
    cmd = 0.3 * np.sin(0.8 * t) + 0.1 * np.sin(2.3 * t)
    actual = np.interp(t - 0.4, t, cmd) + 0.02  # 0.4 s late, biased
    st = tracking_stats(t, cmd, actual)
    assert st.n == t.size
    assert st.bias == pytest.approx(0.02, abs=0.01)
    assert st.lag_s == pytest.approx(0.4, abs=1 / 15 + 1e-9)
    assert st.correlation > 0.8
    assert st.rmse >= st.mae > 0
    assert estimate_lag(t, actual, cmd, 2.0) == pytest.approx(-0.4, abs=1 / 15 + 1e-9)
    empty = tracking_stats(t, np.full(t.size, np.nan), cmd)
    assert empty.n == 0 and empty.mae is None
    flat = tracking_stats(t, np.zeros(t.size), np.zeros(t.size))
    assert flat.correlation is None and flat.lag_s is None and flat.mae == 0.0


def test_align_to_zero_order_hold_with_gap():
    out = align_to(np.array([0.5, 1.05, 2.5, -1.0]), np.array([0.0, 1.0, 2.0]), np.array([1.0, 2.0, 3.0]), 0.2)
    assert out[1] == 2.0
    assert np.isnan(out[0]) and np.isnan(out[2]) and np.isnan(out[3])


def test_mean_std_ignores_missing():
    assert mean_std([1.0, None, 3.0]) == (2.0, 1.0, 2)
    assert mean_std([None]) == (None, None, 0)
