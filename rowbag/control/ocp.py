"""The parametric NLP of the NMPC (thesis 5.2.2), built once per controller with casadi SX.

    min  sum_{k=0}^{N-1} [K_lane C_lane(x_k) + K_or C_align(x_k) + du_k^T diag(K_lin, K_ang) du_k]
         - K_travel (x_N + a_avg y_N) / sqrt(1 + a_avg^2) + slack_weight * sum_{k=1}^{N} s_k
    s.t. x_{k+1} = F(x_k, u_k), x_0 = (0, 0, 1, 0)         (RK4 of eq. 5.11, multiple shooting)
         R^2 - (x_k - o_x)^2 - (y_k - o_y)^2 <= s_k, s_k >= 0  for k = 1..N, K obstacle slots per step
         v_min <= v_k <= v_max, |w_k| <= w_max

Parameters p = [a_l, b_l, a_r, b_r, v_last, w_last, ox (K x N, column k = step k+1), oy (K x N)].
Two decision-vector layouts of the same problem:

- ``ipopt`` (any general NLP solver): z = [vec(U), vec(X_1..X_N), s].
- ``fatrop`` (structure-exploiting OCP interior point): stage-wise z = [x_0, u_0, ..., x_N] with
  the augmented state (x, y, q0, q3, s_k, v_{k-1}, w_{k-1}) and control (v, w, sigma): the previous
  input is a state so the R-term is a stage cost, and s_{k+1} = sigma_k so the slack of step k
  sits in stage k, as fatrop's stage structure requires.

Both expose ``pack(U, X, S, u_last) -> z`` and ``unpack(z) -> (U (2, N), X (4, N), S (N,))``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from rowbag.config import NmpcConfig
from rowbag.control import objective as obj
from rowbag.control.unicycle import IDENTITY_STATE, NU, NX, rk4_function

N_LANE_PARAMS = 6  # a_l, b_l, a_r, b_r, v_last, w_last
INF = np.inf


def weights_of(cfg: NmpcConfig, obstacles: bool = False) -> obj.Weights:
    """The objective's weights; ``obstacles``: for a problem with obstacle points in reach,
    where the heading cap is off (avoidance may need to turn further, NmpcConfig.k_heading)."""
    k_heading = 0.0 if obstacles else cfg.k_heading
    return obj.Weights(cfg.k_lane, cfg.k_orientation, cfg.k_lin, cfg.k_ang, cfg.k_travel, k_heading, cfg.heading_cap)


@dataclass
class Problem:
    """A built NLP: the solver, bounds, and the map between z and (U, X, S)."""

    solver: ca.Function
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    pack: Callable[[np.ndarray, np.ndarray, np.ndarray, tuple], np.ndarray]
    unpack: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
    dual_warm_start: bool  # solver accepts lam_g0 (its first 4N rows are the dynamics)
    plugin: str = ""  # casadi nlpsol plugin and its options (to load the compiled NLP: rowbag.control.compiled)
    options: dict | None = None
    per_step: int = 0  # obstacle slots per step


def _params(cfg: NmpcConfig, K: int):
    n = cfg.horizon
    p = ca.SX.sym("p", N_LANE_PARAMS + 2 * K * n)
    ox = ca.reshape(p[N_LANE_PARAMS : N_LANE_PARAMS + K * n], K, n)
    oy = ca.reshape(p[N_LANE_PARAMS + K * n :], K, n)
    return p, obj.Lanes(p[0], p[1], p[2], p[3]), (p[4], p[5]), ox, oy


def build(cfg: NmpcConfig, per_step: int, library: str | None = None) -> Problem:
    """The NLP for ``cfg.solver`` with ``per_step`` obstacle slots per step; ``library``: its
    functions from that compiled library (rowbag.control.compiled), without building them
    symbolically (most of a cached start-up's NMPC time)."""
    if cfg.solver == "fatrop":
        return _build_fatrop(cfg, per_step, library)
    if cfg.solver == "ipopt":
        return _build_generic(cfg, per_step, library)
    raise ValueError(f"unknown NMPC solver {cfg.solver!r} (ipopt | fatrop)")


# ---------------------------------------------------------------------------------- generic


def _generic_nlp(cfg: NmpcConfig, K: int) -> dict:
    """The symbolic NLP of the generic layout (casadi nlpsol's x, p, f, g)."""
    n = cfg.horizon
    nu, nx = NU * n, NX * n
    z = ca.SX.sym("z", nu + nx + n)
    p, lanes, u_last, ox, oy = _params(cfg, K)
    U = ca.reshape(z[:nu], NU, n)
    Xf = ca.reshape(z[nu : nu + nx], NX, n)
    S = z[nu + nx :]
    X = ca.horzcat(ca.DM(IDENTITY_STATE), Xf)
    g = [ca.vec(rk4_function(cfg.dt).map(n)(X[:, :n], U) - Xf)]  # continuity, 4N equalities
    if K:
        dx = ca.repmat(Xf[0, :], K, 1) - ox
        dy = ca.repmat(Xf[1, :], K, 1) - oy
        g.append(ca.vec(cfg.obstacle_radius**2 - dx * dx - dy * dy - ca.repmat(S.T, K, 1)))
    f = obj.objective(X, U, u_last, lanes, weights_of(cfg, K > 0)) + cfg.slack_weight * ca.sum1(S)
    return {"x": z, "p": p, "f": f, "g": ca.vertcat(*g)}


def _build_generic(cfg: NmpcConfig, K: int, library: str | None = None) -> Problem:
    n = cfg.horizon
    nu, nx = NU * n, NX * n
    options = _ipopt_options(cfg)
    solver = ca.nlpsol("nmpc", "ipopt", library if library is not None else _generic_nlp(cfg, K), options)

    def pack(U, X, S, _u_last=None):
        return np.concatenate([np.asarray(U).T.ravel(), np.asarray(X).T.ravel(), np.asarray(S)])

    def unpack(zv):
        zv = np.asarray(zv, float).ravel()
        return zv[:nu].reshape(n, NU).T, zv[nu : nu + nx].reshape(n, NX).T, zv[nu + nx :]

    lbx = pack(np.tile([[cfg.v_min], [-cfg.w_max]], (1, n)), np.full((NX, n), -INF), np.zeros(n))
    ubx = pack(np.tile([[cfg.v_max], [cfg.w_max]], (1, n)), np.full((NX, n), INF), np.full(n, INF))
    lbg = np.concatenate([np.zeros(nx), np.full(K * n, -INF)])
    return Problem(solver, lbx, ubx, lbg, np.zeros(nx + K * n), pack, unpack, True, "ipopt", options, K)


def _ipopt_options(cfg: NmpcConfig) -> dict:
    return {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": cfg.max_iter,
        "ipopt.max_cpu_time": cfg.max_cpu_time if cfg.max_cpu_time > 0 else 1e20,  # 0: no cap
        "ipopt.tol": cfg.tol,
        "ipopt.linear_solver": "mumps",
        "ipopt.mu_strategy": "adaptive",
        # warm start: shifted primal + dynamics multipliers, start close to the boundary
        "ipopt.warm_start_init_point": "yes" if cfg.warm_start else "no",
        "ipopt.mu_init": 1e-3 if cfg.warm_start else 0.1,
        "ipopt.warm_start_bound_push": 1e-6,
        "ipopt.warm_start_mult_bound_push": 1e-6,
    }


# ----------------------------------------------------------------------------------- fatrop

_NXA, _NUA = 7, 3  # augmented state (x, y, q0, q3, s, v_prev, w_prev), control (v, w, sigma)


def _fatrop_nlp(cfg: NmpcConfig, K: int) -> dict:
    """The symbolic NLP of the stage-wise layout (casadi nlpsol's x, p, f, g), in fatrop's order
    per stage: x_k, u_k; the gap constraint x_{k+1} - F(x_k, u_k) first."""
    n = cfg.horizon
    w = weights_of(cfg, K > 0)
    p, lanes, u_last, ox, oy = _params(cfg, K)
    F = rk4_function(cfg.dt)
    xs = [ca.SX.sym(f"x{k}", _NXA) for k in range(n + 1)]
    us = [ca.SX.sym(f"u{k}", _NUA) for k in range(n)]
    z, g = [], []
    f = 0
    for k in range(n + 1):
        x = xs[k]
        z.append(x)
        if k < n:
            u = us[k]
            z.append(u)
            f += obj.stage_cost(x, lanes, w) + w.k_lin * (u[0] - x[5]) ** 2 + w.k_ang * (u[1] - x[6]) ** 2
            g.append(xs[k + 1] - ca.vertcat(F(x[:4], u[:2]), u[2], u[0], u[1]))
        if k == 0:  # x_0 = (0, 0, 1, 0, 0, v_last, w_last)
            g.append(x - ca.vertcat(ca.DM(IDENTITY_STATE), 0, u_last[0], u_last[1]))
        else:
            if K:
                dx, dy = x[0] - ox[:, k - 1], x[1] - oy[:, k - 1]
                g.append(cfg.obstacle_radius**2 - dx * dx - dy * dy - x[4])
            f += cfg.slack_weight * x[4]
        if k == n:
            f += obj.terminal_cost(x, lanes, w)
    return {"x": ca.vertcat(*z), "p": p, "f": f, "g": ca.vertcat(*g)}


def _build_fatrop(cfg: NmpcConfig, K: int, library: str | None = None) -> Problem:
    n = cfg.horizon
    lbg, ubg, lbx, ubx, ng = [], [], [], [], []  # in _fatrop_nlp's order of z and g
    for k in range(n + 1):
        if k < n:
            lbg += [0.0] * _NXA
            ubg += [0.0] * _NXA
        if k == 0:
            lbg += [0.0] * _NXA
            ubg += [0.0] * _NXA
            lbx += [-INF] * _NXA
            ubx += [INF] * _NXA
            ng.append(_NXA)
        else:
            if K:
                lbg += [-INF] * K
                ubg += [0.0] * K
            ng.append(K)
            lbx += [-INF] * 4 + [0.0] + [-INF] * 2
            ubx += [INF] * _NXA
        if k < n:
            lbx += [cfg.v_min, -cfg.w_max, 0.0]
            ubx += [cfg.v_max, cfg.w_max, INF]
    opts = {
        "structure_detection": "manual",
        "N": n,
        "nx": [_NXA] * (n + 1),
        "nu": [_NUA] * n + [0],
        "ng": ng,
        "print_time": False,
        "fatrop": {
            "print_level": 0,
            "max_iter": cfg.max_iter,
            "tolerance": cfg.tol,
            "mu_init": 1e-3 if cfg.warm_start else 0.1,
        },
    }
    solver = ca.nlpsol("nmpc", "fatrop", library if library is not None else _fatrop_nlp(cfg, K), opts)
    stride = _NXA + _NUA

    def pack(U, X, S, u_last_v):
        out = np.zeros(stride * n + _NXA)
        prev = np.asarray(u_last_v, float)
        for k in range(n + 1):
            base = k * stride
            if k == 0:
                out[base : base + _NXA] = [*IDENTITY_STATE, 0.0, *prev]
            else:
                out[base : base + _NXA] = [*X[:, k - 1], S[k - 1], *U[:, k - 1]]
            if k < n:
                out[base + _NXA : base + stride] = [U[0, k], U[1, k], S[k]]
        return out

    def unpack(zv):
        zv = np.asarray(zv, float).ravel()
        st = np.array([zv[k * stride : k * stride + _NXA] for k in range(1, n + 1)])  # (N, 7)
        U = np.array([zv[k * stride + _NXA : k * stride + _NXA + 2] for k in range(n)]).T
        return U, st[:, :4].T.copy(), st[:, 4].copy()

    return Problem(solver, np.array(lbx), np.array(ubx), np.array(lbg), np.array(ubg), pack, unpack, False, "fatrop", opts, K)


# ------------------------------------------------------------------------------ evaluation


def rollout_cost_function(cfg: NmpcConfig, obstacles: bool = False) -> ca.Function:
    """``(U (2, N), p_lane (6,)) -> (X (4, N+1), f)``: the discrete model driven by U from
    x_0 = (0, 0, 1, 0) and eq. 5.13 of that rollout (no slack), with the weights of the NLP
    with (``obstacles``) or without obstacle slots. One casadi call instead of a Python loop
    over steps: the per-solve bookkeeping costs ~20 us instead of ~2 ms."""
    n = cfg.horizon
    U = ca.SX.sym("U", NU, n)
    p = ca.SX.sym("p", N_LANE_PARAMS)
    Xf = rk4_function(cfg.dt).mapaccum("rollout", n)(ca.DM(IDENTITY_STATE), U)
    X = ca.horzcat(ca.DM(IDENTITY_STATE), Xf)
    f = obj.objective(X, U, (p[4], p[5]), obj.Lanes(p[0], p[1], p[2], p[3]), weights_of(cfg, obstacles))
    return ca.Function("rollout_cost", [U, p], [X, f], ["U", "p"], ["X", "f"])
