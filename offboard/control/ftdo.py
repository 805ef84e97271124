"""The ``ft-do`` baseline: finite-time disturbance observers (66)-(67) with nonsingular terminal sliding mode
control (68)-(69), the controller the paper compares SSNN-APPC against (Section IV, Case 2, Table 2).

The printed (66)-(69) are garbled (subscripts mixed up, powers and signs lost); this module implements the
reading below. Everything is in the paper frame (``types.py``); per-axis gains are the scalars of Table 2.

Plant model the design assumes (eq. (1)/(3), drag known, the rest lumped into d)
    v_dot     = u_p + alpha_p v + d_p,   u_p = sat(tau_f) Xi / m - g e_z,  alpha_p,i = -K_p,i / m          (1), (4)
    omega_dot = J^-1 sat(tau) + alpha_a omega + d_a,                    alpha_a,j = -K_a,j / J_j          (1), (4)
    Xi = [c phi s theta c psi + s phi s psi, c phi s theta s psi - s phi c psi, c phi c theta]. d_a also absorbs the
    Coriolis and gyroscopic terms of (1), which the design does not model.

Finite-time disturbance observers (66) (position, i = x, y, z; y = v_i, L = L1, lambda_k = lambda_k,p) and
(67) (attitude, j = phi, theta, psi; y = omega_j, L = L2, lambda_k = lambda_k,a): a second-order Levant robust
exact differentiator driven by the model, with b the applied (saturated) acceleration input of the step:
    nu1 = -lambda1 L^(1/3) |z1 - y|^(2/3) sign(z1 - y) + z2,   z1_dot = nu1 + alpha y + b                (66)/(67)
    nu2 = -lambda2 L^(1/2) |z2 - nu1|^(1/2) sign(z2 - nu1) + z3, z2_dot = nu2                             (66)/(67)
    z3_dot = -lambda3 L sign(z3 - nu2)                                                                  (66)/(67)
    z1 -> y, z2 -> d, z3 -> d_dot in finite time if |d_ddot| <= L.
    Reading: the paper prints L^(1/3) on all three lines and |.|^1 sign(.) on the last; we use Levant's standard
    homogeneous powers L^(1/3), L^(1/2), L and sign() ([readings] ftdo_observer = "textbook", the default).
    ``ftdo_observer = "printed"`` runs (66)-(67) as printed instead: gains lambda_k L^(1/3) on all three lines and
    z3_dot = -lambda3 L^(1/3) |z3 - nu2|^1 sign(z3 - nu2) (linear) on the last. The paper's "- J^-1 sat(tau)" in
    (67) is read "+" (the model's sign) in both. Discretisation: explicit Euler at dt; z is initialised at the first
    call to z1 = y, z2 = z3 = 0; the step z(k) -> z(k+1) uses y(k) and b(k) = the input applied over [t_k, t_k+1]
    (zero-order hold), so the control at step k uses z2(k), computed from data up to k-1. With Table 2's L the
    observer gains are tiny (lambda1 L1^(1/3) = 0.50, lambda2 L1^(1/2) = 0.13, lambda3 L1 = 0.006 on position):
    explicit Euler is far inside its stability region at dt = 1 ms, and the sign() chatter of z3 is lambda3 L dt <=
    6e-6 per step. The price of the small L is a slow, inexact observer: it is exact only for |d_ddot| <= L (0.002
    m/s^4 on position, 0.0002 rad/s^4 on attitude), which the disturbance (65) violates by orders of magnitude, so
    z2 is a strongly lagged estimate of d (measured on the paper run: after t = 30 s the RMS of z2 - d is about the
    RMS of d itself). For a constant d the position observer (lambda = 4, 3, 3) converges (about 19 s to 5 % from z2
    = 0, d = 1 at L1); the attitude set lambda = (1, 3, 3) is very poorly damped as a Levant differentiator (a step
    error decays by ~20 % in 190 s even at L = 1), so with L2 the attitude observer is nearly inert. That is the
    baseline as the paper tunes it; we do not retune it.

Trajectory loop (68), i = x, y, z (the paper prints only the z row, in the thrust form; we use the same law on all
three axes and obtain thrust and roll/pitch from the acceleration vector by (38), as the cascade does)
    e = p - p_d,  e_dot = v - dp_d/dt                                                                  (68)
    s_p = e + beta_p sig^alpha_p(e_dot),   sig^a(x) = |x|^a sign(x)                                    (68)
    u_p = d2p_d/dt2 - alpha_p v - z2_p - 1/(alpha_p beta_p) sig^(2-alpha_p)(e_dot)
          - k_t1 s_p - k_t2 sig^alpha_p(s_p)                                                           (68)
    (the paper sets the thrust from the z row alone, tau_f = -m/(c phi c theta) [...]; here (38) uses the vector)
    tau_f, phi_d, theta_d from u_p and psi_d                                                           (38)
Attitude loop (69), j = phi, theta, psi
    x1_dot = x2,  x2_dot = w^2 (Theta_d - x1) - 2 w x2   (desired-attitude tracking differentiator, OURS)   (69)
    e_a = Theta - x1 (psi wrapped),  e_a_dot = omega - x2                                              (69)
    s_a = e_a + beta_a sig^alpha_a(e_a_dot)                                                            (69)
    tau = J (x2_dot - alpha_a omega - z2_a - 1/(alpha_a beta_a) sig^(2-alpha_a)(e_a_dot)
             - k_t3 s_a - k_t4 sig^alpha_a(s_a))                                                       (69)
Saturation: sat() of (4) on thrust and torques; the APPF envelope (18)-(25) and its auxiliary (19) run alongside
as a pure monitor (same envelope as SSNN-APPC, so violations are counted against the same bounds); nothing of it
enters the control law.

Why the law reaches (68)/(69), with 1 < alpha < 2, beta > 0 and observer error d~ = d - z2: substituting u in the
model, e_ddot = -1/(alpha beta) sig^(2-alpha)(e_dot) - K(s) + d~ with K(s) = k1 s + k2 sig^alpha(s), and
    s_dot = e_dot + alpha beta |e_dot|^(alpha-1) e_ddot = alpha beta |e_dot|^(alpha-1) (-K(s) + d~),
because alpha beta |e_dot|^(alpha-1) / (alpha beta) sig^(2-alpha)(e_dot) = e_dot. Hence
s s_dot = alpha beta |e_dot|^(alpha-1) (-k1 s^2 - k2 |s|^(1+alpha) + s d~) <= 0 whenever K(|s|) >= |d~|: s
reaches the band |s| <= K^-1(sup |d~|) (s = 0 if the observer has converged; e_dot = 0 with s != 0 is not an
equilibrium since there e_ddot = -K(s) + d~ != 0). On s = 0, e_dot = -sig^(1/alpha)(e / beta): e -> 0 in finite
time. The term 1/(alpha beta) sig^(2-alpha)(e_dot) has exponent 2 - alpha in (0, 1): bounded for bounded e_dot and
free of the 1/e_dot singularity of terminal sliding modes, so it is evaluated as is (sig(0) = 0).
Reading of the reaching term: the paper prints k_t2 |s_p,z|^alpha_p sign(e_dot_1,z) in (68) and
k_t4 |s_a|^alpha_a sign(s_a) in (69); we take sig^alpha(s) on both (sign(e_dot) in (68) is read as a typo for
sign(s): with sign(e_dot) s K(s) is not sign-definite). With exponent alpha > 1 reaching is exponential near s = 0
(k1 s dominates), not finite-time; the textbook fast-terminal reaching law uses an exponent in (0, 1).
``FiniteTimeDOController(cfg, reaching_power="inverse")`` uses sig^(1/alpha)(s) instead (finite-time reaching; same
proof with 1 + 1/alpha in place of 1 + alpha). Measured on the paper scenario the two differ a lot: the printed
exponent flies a mild start and tracks loosely; 1/alpha tracks much tighter once converged but its start-up is
violent (thrust saturated for ~4 s, attitude error > 2 rad, position error > 10 m). The default is the printed one.
Reading of (69): its "-1/(alpha_j J_j^-1) |e_dot|^(2-alpha_a)" and outer "-1/b_j [...]" are read as the standard
1/(alpha_a beta_a) sig^(2-alpha_a) term and tau = J (...), i.e. b_j = J_j^-1, with alpha_j = -K_j / J_j as stated
under (69); Theta_d's first and second derivatives, which (69) needs, come from the tracking differentiator (OURS,
``[ftdo] reference_differentiator_rad_s``), integrated exactly (exp(A dt), critically damped; stable for any dt).

Guards (as the cascade, docs/design.md §5): (38) keeps u_z + g >= min_vertical_accel; a non-finite demand is replaced by
hover thrust and zero torque and counted in ``internals.nonfinite_events``; the observer state is reset to the
measurement if it ever becomes non-finite.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..config import Config
from ..jit import njit
from .attitude import extract_attitude
from .bundles import FlatEntry, floats
from .envelope import Envelope
from .numerics import saturate, sig, wrap_angle
from .types import ControlOutput, Internals, Reference, VehicleState

__all__ = ["FiniteTimeDOController", "observer_step", "ntsm_law", "NtsmInputs", "NtsmGains",
           "reference_differentiator_step", "reference_differentiator_matrix"]


@njit
def _sign(x: float) -> float:
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@njit
def observer_step(z: np.ndarray, y: np.ndarray, b: np.ndarray, alpha: np.ndarray, k: np.ndarray,
                  dt: float, printed: bool = False) -> None:
    """(66)/(67): one explicit-Euler step of the Levant observer on every axis, in place.

    z: (3, n) rows [z1, z2, z3]; y: measured v or omega (n); b: applied acceleration input (n); alpha: the known
    linear drag coefficient (n); k: (3, n) rows [lambda1 L^(1/3), lambda2 L^(1/2), lambda3 L] (textbook) or
    lambda_k L^(1/3) (printed). ``printed``: the last line is -k3 |z3 - nu2|^1 sign(z3 - nu2), as printed.
    """
    for i in range(y.shape[0]):
        z1, z2, z3 = z[0, i], z[1, i], z[2, i]
        nu1 = -k[0, i] * sig(z1 - y[i], 2.0 / 3.0) + z2
        nu2 = -k[1, i] * sig(z2 - nu1, 0.5) + z3
        z[0, i] = z1 + dt * (nu1 + alpha[i] * y[i] + b[i])
        z[1, i] = z2 + dt * nu2
        if printed:
            z[2, i] = z3 - dt * k[2, i] * (z3 - nu2)
        else:
            z[2, i] = z3 - dt * k[2, i] * _sign(z3 - nu2)


class NtsmInputs(NamedTuple):
    """One loop's errors and feed-forward this step (per axis of the loop), passed at each call."""

    e: np.ndarray  # the tracking error (m or rad)
    e_dot: np.ndarray  # its rate (m/s or rad/s)
    feedforward: np.ndarray  # the reference's acceleration (m/s^2 or rad/s^2)
    rate: np.ndarray  # the measured v or omega, the input of the known drag term


class NtsmGains(NamedTuple):
    """One loop's law, (68) or (69) (Table 2, [ftdo]), per axis of the loop."""

    alpha_lin: tuple[float, ...]  # the known linear drag: -K_i / m (1/s) or -K_j / J_j (text under (69))
    a: float  # alpha_p / alpha_a, the power of the sliding surface, in (1, 2)
    beta: float  # beta_p / beta_a
    k1: float  # kt1 / kt3
    k2: float  # kt2 / kt4
    r: float  # the power of the reaching term k2 sig^r(s): alpha, or 1 / alpha (``reaching_power``)


@njit
def ntsm_law(z: np.ndarray, first_axis: int, s_out: np.ndarray, out: np.ndarray, x: NtsmInputs,
             g: NtsmGains) -> None:
    """(68)/(69) without the J factor, per axis j of x.e:

    s = e + beta sig^a(e_dot);
    out = feedforward - alpha_lin rate - z2 - 1/(a beta) sig^(2-a)(e_dot) - k1 s - k2 sig^r(s)  (r = a by default).
    z2 is row 1 of the observer state z at column first_axis + j; s goes to s_out.
    """
    e, e_dot, feedforward, rate = x
    alpha_lin, a, beta, k1, k2, r = g
    c = 1.0 / (a * beta)
    for j in range(e.shape[0]):
        s = e[j] + beta * sig(e_dot[j], a)
        s_out[j] = s
        out[j] = (feedforward[j] - alpha_lin[j] * rate[j] - z[1, first_axis + j] - c * sig(e_dot[j], 2.0 - a)
                  - k1 * s - k2 * sig(s, r))


_NTSM_LAW = FlatEntry(ntsm_law, per_call=("x",))


def reference_differentiator_matrix(w: float, dt: float) -> np.ndarray:
    """Exact transition matrix exp(A dt) of x1_dot = x2, x2_dot = -w^2 x1 - 2 w x2 (critically damped).

    (A + w I)^2 = 0, so exp(A t) = exp(-w t) (I + (A + w I) t).
    """
    e = math.exp(-w * dt)
    return np.array([[e * (1.0 + w * dt), e * dt], [-e * w * w * dt, e * (1.0 - w * dt)]])


@njit
def reference_differentiator_step(x1: np.ndarray, x2: np.ndarray, r: np.ndarray, w: float, phi: np.ndarray,
                                  acc_out: np.ndarray) -> None:
    """(69) reference: one exact step (r held over dt) of x1_dot = x2, x2_dot = w^2 (r - x1) - 2 w x2, in place.

    The psi reference is taken the short way round (r_psi - x1_psi wrapped). acc_out = x2_dot at the new state.
    """
    for j in range(x1.shape[0]):
        ref = r[j]
        if j == 2:
            ref = x1[j] + wrap_angle(r[j] - x1[j])
        d1 = x1[j] - ref
        d2 = x2[j]
        x1[j] = ref + phi[0, 0] * d1 + phi[0, 1] * d2
        x2[j] = phi[1, 0] * d1 + phi[1, 1] * d2
        acc_out[j] = w * w * (ref - x1[j]) - 2.0 * w * x2[j]


@njit
def thrust_acceleration(f: float, euler: np.ndarray, mass: float, g: float, out: np.ndarray) -> None:
    """u_p of (1) for the applied thrust f: f Xi(Theta) / m - g e_z (the observer's known input b, (66))."""
    phi, theta, psi = euler[0], euler[1], euler[2]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    a = f / mass
    out[0] = a * (cphi * sth * cpsi + sphi * spsi)
    out[1] = a * (cphi * sth * spsi - sphi * cpsi)
    out[2] = a * cphi * cth - g


class FiniteTimeDOController:
    """The finite-time disturbance-observer baseline (66)-(69), Table 2. Controller contract of ``types.py``."""

    name = "ft-do"

    def __init__(self, cfg: Config, dt_s: float | None = None, reaching_power: str = "alpha"):
        if reaching_power not in ("alpha", "inverse"):
            raise ValueError(f"reaching_power must be 'alpha' or 'inverse', got {reaching_power!r}")
        self.cfg = cfg
        self.dt_s = float(dt_s if dt_s is not None else cfg.scenario.dt_s)
        m, p = cfg.model, cfg.ftdo
        for a, label in ((p.alpha_p, "alpha_p"), (p.alpha_a, "alpha_a")):
            if not 1.0 < a < 2.0:
                raise ValueError(f"[ftdo] {label} must be in (1, 2) for the nonsingular sliding surface, got {a}")
        if not (p.beta_p > 0 and p.beta_a > 0 and p.L1 > 0 and p.L2 > 0 and p.reference_differentiator_rad_s > 0):
            raise ValueError("[ftdo] beta_p, beta_a, L1, L2 and reference_differentiator_rad_s must be > 0")
        # exponent of the reaching term k2 sig^r(s) of (68)/(69): the printed alpha, or 1/alpha (see module doc)
        self.reaching_power = reaching_power
        self.r_p = p.alpha_p if reaching_power == "alpha" else 1.0 / p.alpha_p
        self.r_a = p.alpha_a if reaching_power == "alpha" else 1.0 / p.alpha_a
        self.mass, self.gravity = m.mass_kg, m.gravity_m_s2
        self.J = np.array(m.inertia_kg_m2, dtype=float)
        self.thrust_max = m.thrust_max_N
        self.torque_max = np.array(m.torque_max_N_m, dtype=float)
        self.min_vertical = cfg.controller.min_vertical_accel_m_s2
        # alpha_i = -K_i / m, alpha_j = -K_j / J_j (text under (69))
        self.alpha = np.concatenate([-np.asarray(m.drag_position_K_N_s_m, float) / m.mass_kg,
                                     -np.asarray(m.drag_attitude_K_N_m_s, float) / self.J])
        self.alpha_p_lin = self.alpha[:3].copy()
        self.alpha_a_lin = self.alpha[3:].copy()
        self._law_p = _NTSM_LAW.bind(g=NtsmGains(floats(self.alpha_p_lin), float(p.alpha_p), float(p.beta_p),
                                                 float(p.kt1), float(p.kt2), float(self.r_p)))
        self._law_a = _NTSM_LAW.bind(g=NtsmGains(floats(self.alpha_a_lin), float(p.alpha_a), float(p.beta_a),
                                                 float(p.kt3), float(p.kt4), float(self.r_a)))
        # observer gains (66)/(67): rows lambda1 L^(1/3), lambda2 L^(1/2), lambda3 L (textbook) or lambda_k L^(1/3)
        # on every row (printed); columns x, y, z, phi, theta, psi
        self.printed_observer = cfg.readings.ftdo_observer == "printed"
        powers = (1.0 / 3.0,) * 3 if self.printed_observer else (1.0 / 3.0, 0.5, 1.0)
        k = np.zeros((3, 6))
        for cols, lams, L in ((slice(0, 3), (p.lambda1_p, p.lambda2_p, p.lambda3_p), p.L1),
                              (slice(3, 6), (p.lambda1_a, p.lambda2_a, p.lambda3_a), p.L2)):
            for row in range(3):
                k[row, cols] = lams[row] * L ** powers[row]
        self.observer_gains = k
        self.w = float(p.reference_differentiator_rad_s)
        self.phi_td = reference_differentiator_matrix(self.w, self.dt_s)
        self.envelope = Envelope(cfg.envelope, rho_dot_delta_u=cfg.readings.rho_dot_delta_u)
        # state and work arrays (no allocation on the hot path)
        self.z = np.zeros((3, 6))  # observer [z1; z2; z3] x [x, y, z, phi, theta, psi]
        self.x1 = np.zeros(3)  # filtered desired attitude
        self.x2 = np.zeros(3)  # its rate
        self.x2_dot = np.zeros(3)  # its acceleration
        self._y = np.zeros(6)  # measurement [v, omega]
        self._b = np.zeros(6)  # applied acceleration input [u_p, J^-1 sat(tau)]
        self._e = np.zeros(3)
        self._ed = np.zeros(3)
        self._s = np.zeros(3)
        self._u = np.zeros(3)
        self._theta_d = np.zeros(3)
        self._excess = np.zeros(4)
        self._acc = np.zeros(3)
        self.reset()

    def reset(self) -> None:
        self.envelope.reset()
        self.z[:] = 0.0
        self.x1[:] = 0.0
        self.x2[:] = 0.0
        self.x2_dot[:] = 0.0
        self.s_p = np.zeros(3)
        self.s_a = np.zeros(3)
        self.out = ControlOutput()
        self.steps = 0
        self._initialised = False
        self._t_prev: float | None = None
        self._dt = self._phi_dt = self.dt_s  # the step of this update (s), and the one phi_td was made for
        self.phi_td = reference_differentiator_matrix(self.w, self.dt_s)

    def take_over(self, t_s: float, state: VehicleState, ref: Reference, thrust_N: float) -> None:
        """Start as the Simplex safety controller (``simplex.py``; OURS): a :meth:`reset`; the observers then start
        at the measurement (z1 = y, z2 = z3 = 0) and the reference differentiator at the reference, on the first
        step, as at t = 0. Not bumpless: the first step is the law's own answer to the state (its disturbance
        estimate converges in finite time, (66)-(67))."""
        self.reset()

    def internals(self) -> Internals:
        """Every internal, current (this controller copies them on every step)."""
        return self.out.internals

    MAX_DT_S = 0.1  # a gap longer than this (a stalled link) is integrated as dt_s, not as one huge step

    def update(self, t_s: float, state: VehicleState, ref: Reference) -> ControlOutput:
        """One step, in the order of the module docstring. The step is the measured interval since the previous
        call (the first call, a gap of 0 or over ``MAX_DT_S``: ``dt_s``; within 1 ns of ``dt_s``: ``dt_s`` itself,
        so the paper's 1 kHz run is the fixed-step one bit for bit); the observers' coming step is taken to be the
        same (the stream's period)."""
        if self._t_prev is not None:
            gap = t_s - self._t_prev
            if 0.0 < gap <= self.MAX_DT_S:
                self._dt = self.dt_s if abs(gap - self.dt_s) < 1e-9 else gap
        self._t_prev = t_s
        if self._dt != self._phi_dt:
            self.phi_td = reference_differentiator_matrix(self.w, self._dt)
            self._phi_dt = self._dt
        self._observer_start(state)
        tau_f = self._trajectory_loop(t_s, state, ref)
        tau_f = self._attitude_loop(t_s, state, tau_f)
        self._saturate(tau_f)
        self._observe(state)
        self.steps += 1
        return self.out

    def _observer_start(self, state: VehicleState) -> None:
        """The measurement y = [v, omega]; (66)/(67) initial state z1 = y, z2 = z3 = 0 at the first step."""
        z, y = self.z, self._y
        y[:3] = state.velocity_m_s
        y[3:] = state.euler_rate_rad_s
        if not self._initialised:
            z[0] = y
            z[1:] = 0.0
        elif not math.isfinite(z.sum()):  # cannot happen for finite y, b; never let it poison the loop
            self.out.internals.nonfinite_events += 1
            z[0] = y
            z[1:] = 0.0

    def _trajectory_loop(self, t_s: float, state: VehicleState, ref: Reference) -> float:
        """(68), then (38): the thrust demand tau_f, and Theta_d into ``out.desired_euler_rad``."""
        out, ins, e, ed, u = self.out, self.out.internals, self._e, self._ed, self._u
        np.subtract(state.position_m, ref.position_m, out=e)
        np.subtract(state.velocity_m_s, ref.velocity_m_s, out=ed)
        self.envelope.evaluate(t_s, e, 0)  # APPF (18)-(25): monitor only
        ins.position_error_m[:] = e
        ins.velocity_error_m_s[:] = ed
        ins.virtual_velocity_m_s[:] = ref.velocity_m_s
        law = self._law_p  # (68); the arrays of NtsmInputs, in its field order
        law.call(self.z, 0, self.s_p, u, e, ed, ref.acceleration_m_s2, state.velocity_m_s, *law.args)
        theta_d = self._theta_d
        tau_f = extract_attitude(u, ref.yaw_rad, self.mass, self.gravity, self.min_vertical, theta_d)
        out.desired_euler_rad[:] = theta_d
        return tau_f

    def _attitude_loop(self, t_s: float, state: VehicleState, tau_f: float) -> float:
        """(69): tau into ``out.torque_demand_N_m``. A non-finite demand becomes hover thrust and zero torque
        (counted); returns the thrust demand."""
        out, ins, e, ed, u = self.out, self.out.internals, self._e, self._ed, self._u
        if not self._initialised:
            self.x1[:] = self._theta_d
            self.x2[:] = 0.0
            self.x2_dot[:] = 0.0
            self._initialised = True
        else:
            reference_differentiator_step(self.x1, self.x2, self._theta_d, self.w, self.phi_td, self.x2_dot)
        np.subtract(state.euler_rad, self.x1, out=e)
        e[2] = wrap_angle(e[2])
        np.subtract(state.euler_rate_rad_s, self.x2, out=ed)
        self.envelope.evaluate(t_s, e, 3)  # APPF (18)-(25): monitor only
        ins.attitude_error_rad[:] = e
        ins.rate_error_rad_s[:] = ed
        law = self._law_a  # (69)
        law.call(self.z, 3, self.s_a, u, e, ed, self.x2_dot, state.euler_rate_rad_s, *law.args)
        tau = out.torque_demand_N_m
        np.multiply(self.J, u, out=tau)
        # ---- never emit NaN/inf: fall back to hover thrust and zero torque, and count it
        if not (math.isfinite(tau_f) and math.isfinite(tau[0]) and math.isfinite(tau[1])
                and math.isfinite(tau[2])):
            ins.nonfinite_events += 1
            tau_f = self.mass * self.gravity
            tau[:] = 0.0
        return tau_f

    def _saturate(self, tau_f: float) -> None:
        """Saturation (4); the APPF auxiliary (19) sees the same excess as in the cascade. Then the outputs and
        the telemetry internals (d_hat is the z2 the laws above used)."""
        out, ins, env, tau = self.out, self.out.internals, self.envelope, self.out.torque_demand_N_m
        out.thrust_demand_N = tau_f
        out.thrust_N = saturate(tau_f, self.thrust_max)
        np.clip(tau, -self.torque_max, self.torque_max, out=out.torque_N_m)
        exc = self._excess
        exc[0] = tau_f - out.thrust_N
        np.subtract(tau, out.torque_N_m, out=exc[1:])
        np.not_equal(exc, 0.0, out=out.saturated)
        env.advance(exc, self._dt)
        out.euler_rate_command_rad_s[:] = self.x2
        ins.desired_euler_filtered_rad[:] = self.x1
        ins.rho[:] = env.rho
        ins.eps[:] = env.eps
        ins.delta_u[:] = env.delta_u
        ins.d_hat[:] = self.z[1]
        ins.violations[:] = env.violations

    def _observe(self, state: VehicleState) -> None:
        """(66)/(67): z(k) -> z(k+1) with y(k) and the input applied over the coming step."""
        out, b = self.out, self._b
        thrust_acceleration(out.thrust_N, state.euler_rad, self.mass, self.gravity, self._acc)
        b[:3] = self._acc
        np.divide(out.torque_N_m, self.J, out=b[3:])
        observer_step(self.z, self._y, b, self.alpha, self.observer_gains, self._dt, self.printed_observer)
