"""Occupancy grid, shadowing from the sensor, morphology, contours, border assignment."""

from __future__ import annotations

import math

import numpy as np

from rowbag.perceive import borders, grid
from rowbag.types import Line

RES = 0.05
ORIGIN = (0.0, -4.0)
SENSOR = (0.3, 0.0)


def _centres(shape):
    i, j = np.indices(shape)
    return ORIGIN[0] + (i + 0.5) * RES, ORIGIN[1] + (j + 0.5) * RES


def _exact_shadow(occ: np.ndarray, radius: float) -> np.ndarray:
    """Brute force: a cell is shadowed when the ray to its centre passes within ``radius`` of a
    nearer occupied cell's centre (res/2: inscribed disc, surely hidden; res/sqrt2: circumscribed)."""
    x, y = _centres(occ.shape)
    out = occ.astype(bool).copy()
    for oi, oj in zip(*np.nonzero(occ)):
        ox, oy = ORIGIN[0] + (oi + 0.5) * RES - SENSOR[0], ORIGIN[1] + (oj + 0.5) * RES - SENSOR[1]
        ro = math.hypot(ox, oy)
        dx, dy = x - SENSOR[0], y - SENSOR[1]
        rc = np.hypot(dx, dy)
        along = (dx * ox + dy * oy) / ro  # projection on the ray to the occupied cell
        perp = np.abs(dx * oy - dy * ox) / ro
        t = ro / np.maximum(along, 1e-9)  # point of the ray at range ro
        out |= (rc > ro) & (along > 0) & (perp * t <= radius)
    return out


def test_single_cell_shadows_only_behind_it():
    occ = np.zeros((100, 160), np.uint8)
    occ[40, 100] = 1  # x = 2.025, y = 1.025
    sh = grid.shadow(occ, ORIGIN, RES, SENSOR).grid.astype(bool)
    x, y = _centres(occ.shape)
    ang = np.arctan2(y - SENSOR[1], x - SENSOR[0])
    a0 = math.atan2(1.025, 2.025 - 0.3)
    behind_on_ray = (np.abs(ang - a0) < 0.002) & (x > 2.1)
    assert sh[behind_on_ray].all()
    assert not sh[x < 2.0].any()  # nothing in front
    assert not sh[np.abs(ang - a0) > 0.05].any()  # nothing beside the wedge
    assert sh[99, :].sum() < 20  # a narrow wedge at the far edge


def test_shadow_matches_brute_force_up_to_one_bin():
    rng = np.random.default_rng(2)
    occ = np.zeros((60, 80), np.uint8)
    occ[rng.integers(5, 60, 25), rng.integers(0, 80, 25)] = 1
    ours = grid.shadow(occ, ORIGIN, RES, SENSOR).grid.astype(bool)
    surely_hidden = _exact_shadow(occ, RES / 2)
    maybe_hidden = _exact_shadow(occ, RES * (1 / math.sqrt(2) + 0.5))  # square + one angular bin
    assert (surely_hidden & ~ours).sum() == 0
    assert (ours & ~maybe_hidden).sum() == 0
    assert ours.sum() > surely_hidden.sum() > occ.sum()


def test_wall_shadows_everything_behind_it():
    occ = np.zeros((100, 160), np.uint8)
    occ[20:, 105] = 1  # a wall at y = 1.275 from x = 1.0
    sh = grid.shadow(occ, ORIGIN, RES, SENSOR).grid.astype(bool)
    x, y = _centres(occ.shape)
    crossing = SENSOR[0] + 1.275 * (x - SENSOR[0]) / np.maximum(y, 1e-9)  # x where the ray meets y = 1.275
    hidden = (y > 1.33) & (crossing > 1.05)
    assert hidden.sum() > 3000 and sh[hidden].all()
    assert not sh[:, 60:100].any()  # the lane stays free
    assert not sh[(y > 1.33) & (crossing < 0.9)].any()  # rays passing before the wall starts


def test_morphology_closes_gaps_and_contours_label_zones():
    g = np.zeros((50, 60), np.uint8)
    g[5:45, 10:14] = 1
    g[20, 10:14] = 0  # a one-cell gap in the foliage
    g[5:45, 45:50] = 1
    closed = grid.morphology(g, close=3, open_=1)
    assert closed[20, 10:14].all()
    found, labels = grid.contours(closed)
    assert len(found) == 2
    assert len(np.unique(labels[5:45, 10:14])) == 1 and labels[25, 12] != labels[25, 47]
    assert labels[25, 30] == 0
    opened = grid.morphology(np.pad(np.ones((1, 1), np.uint8), 5), close=1, open_=3)
    assert not opened.any()


def test_facing_border_picks_the_lane_side_point_per_grid_row():
    xy = np.array([[1.0, 1.3], [1.01, 1.5], [1.2, 1.4], [1.2, 2.0]], np.float32)
    row = np.array([20, 20, 24, 24])
    idx = np.arange(4)
    np.testing.assert_array_equal(borders.facing_border(xy, row, idx, borders.LEFT), [0, 2])
    np.testing.assert_array_equal(borders.facing_border(xy, row, idx, borders.RIGHT), [1, 3])


def test_facing_border_equals_a_per_row_sort_on_random_clusters():
    rng = np.random.default_rng(3)
    for trial in range(60):
        n = int(rng.integers(1, 2000))
        row = np.sort(rng.integers(0, 100, n))
        xy = rng.normal(0.0, 1.0, (n, 2)).astype(np.float32)
        xy[rng.random(n) < 0.1, 1] = 0.5  # ties: the earlier index wins
        idx = np.sort(rng.choice(n, int(rng.integers(1, n + 1)), replace=False))
        if trial % 3 == 0:
            idx = rng.permutation(idx)  # any order of the cluster's indices
        for side, sign in ((borders.LEFT, 1.0), (borders.RIGHT, -1.0)):
            order = np.lexsort((np.arange(idx.size), sign * xy[idx, 1], row[idx]))  # row, y, position
            first = np.r_[True, row[idx][order][1:] != row[idx][order][:-1]]
            np.testing.assert_array_equal(borders.facing_border(xy, row, idx, side), idx[order[first]])


def _assign(xy, memory=None, pair_rule=None):
    """Run grid + borders on 2-D points the way RowDetector does."""
    i = np.floor((xy[:, 0] - ORIGIN[0]) / RES).astype(np.int64)
    j = np.floor((xy[:, 1] - ORIGIN[1]) / RES).astype(np.int64)
    occ = np.zeros((100, 160), np.uint8)
    occ[i, j] = 1
    lit = grid.shadow(occ, ORIGIN, RES, SENSOR)
    outlines, labels = grid.contours(grid.morphology(lit.grid, 3, 1))
    return borders.assign_sides(xy, i, labels[i, j], outlines, lit, SENSOR, memory or borders.SideMemory(), 0.4, 0.9, 5,
                                pair_rule)


def _wall(y, x0=1.5, x1=4.9):
    x = np.arange(x0, x1, 0.05) + 0.01
    return np.column_stack([x, np.full_like(x, y)]).astype(np.float32)


def test_two_and_many_contours():
    left, right = _wall(1.2), _wall(-1.3)
    s = _assign(np.vstack([left, right]))
    assert s.how == "two" and len(s.left) == len(left) and len(s.right) == len(right)
    blob = np.array([[2.0, -0.2], [2.01, -0.25], [2.04, -0.2]], np.float32)  # in the lane, right half
    pts = np.vstack([left, right, blob])
    s = _assign(pts)
    assert s.how == "many"
    assert set(range(len(pts) - 3, len(pts))) <= set(s.right.tolist())
    assert np.all(pts[s.left, 1] > 0) and len(s.left) == len(left)


def test_single_zone_memory_and_trend():
    right = _wall(-1.2)
    assert _assign(right).how == "trend" and len(_assign(right).right) == len(right)
    mem = borders.SideMemory(last_side="left")
    s = _assign(right, mem)
    assert s.how == "memory" and len(s.left) == len(right)  # memory wins over the trend
    mem = borders.SideMemory(last_side="both", last_left=Line(0.0, 1.2), last_right=Line(0.0, -1.2))
    s = _assign(right, mem)
    assert s.how == "memory" and len(s.right) == len(right)


def test_single_zone_with_far_hole_is_split():
    hedge = np.column_stack([np.full(50, 4.51), np.linspace(-1.2, 1.25, 50)]).astype(np.float32)
    pts = np.vstack([_wall(1.25, 1.5, 4.5), _wall(-1.2, 1.5, 4.5), hedge])
    s = _assign(pts)
    assert s.how == "hole"
    lb = pts[borders.facing_border(pts, np.floor(pts[:, 0] / RES).astype(int), s.left, borders.LEFT)]
    assert np.median(lb[:, 1]) > 1.0


def test_circular_run_around_a_bin():
    m = np.array([1, 1, 0, 0, 1, 1, 1, 0, 1], bool)
    assert borders._run_around(m, 5) == (4, 6)
    assert borders._run_around(m, 0) == (-1, 1)  # wraps: bins 8, 0, 1
    assert borders._run_around(m, 8) == (8, 10)
    assert borders._run_around(np.ones(6, bool), 2) == (-1, 4)


def test_two_zones_on_the_same_side_of_the_remembered_lines_are_that_side():
    """End of a row, rover turned towards the right row: the row and a post beyond it are the
    two zones. The seed's rule (larger y = left) would make the row the left border."""
    row, post = _wall(-0.5, 1.6, 3.0), _wall(-1.9, 3.4, 3.8)
    assert _assign(np.vstack([row, post])).how == "two"  # no memory: the seed's rule
    mem = borders.SideMemory(last_side="right", last_left=Line(0.2, 0.9), last_right=Line(0.2, -0.9))
    s = _assign(np.vstack([row, post]), mem)
    assert s.how == "memory" and len(s.left) == 0 and len(s.right) == len(row) + len(post)
    # two zones that straddle the remembered lane stay left and right
    s = _assign(np.vstack([_wall(1.2), _wall(-1.3)]), mem)
    assert s.how == "two" and np.all(np.vstack([_wall(1.2), _wall(-1.3)])[s.left, 1] > 0)


PAIR = borders.PairRule(max_angle_deg=55.0, half_length=0.30, half_width=0.25)


def _trunk(x, y, r=0.12):
    """The lane-facing half of a trunk's outline: points within r of (x, y)."""
    t = np.linspace(-np.pi / 2, np.pi / 2, 12)
    return np.column_stack([x - r * np.cos(t), y + r * np.sin(t)]).astype(np.float32)


def test_two_trunks_of_one_row_are_one_border_with_the_pair_rule():
    """Rover at a row entrance, 0.4 m right of the lane centre and turned 15 deg left: the two
    trunks in view both belong to the left row (the right row is outside the camera's view).
    The seed's rule makes the farther trunk the right border, which then runs through the
    rover; the pair rule (rows.tracking: on) keeps both on the left."""
    near, far = _trunk(3.04, 1.67), _trunk(4.97, 1.15)
    pts = np.vstack([near, far])
    assert _assign(pts).how == "two"  # the seed's rule: left and right by their y
    s = _assign(pts, pair_rule=PAIR)
    assert s.how == "pair" and len(s.left) == len(pts) and len(s.right) == 0
    mirrored = pts * np.array([1.0, -1.0], np.float32)
    s = _assign(mirrored, pair_rule=PAIR)
    assert s.how == "pair" and len(s.right) == len(pts) and len(s.left) == 0


def test_pair_rule_keeps_left_and_right_when_the_pair_is_not_one_border():
    # the two rows of the lane: opposite sides
    walls = np.vstack([_wall(1.2), _wall(-1.3)])
    assert _assign(walls, pair_rule=PAIR).how == "two"
    # both left of the heading, but only a line steeper than max_angle_deg joins them (a turned
    # rover seeing the left row near and the right row far, crossing its heading line)
    steep = np.vstack([_trunk(2.0, 2.2), _trunk(3.0, 0.2)])
    assert _assign(steep, pair_rule=PAIR).how == "two"
    # both right of the heading, but the line through them passes through the footprint
    row, post = _wall(-0.5, 1.6, 3.0), _wall(-1.9, 3.4, 3.8)
    assert _assign(np.vstack([row, post]), pair_rule=PAIR).how == "two"
    # fresh lines in the side memory decide first, as before
    mem = borders.SideMemory(last_side="both", last_left=Line(0.0, 1.2), last_right=Line(0.0, -1.2))
    assert _assign(np.vstack([_trunk(3.0, 1.2), _trunk(4.5, 1.1)]), mem, PAIR).how == "memory"
