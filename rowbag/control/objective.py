"""The NMPC objective of thesis eq. 5.13-5.18, written once for casadi symbols and numpy arrays.

``X`` is ``(4, N+1)`` (states x_0..x_N), ``U`` is ``(2, N)``; both may be casadi SX or numpy. The
OCP, the do-mpc reference and the benchmark's cost evaluation all call these functions, so every
solution is scored by the same formula.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Guards that keep the cost finite (see the functions below). They change the value by a
# relative ~1e-4 at most in the normal operating range and are documented where used.
ALIGNMENT_EPS = 1e-4
LANE_EPS = 1e-4


@dataclass(frozen=True)
class Lanes:
    """Lane lines y = a x + b in the rover frame at solve time (values or casadi symbols)."""

    a_l: object
    b_l: object
    a_r: object
    b_r: object

    @property
    def a_avg(self):
        return (self.a_l + self.a_r) / 2.0


@dataclass(frozen=True)
class Weights:
    k_lane: float
    k_orientation: float
    k_lin: float
    k_ang: float
    k_travel: float
    k_heading: float = 0.0  # weight of the heading cap (0: the thesis' objective unchanged)
    heading_cap: float = 0.45  # rad; relative heading to the lane at which the cap term is k_heading


def lane_cost(x, y, lanes: Lanes):
    """C_lane, eq. 5.17: 0 on the lane centre line, 1 on the lane lines (at the predicted x).

    The thesis' three-term expansion equals ((2y - (y_l + y_r)) / (y_l - y_r))^2; LANE_EPS in the
    denominator only matters if the two lines cross inside the horizon (bad fit), where the
    thesis' form divides by zero.
    """
    y_l = lanes.a_l * x + lanes.b_l
    y_r = lanes.a_r * x + lanes.b_r
    d = y_l - y_r
    e = 2.0 * y - (y_l + y_r)
    return e * e / (d * d + LANE_EPS)


def alignment_cost(q0, q3, lanes: Lanes):
    """C_alignment, eq. 5.18: (a_avg - a_rover)^2 with a_rover = 2 q0 q3 / (q0^2 - q3^2).

    Written as (a_avg c - s)^2 / (c^2 + ALIGNMENT_EPS) with c = q0^2 - q3^2 = cos(theta),
    s = 2 q0 q3 = sin(theta): identical to the thesis for c^2 >> 1e-4 (|theta| < 80 deg: relative
    change < 0.4 %, < 1e-4 near theta = 0) but finite with finite derivatives at theta = ±90 deg,
    where a_rover = tan(theta) is infinite and IPOPT would get NaN.
    """
    c = q0 * q0 - q3 * q3
    s = 2.0 * q0 * q3
    e = lanes.a_avg * c - s
    return e * e / (c * c + ALIGNMENT_EPS)


def heading_cap_cost(q0, q3, lanes: Lanes, cap: float):
    """(sin(theta - theta_lane) / sin(cap))^8: ~0 below the cap (0.005 at half of it), 1 at it,
    18 at 1.5x (cap 0.45 rad). Not in the thesis (see NmpcConfig.k_heading): a smooth soft
    limit on the angle between the rover and the lane, so that a lane change does not turn the
    sensor away from the walls it navigates by. sin(theta - theta_lane) = (s - a c) / sqrt(1 + a^2)
    with c = cos(theta), s = sin(theta) (eq. 5.9), exact for any lane direction a."""
    c = q0 * q0 - q3 * q3
    s = 2.0 * q0 * q3
    a = lanes.a_avg
    r = (s - a * c) * (s - a * c) / ((1.0 + a * a) * math.sin(cap) ** 2)
    r2 = r * r
    return r2 * r2


def stage_cost(xk, lanes: Lanes, w: Weights):
    """Lagrange term l(x_k), eq. 5.16, plus the heading cap when k_heading > 0."""
    cost = w.k_lane * lane_cost(xk[0], xk[1], lanes) + w.k_orientation * alignment_cost(xk[2], xk[3], lanes)
    if w.k_heading > 0:
        cost = cost + w.k_heading * heading_cap_cost(xk[2], xk[3], lanes, w.heading_cap)
    return cost


def terminal_cost(xN, lanes: Lanes, w: Weights):
    """Meyer term, eq. 5.15: minus the travel along the mid-line direction (1, a_avg)/|.|."""
    a = lanes.a_avg
    return -w.k_travel * (xN[0] + a * xN[1]) / (1.0 + a * a) ** 0.5


def input_change_cost(U, u_last, w: Weights):
    """R-term of eq. 5.13/5.14: sum_k du_k^T diag(K_lin, K_ang) du_k, du_0 = u_0 - last command."""
    n = U.shape[1]
    total = 0.0
    prev_v, prev_w = u_last[0], u_last[1]
    for k in range(n):
        dv = U[0, k] - prev_v
        dw = U[1, k] - prev_w
        total = total + w.k_lin * dv * dv + w.k_ang * dw * dw
        prev_v, prev_w = U[0, k], U[1, k]
    return total


def objective(X, U, u_last, lanes: Lanes, w: Weights):
    """Eq. 5.13: sum_{k=0}^{N-1} (l(x_k) + du_k^T R du_k) + m(x_N)."""
    n = U.shape[1]
    total = input_change_cost(U, u_last, w)
    for k in range(n):
        total = total + stage_cost(X[:, k], lanes, w)
    return total + terminal_cost(X[:, n], lanes, w)
