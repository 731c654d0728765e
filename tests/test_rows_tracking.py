"""Row tracking (rows.tracking: on): robust border fits, plausibility, gating against the
prediction, confidence, and the real LFuji orchard frames."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from rowbag.config import Config, RowsConfig
from rowbag.perceive import RowDetector
from rowbag.perceive.lines import fit_line, robust_fit
from rowbag.perceive.tracking import Motion, through_footprint
from rowbag.types import Line, RowStatus
from tests.synthetic_rows import Box, Scene, Wall, vineyard, vlp16_cloud

LFUJI = Path(__file__).resolve().parents[1].parent / "shared" / "field" / "lfuji" / "lfuji_vlp16.mcap"
SLOPE_TOL_DEG = 2.0


def slope_err_deg(line: Line, want: Line) -> float:
    return abs(math.degrees(math.atan(line.a) - math.atan(want.a)))


def test_robust_fit_ignores_stray_points_that_tilt_least_squares():
    rng = np.random.default_rng(3)
    a, b = math.tan(math.radians(5.0)), 1.1
    x = np.arange(0.3, 4.5, 0.05)
    y = a * x + b + rng.normal(0.0, 0.03, x.size)
    near = np.flatnonzero(x < 1.5)
    stray = rng.choice(near, size=near.size // 2, replace=False)
    y[stray] -= rng.uniform(0.4, 0.9, stray.size)  # branches reaching into the lane beside the rover
    w = 1.0 / (1.0 + 0.3 * np.hypot(x, y))
    plain = fit_line(x, y, w)
    robust = robust_fit(x, y, w, scale_floor=0.04)
    assert slope_err_deg(plain, Line(a, b)) > SLOPE_TOL_DEG  # the case is hard for least squares
    assert slope_err_deg(robust.line, Line(a, b)) < SLOPE_TOL_DEG
    assert robust.inliers > 0.75 and robust.cov.shape == (2, 2)


def test_stray_branches_in_the_corridor_do_not_set_the_slope():
    branches = tuple(Box((x0, 0.55, 0.6), (x0 + 0.05, 1.25, 1.2)) for x0 in (1.0, 1.6))  # from the left wall
    scene = vineyard(width=2.5, boxes=branches, neighbours=False)
    xyz, t = vlp16_cloud(scene)
    det = RowDetector()
    for k in range(5):
        res = det.detect(xyz, t, 0.1 * k, motion=Motion(0.0, 0.0, 0.0, 0.1, True))
    assert res.status is RowStatus.OK
    assert slope_err_deg(res.left, scene.left) < SLOPE_TOL_DEG
    assert slope_err_deg(res.right, scene.right) < SLOPE_TOL_DEG
    assert abs(res.left.b - scene.left.b) < 0.1


def test_one_sided_short_view_keeps_the_tracked_slope():
    scene = vineyard(width=2.5, yaw_deg=4.0, neighbours=False)
    det = RowDetector()
    xyz, t = vlp16_cloud(scene)
    for k in range(10):
        det.detect(xyz, t, 0.1 * k, motion=Motion(0.0, 0.0, 0.0, 0.1, True))
    # then only 1.2 m of the right row in view, canopy-edge noise on it
    short = vineyard(width=2.5, yaw_deg=4.0, left=False, neighbours=False,
                     right_gaps=((-9.0, 0.8), (2.0, 20.0)))
    xyz, t = vlp16_cloud(short, noise=0.03, seed=5)
    for k in range(10, 16):
        res = det.detect(xyz, t, 0.1 * k, motion=Motion(0.0, 0.0, 0.0, 0.1, True))
        assert res.status.usable
        assert slope_err_deg(res.left, scene.left) < SLOPE_TOL_DEG
        assert slope_err_deg(res.right, scene.right) < SLOPE_TOL_DEG


def test_a_border_through_the_rover_footprint_is_rejected():
    scene = vineyard(width=2.5, neighbours=False)
    det = RowDetector()
    xyz, t = vlp16_cloud(scene)
    for k in range(5):
        det.detect(xyz, t, 0.1 * k, motion=Motion(0.0, 0.0, 0.0, 0.1, True))
    # a hedge that starts at the rover's right side and cuts across the corridor
    cutting = dataclasses.replace(scene, walls=(scene.walls[0],
                                                dataclasses.replace(scene.walls[1], line=Line(0.45, -0.3))))
    xyz, t = vlp16_cloud(cutting)
    res = det.detect(xyz, t, 0.5, motion=Motion(0.0, 0.0, 0.0, 0.1, True))
    assert res.status.usable
    assert "right" in res.reason
    assert slope_err_deg(res.right, scene.right) < SLOPE_TOL_DEG
    assert not through_footprint(res.right, "right", 0.3, 0.25)
    assert through_footprint(Line(0.45, -0.3), "right", 0.3, 0.25)


@pytest.mark.parametrize("left_m", [2.6, 3.2])
def test_a_tracked_border_inside_the_rover_widens_the_row_or_ends_the_track(left_m):
    """Only a left border is seen, ``left_m`` away; the track places the right border at
    width_init (2.5 m) from it, inside the rover's footprint. 0.35 m inside (2.6 m), within the
    width's 1-sigma: the rover stands in the row, so the width grows until that border clears
    the footprint. 0.95 m inside (3.2 m): no row can be there (in the orchard, the next row
    taken for the border), so the frame is no_row with the reason and the track ends instead of
    steering on it."""
    still = Motion(0.0, 0.0, 0.0, 0.1, True)
    scene = vineyard(width=2.0 * left_m, right=False, neighbours=False)
    det = RowDetector()
    xyz, t = vlp16_cloud(scene)
    res = det.detect(xyz, t, 0.0, motion=still)
    if left_m < 3.0:
        assert res.status is RowStatus.ONE_SIDE and slope_err_deg(res.left, scene.left) < SLOPE_TOL_DEG
        assert not through_footprint(res.right, "right", 0.3, 0.25)
        assert res.right.b == pytest.approx(-0.25, abs=0.01) and res.width == pytest.approx(left_m + 0.25, abs=0.05)
    else:
        assert res.status is RowStatus.NO_ROW and not res.has_lanes
        assert "tracked lines through the rover's footprint" in res.reason
        assert not det.state.track.active


def test_rotation_is_predicted_with_the_motion_and_a_jump_without_it_is_gated():
    det = RowDetector()
    xyz, t = vlp16_cloud(vineyard(width=2.5, neighbours=False))
    for k in range(5):
        det.detect(xyz, t, 0.1 * k, motion=Motion(0.0, 0.0, 0.0, 0.1, True))
    turned = vineyard(width=2.5, yaw_deg=12.0, neighbours=False)  # the rover turned 12 deg left
    xyz2, t2 = vlp16_cloud(turned)
    res = det.detect(xyz2, t2, 0.5, motion=Motion(0.0, 0.0, math.radians(12.0), 0.1, True))
    assert res.status is RowStatus.OK and res.reason == ""
    assert slope_err_deg(res.left, turned.left) < 1.0
    det2 = RowDetector()
    for k in range(5):
        det2.detect(xyz, t, 0.1 * k, motion=Motion(0.0, 0.0, 0.0, 0.1, True))
    res2 = det2.detect(xyz2, t2, 0.5, motion=Motion(0.0, 0.0, 0.0, 0.1, True))  # told it did not move
    assert res2.status is RowStatus.PREDICTED and "off the tracked line" in res2.reason
    assert slope_err_deg(res2.left, Line(0.0, 1.25)) < 1.0


def test_the_track_restarts_when_measurements_keep_disagreeing():
    cfg = RowsConfig()
    det = RowDetector(cfg)
    xyz, t = vlp16_cloud(vineyard(width=2.5, neighbours=False))
    for k in range(5):
        det.detect(xyz, t, 0.01 * k, motion=Motion(0.0, 0.0, 0.0, 0.01, True))
    turned = vineyard(width=2.5, yaw_deg=25.0, neighbours=False)
    xyz2, t2 = vlp16_cloud(turned)
    statuses = [det.detect(xyz2, t2, 0.1 + 0.01 * k, motion=Motion(0.0, 0.0, 0.0, 0.01, True))
                for k in range(cfg.track_reinit_frames + 1)]
    assert statuses[0].status is RowStatus.PREDICTED
    assert "new track" in statuses[cfg.track_reinit_frames - 1].reason
    assert slope_err_deg(statuses[-1].left, turned.left) < SLOPE_TOL_DEG


def _locked_detector(cfg: RowsConfig, xyz: np.ndarray, t: np.ndarray) -> RowDetector:
    """A detector tracking the straight row, then given a track whose angle between the
    borders locked 8 deg off (right border kept, left one turned), as early non-parallel fits
    of bare trees leave it."""
    det = RowDetector(cfg)
    for k in range(5):
        det.detect(xyz, t, 0.1 * k, motion=Motion(0.0, 0.0, 0.0, 0.1, True))
    track = det.state.track
    track.s[0], track.s[1] = math.radians(-4.0), math.radians(-4.0)
    track.P[0, 1] = track.P[1, 0] = 0.0
    track.P[1, 1] = math.radians(0.3) ** 2
    return det


def _tracked(cfg: RowsConfig, frames: int) -> tuple[RowDetector, Scene, np.ndarray, np.ndarray]:
    """A detector that tracked the straight VLP-16 row for ``frames`` frames, its scene and cloud."""
    scene = vineyard(width=2.5, neighbours=False)
    xyz, t = vlp16_cloud(scene)
    det = RowDetector(cfg)
    for k in range(frames):
        det.detect(xyz, t, 0.1 * k, motion=Motion(0.0, 0.0, 0.0, 0.1, True))
    return det, scene, xyz, t


def _drive(det: RowDetector, xyz: np.ndarray, t: np.ndarray, frames: int, step: float) -> list:
    return [det.detect(xyz, t, 0.5 + 0.1 * k, motion=Motion(step, 0.0, 0.0, 0.1, True)) for k in range(frames)]


def test_a_border_gated_out_over_a_distance_restarts_beside_the_kept_one():
    """Gating then rejects every true fit of the turned border while the other keeps the track
    alive; after ``track_restart_border_m`` of driving that border restarts beside the kept one."""
    cfg = RowsConfig()
    scene = vineyard(width=2.5, neighbours=False)
    xyz, t = vlp16_cloud(scene)
    step = 0.2  # m per frame along a straight row: the same view
    frames = int(math.ceil(cfg.track_restart_border_m / step)) + 3
    res = _drive(_locked_detector(cfg, xyz, t), xyz, t, frames, step)
    assert res[0].status is RowStatus.ONE_SIDE and "left: off the tracked line" in res[0].reason
    restart = [k for k, r in enumerate(res) if "left border restarted" in r.reason]
    assert len(restart) == 1 and restart[0] * step >= cfg.track_restart_border_m - 1e-9
    assert res[-1].status is RowStatus.OK
    assert slope_err_deg(res[-1].left, scene.left) < SLOPE_TOL_DEG
    assert slope_err_deg(res[-1].right, scene.right) < SLOPE_TOL_DEG
    assert abs(res[-1].left.b - scene.left.b) < 0.1
    # with the rule off the track stays locked
    off = _drive(_locked_detector(dataclasses.replace(cfg, track_restart_border_m=0.0), xyz, t), xyz, t, frames, step)
    assert all("left: off the tracked line" in r.reason for r in off)


def test_a_border_whose_fits_are_far_from_parallel_does_not_restart():
    """A border gated out because its fits, not the track, are wrong: fits 10 deg across the
    kept border (a branch pulling each fit) do not restart it."""
    cfg = RowsConfig()
    det, scene, xyz, t = _tracked(cfg, 5)
    skew = Scene((Wall(Line(math.tan(math.radians(10.0)), 1.25)), Wall(scene.right)), left=scene.left,
                 right=scene.right)
    xyz2, t2 = vlp16_cloud(skew)
    step = 0.2
    res = _drive(det, xyz2, t2, int(math.ceil(cfg.track_restart_border_m / step)) + 3, step)
    assert "left: off the tracked line" in res[0].reason
    assert not any("border restarted" in r.reason for r in res)
    assert slope_err_deg(res[-1].left, scene.left) < SLOPE_TOL_DEG


def test_confidence_rises_as_frames_agree_and_falls_while_predicting():
    det = RowDetector()
    scene = vineyard(width=2.5, neighbours=False)
    xyz, t = vlp16_cloud(scene)
    confs = [det.detect(xyz, t, 0.1 * k, motion=Motion(0.04, 0.0, 0.0, 0.1, True)).confidence for k in range(6)]
    assert all(0.0 < c <= 1.0 for c in confs) and confs[-1] >= confs[0]
    jumped = vineyard(width=2.5, offset=0.9, neighbours=False)  # a jump no motion explains: gated
    xyz2, t2 = vlp16_cloud(jumped)
    later = det.detect(xyz2, t2, 0.7, motion=Motion(0.04, 0.0, 0.0, 0.1, False))
    assert later.status is RowStatus.PREDICTED
    assert later.confidence < confs[-1]


def scattered_objects(seed: int):
    """A yard of posts, bins and bushes at random places, no rows (a street, a farmyard)."""
    rng = np.random.default_rng(seed)
    boxes = []
    for _ in range(40):
        x0, y0 = rng.uniform(-1.0, 5.0), rng.uniform(-4.0, 4.0)
        if abs(y0) < 0.6:
            continue
        sx, sy = rng.uniform(0.1, 0.4, 2)
        boxes.append(Box((x0, y0, 0.0), (x0 + sx, y0 + sy, rng.uniform(0.8, 2.0))))
    return vineyard(width=2.5, left=False, right=False, neighbours=False, boxes=tuple(boxes))


def test_scattered_objects_without_rows_are_never_a_confident_row():
    statuses = []
    for seed in range(1, 9):
        xyz, t = vlp16_cloud(scattered_objects(seed))
        det = RowDetector()
        for k in range(5):  # a static scene: the measurements agree from frame to frame
            res = det.detect(xyz, t, 0.1 * k, motion=Motion(0.0, 0.0, 0.0, 0.1, True))
            assert res.status is RowStatus.NO_ROW or res.low_confidence, (seed, res)
        statuses.append(res.status)
        if res.status is RowStatus.NO_ROW:
            assert "not a line" in res.reason and not res.status.usable
    assert statuses.count(RowStatus.NO_ROW) >= 5
    thesis = RowDetector(dataclasses.replace(RowsConfig(), tracking="off")).detect(*vlp16_cloud(scattered_objects(1)), 0.0)
    assert thesis.status.usable  # the thesis' pipeline takes them for rows


def test_tracking_off_is_the_thesis_pipeline():
    cfg = dataclasses.replace(RowsConfig(), tracking="off")
    det = RowDetector(cfg)
    assert det.state.track is None
    res = det.detect(*vlp16_cloud(vineyard(width=2.5)), 0.0)
    assert res.status is RowStatus.OK and math.isnan(res.confidence) and res.reason == ""
    assert res.left.a == pytest.approx(res.right.a, abs=0.05)


def test_low_confidence_slows_or_hands_over_as_configured():
    from rowbag.mission.events import EventLog
    from rowbag.mission.tracker import TargetTracker
    from rowbag.mission.tree import Mission, MissionInput
    from rowbag.control.fallback import FallbackController
    from rowbag.types import Pose2D, RowResult
    from tests.synthetic_rgbd import FakeNmpc

    def run(policy: str) -> list:
        cfg = Config()
        cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, low_confidence=policy))
        mission = Mission(cfg.mission, FakeNmpc(), FallbackController(cfg.fallback), TargetTracker(cfg.targets), EventLog())
        out = []
        for k in range(4):
            low = k >= 2
            row = RowResult(0.1 * k, RowStatus.OK, Line(0.0, 1.25), Line(0.0, -1.25), Line(0.0, 0.95), Line(0.0, -0.95),
                            2.5, confidence=0.2 if low else 0.9, reason="low confidence" if low else "", low_confidence=low)
            out.append(mission.tick(MissionInput(0.1 * k, row, Pose2D(0.04 * k, 0.0, 0.0))).control)
        return out

    slow, coast, fallback = run("slow"), run("coast"), run("fallback")
    assert slow[1].v == pytest.approx(0.4) and slow[3].v == pytest.approx(Config().mission.low_confidence_v)
    assert coast[3].v == pytest.approx(0.4)
    assert fallback[3].source in ("hold", "fallback") and fallback[3].v <= 0.0 + 1e-9


@pytest.mark.skipif(not LFUJI.exists(), reason="../shared/field/lfuji is absent")
def test_real_lfuji_orchard_frames_give_stable_straight_rows(tmp_path):
    import csv

    from rowbag.replay import replay_bag

    replay_bag(LFUJI, tmp_path, Config(), timings=False, mcap=False, progress=False, pipeline="off")
    with open(tmp_path / "frames.csv", newline="") as f:
        frames = list(csv.DictReader(f))
    assert len(frames) == 20
    for fr in frames:
        assert fr["row_status"] in ("ok", "one_side", "predicted"), fr
        for key in ("a_l", "a_r"):
            assert abs(math.degrees(math.atan(float(fr[key])))) <= 7.0, fr
        assert abs(float(fr["w_cmd"])) <= 0.15, fr
        assert abs(float(fr["b_l"]) - 1.03) < 0.2 and abs(float(fr["b_r"]) + 0.98) < 0.2, fr


@pytest.mark.skipif(not LFUJI.exists(), reason="../shared/field/lfuji is absent")
@pytest.mark.parametrize("turn_deg", [-10.0, 10.0])
def test_real_lfuji_frames_seen_turned_are_never_trusted_off_the_row(turn_deg):
    """The real frames rotated as a rover turned in the row would see them: the mapping mount sees
    ~0.8 m of each face, and the lines come out 15-22 deg off. They may be wrong, not confident:
    every frame above rows.min_confidence must be within 7 deg of the turned row."""
    from benchmarks.real_rows import bag_clouds
    from rowbag.geometry import pose_matrix

    cfg = Config()
    clouds, t = bag_clouds(LFUJI, cfg)
    rot = pose_matrix(0.0, 0.0, 0.0, 0.0, 0.0, math.radians(turn_deg))
    det = RowDetector(cfg.rows)
    assert len(clouds) == 20
    for stamp, xyz in clouds:
        r = det.detect(xyz, rot @ t, stamp)
        if r.left is None or not math.isfinite(r.confidence) or r.confidence < cfg.rows.min_confidence:
            continue
        for line in (r.left, r.right):
            assert abs(math.degrees(math.atan(line.a)) - turn_deg) <= 7.0, (stamp, r.confidence, line)


def arc_border_points(radius: float, lateral: float, rng, x_lo: float = 1.3, x_hi: float = 6.0) -> np.ndarray:
    """Border points of a row curving left with centre radius ``radius`` (centre at (0, radius)
    in the rover frame, rover on the lane centre and tangent to it), ``lateral`` m to the left
    of the lane, seen from x_lo to x_hi (a camera's view), with canopy-edge noise."""
    r = radius - lateral
    x = np.arange(x_lo, x_hi, 0.05)
    y = radius - np.sqrt(r * r - x * x) + rng.normal(0.0, 0.03, x.size)
    return np.column_stack([x, y])


def test_a_curved_row_is_tracked_at_the_rover_not_as_its_chord():
    det = RowDetector()
    track = det.state.track
    radius, half, ds = 30.0, 1.0, 0.04
    rng = np.random.default_rng(7)
    chord_b = []
    for k in range(200):  # 8 m along the arc, following it exactly
        fits = {}
        for side, lat in (("left", half), ("right", -half)):
            p = arc_border_points(radius, lat, rng)
            fits[side] = robust_fit(p[:, 0], p[:, 1], det.weights.of(p[:, 0], p[:, 1]), 0.02)
        chord_b.append(0.5 * (fits["left"].line.b + fits["right"].line.b))
        if not track.active:
            track.start(fits)
        else:
            track.predict(Motion(ds, 0.0, ds / radius, 0.1, True))
            track.update(fits)
    left, right = track.lines()
    centre_b, centre_a = 0.5 * (left.b + right.b), 0.5 * (left.a + right.a)
    assert abs(np.mean(chord_b)) > 0.1  # each frame's straight fits miss the lane at the rover by > 10 cm
    assert abs(centre_b) < 0.03 and abs(math.degrees(math.atan(centre_a))) < 1.0
    assert track.curvature == pytest.approx(1.0 / radius, rel=0.25)
    ahead_l, ahead_r = track.lines(1.6)  # the chord the NMPC gets bends towards the curve
    assert 0.5 * (ahead_l.a + ahead_r.a) == pytest.approx(0.8 / radius, abs=0.01)


def test_the_border_measurement_jacobian_matches_finite_differences():
    from rowbag.perceive.tracking import _measure, border_line, line_to_polar

    s = np.array([0.05, 0.01, 0.1, 2.0, 0.03])
    for side in ("left", "right"):
        z, jac = _measure(s, side, (2.0, -3.0))
        num = np.zeros((2, 5))
        for i in range(5):
            d = np.zeros(5)
            d[i] = 1e-6
            num[:, i] = (np.array(line_to_polar(border_line(s + d, side, (2.0, -3.0))))
                         - np.array(line_to_polar(border_line(s - d, side, (2.0, -3.0))))) / 2e-6
        assert np.allclose(jac, num, atol=1e-7)
        assert np.allclose(z, line_to_polar(border_line(s, side, (2.0, -3.0))))


@pytest.mark.parametrize("keep", [True, False])
def test_a_new_one_sided_track_starts_from_the_width_an_earlier_track_measured(keep):
    cfg = RowsConfig(track_keep_width=keep)
    det = RowDetector(cfg)
    wide = vineyard(width=3.6, neighbours=False)  # an orchard-like 3.6 m row, width_init 2.5
    xyz, t = vlp16_cloud(wide)
    still = Motion(0.0, 0.0, 0.0, 0.1, True)
    for k in range(5):
        res = det.detect(xyz, t, 0.1 * k, motion=still)
    assert res.status is RowStatus.OK and abs(res.width - (wide.left.b - wide.right.b)) < 0.1
    empty = np.zeros((0, 3), np.float32)
    for k in range(5, 5 + int(cfg.track_max_coast_s / 0.1) + 2):  # nothing seen: the track ends
        det.detect(empty, t, 0.1 * k, motion=still)
    assert not det.state.track.active
    one_side = vineyard(width=3.6, left=False, neighbours=False)
    xyz1, t1 = vlp16_cloud(one_side)
    res = det.detect(xyz1, t1, 2.0, motion=still)
    assert res.status is RowStatus.ONE_SIDE
    centre = 0.5 * (res.left.b + res.right.b)
    if keep:
        assert abs(centre) < 0.05 and abs(res.width - 3.6) < 0.1
    else:  # the thesis' initial width: the lane is placed (3.6 - 2.5) / 2 m towards the seen border
        assert abs(centre + 0.5 * (3.6 - cfg.width_init)) < 0.05


def test_the_side_memory_forgets_the_lines_of_an_ended_track():
    """The side memory's lines decide which cluster is which border; once the track that set
    them has ended (coasted out), they no longer move with the rover and must not decide."""
    cfg = RowsConfig()
    det, _, xyz, t = _tracked(cfg, 3)
    assert det.state.memory.last_left is not None and det.state.memory.last_side == "both"
    empty = np.zeros((0, 3), np.float32)
    stamps = np.arange(0.3, 0.3 + cfg.track_max_coast_s + 0.5, 0.1)
    for s in stamps:
        det.detect(empty, t, float(s), motion=Motion(0.0, 0.0, 0.0, 0.1, True))
    assert not det.state.track.active
    assert det.state.memory.last_left is None and det.state.memory.last_right is None
    assert det.state.memory.last_side == "both"  # the side seen last is kept
    assert det.detect(xyz, t, float(stamps[-1]) + 0.1, motion=Motion(0.0, 0.0, 0.0, 0.1, True)).status is RowStatus.OK


@pytest.mark.parametrize("tracking", ["on", "off"])
def test_reach_is_how_far_ahead_the_row_was_measured(tracking):
    """RowResult.reach: the farthest border point the lines were measured from (the mission's
    end-of-row test uses it): the crop's range on a long row, the row's end on one ending ahead."""
    cfg = dataclasses.replace(RowsConfig(), tracking=tracking)
    long_row = RowDetector(cfg).detect(*vlp16_cloud(vineyard(neighbours=False)), 0.0)
    assert long_row.status is RowStatus.OK and 4.0 < long_row.reach <= cfg.max_range + 0.5
    end = ((3.0, 100.0),)
    ending = RowDetector(cfg).detect(*vlp16_cloud(vineyard(neighbours=False, left_gaps=end, right_gaps=end)), 0.0)
    assert ending.status is RowStatus.OK and ending.reach == pytest.approx(3.0, abs=0.1)
    assert math.isnan(RowDetector(cfg).detect(np.zeros((0, 3), np.float32), np.eye(4), 0.0).reach)


@pytest.mark.parametrize("hold_m", [5.0, 0.0])
def test_a_row_seen_ahead_is_not_replaced_by_lines_across_it(hold_m):
    """The rover tracked a straight row and has not turned (odometry); then only lines 70 deg
    across it are seen (one canopy, trees of a grid in a diagonal): they do not start a new
    track while the lost track's direction is held (``track_direction_hold_m``); off (0), the
    thesis' ``misaligned`` follows."""
    cfg = RowsConfig(track_direction_hold_m=hold_m)
    det = RowDetector(cfg)
    still = Motion(0.0, 0.0, 0.0, 0.1, True)
    xyz, t = vlp16_cloud(vineyard(width=2.5, neighbours=False))
    for k in range(5):
        assert det.detect(xyz, t, 0.1 * k, motion=still).status is RowStatus.OK
    xyz2, t2 = vlp16_cloud(vineyard(width=2.5, yaw_deg=70.0, neighbours=False))
    n = cfg.track_reinit_frames + int(cfg.track_max_coast_s / 0.1) + 5
    res = [det.detect(xyz2, t2, 0.5 + 0.1 * k, motion=still) for k in range(n)]
    statuses = {r.status for r in res}
    if hold_m > 0:
        assert RowStatus.MISALIGNED not in statuses and res[-1].status is RowStatus.NO_ROW
        assert "across the row the last track followed" in res[-1].reason
    else:
        assert res[-1].status is RowStatus.MISALIGNED


def test_lines_across_the_row_count_once_the_rover_turned_or_drove_on():
    """The held direction turns with the rover: turned 70 deg towards the crop, the lines across
    are the row's (``misaligned``, the thesis' fallback); driven farther than
    ``track_direction_hold_m``, the lost direction is forgotten."""
    cfg = RowsConfig()
    xyz, t = vlp16_cloud(vineyard(width=2.5, neighbours=False))
    xyz2, t2 = vlp16_cloud(vineyard(width=2.5, yaw_deg=70.0, neighbours=False))
    empty = np.zeros((0, 3), np.float32)
    for turn, dx in ((math.radians(70.0) / 10, 0.0), (0.0, 0.6)):
        det = RowDetector(cfg)
        for k in range(5):
            det.detect(xyz, t, 0.1 * k, motion=Motion(0.0, 0.0, 0.0, 0.1, True))
        for k in range(5, 5 + int(cfg.track_max_coast_s / 0.1) + 2):  # nothing seen: the track ends
            det.detect(empty, t, 0.1 * k, motion=Motion(0.0, 0.0, 0.0, 0.1, True))
        assert not det.state.track.active and det.state.track.lost_direction == pytest.approx(0.0, abs=0.05)
        for k in range(10):  # turning on the spot, or driving on 6 m
            det.detect(empty, t, 2.0 + 0.1 * k, motion=Motion(dx, 0.0, turn, 0.1, True))
        assert det.detect(xyz2, t2, 3.0, motion=Motion(0.0, 0.0, 0.0, 0.1, True)).status is RowStatus.MISALIGNED


def test_a_border_fit_seeks_the_tracked_row_past_the_next_row_seen_through_its_gaps():
    """A border's points hold its own canopy edge (gappy, rough) and as many of the next row's,
    seen through the gaps 2 m farther out: the median residual scale spans both, so the
    M-estimate lies between them (`not a line`); from the tracked line with a fixed scale the
    biweight keeps the near row."""
    rng = np.random.default_rng(5)
    x_near, x_far = rng.uniform(0.5, 4.5, 40), rng.uniform(0.5, 4.5, 40)
    x = np.concatenate([x_near, x_far])
    y = np.concatenate([-1.25 + rng.normal(0.0, 0.1, x_near.size), -3.25 + rng.normal(0.0, 0.08, x_far.size)])
    w = 1.0 / (1.0 + 0.3 * np.hypot(x, y))
    cfg = RowsConfig()
    plain = robust_fit(x, y, w, cfg.fit_scale_floor, start=Line(0.0, -1.4))
    assert plain.sigma > cfg.max_border_sigma  # the case: rejected as "not a line" before
    near = robust_fit(x, y, w, cfg.fit_scale_floor, start=Line(0.0, -1.4), scale=cfg.max_border_sigma)
    assert abs(near.line.b + 1.25) < 0.05 and slope_err_deg(near.line, Line(0.0, -1.25)) < SLOPE_TOL_DEG
    assert near.sigma < 0.12 and near.n_inliers == pytest.approx(x_near.size, abs=3)
    # in the detector: the tracked right border takes that fit; without a track nothing is "nearest"
    det, _, _, _ = _tracked(cfg, 3)
    pts = np.column_stack([x, y]).astype(np.float32)
    fit, why, _ = det._border_fit("right", pts, det.state.track)
    assert fit is not None and why == "" and abs(fit.line.b + 1.25) < 0.05, why
    fit, why, _ = det._border_fit("right", pts, None)
    assert fit is None and "scatter" in why
