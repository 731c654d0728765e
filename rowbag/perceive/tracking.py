"""Row geometry tracked over frames: an extended Kalman filter around the thesis' per-frame fits.

The state is the row seen from the rover, ``[theta, delta, c, w, kappa]``: the two borders point
at ``theta ± delta`` from the rover's x axis, lie ``c ± w / 2`` from the rover (perpendicular
offsets, left +), and the row's direction turns by ``kappa`` rad per metre driven along it. A
border is measured as (angle, offset) by a robust fit of its points (``lines.robust_fit``); on a
curve that straight fit is the border's chord over the points' reach, which the measurement
model says (``lines.curve_gains``), so the state stays the tangent at the rover. Each
frame the track is carried into the new rover frame with the motion since the last frame
(odometry, or the commanded motion), every border fit is gated against that prediction, and the
accepted ones update it. ``delta`` has a small prior and drifts slowly, so the two borders stay
near parallel unless several frames keep saying otherwise (a curve); ``w`` drifts slowly too.
A border gated out over a distance while the other keeps the track restarts beside the kept one
(``restart_border``): early fits can lock the angle between the borders onto a wrong pair.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from rowbag.perceive.lines import BorderFit
from rowbag.types import Line

LEFT, RIGHT = "left", "right"


@dataclass(frozen=True)
class Motion:
    """Rigid motion of the rover since the previous frame, in that frame's axes."""

    dx: float
    dy: float
    dyaw: float
    dt: float
    measured: bool  # from odometry (True) or from the commanded twist (False)

    @classmethod
    def from_twist(cls, v: float, w: float, dt: float) -> Motion:
        """Unicycle motion of a constant (v, w) over ``dt`` (midpoint heading)."""
        yaw = w * dt
        return cls(v * dt * math.cos(yaw / 2.0), v * dt * math.sin(yaw / 2.0), yaw, dt, False)

    @classmethod
    def between(cls, x0: float, y0: float, yaw0: float, x1: float, y1: float, yaw1: float, dt: float) -> Motion:
        """Motion from pose 0 to pose 1 (same fixed frame), in pose 0's axes."""
        c, s = math.cos(yaw0), math.sin(yaw0)
        ex, ey = x1 - x0, y1 - y0
        return cls(c * ex + s * ey, -s * ex + c * ey, math.remainder(yaw1 - yaw0, 2 * math.pi), dt, True)


@dataclass(frozen=True)
class TrackNoise:
    """Process and measurement noise of the row track (``RowsConfig.track_*``)."""

    heading_per_m: float  # rad of row-direction change per metre driven (1 sigma)
    heading_per_s: float  # rad/s: yaw the motion estimate misses (odometry)
    offset_per_m: float  # m of lateral offset change per metre
    width_per_m: float  # m of width change per metre
    delta_per_m: float  # rad of border non-parallelism change per metre
    curvature_per_m: float  # 1/m of curvature change per metre
    command_factor: float  # the heading / offset noise grows by this when motion is only commanded
    fit_inflation: float  # variance factor on a border fit (neighbouring border points are correlated)
    min_angle_sigma: float  # rad, floor of a border fit's angle sigma
    min_offset_sigma: float  # m, floor of a border fit's offset sigma
    delta_sigma: float  # rad, prior sigma of delta (borders near parallel)
    width_sigma: float  # m, prior sigma of the width at the start of a track
    curvature_sigma: float  # 1/m, prior sigma of the curvature at the start of a track (rows are mostly straight)


def _one_dof(gate: float) -> float:
    """The chi-square (1 dof) threshold of the same probability as a 2-dof ``gate``."""
    p = 1.0 - math.exp(-0.5 * gate)
    return NormalDist().inv_cdf(0.5 + 0.5 * p) ** 2


def chord_gains(chord: float) -> tuple[float, float]:
    """Curve gains of a border's least-squares chord over x in [0, ``chord``] (0: the tangent at the rover)."""
    return chord / 2.0, -chord * chord / 12.0


def line_to_polar(line: Line) -> tuple[float, float]:
    """(angle from x, signed perpendicular offset from the origin, + to the left)."""
    phi = math.atan(line.a)
    return phi, line.b * math.cos(phi)


def _polar_cov(fit: BorderFit, noise: TrackNoise) -> np.ndarray:
    """Covariance of (angle, offset) from the (a, b) covariance of a fit (first order)."""
    a, b = fit.line.a, fit.line.b
    k = 1.0 + a * a
    jac = np.array([[1.0 / k, 0.0], [-a * b / k**1.5, 1.0 / math.sqrt(k)]])
    cov = noise.fit_inflation * (jac @ fit.cov @ jac.T)
    cov[0, 0] = max(cov[0, 0], noise.min_angle_sigma**2)
    cov[1, 1] = max(cov[1, 1], noise.min_offset_sigma**2)
    return cov


_SIGN = {LEFT: 1.0, RIGHT: -1.0}


def border_line(s: np.ndarray, side: str, gain: tuple[float, float] = (0.0, 0.0)) -> Line:
    """The straight line a fit with curve gains ``gain`` (``lines.curve_gains``) sees of one
    border of state ``s``: the tangent at the rover plus kappa times the gains. Both borders
    take the row's curvature (a wall w/2 nearer the centre of a 30 m curve bends 3 % more)."""
    theta, delta, c, w, kappa = (float(v) for v in s)
    k = _SIGN[side]
    phi, rho = theta + k * delta, c + k * w / 2.0
    return Line(math.tan(phi) + kappa * gain[0], rho / math.cos(phi) + kappa * gain[1])


def _measure(s: np.ndarray, side: str, gain: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Predicted (angle, offset) of a border fit (``border_line`` in polar form) and its
    Jacobian in the state."""
    theta, delta, c, w, kappa = (float(v) for v in s)
    k = _SIGN[side]
    phi, rho = theta + k * delta, c + k * w / 2.0
    t, cphi = math.tan(phi), math.cos(phi)
    a, b = t + kappa * gain[0], rho / cphi + kappa * gain[1]
    n2 = 1.0 + a * a
    n = math.sqrt(n2)
    da_dphi, db_dphi, db_drho = 1.0 + t * t, rho * t / cphi, 1.0 / cphi
    z1_a = 1.0 / n2  # d z / d (a, b)
    z2_a, z2_b = -a * b / (n2 * n), 1.0 / n
    z1_phi = z1_a * da_dphi
    z2_phi = z2_a * da_dphi + z2_b * db_dphi
    jac = np.array([
        [z1_phi, k * z1_phi, 0.0, 0.0, z1_a * gain[0]],
        [z2_phi, k * z2_phi, z2_b * db_drho, 0.5 * k * z2_b * db_drho, z2_a * gain[0] + z2_b * gain[1]],
    ])
    return np.array([math.atan(a), b / n]), jac


def _moved(s: np.ndarray, m: Motion) -> tuple[np.ndarray, np.ndarray]:
    """The state carried into the new rover frame and its Jacobian. Each border (angle phi,
    offset rho) moves exactly: phi' = phi - dyaw, rho' = rho + sin(phi) dx - cos(phi) dy; the row
    direction also turns by kappa per metre driven."""
    theta, delta, c, w, kappa = (float(v) for v in s)
    ds = abs(m.dx)
    pl, pr = theta + delta, theta - delta
    rho_l = c + w / 2.0 + math.sin(pl) * m.dx - math.cos(pl) * m.dy
    rho_r = c - w / 2.0 + math.sin(pr) * m.dx - math.cos(pr) * m.dy
    gl = math.cos(pl) * m.dx + math.sin(pl) * m.dy  # d rho_l' / d phi_l
    gr = math.cos(pr) * m.dx + math.sin(pr) * m.dy
    moved = np.array([theta - m.dyaw + kappa * ds, delta, (rho_l + rho_r) / 2.0, rho_l - rho_r, kappa])
    jac = np.array([
        [1.0, 0.0, 0.0, 0.0, ds],
        [0.0, 1.0, 0.0, 0.0, 0.0],
        [(gl + gr) / 2.0, (gl - gr) / 2.0, 1.0, 0.0, 0.0],
        [gl - gr, gl + gr, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 1.0],
    ])
    return moved, jac


@dataclass
class Update:
    """What one frame's measurements did to the track."""

    accepted: dict[str, bool]
    mahalanobis: dict[str, float]  # squared, per measured border


class RowTrack:
    """The EKF. ``predict`` once per frame, then ``update`` with the border fits that passed the
    plausibility checks; ``lines()`` are the tracked borders."""

    def __init__(self, noise: TrackNoise, width_init: float, gate: float, keep_width: bool = True,
                 direction_hold_m: float = 0.0) -> None:
        self.noise = noise
        self.direction_hold_m = direction_hold_m
        # row direction (rad, rover frame) of the last ended track, turned with the motion since, for
        # direction_hold_m of driving; None: no track ended, or it is forgotten
        self.lost_direction: float | None = None
        self.lost_driven = 0.0  # m driven since that track ended
        self.width_init = width_init
        self.keep_width = keep_width
        self.learned_width: float | None = None  # the width an earlier track measured (keep_width)
        self.gate = gate
        self.s: np.ndarray | None = None
        self.P = np.zeros((5, 5))
        self.coast_s = 0.0  # time since a border was last accepted
        self.rejected_frames = 0  # consecutive frames whose every measured border was gated out
        self.odometer = 0.0  # m driven (along x, summed over predictions)
        self.gated_since: dict[str, float] = {}  # per border gated out in its last measured frames: the odometer at the first
        self.last_stamp: float | None = None  # of the last frame predicted to (set by the detector)
        self.edge_sigma: dict[str, float] = {}  # robust scatter of each border's last accepted fit (m)

    @property
    def active(self) -> bool:
        return self.s is not None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RowTrack):
            return NotImplemented
        same_s = (self.s is None and other.s is None) or (
            self.s is not None and other.s is not None and np.array_equal(self.s, other.s))
        return (same_s and np.array_equal(self.P, other.P) and self.noise == other.noise
                and (self.width_init, self.gate, self.coast_s, self.rejected_frames, self.odometer, self.gated_since,
                     self.last_stamp, self.edge_sigma, self.keep_width, self.learned_width, self.direction_hold_m,
                     self.lost_direction, self.lost_driven)
                == (other.width_init, other.gate, other.coast_s, other.rejected_frames, other.odometer, other.gated_since,
                    other.last_stamp, other.edge_sigma, other.keep_width, other.learned_width, other.direction_hold_m,
                    other.lost_direction, other.lost_driven))

    __hash__ = None  # type: ignore[assignment]  # mutable state

    def reset(self) -> None:
        self._remember_width()
        if self.s is not None and self.direction_hold_m > 0.0:
            self.lost_direction, self.lost_driven = float(self.s[0]), 0.0
        self.s, self.coast_s, self.rejected_frames = None, 0.0, 0
        self.edge_sigma, self.gated_since, self.odometer = {}, {}, 0.0

    def _remember_width(self) -> None:
        """Keep the width of the ending track when both borders measured it (its sigma below half
        the prior's): the rows of one field keep their spacing, and a track that restarts on one
        border would otherwise place the lane with ``width_init``."""
        if self.keep_width and self.s is not None and self.P[3, 3] < (0.5 * self.noise.width_sigma) ** 2:
            self.learned_width = float(self.s[3])

    def lines(self, chord: float = 0.0) -> tuple[Line, Line]:
        """The tracked borders as straight lines: tangent at the rover (``chord`` 0) or the
        least-squares chord of each curved border over x in [0, ``chord``] m."""
        assert self.s is not None
        gain = chord_gains(chord)
        return border_line(self.s, LEFT, gain), border_line(self.s, RIGHT, gain)

    def predicted_fit(self, side: str, gain: tuple[float, float]) -> Line:
        """The line a border fit with these curve gains should give (the robust fit's start)."""
        assert self.s is not None
        return border_line(self.s, side, gain)

    @property
    def curvature(self) -> float:
        return float(self.s[4]) if self.s is not None else 0.0

    @property
    def width(self) -> float:
        return float(self.s[3]) if self.s is not None else self.width_init

    def sigmas(self) -> tuple[float, float]:
        """1-sigma of the row direction (rad) and of the lane centre offset (m)."""
        return math.sqrt(max(self.P[0, 0], 0.0)), math.sqrt(max(self.P[2, 2], 0.0))

    def predict(self, m: Motion) -> None:
        if self.s is None:
            if self.lost_direction is not None:
                self.lost_driven += abs(m.dx)
                self.lost_direction = (math.remainder(self.lost_direction - m.dyaw, 2 * math.pi)
                                       if self.lost_driven <= self.direction_hold_m else None)
            return
        n = self.noise
        base, f = _moved(self.s, m)
        ds = abs(m.dx)
        g = 1.0 if m.measured else n.command_factor
        # random walks along the row (variance per metre driven) plus what the motion estimate
        # misses per second (heading, and the offset it moves in half a metre)
        miss = (g * n.heading_per_s * m.dt) ** 2
        q = np.array([
            n.heading_per_m**2 * ds + miss,
            n.delta_per_m**2 * ds + 1e-8,
            n.offset_per_m**2 * ds + 0.25 * miss,
            n.width_per_m**2 * ds + 1e-8,
            n.curvature_per_m**2 * ds + 1e-10,
        ])
        self.s = base
        self.P = f @ self.P @ f.T + np.diag(q)
        self.coast_s += m.dt
        self.odometer += ds

    def start(self, fits: dict[str, BorderFit]) -> None:
        """A new track from this frame's fits and the priors (near-parallel borders, width)."""
        n = self.noise
        self._remember_width()  # a re-start replaces a live track
        width = self.learned_width if self.learned_width is not None else self.width_init
        meas = {side: self._measurement(f) for side, f in fits.items()}
        self.edge_sigma = {side: f.sigma for side, f in fits.items()}
        self.s = np.array([float(np.mean([z[0] for z, _, _ in meas.values()])), 0.0, 0.0, width, 0.0])
        self.P = np.diag([math.radians(60.0) ** 2, n.delta_sigma**2, 4.0, n.width_sigma**2, n.curvature_sigma**2])
        if LEFT in meas and RIGHT in meas:
            self.s[2] = 0.5 * (meas[LEFT][0][1] + meas[RIGHT][0][1])
        else:
            (side, (z, _, _)), = meas.items()
            self.s[2] = z[1] - (0.5 if side == LEFT else -0.5) * width
        self._correct(meas)
        self.coast_s, self.rejected_frames, self.gated_since = 0.0, 0, {}
        self.lost_direction = None

    def restart_border(self, side: str, fit: BorderFit) -> bool:
        """Start one border again from its fit, keeping the other one: the kept border's tracked
        angle, offset and the curvature stay (with their covariance); the angle between the
        borders and the width go back to their priors, and this border's fit corrects them. For
        a border gated out frame after frame while the other kept the track alive. Only a fit
        whose direction agrees with that prior (near parallel to the kept border, the angle
        alone against the gate's probability) restarts it; otherwise the fits, not the track,
        are what disagree, and nothing changes (False)."""
        assert self.s is not None
        n = self.noise
        k = _SIGN[RIGHT if side == LEFT else LEFT]  # the kept border
        theta, delta, c, w, kappa = (float(v) for v in self.s)
        width = self.learned_width if self.learned_width is not None else self.width_init
        # (phi, rho, kappa) of the kept border, then delta and w from their priors
        j = np.array([[1.0, k, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.5 * k, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0]])
        u = np.zeros((5, 5))
        u[:3, :3] = j @ self.P @ j.T
        u[3, 3], u[4, 4] = n.delta_sigma**2, n.width_sigma**2
        # state (theta, delta, c, w, kappa) from u = (phi, rho, kappa, delta, w)
        t = np.array([
            [1.0, 0.0, 0.0, -k, 0.0],
            [0.0, 0.0, 0.0, 1.0, 0.0],
            [0.0, 1.0, 0.0, 0.0, -0.5 * k],
            [0.0, 0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, 1.0, 0.0, 0.0],
        ])
        phi, rho = theta + k * delta, c + k * w / 2.0
        s = np.array([phi, 0.0, rho - 0.5 * k * width, width, kappa])
        p = t @ u @ t.T
        z, r, gain = self._measurement(fit)
        zhat, h = _measure(s, side, gain)
        s_angle = float((h[0:1] @ p @ h[0:1].T).item() + r[0, 0])
        if math.remainder(float(z[0] - zhat[0]), math.pi) ** 2 > _one_dof(self.gate) * s_angle:
            return False
        self.s, self.P = s, p
        self.edge_sigma[side] = fit.sigma
        self._correct({side: (z, r, gain)})
        self.coast_s, self.rejected_frames = 0.0, 0
        self.gated_since.pop(side, None)
        return True

    def gated_out_for(self, side: str) -> float:
        """Metres driven while ``side`` was gated out in every frame it was measured (0: accepted last)."""
        return self.odometer - self.gated_since.get(side, self.odometer)

    def _measurement(self, fit: BorderFit) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
        return np.array(line_to_polar(fit.line)), _polar_cov(fit, self.noise), fit.curve_gain

    def update(self, fits: dict[str, BorderFit]) -> Update:
        """Gate each border fit against the prediction (squared Mahalanobis distance of its
        2-D innovation <= ``gate``), then correct with the accepted ones."""
        assert self.s is not None
        accepted: dict[str, bool] = {}
        d2: dict[str, float] = {}
        keep = {}
        for side, fit in fits.items():
            z, r, gain = self._measurement(fit)
            zhat, h = _measure(self.s, side, gain)
            nu = z - zhat
            nu[0] = math.remainder(nu[0], math.pi)
            sm = h @ self.P @ h.T + r
            det = sm[0, 0] * sm[1, 1] - sm[0, 1] * sm[1, 0]
            d2[side] = float((sm[1, 1] * nu[0] ** 2 - 2.0 * sm[0, 1] * nu[0] * nu[1] + sm[0, 0] * nu[1] ** 2) / det)
            accepted[side] = d2[side] <= self.gate
            if accepted[side]:
                self.gated_since.pop(side, None)
            else:
                self.gated_since.setdefault(side, self.odometer)
            if accepted[side]:
                keep[side] = (z, r, gain)
                self.edge_sigma[side] = fit.sigma
        if keep:
            self._correct(keep)
            self.coast_s, self.rejected_frames = 0.0, 0
        elif fits:
            self.rejected_frames += 1
        return Update(accepted, d2)

    def keep_clear(self, half_length: float, half_width: float, chord: float = 0.0) -> bool:
        """Hold both tracked borders (as ``lines(chord)``) outside the rover's footprint. A border
        inside it by at most the width's 1-sigma (one placed at a too small width from the only
        border seen) is moved to the footprint's edge, the covariance sharing the move between
        the width and the centre; farther inside, the track itself is wrong (a neighbouring row
        taken for the border): False, and the detector ends it."""
        assert self.s is not None
        gain = chord_gains(chord)
        for side in (LEFT, RIGHT):
            k = _SIGN[side]
            zhat, h = _measure(self.s, side, gain)
            phi = float(zhat[0])
            # support of the footprint rectangle along the border's normal, plus a millimetre
            need = half_width * abs(math.cos(phi)) + half_length * abs(math.sin(phi)) + 1e-3
            if k * zhat[1] >= need:
                continue
            nu = k * need - float(zhat[1])
            if abs(nu) > math.sqrt(max(self.P[3, 3], 0.0)):
                return False
            hrow = h[1:2]
            var = max((hrow @ self.P @ hrow.T).item(), 1e-12)
            # the mean projected onto the constraint along the covariance; P is kept, as a
            # constraint says where the border cannot be, not where it is
            self.s = self.s + (self.P @ hrow.T)[:, 0] * (nu / var)
        return True

    def _correct(self, meas: dict[str, tuple[np.ndarray, np.ndarray, tuple[float, float]]]) -> None:
        """One EKF correction with the given border fits (linearised at the prediction)."""
        assert self.s is not None
        sides = list(meas)
        pred = [_measure(self.s, k, meas[k][2]) for k in sides]
        h = np.vstack([jac for _, jac in pred])
        nu = np.concatenate([meas[k][0] - zhat for k, (zhat, _) in zip(sides, pred)])
        nu[0::2] = [math.remainder(v, math.pi) for v in nu[0::2]]
        r = np.zeros((h.shape[0], h.shape[0]))
        for i, k in enumerate(sides):
            r[2 * i:2 * i + 2, 2 * i:2 * i + 2] = meas[k][1]
        ph = self.P @ h.T
        gain = np.linalg.solve(h @ ph + r, ph.T).T
        self.s = self.s + gain @ nu
        ikh = np.eye(5) - gain @ h
        self.P = ikh @ self.P @ ikh.T + gain @ r @ gain.T  # Joseph form: stays symmetric positive
        self.s[0] = math.remainder(self.s[0], 2 * math.pi)


def through_footprint(line: Line, side: str, half_length: float, half_width: float) -> bool:
    """The border line enters the rover's footprint rectangle (|x| <= half_length,
    |y| <= half_width): a left border must stay above it, a right one below."""
    ys = (line.y(-half_length), line.y(half_length))
    return min(ys) < half_width if side == LEFT else max(ys) > -half_width
