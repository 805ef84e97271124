"""The ``px4-pos`` yardstick: PX4's multicopter position controller (mc_pos_control) behind the controller contract.

What a user first compares an adaptive controller against is the autopilot's own position controller on the same
vehicle and mission (docs/design.md §10, issue 19). This is PX4's, in the paper frame (ENU world, z up; docs/design.md §4), with its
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
* Speed: the whole step is one numba kernel (:func:`px4_step`, the ``jitable`` pieces of this module and of
  ``px4_att.py`` inlined), called through its flat entry (``bundles.py``) with the state as float tuples and the
  controller's own arrays; the monitor envelope is the APPF's own compiled code. About ssnn-appc's step time. With
  ``OFFBOARD_NO_JIT=1`` the same source runs as Python (tests/test_px4_pos.py checks the two agree bit for bit).
* Never NaN or inf out: a non-finite measurement or reference gives hover thrust and zero torque at a level attitude,
  counted in ``nonfinite_events``, and no integrator or filter moves on that step; a non-finite result (the
  backstop: it cannot happen for finite inputs, every integrator keeps only finite values) gives the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..config import Config
from ..jit import compiled_entry, jitable, njit
from .bundles import FlatEntry
from .envelope import Envelope
from .numerics import wrap_angle
from .px4_att import (RATE_STATE_SIZE, PX4AttitudeParams, attitude_rates, body_rates_to_euler_rates,
                      euler_rates_to_body_rates, euler_to_quaternion, lowpass_gain, rate_step)
from .types import ControlOutput, Reference, VehicleState

__all__ = ["PX4PosParams", "PX4PositionController", "constrain_xy", "limit_tilt", "acceleration_to_thrust",
           "limit_thrust", "thrust_to_attitude", "velocity_control", "px4_step", "PX4Arrays", "PX4Outputs",
           "MAX_INTERVAL_S", "POS_STATE_SIZE"]

MAX_INTERVAL_S = 0.1  # OURS: the longest interval integrated in one step (a longer gap counts as this)
_FLT_EPSILON = 1.1920929e-07  # FLT_EPSILON of ControlMath's float arithmetic
# PX4PosParams.position_constants(): velocity P, I, D (3 each, x y z), then the scalars below
C_XY_P, C_Z_P, C_XY_VMAX, C_Z_UP, C_Z_DN, C_TILT, C_THR_MIN, C_THR_MAX, C_MARGIN = 9, 10, 11, 12, 13, 14, 15, 16, 17
C_HOVER, C_G, C_DECOUPLE, C_VELD_LP, C_LIMIT_FF, C_ACC_HOR, C_ACC_UP, C_ACC_DN, C_THRUST_MAX = (18, 19, 20, 21, 22,
                                                                                           23, 24, 25, 26)
# the position loop's state: the velocity integral (3, m/s^2), the low-passed velocity derivative (3), the last
# velocity (3) and whether there is one
ST_INT, ST_VDOT, ST_PREV, ST_HAS_PREV = 0, 3, 6, 9
POS_STATE_SIZE = 10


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

    def position_constants(self, hover: float, g: float, thrust_max_N: float) -> np.ndarray:
        """The kernels' constants (index names ``C_*``): MPC_*_VEL_P/I/D_ACC per axis, then the gains and limits,
        the hover thrust, g and the model's thrust_max_N."""
        return np.array([self.xy_vel_p, self.xy_vel_p, self.z_vel_p, self.xy_vel_i, self.xy_vel_i, self.z_vel_i,
                         self.xy_vel_d, self.xy_vel_d, self.z_vel_d, self.xy_p, self.z_p, self.xy_vel_max_m_s,
                         self.z_vel_max_up_m_s, self.z_vel_max_dn_m_s, self.tilt_max_rad, self.thr_min,
                         self.thr_max, self.thr_xy_margin, hover, g, float(self.acc_decouple), self.veld_lp_hz,
                         float(self.limit_feedforward), self.acc_hor_max_m_s2, self.acc_up_max_m_s2,
                         self.acc_down_max_m_s2, thrust_max_N], float)


# ------------------------------------------------------------------------------------------------- ControlMath

@jitable
def constrain_xy(v0x: float, v0y: float, v1x: float, v1y: float, vmax: float):
    """ControlMath::constrainXY: v0 + v1 limited to |.| <= vmax, v0 (the P part) keeping priority over v1."""
    sx, sy = v0x + v1x, v0y + v1y
    if math.hypot(sx, sy) <= vmax:
        return sx, sy
    n0 = math.hypot(v0x, v0y)
    if n0 >= vmax or math.hypot(v1x - v0x, v1y - v0y) < 0.001:
        return v0x / n0 * vmax, v0y / n0 * vmax
    n1 = math.hypot(v1x, v1y)
    if n0 < 0.001:
        return v1x / n1 * vmax, v1y / n1 * vmax
    ux, uy = v1x / n1, v1y / n1
    m = ux * v0x + uy * v0y
    c = n0 * n0 - vmax * vmax
    s = -m + math.sqrt(m * m - c)
    return v0x + ux * s, v0y + uy * s


@jitable
def limit_tilt(x: float, y: float, z: float, max_angle: float):
    """ControlMath::limitTilt of a unit vector against the world z axis (up): its angle to it at most max_angle."""
    dot = min(max(z, -1.0), 1.0)  # (PX4 takes acosf of the dot product as is)
    angle = min(math.acos(dot), max_angle)
    rx, ry = x, y  # the rejection from e_z
    n2 = rx * rx + ry * ry
    if n2 < _FLT_EPSILON:
        rx, ry, n2 = 1.0, 0.0, 1.0
    s = math.sin(angle) / math.sqrt(n2)
    return rx * s, ry * s, math.cos(angle)


@jitable
def acceleration_to_thrust(ax: float, ay: float, az: float, hover: float, g: float, tilt_max: float,
                           thr_min: float, decouple: bool = True):
    """PositionControl::_accelerationControl: the normalised thrust vector (z up) for the acceleration setpoint."""
    zf = g if decouple else g + az  # the vertical specific force the attitude assumes
    n = math.sqrt(ax * ax + ay * ay + zf * zf)
    bx, by, bz = 0.0, 0.0, 1.0  # (matrix::normalized of a zero vector is NaN in PX4; here: level)
    if n >= _FLT_EPSILON:
        bx, by, bz = limit_tilt(ax / n, ay / n, zf / n, tilt_max)
    collective = max(hover * (1.0 + az / g) / bz, thr_min)  # bz >= cos(tilt_max) > 0
    return bx * collective, by * collective, bz * collective


@jitable
def limit_thrust(tx: float, ty: float, tz: float, thr_max: float, margin: float):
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


@jitable
def velocity_control(vel_sp, vel, vel_dot, acc_ff, st, c, dt_s: float):
    """PositionControl::_velocityControl (with _accelerationControl) on tuples (z up): returns (the thrust before
    the limits, the thrust after them, acc_sp), normalised; advances the integral st[ST_INT:ST_INT + 3] (m/s^2) by
    dt_s. ``c``: :meth:`PX4PosParams.position_constants`."""
    g, hover, thr_min, thr_max = c[C_G], c[C_HOVER], c[C_THR_MIN], c[C_THR_MAX]
    st[ST_INT + 2] = min(max(st[ST_INT + 2], -g), g)
    e0, e1, e2 = vel_sp[0] - vel[0], vel_sp[1] - vel[1], vel_sp[2] - vel[2]
    a0 = acc_ff[0] + c[0] * e0 + st[ST_INT] - c[6] * vel_dot[0]
    a1 = acc_ff[1] + c[1] * e1 + st[ST_INT + 1] - c[7] * vel_dot[1]
    a2 = acc_ff[2] + c[2] * e2 + st[ST_INT + 2] - c[8] * vel_dot[2]
    demand = acceleration_to_thrust(a0, a1, a2, hover, g, c[C_TILT], thr_min, c[C_DECOUPLE] != 0.0)
    # vertical anti-windup: not while the thrust sits at a limit and the error pushes further out
    if (demand[2] <= thr_min and e2 <= 0.0) or (demand[2] >= thr_max and e2 >= 0.0):
        e2 = 0.0
    thr = limit_thrust(demand[0], demand[1], demand[2], thr_max, c[C_MARGIN])
    # horizontal tracking anti-windup, only when the produced acceleration is smaller than the demand
    px, py = thr[0] * g / hover, thr[1] * g / hover
    if a0 * a0 + a1 * a1 > px * px + py * py:
        arw = 2.0 / c[0]
        e0 -= arw * (a0 - px)
        e1 -= arw * (a1 - py)
    es = (e0, e1, e2)
    for i in range(3):
        v = st[ST_INT + i] + es[i] * c[3 + i] * dt_s
        if math.isfinite(v):
            st[ST_INT + i] = v
    return demand, thr, (a0, a1, a2)


@jitable
def thrust_to_attitude(tx: float, ty: float, tz: float, yaw: float):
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


# ----------------------------------------------------------------------------------------- the step, compiled

@jitable
def _position_control(x, r, c):
    """PositionControl::_positionControl: the velocity setpoint (z up) from the state x and the reference r."""
    px, py = c[C_XY_P] * (r[0] - x[0]), c[C_XY_P] * (r[1] - x[1])
    vx, vy = constrain_xy(px, py, r[3], r[4], c[C_XY_VMAX])
    vz = min(max(r[5] + c[C_Z_P] * (r[2] - x[2]), -c[C_Z_DN]), c[C_Z_UP])
    return vx, vy, vz


@jitable
def _velocity_derivative(x, dt: float, st, c):
    """BlockDerivative of the velocity x[3:6], low-passed at MPC_VELD_LP; 0 at the first call."""
    if st[ST_HAS_PREV] != 0.0 and dt > 0.0:
        a = lowpass_gain(dt, c[C_VELD_LP])
        for i in range(3):
            st[ST_VDOT + i] += a * ((x[3 + i] - st[ST_PREV + i]) / dt - st[ST_VDOT + i])
    for i in range(3):
        st[ST_PREV + i] = x[3 + i]
    st[ST_HAS_PREV] = 1.0
    return st[ST_VDOT], st[ST_VDOT + 1], st[ST_VDOT + 2]


@jitable
def _feedforward(r, c):
    """The reference acceleration r[6:9], bounded by MPC_ACC_* with ``limit_feedforward`` (module docstring)."""
    ax, ay, az = r[6], r[7], r[8]
    if c[C_LIMIT_FF] != 0.0:
        n = math.hypot(ax, ay)
        if n > c[C_ACC_HOR]:
            ax, ay = ax / n * c[C_ACC_HOR], ay / n * c[C_ACC_HOR]
        az = min(max(az, -c[C_ACC_DN]), c[C_ACC_UP])
    return ax, ay, az


class PX4Arrays(NamedTuple):
    """The controller's own arrays (float64): the constants, made once, and the loops' state, advanced in place."""

    cp: np.ndarray  # :meth:`PX4PosParams.position_constants` (indices ``C_*``)
    ca: np.ndarray  # ``PX4AttitudeParams.attitude_constants``
    cr: np.ndarray  # ``PX4AttitudeParams.rate_constants`` (torque limits at 15-17, N m)
    st: np.ndarray  # POS_STATE_SIZE (indices ``ST_*``): velocity integral (m/s^2), dv/dt, last v, has-last
    rs: np.ndarray  # RATE_STATE_SIZE: the rate loop's (px4_att.rate_step; its integral first)


class PX4Outputs(NamedTuple):
    """What a step writes: arrays of the step's ``ControlOutput`` (and its internals), then ``sat``, ``scal``."""

    torque: np.ndarray  # torque_N_m, within the rate constants' limits
    torque_demand: np.ndarray  # torque_demand_N_m (N m)
    euler_d: np.ndarray  # desired_euler_rad: thrustToAttitude's (rad)
    euler_d_filt: np.ndarray  # internals.desired_euler_filtered_rad (the same: PX4 does not filter it)
    rate_cmd: np.ndarray  # euler_rate_command_rad_s: the attitude P loop's rates as Euler rates (rad/s)
    vel_sp: np.ndarray  # internals.virtual_velocity_m_s: the velocity setpoint (m/s)
    e_pos: np.ndarray  # internals.position_error_m: p - p_ref (m)
    e_vel: np.ndarray  # internals.velocity_error_m_s: v - vel_sp (m/s)
    e_att: np.ndarray  # internals.attitude_error_rad: Theta - Theta_d, psi wrapped (rad)
    e_rate: np.ndarray  # internals.rate_error_rad_s: dTheta/dt - the command (rad/s)
    d_hat: np.ndarray  # internals.d_hat: minus what the integrators hold (m/s^2, rad/s^2)
    sat: np.ndarray  # saturated: 4 bools [f, phi, theta, psi]
    scal: np.ndarray  # [thrust demand (N), thrust (N), the excesses over (4) (4)]


@njit
def px4_step(x, r, dt, a: PX4Arrays, o: PX4Outputs):
    """One px4-pos step. x: the state (12 floats: p, v, Theta, dTheta/dt), r: the reference (11: p, v, a, yaw, yaw
    rate), dt: the interval (s); ``a`` the constants and the loops' state (advanced in place), ``o`` what the step
    writes. Returns 0, or 1 (a non-finite input: nothing written, no state moved) or 2 (a non-finite result: the
    backstop; cannot happen for finite inputs)."""
    cp, ca, cr, st, rs = a
    torque, torque_demand, euler_d, euler_d_filt, rate_cmd, vel_sp_out, e_pos, e_vel, e_att, e_rate, d_hat, sat, \
        scal = o
    for i in range(12):
        if not math.isfinite(x[i]):
            return 1
    for i in range(11):
        if not math.isfinite(r[i]):
            return 1
    vel_sp = _position_control(x, r, cp)
    demand, thr, _ = velocity_control(vel_sp, (x[3], x[4], x[5]), _velocity_derivative(x, dt, st, cp),
                                      _feedforward(r, cp), st, cp, dt)
    ed = thrust_to_attitude(thr[0], thr[1], thr[2], r[9])
    q = euler_to_quaternion(x[6], x[7], x[8])
    rate_sp = attitude_rates(q, euler_to_quaternion(ed[0], ed[1], ed[2]), r[10], ca)
    rc = body_rates_to_euler_rates(x[6], x[7], rate_sp[0], rate_sp[1], rate_sp[2])
    tau = rate_step(euler_rates_to_body_rates(x[6], x[7], x[9], x[10], x[11]), rate_sp, x[6], x[7], dt, rs, cr)
    fmax = cp[C_THRUST_MAX]
    f_demand = math.sqrt(demand[0] ** 2 + demand[1] ** 2 + demand[2] ** 2) * fmax
    f = min(math.sqrt(thr[0] ** 2 + thr[1] ** 2 + thr[2] ** 2) * fmax, fmax)
    if not (math.isfinite(f_demand) and math.isfinite(f) and math.isfinite(tau[0] + tau[1] + tau[2])
            and math.isfinite(rc[0] + rc[1] + rc[2]) and math.isfinite(ed[0] + ed[1])):
        return 2
    scal[0], scal[1], scal[2] = f_demand, f, f_demand - f
    sat[0] = scal[2] > 1e-9 * fmax
    for i in range(3):
        tm = cr[15 + i]
        applied = min(max(tau[i], -tm), tm)
        torque[i], torque_demand[i], scal[3 + i] = applied, tau[i], tau[i] - applied
        sat[1 + i] = applied != tau[i]
        euler_d[i] = euler_d_filt[i] = ed[i]
        rate_cmd[i] = rc[i]
        vel_sp_out[i] = vel_sp[i]
        e_pos[i] = x[i] - r[i]
        e_vel[i] = x[3 + i] - vel_sp[i]
        e_att[i] = x[6 + i] - ed[i]
        e_rate[i] = x[9 + i] - rc[i]
        d_hat[i] = -st[ST_INT + i]
        d_hat[3 + i] = -rs[i] * tm / cr[18 + i]  # the rate integral as an angular acceleration (Euler, at level)
    e_att[2] = wrap_angle(e_att[2])
    return 0


_PX4_STEP = FlatEntry(px4_step)


# --------------------------------------------------------------------------------------------------- controller

class PX4PositionController:
    """PX4 mc_pos_control + mc_att_control + mc_rate_control (module docstring). Controller contract of
    ``types.py``."""

    name = "px4-pos"

    def __init__(self, cfg: Config, dt_s: float | None = None, params: PX4PosParams | None = None):
        self.cfg = cfg
        self.par = params if params is not None else PX4PosParams()
        self.dt_s = float(dt_s if dt_s is not None else cfg.scenario.dt_s)
        m, p = cfg.model, self.par
        self.mass, self.g, self.thrust_max = float(m.mass_kg), float(m.gravity_m_s2), float(m.thrust_max_N)
        if not (self.mass > 0 and self.g > 0 and self.thrust_max > 0 and p.xy_vel_p > 0 and 0 < p.thr_min < p.thr_max):
            raise ValueError("px4-pos needs mass, g, thrust_max_N, MPC_XY_VEL_P_ACC > 0 and 0 < MPC_THR_MIN < "
                             "MPC_THR_MAX")
        hover = p.thr_hover if p.thr_hover is not None else self.mass * self.g / self.thrust_max
        self.hover = min(max(hover, p.thr_min), p.thr_max)  # MPC_THR_HOVER within [MPC_THR_MIN, MPC_THR_MAX]
        # the kernel's arrays, made once (its compiled entry reads them as float64 / bool, C order)
        self.cp = p.position_constants(self.hover, self.g, self.thrust_max)
        self.ca = p.attitude.attitude_constants()
        self.cr = p.attitude.rate_constants(m.torque_max_N_m, m.inertia_kg_m2)
        self.st, self.rs = np.zeros(POS_STATE_SIZE), np.zeros(RATE_STATE_SIZE)
        self.vel_int, self.rate_integral = self.st[ST_INT:ST_INT + 3], self.rs[0:3]  # views
        self._scal = np.zeros(6)
        self._excess = self._scal[2:6]
        scratch = _PX4_STEP.bind(**self._bundles(ControlOutput()))  # (compiled for the types of every ControlOutput)
        self._step = compiled_entry(scratch.call, (0.0,) * 12, (0.0,) * 11, 0.001, *scratch.args)
        self.envelope = Envelope(cfg.envelope, rho_dot_delta_u=cfg.readings.rho_dot_delta_u)
        self.reset()

    def reset(self) -> None:
        self.envelope.reset()
        self.st[:] = 0.0
        self.rs[:] = 0.0
        self._t_prev: float | None = None
        self.out = ControlOutput()
        self._args = _PX4_STEP.bind(**self._bundles(self.out)).args
        self.steps = 0

    def take_over(self, t_s: float, state: VehicleState, ref: Reference, thrust_N: float) -> None:
        """Bumpless start as the Simplex safety controller (issue 21, ``simplex.py``; OURS): a :meth:`reset`, then
        the loops' state initialised from the vehicle and the thrust the controller it replaces last sent, so the
        first step asks for what the vehicle was already doing. The velocity derivative starts at zero from the
        measured velocity, the next interval is ``dt_s``, and the velocity integral is set so that PX4's
        acceleration setpoint (``velocity_control``) equals the acceleration that thrust gives along the measured
        attitude (the inverse of ``acceleration_to_thrust`` with MPC_ACC_DECOUPLE: a_xy = g b_xy / b_z,
        a_z = g (T b_z / hover - 1)), the vertical part within PX4's +-g, the horizontal within +-g too (ours). The
        rate loop starts from zero (the attitude loop's P term brings the rates; its integral is small)."""
        self.reset()
        self._t_prev = float(t_s) - self.dt_s
        v = state.velocity_m_s
        self.st[ST_PREV:ST_PREV + 3] = v
        self.st[ST_HAS_PREV] = 1.0
        x = (*state.position_m.tolist(), *v.tolist(), *state.euler_rad.tolist(), *state.euler_rate_rad_s.tolist())
        r = (*ref.position_m.tolist(), *ref.velocity_m_s.tolist(), *ref.acceleration_m_s2.tolist(),
             float(ref.yaw_rad), float(ref.yaw_rate_rad_s))
        if not (all(math.isfinite(a) for a in x + r) and math.isfinite(thrust_N)):
            return
        phi, theta, psi = x[6:9]
        b = (math.cos(phi) * math.sin(theta) * math.cos(psi) + math.sin(phi) * math.sin(psi),
             math.cos(phi) * math.sin(theta) * math.sin(psi) - math.sin(phi) * math.cos(psi),
             math.cos(phi) * math.cos(theta))
        if b[2] < 0.1:  # past ~84 deg of tilt there is no acceleration to match: start from the plain reset
            return
        g, hover = self.cp[C_G], self.cp[C_HOVER]
        collective = min(max(thrust_N, 0.0), self.thrust_max) / self.thrust_max
        a_now = (g * b[0] / b[2], g * b[1] / b[2], g * (collective * b[2] / hover - 1.0))
        vel_sp = _position_control(x, r, self.cp)
        ff = _feedforward(r, self.cp)
        for i in range(3):
            integral = a_now[i] - ff[i] - self.cp[i] * (vel_sp[i] - v[i])
            self.st[ST_INT + i] = min(max(integral, -g), g)

    def _bundles(self, out: ControlOutput) -> dict:
        """px4_step's bundles: the constants, the loops' state and ``out``'s arrays (made by this controller, float64
        and bool in C order: what its compiled entry reads)."""
        ins = out.internals
        return dict(a=PX4Arrays(self.cp, self.ca, self.cr, self.st, self.rs),
                    o=PX4Outputs(out.torque_N_m, out.torque_demand_N_m, out.desired_euler_rad,
                                 ins.desired_euler_filtered_rad, out.euler_rate_command_rad_s, ins.virtual_velocity_m_s,
                                 ins.position_error_m, ins.velocity_error_m_s, ins.attitude_error_rad,
                                 ins.rate_error_rad_s, ins.d_hat, out.saturated, self._scal))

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
        """One step (:func:`px4_step`), then the monitor envelope; a non-finite input gives :meth:`_fallback`."""
        dt = self.interval(t_s)
        x = (*state.position_m.tolist(), *state.velocity_m_s.tolist(), *state.euler_rad.tolist(),
             *state.euler_rate_rad_s.tolist())
        r = (*ref.position_m.tolist(), *ref.velocity_m_s.tolist(), *ref.acceleration_m_s2.tolist(),
             float(ref.yaw_rad), float(ref.yaw_rate_rad_s))
        if self._step(x, r, dt, *self._args):
            return self._fallback(x[8])
        out, ins = self.out, self.out.internals
        out.thrust_demand_N, out.thrust_N = self._scal[0:2].tolist()
        env = self.envelope
        env.evaluate(t_s, ins.position_error_m, 0)
        env.evaluate(t_s, ins.attitude_error_rad, 3)
        env.advance(self._excess, dt)
        ins.rho[:] = env.rho
        ins.eps[:] = env.eps
        ins.delta_u[:] = env.delta_u
        ins.violations[:] = env.violations
        self.steps += 1
        return out

    def _fallback(self, yaw: float) -> ControlOutput:
        """A non-finite input or result: hover thrust, zero torque, level at the measured yaw (or 0), counted."""
        out = self.out
        out.internals.nonfinite_events += 1
        out.thrust_demand_N = out.thrust_N = min(self.mass * self.g, self.thrust_max)
        out.torque_N_m[:] = 0.0
        out.torque_demand_N_m[:] = 0.0
        out.saturated[:] = False
        out.desired_euler_rad[:] = (0.0, 0.0, yaw if math.isfinite(yaw) else 0.0)
        out.euler_rate_command_rad_s[:] = 0.0
        return out
