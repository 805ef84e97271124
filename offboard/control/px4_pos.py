"""The ``px4-pos`` yardstick: PX4's multicopter position controller (mc_pos_control) behind the controller contract.

What a user first compares an adaptive controller against is the autopilot's own position controller on the same
vehicle and mission (DESIGN 10, issue 19). This is PX4's, in the paper frame (ENU world, z up; DESIGN 4), with its
stock MPC_* gains and limits (:class:`PX4PosParams`), followed by PX4's attitude and rate controllers
(``px4_att.py``) so that it flies every output: ``attitude`` (thrust + the desired attitude), ``rates`` (thrust +
the attitude P loop's body rates, as Euler rates) and ``torque`` (thrust + the rate loop's torques).

Sources, PX4/PX4-Autopilot ``src/modules/mc_pos_control/``:

* ``PositionControl/PositionControl.cpp``
  - ``_positionControl``: vel_sp = v_ref + MPC_XY_P / MPC_Z_P (p_ref - p); the horizontal part limited to
    MPC_XY_VEL_MAX by ``ControlMath::constrainXY`` (the P part has priority over the feed-forward), the vertical to
    [-MPC_Z_VEL_MAX_DN, MPC_Z_VEL_MAX_UP] (offboard: MulticopterPositionControl overrides the constraints' speeds
    with these two).
  - ``_velocityControl``: acc_sp = a_ref + P (vel_sp - v) + integral - D dv/dt (MPC_*_VEL_P/I/D_ACC); the
    vertical integral kept within +-g; then ``_accelerationControl``; the vertical anti-windup (no integration
    while the thrust sits at MPC_THR_MIN or MPC_THR_MAX and the error pushes further); **vertical priority with a
    horizontal margin**: the vertical thrust is limited to sqrt(MPC_THR_MAX^2 - min(|T_xy|, MPC_THR_XY_MARG)^2),
    the horizontal gets what is left of MPC_THR_MAX; the horizontal tracking anti-windup (Rundqwist 1990), the
    velocity error reduced by 2 / MPC_XY_VEL_P_ACC times the part of acc_sp_xy that was not produced (only when
    saturated: |acc_sp_xy| > |produced|).
  - ``_accelerationControl``: body z along (a_x, a_y, g) (MPC_ACC_DECOUPLE = 1; else (a_x, a_y, g + a_z)),
    tilted at most MPC_TILTMAX_AIR (``ControlMath::limitTilt``); collective thrust = MPC_THR_HOVER (1 + a_z / g) /
    cos(tilt), at least MPC_THR_MIN.
* ``PositionControl/ControlMath.cpp``: ``thrustToAttitude`` / ``bodyzToAttitude`` (body z along the thrust, body x
  in the vertical plane of the yaw setpoint), ``limitTilt``, ``constrainXY``.
* ``MulticopterPositionControl.cpp``: dt is the time between estimates; dv/dt is a BlockDerivative of the
  velocity (low-passed at MPC_VELD_LP, 0 on the first call).

Readings (OURS, where the paper frame or this contract differs from PX4):

* Normalised thrust 1 is the model's ``thrust_max_N``, and MPC_THR_HOVER is the model's m g / thrust_max_N (what PX4's
  hover thrust estimator would converge to on a linear-thrust vehicle); PX4's standard gravity is the model's g.
  thrust_N = |T_sp| thrust_max_N.
* The trajectory setpoint is the reference: position, velocity (feed-forward), acceleration (feed-forward), yaw and
  yaw speed. PX4's offboard path passes it unshaped; ``limit_feedforward = True`` (off by default) bounds the
  feed-forward acceleration by MPC_ACC_HOR_MAX / MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX as PX4's own trajectory
  generators bound theirs.
* The interval: the time between calls (t_s), clamped to (0, ``MAX_INTERVAL_S``]; the first call uses ``dt_s``; a
  repeated or earlier time integrates nothing (PX4 clamps to [2, 40] ms at its 50-250 Hz; we must also run at 1 kHz).
* Internals: position_error = p - p_ref, velocity_error = v - vel_sp (the velocity loop's error), virtual_velocity =
  vel_sp, attitude_error = Theta - Theta_d (psi wrapped), rate_error = dTheta/dt - the Euler-rate command; d_hat =
  minus what the integrators hold (velocity integral, m/s^2; rate integral as J^-1 tau_max u, rad/s^2): their
  estimate of the lumped disturbance. The APPF envelope (18)-(25) and its auxiliary (19) run as a monitor (as for
  ft-do), so violations count against the same bounds for every controller. The SSNN and filter fields are 0, not
  NaN: the run log must stay finite (``recorder.py``) and the contract test checks it.
* Never NaN or inf out: a non-finite measurement or reference (or, as a backstop, result) gives hover thrust and
  zero torque at a level attitude, counted in ``nonfinite_events``; no integrator moves on that step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..config import Config
from .envelope import Envelope
from .numerics import wrap_angle
from .px4_att import (PX4AttitudeParams, RateController, attitude_rates, body_rates_to_euler_rates,
                      euler_rates_to_body_rates, euler_to_quaternion, lowpass_gain)
from .types import ControlOutput, Reference, VehicleState

__all__ = ["PX4PosParams", "PX4PositionController", "constrain_xy", "limit_tilt", "acceleration_to_thrust",
           "limit_thrust", "thrust_to_attitude", "velocity_control", "MAX_INTERVAL_S"]

MAX_INTERVAL_S = 0.1  # OURS: the longest interval integrated in one step (a longer gap counts as this)
_FLT_EPSILON = 1.1920929e-07  # FLT_EPSILON of ControlMath's float arithmetic


@dataclass(frozen=True)
class PX4PosParams:
    """mc_pos_control parameters, stock defaults (multicopter_position_control_gain_params.yaml,
    ..._limits_params.yaml, ..._params.yaml, multicopter_altitude_mode_params.yaml,
    multicopter_position_mode_params.yaml of PX4/PX4-Autopilot src/modules/mc_pos_control)."""

    xy_p: float = 0.95  # MPC_XY_P (1/s)
    z_p: float = 1.0  # MPC_Z_P (1/s)
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC (1/s)
    xy_vel_i: float = 0.4  # MPC_XY_VEL_I_ACC (1/s^2)
    xy_vel_d: float = 0.2  # MPC_XY_VEL_D_ACC (-)
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC
    z_vel_d: float = 0.0  # MPC_Z_VEL_D_ACC
    xy_vel_max_m_s: float = 12.0  # MPC_XY_VEL_MAX
    z_vel_max_up_m_s: float = 3.0  # MPC_Z_VEL_MAX_UP
    z_vel_max_dn_m_s: float = 1.5  # MPC_Z_VEL_MAX_DN
    tilt_max_rad: float = math.radians(45.0)  # MPC_TILTMAX_AIR = 45 deg
    thr_min: float = 0.12  # MPC_THR_MIN (normalised)
    thr_max: float = 1.0  # MPC_THR_MAX
    thr_xy_margin: float = 0.3  # MPC_THR_XY_MARG
    # MPC_THR_HOVER (stock 0.5): None = the model's m g / thrust_max_N (module docstring)
    thr_hover: float | None = None
    acc_decouple: bool = True  # MPC_ACC_DECOUPLE
    veld_lp_hz: float = 5.0  # MPC_VELD_LP: low-pass of the velocity derivative (D term input)
    acc_hor_max_m_s2: float = 5.0  # MPC_ACC_HOR_MAX (only with limit_feedforward)
    acc_up_max_m_s2: float = 4.0  # MPC_ACC_UP_MAX (only with limit_feedforward)
    acc_down_max_m_s2: float = 3.0  # MPC_ACC_DOWN_MAX (only with limit_feedforward)
    limit_feedforward: bool = False  # OURS: bound the reference acceleration by the three above
    attitude: PX4AttitudeParams = field(default_factory=PX4AttitudeParams)  # mc_att_control, mc_rate_control


# ------------------------------------------------------------------------------------------------- ControlMath

def constrain_xy(v0x: float, v0y: float, v1x: float, v1y: float, vmax: float) -> tuple[float, float]:
    """ControlMath::constrainXY: v0 + v1 limited to |.| <= vmax, v0 (the P part) keeping priority over v1."""
    sx, sy = v0x + v1x, v0y + v1y
    if math.hypot(sx, sy) <= vmax:
        return sx, sy
    n0 = math.hypot(v0x, v0y)
    if n0 >= vmax:
        return v0x / n0 * vmax, v0y / n0 * vmax
    if math.hypot(v1x - v0x, v1y - v0y) < 0.001:
        return v0x / n0 * vmax, v0y / n0 * vmax
    n1 = math.hypot(v1x, v1y)
    if n0 < 0.001:
        return v1x / n1 * vmax, v1y / n1 * vmax
    ux, uy = v1x / n1, v1y / n1
    m = ux * v0x + uy * v0y
    c = n0 * n0 - vmax * vmax
    s = -m + math.sqrt(m * m - c)
    return v0x + ux * s, v0y + uy * s


def limit_tilt(x: float, y: float, z: float, max_angle: float) -> tuple[float, float, float]:
    """ControlMath::limitTilt of a unit vector against the world z axis (up): its angle to it at most max_angle."""
    dot = min(max(z, -1.0), 1.0)  # (PX4 takes acosf of the dot product as is)
    angle = min(math.acos(dot), max_angle)
    rx, ry = x, y  # the rejection from e_z
    n2 = rx * rx + ry * ry
    if n2 < _FLT_EPSILON:
        rx, ry, n2 = 1.0, 0.0, 1.0
    n = math.sqrt(n2)
    s = math.sin(angle) / n
    return rx * s, ry * s, math.cos(angle)


def acceleration_to_thrust(ax: float, ay: float, az: float, hover: float, g: float, tilt_max: float,
                           thr_min: float, decouple: bool = True) -> tuple[float, float, float]:
    """PositionControl::_accelerationControl: the normalised thrust vector (z up) for the acceleration setpoint."""
    zf = g if decouple else g + az  # the vertical specific force the attitude assumes
    n = math.sqrt(ax * ax + ay * ay + zf * zf)
    if n < _FLT_EPSILON:  # (matrix::normalized of a zero vector is NaN in PX4; here: level)
        bx, by, bz = 0.0, 0.0, 1.0
    else:
        bx, by, bz = limit_tilt(ax / n, ay / n, zf / n, tilt_max)
    collective = max(hover * (1.0 + az / g) / bz, thr_min)  # bz >= cos(tilt_max) > 0
    return bx * collective, by * collective, bz * collective


def limit_thrust(tx: float, ty: float, tz: float, thr_max: float, margin: float) -> tuple[float, float, float]:
    """PositionControl::_velocityControl's thrust limits: vertical priority keeping a horizontal margin, then the
    horizontal thrust limited to what MPC_THR_MAX leaves."""
    nxy = math.hypot(tx, ty)
    allocated = min(nxy, margin)
    tz = min(tz, math.sqrt(max(thr_max * thr_max - allocated * allocated, 0.0)))
    left = thr_max * thr_max - tz * tz
    xy_max = math.sqrt(left) if left > 0.0 else 0.0
    if nxy > xy_max:
        tx, ty = tx / nxy * xy_max, ty / nxy * xy_max
    return tx, ty, tz


def velocity_control(vel_sp, vel, vel_dot, acc_ff, vel_int: list, par: PX4PosParams, hover: float, g: float,
                     dt_s: float):
    """PositionControl::_velocityControl (with _accelerationControl): returns (thrust before the limits, thrust
    after them, acc_sp), normalised, z up; advances the integral ``vel_int`` (a list, m/s^2) in place by dt_s."""
    vel_int[2] = min(max(vel_int[2], -g), g)
    kp, ki, kd = (par.xy_vel_p, par.xy_vel_p, par.z_vel_p), (par.xy_vel_i, par.xy_vel_i, par.z_vel_i), \
        (par.xy_vel_d, par.xy_vel_d, par.z_vel_d)
    e = [vel_sp[i] - vel[i] for i in range(3)]
    acc = [acc_ff[i] + kp[i] * e[i] + vel_int[i] - kd[i] * vel_dot[i] for i in range(3)]
    demand = acceleration_to_thrust(acc[0], acc[1], acc[2], hover, g, par.tilt_max_rad, par.thr_min,
                                    par.acc_decouple)
    # vertical anti-windup: not while the thrust sits at a limit and the error pushes further out
    if (demand[2] <= par.thr_min and e[2] <= 0.0) or (demand[2] >= par.thr_max and e[2] >= 0.0):
        e[2] = 0.0
    thr = limit_thrust(demand[0], demand[1], demand[2], par.thr_max, par.thr_xy_margin)
    # horizontal tracking anti-windup, only when the produced acceleration is smaller than the demand
    px, py = thr[0] * g / hover, thr[1] * g / hover
    if acc[0] * acc[0] + acc[1] * acc[1] > px * px + py * py:
        arw = 2.0 / par.xy_vel_p
        e[0] -= arw * (acc[0] - px)
        e[1] -= arw * (acc[1] - py)
    for i in range(3):
        v = vel_int[i] + e[i] * ki[i] * dt_s
        if math.isfinite(v):
            vel_int[i] = v
    return demand, thr, acc


def thrust_to_attitude(tx: float, ty: float, tz: float, yaw: float) -> tuple[float, float, float]:
    """ControlMath::thrustToAttitude -> bodyzToAttitude in the paper frame: the ZYX Euler angles (phi, theta, psi)
    of the attitude whose body z axis is along the thrust vector and whose body x axis lies in the vertical plane
    of the heading ``yaw``."""
    n2 = tx * tx + ty * ty + tz * tz
    if n2 < _FLT_EPSILON:  # no direction: level
        tx, ty, tz, n2 = 0.0, 0.0, 1.0, 1.0
    n = math.sqrt(n2)
    zx, zy, zz = tx / n, ty / n, tz / n
    ya, yb = -math.sin(yaw), math.cos(yaw)  # y_C = (-sin yaw, cos yaw, 0)
    xx, xy, xz = yb * zz, -ya * zz, ya * zy - yb * zx  # body_x = y_C x body_z
    if zz < 0.0:  # keep the nose to the front while inverted
        xx, xy, xz = -xx, -xy, -xz
    if abs(zz) < 0.000001:  # thrust in the horizontal plane: body x down (yaw then unused)
        xx, xy, xz = 0.0, 0.0, 1.0
    m = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / m, xy / m, xz / m
    yz = zx * xy - zy * xx  # (body_z x body_x)_z
    # R = [x y z] = Rz(psi) Ry(theta) Rx(phi): R31 = -sin(theta), R32 = cos(theta) sin(phi), R33 = cos cos, R21/R11
    return math.atan2(yz, zz), math.asin(min(max(-xz, -1.0), 1.0)), math.atan2(xy, xx)


# --------------------------------------------------------------------------------------------------- controller

def _finite(*values) -> bool:
    for v in values:
        if not math.isfinite(v):
            return False
    return True


class PX4PositionController:
    """PX4 mc_pos_control + mc_att_control + mc_rate_control (module docstring). Controller contract of
    ``types.py``."""

    name = "px4-pos"

    def __init__(self, cfg: Config, dt_s: float | None = None, params: PX4PosParams | None = None):
        self.cfg = cfg
        self.par = params if params is not None else PX4PosParams()
        self.dt_s = float(dt_s if dt_s is not None else cfg.scenario.dt_s)
        m, p = cfg.model, self.par
        self.mass, self.g = float(m.mass_kg), float(m.gravity_m_s2)
        self.thrust_max = float(m.thrust_max_N)
        self.torque_max = tuple(float(v) for v in m.torque_max_N_m)
        self.J = tuple(float(v) for v in m.inertia_kg_m2)
        hover = p.thr_hover if p.thr_hover is not None else self.mass * self.g / self.thrust_max
        self.hover = min(max(hover, p.thr_min), p.thr_max)  # MPC_THR_HOVER within [MPC_THR_MIN, MPC_THR_MAX]
        if not (self.mass > 0 and self.g > 0 and self.thrust_max > 0 and p.xy_vel_p > 0 and 0 < p.thr_min < p.thr_max):
            raise ValueError("px4-pos needs mass, g, thrust_max_N, MPC_XY_VEL_P_ACC > 0 and 0 < MPC_THR_MIN < "
                             "MPC_THR_MAX")
        self.rate = RateController(p.attitude, self.torque_max, self.J)
        self.envelope = Envelope(cfg.envelope, rho_dot_delta_u=cfg.readings.rho_dot_delta_u)
        self._e = np.zeros(3)
        self._excess = np.zeros(4)
        self.reset()

    def reset(self) -> None:
        self.envelope.reset()
        self.rate.reset()
        self.vel_int = [0.0, 0.0, 0.0]
        self.vel_dot = [0.0, 0.0, 0.0]
        self._prev_vel: tuple[float, float, float] | None = None
        self._t_prev: float | None = None
        self.out = ControlOutput()
        self.steps = 0

    def internals(self):
        """Every internal, current (written on every step)."""
        return self.out.internals

    def interval(self, t_s: float) -> float:
        """The time since the last call, clamped to (0, MAX_INTERVAL_S]; ``dt_s`` at the first call; 0 for a
        repeated, earlier or non-finite time (nothing integrates)."""
        prev = self._t_prev
        if not math.isfinite(t_s):
            return 0.0
        self._t_prev = t_s
        if prev is None:
            return self.dt_s
        dt = t_s - prev
        if not dt > 0.0:
            return 0.0
        return min(dt, MAX_INTERVAL_S)

    def update(self, t_s: float, state: VehicleState, ref: Reference) -> ControlOutput:
        """One step: position and velocity loops, thrust to attitude, attitude P, rate PID, (4)."""
        dt = self.interval(t_s)
        p, v = state.position_m.tolist(), state.velocity_m_s.tolist()
        eul, deul = state.euler_rad.tolist(), state.euler_rate_rad_s.tolist()
        pr, vr, ar = ref.position_m.tolist(), ref.velocity_m_s.tolist(), ref.acceleration_m_s2.tolist()
        yaw_sp, yaw_rate = float(ref.yaw_rad), float(ref.yaw_rate_rad_s)
        if not _finite(*p, *v, *eul, *deul, *pr, *vr, *ar, yaw_sp, yaw_rate):
            return self._fallback(eul)
        vel_sp = self._position_control(p, pr, vr)
        demand, thr, _ = velocity_control(vel_sp, v, self._velocity_derivative(v, dt), self._feedforward(ar),
                                          self.vel_int, self.par, self.hover, self.g, dt)
        euler_d = thrust_to_attitude(thr[0], thr[1], thr[2], yaw_sp)
        q = euler_to_quaternion(eul[0], eul[1], eul[2])
        rate_sp = attitude_rates(q, euler_to_quaternion(*euler_d), yaw_rate, self.par.attitude)
        rate_cmd = body_rates_to_euler_rates(eul[0], eul[1], *rate_sp)
        rate = euler_rates_to_body_rates(eul[0], eul[1], deul[0], deul[1], deul[2])
        tau = self.rate.update(rate, rate_sp, eul[0], eul[1], dt)
        f_demand = math.sqrt(demand[0] ** 2 + demand[1] ** 2 + demand[2] ** 2) * self.thrust_max
        f = math.sqrt(thr[0] ** 2 + thr[1] ** 2 + thr[2] ** 2) * self.thrust_max
        if not _finite(f, f_demand, *tau, *euler_d, *rate_cmd):  # backstop: cannot happen for finite inputs
            return self._fallback(eul)
        self._write(t_s, dt, f_demand, f, tau, euler_d, rate_cmd, p, v, pr, vel_sp, eul, deul)
        self.steps += 1
        return self.out

    def _position_control(self, p, pr, vr):
        """PositionControl::_positionControl: the velocity setpoint (3 floats, z up)."""
        par = self.par
        px, py = par.xy_p * (pr[0] - p[0]), par.xy_p * (pr[1] - p[1])
        vx, vy = constrain_xy(px, py, vr[0], vr[1], par.xy_vel_max_m_s)
        vz = min(max(vr[2] + par.z_p * (pr[2] - p[2]), -par.z_vel_max_dn_m_s), par.z_vel_max_up_m_s)
        return vx, vy, vz

    def _velocity_derivative(self, v, dt: float):
        """BlockDerivative of the velocity, low-passed at MPC_VELD_LP; 0 at the first call."""
        d, prev = self.vel_dot, self._prev_vel
        if prev is not None and dt > 0.0:
            a = lowpass_gain(dt, self.par.veld_lp_hz)
            for i in range(3):
                d[i] += a * ((v[i] - prev[i]) / dt - d[i])
        self._prev_vel = (v[0], v[1], v[2])
        return d

    def _feedforward(self, ar):
        """The reference acceleration, bounded by MPC_ACC_* when ``limit_feedforward`` (module docstring)."""
        par = self.par
        if not par.limit_feedforward:
            return ar
        ax, ay = ar[0], ar[1]
        n = math.hypot(ax, ay)
        if n > par.acc_hor_max_m_s2:
            ax, ay = ax / n * par.acc_hor_max_m_s2, ay / n * par.acc_hor_max_m_s2
        return ax, ay, min(max(ar[2], -par.acc_down_max_m_s2), par.acc_up_max_m_s2)

    def _write(self, t_s, dt, f_demand, f, tau, euler_d, rate_cmd, p, v, pr, vel_sp, eul, deul) -> None:
        """Saturation (4), the outputs, the internals and the monitor envelope."""
        out, ins, tm = self.out, self.out.internals, self.torque_max
        out.thrust_demand_N = f_demand
        out.thrust_N = min(f, self.thrust_max)
        exc, sat, e = self._excess, out.saturated, self._e
        exc[0] = f_demand - out.thrust_N
        sat[0] = exc[0] > 1e-9 * self.thrust_max
        for i in range(3):
            out.torque_demand_N_m[i] = tau[i]
            applied = min(max(tau[i], -tm[i]), tm[i])
            out.torque_N_m[i] = applied
            exc[1 + i] = tau[i] - applied
            sat[1 + i] = applied != tau[i]
            out.desired_euler_rad[i] = euler_d[i]
            out.euler_rate_command_rad_s[i] = rate_cmd[i]
            ins.desired_euler_filtered_rad[i] = euler_d[i]
            ins.virtual_velocity_m_s[i] = vel_sp[i]
            ins.velocity_error_m_s[i] = v[i] - vel_sp[i]
            ins.rate_error_rad_s[i] = deul[i] - rate_cmd[i]
            e[i] = p[i] - pr[i]
            ins.position_error_m[i] = e[i]
            ins.d_hat[i] = -self.vel_int[i]
            ins.d_hat[3 + i] = -self.rate.integral[i] * tm[i] / self.J[i]
        self.envelope.evaluate(t_s, e, 0)
        for i in range(3):
            e[i] = eul[i] - euler_d[i]
        e[2] = wrap_angle(e[2])
        ins.attitude_error_rad[:] = e
        self.envelope.evaluate(t_s, e, 3)
        env = self.envelope
        env.advance(exc, dt)
        ins.rho[:] = env.rho
        ins.eps[:] = env.eps
        ins.delta_u[:] = env.delta_u
        ins.violations[:] = env.violations

    def _fallback(self, eul) -> ControlOutput:
        """A non-finite input or result: hover thrust, zero torque, level at the measured yaw (or 0), counted."""
        out = self.out
        out.internals.nonfinite_events += 1
        out.thrust_demand_N = out.thrust_N = min(self.mass * self.g, self.thrust_max)
        out.torque_N_m[:] = 0.0
        out.torque_demand_N_m[:] = 0.0
        out.saturated[:] = False
        yaw = eul[2] if math.isfinite(eul[2]) else 0.0
        out.desired_euler_rad[:] = (0.0, 0.0, yaw)
        out.euler_rate_command_rad_s[:] = 0.0
        return out
