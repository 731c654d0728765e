"""NMPC row-following controller (thesis 5.2.2): the OCP of rowbag.control.ocp, solved per frame.

Real-time engineering: the NLP is built once (casadi SX, exact sparse Hessian) with all data as
parameters; warm start from the previous solution shifted by one step and re-expressed in the new
rover frame (primal, and the dynamics multipliers for IPOPT); obstacles pruned exactly (a point
farther than R + v_max T_H from the rover can never constrain the horizon), ordered by distance to
the expected path and screened per step (``obstacles_per_step`` nearest to the expected x_k; the
result is verified against ALL points and re-solved, up to ``max_resolves`` times, when one is
violated); iteration / CPU caps; a bounded multi-start (at most 3 solver starts per frame) from
cheap, scored detour / stop guesses when the first solve stops in front of an obstacle, needs
slack, fails or hits the cap (see ``_solve``). Rollouts and eq. 5.13 of candidate controls are one
casadi call (ocp.rollout_cost_function), not a Python loop.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from rowbag.config import NmpcConfig
from rowbag.errors import ConfigError
from rowbag.control import objective as obj
from rowbag.control.compiled import CompiledNlps
from rowbag.control.obstacle_memory import ObstacleMemory, straight_free_distance
from rowbag.control.ocp import Problem, build, rollout_cost_function, weights_of
from rowbag.control.unicycle import NX, rk4_function, states_to_poses, to_frame_of
from rowbag.types import ControlResult, Line, ObstacleView, Pose2D, SolveStatus

__all__ = ["NmpcController", "ObstacleMemory", "plan_class", "safe_command", "weights_of", "reach_radius"]

DUMMY_OBSTACLE = (30.0, 30.0)  # padding slot: far (never active) but well scaled for the solver
_OK_STATUSES = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}
_CAP_STATUSES = {"Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded"}


def reach_radius(cfg: NmpcConfig) -> float:
    """Obstacles farther than this from the rover cannot violate eq. 5.12 within the horizon.

    |p_k| <= v_max k dt for unit quaternions; 5 % + 5 cm covers RK4's intermediate stages.
    """
    return cfg.obstacle_radius + 1.05 * cfg.v_max * cfg.horizon * cfg.dt + 0.05


def validate_inputs(lane_left: Line | None, lane_right: Line | None, obstacles, last_cmd) -> str | None:
    """Return a reason string when the inputs cannot be used, else None."""
    if lane_left is None or lane_right is None:
        return "missing lane line"
    vals = [lane_left.a, lane_left.b, lane_right.a, lane_right.b]
    if not all(math.isfinite(float(v)) for v in vals):
        return "non-finite lane line"
    if lane_left.b <= lane_right.b:
        return "left lane line is not left of the right one"
    try:
        if len(last_cmd) != 2 or not all(math.isfinite(float(v)) for v in last_cmd):
            return "non-finite last command"
        arr = np.asarray(obstacles, float)
    except (TypeError, ValueError):
        return "last command / obstacles not numeric"
    if arr.size and (arr.ndim != 2 or arr.shape[1] < 2):
        return f"obstacles must be (M, 2), got {arr.shape}"
    if arr.size and not np.isfinite(arr[:, :2]).all():
        return "non-finite obstacle point"
    return None


def _nearest_distance(points: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Per point of ``points (K, 2)`` the distance to the nearest of ``others (M, 2)`` (inf: none)."""
    if len(others) == 0:
        return np.full(len(points), np.inf)
    return np.linalg.norm(points[:, None, :] - others[None, :, :], axis=2).min(axis=1)


def relevant_obstacles(obstacles: np.ndarray, path_xy: np.ndarray, reach: float, max_count: int) -> np.ndarray:
    """Obstacle points within ``reach`` of the rover, nearest to ``path_xy (K, 2)`` first, at most
    ``max_count``. Ties keep the input order (stable sort), for determinism."""
    pts = np.asarray(obstacles, float).reshape(-1, 2)
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= reach]
    if len(pts) == 0 or max_count <= 0:
        return np.zeros((0, 2))
    d = _nearest_distance(pts, path_xy)
    return pts[np.argsort(d, kind="stable")[:max_count]]


def screen_per_step(candidates: np.ndarray, paths_xy: np.ndarray, per_step: int) -> np.ndarray:
    """``(per_step, N, 2)``: for each step k the ``per_step`` candidates nearest to the expected
    x_k, padded with far-away dummies. ``paths_xy (N, 2 j)`` holds j expected paths side by side
    (x, y, x, y, ...); a candidate's distance at step k is its distance to the nearest of them."""
    n = len(paths_xy)
    out = np.tile(np.asarray(DUMMY_OBSTACLE, float), (per_step, n, 1))
    if len(candidates) and per_step:
        pts = paths_xy.reshape(n, -1, 2)  # (N, j, 2)
        d = np.linalg.norm(pts[:, :, None, :] - candidates[None, None], axis=3).min(axis=1)  # (N, M)
        order = np.argsort(d, axis=1, kind="stable")[:, :per_step]  # (N, k)
        k = order.shape[1]
        out[:k] = np.transpose(candidates[order], (1, 0, 2))
    return out


def _slack_needed(path_xy: np.ndarray, candidates: np.ndarray, radius: float) -> np.ndarray:
    """Per step the smallest s_k that makes eq. 5.12 (softened) hold: max(R^2 - d_min^2, 0)."""
    d = _nearest_distance(path_xy, candidates)
    return np.maximum(radius**2 - d * d, 0.0)


def obstacle_violation(path_xy: np.ndarray, candidates: np.ndarray, radius: float) -> np.ndarray:
    """Per step max(R - d_min, 0) over ``candidates`` for states ``path_xy (N, 2)``."""
    return np.maximum(radius - _nearest_distance(path_xy, candidates), 0.0)


def lane_coordinates(xy: np.ndarray, lanes: obj.Lanes) -> tuple[np.ndarray, np.ndarray]:
    """(along, lateral) of points ``xy (K, 2)`` w.r.t. the mid line y = a_avg x + b_mid
    (lateral > 0 on the left)."""
    a, b = float(lanes.a_avg), (float(lanes.b_l) + float(lanes.b_r)) / 2.0
    norm = math.hypot(1.0, a)
    xy = np.asarray(xy, float).reshape(-1, 2)
    return (xy[:, 0] + a * xy[:, 1]) / norm, (xy[:, 1] - a * xy[:, 0] - b) / norm


def blocking_points(candidates: np.ndarray, path_xy: np.ndarray, radius: float, margin: float = 0.15) -> np.ndarray:
    """Candidates within ``radius + margin`` of the path (the points a plan has to get around);
    all candidates if none is that close."""
    if len(candidates) == 0:
        return candidates
    near = candidates[_nearest_distance(candidates, np.asarray(path_xy)[:, :2]) <= radius + margin]
    return near if len(near) else candidates


def plan_class(path_xy: np.ndarray, points: np.ndarray, lanes: obj.Lanes, cfg: NmpcConfig) -> int:
    """Local-minimum class of a plan ``x_1..x_N (N, 2)`` w.r.t. a point cluster: 0 = stops
    (its end is nearer than detour_trigger x v_max T_H), else +1 / -1 = passes (or heads for)
    the cluster on the left / right: the sign of its lateral offset from the cluster's mean at
    the step nearest to the cluster along the lane."""
    path_xy = np.asarray(path_xy, float).reshape(-1, 2)
    if len(points) == 0 or np.hypot(*path_xy[-1]) < cfg.detour_trigger * cfg.v_max * cfg.horizon * cfg.dt:
        return 0
    s_p, e_p = lane_coordinates(path_xy, lanes)
    s_o, e_o = lane_coordinates(points, lanes)
    k = int(np.argmin(np.abs(s_p - s_o.mean())))
    return 1 if e_p[k] >= e_o.mean() else -1


def detour_controls(cfg: NmpcConfig, lanes: obj.Lanes, points: np.ndarray, side: int) -> np.ndarray:
    """Controls ``(2, N)`` of a guess that passes ``points`` on ``side`` at v_max: a pure-pursuit
    (lookahead 0.5 m, heading gain 2/s, |w| <= detour_turn_rate) towards the lateral offset
    max/min(e_i) +- (R + detour_margin), back to the mid line after the last point. Plain float
    arithmetic (midpoint unicycle steps), ~50 us; the solver gets the exact model's rollout."""
    s_o, e_o = lane_coordinates(points, lanes)
    if len(points):
        target = float(e_o.max() if side > 0 else e_o.min()) + side * (cfg.obstacle_radius + cfg.detour_margin)
        s_end = float(s_o.max()) + 0.1
    else:
        target, s_end = 0.0, -math.inf
    a, b = float(lanes.a_avg), (float(lanes.b_l) + float(lanes.b_r)) / 2.0
    norm, lane_yaw = math.hypot(1.0, a), math.atan(a)
    x = y = yaw = 0.0
    out = np.zeros((2, cfg.horizon))
    v, dt = cfg.v_max, cfg.dt
    for k in range(cfg.horizon):
        s_r, e_r = (x + a * y) / norm, (y - a * x - b) / norm
        e_t = target if s_r < s_end else 0.0
        err = math.remainder(lane_yaw + math.atan2(e_t - e_r, 0.5) - yaw, math.tau)
        w = min(max(2.0 * err, -cfg.detour_turn_rate), cfg.detour_turn_rate)
        out[:, k] = v, w
        mid = yaw + w * dt / 2
        x, y, yaw = x + v * dt * math.cos(mid), y + v * dt * math.sin(mid), yaw + w * dt
    return out


def stop_controls(cfg: NmpcConfig, points: np.ndarray) -> np.ndarray:
    """Controls ``(2, N)`` of a guess that drives straight ahead at v_max and stops
    ``detour_margin`` before the first of ``points`` (rover frame) would come within R (at once
    if one already is): the "stop in front" local minimum, which a solve from standing still
    (U = 0) can miss for a plan that squeezes through a gap narrower than 2R on the slack."""
    out = np.zeros((2, cfg.horizon))
    free = straight_free_distance(np.asarray(points, float).reshape(-1, 2), cfg.obstacle_radius)
    if free > 0.0:
        free -= cfg.detour_margin
    travelled = np.minimum(np.arange(1, cfg.horizon + 1) * cfg.v_max * cfg.dt, max(free, 0.0))
    out[0] = np.diff(travelled, prepend=0.0) / cfg.dt
    return out


class NmpcController:
    """``solve(lane_left, lane_right, obstacles (M, 2), last_cmd (v, w), pose=None) -> ControlResult``;
    never raises. With ``pose`` (odometry, base_link), obstacle points are remembered
    (ObstacleMemory) and the NMPC avoids the ones the sensor no longer sees too."""

    def __init__(self, cfg: NmpcConfig | None = None, compiled: str = "off"):
        """``compiled``: use NLPs compiled to C (rowbag.control.compiled; same results, ~2x faster
        solves): "off", "cached" (those already in the cache) or "on" (and compile the missing
        ones in the background)."""
        self.cfg = cfg or NmpcConfig()
        if self.cfg.solver not in ("fatrop", "ipopt"):
            raise ConfigError(f"config key 'nmpc.solver' must be 'fatrop' or 'ipopt', got {self.cfg.solver!r}")
        if self.cfg.backup_solver not in ("", "fatrop", "ipopt"):
            raise ConfigError(f"config key 'nmpc.backup_solver' must be '', 'fatrop' or 'ipopt', got {self.cfg.backup_solver!r}")
        if self.cfg.failure_mode not in ("stop", "decay"):
            raise ConfigError(f"config key 'nmpc.failure_mode' must be 'stop' or 'decay', got {self.cfg.failure_mode!r}")
        if self.cfg.k_heading < 0 or not 0 < self.cfg.heading_cap <= math.pi / 2:
            raise ConfigError("config keys 'nmpc.k_heading' must be >= 0 and 'nmpc.heading_cap' in (0, pi/2] rad, "
                              f"got {self.cfg.k_heading} and {self.cfg.heading_cap}")
        if not 0 <= self.cfg.guard_radius <= self.cfg.obstacle_radius:
            raise ConfigError(f"config key 'nmpc.guard_radius' must be in [0, nmpc.obstacle_radius] m, got {self.cfg.guard_radius}")
        if not self.cfg.obstacle_memory_cell >= 0:
            raise ConfigError(f"config key 'nmpc.obstacle_memory_cell' must be >= 0 m, got {self.cfg.obstacle_memory_cell}")
        if self.cfg.obstacle_memory_min_views < 1:
            raise ConfigError(f"config key 'nmpc.obstacle_memory_min_views' must be >= 1, got {self.cfg.obstacle_memory_min_views}")
        self._problems: dict[tuple[str, int], Problem] = {}
        self._compiled = CompiledNlps(self.cfg, compiled)
        self._step = rk4_function(self.cfg.dt)
        # (U, lane params) -> (states, eq. 5.13), without / with obstacle points in reach
        self._rollouts = (rollout_cost_function(self.cfg, False), rollout_cost_function(self.cfg, True))
        self._prev: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None] | None = None  # U, X, S, lam
        self.last_failure: str | None = None  # why the last solve returned a safe command
        self.last_attempts = 0  # solver starts used by the last solve (multi-start diagnostics)
        self._detour_cooldown = 0  # frames to skip the "slow" multi-start trigger
        self.memory = ObstacleMemory(self.cfg.obstacle_memory_cell,
                                     max(reach_radius(self.cfg), self.cfg.obstacle_memory_range), self.cfg.obstacle_radius,
                                     self.cfg.obstacle_memory_min_views, self.cfg.obstacle_memory_forget_after)

    # ------------------------------------------------------------------ public
    def reset(self, keep_obstacles: bool = False) -> None:
        """Forget the warm start and the obstacle memory (new row, after a jump in time);
        ``keep_obstacles``: only the warm start (after another branch commanded: the odometry
        frame, and with it the remembered points, is still valid)."""
        self._prev = None
        self._detour_cooldown = 0
        if not keep_obstacles:
            self.memory.clear()

    def problem(self, per_step: int, solver: str | None = None) -> Problem:
        """The NLP with ``per_step`` obstacle slots per step (0: no obstacle constraints, used
        when no point is in reach: exact, and cheaper) for ``solver`` (default cfg.solver);
        built on first use, then reused."""
        solver = solver or self.cfg.solver
        key = (solver, per_step)
        if key not in self._problems:
            cfg = dataclasses.replace(self.cfg, solver=solver)
            prob = self._compiled.prebuilt(per_step, solver, lambda lib: build(cfg, per_step, library=lib))
            if prob is None:
                prob = build(cfg, per_step)
                self._compiled.attach(prob, per_step, solver)
            self._problems[key] = prob
        self._compiled.poll()
        return self._problems[key]

    def wait_compiled(self, timeout: float = 300.0) -> bool:
        """Block until the NLPs being compiled are in use (benchmarks); False on timeout."""
        return self._compiled.wait(timeout)

    def warm_up(self, full: bool = True) -> None:
        """Build the NLPs a solve may use now, ~0.1 s each: ``full``, every one (all re-solve
        sizes, primary and backup solver: timing loops then see no build time); else those of a
        first start (primary solver, 0 and ``obstacles_per_step`` slots), the others being built
        when first needed (re-solves and backup starts are rare)."""
        sizes = [0] + [self.cfg.obstacles_per_step * 2**i for i in range(self.cfg.max_resolves + 1 if full else 1)]
        solvers = (self.cfg.solver, self.cfg.backup_solver) if full else (self.cfg.solver,)
        for solver in dict.fromkeys(s for s in solvers if s):
            for k in sizes:
                self.problem(k, solver)

    def solve(self, lane_left: Line | None, lane_right: Line | None, obstacles=None, last_cmd=(0.0, 0.0),
              pose: Pose2D | None = None, view: ObstacleView | None = None) -> ControlResult:
        t0 = time.perf_counter()
        obstacles = np.zeros((0, 2)) if obstacles is None else obstacles
        reason = validate_inputs(lane_left, lane_right, obstacles, last_cmd)
        self.last_failure = reason
        if reason is not None:
            self._prev = None
            return self._safe(SolveStatus.BAD_INPUT, last_cmd, t0)
        try:
            pts = np.asarray(obstacles, float)
            pts = pts[:, :2] if pts.size else np.zeros((0, 2))
            if pose is not None and self.cfg.obstacle_memory_cell > 0:
                pts = self.memory.update(pts, pose, view)
            return self._solve(lane_left, lane_right, pts, (float(last_cmd[0]), float(last_cmd[1])), t0)
        except Exception as exc:  # noqa: BLE001 - contract: a solver error yields a safe command
            self._prev = None
            self.last_failure = f"solver error: {exc}".splitlines()[0]
            return self._safe(SolveStatus.FAILED, last_cmd, t0)

    def free_distance(self, pose: Pose2D | None, seen: np.ndarray | None = None) -> float:
        """How far the rover can drive straight ahead before an obstacle point comes within
        ``guard_radius`` (R if 0): a remembered one (with ``pose``) or one of ``seen`` (rover
        frame, this frame's); inf: none."""
        radius = self.cfg.guard_radius or self.cfg.obstacle_radius
        free = self.memory.free_distance(pose, radius) if pose is not None else math.inf
        if seen is not None and len(seen):
            free = min(free, straight_free_distance(np.asarray(seen, float).reshape(-1, 2), radius))
        return free

    def solve_from(self, lane_left: Line, lane_right: Line, obstacles, last_cmd, controls: np.ndarray) -> ControlResult:
        """ONE start of the primary solver from ``controls (N, 2)`` (screening and verification as
        in :meth:`solve`; no multi-start, warm start untouched). For diagnostics: e.g. whether
        another solver's solution is a local minimum of this OCP too (benchmarks/nmpc.py)."""
        t0 = time.perf_counter()
        obstacles = np.zeros((0, 2)) if obstacles is None else obstacles
        reason = validate_inputs(lane_left, lane_right, obstacles, last_cmd)
        if reason is not None:
            return self._safe(SolveStatus.BAD_INPUT, last_cmd, t0)
        pts = np.asarray(obstacles, float).reshape(-1, 2)
        guess = self._guess_of(np.asarray(controls, float).reshape(self.cfg.horizon, 2).T)
        path0 = np.vstack([[0.0, 0.0], guess[1][:2].T])
        cand = relevant_obstacles(pts, path0, reach_radius(self.cfg), self.cfg.max_obstacles)
        lane_p = [lane_left.a, lane_left.b, lane_right.a, lane_right.b, float(last_cmd[0]), float(last_cmd[1])]
        res = self._attempt(self.cfg.solver, lane_p, cand, self._with_slack(guess, cand), None)
        if not res["ok"]:
            return self._safe(SolveStatus.FAILED, last_cmd, t0, iterations=res["iterations"])
        return self._result(res, res["iterations"], t0)

    # ------------------------------------------------------------------ internals
    def _initial_guess(self, last_cmd: tuple[float, float]):
        """(U, X, S), dynamics multipliers: the previous solution shifted by one step and
        expressed in the new rover frame, else a rollout of the last command."""
        cfg, n = self.cfg, self.cfg.horizon
        if cfg.warm_start and self._prev is not None:
            U, X, S, lam = self._prev
            U = np.column_stack([U[:, 1:], U[:, -1:]])
            X = to_frame_of(X.T, X[:, 0]).T  # new frame = predicted pose after one step
            X = np.column_stack([X[:, 1:], np.asarray(self._step(X[:, -1], U[:, -1])).reshape(NX, 1)])
            S = np.concatenate([S[1:], S[-1:]])
            if lam is not None:
                lam = lam.reshape(n, NX)
                lam = np.vstack([lam[1:], lam[-1:]]).ravel()
            return (U, X, S), lam
        v0 = float(np.clip(last_cmd[0], cfg.v_min, cfg.v_max))
        w0 = float(np.clip(last_cmd[1], -cfg.w_max, cfg.w_max))
        return self._guess_of(np.tile([[v0], [w0]], (1, n))), None

    def _guess_of(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(U, X_1..X_N, S = 0) for controls ``U (2, N)`` (X: the discrete model's rollout)."""
        X = np.asarray(self._rollouts[0](U, np.zeros(6))[0])
        return U, X[:, 1:], np.zeros(self.cfg.horizon)

    def _with_slack(self, guess, cand: np.ndarray):
        """``guess`` with the slack its path needs (eq. 5.12 softened), so that the solver
        starts primal feasible: e.g. the step appended by the shift may end inside R."""
        U, X, S = guess
        return U, X, np.maximum(S, _slack_needed(X[:2].T, cand, self.cfg.obstacle_radius))

    def _alternatives(self, lanes: obj.Lanes, lane_p: list, blocking: np.ndarray, cand: np.ndarray) -> list[tuple[float, int, tuple]]:
        """Cheap candidate starts, best first: detour left (+1), detour right (-1), stop in front
        (0, ``stop_controls``), each scored by eq. 5.13 of its rollout + the slack penalty its
        path would need (one casadi call each, ~20 us): a proxy for the local minimum it leads to."""
        cfg, n = self.cfg, self.cfg.horizon
        out = []
        for cls, U in ((1, detour_controls(cfg, lanes, blocking, 1)), (-1, detour_controls(cfg, lanes, blocking, -1)), (0, stop_controls(cfg, cand))):
            X, f = self._rollouts[1](U, lane_p)  # only called with points in reach
            X = np.asarray(X)
            score = float(f) + cfg.slack_weight * float(np.sum(_slack_needed(X[:2, 1:].T, cand, cfg.obstacle_radius)))
            out.append((score, cls, (U, X[:, 1:], np.zeros(n))))
        return sorted(out, key=lambda t: t[0])  # stable: ties keep left, right, still

    def _solve(self, lane_left: Line, lane_right: Line, obstacles: np.ndarray, last_cmd, t0: float) -> ControlResult:
        cfg = self.cfg
        warm = cfg.warm_start and self._prev is not None
        guess, lam = self._initial_guess(last_cmd)
        path0 = np.vstack([[0.0, 0.0], guess[1][:2].T])
        cand = relevant_obstacles(obstacles, path0, reach_radius(cfg), cfg.max_obstacles)
        lane_p = [lane_left.a, lane_left.b, lane_right.a, lane_right.b, *last_cmd]
        lanes = obj.Lanes(*lane_p[:4])
        # Bounded multi-start against the local minima of the non-convex OCP (pass left, pass
        # right, stop in front; and driving through a cluster on the slack). Cold start (no warm
        # start) whose rollout hits a point: start from the best-scoring of the cheap alternatives
        # instead of from inside the cluster, and always try the best one of another class than
        # the result too. (Doing that on every cold start with points in reach fixed 1 of 300
        # benchmark problems but doubled the p95 iterations at 50 points.) Warm start:
        # try ONE alternative (best-scoring, of another class than the result) only if the result
        # is doubtful (failed, capped, on the slack) or slow (travels < detour_trigger of
        # v_max T_H). The lower objective (eq. 5.13 + slack) wins. If still doubtful, the backup
        # solver makes ONE more start: at most 3 starts per frame, each <= max_resolves re-solves.
        alts, first = None, None
        cold = bool(len(cand)) and not warm
        cold_blocked = cold and obstacle_violation(guess[1][:2].T, cand, cfg.obstacle_radius).max() > 0
        if cold_blocked and cfg.detour_trigger > 0:
            alts = self._alternatives(lanes, lane_p, blocking_points(cand, path0, cfg.obstacle_radius), cand)
            first, guess = alts[0][1], alts[0][2]
        self.last_attempts = 1
        best = self._attempt(cfg.solver, lane_p, cand, self._with_slack(guess, cand), lam)
        iterations = best["iterations"]
        alt = None
        if len(cand) and cfg.detour_trigger > 0:
            travel = float(np.hypot(*best["states"][:2, -1])) if best["ok"] else 0.0
            slow = travel < cfg.detour_trigger * cfg.v_max * cfg.horizon * cfg.dt
            if slow and not cold and not _doubtful(best) and self._detour_cooldown > 0:
                self._detour_cooldown -= 1  # the last alternative start lost to the warm start
            elif cold_blocked or _doubtful(best) or slow:
                ref_path = best["states"][:2, 1:].T if best["ok"] else path0
                if alts is None:
                    alts = self._alternatives(lanes, lane_p, blocking_points(cand, np.vstack([path0, ref_path]), cfg.obstacle_radius), cand)
                taken = plan_class(ref_path, blocking_points(cand, ref_path, cfg.obstacle_radius), lanes, cfg) if best["ok"] else None
                others = [g for _, cls, g in alts if cls != taken and cls != first] or [alts[0][2]]
                alt = others[0]
                prior = best
                best, its = self._best_of(cfg.solver, lane_p, cand, [alt], best, t0)
                iterations += its
                self._detour_cooldown = cfg.detour_cooldown if best is prior else 0
        if _doubtful(best) and cfg.backup_solver and cfg.backup_solver != cfg.solver:
            best, its = self._best_of(cfg.backup_solver, lane_p, cand, [alt or guess], best, t0)
            iterations += its
        if not best["ok"]:
            self._prev = None
            self.last_failure = "solver did not converge"
            return self._safe(SolveStatus.FAILED, last_cmd, t0, iterations=iterations)
        self._prev = (*best["uxs"], best["lam"])
        return self._result(best, iterations, t0)

    def _result(self, best: dict, iterations: int, t0: float) -> ControlResult:
        U = best["uxs"][0]
        return ControlResult(
            v=float(U[0, 0]),
            w=float(U[1, 0]),
            status=best["status"],
            iterations=iterations,
            solve_ms=(time.perf_counter() - t0) * 1e3,
            objective=best["f"],
            predicted=states_to_poses(best["states"].T),
            controls=U.T.copy(),
            source="nmpc",
        )

    def _best_of(self, solver: str, lane_p: list, cand: np.ndarray, guesses: list, best: dict, t0: float) -> tuple[dict, int]:
        """The lowest-objective result among ``best`` and solves from each of ``guesses``, as far
        as the per-frame ``time_budget`` allows (counted from ``t0``)."""
        iterations = 0
        for g in guesses:
            if self.cfg.time_budget > 0 and time.perf_counter() - t0 > self.cfg.time_budget:
                break
            self.last_attempts += 1
            alt = self._attempt(solver, lane_p, cand, self._with_slack(g, cand), None)
            iterations += alt["iterations"]
            if alt["ok"] and (not best["ok"] or alt["f"] < best["f"] - 1e-9):
                best = alt
        return best, iterations

    def _attempt(self, solver: str, lane_p: list, cand: np.ndarray, guess, lam_dyn: np.ndarray | None) -> dict:
        """Solve from ``guess`` (U, X, S) with screening + verification (module docstring)."""
        cfg, n = self.cfg, self.cfg.horizon
        path = guess[1][:2].T  # expected x_1..x_N
        z0, iterations = guess, 0
        for attempt in range(cfg.max_resolves + 1):
            # re-solves double the slots per step and screen around old and new path together
            per_step = cfg.obstacles_per_step * 2**attempt if len(cand) else 0
            prob = self.problem(per_step, solver)
            z0 = prob.pack(*z0, lane_p[4:6])
            screened = screen_per_step(cand, path, per_step)  # (K, N, 2)
            p = np.concatenate([lane_p, screened[:, :, 0].T.ravel(), screened[:, :, 1].T.ravel()])
            args = dict(x0=z0, p=p, lbx=prob.lbx, ubx=prob.ubx, lbg=prob.lbg, ubg=prob.ubg)
            if lam_dyn is not None and prob.dual_warm_start:
                args["lam_g0"] = np.concatenate([lam_dyn, np.zeros(per_step * n)])
            try:
                sol = prob.solver(**args)
            except RuntimeError:  # casadi raises on solver-internal errors: a failed attempt
                return {"ok": False, "iterations": iterations}
            stats = prob.solver.stats()
            iterations += _iterations(stats)
            z = np.asarray(sol["x"]).ravel()
            status = _status_of(stats, cfg.max_iter)
            if status is SolveStatus.FAILED or not np.isfinite(z).all():
                return {"ok": False, "iterations": iterations}
            U, X, S = prob.unpack(z)
            # interior-point iterates may sit ~1e-8 outside the input bounds: clip them
            U = np.vstack([np.clip(U[0], cfg.v_min, cfg.v_max), np.clip(U[1], -cfg.w_max, cfg.w_max)])
            # Predicted trajectory = the discrete model driven by the returned controls (equal to
            # the multiple-shooting states at convergence; consistent even for a capped iterate).
            states, f_u = self._rollouts[bool(per_step)](U, lane_p)
            states = np.asarray(states)  # (4, N+1)
            new_path = states[:2, 1:].T
            lam_dyn = np.asarray(sol["lam_g"]).ravel()[: NX * n] if prob.dual_warm_start else None
            # Accept when no point outside the screened set is violated beyond what the slack
            # already admits (points already within R are handled by the slack, not re-solved).
            allowed = np.sqrt(np.maximum(cfg.obstacle_radius**2 - S, 0.0))
            missed = obstacle_violation(new_path, cand, cfg.obstacle_radius) > (cfg.obstacle_radius - allowed) + 1e-3
            if not missed.any():
                break
            z0, path = (U, X, S), np.concatenate([path, new_path], axis=1)
        # Reported objective: eq. 5.13 of the returned controls and their rollout (the numpy twin
        # of the OCP cost) plus the slack penalty actually needed; the solver's f differs by ~mu.
        slack = float(np.sum(_slack_needed(new_path, cand, cfg.obstacle_radius)))
        f = float(f_u) + cfg.slack_weight * slack
        return {"ok": True, "iterations": iterations, "uxs": (U, X, S), "lam": lam_dyn, "f": float(f), "slack": slack,
                "states": states, "status": status}

    def _safe(self, status: SolveStatus, last_cmd, t0: float, iterations: int = 0) -> ControlResult:
        v, w = safe_command(self.cfg, last_cmd)
        return ControlResult(v=v, w=w, status=status, iterations=iterations, solve_ms=(time.perf_counter() - t0) * 1e3, source="safe")


def safe_command(cfg: NmpcConfig, last_cmd) -> tuple[float, float]:
    """Command after a failed solve: stop, or the last command decayed (config ``failure_mode``)."""
    try:
        v, w = float(last_cmd[0]), float(last_cmd[1])
    except (TypeError, ValueError, IndexError):
        return 0.0, 0.0
    if cfg.failure_mode != "decay" or not (math.isfinite(v) and math.isfinite(w)):
        return 0.0, 0.0
    v = float(np.clip(v * cfg.decay, cfg.v_min, cfg.v_max))
    w = float(np.clip(w * cfg.decay, -cfg.w_max, cfg.w_max))
    return v, w


def _doubtful(result: dict) -> bool:
    """A result worth another start: failed, capped, or paying slack."""
    return not result["ok"] or result["status"] is SolveStatus.MAX_ITER or result["slack"] > 1e-6


def _iterations(stats: dict) -> int:
    return int(stats.get("iter_count", 0) or 0)


def _status_of(stats: dict, cap: int) -> SolveStatus:
    """Map the solver's return status (IPOPT strings, fatrop codes) to SolveStatus."""
    rs = str(stats.get("return_status", ""))
    if stats.get("success") or rs in _OK_STATUSES:
        return SolveStatus.OK
    if rs in _CAP_STATUSES or stats.get("unified_return_status") == "SOLVER_RET_LIMITED" or (
        rs == "1" and stats.get("iter_count", 0) >= cap  # fatrop: code 1 at the iteration cap
    ):
        return SolveStatus.MAX_ITER
    return SolveStatus.FAILED
