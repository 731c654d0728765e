"""Obstacle memory (issue 15): persistence over consecutive frames in view, negative evidence
from the places the sensor sees free again, no evidence from places out of view."""

import math

import numpy as np
import pytest

from rowbag.control.obstacle_memory import ObstacleMemory
from rowbag.types import ObstacleView, Pose2D


def _view(x0: float, x1: float, y0: float = -1.0, y1: float = 1.0, cell: float = 0.1, free: bool = True) -> ObstacleView:
    """A view that saw every cell of [x0, x1) x [y0, y1) (rover frame), all free or none."""
    nx, ny = int(round((x1 - x0) / cell)), int(round((y1 - y0) / cell))
    return ObstacleView(x0, y0, cell, np.ones((nx, ny), bool), np.full((nx, ny), free))


def test_a_point_is_used_once_seen_in_min_views_consecutive_frames():
    mem = ObstacleMemory(cell=0.05, reach=3.0, behind=0.35, min_views=2, forget_after=3)
    blade, post = np.array([[1.0, 0.0]]), np.array([[1.5, 0.6]])
    view = _view(0.5, 2.5)
    assert len(mem.update(np.vstack([blade, post]), Pose2D(0.0, 0.0, 0.0), view)) == 0  # seen once: not yet
    # next frame, 4 cm on: the post is seen again (3 cm off, noise), the blade's place is in view but empty
    now = mem.update(post - [0.04, -0.03], Pose2D(0.04, 0.0, 0.0), view)
    assert len(now) >= 1 and np.linalg.norm(now - (post - [0.04, 0.0]), axis=1).max() < 0.05
    assert mem.free_distance(Pose2D(0.0, 0.0, 0.0), 0.35) == math.inf  # the blade was dropped
    # the blade reappears once more: a new first view, still not used
    again = mem.update(np.vstack([blade - [0.08, 0.0], post - [0.08, 0.0]]), Pose2D(0.08, 0.0, 0.0), view)
    assert np.linalg.norm(again - (blade - [0.08, 0.0]), axis=1).min() > 0.3


def test_a_confirmed_point_out_of_view_is_kept_and_in_view_free_is_forgotten():
    mem = ObstacleMemory(cell=0.05, reach=3.0, behind=0.35, min_views=2, forget_after=3)
    box = np.array([[2.0, 0.0], [2.0, 0.1]])
    for x in (0.0, 0.04):
        mem.update(box - [x, 0.0], Pose2D(x, 0.0, 0.0), _view(0.5, 3.0))
    # close in: the sensor no longer sees the ground there (view starts beyond the box)
    for x in (0.5, 0.6, 0.7, 0.8, 0.9):
        kept = mem.update(np.zeros((0, 2)), Pose2D(x, 0.0, 0.0), _view(2.0, 3.0))
        assert len(kept) == 2
    assert mem.free_distance(Pose2D(0.9, 0.0, 0.0), 0.3) == pytest.approx(1.1 - 0.3, abs=0.03)
    # without a view there is no evidence either, nor where something stands that the test missed
    assert len(mem.update(np.zeros((0, 2)), Pose2D(0.9, 0.0, 0.0), None)) == 2
    for _ in range(5):
        assert len(mem.update(np.zeros((0, 2)), Pose2D(0.9, 0.0, 0.0), _view(0.5, 3.0, free=False))) == 2
    # the place is seen free: forgotten after forget_after frames running, not before
    for k in range(3):
        left = mem.update(np.zeros((0, 2)), Pose2D(0.9, 0.0, 0.0), _view(0.5, 3.0))
        assert len(left) == (2 if k < 2 else 0)
    assert mem.free_distance(Pose2D(0.9, 0.0, 0.0), 0.3) == math.inf


def test_one_frame_seeing_the_body_again_resets_the_misses():
    mem = ObstacleMemory(cell=0.05, reach=3.0, behind=0.35, min_views=2, forget_after=3)
    box = np.array([[2.0, 0.0]])
    view = _view(0.5, 3.0)
    for _ in range(2):
        mem.update(box, Pose2D(0.0, 0.0, 0.0), view)
    for _ in range(3):  # missed, missed, seen, missed, missed: never three misses running
        mem.update(np.zeros((0, 2)), Pose2D(0.0, 0.0, 0.0), view)
        mem.update(np.zeros((0, 2)), Pose2D(0.0, 0.0, 0.0), view)
        assert len(mem.update(box + [0.02, 0.0], Pose2D(0.0, 0.0, 0.0), view)) >= 1


def test_min_views_one_and_no_forgetting_keep_every_point():
    mem = ObstacleMemory(cell=0.05, reach=2.0, behind=0.35)
    seen = mem.update(np.array([[1.0, 0.0], [1.0, 0.01]]), Pose2D(0.0, 0.0, 0.0), _view(0.0, 2.0))
    assert len(seen) == 1  # the two points share a 5 cm cell
    for _ in range(5):
        assert len(mem.update(np.zeros((0, 2)), Pose2D(0.0, 0.0, 0.0), _view(0.0, 2.0))) == 1


def test_view_covers_only_its_seen_cells():
    seen = np.zeros((4, 2), bool)
    seen[1, 0] = True
    v = ObstacleView(0.0, -0.2, 0.1, seen, np.zeros_like(seen))
    pts = np.array([[0.15, -0.15], [0.15, 0.05], [0.5, -0.15], [-0.05, -0.15]])
    assert v.covers(pts).tolist() == [True, False, False, False]
    assert not v.shows_free(pts).any()
