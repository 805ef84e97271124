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
whose derivative the filter supplies; psi errors are wrapped to [-pi, pi).
"""

from __future__ import annotations

import math

import numpy as np

from ..config import Config
from ..jit import njit
from .attitude import extract_attitude
from .command_filter import CommandFilter, bank_step
from .envelope import Envelope, advance_auxiliary, evaluate_axes
from .numerics import saturate, sig, wrap_angle
from .ssnn import SelfStructuringNetwork, network_update
from .types import ControlOutput, Internals, Reference, VehicleState

__all__ = ["SSNNAPPC", "cascade_step", "virtual_control", "control_law"]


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


# rows of the packed gain array (8 x 3): k_p1..k_p4, k_a1..k_a4 of Table 1
G_KP1, G_KP2, G_KP3, G_KP4, G_KA1, G_KA2, G_KA3, G_KA4 = range(8)
# entries of the scalar vector ``sc``
S_Q1, S_Q2, S_Q3, S_Q4, S_MINVERT, S_MASS, S_G, S_CLAMP, S_KS1, S_KS2, S_QM, S_QN = range(12)


@njit
def cascade_step(t: float, dt: float, step: int, pos: np.ndarray, vel: np.ndarray, eul: np.ndarray,
                 rate: np.ndarray, p_d: np.ndarray, v_d: np.ndarray, psi_d: float,
                 gains: np.ndarray, sc: np.ndarray, J: np.ndarray, limits: np.ndarray,
                 env_p: np.ndarray, env_cap: np.ndarray, delta_u: np.ndarray, delta_u_dot: np.ndarray,
                 rho: np.ndarray, eps: np.ndarray, r: np.ndarray, lam: np.ndarray, violations: np.ndarray,
                 fs_p: np.ndarray, fp_p: np.ndarray, fs_ref: np.ndarray, fp_ref: np.ndarray,
                 fs_a: np.ndarray, fp_a: np.ndarray,
                 c_p, b_p, W_p, I_p, h_p, mu_p, dh_p, rb_p, cnt_p, n_p, g_p, k56_p, ss_p,
                 c_a, b_a, W_a, I_a, h_a, mu_a, dh_a, rb_a, cnt_a, n_a, g_a, k56_a, ss_a,
                 e_pos: np.ndarray, e_vel: np.ndarray, e_att: np.ndarray, e_rate: np.ndarray,
                 z_p: np.ndarray, theta_d: np.ndarray, torque_demand: np.ndarray, torque: np.ndarray,
                 scalars_out: np.ndarray, saturated: np.ndarray, excess: np.ndarray) -> None:
    """One SSNN-APPC step, in the order of the module docstring. All state is updated in place.

    scalars_out = [thrust demand tau_f, saturated thrust, non-finite flag]. Used by :class:`SSNNAPPC`.
    A non-finite input leaves every state untouched and returns hover thrust with zero torque (flagged).
    """
    q1, q2, q3, q4 = sc[S_Q1], sc[S_Q2], sc[S_Q3], sc[S_Q4]
    # ---- a non-finite measurement must not reach (and poison) the adaptive state: hold everything, emit hover
    finite = math.isfinite(psi_d)
    for i in range(3):
        finite = finite and math.isfinite(pos[i]) and math.isfinite(vel[i]) and math.isfinite(eul[i]) \
            and math.isfinite(rate[i]) and math.isfinite(p_d[i]) and math.isfinite(v_d[i])
    if not finite:
        scalars_out[2] = 1.0
        scalars_out[0] = sc[S_MASS] * sc[S_G]
        scalars_out[1] = saturate(scalars_out[0], limits[0])
        for i in range(3):
            torque_demand[i] = 0.0
            torque[i] = 0.0
        for c in range(4):
            saturated[c] = False
        return
    Z = np.empty(6)
    u = np.empty(3)
    z_a = np.empty(3)

    # ---- position loop: (17), (18)-(25), (26), (27), (47)
    for i in range(3):
        e_pos[i] = pos[i] - p_d[i]
    evaluate_axes(t, e_pos, 0, delta_u, delta_u_dot, env_p, sc[S_CLAMP], rho, eps, r, lam, violations)
    virtual_control(v_d, e_pos, eps, r, lam, 0, gains[G_KP1], gains[G_KP2], q1, q2, z_p)
    bank_step(z_p, fs_p, fp_p, sc[S_QM], sc[S_QN], dt)
    for i in range(3):
        e_vel[i] = vel[i] - fs_p[0, i]
        Z[i] = e_pos[i]
        Z[3 + i] = e_vel[i]
    network_update(Z, e_vel, c_p, b_p, W_p, I_p, h_p, mu_p, dh_p, rb_p, cnt_p, n_p, g_p, k56_p, ss_p, step, dt)
    control_law(fs_p[1], eps, r, 0, dh_p, rb_p, e_vel, gains[G_KP3], gains[G_KP4], q3, q4, u)

    # ---- attitude extraction (38)
    tau_f = extract_attitude(u, psi_d, sc[S_MASS], sc[S_G], sc[S_MINVERT], theta_d)

    # ---- attitude loop: (40), (41), (27), (47)
    bank_step(theta_d, fs_ref, fp_ref, sc[S_QM], sc[S_QN], dt)
    for i in range(3):
        e_att[i] = eul[i] - fs_ref[0, i]
    e_att[2] = wrap_angle(e_att[2])
    evaluate_axes(t, e_att, 3, delta_u, delta_u_dot, env_p, sc[S_CLAMP], rho, eps, r, lam, violations)
    virtual_control(fs_ref[1], e_att, eps, r, lam, 3, gains[G_KA1], gains[G_KA2], q1, q2, z_a)
    bank_step(z_a, fs_a, fp_a, sc[S_QM], sc[S_QN], dt)
    for i in range(3):
        e_rate[i] = rate[i] - fs_a[0, i]
        Z[i] = e_att[i]
        Z[3 + i] = e_rate[i]
    network_update(Z, e_rate, c_a, b_a, W_a, I_a, h_a, mu_a, dh_a, rb_a, cnt_a, n_a, g_a, k56_a, ss_a, step, dt)
    control_law(fs_a[1], eps, r, 3, dh_a, rb_a, e_rate, gains[G_KA3], gains[G_KA4], q3, q4, u)
    for i in range(3):
        torque_demand[i] = J[i] * u[i]

    # ---- never emit NaN/inf: fall back to hover thrust and zero torque, and flag it
    scalars_out[2] = 0.0
    if not (math.isfinite(tau_f) and math.isfinite(torque_demand[0]) and math.isfinite(torque_demand[1])
            and math.isfinite(torque_demand[2])):
        scalars_out[2] = 1.0
        tau_f = sc[S_MASS] * sc[S_G]
        for i in range(3):
            torque_demand[i] = 0.0

    # ---- saturation (4) and its auxiliary (19)
    scalars_out[0] = tau_f
    f_sat = saturate(tau_f, limits[0])
    scalars_out[1] = f_sat
    excess[0] = tau_f - f_sat
    for i in range(3):
        torque[i] = saturate(torque_demand[i], limits[1 + i])
        excess[1 + i] = torque_demand[i] - torque[i]
    for c in range(4):
        saturated[c] = excess[c] != 0.0
    advance_auxiliary(delta_u, delta_u_dot, excess, sc[S_KS1], sc[S_KS2], env_cap, dt)


class SSNNAPPC:
    """SSNN-APPC (``network="ssnn"``) and its ablations: ``"rbf"`` (fixed 21-neuron RBF), ``"none"`` (no NN).

    Controller contract (``types.py``): ``update(t_s, state, ref) -> ControlOutput``, one call per ``dt_s``.
    The parts (``envelope``, ``filter_p``, ``filter_ref``, ``filter_a``, ``nn_p``, ``nn_a``) own their state; one
    compiled call, :func:`cascade_step`, advances them all (that is what makes the 25 us step target reachable).
    The returned :class:`ControlOutput` is the same object every step; its internals are views of the parts' state.
    """

    NAMES = {"ssnn": "ssnn-appc", "rbf": "rbf", "none": "none"}

    def __init__(self, cfg: Config, network: str = "ssnn", dt_s: float | None = None):
        if network not in self.NAMES:
            raise ValueError(f"unknown network {network!r}; expected one of {sorted(self.NAMES)}")
        self.cfg = cfg
        self.name = self.NAMES[network]
        self.network = network
        self.dt_s = float(dt_s if dt_s is not None else cfg.scenario.dt_s)
        m, f, g, nn, ev = cfg.model, cfg.filter, cfg.controller, cfg.ssnn, cfg.envelope
        self.envelope = Envelope(ev)
        self.filter_p = CommandFilter(f.time_constant_s[:3], f.p1[:3], f.p2[:3], f.q_m, f.q_n, f.sigma[:3],
                                      f.eta0[:3])
        self.filter_a = CommandFilter(f.time_constant_s[3:], f.p1[3:], f.p2[3:], f.q_m, f.q_n, f.sigma[3:],
                                      f.eta0[3:])
        self.filter_ref = CommandFilter(f.attitude_reference_time_constant_s, f.p1[3:], f.p2[3:], f.q_m, f.q_n,
                                        f.sigma[3:], f.eta0[3:])
        self.nn_p = SelfStructuringNetwork(nn, 6, 3, nn.kw1, nn.kw2, nn.kmu1, nn.upsilon1, nn.kp5, nn.kp6, network)
        self.nn_a = SelfStructuringNetwork(nn, 6, 3, nn.kw3, nn.kw4, nn.kmu2, nn.upsilon2, nn.ka5, nn.ka6, network)
        self.gains = np.vstack([g.kp1, g.kp2, g.kp3, g.kp4, g.ka1, g.ka2, g.ka3, g.ka4])
        self.scalars = np.array([g.q1, g.q2, g.q3, g.q4, g.min_vertical_accel_m_s2, m.mass_kg, m.gravity_m_s2,
                                 ev.clamp_fraction, ev.ks1, ev.ks2, f.q_m, f.q_n])
        self.J = np.array(m.inertia_kg_m2, dtype=float)
        self.limits = np.array([m.thrust_max_N, *m.torque_max_N_m], dtype=float)
        self._scalars_out = np.zeros(3)
        self._excess = np.zeros(4)
        self.out = ControlOutput()
        self.reset()

    def reset(self) -> None:
        self.envelope.reset()
        for flt in (self.filter_p, self.filter_a, self.filter_ref):
            flt.reset()
        self.nn_p.reset()
        self.nn_a.reset()
        self.steps = 0
        self._t_prev = None
        out = self.out = ControlOutput()
        ins, env = out.internals, self.envelope
        # internals are views of the parts' state: nothing is copied on the hot path
        ins.rho, ins.eps, ins.delta_u, ins.violations = env.rho, env.eps, env.delta_u, env.violations
        ins.desired_euler_filtered_rad = self.filter_ref.zhat
        out.euler_rate_command_rad_s = self.filter_a.zhat
        ins.neurons[:] = (self.nn_p.n, self.nn_a.n)
        self._args = (
            self.gains, self.scalars, self.J, self.limits,
            env.params, env.cap, env.delta_u, env.delta_u_dot, env.rho, env.eps, env.r, env.lam, env.violations,
            self.filter_p.state, self.filter_p.params, self.filter_ref.state, self.filter_ref.params,
            self.filter_a.state, self.filter_a.params,
            *self.nn_p.kernel_args(), *self.nn_a.kernel_args(),
            ins.position_error_m, ins.velocity_error_m_s, ins.attitude_error_rad, ins.rate_error_rad_s,
            ins.virtual_velocity_m_s, out.desired_euler_rad, out.torque_demand_N_m, out.torque_N_m,
            self._scalars_out, out.saturated, self._excess,
        )

    MAX_DT_S = 0.1  # a gap longer than this (a stalled link) is integrated as dt_s, not as one huge step

    def update(self, t_s: float, state: VehicleState, ref: Reference) -> ControlOutput:
        """One step. The integration step is the time since the previous call (so a MAVLink loop with jittery
        or dropped state messages integrates the time that really passed); the first call uses ``dt_s``."""
        out = self.out
        dt = self.dt_s
        if self._t_prev is not None:
            gap = t_s - self._t_prev
            if 0.0 < gap <= self.MAX_DT_S:
                dt = gap
        self._t_prev = t_s
        cascade_step(t_s, dt, self.steps, state.position_m, state.velocity_m_s, state.euler_rad,
                     state.euler_rate_rad_s, ref.position_m, ref.velocity_m_s, ref.yaw_rad, *self._args)
        self.steps += 1
        so = self._scalars_out
        out.thrust_demand_N = so[0]
        out.thrust_N = so[1]
        ins = out.internals
        if so[2]:
            ins.nonfinite_events += 1
        nrn = ins.neurons
        nrn[0] = self.nn_p.n_arr[0]
        nrn[1] = self.nn_a.n_arr[0]
        return out

    def internals(self) -> Internals:
        """Every internal, current: the values that are not views of the parts' state (filter errors, eta_hat, NN
        state) are copied into ``out.internals`` now. Cheap but not free (~2 us): the run logger and telemetry call
        it when they sample, not every step."""
        ins = self.out.internals
        ins.filter_error[:3] = self.filter_p.xi
        ins.filter_error[3:] = self.filter_a.xi
        ins.eta_hat[:3] = self.filter_p.eta_hat
        ins.eta_hat[3:] = self.filter_a.eta_hat
        ins.d_hat[:3] = self.nn_p.d_hat
        ins.d_hat[3:] = self.nn_a.d_hat
        ins.mu_hat[:3] = self.nn_p.mu_hat
        ins.mu_hat[3:] = self.nn_a.mu_hat
        ins.neurons[:] = (self.nn_p.n, self.nn_a.n)
        ins.splits[:] = (self.nn_p.counts[0], self.nn_a.counts[0])
        ins.prunes[:] = (self.nn_p.counts[1], self.nn_a.counts[1])
        ins.weight_norm[:] = (self.nn_p.weight_norm, self.nn_a.weight_norm)
        return ins
