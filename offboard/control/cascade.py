"""The SSNN-APPC cascade: fixed-time backstepping with APPF, command filters and SSNN compensation.

One ``update`` is, in order (paper equation numbers):

Position loop
    e_p1 = p - p_d                                                                    (17)
    rho_p, eps_p, r_p, lambda_p from the APPF                                          (18)-(25)
    z_p = dp_d/dt - e_p1 - lambda_p e_p1 - k_p1 r_p^-1 sig^q1(eps_p) - k_p2 r_p^-1 sig^q2(eps_p)     (26)
    hat z_p, d hat z_p/dt = command filter(z_p)                                       (27)-(29)
    e_p2 = v - hat z_p                                                                (17)
    u_p = d hat z_p/dt - r_p eps_p - hat W_p^T h(Z_p) - hat mu_p tanh(e_p2/U1)
          - k_p3 sig^q3(e_p2) - k_p4 sig^q4(e_p2),   Z_p = [e_p1, e_p2]                 (47), (45)
Attitude extraction
    tau_f, phi_d, theta_d from u_p and psi_d                                          (37)-(38)
Attitude loop
    hat Theta_d, d hat Theta_d/dt = command filter(Theta_d)                           (27), (40)
    e_a1 = Theta - hat Theta_d                                                        (40)
    z_a = d hat Theta_d/dt - e_a1 - lambda_a e_a1 - k_a1 r_a^-1 sig^q1(eps_a) - k_a2 r_a^-1 sig^q2(eps_a)  (41)
    hat z_a, d hat z_a/dt = command filter(z_a)                                       (27)-(29)
    e_a2 = omega - hat z_a
    tau_omega = J (d hat z_a/dt - r_a eps_a - hat W_a^T h(Z_a) - hat mu_a tanh(e_a2/U2)
                   - k_a3 sig^q3(e_a2) - k_a4 sig^q4(e_a2)),  Z_a = [e_a1, e_a2]       (47)
Saturation
    sat(tau) by (4); delta_u advanced by (19) with the excess tau - sat(tau)

Readings (DESIGN 5): (26) is read with the same "- e - lambda e" pair as (41) (e_{p,1} is a diagonal matrix times
lambda in the text); (41)'s fractional powers act on eps_a; e_2 is measured against the *filtered* virtual control,
whose derivative the filter supplies; psi errors are wrapped to (-pi, pi].
"""

from __future__ import annotations

import math

import numpy as np

from ..config import Config
from ..jit import njit
from ..plant import saturate
from .command_filter import CommandFilter
from .envelope import Envelope
from .powers import sig
from .ssnn import SelfStructuringNetwork
from .types import ControlOutput, Reference, VehicleState

__all__ = ["SSNNAPPC", "virtual_control", "control_law", "extract_attitude", "wrap_angle"]


@njit
def wrap_angle(a: float) -> float:
    """Wrap to (-pi, pi]."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@njit
def virtual_control(ref_rate: np.ndarray, e: np.ndarray, eps: np.ndarray, r: np.ndarray, lam: np.ndarray,
                    first_axis: int, k1: np.ndarray, k2: np.ndarray, q1: float, q2: float, out: np.ndarray) -> None:
    """(26) / (41): z = ref_rate - e - lambda e - k1 r^-1 sig^q1(eps) - k2 r^-1 sig^q2(eps)."""
    for j in range(e.shape[0]):
        i = first_axis + j
        inv_r = 1.0 / r[i]
        out[j] = (ref_rate[j] - e[j] - lam[i] * e[j] - k1[j] * inv_r * sig(eps[i], q1)
                  - k2[j] * inv_r * sig(eps[i], q2))


@njit
def control_law(zhat_dot: np.ndarray, eps: np.ndarray, r: np.ndarray, first_axis: int, d_hat: np.ndarray,
                robust: np.ndarray, e2: np.ndarray, k3: np.ndarray, k4: np.ndarray, q3: float, q4: float,
                out: np.ndarray) -> None:
    """(47) without the J factor: d hat z/dt - r eps - hat D - hat mu tanh(e2/U) - k3 sig^q3(e2) - k4 sig^q4(e2)."""
    for j in range(e2.shape[0]):
        i = first_axis + j
        out[j] = (zhat_dot[j] - r[i] * eps[i] - d_hat[j] - robust[j] - k3[j] * sig(e2[j], q3)
                  - k4[j] * sig(e2[j], q4))


@njit
def extract_attitude(u: np.ndarray, psi_d: float, mass: float, g: float, min_vertical: float, out: np.ndarray):
    """(38): thrust and desired roll/pitch from the desired acceleration u_p = (37).

    Guards (DESIGN 5): u_z + g is kept >= min_vertical > 0; the arcsin argument is clamped to [-1, 1].
    Writes [phi_d, theta_d, psi_d] into out and returns tau_f.
    """
    ux, uy = u[0], u[1]
    uzg = u[2] + g
    if not uzg >= min_vertical:  # also catches NaN
        uzg = min_vertical
    tau_f = mass * math.sqrt(ux * ux + uy * uy + uzg * uzg)
    s, c = math.sin(psi_d), math.cos(psi_d)
    arg = (ux * s - uy * c) * mass / tau_f
    if arg > 1.0:
        arg = 1.0
    elif arg < -1.0:
        arg = -1.0
    out[0] = math.asin(arg)
    out[1] = math.atan2(ux * c + uy * s, uzg)
    out[2] = psi_d
    return tau_f


class SSNNAPPC:
    """SSNN-APPC (``network="ssnn"``) and its ablations: ``"rbf"`` (fixed 21-neuron RBF), ``"none"`` (no NN).

    Controller contract (``types.py``): ``update(t_s, state, ref) -> ControlOutput``, one call per ``dt_s``.
    """

    NAMES = {"ssnn": "ssnn-appc", "rbf": "rbf", "none": "none"}

    def __init__(self, cfg: Config, network: str = "ssnn", dt_s: float | None = None):
        if network not in self.NAMES:
            raise ValueError(f"unknown network {network!r}; expected one of {sorted(self.NAMES)}")
        self.cfg = cfg
        self.name = self.NAMES[network]
        self.network = network
        self.dt_s = float(dt_s if dt_s is not None else cfg.scenario.dt_s)
        m, f, g, nn = cfg.model, cfg.filter, cfg.controller, cfg.ssnn
        self.mass, self.gravity = m.mass_kg, m.gravity_m_s2
        self.J = np.array(m.inertia_kg_m2, dtype=float)
        self.thrust_max = m.thrust_max_N
        self.torque_max = np.array(m.torque_max_N_m, dtype=float)
        self.envelope = Envelope(cfg.envelope)
        self.filter_p = CommandFilter(f.time_constant_s[:3], f.p1[:3], f.p2[:3], f.q_m, f.q_n, f.sigma[:3],
                                      f.eta0[:3])
        self.filter_a = CommandFilter(f.time_constant_s[3:], f.p1[3:], f.p2[3:], f.q_m, f.q_n, f.sigma[3:],
                                      f.eta0[3:])
        self.filter_ref = CommandFilter(f.attitude_reference_time_constant_s, f.p1[3:], f.p2[3:], f.q_m, f.q_n,
                                        f.sigma[3:], f.eta0[3:])
        self.nn_p = SelfStructuringNetwork(nn, 6, 3, nn.kw1, nn.kw2, nn.kmu1, nn.upsilon1, nn.kp5, nn.kp6, network)
        self.nn_a = SelfStructuringNetwork(nn, 6, 3, nn.kw3, nn.kw4, nn.kmu2, nn.upsilon2, nn.ka5, nn.ka6, network)
        self.gains = tuple(np.array(a, dtype=float) for a in (g.kp1, g.kp2, g.kp3, g.kp4, g.ka1, g.ka2, g.ka3,
                                                                 g.ka4))
        self.out = ControlOutput()
        # work arrays (no allocation on the hot path)
        self._e = np.zeros(3)
        self._z = np.zeros(3)
        self._e2 = np.zeros(3)
        self._Z = np.zeros(6)
        self._u = np.zeros(3)
        self._theta_d = np.zeros(3)
        self._excess = np.zeros(4)
        self.reset()

    def reset(self) -> None:
        self.envelope.reset()
        for flt in (self.filter_p, self.filter_a, self.filter_ref):
            flt.reset()
        self.nn_p.reset()
        self.nn_a.reset()
        self.out = ControlOutput()
        self.saturation_counts = np.zeros(4, dtype=np.int64)
        self.steps = 0

    def update(self, t_s: float, state: VehicleState, ref: Reference) -> ControlOutput:
        g, dt, out, ins, env = self.cfg.controller, self.dt_s, self.out, self.out.internals, self.envelope
        kp1, kp2, kp3, kp4, ka1, ka2, ka3, ka4 = self.gains
        e, z, e2, Z, u = self._e, self._z, self._e2, self._Z, self._u

        # ---- position loop: (17), (18)-(25), (26), (27), (47)
        np.subtract(state.position_m, ref.position_m, out=e)
        env.evaluate(t_s, e, 0)
        virtual_control(ref.velocity_m_s, e, env.eps, env.r, env.lam, 0, kp1, kp2, g.q1, g.q2, z)
        ins.virtual_velocity_m_s[:] = z
        zhat_p, zhat_p_dot = self.filter_p.step(z, dt)
        np.subtract(state.velocity_m_s, zhat_p, out=e2)
        Z[:3] = e
        Z[3:] = e2
        ins.position_error_m[:] = e
        ins.velocity_error_m_s[:] = e2
        d_p = self.nn_p.step(Z, e2, dt)
        control_law(zhat_p_dot, env.eps, env.r, 0, d_p, self.nn_p.robust, e2, kp3, kp4, g.q3, g.q4, u)

        # ---- attitude extraction (38)
        theta_d = self._theta_d
        tau_f = extract_attitude(u, ref.yaw_rad, self.mass, self.gravity, g.min_vertical_accel_m_s2, theta_d)
        out.desired_euler_rad[:] = theta_d

        # ---- attitude loop: (40), (41), (27), (47)
        that_d, that_d_dot = self.filter_ref.step(theta_d, dt)
        np.subtract(state.euler_rad, that_d, out=e)
        e[2] = wrap_angle(e[2])
        env.evaluate(t_s, e, 3)
        virtual_control(that_d_dot, e, env.eps, env.r, env.lam, 3, ka1, ka2, g.q1, g.q2, z)
        zhat_a, zhat_a_dot = self.filter_a.step(z, dt)
        np.subtract(state.euler_rate_rad_s, zhat_a, out=e2)
        Z[:3] = e
        Z[3:] = e2
        ins.attitude_error_rad[:] = e
        ins.rate_error_rad_s[:] = e2
        d_a = self.nn_a.step(Z, e2, dt)
        control_law(zhat_a_dot, env.eps, env.r, 3, d_a, self.nn_a.robust, e2, ka3, ka4, g.q3, g.q4, u)
        tau = out.torque_demand_N_m
        np.multiply(self.J, u, out=tau)

        # ---- never emit NaN/inf: fall back to hover thrust and zero torque, and count it
        if not (math.isfinite(tau_f) and math.isfinite(tau[0]) and math.isfinite(tau[1])
                and math.isfinite(tau[2])):
            ins.nonfinite_events += 1
            tau_f = self.mass * self.gravity
            tau[:] = 0.0

        # ---- saturation (4) and its auxiliary (19)
        out.thrust_demand_N = tau_f
        out.thrust_N = saturate(tau_f, self.thrust_max)
        np.clip(tau, -self.torque_max, self.torque_max, out=out.torque_N_m)
        exc = self._excess
        exc[0] = tau_f - out.thrust_N
        np.subtract(tau, out.torque_N_m, out=exc[1:])
        np.not_equal(exc, 0.0, out=out.saturated)
        self.saturation_counts += out.saturated
        env.advance(exc, dt)

        # ---- outputs and telemetry internals
        out.euler_rate_command_rad_s[:] = zhat_a
        ins.desired_euler_filtered_rad[:] = that_d
        ins.rho[:] = env.rho
        ins.eps[:] = env.eps
        ins.delta_u[:] = env.delta_u
        ins.filter_error[:3] = self.filter_p.xi
        ins.filter_error[3:] = self.filter_a.xi
        ins.eta_hat[:3] = self.filter_p.eta_hat
        ins.eta_hat[3:] = self.filter_a.eta_hat
        ins.d_hat[:3] = d_p
        ins.d_hat[3:] = d_a
        ins.mu_hat[:3] = self.nn_p.mu_hat
        ins.mu_hat[3:] = self.nn_a.mu_hat
        ins.neurons[0], ins.neurons[1] = self.nn_p.n, self.nn_a.n
        ins.splits[0], ins.splits[1] = self.nn_p.counts[0], self.nn_a.counts[0]
        ins.prunes[0], ins.prunes[1] = self.nn_p.counts[1], self.nn_a.counts[1]
        ins.violations[:] = env.violations
        self.steps += 1
        return out
