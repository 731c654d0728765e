"""Quaternion unicycle model (thesis eq. 5.11) for the NMPC, as casadi and numpy functions.

State ``(x, y, q0, q3)``: planar position and the z-rotation quaternion
``(cos(theta/2), 0, 0, sin(theta/2))`` (Appendix B). Input ``(v, w)``. The discrete model is one
RK4 step of eq. 5.11 followed by re-normalising the quaternion, so repeated steps cannot drift off
the unit circle. The same discrete model is used by the OCP, the simulator in the tests and the
benchmark's cost evaluation, so predicted and simulated trajectories agree to rounding.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

NX = 4  # x, y, q0, q3
NU = 2  # v, w
IDENTITY_STATE = np.array([0.0, 0.0, 1.0, 0.0])  # the rover frame at solve time


def rhs(x, u):
    """Eq. 5.11. Works on casadi symbols (returns vertcat) and numpy arrays (leading axis = state)."""
    q0, q3 = x[2], x[3]
    v, w = u[0], u[1]
    parts = (v * (q0 * q0 - q3 * q3), v * (2.0 * q0 * q3), -w * q3 / 2.0, w * q0 / 2.0)
    if isinstance(x, (ca.SX, ca.MX, ca.DM)) or isinstance(u, (ca.SX, ca.MX, ca.DM)):
        return ca.vertcat(*parts)
    return np.stack(np.broadcast_arrays(*parts))


def _normalise_casadi(x):
    n = ca.sqrt(x[2] * x[2] + x[3] * x[3])
    return ca.vertcat(x[0], x[1], x[2] / n, x[3] / n)


def rk4_function(dt: float) -> ca.Function:
    """casadi Function ``F(x, u) -> x_next``: one RK4 step of eq. 5.11 + quaternion re-normalisation."""
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    k1 = rhs(x, u)
    k2 = rhs(x + dt / 2 * k1, u)
    k3 = rhs(x + dt / 2 * k2, u)
    k4 = rhs(x + dt * k3, u)
    x_next = _normalise_casadi(x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
    return ca.Function("rk4", [x, u], [x_next], ["x", "u"], ["x_next"])


def rk4_step(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """numpy twin of :func:`rk4_function` for one state ``(4,)`` or a batch ``(4, B)``."""
    x = np.asarray(x, float)
    u = np.asarray(u, float)
    k1 = rhs(x, u)
    k2 = rhs(x + dt / 2 * k1, u)
    k3 = rhs(x + dt / 2 * k2, u)
    k4 = rhs(x + dt * k3, u)
    xn = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    n = np.hypot(xn[2], xn[3])
    return np.stack([xn[0], xn[1], xn[2] / n, xn[3] / n])


def simulate(x0: np.ndarray, controls: np.ndarray, dt: float) -> np.ndarray:
    """States ``(N+1, 4)`` from ``x0`` under ``controls (N, 2)`` with the discrete model."""
    states = [np.asarray(x0, float)]
    for u in np.asarray(controls, float).reshape(-1, NU):
        states.append(rk4_step(states[-1], u, dt))
    return np.array(states)


def state_from_pose(x: float, y: float, yaw: float) -> np.ndarray:
    """(x, y, yaw) → (x, y, q0, q3)."""
    return np.array([x, y, np.cos(yaw / 2.0), np.sin(yaw / 2.0)])


def yaw_of(q0, q3):
    """theta = 2 atan2(q3, q0): the inverse relation of 5.2.2 without atan's quadrant ambiguity."""
    return 2.0 * np.arctan2(q3, q0)


def states_to_poses(states: np.ndarray) -> np.ndarray:
    """``(K, 4)`` states → ``(K, 3)`` x, y, yaw (yaw wrapped to (-pi, pi])."""
    states = np.asarray(states, float).reshape(-1, NX)
    yaw = np.angle(np.exp(1j * yaw_of(states[:, 2], states[:, 3])))
    return np.column_stack([states[:, 0], states[:, 1], yaw])


def to_frame_of(states: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Express ``states (K, 4)`` in the frame whose pose is the state ``origin`` (same parent frame).

    Position: R(-theta_o) (p - p_o). Orientation: conj(q_o) ⊗ q, which for z rotations is
    (q0_o q0 + q3_o q3, q0_o q3 - q3_o q0). Used to shift the previous solution into the new
    rover frame for warm starting.
    """
    states = np.asarray(states, float).reshape(-1, NX)
    ox, oy, o0, o3 = np.asarray(origin, float)
    c, s = o0 * o0 - o3 * o3, 2.0 * o0 * o3  # cos, sin of the origin yaw (eq. 5.9)
    dx, dy = states[:, 0] - ox, states[:, 1] - oy
    q0 = o0 * states[:, 2] + o3 * states[:, 3]
    q3 = o0 * states[:, 3] - o3 * states[:, 2]
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy, q0, q3])
