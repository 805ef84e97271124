"""A Kalman filter on the measured position and velocity, in front of a controller (OURS: noise robustness).

Why (docs/results/estimate.md "Where the noise enters"): the paper's cascade differentiates its position error three times on the way to the torque,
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

``KalmanFrontEnd(controller, params, body)`` obeys the controller contract (``types.py``) and hands the wrapped
controller the filtered state; everything else (internals, envelope recovery) is the wrapped controller's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..jit import njit
from .bundles import FlatEntry
from .types import ControlOutput, Internals, Reference, VehicleState

__all__ = ["EstimatorParams", "PointMass", "PositionKalman", "KalmanFrontEnd", "FastStepFrontEnd",
           "kalman_step", "KalmanState", "KalmanNoise", "all_finite", "point_mass_acceleration"]


@dataclass(frozen=True)
class EstimatorParams:
    """[estimator]: the filter's noise model (SI units)."""

    position_noise_m: float  # r_p: the measurement's white position noise, standard deviation
    velocity_noise_m_s: float  # r_v
    jerk_intensity: float  # q (m^2/s^5): how fast d may change; larger trusts the measurement more


@dataclass(frozen=True)
class PointMass:
    """The translational model (1) the front ends' commanded acceleration uses: thrust along body z, gravity and
    linear drag (``[model]`` mass_kg, gravity_m_s2, drag_position_K_N_s_m)."""

    mass_kg: float = 1.0
    gravity_m_s2: float = 9.81
    drag_N_s_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # per axis x, y, z (world frame)

    @classmethod
    def of(cls, model) -> "PointMass":
        """That of the config's ``[model]`` (``ModelParams``)."""
        return cls(model.mass_kg, model.gravity_m_s2, tuple(float(d) for d in model.drag_position_K_N_s_m))


class KalmanState(NamedTuple):
    """The three per-axis filters' state, updated in place."""

    s: np.ndarray  # (3, 3): rows x, y, z; columns p (m), v (m/s), d (m/s^2)
    P: np.ndarray  # (3, 3, 3): per axis, the covariance of (p, v, d)


class KalmanNoise(NamedTuple):
    """The filter's noise model ([estimator], ``EstimatorParams``), as the step uses it."""

    q: float  # jerk_intensity (m^2/s^5)
    rp2: float  # r_p^2, the position measurement's variance (m^2)
    rv2: float  # r_v^2, the velocity measurement's variance (m^2/s^2)


@njit
def kalman_step(h: float, p: np.ndarray, v: np.ndarray, a_cmd: np.ndarray, f: KalmanState,
                noise: KalmanNoise) -> None:
    """One predict (over ``h`` s with ``a_cmd``, m/s^2) and update (with ``p``, ``v``) of the three per-axis
    filters, in place: ``f.s`` and ``f.P``. The module docstring's F, Q; the update is the textbook
    K = P H^T (H P H^T + R)^-1 with H = [[1, 0, 0], [0, 1, 0]] (a 2 x 2 inverse)."""
    s, P = f
    q, rp2, rv2 = noise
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


_KALMAN_STEP = FlatEntry(kalman_step)


@njit
def _finite(x: np.ndarray) -> bool:
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True


@njit
def all_finite(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> bool:
    """Every element of the three vectors finite (one compiled call: three ``np.all(np.isfinite(.))`` cost ~15 us
    a step in the interpreter)."""
    return _finite(a) and _finite(b) and _finite(c)


@njit
def point_mass_acceleration(euler_rad: np.ndarray, v_m_s: np.ndarray, thrust_N: float, m_kg: float, g_m_s2: float,
                            drag_N_s_m: np.ndarray, out: np.ndarray) -> None:
    """The acceleration (m/s^2, paper frame) the model (1) gives ``thrust_N`` along the body z axis of the ZYX Euler
    angles ``euler_rad``, gravity and the linear drag at the velocity ``v_m_s``, into ``out`` (the same arithmetic,
    in the same order, as the interpreter's: bit for bit)."""
    phi, theta, psi = euler_rad[0], euler_rad[1], euler_rad[2]
    cf, sf, ct, sth, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi),
                               math.sin(psi))
    k = thrust_N / m_kg
    out[0] = k * (cf * sth * cp + sf * sp) - drag_N_s_m[0] / m_kg * v_m_s[0]  # (1): thrust along body z, drag
    out[1] = k * (cf * sth * sp - sf * cp) - drag_N_s_m[1] / m_kg * v_m_s[1]
    out[2] = k * cf * ct - g_m_s2 - drag_N_s_m[2] / m_kg * v_m_s[2]


class PositionKalman:
    """The three per-axis filters of the module docstring, stepped together by :func:`kalman_step`."""

    def __init__(self, par: EstimatorParams):
        self.par = par
        self.rp2, self.rv2 = float(par.position_noise_m) ** 2, float(par.velocity_noise_m_s) ** 2
        self.noise = KalmanNoise(float(par.jerk_intensity), self.rp2, self.rv2)
        self.reset()

    def reset(self) -> None:
        self.s = np.zeros((3, 3))  # rows: axes x, y, z; columns: p, v, d
        self.P = np.zeros((3, 3, 3))
        self.t_prev: float | None = None
        self._step = _KALMAN_STEP.bind(f=KalmanState(self.s, self.P), noise=self.noise)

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
            step = self._step
            step.call(h, np.ascontiguousarray(p, dtype=np.float64), np.ascontiguousarray(v, dtype=np.float64), a_cmd,
                      *step.args)
        return self.s[:, 0], self.s[:, 1]


class KalmanFrontEnd:
    """A controller that sees the Kalman filter's position and velocity instead of the measured ones."""

    def __init__(self, inner, par: EstimatorParams, body: PointMass):
        self.inner = inner
        self.name = inner.name
        self.kf = PositionKalman(par)
        self.m, self.g = float(body.mass_kg), float(body.gravity_m_s2)
        self.drag = np.asarray(body.drag_N_s_m, dtype=float)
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
        point_mass_acceleration(st.euler_rad, st.velocity_m_s, thrust, self.m, self.g, self.drag, self._acc)
        return self._acc

    def update(self, t_s: float, state: VehicleState, ref: Reference) -> ControlOutput:
        est = self.state
        finite = all_finite(state.position_m, state.velocity_m_s, state.euler_rad)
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

    def observe(self, t_s: float, state: VehicleState, thrust_N: float) -> None:
        """The filter alone, on a step another controller flew (the Simplex's safety controller,
        ``offboard.control.simplex``): the measurement taken, with the thrust that step sent as the next prediction's
        input, so that the filter has followed the vehicle when this controller flies again. Without it the filter
        held the state of the switch: measured on x500 (inertia x2, the realistic estimate), the APPC's first error
        after 8.5 s of px4-pos was 3.19 m against a true 0.26 m."""
        if all_finite(state.position_m, state.velocity_m_s, state.euler_rad):
            self.kf.step(t_s, state.position_m, state.velocity_m_s, self._commanded_acceleration(state))
        if math.isfinite(thrust_N):
            self._thrust = thrust_N

    def internals(self) -> Internals:
        return self.inner.internals()


HISTORY_ROWS = 256  # outputs kept for the prediction (>= 1 s at 250 Hz: far beyond a stream's gap)


class FastStepFrontEnd:
    """The APPC cascade at its own fast step between estimates, the predictor carrying the state (OURS, issue 19:
    ``[estimator] fast_step_hz``, ``delay_s``).

    ``update(t, state, ref)`` takes a new estimate (stamped ``t - delay_s``: its age), filters p and v with the
    Kalman filter of this module when one is given, and steps the wrapped controller on the state moved forward to
    ``t``. ``predict_step(t, ref)`` steps it between estimates on the last estimate moved forward to ``t``. The
    prediction is ``predict(x0, t0, t1, times, inputs, n, d, out)``
    (:class:`offboard.model.predict.StatePredictorKernel`,
    injected by the caller: this package does no modelling of its own), the model (1)-(4) run from the estimate
    with the outputs this front end issued since, each from the time it was issued, and the Kalman filter's lumped
    disturbance d as a constant acceleration (zero without it; none on the rotational rows). This is the standard
    cure for a slow or late measurement under a fast loop: a model-based predictor between samples (Smith,
    "Closer control of loops with dead time", Chem. Eng. Prog. 53, 1957; the inter-sample prediction of multirate
    control, Astrom & Wittenmark, "Computer-Controlled Systems", 3rd ed. 1997, ch. 7), as PX4's EKF2 output
    predictor propagates its delayed fusion to the IMU's time.

    An input row is [tau_f, tau_phi, tau_theta, tau_psi, phi_d, theta_d, psi_d]: the thrust and torques held (torque
    output) and the commanded attitude Theta_d of (38) (the attitude input model)."""

    def __init__(self, inner, predict, delay_s: float = 0.0, kalman: PositionKalman | None = None,
                 body: PointMass = PointMass(), blend_s=(0.0, 0.0), motor_time_constant_s: float = 0.0,
                 step_s: float = 0.0):
        self.inner = inner
        self.name = inner.name
        self.predict = predict
        self.delay_s = float(delay_s)
        self.kf = kalman
        self.m, self.g = float(body.mass_kg), float(body.gravity_m_s2)
        self.drag = np.asarray(body.drag_N_s_m, dtype=float)
        self.state = self.seen = VehicleState()  # what the wrapped controller is given (``seen``: for the run log)
        self._times = np.zeros(HISTORY_ROWS)
        self._inputs = np.zeros((HISTORY_ROWS, 7))
        self._x0 = np.zeros(12)  # this estimate's state (filtered p, v)
        self._x_base = np.zeros(12)  # the state the predictions start from, at time _t0
        self._prior = np.zeros(12)
        b = np.asarray(blend_s, dtype=float)
        self._blend_s = np.repeat(b, 6) if b.size == 2 else np.broadcast_to(b, (12,)).copy()
        self._x = np.zeros(12)
        self._d = np.zeros(6)
        self._acc = np.zeros(3)
        self.lag_s, self.step_s = float(motor_time_constant_s), float(step_s)
        self._cmd = np.zeros(4)  # the last command [tau_f, tau_omega] and the motors' response to the commands (lag)
        self._act = np.zeros(4)
        if hasattr(inner, "reopen_envelope"):
            self.reopen_envelope = inner.reopen_envelope
        self.reset(inner_too=False)

    def reset(self, inner_too: bool = True) -> None:
        if inner_too:
            self.inner.reset()
        if self.kf is not None:
            self.kf.reset()
        self._n = 0
        self._t0: float | None = None
        self._thrust = None
        self._d[:] = 0.0
        self._t_issue: float | None = None

    _commanded_acceleration = KalmanFrontEnd._commanded_acceleration

    def _trim(self) -> None:
        """Drop the rows that ended before the estimate's time (keep the one in effect at it)."""
        n, t0 = self._n, self._t0
        i = 0 if t0 is None else int(np.searchsorted(self._times[:n], t0, side="right")) - 1
        if i > 0:
            self._times[: n - i] = self._times[i:n]
            self._inputs[: n - i] = self._inputs[i:n]
            self._n = n - i
        if self._n == HISTORY_ROWS:  # (cannot happen at any stream rate >= 1 Hz: keep the newest half)
            h = HISTORY_ROWS // 2
            self._times[:h], self._inputs[:h] = self._times[h:].copy(), self._inputs[h:].copy()
            self._n = h

    def update(self, t_s: float, state: VehicleState, ref: Reference) -> ControlOutput:
        """A new estimate at ``t_s`` (the state of ``t_s - delay_s``), then one step."""
        if not self.measure(t_s, state):  # the wrapped controller's own guard takes the non-finite measurement
            return self._issue(t_s, self.inner.update(t_s, state, ref))
        return self._step(t_s, ref)

    def measure(self, t_s: float, state: VehicleState) -> bool:
        """Take a new estimate that arrived at ``t_s`` (the state of ``t_s - delay_s``) without stepping: the next
        step starts its prediction from it. False (and nothing to predict from) for a non-finite one."""
        finite = bool(np.all(np.isfinite(state.position_m)) and np.all(np.isfinite(state.velocity_m_s))
                      and np.all(np.isfinite(state.euler_rad)) and np.all(np.isfinite(state.euler_rate_rad_s)))
        if not finite:
            self._t0 = None
            return False
        stamp = t_s - self.delay_s
        x0 = self._x0
        if self.kf is not None:
            p, v = self.kf.step(stamp, state.position_m, state.velocity_m_s, self._commanded_acceleration(state))
            x0[0:3], x0[3:6] = p, v
            self._d[0:3] = self.kf.s[:, 2]
        else:
            x0[0:3], x0[3:6] = state.position_m, state.velocity_m_s
        x0[6:9], x0[9:12] = state.euler_rad, state.euler_rate_rad_s
        if self._t0 is not None and stamp > self._t0 and self._n > 0 and np.any(self._blend_s > 0):
            # the correction blended in: the prior (the last base moved to this estimate's time) + g (estimate - prior)
            prior = self._prior
            self.predict(self._x_base, self._t0, stamp, self._times, self._inputs, self._n, self._d, prior)
            h = stamp - self._t0
            g = np.where(self._blend_s > 0, -np.expm1(-h / np.maximum(self._blend_s, 1e-12)), 1.0)
            x0 += (1.0 - g) * (prior - x0)
        self._x_base[:] = x0
        self._t0 = stamp
        self._trim()
        return True

    def predict_step(self, t_s: float, ref: Reference) -> ControlOutput | None:
        """One step between estimates at ``t_s``; None before the first estimate."""
        if self._t0 is None:
            return None
        return self._step(t_s, ref)

    def _step(self, t_s: float, ref: Reference) -> ControlOutput:
        if self._n > 0:
            self.predict(self._x_base, self._t0, t_s, self._times, self._inputs, self._n, self._d, self._x)
        else:
            self._x[:] = self._x_base
        self.state.set_from_vector(self._x)
        return self._issue(t_s, self.inner.update(t_s, self.state, ref))

    def _issue(self, t_s: float, out: ControlOutput) -> ControlOutput:
        if math.isfinite(out.thrust_N):
            self._thrust = out.thrust_N
        if self._n == HISTORY_ROWS:
            self._trim()
        row = self._inputs[self._n]
        row[0], row[1:4], row[4:7] = out.thrust_N, out.torque_N_m, out.desired_euler_rad
        if self.lag_s > 0:
            # the motors' first-order lag ([model] motor_time_constant_s; the predictor has none): the response a
            # to the commands c is advanced exactly to now, a(t) = c + (a(t') - c) exp(-(t - t') / T); the row is
            # its mean over the next nominal step h under the new command: c + (a - c) (T / h) (1 - exp(-h / T))
            c, a = self._cmd, self._act
            if self._t_issue is None or not np.all(np.isfinite(a)):
                a[0], a[1:4] = out.thrust_N, out.torque_N_m
            else:
                a += (c - a) * -math.expm1(-max(t_s - self._t_issue, 0.0) / self.lag_s)
            c[0], c[1:4] = out.thrust_N, out.torque_N_m
            h = self.step_s if self.step_s > 0 else max(t_s - (self._t_issue or t_s), 1e-3)
            row[0:4] = c + (a - c) * (self.lag_s / h) * -math.expm1(-h / self.lag_s)
            self._t_issue = t_s
        self._times[self._n] = t_s
        self._n += 1
        return out

    def internals(self) -> Internals:
        return self.inner.internals()
