"""PX4's multicopter attitude and rate controllers in the paper frame, for the ``px4-pos`` yardstick (``px4_pos.py``).

Pure maths on Python floats (no I/O, no arrays on the hot path). Sources, PX4/PX4-Autopilot:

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

Frames. The paper frame is ENU world / FLU body with ZYX Euler angles (DESIGN 4). PX4 computes in NED / FRD, but the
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

__all__ = ["PX4AttitudeParams", "euler_to_quaternion", "quaternion_between", "attitude_rates",
           "euler_rates_to_body_rates", "body_rates_to_euler_rates", "RateController", "lowpass_gain"]

I_FACTOR_RATE_RAD_S = math.radians(400.0)  # rate_control.cpp updateIntegral: i_factor = 1 - (e / radians(400))^2
MIN_COS_THETA = 1e-3  # OURS: W^-1 is singular at theta = +-pi/2 (Assumption 3 excludes it); |cos theta| kept above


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


def lowpass_gain(dt_s: float, cutoff_hz: float) -> float:
    """Per-step gain of a first-order low-pass (PX4 AlphaFilter::setCutoffFreq: dt / (dt + 1 / (2 pi f))); a cutoff
    <= 0 disables the filter (gain 1)."""
    if cutoff_hz <= 0.0:
        return 1.0
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


# ------------------------------------------------------------------------------------------ quaternions, kinematics
# Hamilton quaternions (w, x, y, z), world <- body, as float tuples.

def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _qconj(q):
    return (q[0], -q[1], -q[2], -q[3])


def _qnormalise(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _dcm_z(q):
    """Third column of R(q): the body z axis in the world frame (matrix::Quaternion::dcm_z)."""
    w, x, y, z = q
    return (2.0 * (w * y + x * z), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z)


def euler_to_quaternion(phi: float, theta: float, psi: float):
    """ZYX Euler angles (paper frame) -> q = q_z(psi) q_y(theta) q_x(phi), w >= 0 not enforced."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def quaternion_between(u, v, eps: float = 1e-5):
    """The shortest rotation taking unit vector u onto v: matrix::Quaternion(src, dst) of PX4's matrix library
    (half-way solution; for opposite vectors a rotation by pi about an axis perpendicular to u)."""
    cx, cy, cz = u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    if math.sqrt(cx * cx + cy * cy + cz * cz) < eps and d < 0.0:
        a = (abs(u[0]), abs(u[1]), abs(u[2]))
        if a[0] < a[1]:
            e = (1.0, 0.0, 0.0) if a[0] < a[2] else (0.0, 0.0, 1.0)
        else:
            e = (0.0, 1.0, 0.0) if a[1] < a[2] else (0.0, 0.0, 1.0)
        cx, cy, cz = u[1] * e[2] - u[2] * e[1], u[2] * e[0] - u[0] * e[2], u[0] * e[1] - u[1] * e[0]
        return _qnormalise((0.0, cx, cy, cz))
    return _qnormalise((d + 1.0, cx, cy, cz))  # |u| = |v| = 1


def attitude_rates(q, q_sp, yaw_rate_ff: float, par: PX4AttitudeParams):
    """AttitudeControl::update: the body-rate setpoint (FLU, rad/s) that turns attitude q toward q_sp (world <-
    body quaternions), with the yaw-rate feed-forward ``yaw_rate_ff`` (rad/s about the world z axis)."""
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
    yw = min(max(par.yaw_weight, 0.0), 1.0)
    qd = _qmul(qd_red, (math.cos(yw * math.acos(w0)), 0.0, 0.0, math.sin(yw * math.asin(w3))))
    qe = _qmul(_qconj(q), qd)
    s = 2.0 if qe[0] >= 0.0 else -2.0  # 2 qe.canonical().imag()
    kp = par.attitude_p
    kyaw = kp[2] / yw if yw > 1e-4 else kp[2]  # setProportionalGain: the yaw gain compensates the weight
    w, x, y, z = q  # world z in the body frame: the third row of R(q), (q^-1).dcm_z()
    r0 = s * qe[1] * kp[0] + 2.0 * (x * z - w * y) * yaw_rate_ff
    r1 = s * qe[2] * kp[1] + 2.0 * (y * z + w * x) * yaw_rate_ff
    r2 = s * qe[3] * kyaw + (w * w - x * x - y * y + z * z) * yaw_rate_ff
    lim = par.rate_max_rad_s
    return (min(max(r0, -lim[0]), lim[0]), min(max(r1, -lim[1]), lim[1]), min(max(r2, -lim[2]), lim[2]))


def euler_rates_to_body_rates(phi: float, theta: float, dphi: float, dtheta: float, dpsi: float):
    """ZYX kinematics, body rates (FLU) omega_b = W(phi, theta) dTheta/dt."""
    sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    return (dphi - dpsi * sth, dtheta * cphi + dpsi * sphi * cth, -dtheta * sphi + dpsi * cphi * cth)


def body_rates_to_euler_rates(phi: float, theta: float, p: float, q: float, r: float):
    """W^-1: Euler rates from body rates (FLU); |cos theta| is kept >= MIN_COS_THETA (finite at the singularity)."""
    sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    if abs(cth) < MIN_COS_THETA:
        cth = MIN_COS_THETA if cth >= 0.0 else -MIN_COS_THETA
    tth = sth / cth
    return (p + q * sphi * tth + r * cphi * tth, q * cphi - r * sphi, (q * sphi + r * cphi) / cth)


# ------------------------------------------------------------------------------------------------------ rate loop

class RateController:
    """RateControl (PID with K, i_factor, integrator limits and saturation freeze) with MulticopterRateControl's
    filters, on FLU body rates, in normalised torque; :meth:`update` returns the paper-frame torque demand (N m,
    before (4)) for the model's ``torque_max`` and ``inertia`` (module docstring, "Torque units")."""

    def __init__(self, par: PX4AttitudeParams, torque_max_N_m, inertia_kg_m2):
        self.par = par
        self.kp = tuple(k * p for k, p in zip(par.rate_k, par.rate_p))
        self.ki = tuple(k * i for k, i in zip(par.rate_k, par.rate_i))
        self.kd = tuple(k * d for k, d in zip(par.rate_k, par.rate_d))
        self.tau_max = tuple(float(v) for v in torque_max_N_m)
        self.J = tuple(float(v) for v in inertia_kg_m2)
        self.reset()

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]  # normalised torque
        self.accel = [0.0, 0.0, 0.0]  # low-passed d(omega)/dt (rad/s^2)
        self.prev_rate: tuple[float, float, float] | None = None
        self.yaw_torque = 0.0  # low-passed yaw command
        self.yaw_started = False
        self.u = (0.0, 0.0, 0.0)  # the last normalised torque command, clipped to -1..1

    def update(self, rate, rate_sp, euler_phi: float, euler_theta: float, dt_s: float):
        """One step on the measured body rate ``rate`` and setpoint ``rate_sp`` (FLU tuples, rad/s) over ``dt_s``
        (0: no time passed, nothing integrates). Returns the paper torque demand (3 floats, N m)."""
        par = self.par
        if self.prev_rate is not None and dt_s > 0.0:  # the gyro derivative, low-passed (IMU_DGYRO_CUTOFF)
            a = lowpass_gain(dt_s, par.dgyro_cutoff_hz)
            for i in range(3):
                self.accel[i] += a * ((rate[i] - self.prev_rate[i]) / dt_s - self.accel[i])
        self.prev_rate = (rate[0], rate[1], rate[2])
        e = (rate_sp[0] - rate[0], rate_sp[1] - rate[1], rate_sp[2] - rate[2])
        ff, integ, acc = par.rate_ff, self.integral, self.accel
        u = [self.kp[i] * e[i] + integ[i] - self.kd[i] * acc[i] + ff[i] * rate_sp[i] for i in range(3)]
        if not self.yaw_started:
            self.yaw_torque, self.yaw_started = u[2], True
        elif dt_s > 0.0:  # MC_YAW_TQ_CUTOFF
            self.yaw_torque += lowpass_gain(dt_s, par.yaw_torque_cutoff_hz) * (u[2] - self.yaw_torque)
        u[2] = self.yaw_torque
        u = [min(max(v, -1.0), 1.0) for v in u]
        self.u = (u[0], u[1], u[2])
        tau = self.to_paper_torque(u, euler_phi, euler_theta)
        if dt_s > 0.0:
            self._integrate(e, u, tau, dt_s)
        return tau

    def to_paper_torque(self, u, phi: float, theta: float):
        """Normalised body torque -> the paper's torque channels: J .* W^-1 ((u .* tau_max) ./ J)."""
        tm, J = self.tau_max, self.J
        ax, ay, az = u[0] * tm[0] / J[0], u[1] * tm[1] / J[1], u[2] * tm[2] / J[2]
        d0, d1, d2 = body_rates_to_euler_rates(phi, theta, ax, ay, az)
        return (J[0] * d0, J[1] * d1, J[2] * d2)

    def _integrate(self, e, u, tau, dt_s: float) -> None:
        """updateIntegral: frozen in the direction of a saturated axis (the normalised command at +-1, or the
        paper channel at its limit (4)), i_factor, clamped to MC_*_INT_LIM; a non-finite result is not kept."""
        lim = self.par.rate_int_lim
        for i in range(3):
            ei = e[i]
            if u[i] >= 1.0 or tau[i] >= self.tau_max[i]:
                ei = min(ei, 0.0)
            if u[i] <= -1.0 or tau[i] <= -self.tau_max[i]:
                ei = max(ei, 0.0)
            f = ei / I_FACTOR_RATE_RAD_S
            f = max(0.0, 1.0 - f * f)
            v = self.integral[i] + f * self.ki[i] * ei * dt_s
            if math.isfinite(v):
                self.integral[i] = min(max(v, -lim[i]), lim[i])
