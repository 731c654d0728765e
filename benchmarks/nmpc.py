"""NMPC benchmark: rowbag's NmpcController vs the do-mpc reference of the thesis' formulation.

Closed-loop episodes in the kinematic simulator (tests/kinematic_sim.py) with 0 / 20 / 50 obstacle
points (a box-shaped cluster ahead in the lane); rowbag's controller drives, and every problem it
sees (lane lines, obstacles, last command; rover frame) is also solved by the reference. Both
control sequences are scored by ONE numpy implementation of eq. 5.13 (rowbag.control.objective on
the rollout of the controls) and checked for eq. 5.12 violation against all obstacle points.

The OCP is non-convex: passing the box left, passing it right and stopping in front of it are
different local minima, and a local solver (ours or do-mpc's IPOPT) returns one of them. The
objective comparison is therefore reported overall and split by local-minimum class
(rowbag.control.nmpc.plan_class) into "same_homotopy" (both plans in the same class) and
"different_homotopy". Every problem where ours is > 1 % worse is listed with ours re-solved from
the reference's solution (NmpcController.solve_from): ~0 there shows the reference's point is a
local minimum of our OCP too. ``ours_with_memory_ms``: the same problems solved by a second
controller given the pose (NmpcController obstacle memory; its own warm start). Timing: ``ours_solver_call_ms_median`` / ``ref_ipopt_call_ms_median``
(0 obstacles) are the time inside the solver call, the rest of ``*_ms`` is Python around it.
Load averages at start and end are printed: the machine is shared, timings vary with load.

    /work/venv/bin/python benchmarks/nmpc.py [--episodes 10] [--steps 10] [--solver fatrop|ipopt] [--no-reference] [--compiled]

``--compiled``: ours uses the NLPs compiled to C (rowbag.control.compiled; compiled first if not
cached), and a twin controller with the interpreted NLPs solves the same problems:
``interpreted_ms``, ``compiled_over_interpreted_median``, ``commands_identical_fraction``.

problems = 3 obstacle counts x episodes x steps (default 300). Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rowbag.config import NmpcConfig  # noqa: E402
from rowbag.control import objective as obj  # noqa: E402
from rowbag.control.nmpc import NmpcController, plan_class, reach_radius, weights_of  # noqa: E402
from rowbag.control.unicycle import IDENTITY_STATE, rk4_step, simulate, state_from_pose, yaw_of  # noqa: E402
from rowbag.types import Pose2D  # noqa: E402
from tests.kinematic_sim import WorldLine, box_points, to_rover  # noqa: E402

COUNTS = (0, 20, 50)


class TimedCall:
    """Wraps a casadi solver Function; ``last_ms`` = wall time of the last call (the time spent
    inside the solver, as opposed to the Python around it)."""

    def __init__(self, fn):
        self.fn, self.last_ms = fn, float("nan")

    def __call__(self, **kw):
        t0 = time.perf_counter()
        out = self.fn(**kw)
        self.last_ms = (time.perf_counter() - t0) * 1e3
        return out

    def stats(self):
        return self.fn.stats()


def evaluate(controls: np.ndarray, lane, last_cmd, obstacles: np.ndarray, cfg: NmpcConfig) -> tuple[float, float, int]:
    """(eq. 5.13 objective of the rollout, max eq. 5.12 violation in metres, local-minimum class
    w.r.t. the box: nmpc.plan_class, 0 stops / +1 passes left / -1 passes right)."""
    if len(controls) == 0:  # a failed solve (safe command): nothing to score
        return float("nan"), float("nan"), 0
    X = simulate(IDENTITY_STATE, controls, cfg.dt)
    in_reach = bool(len(obstacles)) and bool(np.any(np.hypot(obstacles[:, 0], obstacles[:, 1]) <= reach_radius(cfg)))
    f = obj.objective(X.T, np.asarray(controls).T, last_cmd, obj.Lanes(*lane), weights_of(cfg, in_reach))
    if len(obstacles) == 0:
        return float(f), 0.0, 0
    d = np.linalg.norm(X[1:, None, :2] - obstacles[None], axis=2)
    return float(f), float(max(0.0, cfg.obstacle_radius - d.min())), plan_class(X[1:, :2], obstacles, obj.Lanes(*lane), cfg)


def compare(fo: np.ndarray, fr: np.ndarray, so: np.ndarray, sr: np.ndarray) -> dict:
    """Objective of ours vs the reference where both returned a solution: overall and split by
    homotopy class (same passing side of the box, or different local minima)."""
    both = np.isfinite(fo) & np.isfinite(fr)
    fo, fr, so, sr = fo[both], fr[both], so[both], sr[both]
    rel = (fo - fr) / np.maximum(np.abs(fr), 1e-9)  # > 0: ours worse
    same = so == sr

    def part(mask):
        if not mask.any():
            return {"problems": 0}
        r = rel[mask]
        return {"problems": int(mask.sum()), "rel_diff_median": round(float(np.median(r)), 6),
                "rel_diff_mean": round(float(np.mean(r)), 6), "rel_diff_p95": round(float(np.percentile(r, 95)), 6),
                "rel_diff_max": round(float(np.max(r)), 6), "within_1pct_fraction": round(float(np.mean(r <= 0.01)), 4),
                "ours_better_fraction": round(float(np.mean(r < -1e-6)), 4),
                "objective_mean_ours": round(float(np.mean(fo[mask])), 5), "objective_mean_ref": round(float(np.mean(fr[mask])), 5)}

    return {"overall": part(np.ones_like(same)), "same_homotopy": part(same), "different_homotopy": part(~same)}


def stats(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"median": round(float(np.median(a)), 3), "p95": round(float(np.percentile(a, 95)), 3), "max": round(float(a.max()), 3)}


def run(episodes: int, steps: int, reference: bool, seed: int, solver: str = "", compiled: bool = False) -> dict:
    cfg = NmpcConfig(solver=solver) if solver else NmpcConfig()
    rng = np.random.default_rng(seed)
    ours = NmpcController(cfg, compiled="on" if compiled else "off")
    ours.warm_up()
    if compiled and not ours.wait_compiled(1800.0):
        raise SystemExit("benchmarks/nmpc.py: the compiled NLPs did not become ready")
    interpreted = NmpcController(cfg) if compiled else None  # same problems, interpreted NLPs: same commands?
    if interpreted is not None:
        interpreted.warm_up()
    probe = NmpcController(cfg)  # solve_from() cross-checks, separate from ours' warm start
    with_memory = NmpcController(cfg)  # same problems with the odometry pose: obstacle memory cost
    with_memory.warm_up()
    refs = {}
    if reference:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from dompc_reference import DompcReference

        refs = {m: DompcReference(cfg, m) for m in COUNTS}
        refs[0].mpc.S = TimedCall(refs[0].mpc.S)
    ours.problem(0).solver = TimedCall(ours.problem(0).solver)
    out: dict = {"loadavg_start": [round(v, 2) for v in os.getloadavg()], "config": {"solver": cfg.solver, "backup_solver": cfg.backup_solver, "horizon": cfg.horizon, "dt": cfg.dt, "obstacles_per_step": cfg.obstacles_per_step,
                            "episodes_per_count": episodes, "steps": steps}, "by_obstacles": {}}
    all_ours, all_ref, all_interp = [], [], []
    for m in COUNTS:
        rec = {"worse": [], "ours_side": [], "ref_side": [], "ours_call_ms": [], "ref_ipopt_ms": [], "ours_multistart": 0, "ours_it": [], "ref_it": [], "ours_ms": [], "ref_ms": [], "ours_f": [], "ref_f": [], "ours_viol": [], "ref_viol": [], "memory_ms": [],
               "ours_status": {}, "ref_fail": 0, "interpreted_ms": [], "same_command": []}
        for _ in range(episodes):
            width = rng.uniform(1.6, 2.2)
            phi = rng.uniform(-0.15, 0.15)
            lines = (WorldLine((0.0, width / 2), phi), WorldLine((0.0, -width / 2), phi))
            state = state_from_pose(0.0, rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2))
            bx = rng.uniform(1.4, 2.0)
            box = box_points(m, (bx, bx * math.tan(phi) + rng.uniform(-0.3, 0.3)), rng.uniform(0.3, 0.5))
            last = (float(rng.uniform(0.0, cfg.v_max)), 0.0)
            ours.reset()
            with_memory.reset()
            if interpreted is not None:
                interpreted.reset()
            for _ in range(steps):
                pose = np.array([state[0], state[1], float(yaw_of(state[2], state[3]))])
                left, right = lines[0].in_rover_frame(pose), lines[1].in_rover_frame(pose)
                lane = (left.a, left.b, right.a, right.b)
                obst = to_rover(box, pose) if m else np.zeros((0, 2))
                r = ours.solve(left, right, obst, last)
                rec["memory_ms"].append(with_memory.solve(left, right, obst, last, pose=Pose2D(*pose)).solve_ms)
                if interpreted is not None:
                    ri = interpreted.solve(left, right, obst, last)
                    rec["interpreted_ms"].append(ri.solve_ms)
                    rec["same_command"].append((ri.v, ri.w) == (r.v, r.w))
                rec["ours_ms"].append(r.solve_ms)
                rec["ours_it"].append(r.iterations)
                rec["ours_multistart"] += int(ours.last_attempts > 1)
                rec["ours_status"][r.status.value] = rec["ours_status"].get(r.status.value, 0) + 1
                if m == 0:  # time inside the solver call (the rest is Python bookkeeping)
                    rec["ours_call_ms"].append(ours.problem(0).solver.last_ms)
                f, viol, side = evaluate(r.controls, lane, last, obst, cfg)
                rec["ours_side"].append(side)
                rec["ours_f"].append(f)
                rec["ours_viol"].append(viol)
                if reference:
                    ref = refs[m].solve(lane, obst, last)
                    rec["ref_ms"].append(ref["solve_ms"])
                    rec["ref_it"].append(ref["iterations"])
                    rec["ref_fail"] += int(not ref["success"])
                    if m == 0:
                        rec["ref_ipopt_ms"].append(refs[0].mpc.S.last_ms)
                    f, viol, side = evaluate(ref["controls"], lane, last, obst, cfg)
                    rec["ref_side"].append(side)
                    rec["ref_f"].append(f)
                    fo = rec["ours_f"][-1]
                    if np.isfinite(f) and fo - f > 0.01 * abs(f):  # ours > 1 % worse: which minimum?
                        fp = evaluate(probe.solve_from(left, right, obst, last, ref["controls"]).controls, lane, last, obst, cfg)[0]
                        rec["worse"].append({"class_ours": rec["ours_side"][-1], "class_ref": side, "rel_diff": round((fo - f) / abs(f), 5),
                                             "ours_from_ref_solution_rel_diff": round((fp - f) / abs(f), 7)})
                    rec["ref_viol"].append(viol)
                last = (r.v, r.w)
                state = rk4_step(state, np.array(last), cfg.dt)
        res = {"problems": len(rec["ours_ms"]), "ours_ms": stats(rec["ours_ms"]), "ours_with_memory_ms": stats(rec["memory_ms"]),
               "ours_status": rec["ours_status"],
               "ours_iterations_median": float(np.median(rec["ours_it"])),
               "ours_multistart_problems": rec["ours_multistart"],
               "ours_max_violation_m": round(float(np.nanmax(rec["ours_viol"])), 6), "ours_objective_mean": round(float(np.nanmean(rec["ours_f"])), 5)}
        all_ours += rec["ours_ms"]
        if interpreted is not None:
            res["interpreted_ms"] = stats(rec["interpreted_ms"])
            res["compiled_over_interpreted_median"] = round(float(np.median(rec["ours_ms"]) / np.median(rec["interpreted_ms"])), 3)
            res["commands_identical_fraction"] = round(float(np.mean(rec["same_command"])), 4)
            all_interp += rec["interpreted_ms"]
        if m == 0:
            res["ours_solver_call_ms_median"] = round(float(np.median(rec["ours_call_ms"])), 3)
            if reference:
                res["ref_ipopt_call_ms_median"] = round(float(np.median(rec["ref_ipopt_ms"])), 3)
        if reference:
            all_ref += rec["ref_ms"]
            res.update({
                "ref_ms": stats(rec["ref_ms"]),
                "speedup_median": round(float(np.median(rec["ref_ms"]) / np.median(rec["ours_ms"])), 2),
                "ref_failures": rec["ref_fail"],
                "ref_iterations_median": float(np.median(rec["ref_it"])),
                "ref_max_violation_m": round(float(np.nanmax(rec["ref_viol"])), 6),
                "objective": compare(*(np.array(rec[k], float) for k in ("ours_f", "ref_f", "ours_side", "ref_side"))),
                # problems where ours is > 1 % worse, and ours re-solved from the reference's solution:
                # ~0 there means the reference's point is a local minimum of our OCP as well, i.e. a
                # different local minimum, not an accuracy problem of our solver
                "ours_worse_than_1pct": rec["worse"],
            })
        out["by_obstacles"][str(m)] = res
    out["loadavg_end"] = [round(v, 2) for v in os.getloadavg()]
    out["all"] = {"problems": len(all_ours), "ours_ms": stats(all_ours)}
    if interpreted is not None:
        out["all"].update({"interpreted_ms": stats(all_interp),
                           "compiled_over_interpreted_median": round(float(np.median(all_ours) / np.median(all_interp)), 3)})
    if reference:
        out["all"].update({"ref_ms": stats(all_ref), "speedup_median": round(float(np.median(all_ref) / np.median(all_ours)), 2)})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10, help="episodes per obstacle count")
    ap.add_argument("--steps", type=int, default=10, help="closed-loop steps per episode")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--solver", default="", help="override nmpc.solver (fatrop | ipopt)")
    ap.add_argument("--no-reference", action="store_true", help="skip do-mpc (not installed / quick run)")
    ap.add_argument("--compiled", action="store_true", help="ours with compiled NLPs (rowbag.control.compiled), "
                    "and the same problems solved interpreted beside it")
    a = ap.parse_args()
    warnings.filterwarnings("ignore")
    print(json.dumps(run(a.episodes, a.steps, not a.no_reference, a.seed, a.solver, a.compiled), indent=2))


if __name__ == "__main__":
    main()
