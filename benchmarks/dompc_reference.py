"""Reference implementation of the thesis' NMPC (5.2.2) with do-mpc, as the thesis built it.

Benchmark-only (``pip install rowbag[bench]``). Same OCP as rowbag.control.nmpc: discrete
quaternion unicycle (the same RK4 step), objective eq. 5.13-5.18 from rowbag.control.objective,
input bounds, and eq. 5.12 as HARD constraints on x_1..x_N for every obstacle point (expressed on
F(x_k, u_k), because do-mpc places nl_cons on x_k for k = 0..N-1 and x_0 is fixed). Lane lines and
obstacles are do-mpc time-varying parameters; do-mpc's own warm start (previous solution,
unshifted) and its IPOPT defaults (MUMPS) are used, output silenced. No screening, no pruning.
"""

from __future__ import annotations

import time

import do_mpc
import numpy as np

from rowbag.config import NmpcConfig
from rowbag.control import objective as obj
from rowbag.control.nmpc import weights_of
from rowbag.control.unicycle import IDENTITY_STATE, rk4_function


class DompcReference:
    """``solve(lane (a_l, b_l, a_r, b_r), obstacles (M, 2), last_cmd) -> dict`` for a fixed M."""

    def __init__(self, cfg: NmpcConfig, n_obstacles: int):
        self.cfg, self.m = cfg, n_obstacles
        model = do_mpc.model.Model("discrete", "SX")
        x = model.set_variable("_x", "x", shape=(4, 1))
        u = model.set_variable("_u", "u", shape=(2, 1))
        lane = model.set_variable("_tvp", "lane", shape=(4, 1))
        ox = model.set_variable("_tvp", "ox", shape=(max(n_obstacles, 1), 1))
        oy = model.set_variable("_tvp", "oy", shape=(max(n_obstacles, 1), 1))
        x_next = rk4_function(cfg.dt)(x, u)
        model.set_rhs("x", x_next)
        model.setup()
        # after setup() do-mpc works with its own struct symbols: rebuild expressions from them
        x, u = model.x["x"], model.u["u"]
        lane, ox, oy = model.tvp["lane"], model.tvp["ox"], model.tvp["oy"]
        x_next = rk4_function(cfg.dt)(x, u)
        lanes = obj.Lanes(lane[0], lane[1], lane[2], lane[3])
        w = weights_of(cfg, n_obstacles > 0)  # the heading cap is off with obstacles (NmpcConfig.k_heading)

        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = cfg.horizon
        mpc.settings.t_step = cfg.dt
        mpc.settings.store_full_solution = True
        mpc.settings.supress_ipopt_output()
        mpc.set_objective(mterm=obj.terminal_cost(x, lanes, w), lterm=obj.stage_cost(x, lanes, w))
        mpc.set_rterm(u=np.array([cfg.k_lin, cfg.k_ang]))
        mpc.bounds["lower", "_u", "u"] = np.array([cfg.v_min, -cfg.w_max])
        mpc.bounds["upper", "_u", "u"] = np.array([cfg.v_max, cfg.w_max])
        if n_obstacles:
            d2 = (x_next[0] - ox) ** 2 + (x_next[1] - oy) ** 2
            mpc.set_nl_cons("obstacles", cfg.obstacle_radius**2 - d2, ub=0.0)
        self._tvp = mpc.get_tvp_template()
        self._values = {"lane": np.zeros(4), "ox": np.full(max(n_obstacles, 1), 30.0), "oy": np.full(max(n_obstacles, 1), 30.0)}

        def tvp_fun(_t):
            for k in range(cfg.horizon + 1):
                for name, val in self._values.items():
                    self._tvp["_tvp", k, name] = val
            return self._tvp

        mpc.set_tvp_fun(tvp_fun)
        mpc.setup()
        mpc.x0 = IDENTITY_STATE
        mpc.set_initial_guess()
        self.mpc = mpc

    def solve(self, lane, obstacles: np.ndarray, last_cmd) -> dict:
        obstacles = np.asarray(obstacles, float).reshape(-1, 2)
        assert len(obstacles) == self.m
        self._values["lane"] = np.asarray(lane, float)
        if self.m:
            self._values["ox"], self._values["oy"] = obstacles[:, 0], obstacles[:, 1]
        self.mpc.u0 = np.asarray(last_cmd, float).reshape(2, 1)
        t0 = time.perf_counter()
        self.mpc.make_step(IDENTITY_STATE.reshape(4, 1))
        ms = (time.perf_counter() - t0) * 1e3
        stats = self.mpc.solver_stats
        U = np.array([np.asarray(self.mpc.opt_x_num["_u", k, 0]).ravel() for k in range(self.cfg.horizon)])
        return {"controls": U, "solve_ms": ms, "success": bool(stats["success"]), "status": str(stats["return_status"]),
                "iterations": int(stats["iter_count"])}


def _demo() -> None:
    ref = DompcReference(NmpcConfig(), 2)
    out = ref.solve((0.0, 0.95, 0.0, -0.95), np.array([[1.0, 0.2], [1.2, 0.3]]), (0.2, 0.0))
    print(out["status"], out["solve_ms"], out["controls"][:3])


if __name__ == "__main__":
    _demo()
