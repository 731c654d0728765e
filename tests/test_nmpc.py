"""NMPC: closed loop in the kinematic simulator (tests/kinematic_sim.py) and failure behaviour."""

import math

import numpy as np
import pytest

from rowbag.config import NmpcConfig
from rowbag.control import objective as obj
from rowbag.control.nmpc import NmpcController, weights_of
from rowbag.errors import ConfigError
from rowbag.control.unicycle import IDENTITY_STATE, simulate
from rowbag.types import ControlResult, Line, SolveStatus

from tests.kinematic_sim import arc_lane, box_points, run, straight_lane

CFG = NmpcConfig()
WIDTH = 1.9  # lane lines after the safety margins of a 2.5 m row


@pytest.fixture(scope="module")
def ctrl():
    c = NmpcController(CFG)
    c.warm_up()
    return c


@pytest.fixture(scope="module")
def ipopt_ctrl():
    c = NmpcController(NmpcConfig(solver="ipopt"))
    c.warm_up()
    return c


def _fresh(ctrl):
    ctrl.reset()
    return ctrl


@pytest.mark.parametrize("solver", ["fatrop", "ipopt"])
def test_straight_lane_converges_to_centre_at_full_speed(solver, ctrl, ipopt_ctrl):
    ctrl = ctrl if solver == "fatrop" else ipopt_ctrl
    log = run(_fresh(ctrl), straight_lane(WIDTH), pose0=(0.0, 0.2, 0.1), steps=40, dt=CFG.dt)
    p = log.xyyaw
    assert abs(p[-1, 1]) < 0.03 and abs(p[-1, 2]) < 0.03
    v = np.array(log.commands)[20:, 0]
    assert v.min() >= 0.95 * CFG.v_max
    assert all(r.status is SolveStatus.OK for r in log.results)


def test_half_metre_offset_converges(ctrl):
    log = run(_fresh(ctrl), straight_lane(WIDTH), pose0=(0.0, -0.5, 0.0), steps=50, dt=CFG.dt)
    y = log.xyyaw[:, 1]
    assert abs(y[-1]) < 0.05
    assert np.all(np.diff(np.abs(y[:30])) < 1e-3)  # no overshoot on the way in


def test_right_lane_converges_to_right_lane_centre(ctrl):
    log = run(_fresh(ctrl), straight_lane(WIDTH), pose0=(0.0, 0.0, 0.0), steps=50, dt=CFG.dt, lane="right")
    assert log.xyyaw[-1, 1] == pytest.approx(-WIDTH / 4, abs=0.05)


def test_heading_cap_cost_is_flat_below_the_cap_and_steep_above() -> None:
    cap = 0.45
    lane = obj.Lanes(0.3, 1.0, 0.3, -1.0)  # lanes heading atan(0.3) in the rover frame

    def cost(rel):
        th = math.atan(0.3) + rel
        return obj.heading_cap_cost(math.cos(th / 2), math.sin(th / 2), lane, cap)

    assert cost(0.0) == pytest.approx(0.0, abs=1e-12)
    assert cost(cap) == pytest.approx(1.0) and cost(-cap) == pytest.approx(1.0)
    assert cost(cap / 2) < 0.01 and cost(1.5 * cap) > 10


def test_right_lane_change_in_a_wide_row_keeps_the_heading_cap(ctrl):
    """From the row centre into the right lane of a 3 m lane: without the cap the NMPC turns
    ~0.5 rad into the lane (a camera then loses the far wall); with it it stays near the cap
    (0.45 rad) and still converges."""
    log = run(_fresh(ctrl), straight_lane(3.0), pose0=(0.0, 0.0, 0.0), steps=60, dt=CFG.dt, lane="right")
    p = log.xyyaw
    assert np.abs(p[:, 2]).max() < CFG.heading_cap
    assert p[-1, 1] == pytest.approx(-0.75, abs=0.03)
    free = NmpcController(NmpcConfig(k_heading=0.0))
    assert np.abs(run(free, straight_lane(3.0), pose0=(0.0, 0.0, 0.0), steps=30, dt=CFG.dt, lane="right").xyyaw[:, 2]).max() > 0.5


def test_heading_cap_out_of_range_is_a_config_error():
    with pytest.raises(ConfigError, match="heading_cap"):
        NmpcController(NmpcConfig(heading_cap=0.0))


@pytest.mark.parametrize("solver", ["fatrop", "ipopt"])
def test_box_obstacle_in_lane_is_passed_with_clearance(solver, ctrl, ipopt_ctrl):
    ctrl = ctrl if solver == "fatrop" else ipopt_ctrl
    g = np.linspace(-0.2, 0.2, 6)
    box = np.array([(3.0 + dx, 0.1 + dy) for dx in g for dy in g if max(abs(dx), abs(dy)) > 0.19])
    log = run(_fresh(ctrl), straight_lane(WIDTH), pose0=(0.0, 0.0, 0.0), steps=60, dt=CFG.dt, obstacles_world=box)
    p = log.xyyaw
    clearance = np.min(np.linalg.norm(p[:, None, :2] - box[None], axis=2))
    assert clearance >= CFG.obstacle_radius - 2e-3
    assert p[-1, 0] > 3.5  # got past the box
    assert np.all(np.abs(p[:, 1]) < WIDTH / 2)  # stayed inside the lane lines


def test_curved_lane_is_followed(ctrl):
    radius = 8.0
    log = run(_fresh(ctrl), arc_lane(radius, WIDTH), pose0=(0.0, 0.0, 0.0), steps=60, dt=CFG.dt)
    p = log.xyyaw
    lateral = np.abs(np.hypot(p[:, 0], p[:, 1] - radius) - radius)
    assert lateral.max() < 0.15
    assert math.atan2(p[-1, 0], radius - p[-1, 1]) > 0.5  # travelled > 0.5 rad along the arc


def test_result_contents_and_objective_consistency(ctrl):
    left, right = Line(0.05, 0.9), Line(0.05, -1.0)
    r = _fresh(ctrl).solve(left, right, np.array([[1.0, 0.6]]), (0.2, 0.0))
    assert isinstance(r, ControlResult) and r.status is SolveStatus.OK
    assert r.predicted.shape == (CFG.horizon + 1, 3) and r.controls.shape == (CFG.horizon, 2)
    assert r.iterations > 0 and r.solve_ms > 0
    np.testing.assert_allclose(r.predicted[0], 0.0)
    assert (r.v, r.w) == (r.controls[0, 0], r.controls[0, 1])
    X = simulate(IDENTITY_STATE, r.controls, CFG.dt).T
    f = obj.objective(X, r.controls.T, (0.2, 0.0), obj.Lanes(left.a, left.b, right.a, right.b), weights_of(CFG))
    assert r.objective == pytest.approx(f, abs=1e-5)  # no slack used: same cost as numpy twin


def test_obstacle_within_radius_stays_feasible_and_moves_away(ctrl):
    r = _fresh(ctrl).solve(Line(0, 0.95), Line(0, -0.95), np.array([[0.1, 0.2]]), (0.0, 0.0))
    assert r.status in (SolveStatus.OK, SolveStatus.MAX_ITER)
    d = np.hypot(r.predicted[:, 0] - 0.1, r.predicted[:, 1] - 0.2)
    assert d[-1] > CFG.obstacle_radius


@pytest.mark.parametrize(
    "left,right,obst,last",
    [
        (Line(float("nan"), 1.0), Line(0.0, -1.0), None, (0.3, 0.1)),
        (None, Line(0.0, -1.0), None, (0.3, 0.1)),
        (Line(0.0, -1.0), Line(0.0, 1.0), None, (0.3, 0.1)),  # swapped
        (Line(0.0, 1.0), Line(0.0, -1.0), np.array([[1.0, np.inf]]), (0.3, 0.1)),
    ],
)
def test_bad_input_gives_decayed_safe_command(ctrl, left, right, obst, last):
    r = ctrl.solve(left, right, obst, last)
    assert r.status is SolveStatus.BAD_INPUT and r.source == "safe"
    assert (r.v, r.w) == pytest.approx((0.3 * CFG.decay, 0.1 * CFG.decay))


class _Broken:
    def __call__(self, **kw):
        raise RuntimeError("solver crashed")


def _break_primary(c: NmpcController) -> None:
    """Make every NLP size of the primary solver raise (obstacle-free and all re-solve sizes)."""
    k = c.cfg.obstacles_per_step
    for size in [0] + [k * 2**i for i in range(c.cfg.max_resolves + 1)]:
        c.problem(size).solver = _Broken()


def test_solver_failure_gives_stop_command_when_configured():
    c = NmpcController(NmpcConfig(failure_mode="stop", backup_solver=""))
    _break_primary(c)
    r = c.solve(Line(0, 1), Line(0, -1), None, (0.3, 0.1))
    assert r.status is SolveStatus.FAILED and (r.v, r.w) == (0.0, 0.0) and r.source == "safe"
    assert c.last_failure


def test_backup_solver_takes_over_when_primary_fails():
    c = NmpcController(NmpcConfig(solver="fatrop", backup_solver="ipopt"))
    _break_primary(c)
    r = c.solve(Line(0, 1), Line(0, -1), np.array([[1.0, 0.5]]), (0.3, 0.0))
    assert r.status is SolveStatus.OK and r.source == "nmpc" and c.last_attempts >= 2


@pytest.mark.parametrize("solver", ["fatrop", "ipopt"])
def test_iteration_cap_reports_max_iter_with_usable_command(solver):
    c = NmpcController(NmpcConfig(max_iter=1, warm_start=False, solver=solver, backup_solver=""))
    r = c.solve(Line(0, 1), Line(0, -1), None, (0.0, 0.0))
    assert r.status is SolveStatus.MAX_ITER and r.source == "nmpc"
    assert 0.0 <= r.v <= c.cfg.v_max and abs(r.w) <= c.cfg.w_max
    if solver == "ipopt":
        assert r.iterations == 1


def test_deterministic():
    out = []
    for _ in range(2):
        c = NmpcController(CFG)
        res = [c.solve(Line(0.02, 0.9), Line(0.02, -1.0), np.array([[1.2, 0.1], [1.3, 0.2]]), (0.1, 0.0)) for _ in range(3)]
        out.append([(r.v, r.w, r.objective, r.predicted.tobytes()) for r in res])
    assert out[0] == out[1]


def test_none_last_command_is_bad_input(ctrl):
    r = ctrl.solve(Line(0, 1), Line(0, -1), None, None)
    assert r.status is SolveStatus.BAD_INPUT and (r.v, r.w) == (0.0, 0.0)
    assert ctrl.last_failure


def test_unknown_solver_is_a_config_error():
    from rowbag.errors import ConfigError

    with pytest.raises(ConfigError):
        NmpcController(NmpcConfig(solver="nope"))


def test_cold_starts_next_to_clusters_never_violate_any_point(ctrl):
    """Screening + verification + multi-start: eq. 5.12 holds for ALL points, not just screened."""
    rng = np.random.default_rng(3)
    for _ in range(8):
        box = box_points(50, (rng.uniform(1.2, 1.8), rng.uniform(-0.3, 0.3)), rng.uniform(0.3, 0.5))
        r = _fresh(ctrl).solve(Line(0.0, 0.95), Line(0.0, -0.95), box, (float(rng.uniform(0, 0.4)), 0.0))
        assert r.status is SolveStatus.OK
        d = np.linalg.norm(r.predicted[1:, None, :2] - box[None], axis=2).min()
        assert d >= CFG.obstacle_radius - 1e-3


def _box_lane():
    return Line(0.0, 0.95), Line(0.0, -0.95)


def test_plan_class_tells_left_right_and_stop():
    from rowbag.control.nmpc import plan_class

    lanes = obj.Lanes(0.0, 0.95, 0.0, -0.95)
    box = box_points(20, (1.0, 0.0), 0.3)
    xs = np.linspace(0.08, 1.6, CFG.horizon)
    assert plan_class(np.column_stack([xs, np.full_like(xs, 0.6)]), box, lanes, CFG) == 1
    assert plan_class(np.column_stack([xs, np.full_like(xs, -0.6)]), box, lanes, CFG) == -1
    assert plan_class(np.zeros((CFG.horizon, 2)), box, lanes, CFG) == 0


@pytest.mark.parametrize("side", [1, -1])
def test_detour_guess_passes_on_the_requested_side_with_clearance(side):
    from rowbag.control.nmpc import detour_controls, plan_class

    lanes = obj.Lanes(0.0, 0.95, 0.0, -0.95)
    box = box_points(20, (1.3, 0.0), 0.3)  # far enough ahead to swerve at detour_turn_rate
    U = detour_controls(CFG, lanes, box, side)
    assert U.shape == (2, CFG.horizon) and np.all(np.abs(U[1]) <= CFG.detour_turn_rate)
    path = simulate(IDENTITY_STATE, U.T, CFG.dt)[1:, :2]
    assert plan_class(path, box, lanes, CFG) == side
    assert np.linalg.norm(path[:, None] - box[None], axis=2).min() >= CFG.obstacle_radius


def test_cold_start_in_front_of_a_box_is_bounded_and_takes_the_freer_side(ctrl):
    """Box in the left half of the lane: the plan passes it on the right, with clearance, using
    at most 3 solver starts (first + one alternative + backup)."""
    from rowbag.control.nmpc import plan_class

    box = box_points(50, (1.3, 0.3), 0.4)
    r = _fresh(ctrl).solve(*_box_lane(), box, (0.3, 0.0))
    assert r.status is SolveStatus.OK and 2 <= ctrl.last_attempts <= 3
    assert plan_class(r.predicted[1:, :2], box, obj.Lanes(0.0, 0.95, 0.0, -0.95), CFG) == -1
    assert np.linalg.norm(r.predicted[1:, None, :2] - box[None], axis=2).min() >= CFG.obstacle_radius - 1e-3


def test_warm_frames_past_a_box_use_few_starts(ctrl):
    box = np.array([[1.3 + dx, 0.3 + dy] for dx in (-0.2, 0.2) for dy in np.linspace(-0.2, 0.2, 5)])
    log = run(_fresh(ctrl), straight_lane(WIDTH), steps=15, dt=CFG.dt, obstacles_world=box)
    assert all(r.status is SolveStatus.OK for r in log.results)
    assert ctrl.last_attempts <= 3


def test_solve_from_own_solution_reproduces_its_objective(ctrl):
    box = box_points(20, (1.2, 0.1), 0.3)
    r = _fresh(ctrl).solve(*_box_lane(), box, (0.3, 0.0))
    again = ctrl.solve_from(*_box_lane(), box, (0.3, 0.0), r.controls)
    assert again.status is SolveStatus.OK
    assert again.objective == pytest.approx(r.objective, rel=1e-4)


# ------------------------------------------------------------------ obstacle memory


def test_obstacle_memory_keeps_unseen_points_in_the_odometry_frame():
    from rowbag.control.nmpc import ObstacleMemory
    from rowbag.types import Pose2D

    mem = ObstacleMemory(cell=0.05, reach=2.0, behind=0.35)  # min_views 1: every point is remembered
    seen = mem.update(np.array([[1.0, 0.0], [1.0, 0.01]]), Pose2D(0.0, 0.0, 0.0))
    assert len(seen) == 1  # the two points share a 5 cm cell
    # the rover moved 0.5 m and turned 90 deg left; the sensor sees nothing now
    now = mem.update(np.zeros((0, 2)), Pose2D(0.5, 0.0, math.pi / 2))
    assert now == pytest.approx(np.array([[0.0, -0.5]]), abs=0.03)  # on the rover's right
    assert mem.free_distance(Pose2D(0.5, 0.0, 0.0), 0.35) == pytest.approx(0.5 - 0.35, abs=0.03)
    assert mem.free_distance(Pose2D(0.5, 0.0, math.pi), 0.35) == math.inf  # behind: nothing ahead
    assert len(mem.update(np.zeros((0, 2)), Pose2D(1.5, 0.0, 0.0))) == 0  # passed (x < -R): dropped


def test_solve_with_pose_avoids_a_box_the_sensor_no_longer_sees():
    from rowbag.types import Pose2D

    ctrl = NmpcController(CFG)
    left, right = Line(0.0, WIDTH / 2), Line(0.0, -WIDTH / 2)
    g = np.linspace(-0.25, 0.25, 11)
    box = np.array([(1.0 + dx, dy) for dx in g for dy in g if max(abs(dx), abs(dy)) > 0.24])
    ctrl.solve(left, right, box, (0.4, 0.0), pose=Pose2D(0.0, 0.0, 0.0))
    ctrl.solve(left, right, box - [0.05, 0.0], (0.4, 0.0), pose=Pose2D(0.05, 0.0, 0.0))  # seen twice: remembered
    blind = ctrl.solve(left, right, np.zeros((0, 2)), (0.4, 0.0), pose=Pose2D(0.1, 0.0, 0.0))
    path = np.asarray(blind.predicted)[:, :2] + [0.1, 0.0]  # back in the odometry frame
    assert np.linalg.norm(path[:, None] - box[None], axis=2).min() >= CFG.obstacle_radius - 2e-3
    ctrl.reset()  # forgets the memory: the box is gone for the NMPC
    free = ctrl.solve(left, right, np.zeros((0, 2)), (0.4, 0.0), pose=Pose2D(0.1, 0.0, 0.0))
    assert np.asarray(free.predicted)[-1, 0] > 1.5  # full speed straight on


def test_straight_ahead_guard_stops_for_the_body_not_for_leaves_beside_it():
    """Issue 8 (curved/d435/right): the mission's coast stops on ``free_distance``. Leaves of a
    curving wall 0.33 m beside the straight path (inside R, outside the body) stopped it 1.1 m
    before the row end; the guard (``guard_radius``) only stops for what the body would meet."""
    from rowbag.types import Pose2D

    ctrl = NmpcController(CFG)
    left, right = Line(0.0, 0.32), Line(0.0, -0.32)
    leaves = np.column_stack([np.arange(0.6, 1.6, 0.05), np.full(20, -0.33)])
    box = np.array([[1.2, dy] for dy in np.linspace(-0.2, 0.2, 9)])
    with_r = NmpcController(NmpcConfig(guard_radius=0.0))  # the guard at R, as before
    for c in (ctrl, with_r):
        for x in (0.0, 0.04):  # seen in two frames: remembered
            c.solve(left, right, leaves - [x, 0.0], (0.4, 0.0), pose=Pose2D(x, 0.0, 0.0))
    assert CFG.guard_radius < 0.33 < CFG.obstacle_radius
    assert ctrl.free_distance(Pose2D(0.04, 0.0, 0.0)) == math.inf
    assert with_r.free_distance(Pose2D(0.04, 0.0, 0.0)) < 0.6
    ctrl.reset()
    for x in (0.0, 0.04):
        ctrl.solve(left, right, box - [x, 0.0], (0.4, 0.0), pose=Pose2D(x, 0.0, 0.0))
    assert ctrl.free_distance(Pose2D(0.04, 0.0, 0.0)) == pytest.approx(1.2 - 0.04 - CFG.guard_radius, abs=0.03)
    with pytest.raises(ConfigError, match="guard_radius"):
        NmpcController(NmpcConfig(guard_radius=0.5))


def test_negative_obstacle_memory_cell_is_a_config_error():
    with pytest.raises(ConfigError, match="obstacle_memory_cell"):
        NmpcController(NmpcConfig(obstacle_memory_cell=-0.1))
    with pytest.raises(ConfigError, match="obstacle_memory_min_views"):
        NmpcController(NmpcConfig(obstacle_memory_min_views=0))


def test_gap_narrower_than_2r_gives_a_clean_stop_not_a_squeeze_on_the_slack():
    """Right half-lane (lines at +-0.32 m), foliage points along y = -0.55 m and a small cluster
    ahead on the path (a tall blade of grass taken for an obstacle): the 0.5 m gap between them
    is narrower than 2R. From the warm start of a straight plan the solver found a local minimum
    that squeezed through it on the slack (objective ~190, heading into the row); the
    stop-in-front start (``stop_controls``) finds the clean stop (objective < 0)."""
    from rowbag.control.nmpc import obstacle_violation, stop_controls

    ctrl = NmpcController(CFG)
    left, right = Line(0.0, 0.32), Line(0.0, -0.32)
    foliage = np.column_stack([np.arange(-0.1, 2.0, 0.05), np.full(42, -0.55)])
    blade = np.array([[1.01, -0.01], [1.05, 0.02], [1.08, 0.04], [1.12, 0.06]])
    ctrl.solve(left, right, foliage, (0.4, 0.0))  # straight plan beside the row: the warm start
    r = ctrl.solve(left, right, np.vstack([blade, foliage]), (0.4, 0.0))
    path = np.asarray(r.predicted)[:, :2]
    assert r.status is SolveStatus.OK and r.objective < 0.0
    assert obstacle_violation(path, np.vstack([blade, foliage]), CFG.obstacle_radius).max() < 2e-3
    assert path[-1, 0] < blade[:, 0].min() - CFG.obstacle_radius + 0.01 and np.abs(path[:, 1]).max() < 0.05
    # the guess itself: straight on, stopping detour_margin before the first point comes within R
    U = stop_controls(CFG, blade)
    travel = np.cumsum(U[0]) * CFG.dt
    assert np.all(U[1] == 0.0) and travel[0] == pytest.approx(CFG.v_max * CFG.dt)
    assert travel[-1] == pytest.approx(1.01 - math.sqrt(CFG.obstacle_radius**2 - 0.01**2) - CFG.detour_margin, abs=1e-9)
    assert np.all(stop_controls(CFG, np.array([[0.2, 0.1]])) == 0.0)  # already within R: stand still
