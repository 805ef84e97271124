"""PX4's multicopter attitude and rate controllers in the paper frame, for the ``px4-pos`` yardstick (``px4_pos.py``).

Pure maths on floats and float tuples (no I/O); every function is ``jitable``: plain Python for a Python caller (the
tests), compiled into ``px4_pos.px4_step`` (one numba kernel a step). Sources, PX4/PX4-Autopilot:

* ``src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp``, ``AttitudeControl::update`` and
  ``setProportionalGain``: the "tilt first" quaternion P law. The reduced attitude qd_red turns the body z axis onto
  the desired one by the shortest rotation; the remaining yaw rotation is scaled by MC_YAW_WEIGHT; the error
  qe = q^-1 qd gives the body-rate setpoint 2 sign(qe_w) qe_xyz .* [MC_ROLL_P, MC_PITCH_P, MC_YAW_P / MC_YAW_WEIGHT],
  plus the yaw-rate feed-forward (the world z axis in the body frame times the yaw speed), limited to MC_*RATE_MAX.
  The newest PX4 main also smooths the setpoint through a reference model (MC_REF_W_N); that is left out here: the
  classic law, as PX4 1.14-1.15 ship it.
* ``src/lib/rate_control/rate_control.cpp``, ``RateControl::update`` / ``updateIntegral``: torque = P e + I - D
  d(omega)/dt + FF omega_sp with P, I, D = MC_*RATE_K x MC_*RATE_P/I/D; the integral grows by i_factor I e dt with
  i_factor = max(0, 1 - (e / 400 deg/s)^2), is clamped to MC_*_INT_LIM and frozen in the direction of a saturated
  output. ``src/modules/mc_rate_control/MulticopterRateControl.cpp``: the D term's input is the gyro derivative,
  low-passed (IMU_DGYRO_CUTOFF); the yaw torque is low-passed at MC_YAW_TQ_CUTOFF.

Frames. The paper frame is ENU world / FLU body with ZYX Euler angles (docs/design.md §4). PX4 computes in NED / FRD, but the
two are related by fixed rotations (ENU->NED and FLU->FRD are both proper rotations by pi), so the quaternion law above
and the per-axis PID, with equal roll and pitch gains and limits symmetric in sign, give the same body rates and
torques up to that fixed map: we evaluate them directly in ENU / FLU. The ZYX kinematics between Euler rates and
body rates is written out here (the formulas of ``offboard.model.frames.euler_rates_to_body_rates`` and its inverse):
``offboard.control`` may not import ``offboard.model`` (tests/test_import_rules.py), and the hot path wants floats.

Torque units. PX4's rate gains are *normalised*: the output is a torque command in -1..1 per axis, 1 being the full
authority of the mixer on that axis. Here 1 is the model's ``torque_max_N_m`` on that axis (the controller's belief
of its authority, (4)), so MC_ROLLRATE_P = 0.15 means 0.15 tau_max,x N m per rad/s, i.e. an angular-acceleration
gain of 0.15 tau_max,x / J_x 1/s (paper frame 9.6 1/s, x500 15.3 1/s; PX4's x500 is tuned to about that). The body
torque tau_b = u .* tau_max is then expressed in the paper's torque channels, which act on the Euler accelerations
(eq. 1: J_i dd Theta_i = tau_i + ...): tau = J .* W^-1(phi, theta) (tau_b ./ J), the Euler accelerations of the body
angular acceleration tau_b / J, times J (the W-dot term is neglected, as an autopilot's rate loop models none). Near
level W = I, so tau = tau_b. simbridge's stock PX4 loop maps its normalised torque the same way (with the mixer's
authority in place of tau_max). The result is saturated by (4) by the caller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..jit import jitable

__all__ = ["PX4AttitudeParams", "euler_to_quaternion", "quaternion_between", "attitude_rates",
           "euler_rates_to_body_rates", "body_rates_to_euler_rates", "RateController", "lowpass_gain", "rate_step",
           "RATE_STATE_SIZE"]

I_FACTOR_RATE_RAD_S = math.radians(400.0)  # rate_control.cpp updateIntegral: i_factor = 1 - (e / radians(400))^2
MIN_COS_THETA = 1e-3  # OURS: W^-1 is singular at theta = +-pi/2 (Assumption 3 excludes it); |cos theta| kept above
# the rate loop's state (rate_step): integral (3, normalised torque), low-passed gyro derivative (3, rad/s^2), last
# rate (3) and whether there is one, the low-passed yaw command and whether it started, the last command u (3)
RS_INT, RS_ACC, RS_PREV, RS_HAS_PREV, RS_YAW, RS_YAW_STARTED, RS_U = 0, 3, 6, 9, 10, 11, 12
RATE_STATE_SIZE = 15


@dataclass(frozen=True)
class PX4AttitudeParams:
    """mc_att_control and mc_rate_control parameters, stock defaults (mc_att_control_params.yaml,
    mc_rate_control_params.yaml at e87d6afa; IMU_DGYRO_CUTOFF from the sensors module). Per axis [roll, pitch, yaw]."""

    attitude_p: tuple[float, float, float] = (4.0, 4.0, 2.8)  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P (1/s)
    yaw_weight: float = 0.4  # MC_YAW_WEIGHT
    rate_max_rad_s: tuple[float, float, float] = (math.radians(220.0), math.radians(220.0), math.radians(200.0))
    # ^ MC_ROLLRATE_MAX, MC_PITCHRATE_MAX 220 deg/s, MC_YAWRATE_MAX 200 deg/s
    rate_p: tuple[float, float, float] = (0.15, 0.15, 0.2)  # MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P
    rate_i: tuple[float, float, float] = (0.2, 0.2, 0.1)  # MC_ROLLRATE_I, MC_PITCHRATE_I, MC_YAWRATE_I
    rate_d: tuple[float, float, float] = (0.003, 0.003, 0.0)  # MC_ROLLRATE_D, MC_PITCHRATE_D, MC_YAWRATE_D
    rate_ff: tuple[float, float, float] = (0.0, 0.0, 0.0)  # MC_ROLLRATE_FF, MC_PITCHRATE_FF, MC_YAWRATE_FF
    rate_k: tuple[float, float, float] = (1.0, 1.0, 1.0)  # MC_ROLLRATE_K, MC_PITCHRATE_K, MC_YAWRATE_K
    rate_int_lim: tuple[float, float, float] = (0.3, 0.3, 0.3)  # MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM
    yaw_torque_cutoff_hz: float = 2.0  # MC_YAW_TQ_CUTOFF
    dgyro_cutoff_hz: float = 30.0  # IMU_DGYRO_CUTOFF

    def attitude_constants(self) -> np.ndarray:
        """:func:`attitude_rates`'s constants: [MC_*_P (3), MC_YAW_WEIGHT, MC_*RATE_MAX (3)] (rad/s)."""
        return np.array([*self.attitude_p, self.yaw_weight, *self.rate_max_rad_s], float)

    def rate_constants(self, torque_max_N_m, inertia_kg_m2) -> np.ndarray:
        """:func:`rate_step`'s constants: K P, K I, K D, FF, integrator limits (3 each), the model's torque_max and
        J (3 each), IMU_DGYRO_CUTOFF, MC_YAW_TQ_CUTOFF."""
        k = self.rate_k
        return np.array([*(a * b for a, b in zip(k, self.rate_p)), *(a * b for a, b in zip(k, self.rate_i)),
                         *(a * b for a, b in zip(k, self.rate_d)), *self.rate_ff, *self.rate_int_lim,
                         *(float(v) for v in torque_max_N_m), *(float(v) for v in inertia_kg_m2),
                         self.dgyro_cutoff_hz, self.yaw_torque_cutoff_hz], float)


@jitable
def lowpass_gain(dt_s: float, cutoff_hz: float) -> float:
    """Per-step gain of a first-order low-pass (PX4 AlphaFilter::setCutoffFreq: dt / (dt + 1 / (2 pi f))); a cutoff
    <= 0 disables the filter (gain 1)."""
    if cutoff_hz <= 0.0:
        return 1.0
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


# ------------------------------------------------------------------------------------------ quaternions, kinematics
# Hamilton quaternions (w, x, y, z), world <- body, as float tuples.

@jitable
def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


@jitable
def _qconj(q):
    return (q[0], -q[1], -q[2], -q[3])


@jitable
def _qnormalise(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


@jitable
def _dcm_z(q):
    """Third column of R(q): the body z axis in the world frame (matrix::Quaternion::dcm_z)."""
    w, x, y, z = q
    return (2.0 * (w * y + x * z), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z)


@jitable
def euler_to_quaternion(phi: float, theta: float, psi: float):
    """ZYX Euler angles (paper frame) -> q = q_z(psi) q_y(theta) q_x(phi)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


@jitable
def quaternion_between(u, v):
    """The shortest rotation taking unit vector u onto v: matrix::Quaternion(src, dst) of PX4's matrix library
    (half-way solution; for opposite vectors a rotation by pi about an axis perpendicular to u; eps 1e-5)."""
    cx, cy, cz = u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and d < 0.0:
        a0, a1, a2 = abs(u[0]), abs(u[1]), abs(u[2])
        e0, e1, e2 = 0.0, 0.0, 1.0
        if a0 < a1:
            if a0 < a2:
                e0, e2 = 1.0, 0.0
        elif a1 < a2:
            e1, e2 = 1.0, 0.0
        cx, cy, cz = u[1] * e2 - u[2] * e1, u[2] * e0 - u[0] * e2, u[0] * e1 - u[1] * e0
        return _qnormalise((0.0, cx, cy, cz))
    return _qnormalise((d + 1.0, cx, cy, cz))  # |u| = |v| = 1


@jitable
def attitude_rates(q, q_sp, yaw_rate_ff: float, c):
    """AttitudeControl::update: the body-rate setpoint (FLU, rad/s) that turns attitude q toward q_sp (world <-
    body quaternions), with the yaw-rate feed-forward ``yaw_rate_ff`` (rad/s about the world z axis); ``c`` from
    :meth:`PX4AttitudeParams.attitude_constants`."""
    e_z, e_z_d = _dcm_z(q), _dcm_z(q_sp)
    qd_red = quaternion_between(e_z, e_z_d)
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = q_sp  # thrust axes opposite: full attitude control (PX4's corner case)
    else:
        qd_red = _qmul(qd_red, q)  # world-frame reduced desired attitude
    q_mix = _qmul(_qconj(qd_red), q_sp)  # the yaw rotation left, about body z
    if q_mix[0] < 0.0:  # canonicalize
        q_mix = (-q_mix[0], -q_mix[1], -q_mix[2], -q_mix[3])
    w0, w3 = min(max(q_mix[0], -1.0), 1.0), min(max(q_mix[3], -1.0), 1.0)
    yw = min(max(c[3], 0.0), 1.0)
    qd = _qmul(qd_red, (math.cos(yw * math.acos(w0)), 0.0, 0.0, math.sin(yw * math.asin(w3))))
    qe = _qmul(_qconj(q), qd)
    s = 2.0 if qe[0] >= 0.0 else -2.0  # 2 qe.canonical().imag()
    kyaw = c[2] / yw if yw > 1e-4 else c[2]  # setProportionalGain: the yaw gain compensates the weight
    w, x, y, z = q  # world z in the body frame: the third row of R(q), (q^-1).dcm_z()
    r0 = s * qe[1] * c[0] + 2.0 * (x * z - w * y) * yaw_rate_ff
    r1 = s * qe[2] * c[1] + 2.0 * (y * z + w * x) * yaw_rate_ff
    r2 = s * qe[3] * kyaw + (w * w - x * x - y * y + z * z) * yaw_rate_ff
    return (min(max(r0, -c[4]), c[4]), min(max(r1, -c[5]), c[5]), min(max(r2, -c[6]), c[6]))


@jitable
def euler_rates_to_body_rates(phi: float, theta: float, dphi: float, dtheta: float, dpsi: float):
    """ZYX kinematics, body rates (FLU) omega_b = W(phi, theta) dTheta/dt."""
    sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    return (dphi - dpsi * sth, dtheta * cphi + dpsi * sphi * cth, -dtheta * sphi + dpsi * cphi * cth)


@jitable
def body_rates_to_euler_rates(phi: float, theta: float, p: float, q: float, r: float):
    """W^-1: Euler rates from body rates (FLU); |cos theta| is kept >= MIN_COS_THETA (finite at the singularity)."""
    sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    if abs(cth) < MIN_COS_THETA:
        cth = MIN_COS_THETA if cth >= 0.0 else -MIN_COS_THETA
    tth = sth / cth
    return (p + q * sphi * tth + r * cphi * tth, q * cphi - r * sphi, (q * sphi + r * cphi) / cth)


# ------------------------------------------------------------------------------------------------------ rate loop

@jitable
def rate_step(rate, rate_sp, phi: float, theta: float, dt_s: float, rs, c):
    """RateControl::update (PID with K, FF) with MulticopterRateControl's filters, on FLU body rates (tuples, rad/s),
    in normalised torque; then the paper torque demand J .* W^-1 ((u .* tau_max) ./ J) (module docstring, "Torque
    units"), returned (3 floats, N m, before (4)). ``rs``: the state (RATE_STATE_SIZE, advanced in place over
    ``dt_s``; 0: no time passed, nothing filters or integrates); ``c``: :meth:`PX4AttitudeParams.rate_constants`."""
    if rs[RS_HAS_PREV] != 0.0 and dt_s > 0.0:  # the gyro derivative, low-passed (IMU_DGYRO_CUTOFF)
        a = lowpass_gain(dt_s, c[21])
        for i in range(3):
            rs[RS_ACC + i] += a * ((rate[i] - rs[RS_PREV + i]) / dt_s - rs[RS_ACC + i])
    for i in range(3):
        rs[RS_PREV + i] = rate[i]
    rs[RS_HAS_PREV] = 1.0
    e0, e1, e2 = rate_sp[0] - rate[0], rate_sp[1] - rate[1], rate_sp[2] - rate[2]
    u0 = c[0] * e0 + rs[RS_INT] - c[6] * rs[RS_ACC] + c[9] * rate_sp[0]
    u1 = c[1] * e1 + rs[RS_INT + 1] - c[7] * rs[RS_ACC + 1] + c[10] * rate_sp[1]
    u2 = c[2] * e2 + rs[RS_INT + 2] - c[8] * rs[RS_ACC + 2] + c[11] * rate_sp[2]
    if rs[RS_YAW_STARTED] == 0.0:
        rs[RS_YAW], rs[RS_YAW_STARTED] = u2, 1.0
    elif dt_s > 0.0:  # MC_YAW_TQ_CUTOFF
        rs[RS_YAW] += lowpass_gain(dt_s, c[22]) * (u2 - rs[RS_YAW])
    u0, u1, u2 = min(max(u0, -1.0), 1.0), min(max(u1, -1.0), 1.0), min(max(rs[RS_YAW], -1.0), 1.0)
    rs[RS_U], rs[RS_U + 1], rs[RS_U + 2] = u0, u1, u2
    d0, d1, d2 = body_rates_to_euler_rates(phi, theta, u0 * c[15] / c[18], u1 * c[16] / c[19], u2 * c[17] / c[20])
    tau = (c[18] * d0, c[19] * d1, c[20] * d2)
    if dt_s > 0.0:
        _integrate(rs, (e0, e1, e2), (u0, u1, u2), tau, dt_s, c)
    return tau


@jitable
def _integrate(rs, e, u, tau, dt_s: float, c) -> None:
    """updateIntegral: frozen in the direction of a saturated axis (the normalised command at +-1, or the paper
    channel at its limit (4)), i_factor, clamped to MC_*_INT_LIM; a non-finite result is not kept."""
    for i in range(3):
        ei = e[i]
        tm = c[15 + i]
        if u[i] >= 1.0 or tau[i] >= tm:
            ei = min(ei, 0.0)
        if u[i] <= -1.0 or tau[i] <= -tm:
            ei = max(ei, 0.0)
        f = ei / I_FACTOR_RATE_RAD_S
        f = max(0.0, 1.0 - f * f)
        v = rs[RS_INT + i] + f * c[3 + i] * ei * dt_s
        if math.isfinite(v):
            lim = c[12 + i]
            rs[RS_INT + i] = min(max(v, -lim), lim)


class RateController:
    """:func:`rate_step` with its own state, for Python callers (tests, tools): ``update(rate, rate_sp, phi, theta,
    dt_s)`` -> the paper torque demand; ``integral`` and ``u`` (the last normalised command) are views."""

    def __init__(self, par: PX4AttitudeParams, torque_max_N_m, inertia_kg_m2):
        self.c = par.rate_constants(torque_max_N_m, inertia_kg_m2)
        self.state = np.zeros(RATE_STATE_SIZE)
        self.integral = self.state[RS_INT:RS_INT + 3]
        self.u = self.state[RS_U:RS_U + 3]

    def reset(self) -> None:
        self.state[:] = 0.0

    def update(self, rate, rate_sp, phi: float, theta: float, dt_s: float):
        return rate_step(tuple(rate), tuple(rate_sp), phi, theta, dt_s, self.state, self.c)
