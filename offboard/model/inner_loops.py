"""Autopilot-side control loops of the built-in vehicle (what PX4 or ArduCopter would run under an offboard setpoint);
simbridge (``simbridge.inner_loop``) and the offline loop (``offboard.sim``) fly this one implementation.

This module is the **stiff profile** (``[simbridge] inner_loop = "stiff"``, the paper frame's); the airframe files fly
the stock profile, :mod:`offboard.model.stock_loops`, which reuses :class:`AttitudeRateController`'s attitude law.

* :class:`AttitudeRateController` - PX4's multicopter attitude controller (``AttitudeControl.cpp``: reduced
  "tilt first" attitude error with a yaw weight, P gain to a body-rate setpoint, rate limits) followed by a rate
  controller (PI on the FRD body-rate error). Its output is a desired body angular acceleration, which is turned
  into the paper's torque channels through the plant's own model: tau = J * W^-1(Theta) * alpha_body. The paper's
  torques act on the Euler accelerations (eq. 1), so this is the model-based inverse, not a heuristic gain.
* :class:`PositionHold` - a PX4-like position/velocity cascade (MPC_*_P, MPC_*_VEL_P_ACC) used by the autopilot's
  own modes (hold, land, takeoff) and by ArduCopter's climb-rate thrust interpretation.

Frames: attitude quaternions are MAVLink's [w, x, y, z], NED <- body FRD; body rates FRD (rad/s). The plant state is
the paper frame; every paper <-> MAVLink conversion goes through :mod:`offboard.model.frames`.

Gains are OURS (the paper says nothing about an autopilot); see :class:`InnerLoopGains`. The attitude P gains
(60/60/15 1/s) and the rate loop, expressed as a closed-loop bandwidth (200/200/80 rad/s) because PX4's rate gains
are normalised for a real airframe, are far stiffer than PX4's defaults (MC_ROLL_P = MC_PITCH_P = 6.5,
MC_YAW_P = 2.8, a rate loop of about 20 rad/s): the paper's position loop needs it. With the rate loop as a
first-order lag the attitude loop's damping ratio sqrt(bandwidth / (4 P)) is about 0.9 in roll and pitch and 1.15 in
yaw. The yaw weight and the rate limits are PX4's defaults (MC_YAW_WEIGHT = 0.4, MC_ROLLRATE_MAX =
MC_PITCHRATE_MAX = 220 deg/s, MC_YAWRATE_MAX = 200 deg/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offboard.jit import compiled_entry, jitable, njit

__all__ = ["InnerLoopGains", "lag_limited_gains", "AttitudeRateController", "PositionHold", "quat_multiply",
           "quat_conjugate", "quat_normalise", "level_quaternion_ned", "thrust_to_attitude", "attitude_rates_kernel",
           "rate_loop_kernel", "warm_up"]

# OURS: PositionHold keeps the vertical specific force a_z + g at least this (m/s^2), so the thrust direction and
# the tilt limit stay defined when the cascade asks to fall faster than gravity
MIN_VERTICAL_ACC_M_S2 = 0.5


# ----------------------------------------------------------------------------------------------- quaternion helpers
# Plain Hamilton algebra on [w, x, y, z] (control maths, not a frame convention: frames live in offboard.model.frames).

@jitable
def quat_multiply(a, b) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@jitable
def quat_conjugate(q) -> tuple[float, float, float, float]:
    return (q[0], -q[1], -q[2], -q[3])


@jitable
def quat_normalise(q) -> tuple[float, float, float, float]:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


@jitable
def _dcm_z(q) -> tuple[float, float, float]:
    """Third column of the rotation matrix of q (the body z axis expressed in the world frame)."""
    w, x, y, z = q
    return (2.0 * (w * y + x * z), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z)


@jitable
def _quat_between(u, v) -> tuple[float, float, float, float]:
    """Shortest rotation taking unit vector u onto unit vector v (as matrix::Quatf(u, v) in PX4)."""
    cx = u[1] * v[2] - u[2] * v[1]
    cy = u[2] * v[0] - u[0] * v[2]
    cz = u[0] * v[1] - u[1] * v[0]
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    if d < -1.0 + 1e-6:  # opposite: any perpendicular axis
        ax = (0.0, -u[2], u[1]) if abs(u[0]) < 0.9 else (-u[1], u[0], 0.0)
        return quat_normalise((0.0,) + ax)
    return quat_normalise((1.0 + d, cx, cy, cz))


def thrust_to_attitude(acc_up: np.ndarray, yaw_rad: float, mass_kg: float, gravity_m_s2: float,
                       out: np.ndarray) -> float:
    """PX4 ``ControlMath::thrustToAttitude`` / ``bodyzToAttitude`` in the paper frame (z up): the body z axis along
    the demanded specific force acc + g e_z, the body x axis in the vertical plane of the yaw heading. Writes the
    ZYX Euler angles (phi, theta, psi) into ``out``; returns the collective thrust m |acc + g e_z| (N). The caller
    keeps acc_z + g > 0 (PositionHold's tilt limit)."""
    fx, fy, fz = acc_up[0], acc_up[1], acc_up[2] + gravity_m_s2
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    zx, zy, zz = fx / norm, fy / norm, fz / norm  # body z in the world frame
    s, c = math.sin(yaw_rad), math.cos(yaw_rad)
    # body x = y_C x body_z (y_C = (-sin psi, cos psi, 0)), normalised; body y = body_z x body_x
    xx, xy, xz = c * zz, s * zz, -(c * zx + s * zy)
    n = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / n, xy / n, xz / n
    yz = zx * xy - zy * xx  # third component of body_z x body_x
    # R = [body_x body_y body_z] = Rz(psi) Ry(theta) Rx(phi): R31 = -sin(theta), R32 = cos(theta) sin(phi)
    out[1] = math.asin(max(-1.0, min(1.0, -xz)))
    out[0] = math.atan2(yz, zz)
    out[2] = yaw_rad
    return mass_kg * norm


def level_quaternion_ned(yaw_ned_rad: float) -> tuple[float, float, float, float]:
    """Level attitude (roll = pitch = 0) at the given NED yaw, NED <- FRD."""
    return (math.cos(0.5 * yaw_ned_rad), 0.0, 0.0, math.sin(0.5 * yaw_ned_rad))


# ------------------------------------------------------------------------------------------------------ controllers

@dataclass(frozen=True)
class InnerLoopGains:
    """OURS, see the module docstring. Units: 1/s for P gains, 1/s^2 for the rate integrators, rad/s for limits."""

    # OURS: attitude P 60/60/15 and rate bandwidth 200/200/80 rad/s, not PX4's 6.5/6.5/2.8 and ~20 rad/s: the
    # paper's position loop stiffens as its envelope tightens, and 60/200 is the softest pair measured that flies
    # both personalities through the t = 30 s jump (docs/results/comparison.md, "Over MAVLink": "The attitude loop these outputs need").
    # Settable as MC_ROLL_P, MC_PITCH_P, MC_YAW_P (ATC_ANG_*_P), SIM_RATE_BW_RP, SIM_RATE_BW_Y, MC_*RATE_MAX
    # (ATC_RATE_*_MAX).
    attitude_p: tuple[float, float, float] = (60.0, 60.0, 15.0)  # PX4 names: MC_ROLL_P, MC_PITCH_P, MC_YAW_P
    yaw_weight: float = 0.4  # PX4 MC_YAW_WEIGHT
    rate_max_rad_s: tuple[float, float, float] = (math.radians(220), math.radians(220), math.radians(200))
    rate_bandwidth: tuple[float, float, float] = (200.0, 200.0, 80.0)  # rate loop P, alpha = K (omega_sp - omega)
    rate_integral: tuple[float, float, float] = (5.0, 5.0, 2.0)  # PI integral gain
    integral_limit_rad_s2: float = 10.0  # PX4 MC_*R_INT_LIM analogue (in angular acceleration)


def lag_limited_gains(motor_time_constant_s: float, gains: InnerLoopGains = InnerLoopGains()
                      ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(attitude P, rate bandwidth), each [roll, pitch, yaw], for a vehicle whose actuators lag by
    ``motor_time_constant_s`` (the plant's first-order lag; 0 = none: ``gains`` unchanged).

    OURS: the rate bandwidth at most 1 / tau (the loop then crosses over near the lag's corner, about 45 deg of phase
    margin) and the attitude P at most a quarter of it (damping ratio sqrt(bandwidth / (4 P)) = 1, as the defaults
    are sized). The defaults (200 rad/s, 60 1/s) against a 25 ms lag (the x500's) hold the vehicle in a saturated
    limit cycle (every step saturated, 17 deg of tilt, in hold and land); 40 rad/s and 10 1/s hold it within 4 deg."""
    bw, p = tuple(gains.rate_bandwidth), tuple(gains.attitude_p)
    if motor_time_constant_s <= 0:
        return p, bw
    cap = 1.0 / motor_time_constant_s
    bw = tuple(min(b, cap) for b in bw)
    return tuple(min(pi, b / 4.0) for pi, b in zip(p, bw)), bw


class AttitudeRateController:
    """Attitude (quaternion) -> body-rate setpoint -> torque, as PX4's mc_att_control + mc_rate_control."""

    def __init__(self, inertia_kg_m2, torque_max_N_m, gains: InnerLoopGains = InnerLoopGains()):
        self.J = np.asarray(inertia_kg_m2, float)
        self.torque_max = np.asarray(torque_max_N_m, float)
        self.gains = gains
        self.integral = np.zeros(3)  # rad/s^2, FRD
        self.last_rate_sp_frd = np.zeros(3)
        self.last_q_sp: tuple[float, float, float, float] | None = None
        self._rate_max = np.asarray(gains.rate_max_rad_s, float)
        self._kp_rate = np.asarray(gains.rate_bandwidth, float)
        self._ki_rate = np.asarray(gains.rate_integral, float)
        # the kernels' constants (fixed, as the arrays above are, for the controller's life: a parameter change
        # builds a new controller)
        self._attitude_consts = _attitude_consts(gains)
        self._rate_consts = _rate_consts(self._rate_max, self._kp_rate, self._ki_rate, self.J, self.torque_max,
                                         gains.integral_limit_rad_s2)
        self._own_rate_loop = type(self).rates_to_torque is AttitudeRateController.rates_to_torque
        # the kernels' compiled entries (offboard.jit.compiled_entry): every argument is a float, a bool, a tuple of
        # floats or one of the two float64 arrays above (the integrators are only ever written in place)
        self._attitude_law = compiled_entry(attitude_rates_kernel, (1.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 0.0,
                                            self._attitude_consts)
        self._rate_law = compiled_entry(rate_loop_kernel, (0.0, 0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), np.zeros(3),
                                        self._rate_consts, 0.001, False)

    def reset(self) -> None:
        self.integral[:] = 0.0

    def shape_rate_setpoint(self, rates_frd, dt_s: float):
        """A body-rate setpoint as the rate loop takes it (here unchanged; ArduCopter's stock loop slews it)."""
        return rates_frd

    def attitude_to_rates(self, q, q_sp, ff_frd=(0.0, 0.0, 0.0)) -> tuple[float, float, float]:
        """PX4 AttitudeControl::update: body-rate setpoint (FRD, rad/s) from current and desired NED<-FRD
        quaternions ([w, x, y, z], any sequence of 4 numbers). The law is :func:`attitude_rates_kernel`. Of the
        feed-forward ``ff_frd`` only the yaw rate is flown (PX4: the attitude setpoint's yaw_sp_move_rate)."""
        return self._attitude_law((float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                                     (float(q_sp[0]), float(q_sp[1]), float(q_sp[2]), float(q_sp[3])),
                                     float(ff_frd[2]), self._attitude_consts)

    def rates_to_torque(self, euler_rad, euler_rate_rad_s, rate_sp_frd, dt_s: float,
                        landed: bool = False) -> tuple[float, float, float]:
        """Rate loop: desired FRD angular acceleration -> paper torque channels (N m), saturated to tau_max; the
        rate integrators (:attr:`integral`) advance by ``dt_s``. The law is :func:`rate_loop_kernel`; the clipped
        rate setpoint is kept as :attr:`last_rate_sp_frd`."""
        t0, t1, t2, s0, s1, s2 = self._rate_law(
            (float(euler_rad[0]), float(euler_rad[1]), float(euler_rate_rad_s[0]), float(euler_rate_rad_s[1]),
             float(euler_rate_rad_s[2])), (float(rate_sp_frd[0]), float(rate_sp_frd[1]), float(rate_sp_frd[2])),
            self.integral, self._rate_consts, float(dt_s), bool(landed))
        self.last_rate_sp_frd = (s0, s1, s2)
        return t0, t1, t2

    def state_rates_to_torque(self, x, rate_sp_frd, dt_s: float, landed: bool = False):
        """:meth:`rates_to_torque` of the plant's state vector ``x`` (the paper's 12: Euler angles x[6:9], their
        rates x[9:12]). The rate loop of this class reads the elements straight into its kernel (two slices cost
        more than the law); a subclass with its own ``rates_to_torque`` gets the slices."""
        if not self._own_rate_loop:
            return self.rates_to_torque(x[6:9], x[9:12], rate_sp_frd, dt_s, landed)
        # (Python floats into the tuples: ndarray.item gives them at once, and a tuple of numpy scalars unboxes on a
        # slow path now and then, measured: p99 5.6 us against 2.6. The compiled entry refuses a tuple of another
        # length, so the setpoint the attitude law returned, a tuple of floats, goes in as it is)
        if type(x) is np.ndarray:
            state = (x.item(6), x.item(7), x.item(9), x.item(10), x.item(11))
        else:
            state = (float(x[6]), float(x[7]), float(x[9]), float(x[10]), float(x[11]))
        sp = rate_sp_frd if type(rate_sp_frd) is tuple else \
            (float(rate_sp_frd[0]), float(rate_sp_frd[1]), float(rate_sp_frd[2]))
        t0, t1, t2, s0, s1, s2 = self._rate_law(state, sp, self.integral, self._rate_consts, float(dt_s), bool(landed))
        self.last_rate_sp_frd = (s0, s1, s2)
        return t0, t1, t2


# The two laws of AttitudeRateController, compiled (issue 11: the rate loop runs every plant step, the attitude loop
# every ATTITUDE_LOOP_DIVIDER-th; in Python they cost the vehicle ~5 us a step). Every argument is a float, a bool,
# a tuple of floats or a float64 array the controller owns, so a call can never compile a second specialisation in
# flight. Their arithmetic is the Python form's, operation for operation (numba keeps IEEE order without fastmath;
# the maths functions are the C library's), so the compiled and the interpreted laws agree bit for bit
# (tests/test_inner_loop_floats.py checks it against ``.py_func``).

# the layout of attitude_rates_kernel's constants (the first index of each 3-vector: roll, pitch, yaw after it)
A_P, A_YAW_WEIGHT, A_RATE_MAX = 0, 3, 4
# the layout of rate_loop_kernel's constants (likewise)
R_RATE_MAX, R_KP, R_KI, R_J, R_TORQUE_MAX, R_INTEGRAL_LIMIT = 0, 3, 6, 9, 12, 15


def _attitude_consts(gains: InnerLoopGains) -> np.ndarray:
    """attitude_rates_kernel's constants (``A_*``): P (3: roll, pitch, yaw), yaw weight, rate max (3)."""
    return np.array(list(gains.attitude_p) + [gains.yaw_weight] + list(gains.rate_max_rad_s), float)


def _rate_consts(rate_max, kp, ki, inertia, torque_max, integral_limit) -> np.ndarray:
    """rate_loop_kernel's constants (``R_*``): rate max (3), rate P (3), rate I (3), J (3), tau_max (3), integral
    limit."""
    return np.array([*rate_max, *kp, *ki, *inertia, *torque_max, integral_limit], float)


@jitable
def _clip(v, lo, hi):
    """np.clip of one float (NaN stays NaN)."""
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@njit
def attitude_rates_kernel(q, q_sp, yaw_rate_ff_frd, c):
    """PX4 AttitudeControl::update (reduced "tilt first" error, yaw weight, P gain, rate limits) on NED <- FRD
    quaternions q, q_sp (tuples w, x, y, z); ``c`` from :func:`_attitude_consts`. Returns the FRD rate setpoint."""
    e_z = _dcm_z(q)
    e_z_d = _dcm_z(q_sp)
    qd_red = _quat_between(e_z, e_z_d)
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = q_sp  # 180 deg tilt error: use the full setpoint
    else:
        qd_red = quat_multiply(qd_red, q)
    q_mix = quat_multiply(quat_conjugate(qd_red), q_sp)
    if q_mix[0] < 0.0:
        q_mix = (-q_mix[0], -q_mix[1], -q_mix[2], -q_mix[3])
    w0 = max(-1.0, min(1.0, q_mix[0]))
    w3 = max(-1.0, min(1.0, q_mix[3]))
    yw = c[A_YAW_WEIGHT]
    qd = quat_multiply(qd_red, (math.cos(yw * math.acos(w0)), 0.0, 0.0, math.sin(yw * math.asin(w3))))
    qe = quat_multiply(quat_conjugate(q), qd)
    sgn = 1.0 if qe[0] >= 0.0 else -1.0
    # PX4 divides the yaw gain by the yaw weight so the full setpoint is tracked at the nominal yaw gain
    kyaw = c[A_P + 2] / yw if yw > 1e-4 else c[A_P + 2]
    r0 = 2.0 * sgn * qe[1] * c[A_P]
    r1 = 2.0 * sgn * qe[2] * c[A_P + 1]
    r2 = 2.0 * sgn * qe[3] * kyaw + yaw_rate_ff_frd
    m0, m1, m2 = c[A_RATE_MAX], c[A_RATE_MAX + 1], c[A_RATE_MAX + 2]
    return _clip(r0, -m0, m0), _clip(r1, -m1, m1), _clip(r2, -m2, m2)


@njit
def rate_loop_kernel(euler_state, rate_sp, integral, c, dt_s, landed):
    """Rate loop (PX4 mc_rate_control as a PI on the FRD rate error, K = the rate bandwidth) and the model-based
    inverse tau = J W^-1(Theta) alpha_body: the paper's torque channels act on the Euler accelerations (eq. 1).
    ``euler_state`` = (phi, theta (rad), dphi, dtheta, dpsi (rad/s)), of the plant state; ``rate_sp`` the FRD rate
    setpoint (3, rad/s): tuples of floats. ``integral`` (rad/s^2, FRD) is advanced in place, with anti-windup on the
    saturated axes and reset while landed; ``c`` from :func:`_rate_consts`. Returns (tau (3, N m, saturated), the
    clipped rate setpoint (3))."""
    phi, theta, dphi, dtheta, dpsi = euler_state
    sp0 = _clip(rate_sp[0], -c[R_RATE_MAX], c[R_RATE_MAX])
    sp1 = _clip(rate_sp[1], -c[R_RATE_MAX + 1], c[R_RATE_MAX + 1])
    sp2 = _clip(rate_sp[2], -c[R_RATE_MAX + 2], c[R_RATE_MAX + 2])
    # the ZYX kinematics W dTheta/dt, FLU -> FRD (frames.paper_rates_to_frd_body_rates)
    sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    r0 = dphi - dpsi * sth
    r1 = -(dtheta * cphi + dpsi * sphi * cth)
    r2 = -(-dtheta * sphi + dpsi * cphi * cth)
    e0, e1, e2 = sp0 - r0, sp1 - r1, sp2 - r2
    if landed:
        integral[0] = 0.0  # PX4 resets the rate integrators while landed
        integral[1] = 0.0
        integral[2] = 0.0
    i0, i1, i2 = integral[0], integral[1], integral[2]
    # body FRD angular acceleration (FLU: p, -q, -r) -> Euler accelerations (frames.frd_body_rates_to_paper_rates)
    p = c[R_KP] * e0 + i0
    q = -(c[R_KP + 1] * e1 + i1)
    r = -(c[R_KP + 2] * e2 + i2)
    tth = math.tan(theta)
    t0 = c[R_J] * (p + q * sphi * tth + r * cphi * tth)
    t1 = c[R_J + 1] * (q * cphi - r * sphi)
    t2 = c[R_J + 2] * ((q * sphi + r * cphi) / cth)
    if not landed:
        # anti-windup: integrate only the axes that are not saturated; min(max(v, -lim), lim) as Python's
        lim = c[R_INTEGRAL_LIMIT]
        if -c[R_TORQUE_MAX] < t0 < c[R_TORQUE_MAX]:
            integral[0] = _python_min_max(i0 + c[R_KI] * e0 * dt_s, lim)
        if -c[R_TORQUE_MAX + 1] < t1 < c[R_TORQUE_MAX + 1]:
            integral[1] = _python_min_max(i1 + c[R_KI + 1] * e1 * dt_s, lim)
        if -c[R_TORQUE_MAX + 2] < t2 < c[R_TORQUE_MAX + 2]:
            integral[2] = _python_min_max(i2 + c[R_KI + 2] * e2 * dt_s, lim)
    m0, m1, m2 = c[R_TORQUE_MAX], c[R_TORQUE_MAX + 1], c[R_TORQUE_MAX + 2]
    return (_clip(t0, -m0, m0), _clip(t1, -m1, m1), _clip(t2, -m2, m2), sp0, sp1, sp2)


@jitable
def _python_min_max(v, lim):
    """``min(max(v, -lim), lim)`` with Python's semantics (a NaN v stays NaN)."""
    if -lim > v:
        v = -lim
    if lim < v:
        v = lim
    return v


def warm_up() -> None:
    """Compile the two kernels (or load them from numba's cache) before a vehicle flies: a compile at the first
    offboard setpoint would stall a lockstep client past its state timeout. A controller does it as it is made (its
    compiled entries), so this makes one on scratch numbers."""
    AttitudeRateController((0.01, 0.01, 0.02), (1.0, 1.0, 0.5))


@dataclass(frozen=True)
class PositionGains:
    """OURS: PX4 multicopter position-control defaults (MPC_XY_P, MPC_Z_P, MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC,
    MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC, MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN, MPC_TILTMAX_AIR)."""

    pos_p: tuple[float, float, float] = (0.95, 0.95, 1.0)
    vel_p: tuple[float, float, float] = (1.8, 1.8, 4.0)
    vel_i: tuple[float, float, float] = (0.4, 0.4, 2.0)
    vel_max_xy_m_s: float = 12.0
    vel_max_up_m_s: float = 3.0
    vel_max_down_m_s: float = 1.5
    tilt_max_rad: float = math.radians(45.0)
    integral_limit_m_s2: float = 3.0


class PositionHold:
    """Position or vertical-velocity control in the paper frame -> (thrust_N, desired Euler angles).

    ``update(state, p_sp, yaw_sp, vz_sp=None)``: with ``p_sp`` a 3-vector the vehicle holds that position; with
    ``vz_sp`` given, z tracks that climb rate and x, y are left free (zero horizontal acceleration demand, level).
    """

    def __init__(self, mass_kg: float, gravity_m_s2: float, thrust_max_N: float, gains: PositionGains = PositionGains()):
        self.m, self.g, self.fmax = mass_kg, gravity_m_s2, thrust_max_N
        self.gains = gains
        self.integral = np.zeros(3)
        self._euler = np.zeros(3)

    def reset(self) -> None:
        self.integral[:] = 0.0

    def update(self, x: np.ndarray, p_sp, yaw_sp: float, dt_s: float, vz_sp: float | None = None,
               hold_xy: bool = True) -> tuple[float, np.ndarray]:
        g = self.gains
        p, v = x[0:3], x[3:6]
        v_sp = np.zeros(3)
        if p_sp is not None:
            v_sp = np.asarray(g.pos_p) * (np.asarray(p_sp, float) - p)
        if vz_sp is not None:
            v_sp[2] = vz_sp
        vxy = math.hypot(v_sp[0], v_sp[1])
        if vxy > g.vel_max_xy_m_s:
            v_sp[0:2] *= g.vel_max_xy_m_s / vxy
        v_sp[2] = min(max(v_sp[2], -g.vel_max_down_m_s), g.vel_max_up_m_s)
        err = v_sp - v
        if not hold_xy:
            err[0:2] = 0.0
        acc = np.asarray(g.vel_p) * err + self.integral
        self.integral += np.asarray(g.vel_i) * err * dt_s
        np.clip(self.integral, -g.integral_limit_m_s2, g.integral_limit_m_s2, out=self.integral)
        # tilt limit: horizontal demand at most tan(tilt_max) * (a_z + g)
        azg = max(acc[2] + self.g, MIN_VERTICAL_ACC_M_S2)
        hmax = math.tan(g.tilt_max_rad) * azg
        h = math.hypot(acc[0], acc[1])
        if h > hmax:
            acc[0:2] *= hmax / h
        thrust = thrust_to_attitude(acc, yaw_sp, self.m, self.g, self._euler)
        # the thrust is along the tilted body axis; the plant's z dynamics then see
        # thrust * cos(phi) cos(theta) = m (a_z + g)
        return min(thrust, self.fmax), self._euler.copy()
