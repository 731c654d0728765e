"""NMPC benchmark: rowbag's NmpcController vs the do-mpc reference of the thesis' formulation.

Closed-loop episodes in the kinematic simulator (tests/kinematic_sim.py) with 0 / 20 / 50 obstacle
points (a box-shaped cluster ahead in the lane); rowbag's controller drives, and every problem it
sees (lane lines, obstacles, last command; rover frame) is also solved by the reference. Both
control sequences are scored by ONE numpy implementation of eq. 5.13 (rowbag.control.objective on
the rollout of the controls) and checked for eq. 5.12 violation against all obstacle points.

    /work/venv/bin/python benchmarks/nmpc.py [--episodes 10] [--steps 10] [--solver fatrop|ipopt] [--no-reference]

problems = 3 obstacle counts x episodes x steps (default 300). Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rowbag.config import NmpcConfig  # noqa: E402
from rowbag.control import objective as obj  # noqa: E402
from rowbag.control.nmpc import NmpcController, weights_of  # noqa: E402
from rowbag.control.unicycle import IDENTITY_STATE, rk4_step, simulate, state_from_pose, yaw_of  # noqa: E402
from tests.kinematic_sim import WorldLine, box_points, to_rover  # noqa: E402

COUNTS = (0, 20, 50)


def evaluate(controls: np.ndarray, lane, last_cmd, obstacles: np.ndarray, cfg: NmpcConfig) -> tuple[float, float]:
    """(eq. 5.13 objective of the rollout, max eq. 5.12 violation in metres) for one solution."""
    if len(controls) == 0:  # a failed solve (safe command): nothing to score
        return float("nan"), float("nan")
    X = simulate(IDENTITY_STATE, controls, cfg.dt)
    f = obj.objective(X.T, np.asarray(controls).T, last_cmd, obj.Lanes(*lane), weights_of(cfg))
    if len(obstacles) == 0:
        return float(f), 0.0
    d = np.linalg.norm(X[1:, None, :2] - obstacles[None], axis=2)
    return float(f), float(max(0.0, cfg.obstacle_radius - d.min()))


def stats(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"median": round(float(np.median(a)), 3), "p95": round(float(np.percentile(a, 95)), 3), "max": round(float(a.max()), 3)}


def run(episodes: int, steps: int, reference: bool, seed: int, solver: str = "") -> dict:
    cfg = NmpcConfig(solver=solver) if solver else NmpcConfig()
    rng = np.random.default_rng(seed)
    ours = NmpcController(cfg)
    ours.warm_up()
    refs = {}
    if reference:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from dompc_reference import DompcReference

        refs = {m: DompcReference(cfg, m) for m in COUNTS}
    out: dict = {"config": {"solver": cfg.solver, "backup_solver": cfg.backup_solver, "horizon": cfg.horizon, "dt": cfg.dt, "obstacles_per_step": cfg.obstacles_per_step,
                            "episodes_per_count": episodes, "steps": steps}, "by_obstacles": {}}
    all_ours, all_ref = [], []
    for m in COUNTS:
        rec = {"ours_multistart": 0, "ours_it": [], "ref_it": [], "ours_ms": [], "ref_ms": [], "ours_f": [], "ref_f": [], "ours_viol": [], "ref_viol": [],
               "ours_status": {}, "ref_fail": 0}
        for _ in range(episodes):
            width = rng.uniform(1.6, 2.2)
            phi = rng.uniform(-0.15, 0.15)
            lines = (WorldLine((0.0, width / 2), phi), WorldLine((0.0, -width / 2), phi))
            state = state_from_pose(0.0, rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2))
            bx = rng.uniform(1.4, 2.0)
            box = box_points(m, (bx, bx * math.tan(phi) + rng.uniform(-0.3, 0.3)), rng.uniform(0.3, 0.5))
            last = (float(rng.uniform(0.0, cfg.v_max)), 0.0)
            ours.reset()
            for _ in range(steps):
                pose = np.array([state[0], state[1], float(yaw_of(state[2], state[3]))])
                left, right = lines[0].in_rover_frame(pose), lines[1].in_rover_frame(pose)
                lane = (left.a, left.b, right.a, right.b)
                obst = to_rover(box, pose) if m else np.zeros((0, 2))
                r = ours.solve(left, right, obst, last)
                rec["ours_ms"].append(r.solve_ms)
                rec["ours_it"].append(r.iterations)
                rec["ours_multistart"] += int(ours.last_attempts > 1)
                rec["ours_status"][r.status.value] = rec["ours_status"].get(r.status.value, 0) + 1
                f, viol = evaluate(r.controls, lane, last, obst, cfg)
                rec["ours_f"].append(f)
                rec["ours_viol"].append(viol)
                if reference:
                    ref = refs[m].solve(lane, obst, last)
                    rec["ref_ms"].append(ref["solve_ms"])
                    rec["ref_it"].append(ref["iterations"])
                    rec["ref_fail"] += int(not ref["success"])
                    f, viol = evaluate(ref["controls"], lane, last, obst, cfg)
                    rec["ref_f"].append(f)
                    rec["ref_viol"].append(viol)
                last = (r.v, r.w)
                state = rk4_step(state, np.array(last), cfg.dt)
        res = {"problems": len(rec["ours_ms"]), "ours_ms": stats(rec["ours_ms"]), "ours_status": rec["ours_status"],
               "ours_iterations_median": float(np.median(rec["ours_it"])),
               "ours_multistart_problems": rec["ours_multistart"],
               "ours_max_violation_m": round(float(np.nanmax(rec["ours_viol"])), 6), "ours_objective_mean": round(float(np.nanmean(rec["ours_f"])), 5)}
        all_ours += rec["ours_ms"]
        if reference:
            fo, fr = np.array(rec["ours_f"]), np.array(rec["ref_f"])
            both = np.isfinite(fo) & np.isfinite(fr)  # compare where both returned a solution
            fo, fr = fo[both], fr[both]
            rel = (fo - fr) / np.maximum(np.abs(fr), 1e-9)  # > 0: ours worse
            all_ref += rec["ref_ms"]
            res.update({
                "ref_ms": stats(rec["ref_ms"]),
                "speedup_median": round(float(np.median(rec["ref_ms"]) / np.median(rec["ours_ms"])), 2),
                "ref_failures": rec["ref_fail"],
                "ref_iterations_median": float(np.median(rec["ref_it"])),
                "ref_max_violation_m": round(float(np.nanmax(rec["ref_viol"])), 6),
                "ref_objective_mean": round(float(np.mean(fr)), 5),
                "objective_compared": int(both.sum()),
                "objective_rel_diff_median": round(float(np.median(rel)), 6),
                "objective_rel_diff_p95": round(float(np.percentile(rel, 95)), 6),
                "objective_within_1pct_fraction": round(float(np.mean(rel <= 0.01)), 4),
                "ours_better_fraction": round(float(np.mean(rel < -1e-6)), 4),
            })
        out["by_obstacles"][str(m)] = res
    out["all"] = {"problems": len(all_ours), "ours_ms": stats(all_ours)}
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
    a = ap.parse_args()
    warnings.filterwarnings("ignore")
    print(json.dumps(run(a.episodes, a.steps, not a.no_reference, a.seed, a.solver), indent=2))


if __name__ == "__main__":
    main()
