"""The SSNN-APPC cascade: fixed-time backstepping with APPF, command filters and SSNN compensation.

One ``update`` is, in order (paper equation numbers):

Position loop
    e_p1 = p - p_d                                                                    (17)
    rho_p, eps_p, r_p, lambda_p from the APPF                                          (18)-(25)
    (OURS, [envelope] contain_ratio > 0: an axis near its envelope widened first; envelope.py "Containment")
    z_p = dp_d/dt - e_p1 - lambda_p e_p1 - k_p1 r_p^-1 sig^q1(eps_p) - k_p2 r_p^-1 sig^q2(eps_p)     (26)
    hat z_p, d hat z_p/dt = command filter(z_p)                                       (27)-(29)
    e_p2 = v - hat z_p                                                                (17)
    u_p = d hat z_p/dt - r_p eps_p - hat W_p^T h(Z_p) - hat mu_p tanh(e_p2/U1)
          - k_p3 sig^q3(e_p2) - k_p4 sig^q4(e_p2),   Z_p = [e_p1, e_p2]                 (47), (45)
Attitude extraction
    tau_f, phi_d, theta_d from u_p and psi_d                                          (37)-(38)
    (OURS, [controller] saturation_allocation "px4": a vector beyond thrust_max allocated as PX4 does; limits.py)
Attitude loop
    hat Theta_d, d hat Theta_d/dt = command filter(Theta_d)                           (27), (40)
    e_a1 = Theta - hat Theta_d; rho_a, eps_a, r_a, lambda_a (and containment)         (40), (18)-(25)
    z_a = d hat Theta_d/dt - e_a1 - lambda_a e_a1 - k_a1 r_a^-1 sig^q1(eps_a) - k_a2 r_a^-1 sig^q2(eps_a)  (41)
    hat z_a, d hat z_a/dt = command filter(z_a)                                       (27)-(29)
    e_a2 = omega - hat z_a
    tau_omega = J (d hat z_a/dt - r_a eps_a - hat W_a^T h(Z_a) - hat mu_a tanh(e_a2/U2)
                   - k_a3 sig^q3(e_a2) - k_a4 sig^q4(e_a2)),  Z_a = [e_a1, e_a2]       (47)
Saturation
    sat(tau) by (4); delta_u advanced by (19) with the excess tau - sat(tau)
    (OURS, [envelope] saturated_floor_m > 0: the position floors held while roll/pitch torque stays saturated)

Readings (docs/design.md §5): (26) is read with the same "- e - lambda e" pair as (41) (e_{p,1} is a diagonal matrix times
lambda in the text); (41)'s fractional powers act on eps_a; e_2 is measured against the *filtered* virtual control,
whose derivative the filter supplies; psi errors are wrapped to [-pi, pi).
Switches ([readings]): ``minus_e_term = false`` drops the "- e" of (26) and (41) (keeping "- lambda e"), and
``rho_dot_delta_u = false`` drops the delta_u term of rho_dot (envelope.py); both default to the readings above.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..config import Config
from ..jit import njit
from .accel_observer import AccelerationObserver
from .attitude import extract_attitude
from .bundles import FlatEntry, carve, floats
from .command_filter import CommandFilter, FilterParams, FilterState, bank_step
from .limits import SetpointLimits, allocate_saturated, limit_force
from .envelope import (Envelope, EnvelopeParams, EnvelopeState, advance_auxiliary, evaluate_contained,
                       hold_position_floors)
from .numerics import finite_inputs, saturate, sig, sig_linear_zone, wrap_angle
from .ssnn import NetworkArrays, NetworkGains, NetworkStructure, SelfStructuringNetwork, network_update
from .types import ControlOutput, Internals, Reference, VehicleState

__all__ = ["SSNNAPPC", "CascadeParams", "CascadeOutputs", "CascadeInputs", "CascadeState", "CascadeParts", "LoopGains",
           "cascade_step", "virtual_control", "control_law"]

# OURS: a thrust excess below this fraction of (1 N + the demand) is not a saturation. With the [setpoint] limits on,
# the thrust's demand and the thrust come by different arithmetic (the limited force vector, then (38)), so an
# untouched demand differs from its thrust by rounding (~1e-16 of it). This is 1e7 times that rounding, and 5e4
# times below 1 mN of a 20 N thrust. (19) is given the excess as it is either way.
SATURATION_ROUNDING = 1e-9


class LoopGains(NamedTuple):
    """The gains of one virtual control (26) / (41) or one control law (47), per axis of its loop ([controller])."""

    k_a: tuple[float, ...]  # k_1 of (26) / (41), k_3 of (47), per axis (3)
    k_b: tuple[float, ...]  # k_2 of (26) / (41), k_4 of (47), per axis (3)
    q_a: float  # the power of k_a's term: q_1 of (26) / (41), q_3 of (47)
    q_b: float  # the power of k_b's term: q_2 / q_4
    zone: float  # [controller] linear_zone of sig^q_a (OURS, 0: none, the paper's; numerics.sig_linear_zone)


@njit
def virtual_control(ref_rate: np.ndarray, e: np.ndarray, first_axis: int, env: EnvelopeState, g: LoopGains,
                    out: np.ndarray, minus_e: bool = True) -> None:
    """(26) / (41): z = ref_rate - e - lambda e - k1 r^-1 sig^q1(eps) - k2 r^-1 sig^q2(eps), per axis j of ``e``,
    with eps, r, lambda of the envelope's axis ``first_axis + j`` ((24), (25)); ``g``: k1, k2, q1, q2.

    ``minus_e = False`` ([readings] minus_e_term) drops the "- e": z = ref_rate - lambda e - ...
    ``g.zone`` > 0 ([controller] linear_zone, OURS): sig^q1 with a linear zone (``numerics.sig_linear_zone``)."""
    eps, r, lam = env.eps, env.r, env.lam
    k1, k2, q1, q2, zone = g.k_a, g.k_b, g.q_a, g.q_b, g.zone
    for j in range(e.shape[0]):
        i = first_axis + j
        inv_r = 1.0 / r[i]
        base = ref_rate[j] - e[j] if minus_e else ref_rate[j]
        out[j] = (base - lam[i] * e[j] - k1[j] * inv_r * sig_linear_zone(eps[i], q1, zone)
                  - k2[j] * inv_r * sig(eps[i], q2))


@njit
def control_law(zhat_dot: np.ndarray, e2: np.ndarray, first_axis: int, env: EnvelopeState, nn: NetworkArrays,
                g: LoopGains, out: np.ndarray) -> None:
    """(47) without the J factor, per axis j of ``e2``: d hat z/dt - r eps - hat D - hat mu tanh(e2/U)
    - k3 sig^q3(e2) - k4 sig^q4(e2), with r, eps of the envelope's axis ``first_axis + j`` and hat D, hat mu
    tanh(e2/U) the network's of this step ((45), (49)); ``g``: k3, k4, q3, q4; ``g.zone`` > 0: sig^q3 with a
    linear zone (OURS, as in :func:`virtual_control`)."""
    eps, r, d_hat, robust = env.eps, env.r, nn.d_hat, nn.robust
    k3, k4, q3, q4, zone = g.k_a, g.k_b, g.q_a, g.q_b, g.zone
    for j in range(e2.shape[0]):
        i = first_axis + j
        out[j] = (zhat_dot[j] - r[i] * eps[i] - d_hat[j] - robust[j] - k3[j] * sig_linear_zone(e2[j], q3, zone)
                  - k4[j] * sig(e2[j], q4))


class CascadeParams(NamedTuple):
    """The cascade's own gains and model constants (Table 1, [controller], [model])."""

    position_virtual: LoopGains  # (26): kp1, kp2, q1, q2; linear_zone[0]
    position_law: LoopGains  # (47) position: kp3, kp4, q3, q4; linear_zone[1]
    attitude_virtual: LoopGains  # (41): ka1, ka2, q1, q2; linear_zone[2]
    attitude_law: LoopGains  # (47) attitude: ka3, ka4, q3, q4; linear_zone[3]
    minus_e: bool  # [readings] minus_e_term: the "- e" of (26), (41)
    min_vertical: float  # guard of (38) on u_z + g (m/s^2)
    mass: float  # kg
    g: float  # m/s^2
    J: tuple[float, ...]  # inertia (3, kg m^2), the factor of (47)
    thrust_max: float  # (4), N
    torque_max: tuple[float, ...]  # (4), per torque channel (3, N m)
    # [setpoint] limits (issue 20, OURS to apply them here): the thrust vector of (38) within PX4's position
    # controller's limits (limits.py) before the attitude is extracted; off: (38) as the paper has it
    limit_on: bool
    tilt_max: float  # MPC_TILTMAX_AIR (rad)
    thr_min: float  # MPC_THR_MIN, normalised
    thr_max: float  # MPC_THR_MAX, normalised
    xy_margin: float  # MPC_THR_XY_MARG, normalised
    alloc_on: bool  # [controller] saturation_allocation "px4" (OURS, _limit_demand), where limit_on is off
    alloc_margin: float  # [controller] saturation_xy_margin, normalised
    feedforward_on: bool  # [controller] observer_bandwidth_rad_s > 0: the observed d_v subtracted from (47)'s u_p


class CascadeOutputs(NamedTuple):
    """What one step writes in place (views of ``ControlOutput`` and its internals); the thrust is returned."""

    position_error: np.ndarray  # e_p1 (17)
    velocity_error: np.ndarray  # e_p2 (17)
    attitude_error: np.ndarray  # e_a1 (40)
    rate_error: np.ndarray  # e_a2
    virtual_velocity: np.ndarray  # z_p (26)
    desired_euler: np.ndarray  # Theta_d (38)
    torque_demand: np.ndarray  # tau_omega before (4)
    torque: np.ndarray  # sat(tau_omega)
    saturated: np.ndarray  # bool per channel [f, phi, theta, psi]
    excess: np.ndarray  # tau - sat(tau) per channel, the input of (19)


class CascadeInputs(NamedTuple):
    """One step's measurement and reference (world ENU frame, z up; Euler angles ZYX), passed at each call."""

    position: np.ndarray  # p (m)
    velocity: np.ndarray  # v (m/s)
    euler: np.ndarray  # Theta = (phi, theta, psi) (rad)
    euler_rate: np.ndarray  # dTheta/dt (rad/s)
    position_ref: np.ndarray  # p_d (m), (64)
    velocity_ref: np.ndarray  # dp_d/dt (m/s)
    accel_feedforward: np.ndarray  # subtracted from (47)'s u_p (m/s^2; accel_observer.py, OURS; zeros: the paper's)


class CascadeState(NamedTuple):
    """The parts' state, updated in place by a step (array bundles: views of the parts' own arrays)."""

    o: CascadeOutputs  # what the step writes
    env: EnvelopeState  # the APPF (18)-(25) and its auxiliary (19)
    fp: FilterState  # the command filter (27)-(29) of z_p
    fr: FilterState  # of Theta_d
    fa: FilterState  # of z_a
    nn_p: NetworkArrays  # the position network (5)-(9)
    nn_a: NetworkArrays  # the attitude network


class CascadeParts(NamedTuple):
    """The parts' parameters (value bundles), fixed while a controller runs (bound once per ``reset``)."""

    par: CascadeParams
    env: EnvelopeParams
    fp: FilterParams  # of z_p
    fr: FilterParams  # of Theta_d
    fa: FilterParams  # of z_a
    nn_p_g: NetworkGains  # (48), (49) of the position network
    nn_p_s: NetworkStructure  # (8), (9) of the position network
    nn_a_g: NetworkGains
    nn_a_s: NetworkStructure


@njit
def _hold(o: CascadeOutputs, par: CascadeParams) -> tuple[float, float, bool]:
    """A non-finite measurement: touch no state, emit hover thrust and zero torque, flag it."""
    torque_demand, torque, saturated = o.torque_demand, o.torque, o.saturated
    for i in range(3):
        torque_demand[i] = 0.0
        torque[i] = 0.0
    for c in range(4):
        saturated[c] = False
    hover = par.mass * par.g
    return hover, saturate(hover, par.thrust_max), True


@njit
def _limit_demand(u: np.ndarray, par: CascadeParams) -> float:
    """(38)'s thrust vector m (u_x, u_y, u_z + g) within [setpoint] limits (limits.py), or, with them off and
    [controller] saturation_allocation "px4", allocated PX4's way where it is longer than thrust_max
    (``limits.allocate_saturated``): u rewritten in place; returns the demand's magnitude before (N), NaN where u
    is left as (38) made it (bit for bit)."""
    m = par.mass
    fz = u[2] + par.g
    if not fz >= par.min_vertical:  # the guard of (38)
        fz = par.min_vertical
    fx, fy, fz = m * u[0], m * u[1], m * fz
    if par.limit_on:
        tau_raw = math.sqrt(fx * fx + fy * fy + fz * fz)
        lim = SetpointLimits(True, par.tilt_max, par.thr_min, par.thr_max, par.xy_margin, par.thrust_max, 0.0, 0.0,
                             0.0)
        fx, fy, fz = limit_force(fx, fy, fz, m * par.g, lim)
    else:
        fx, fy, fz, tau_raw = allocate_saturated(fx, fy, fz, par.thrust_max, par.alloc_margin)
        if not math.isfinite(tau_raw):
            return tau_raw
    u[0], u[1], u[2] = fx / m, fy / m, fz / m - par.g
    return tau_raw


# One kernel, not a position-loop, an attitude-loop and a saturation helper: numba increfs every array of every
# bundle argument on entry to a compiled function and does not prune those pairs here, so each helper level costs
# ~14 ns per array it is handed. Split that way, the step was 1.1 us slower (14.0 vs 13.0 us median, interleaved in
# one process on the same replayed trajectory); whole, it is under the 80-line limit.
@njit
def cascade_step(t: float, dt: float, step: int, psi_d: float, x: CascadeInputs, s: CascadeState,
                 p: CascadeParts) -> tuple[float, float, bool]:
    """One SSNN-APPC step, in the order of the module docstring; returns (tau_f, sat(tau_f), non-finite caught).
    Inputs: the time t (s), the step dt (s), the step count, the yaw reference psi_d (rad) and the measurement and
    reference of this step (``x``); then the parts, bound by name in ``SSNNAPPC.reset``: their state (``s``,
    updated in place; fp, fr, fa are the filters of z_p, Theta_d and z_a), then their parameters (``p``).
    A non-finite input leaves every state untouched and returns hover thrust with zero torque (flagged).
    """
    pos, vel, eul, rate, p_d, v_d, ff = x
    o, env, fp, fr, fa, nn_p, nn_a = s
    par, env_p, fp_p, fr_p, fa_p, nn_p_g, nn_p_s, nn_a_g, nn_a_s = p
    if not finite_inputs(pos, vel, eul, rate, p_d, v_d, psi_d):
        return _hold(o, par)
    Z, u, z_a = np.empty(6), np.empty(3), np.empty(3)

    # ---- position loop: (17), (18)-(25), (26), (27), (47)
    e_pos, e_vel, z_p = o.position_error, o.velocity_error, o.virtual_velocity
    for i in range(3):
        e_pos[i] = pos[i] - p_d[i]
    evaluate_contained(t, e_pos, 0, env, env_p)
    virtual_control(v_d, e_pos, 0, env, par.position_virtual, z_p, par.minus_e)
    bank_step(z_p, dt, fp, fp_p)
    zhat = fp.zhat
    for i in range(3):
        e_vel[i] = vel[i] - zhat[i]
        Z[i] = e_pos[i]
        Z[3 + i] = e_vel[i]
    network_update(Z, e_vel, step, dt, nn_p, nn_p_g, nn_p_s)
    control_law(fp.zhat_dot, e_vel, 0, env, nn_p, par.position_law, u)
    if par.feedforward_on:  # the observed disturbance fed forward (accel_observer.py, OURS; off: (47) as printed)
        for i in range(3):
            u[i] -= ff[i]

    # ---- attitude extraction (38), the thrust vector first within [setpoint] limits when they are on
    theta_d = o.desired_euler
    tau_raw = _limit_demand(u, par) if par.limit_on or par.alloc_on else math.nan
    tau_f = extract_attitude(u, psi_d, par.mass, par.g, par.min_vertical, theta_d)
    tau_raw = tau_raw if math.isfinite(tau_raw) else tau_f

    # ---- attitude loop: (40), (41), (27), (47)
    e_att, e_rate, td = o.attitude_error, o.rate_error, o.torque_demand
    bank_step(theta_d, dt, fr, fr_p)
    zhat = fr.zhat
    for i in range(3):
        e_att[i] = eul[i] - zhat[i]
    e_att[2] = wrap_angle(e_att[2])
    evaluate_contained(t, e_att, 3, env, env_p)
    virtual_control(fr.zhat_dot, e_att, 3, env, par.attitude_virtual, z_a, par.minus_e)
    bank_step(z_a, dt, fa, fa_p)
    zhat = fa.zhat
    for i in range(3):
        e_rate[i] = rate[i] - zhat[i]
        Z[i] = e_att[i]
        Z[3 + i] = e_rate[i]
    network_update(Z, e_rate, step, dt, nn_a, nn_a_g, nn_a_s)
    control_law(fa.zhat_dot, e_rate, 3, env, nn_a, par.attitude_law, u)
    for i in range(3):
        td[i] = par.J[i] * u[i]

    # ---- never emit NaN/inf: fall back to hover thrust and zero torque, and flag it
    nonfinite = not (math.isfinite(tau_f) and math.isfinite(td[0]) and math.isfinite(td[1])
                     and math.isfinite(td[2]))
    if nonfinite:
        tau_raw = tau_f = par.mass * par.g
        for i in range(3):
            td[i] = 0.0

    # ---- saturation (4) and its auxiliary (19)
    torque, excess, saturated = o.torque, o.excess, o.saturated
    f_sat = saturate(tau_f, par.thrust_max)
    excess[0] = tau_raw - f_sat  # (with the limits on: the demand before them, so (19) sees what they took)
    for i in range(3):
        torque[i] = saturate(td[i], par.torque_max[i])
        excess[1 + i] = td[i] - torque[i]
    saturated[0] = abs(excess[0]) > SATURATION_ROUNDING * (1.0 + abs(tau_raw))  # more than rounding (its note)
    for c in range(1, 4):
        saturated[c] = excess[c] != 0.0
    advance_auxiliary(excess, dt, env, env_p)
    hold_position_floors(t, dt, saturated[1] or saturated[2], env, env_p)
    return tau_raw, f_sat, nonfinite


_CASCADE_STEP = FlatEntry(cascade_step, per_call=("x",))


class SSNNAPPC:
    """SSNN-APPC (``network="ssnn"``) and its ablations: ``"rbf"`` (fixed 21-neuron RBF), ``"none"`` (no NN).

    Controller contract (``types.py``): ``update(t_s, state, ref) -> ControlOutput``, one call per ``dt_s``.
    The parts (``envelope``, ``filter_p``, ``filter_ref``, ``filter_a``, ``nn_p``, ``nn_a``) own their state; one
    compiled call, :func:`cascade_step`, advances them all (that is what makes the 25 us step target reachable).
    It takes them as named bundles, bound by name once per ``reset()`` and passed flat through its generated
    entry point (``bundles.py``).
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
        self.envelope = Envelope(ev, rho_dot_delta_u=cfg.readings.rho_dot_delta_u)
        lz = f.linear_zone
        self.filter_p = CommandFilter(f.time_constant_s[:3], f.p1[:3], f.p2[:3], f.q_m, f.q_n, f.sigma[:3],
                                      f.eta0[:3], lz[0:3])
        self.filter_a = CommandFilter(f.time_constant_s[3:], f.p1[3:], f.p2[3:], f.q_m, f.q_n, f.sigma[3:],
                                      f.eta0[3:], lz[6:9])
        self.filter_ref = CommandFilter(f.attitude_reference_time_constant_s, f.p1[3:], f.p2[3:], f.q_m, f.q_n,
                                        f.sigma[3:], f.eta0[3:], lz[3:6])
        self.nn_p = SelfStructuringNetwork(nn, 6, 3, nn.kw1, nn.kw2, nn.kmu1, nn.upsilon1, nn.kp5, nn.kp6, network)
        self.nn_a = SelfStructuringNetwork(nn, 6, 3, nn.kw3, nn.kw4, nn.kmu2, nn.upsilon2, nn.ka5, nn.ka6, network)
        lz = floats(g.linear_zone)
        self.params = CascadeParams(
            position_virtual=LoopGains(floats(g.kp1), floats(g.kp2), float(g.q1), float(g.q2), lz[0]),
            position_law=LoopGains(floats(g.kp3), floats(g.kp4), float(g.q3), float(g.q4), lz[1]),
            attitude_virtual=LoopGains(floats(g.ka1), floats(g.ka2), float(g.q1), float(g.q2), lz[2]),
            attitude_law=LoopGains(floats(g.ka3), floats(g.ka4), float(g.q3), float(g.q4), lz[3]),
            minus_e=bool(cfg.readings.minus_e_term),
            min_vertical=float(g.min_vertical_accel_m_s2), mass=float(m.mass_kg), g=float(m.gravity_m_s2),
            J=floats(m.inertia_kg_m2), thrust_max=float(m.thrust_max_N), torque_max=floats(m.torque_max_N_m),
            limit_on=bool(cfg.setpoint.limits), tilt_max=float(cfg.setpoint.tilt_max_rad),
            thr_min=float(cfg.setpoint.thrust_min), thr_max=float(cfg.setpoint.thrust_max),
            xy_margin=float(cfg.setpoint.thrust_xy_margin), alloc_on=g.saturation_allocation == "px4",
            alloc_margin=float(g.saturation_xy_margin), feedforward_on=bool(g.observer_bandwidth_rad_s > 0.0))
        self.observer = (AccelerationObserver(g.observer_bandwidth_rad_s, g.observer_lead_s, m.mass_kg,
                                              m.gravity_m_s2) if g.observer_bandwidth_rad_s > 0.0 else None)
        self._ff = np.zeros(3)
        self._excess = np.zeros(4)
        self.out = ControlOutput()
        self.reset()

    def reset(self) -> None:
        self.envelope.reset()
        for flt in (self.filter_p, self.filter_a, self.filter_ref):
            flt.reset()
        self.nn_p.reset()
        self.nn_a.reset()
        if self.observer is not None:
            self.observer.reset()
            self._ff = self.observer.feedforward
        self.steps = 0
        self._t_prev = None
        out = self.out = ControlOutput()
        ins, env = out.internals, self.envelope
        # internals are views of the parts' state: nothing is copied on the hot path
        ins.rho, ins.eps, ins.delta_u, ins.violations = env.rho, env.eps, env.delta_u, env.violations
        ins.recoveries, ins.contained, ins.floored = env.recoveries, env.contained, env.floored
        ec = self.cfg.envelope
        ins.violations_unwidened = env.unwidened if (ec.contain_ratio > 0 or ec.saturated_floor_m > 0) else None
        ins.desired_euler_filtered_rad = self.filter_ref.zhat
        out.euler_rate_command_rad_s = self.filter_a.zhat
        out.desired_euler_rate_rad_s = self.filter_ref.zhat_dot
        ins.neurons[:] = (self.nn_p.n, self.nn_a.n)
        # what the step writes, in one buffer (one array to unbox per call, not eight; bundles.carve)
        carve([(ins, "position_error_m"), (ins, "velocity_error_m_s"), (ins, "attitude_error_rad"),
               (ins, "rate_error_rad_s"), (ins, "virtual_velocity_m_s"), (out, "desired_euler_rad"),
               (out, "torque_demand_N_m"), (out, "torque_N_m"), (self, "_excess")])
        outputs = CascadeOutputs(
            position_error=ins.position_error_m, velocity_error=ins.velocity_error_m_s,
            attitude_error=ins.attitude_error_rad, rate_error=ins.rate_error_rad_s,
            virtual_velocity=ins.virtual_velocity_m_s, desired_euler=out.desired_euler_rad,
            torque_demand=out.torque_demand_N_m, torque=out.torque_N_m, saturated=out.saturated, excess=self._excess)
        self._outputs = outputs
        self._bind()

    def _bind(self) -> None:
        """The compiled step bound to the parts' state and parameters (again after :meth:`set_position_floors`)."""
        outputs, env = self._outputs, self.envelope
        fp, fr, fa, nn_p, nn_a = self.filter_p, self.filter_ref, self.filter_a, self.nn_p, self.nn_a
        self._step = _CASCADE_STEP.bind(
            s=CascadeState(o=outputs, env=env.state, fp=fp.arrays, fr=fr.arrays, fa=fa.arrays, nn_p=nn_p.arrays,
                           nn_a=nn_a.arrays),
            p=CascadeParts(par=self.params, env=env.params, fp=fp.params, fr=fr.params, fa=fa.params,
                           nn_p_g=nn_p.gains, nn_p_s=nn_p.structure, nn_a_g=nn_a.gains, nn_a_s=nn_a.structure))
        self._call, self._leaves = self._step.call, self._step.args  # (update's two lookups, once)
        self._n_p, self._n_a = self.nn_p.n_arr, self.nn_a.n_arr

    def set_position_floors(self, rho_inf_m) -> None:
        """New position floors rho_inf of (18) for x, y, z (m; [tuning] auto, OURS) from the next step on, the state
        kept: rho moves by (new - old)(1 - exp(-gamma t)), so a raised floor widens the envelope at once."""
        self.envelope.set_floors(rho_inf_m)
        self._bind()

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
        if self.observer is not None:  # the thrust of the previous step, along the attitude measured now
            self.observer.step(dt, state.velocity_m_s, state.euler_rad, out.thrust_N)
        # (the arrays of CascadeInputs, in its field order)
        out.thrust_demand_N, out.thrust_N, nonfinite = self._call(
            t_s, dt, self.steps, ref.yaw_rad, state.position_m, state.velocity_m_s, state.euler_rad,
            state.euler_rate_rad_s, ref.position_m, ref.velocity_m_s, self._ff, *self._leaves)
        self.steps += 1
        ins = out.internals
        if nonfinite:
            ins.nonfinite_events += 1
        nrn = ins.neurons
        nrn[0] = self._n_p[0]
        nrn[1] = self._n_a[0]
        return out

    def resume(self, t_s: float, reopen_fraction: float, state: VehicleState | None = None,
               attitude_rho_rad: float = 0.0) -> None:
        """Take the vehicle back from the Simplex safety controller (issue 21, ``simplex.py``; OURS): the command
        filters (27)-(29) restart (their next step starts at the input, xi = 0: no stale virtual control), each
        envelope (18) re-opens so that the error at the last step puts |e_i| at ``reopen_fraction`` of rho_i (never
        narrower), and the next interval is ``dt_s``. With ``state`` the attitude filters start at what the vehicle
        is doing (hat Theta_d = Theta, hat z_a = dTheta/dt: no step in the attitude commands). The position filter
        always starts at its own next input (hat z_p(0) = z_p(0), as at t = 0): started at the velocity instead, the
        gap between the safety controller's velocity and the APPC's virtual velocity (26) (~1 m/s after the burst)
        became a filter derivative d hat z_p/dt of 10-20 m/s^2 fed forward in (47), and a 1.4 rad Theta_d (38) on
        the first step, which an autopilot's attitude loop (``attitude`` output) flies at once
        (docs/results/stress-simplex.md, section 4). The networks keep what they learned. Nothing runs while the
        safety controller flies, so the error used is the vehicle's at ``t_s`` (``last_error``, set by the caller)."""
        self.filter_p.reset()
        if state is None:
            for flt in (self.filter_a, self.filter_ref):
                flt.reset()
        else:  # bumpless in attitude: hat Theta_d at the attitude, hat z_a at the Euler rates
            self.filter_ref.start_at(state.euler_rad)
            self.filter_a.start_at(state.euler_rate_rad_s)
        self._t_prev = None
        e = getattr(self, "last_error", None)
        if e is not None:
            for i in range(6):
                if math.isfinite(e[i]) and reopen_fraction > 0:
                    floor = attitude_rho_rad if i >= 3 else 0.0
                    self.envelope.reopen(i, t_s, max(abs(float(e[i])) / reopen_fraction, floor))

    def reopen_envelope(self, axis: int, t_s: float, rho_m: float) -> float:
        """Envelope recovery (OURS; ``types.EnvelopeRecovery``, ``Envelope.reopen``): restart (18)'s decay of
        ``axis`` at ``t_s`` from a rho of at least ``rho_m``; the next ``update`` uses it."""
        return self.envelope.reopen(axis, t_s, rho_m)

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
        nn_p, nn_a = self.nn_p, self.nn_a
        # (element by element: a tuple into a slice makes NumPy discover its type and shape first)
        ins.neurons[0], ins.neurons[1] = nn_p.n, nn_a.n
        ins.splits[0], ins.splits[1] = nn_p.counts[0], nn_a.counts[0]
        ins.prunes[0], ins.prunes[1] = nn_p.counts[1], nn_a.counts[1]
        ins.weight_norm[0], ins.weight_norm[1] = nn_p.weight_norm, nn_a.weight_norm
        return ins
