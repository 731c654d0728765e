"""Border points kept with odometry once they leave a forward camera's view
(rowbag.perceive.border_memory) and what they do to the tracked lines."""

from __future__ import annotations

import dataclasses

import numpy as np

from rowbag.config import RowsConfig
from rowbag.perceive import RowDetector
from rowbag.perceive.border_memory import BorderMemory, moved
from rowbag.perceive.lines import BorderFit
from rowbag.perceive.tracking import LEFT, RIGHT, Motion
from rowbag.types import Line

from tests.synthetic_rows import D435_QUARTER, Scene, Wall, camera_to_base, d435_cloud


def _wall_view(x0: float, lo: float = 1.5, hi: float = 4.5, step: float = 0.05) -> np.ndarray:
    """Border points of a wall at y = 1.25 seen between ``lo`` and ``hi`` ahead of a rover at ``x0``."""
    xs = np.arange(np.ceil((x0 + lo) / step) * step, x0 + hi, step)
    return np.column_stack([xs - x0, np.full(xs.size, 1.25)]).astype(np.float32)


def _fit(b: float = 1.25) -> BorderFit:
    """A fit of the wall at y = b with a 2 cm robust scatter (only line and sigma are read)."""
    return BorderFit(Line(0.0, b), np.eye(2) * 1e-4, 0.02, 1.0, 0.0, 5.0, 10, 10, (0.0, 0.0))


def test_moved_is_the_inverse_rigid_motion():
    p = np.array([[2.0, 1.0]], np.float32)
    m = Motion(0.5, 0.1, np.pi / 2, 0.1, True)
    np.testing.assert_allclose(moved(p, m), [[1.0 - 0.1, -(2.0 - 0.5)]], atol=1e-6)  # rotate by -90°


def test_each_place_is_remembered_once_until_it_is_behind():
    mem = BorderMemory(behind=0.5)
    step = Motion(0.1, 0.0, 0.0, 0.25, True)
    out = None
    for k in range(40):  # 4 m forward, 0.1 m per frame
        if k:
            mem.move(step)
        out = mem.with_remembered(LEFT, _wall_view(0.1 * k), min_points=5)
        mem.with_remembered(RIGHT, np.zeros((0, 2), np.float32))
        mem.commit({LEFT: True}, {LEFT: _fit()})
    xs = np.sort(out[:, 0])
    assert xs.min() >= -0.5 - 1e-6 and xs.min() < -0.4  # kept down to 0.5 m behind base_link
    gaps = np.diff(xs)
    assert gaps.min() > 0.04  # no place twice (the views overlap by 2.9 m every frame)
    assert gaps.max() < 0.06  # and no hole between what left the view and the view
    np.testing.assert_allclose(out[:, 1], 1.25, atol=1e-5)


def test_unmeasured_motion_and_rejected_borders_are_forgotten():
    mem = BorderMemory(behind=0.5)
    mem.with_remembered(LEFT, _wall_view(0.0))
    mem.commit({LEFT: True}, {LEFT: _fit()})
    mem.move(Motion(0.5, 0.0, 0.0, 1.0, True))
    assert mem.with_remembered(LEFT, _wall_view(0.5), min_points=5).shape[0] > _wall_view(0.5).shape[0]
    mem.commit({LEFT: False}, {LEFT: _fit()})  # this frame's left border was gated out: it hands nothing on
    mem.move(Motion(0.5, 0.0, 0.0, 1.0, True))
    got = mem.with_remembered(LEFT, _wall_view(1.0), min_points=5)
    assert got.shape[0] == _wall_view(1.0).shape[0] + int(np.count_nonzero(mem.kept[LEFT][:, 0] < 1.5))
    assert not (np.abs(got[:, 0] - 1.0) < 0.02).any()  # x 1.0-1.5 was seen only by the rejected frame
    mem.move(Motion(0.1, 0.0, 0.0, 0.25, False))  # commanded motion only: too coarse
    assert mem.kept[LEFT].shape[0] == 0
    few = _wall_view(1.1)[:3]
    assert mem.with_remembered(LEFT, few, min_points=5).shape[0] == 3  # memory never makes a border alone


def test_only_the_inliers_of_an_accepted_fit_are_remembered():
    mem = BorderMemory(behind=0.5)
    view = _wall_view(0.0)
    tuft = np.array([[1.6, 0.9], [1.7, 0.95]], np.float32)  # grass in the lane, rejected by the fit
    mem.with_remembered(LEFT, np.concatenate([view, tuft]))
    mem.commit({LEFT: True}, {LEFT: _fit()})
    mem.move(Motion(1.0, 0.0, 0.0, 2.5, True))
    got = mem.with_remembered(LEFT, _wall_view(1.0), min_points=5)
    assert got.shape[0] > _wall_view(1.0).shape[0]
    np.testing.assert_allclose(got[:, 1], 1.25, atol=1e-5)  # the tuft stayed out


def _kinked_scene(x0: float) -> Scene:
    """Straight rows 2.5 m apart, but from 4 m (world) on the left canopy bulges into the lane
    by 0.2 m per metre; the rover stands at world x = ``x0`` on the centre line."""
    k0 = 4.0 - x0
    left_a = Wall(Line(0.0, 1.25), gaps=((k0, 100.0),))
    left_b = Wall(Line(-0.2, 1.25 + 0.2 * k0), gaps=((-100.0, k0), (k0 + 2.0, 100.0)))
    left_c = Wall(Line(0.0, 0.85), gaps=((-100.0, k0 + 2.0),))
    right = Wall(Line(0.0, -1.25))
    return Scene((left_a, left_b, left_c, right), left=Line(0.0, 1.25), right=Line(0.0, -1.25))


def test_remembered_points_hold_the_line_at_the_rover():
    """The camera sees the left canopy from ~1.5 m ahead; where it bulges just ahead, the fit of
    what is in view pulls the line at the rover in. Kept points from beside the rover hold it."""
    def run(behind: float) -> float:
        cfg = dataclasses.replace(RowsConfig(), track_border_memory_behind=behind)
        det = RowDetector(cfg)
        t_cam = camera_to_base((0.3, 0.0, 0.6))
        res = None
        for k in range(25):  # from x = 0 to 2.4 m at 0.1 m per frame, odometry measured
            xyz, t = d435_cloud(_kinked_scene(0.1 * k), t_cam, intr=D435_QUARTER, seed=k)
            res = det.detect(xyz, t, 0.25 * k, motion=Motion(0.1, 0.0, 0.0, 0.25, True) if k else None)
        assert res is not None and res.left is not None
        return abs(res.left.b - 1.25)

    with_memory, without = run(0.5), run(0.0)
    assert with_memory < 0.5 * without, (with_memory, without)
    assert with_memory < 0.05


def test_reversing_drops_what_comes_back_into_view():
    """After the rover backs up, kept points lie in the view again: the frame's own points stand
    for those places, so driving forward again does not count them twice."""
    mem = BorderMemory(behind=0.5)
    step = Motion(0.1, 0.0, 0.0, 0.25, True)
    for k in range(20):
        if k:
            mem.move(step)
        mem.with_remembered(LEFT, _wall_view(0.1 * k), min_points=5)
        mem.commit({LEFT: True}, {LEFT: _fit()})
    mem.move(Motion(-1.02, 0.0, 0.0, 2.5, True))  # 1.02 m back (off the 5 cm sampling grid)
    mem.with_remembered(LEFT, _wall_view(0.88), min_points=5)
    mem.commit({LEFT: True}, {LEFT: _fit()})
    assert (mem.kept[LEFT][:, 0] < 1.5).all()
    for k in range(1, 16):  # forward again over the same places
        mem.move(step)
        out = mem.with_remembered(LEFT, _wall_view(0.88 + 0.1 * k), min_points=5)
        mem.commit({LEFT: True}, {LEFT: _fit()})
    assert np.diff(np.sort(out[:, 0])).min() > 0.04  # still each place once
