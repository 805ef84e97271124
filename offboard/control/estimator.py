"""A Kalman filter on the measured position and velocity, in front of a controller (OURS: noise robustness).

Why (README "Noise"): the paper's cascade differentiates its position error three times on the way to the torque,
through (26), the command filters (27) (whose sig^q_m gain is unbounded at xi = 0) and the attitude extraction
(38); 2 mm of white position noise becomes ~2,000 N m of torque demand on the paper frame. Attitude and rate noise
of the realistic profile pass almost unamplified. So the position and velocity estimate is cleaned before the
controller sees it, with the standard tool: a discrete Kalman filter (Kalman 1960; Bar-Shalom, Li, Kirubarajan,
"Estimation with Applications to Tracking and Navigation", 2001, section 6.3: the white-noise-jerk model).

Per world axis i (paper frame), the state is s = [p, v, d] and the input the acceleration the controller commanded:

    p' = v,  v' = a_cmd + d,  d' = w,   w white with intensity q (m^2/s^5)            (Bar-Shalom 6.3.3, with input)
    a_cmd = (tau_f / m) Xi(Theta) - g e_z - (K_p / m) v      (1): the last thrust along the measured body z axis
    measured: y = [p, v] + n,  n ~ N(0, diag(r_p^2, r_v^2))

d soaks up the disturbance and every model error, so the filter does not lag under (65)'s jump. It is stepped on the
measured interval between states (any spacing), predicted with F(h) = [[1, h, h^2/2], [0, 1, h], [0, 0, 1]] and
Q(h) = q [[h^5/20, h^4/8, h^3/6], [h^4/8, h^3/3, h^2/2], [h^3/6, h^2/2, h]], then updated with the measurement. The
first measurement initialises it (d = 0). Attitude and rates pass through unchanged.

``KalmanFrontEnd(controller, params, model)`` obeys the controller contract (``types.py``) and hands the wrapped
controller the filtered state; everything else (internals, envelope recovery) is the wrapped controller's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..jit import njit
from .types import ControlOutput, Internals, Reference, VehicleState

__all__ = ["EstimatorParams", "PositionKalman", "KalmanFrontEnd", "kalman_step"]


@dataclass(frozen=True)
class EstimatorParams:
    """[estimator]: the filter's noise model (SI units)."""

    position_noise_m: float  # r_p: the measurement's white position noise, standard deviation
    velocity_noise_m_s: float  # r_v
    jerk_intensity: float  # q (m^2/s^5): how fast d may change; larger trusts the measurement more


@njit
def kalman_step(s: np.ndarray, P: np.ndarray, h: float, q: float, rp2: float, rv2: float, p: np.ndarray,
                v: np.ndarray, a_cmd: np.ndarray) -> None:
    """One predict (over ``h`` s with ``a_cmd``) and update (with ``p``, ``v``) of the three per-axis filters, in
    place: ``s`` (3 x 3: rows x, y, z; columns p, v, d) and ``P`` (3 x 3 x 3). The module docstring's F, Q; the
    update is the textbook K = P H^T (H P H^T + R)^-1 with H = [[1, 0, 0], [0, 1, 0]] (a 2 x 2 inverse)."""
    h2, h3 = h * h, h * h * h
    Q = np.empty((3, 3))
    Q[0, 0], Q[0, 1], Q[0, 2] = q * h2 * h3 / 20.0, q * h2 * h2 / 8.0, q * h3 / 6.0
    Q[1, 1], Q[1, 2], Q[2, 2] = q * h3 / 3.0, q * h2 / 2.0, q * h
    Q[1, 0], Q[2, 0], Q[2, 1] = Q[0, 1], Q[0, 2], Q[1, 2]
    F = np.eye(3)
    F[0, 1], F[0, 2], F[1, 2] = h, 0.5 * h2, h
    Pp = np.empty((3, 3))
    for ax in range(3):
        # predict: s = F s + B a, P = F P F^T + Q
        s0, s1, s2 = s[ax, 0], s[ax, 1], s[ax, 2]
        s[ax, 0] = s0 + h * s1 + 0.5 * h2 * (s2 + a_cmd[ax])
        s[ax, 1] = s1 + h * (s2 + a_cmd[ax])
        Pa = P[ax]
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    for m in range(3):
                        acc += F[i, k] * Pa[k, m] * F[j, m]
                Pp[i, j] = acc + Q[i, j]
        # update with y = [p, v]
        y0, y1 = p[ax] - s[ax, 0], v[ax] - s[ax, 1]
        a00, a01, a11 = Pp[0, 0] + rp2, Pp[0, 1], Pp[1, 1] + rv2
        det = a00 * a11 - a01 * a01
        if not det > 0.0:
            continue  # (cannot happen with R > 0; keep the prediction)
        i00, i01, i11 = a11 / det, -a01 / det, a00 / det
        K = np.empty((3, 2))
        for i in range(3):
            K[i, 0] = Pp[i, 0] * i00 + Pp[i, 1] * i01
            K[i, 1] = Pp[i, 0] * i01 + Pp[i, 1] * i11
        for i in range(3):
            s[ax, i] += K[i, 0] * y0 + K[i, 1] * y1
        for i in range(3):
            for j in range(3):
                Pa[i, j] = Pp[i, j] - K[i, 0] * Pp[0, j] - K[i, 1] * Pp[1, j]


class PositionKalman:
    """The three per-axis filters of the module docstring, stepped together by :func:`kalman_step`."""

    def __init__(self, par: EstimatorParams):
        self.par = par
        self.rp2, self.rv2 = float(par.position_noise_m) ** 2, float(par.velocity_noise_m_s) ** 2
        self.reset()

    def reset(self) -> None:
        self.s = np.zeros((3, 3))  # rows: axes x, y, z; columns: p, v, d
        self.P = np.zeros((3, 3, 3))
        self.t_prev: float | None = None

    def step(self, t_s: float, p: np.ndarray, v: np.ndarray, a_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predict over the time since the last call with ``a_cmd``, update with (p, v); returns (p_hat, v_hat)
        (views of the state: copy what you keep). The first call, or a time that did not advance, takes (p, v) as
        they are (the first initialises the filter, d = 0)."""
        if self.t_prev is None:
            self.s[:, 0], self.s[:, 1], self.s[:, 2] = p, v, 0.0
            for i in range(3):
                self.P[i] = np.diag([self.rp2, self.rv2, 1.0])  # d unknown: 1 m/s^2 standard deviation
            self.t_prev = t_s
        elif t_s > self.t_prev:
            h = min(t_s - self.t_prev, 0.1)  # a stalled stream: predict at most 0.1 s
            self.t_prev = t_s
            kalman_step(self.s, self.P, h, float(self.par.jerk_intensity), self.rp2, self.rv2,
                        np.ascontiguousarray(p, dtype=np.float64), np.ascontiguousarray(v, dtype=np.float64),
                        a_cmd)
        return self.s[:, 0], self.s[:, 1]


class KalmanFrontEnd:
    """A controller that sees the Kalman filter's position and velocity instead of the measured ones."""

    def __init__(self, inner, par: EstimatorParams, mass_kg: float, gravity_m_s2: float, drag_N_s_m: np.ndarray):
        self.inner = inner
        self.name = inner.name
        self.kf = PositionKalman(par)
        self.m, self.g = float(mass_kg), float(gravity_m_s2)
        self.drag = np.asarray(drag_N_s_m, dtype=float)
        self.state = self.seen = VehicleState()  # what the wrapped controller is given (``seen``: for the run log)
        self._thrust = None  # the last commanded thrust (N); None before the first step
        self._acc = np.zeros(3)
        if hasattr(inner, "reopen_envelope"):
            self.reopen_envelope = inner.reopen_envelope

    def reset(self) -> None:
        self.inner.reset()
        self.kf.reset()
        self._thrust = None

    def _commanded_acceleration(self, st: VehicleState) -> np.ndarray:
        thrust = self.m * self.g if self._thrust is None else self._thrust
        phi, theta, psi = (float(a) for a in st.euler_rad)
        cf, sf, ct, sth, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi),
                                   math.sin(psi))
        a, k, v = self._acc, thrust / self.m, st.velocity_m_s
        a[0] = k * (cf * sth * cp + sf * sp) - self.drag[0] / self.m * v[0]  # (1): thrust along body z, drag
        a[1] = k * (cf * sth * sp - sf * cp) - self.drag[1] / self.m * v[1]
        a[2] = k * cf * ct - self.g - self.drag[2] / self.m * v[2]
        return a

    def update(self, t_s: float, state: VehicleState, ref: Reference) -> ControlOutput:
        est = self.state
        finite = bool(np.all(np.isfinite(state.position_m)) and np.all(np.isfinite(state.velocity_m_s))
                      and np.all(np.isfinite(state.euler_rad)))
        if finite:
            p, v = self.kf.step(t_s, state.position_m, state.velocity_m_s, self._commanded_acceleration(state))
            est.position_m[:], est.velocity_m_s[:] = p, v
        else:  # the wrapped controller's own guard takes the non-finite measurement
            est.position_m[:], est.velocity_m_s[:] = state.position_m, state.velocity_m_s
        est.euler_rad[:], est.euler_rate_rad_s[:] = state.euler_rad, state.euler_rate_rad_s
        out = self.inner.update(t_s, est, ref)
        if math.isfinite(out.thrust_N):
            self._thrust = out.thrust_N
        return out

    def internals(self) -> Internals:
        return self.inner.internals()
