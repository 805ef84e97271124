"""The stock autopilots' attitude and rate loops (``[simbridge] inner_loop = "stock"``, the airframe files' profile).

Both output a **normalised torque** (-1..1 per axis, FRD), as the real ones do; the autopilot's mixer normalisation
(:func:`offboard.model.rotors.normalised_torque_authority`) turns it into newton metres, and the plant's rotors
(``rotor_layout``) saturate it. The interface is :class:`offboard.model.inner_loops.AttitudeRateController`'s
(``attitude_to_rates`` at the attitude-loop rate, ``rates_to_torque`` every plant step).

* :class:`PX4StockLoop` - ``mc_att_control`` (``AttitudeControl.cpp``: tilt-first quaternion error with
  MC_YAW_WEIGHT, MC_ROLL_P / MC_PITCH_P / MC_YAW_P, rate limits MC_*RATE_MAX) and ``mc_rate_control``
  (``rate_control.cpp``: torque = K P e + I - K D d(omega)/dt + FF omega_sp, the integral K I e with PX4's i_factor
  1 - (e / 400 deg/s)^2, limited to MC_*_INT_LIM and frozen in the direction of a saturated axis; the D term on the
  rate derivative low-passed at IMU_DGYRO_CUTOFF; the yaw torque low-passed at MC_YAW_TQ_CUTOFF).
* :class:`ArduCopterStockLoop` - ``AC_AttitudeControl``: the attitude target shaped by ATC_INPUT_TC and the
  acceleration limits ATC_ACCEL_*_MAX (``input_shaping_angle``, ``sqrt_controller``), angle P ATC_ANG_*_P through
  ``sqrt_controller`` with half the acceleration limit (clamped to 40..720 deg/s^2 roll/pitch, 10..120 yaw), the
  shaped rate as feed-forward, rate limits ATC_RATE_*_MAX; the rate PIDs ``AC_PID`` (ATC_RAT_*_P/I/D/FF/IMAX, FLTT
  on the target, FLTE on the error, FLTD on the derivative; the integrator held while the output saturates).

Defaults and sources: :data:`STOCK_PARAM_DEFAULTS` below (simbridge's STOCK_PARAMS), docs/airframes.md section 4. Simplifications (OURS):
ArduCopter's attitude error is the full quaternion error (no separate thrust-vector/heading split), its body-rate
setpoints are slewed by the acceleration limits but not integrated into an attitude target, and PX4's integrator
freezes on |torque| >= 1 (the allocator's saturation flags are not modelled separately).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import frames
from .rotors import normalised_torque_authority

from .inner_loops import AttitudeRateController, InnerLoopGains, quat_conjugate, quat_multiply, quat_normalise

__all__ = ["PX4RateGains", "PX4StockLoop", "ArduCopterGains", "ArduCopterStockLoop", "sqrt_controller",
           "lowpass_alpha", "STOCK_PARAM_DEFAULTS", "ATTITUDE_P_PARAMS", "RATE_MAX_PARAMS", "ATTITUDE_LOOP_DIVIDER",
           "px4_stock_loop", "ardupilot_stock_loop", "stock_loop", "stock_defaults", "mixer_authority",
           "AutopilotInnerLoop"]

# OURS: the attitude loop runs every 4th plant step (250 Hz, PX4's usual attitude-estimate rate); the rate loop
# runs every step (1 kHz). simbridge's autopilot and the offline loop (offboard.sim) both step the loops so.
ATTITUDE_LOOP_DIVIDER = 4

# each personality's names of the attitude P gains and the body-rate limits (roll, pitch, yaw)
ATTITUDE_P_PARAMS = {"px4": ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P"),
                     "ardupilot": ("ATC_ANG_RLL_P", "ATC_ANG_PIT_P", "ATC_ANG_YAW_P")}
RATE_MAX_PARAMS = {"px4": ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX"),
                   "ardupilot": ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX")}
# deg/s: PX4's defaults; ArduCopter's are 0 (none), OURS: PX4's values (simbridge.options.DEFAULT_PARAMS)
RATE_MAX_DEFAULTS_DEG_S = (220.0, 220.0, 200.0)


def _rate_axis(prefix: str, p: float, i: float, d: float, int_lim_name: str) -> dict:
    return {f"{prefix}_P": p, f"{prefix}_I": i, f"{prefix}_D": d, f"{prefix}_FF": 0.0, f"{prefix}_K": 1.0,
            int_lim_name: 0.3}


def _ap_rate_axis(axis: str, p: float, i: float, d: float, flt_e: float, flt_d: float) -> dict:
    n = f"ATC_RAT_{axis}"
    return {f"{n}_P": p, f"{n}_I": i, f"{n}_D": d, f"{n}_FF": 0.0, f"{n}_IMAX": 0.5, f"{n}_FLTT": 20.0,
            f"{n}_FLTE": flt_e, f"{n}_FLTD": flt_d}


# The stock profile ([simbridge] inner_loop = "stock", the airframe files'): the autopilots' own defaults, the one
# table (simbridge.options.STOCK_PARAMS gives them their MAVLink types).
# PX4: mc_att_control_params.yaml and mc_rate_control_params.yaml @e87d6afa (docs/airframes.md section 4; the rate
# yaml re-read for this table: MC_YAW_TQ_CUTOFF 2 Hz); IMU_DGYRO_CUTOFF 30 Hz (PX4 sensors, the D-term input's
# first-order low-pass). ArduCopter: AC_AttitudeControl.h @00f51f63 (ATC_ANG_*_P 4.5, ATC_ACCEL_R/P/Y_MAX 110000 /
# 110000 / 27000 cdeg/s^2, ATC_INPUT_TC 0.15 s = AC_ATTITUDE_CONTROL_INPUT_TC_DEFAULT), AC_AttitudeControl_Multi.h
# @05ae9d2f (ATC_RAT_RLL/PIT P 0.135, I 0.135, D 0.0036, IMAX 0.5, 20 Hz on the target and the derivative;
# ATC_RAT_YAW P 0.18, I 0.018, D 0, IMAX 0.5, 20 Hz on the target, 2.5 Hz on the error). ArduPilot SITL's
# copter.parm halves the yaw gains (0.09 / 0.009); we keep the code defaults, one table for every frame.
STOCK_PARAM_DEFAULTS = {
    "px4": {
        "MC_ROLL_P": 4.0, "MC_PITCH_P": 4.0, "MC_YAW_P": 2.8,  # 1/s
        "MC_YAW_WEIGHT": 0.4,
        **_rate_axis("MC_ROLLRATE", 0.15, 0.2, 0.003, "MC_RR_INT_LIM"),
        **_rate_axis("MC_PITCHRATE", 0.15, 0.2, 0.003, "MC_PR_INT_LIM"),
        **_rate_axis("MC_YAWRATE", 0.2, 0.1, 0.0, "MC_YR_INT_LIM"),
        "MC_YAW_TQ_CUTOFF": 2.0,   # Hz, low-pass of the yaw torque
        "IMU_DGYRO_CUTOFF": 30.0,  # Hz, low-pass of the D term's rate derivative
    },
    "ardupilot": {
        "ATC_ANG_RLL_P": 4.5, "ATC_ANG_PIT_P": 4.5, "ATC_ANG_YAW_P": 4.5,
        **_ap_rate_axis("RLL", 0.135, 0.135, 0.0036, 0.0, 20.0),
        **_ap_rate_axis("PIT", 0.135, 0.135, 0.0036, 0.0, 20.0),
        **_ap_rate_axis("YAW", 0.18, 0.018, 0.0, 2.5, 0.0),
        "ATC_ACCEL_R_MAX": 110000.0, "ATC_ACCEL_P_MAX": 110000.0,  # cdeg/s^2
        "ATC_ACCEL_Y_MAX": 27000.0,
        "ATC_INPUT_TC": 0.15,      # s, attitude target shaping
    },
}

I_FACTOR_RATE_RAD_S = math.radians(400.0)  # rate_control.cpp: i_factor = 1 - (e / radians(400))^2
AC_ACCEL_RP_MIN, AC_ACCEL_RP_MAX = math.radians(40.0), math.radians(720.0)  # AC_AttitudeControl.h
AC_ACCEL_Y_MIN, AC_ACCEL_Y_MAX = math.radians(10.0), math.radians(120.0)


def lowpass_alpha(dt_s: float, cutoff_hz: float) -> float:
    """First-order low-pass gain per step (AP ``calc_lowpass_alpha_dt``, PX4's ``AlphaFilter`` from a cutoff);
    a cutoff <= 0 disables the filter (alpha 1)."""
    if cutoff_hz <= 0.0:
        return 1.0
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (dt_s + rc)


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt_s: float) -> float:
    """ArduPilot ``AP_Math/control.cpp sqrt_controller``: P inside error < lim / p^2, a square root (constant
    deceleration) outside; never overshoots the error in one step."""
    if second_ord_lim <= 0.0 or p == 0.0:
        rate = error * p
    else:
        linear_dist = second_ord_lim / (p * p)
        if error > linear_dist:
            rate = math.sqrt(2.0 * second_ord_lim * (error - linear_dist / 2.0))
        elif error < -linear_dist:
            rate = -math.sqrt(2.0 * second_ord_lim * (-error - linear_dist / 2.0))
        else:
            rate = error * p
    if dt_s > 0.0:
        lim = abs(error) / dt_s
        rate = min(max(rate, -lim), lim)
    return rate


def _rotation_vector(q) -> np.ndarray:
    """Axis * angle of a unit quaternion (shortest way)."""
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return np.array([2.0 * x, 2.0 * y, 2.0 * z])
    angle = 2.0 * math.atan2(s, w)
    return np.array([x, y, z]) * (angle / s)


def _quat_from_rotation_vector(v) -> tuple[float, float, float, float]:
    a = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if a < 1e-12:
        return quat_normalise((1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]))
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), v[0] * s, v[1] * s, v[2] * s)


class _NormalisedTorqueLoop(AttitudeRateController):
    """Shared: FRD normalised torque -> paper torque channels through the mixer authority (N m per unit)."""

    def __init__(self, inertia_kg_m2, authority_N_m, gains: InnerLoopGains, dt_s: float):
        super().__init__(inertia_kg_m2, np.full(3, np.inf), gains)
        self.authority = np.asarray(authority_N_m, float)
        self.dt_s = float(dt_s)
        self.last_torque_norm = np.zeros(3)

    def to_paper_torque(self, euler_rad, torque_norm_frd: np.ndarray) -> np.ndarray:
        """tau_paper = J W^-1 (tau_body / J): the body torque's Euler accelerations, times J (the plant's form)."""
        self.last_torque_norm = torque_norm_frd
        alpha_frd = torque_norm_frd * self.authority / self.J
        return self.J * frames.frd_body_rates_to_paper_rates(euler_rad, alpha_frd)


@dataclasses.dataclass(frozen=True)
class PX4RateGains:
    """mc_rate_control parameters, per axis [roll, pitch, yaw] (the parallel form, K scaling P, I and D)."""

    p: tuple[float, float, float] = (0.15, 0.15, 0.2)  # MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P
    i: tuple[float, float, float] = (0.2, 0.2, 0.1)  # MC_*RATE_I
    d: tuple[float, float, float] = (0.003, 0.003, 0.0)  # MC_*RATE_D
    ff: tuple[float, float, float] = (0.0, 0.0, 0.0)  # MC_*RATE_FF
    k: tuple[float, float, float] = (1.0, 1.0, 1.0)  # MC_*RATE_K
    int_lim: tuple[float, float, float] = (0.3, 0.3, 0.3)  # MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM
    yaw_torque_cutoff_hz: float = 2.0  # MC_YAW_TQ_CUTOFF
    dgyro_cutoff_hz: float = 30.0  # IMU_DGYRO_CUTOFF


class PX4StockLoop(_NormalisedTorqueLoop):
    """PX4's attitude P (the parent's ``attitude_to_rates``) and rate PID with K, in normalised torque."""

    def __init__(self, inertia_kg_m2, authority_N_m, gains: InnerLoopGains, rate: PX4RateGains, dt_s: float):
        super().__init__(inertia_kg_m2, authority_N_m, gains, dt_s)
        self.rate = rate
        k = np.asarray(rate.k, float)
        self._kp, self._ki, self._kd = k * rate.p, k * rate.i, k * rate.d
        self._ff, self._lim = np.asarray(rate.ff, float), np.asarray(rate.int_lim, float)
        self._a_d = lowpass_alpha(self.dt_s, rate.dgyro_cutoff_hz)
        self._a_yaw = lowpass_alpha(self.dt_s, rate.yaw_torque_cutoff_hz)
        self.reset()

    def reset(self) -> None:
        self.integral[:] = 0.0
        self._prev_rate: np.ndarray | None = None
        self._accel = np.zeros(3)
        self._yaw_torque = 0.0

    def rates_to_torque(self, euler_rad, euler_rate_rad_s, rate_sp_frd, dt_s: float,
                        landed: bool = False) -> np.ndarray:
        rate_sp = np.minimum(np.maximum(rate_sp_frd, -self._rate_max), self._rate_max)
        self.last_rate_sp_frd = rate_sp
        rate = frames.paper_rates_to_frd_body_rates(euler_rad, euler_rate_rad_s)
        if self._prev_rate is not None and dt_s > 0.0:  # D on the measured rate's derivative, low-passed
            self._accel += self._a_d * ((rate - self._prev_rate) / dt_s - self._accel)
        self._prev_rate = rate
        err = rate_sp - rate
        torque = self._kp * err + self.integral - self._kd * self._accel + self._ff * rate_sp
        self._yaw_torque += self._a_yaw * (torque[2] - self._yaw_torque)
        torque[2] = self._yaw_torque
        torque = np.minimum(np.maximum(torque, -1.0), 1.0)
        if landed:
            self.integral[:] = 0.0  # PX4 resets the rate integrators while landed
        else:
            for i in range(3):
                e = err[i]
                if torque[i] >= 1.0:  # prevent further saturation in that direction
                    e = min(e, 0.0)
                elif torque[i] <= -1.0:
                    e = max(e, 0.0)
                f = e / I_FACTOR_RATE_RAD_S
                f = max(0.0, 1.0 - f * f)
                self.integral[i] = min(max(self.integral[i] + f * self._ki[i] * e * dt_s, -self._lim[i]),
                                       self._lim[i])
        return self.to_paper_torque(euler_rad, torque)


@dataclasses.dataclass(frozen=True)
class ArduCopterGains:
    """AC_AttitudeControl_Multi parameters, per axis [roll, pitch, yaw]."""

    p: tuple[float, float, float] = (0.135, 0.135, 0.18)  # ATC_RAT_RLL_P, ATC_RAT_PIT_P, ATC_RAT_YAW_P
    i: tuple[float, float, float] = (0.135, 0.135, 0.018)  # ATC_RAT_*_I
    d: tuple[float, float, float] = (0.0036, 0.0036, 0.0)  # ATC_RAT_*_D
    ff: tuple[float, float, float] = (0.0, 0.0, 0.0)  # ATC_RAT_*_FF
    imax: tuple[float, float, float] = (0.5, 0.5, 0.5)  # ATC_RAT_*_IMAX
    flt_t_hz: tuple[float, float, float] = (20.0, 20.0, 20.0)  # ATC_RAT_*_FLTT
    flt_e_hz: tuple[float, float, float] = (0.0, 0.0, 2.5)  # ATC_RAT_*_FLTE
    flt_d_hz: tuple[float, float, float] = (20.0, 20.0, 0.0)  # ATC_RAT_*_FLTD
    accel_max_rad_s2: tuple[float, float, float] = (math.radians(1100.0), math.radians(1100.0), math.radians(270.0))
    input_tc_s: float = 0.15  # ATC_INPUT_TC


class ArduCopterStockLoop(_NormalisedTorqueLoop):
    """ArduCopter's shaped attitude target, sqrt-controller angle P and AC_PID rate loops, in normalised torque."""

    def __init__(self, inertia_kg_m2, authority_N_m, gains: InnerLoopGains, rate: ArduCopterGains, dt_s: float,
                 attitude_dt_s: float):
        super().__init__(inertia_kg_m2, authority_N_m, gains, dt_s)
        self.rate = rate
        self.attitude_dt_s = float(attitude_dt_s)
        acc = np.asarray(rate.accel_max_rad_s2, float)
        self._accel = acc
        self._accel_half = np.array([min(max(acc[0] / 2, AC_ACCEL_RP_MIN), AC_ACCEL_RP_MAX),
                                     min(max(acc[1] / 2, AC_ACCEL_RP_MIN), AC_ACCEL_RP_MAX),
                                     min(max(acc[2] / 2, AC_ACCEL_Y_MIN), AC_ACCEL_Y_MAX)])
        self._a_t = np.array([lowpass_alpha(self.dt_s, f) for f in rate.flt_t_hz])
        self._a_e = np.array([lowpass_alpha(self.dt_s, f) for f in rate.flt_e_hz])
        self._a_d = np.array([lowpass_alpha(self.dt_s, f) for f in rate.flt_d_hz])
        self.reset()

    def reset(self) -> None:
        self.integral[:] = 0.0
        self._target: np.ndarray | None = None
        self._error = np.zeros(3)
        self._deriv = np.zeros(3)
        self._q_target = None  # the shaped attitude target (NED <- FRD)
        self._ang_vel_target = np.zeros(3)  # its body rate (FRD), the feed-forward
        self._slewed_rate = None

    def attitude_to_rates(self, q, q_sp, ff_frd=(0.0, 0.0, 0.0)) -> np.ndarray:
        """AC_AttitudeControl::input_quaternion(attitude_desired_quat, ang_vel_body): the feed-forward body rate
        ``ff_frd`` is added to the shaping's desired rate (input_shaping_angle's desired_ang_vel), per axis."""
        dt, p = self.attitude_dt_s, self.gains.attitude_p
        if self._q_target is None:
            self._q_target = tuple(q)
        # input shaping: the target attitude moves toward the setpoint, time constant ATC_INPUT_TC, accel-limited
        err_sp = _rotation_vector(quat_multiply(quat_conjugate(self._q_target), q_sp))
        w = self._ang_vel_target
        inv_tc = 1.0 / max(self.rate.input_tc_s, 1e-4)
        for i in range(3):
            desired = sqrt_controller(err_sp[i], inv_tc, self._accel[i], dt) + ff_frd[i]
            step = self._accel[i] * dt
            w[i] += min(max(desired - w[i], -step), step)
        self._q_target = quat_normalise(quat_multiply(self._q_target, _quat_from_rotation_vector(w * dt)))
        # angle P on the error to the shaped target, plus the target's rate
        err = _rotation_vector(quat_multiply(quat_conjugate(tuple(q)), self._q_target))
        rates = np.array([w[i] + sqrt_controller(err[i], p[i], self._accel_half[i], dt) for i in range(3)])
        return np.clip(rates, -self._rate_max, self._rate_max)

    def rates_to_torque(self, euler_rad, euler_rate_rad_s, rate_sp_frd, dt_s: float,
                        landed: bool = False) -> np.ndarray:
        rate_sp = np.minimum(np.maximum(rate_sp_frd, -self._rate_max), self._rate_max)
        self.last_rate_sp_frd = rate_sp
        rate = frames.paper_rates_to_frd_body_rates(euler_rad, euler_rate_rad_s)
        g = self.rate
        if self._target is None:
            self._target = rate_sp.copy()
            self._error = rate_sp - rate
        self._target += self._a_t * (rate_sp - self._target)
        prev = self._error.copy()
        self._error += self._a_e * ((self._target - rate) - self._error)
        if dt_s > 0.0:
            self._deriv += self._a_d * ((self._error - prev) / dt_s - self._deriv)
        out = np.asarray(g.p) * self._error + self.integral + np.asarray(g.d) * self._deriv \
            + np.asarray(g.ff) * self._target
        torque = np.minimum(np.maximum(out, -1.0), 1.0)
        if landed:
            self.integral[:] = 0.0
        else:
            for i in range(3):  # AC_PID::update_i: integrate unless saturated and the error pushes further out
                e = self._error[i]
                saturated = abs(out[i]) >= 1.0
                if not saturated or (self.integral[i] > 0.0 > e) or (self.integral[i] < 0.0 < e):
                    self.integral[i] = min(max(self.integral[i] + e * g.i[i] * dt_s, -g.imax[i]), g.imax[i])
        return self.to_paper_torque(euler_rad, torque)

    def shape_rate_setpoint(self, rates_frd, dt_s: float) -> np.ndarray:
        """A body-rate setpoint slewed by the acceleration limits (``input_shaping_ang_vel``)."""
        r = np.asarray(rates_frd, float)
        if self._slewed_rate is None:
            self._slewed_rate = r.copy()
        step = self._accel * dt_s
        self._slewed_rate += np.minimum(np.maximum(r - self._slewed_rate, -step), step)
        return self._slewed_rate.copy()


# ------------------------------------------------------------------------------------- the loops from parameters
# ``param`` is a callable name -> value (simbridge: the autopilot's parameter table, PARAM_SET included; offline:
# the defaults above). ``rate_gain_scale`` (OURS, ``[simbridge] rate_gain_scale``, the issue-20 grid's x0.3 / x1 /
# x2) multiplies the whole rate PID: PX4's MC_*RATE_K (which scales P, I and D together, rate_control.cpp), and
# ArduCopter's ATC_RAT_*_P / _I / _D (it has no K). At 1.0 the numbers are the parameters' bit for bit.

def px4_stock_loop(param, gains: InnerLoopGains, inertia_kg_m2, authority_N_m, dt_s: float,
                   rate_gain_scale: float = 1.0) -> PX4StockLoop:
    """mc_att_control + mc_rate_control with the MC_* parameters."""
    g = dataclasses.replace(gains, yaw_weight=param("MC_YAW_WEIGHT"))
    axes = ("MC_ROLLRATE", "MC_PITCHRATE", "MC_YAWRATE")
    table = {k: tuple(param(f"{a}_{k.upper()}") for a in axes) for k in ("p", "i", "d", "ff", "k")}
    if rate_gain_scale != 1.0:
        table["k"] = tuple(v * rate_gain_scale for v in table["k"])
    rate = PX4RateGains(
        **table, int_lim=tuple(param(n) for n in ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM")),
        yaw_torque_cutoff_hz=param("MC_YAW_TQ_CUTOFF"), dgyro_cutoff_hz=param("IMU_DGYRO_CUTOFF"))
    return PX4StockLoop(inertia_kg_m2, authority_N_m, g, rate, dt_s)


def ardupilot_stock_loop(param, gains: InnerLoopGains, inertia_kg_m2, authority_N_m, dt_s: float,
                         rate_gain_scale: float = 1.0) -> ArduCopterStockLoop:
    """AC_AttitudeControl_Multi with the ATC_* parameters (its attitude loop every ATTITUDE_LOOP_DIVIDER steps)."""
    axes = ("RLL", "PIT", "YAW")
    keys = {"p": "P", "i": "I", "d": "D", "ff": "FF", "imax": "IMAX", "flt_t_hz": "FLTT", "flt_e_hz": "FLTE",
            "flt_d_hz": "FLTD"}
    table = {k: tuple(param(f"ATC_RAT_{a}_{n}") for a in axes) for k, n in keys.items()}
    if rate_gain_scale != 1.0:
        for k in ("p", "i", "d"):
            table[k] = tuple(v * rate_gain_scale for v in table[k])
    rate = ArduCopterGains(
        **table, accel_max_rad_s2=tuple(math.radians(param(f"ATC_ACCEL_{a}_MAX") / 100.0) for a in "RPY"),
        input_tc_s=param("ATC_INPUT_TC"))
    return ArduCopterStockLoop(inertia_kg_m2, authority_N_m, dataclasses.replace(gains, yaw_weight=1.0), rate, dt_s,
                               dt_s * ATTITUDE_LOOP_DIVIDER)


def stock_loop(personality: str, param, inertia_kg_m2, authority_N_m, dt_s: float,
               rate_gain_scale: float = 1.0) -> _NormalisedTorqueLoop:
    """The personality's stock loop, its attitude P and rate limits from ``param`` too (simbridge's
    ``make_inner_loop`` under ``inner_loop = "stock"``)."""
    g = InnerLoopGains(attitude_p=tuple(param(n) for n in ATTITUDE_P_PARAMS[personality]),
                       rate_max_rad_s=tuple(math.radians(param(n)) for n in RATE_MAX_PARAMS[personality]))
    make = px4_stock_loop if personality == "px4" else ardupilot_stock_loop
    return make(param, g, inertia_kg_m2, authority_N_m, dt_s, rate_gain_scale)


def mixer_authority(params, personality: str) -> np.ndarray:
    """N m per unit of the stock loop's normalised torque (``params``: the vehicle's PlantParams): the personality's
    mixer normalisation on the plant's rotors (``rotors.normalised_torque_authority``); without rotors, the box (4)."""
    if not params.rotors:
        return np.asarray(params.torque_max_N_m, float)
    return normalised_torque_authority(params.rotor_layout, params.rotor_lever_m, params.rotor_yaw_moment_N_m_per_N,
                                       params.rotor_thrust_max_N, personality)


def stock_defaults(personality: str):
    """``param`` of the stock defaults (STOCK_PARAM_DEFAULTS and the rate limits), for the offline loop."""
    table = dict(STOCK_PARAM_DEFAULTS[personality])
    table.update(zip(RATE_MAX_PARAMS[personality], RATE_MAX_DEFAULTS_DEG_S))
    return table.__getitem__


class AutopilotInnerLoop:
    """What the autopilot does each plant step under an offboard ``attitude`` or ``rates`` setpoint (simbridge's
    ``BehavioursMixin.attitude_control`` / ``rate_control``), for the offline loop: the attitude loop every
    :data:`ATTITUDE_LOOP_DIVIDER`-th step (and at once on a change from rates), the rate loop every step, the
    normalised thrust times the vehicle's ``thrust_max_N`` (PX4; ArduCopter with GUID_OPTIONS bit 3, as the service
    sets it). ``loop``: an :class:`AttitudeRateController` (the stiff profile) or a stock loop.

    OURS, where it differs from simbridge: the loops read the true state (simbridge's attitude loop reads its
    sensed attitude, the same with its [noise] off), and the vehicle is never "landed" (the offline plant has no
    ground; simbridge resets the rate integrators while it stands on it)."""

    def __init__(self, loop: AttitudeRateController, thrust_max_N: float, dt_s: float):
        self.loop, self.thrust_max_N, self.dt_s = loop, float(thrust_max_N), float(dt_s)
        self.steps = 0
        self._rate_sp = (0.0, 0.0, 0.0)
        self._attitude_last = False

    def step(self, x: np.ndarray, q_sp=None, rates_frd=None, thrust01: float = 0.0) -> tuple[float, tuple]:
        """(thrust N, paper torques N m) for this plant step from plant state ``x`` and the setpoint: ``q_sp``
        (NED <- FRD, w x y z) with the body-rate feed-forward ``rates_frd`` (or None), or ``q_sp`` None and the body
        rates ``rates_frd`` (FRD, rad/s)."""
        loop, dt = self.loop, self.dt_s
        if q_sp is not None:
            if self.steps % ATTITUDE_LOOP_DIVIDER == 0 or not self._attitude_last:
                q = frames.paper_euler_to_ned_wxyz(float(x[6]), float(x[7]), float(x[8]))
                self._rate_sp = loop.attitude_to_rates(q, q_sp, rates_frd if rates_frd is not None else
                                                       (0.0, 0.0, 0.0))
            torque = loop.state_rates_to_torque(x, self._rate_sp, dt, False)
            self._attitude_last = True
        else:
            torque = loop.state_rates_to_torque(x, loop.shape_rate_setpoint(rates_frd, dt), dt, False)
            self._attitude_last = False
        self.steps += 1
        return max(0.0, thrust01) * self.thrust_max_N, torque
