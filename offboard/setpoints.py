"""The setpoint encoder: a controller step (paper frame, N, N m, rad) -> one :class:`WireSetpoint` (MAVLink frames,
normalised), the one value that the link sends, the lockstep resend repeats and telemetry reports (docs/design.md §4, 6).

Output modes (``--output``):

* ``attitude``: SET_ATTITUDE_TARGET with the attitude quaternion (NED <- FRD) of Theta_d (38) and thrust 0..1;
  with ``[setpoint] feedforward`` also the FRD body rates of d hat Theta_d / dt at Theta_d (type_mask 0), the
  feed-forward that PX4 (yaw) and ArduCopter (all three) fly (docs/setpoints.md);
* ``rates``: SET_ATTITUDE_TARGET with the FRD body rates of the APPC attitude loop's hat z_a and thrust 0..1;
* ``torque``: SET_ACTUATOR_CONTROL_TARGET group 0 with the paper's torques (FRD, -1..1) and thrust 0..1.

Values are never NaN and never absurd: the controller guarantees finite outputs, the clamps keep them in
range, and an output that is non-finite all the same becomes the neutral hover setpoint (counted in
``SetpointEncoder.nonfinite``) rather than reach the wire. Body rates are clamped to ``MAX_RATE_RAD_S``.
With ``[setpoint] limits`` (issue 20) every attitude and rates setpoint is within PX4's position-controller limits
(``offboard.control.limits``): the tilt of the attitude at most MPC_TILTMAX_AIR (a setpoint beyond it is limited
as the thrust vector it stands for, thrust included), the thrust in [MPC_THR_MIN, MPC_THR_MAX], the body rates
(sent, or feed-forward) within MC_ROLLRATE_MAX / MC_PITCHRATE_MAX / MPC_YAWRAUTO_MAX. The neutral setpoints are
not flight setpoints: on the ground before arming they carry thrust 0 (below MPC_THR_MIN, as PX4's own idle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from .config import EnvelopeConfig, ModelParams, SetpointConfig, TuningConfig
from .control.hover import ACC_LOWPASS_S, HoverThrustEstimator
from .control.inner_loop_fit import InnerLoopIdentifier, lead_for
from .control.limits import (euler_to_force_direction, force_to_euler, limit_body_rates, limit_force,
                              limits_from_config)
from .control.types import ControlOutput, VehicleState
from .model import frames

__all__ = ["OutputMode", "OUTPUTS", "WireSetpoint", "SetpointEncoder", "AutoLead", "MAX_RATE_RAD_S"]

MAX_RATE_RAD_S = 30.0  # OURS: body-rate setpoints are clamped here (PX4's MC_*RATE_MAX top out at 1800 deg/s)
_isfinite = math.isfinite


def _clip(x: float, limit: float) -> float:
    """``np.clip(x, -limit, limit)`` for one float: NaN stays NaN, -0.0 stays -0.0."""
    return -limit if x < -limit else (limit if x > limit else x)


class OutputMode(str, Enum):
    """What the service sends (``--output``); the values are the CLI's and telemetry's spelling."""

    ATTITUDE = "attitude"
    RATES = "rates"
    TORQUE = "torque"


OUTPUTS = tuple(m.value for m in OutputMode)


@dataclass(frozen=True, slots=True)
class WireSetpoint:
    """One setpoint as it goes on the wire. Exactly the field of its ``mode`` is set besides the thrust."""

    mode: OutputMode
    time_boot_ms: int  # the vehicle's clock of the state it answers (ms); SET_ACTUATOR_CONTROL_TARGET sends it in us
    thrust01: float  # collective thrust / thrust_max, 0..1
    q_wxyz: tuple[float, float, float, float] | None = None  # ATTITUDE: NED <- FRD, w >= 0
    # RATES: body rates, FRD; ATTITUDE: their feed-forward with [setpoint] feedforward (type_mask 0), else None
    rates_frd_rad_s: tuple[float, float, float] | None = None
    torque_frd01: tuple[float, float, float] | None = None  # TORQUE: torque / torque_max, FRD, -1..1


_new = object.__new__
_SET_FIELDS = tuple(WireSetpoint.__dict__[f].__set__ for f in ("mode", "time_boot_ms", "thrust01", "q_wxyz",
                                                                "rates_frd_rad_s", "torque_frd01"))


def _wire(mode: OutputMode, time_boot_ms: int, thrust01: float, q_wxyz=None, rates_frd_rad_s=None,
          torque_frd01=None) -> WireSetpoint:
    """``WireSetpoint(...)``, the same (frozen) object, its slots set directly: a third of the cost of the frozen
    ``__init__``, which goes through ``object.__setattr__`` field by field (it runs once a step)."""
    sp = _new(WireSetpoint)
    s_mode, s_ms, s_thrust, s_q, s_rates, s_torque = _SET_FIELDS
    s_mode(sp, mode)
    s_ms(sp, time_boot_ms)
    s_thrust(sp, thrust01)
    s_q(sp, q_wxyz)
    s_rates(sp, rates_frd_rad_s)
    s_torque(sp, torque_frd01)
    return sp


class AutoLead:
    """[tuning] auto for the ``attitude`` output: the autopilot's roll / pitch response identified from the
    attitudes sent and the attitudes measured (:class:`~offboard.control.inner_loop_fit.InnerLoopIdentifier`), and
    the lead on Theta_d set from the fits (:func:`~offboard.control.inner_loop_fit.lead_for`, the median of the last
    ``lead_median_of``): the first after ``first_fit_s`` of flight, then every ``refit_s``; the position floors
    raised with the lead (``floors_reference_lag_s``). ``fits``: (t, fit, lead) of every fit tried (fit None: the
    window did not give one, the lead is kept). The file's lead stands until the first fit."""

    def __init__(self, tuning: TuningConfig, lead_s: float):
        self.cfg = tuning
        self.ident = InnerLoopIdentifier(2, tuning.sample_s, tuning.window_s, tuning.max_delay_s,
                                         tuning.min_excitation_rad, tuning.min_r2, tuning.prefilter_hz)
        self.lead_s = float(lead_s)
        self.initial_lead_s = float(lead_s)
        self.fits: list = []
        self.fits_used = 0  # the fits of ``fits`` that gave a lag (not None) ...
        self.last_used = None  # ... and the last of them (a LagFit; None before the first)
        self._leads: list = []
        self.floor_scale = 1.0  # the file's position floors times this (never lowered; 1 without floors tuning)
        self.floors_due = False  # a new floor_scale for the controller (the caller: apply_floors)
        self.floors_m = None  # the position floors last set on the controller (None: the file's)
        self._t0 = None
        self._next_s = math.inf

    def observe(self, t_s: float, phi_sent: float, theta_sent: float, euler_measured) -> float | None:
        """One step's sent roll and pitch (rad, paper frame) and measured attitude; a new lead (s) when a fit is
        due and gives one, else None."""
        if self._t0 is None:
            self._t0 = t_s
            self._next_s = t_s + self.cfg.first_fit_s
        self.ident.add(t_s, (phi_sent, theta_sent), (float(euler_measured[0]), float(euler_measured[1])))
        if t_s < self._next_s:
            return None
        self._next_s = t_s + self.cfg.refit_s if self.cfg.refit_s > 0 else math.inf
        fit = self.ident.fit()
        lead = lead_for(fit, self.cfg.lead_max_s, self.cfg.delay_share)
        if lead is not None:  # the median of the last lead_median_of leads: one odd window does not move it
            self._leads = (self._leads + [lead])[-self.cfg.lead_median_of:]
            lead = self.lead_s = float(np.median(self._leads))
            ref = self.cfg.floors_reference_lag_s
            scale = lead / ref if ref > 0 else 1.0
            if scale > self.floor_scale:
                self.floor_scale, self.floors_due = scale, True
        self.fits.append((t_s, fit, self.lead_s))
        if fit is not None:
            self.fits_used, self.last_used = self.fits_used + 1, fit
        return lead

    def apply_floors(self, ctrl, envelope: EnvelopeConfig) -> list | None:
        """The file's position floors (``envelope`` rho_inf) times ``floor_scale``, within [the file's,
        floors_max_m] and below rho0, set on the controller (its ``set_position_floors``, found behind ``inner``
        front ends) and cleared from ``floors_due``; returns them, or None for a controller with no floors of its
        own (px4-pos: its envelope only monitors)."""
        self.floors_due = False
        while not hasattr(ctrl, "set_position_floors") and hasattr(ctrl, "inner"):
            ctrl = ctrl.inner
        if not hasattr(ctrl, "set_position_floors"):
            return None
        floors = [min(max(f * self.floor_scale, f), max(self.cfg.floors_max_m, f), 0.99 * r0)
                  for f, r0 in zip(envelope.rho_inf[:3].tolist(), envelope.rho0[:3].tolist())]
        ctrl.set_position_floors(floors)
        self.floors_m = floors
        return floors

    def report(self) -> dict:
        """summary.json ``tuning``: the lead in use, the file's, and every fit (time, T, dead time, gain, r2)."""
        last = self.last_used
        return {"auto": True, "lead_s": self.lead_s, "file_lead_s": self.initial_lead_s, "floor_scale": self.floor_scale,
                "floors_m": self.floors_m,
                "fits_tried": len(self.fits), "fits_used": self.fits_used,
                "last_fit": None if last is None else last.as_dict(),
                "history": [[round(t, 3), None if f is None else round(f.time_constant_s, 4),
                             None if f is None else round(f.delay_s, 4), round(lead, 4)]
                            for t, f, lead in self.fits]}


class SetpointEncoder:
    """Maps controller outputs to :class:`WireSetpoint` for one output mode, with the model's limits."""

    def __init__(self, mode: OutputMode, model: ModelParams, setpoint: SetpointConfig | None = None,
                 tuning: TuningConfig | None = None):
        self.mode = OutputMode(mode)
        setpoint = setpoint if setpoint is not None else SetpointConfig()
        self.limits = limits_from_config(setpoint, model.thrust_max_N)
        self.limited = self.limits.enabled  # [setpoint] limits
        self.feedforward = bool(setpoint.feedforward)
        self.lead_s = float(setpoint.attitude_lead_s)
        self._cos_tilt_max = math.cos(self.limits.tilt_max_rad)
        self._thr_range = (self.limits.thrust_min, self.limits.thrust_max) if self.limited else (0.0, 1.0)
        self.limited_count = 0  # attitude setpoints the encoder had to bring within the tilt or thrust limits
        self.thrust_max_N = float(model.thrust_max_N)
        self.torque_max_N_m = np.asarray(model.torque_max_N_m, dtype=float)
        self._torque_max = tuple(float(v) for v in self.torque_max_N_m)
        self.hover01 = min(model.mass_kg * model.gravity_m_s2 / model.thrust_max_N, 1.0)
        self.nonfinite = 0  # controller outputs that were not finite and went out as the neutral hover instead
        # [setpoint] hover_thrust_estimator (offboard/control/hover.py): m g maps to the hover thrust learned in
        # flight, not to the file's m g / thrust_max_N
        self.hover = None if not setpoint.hover_thrust_estimator else HoverThrustEstimator(
            self.hover01, setpoint.hover_thrust_noise, setpoint.hover_thrust_err_init, model.gravity_m_s2)
        self._hte_prev = None  # (time_boot_ms, vertical velocity) of the last state learned from
        self._acc_f = self._tz_f = 0.0
        self._z0 = None  # OURS: the height of the first state; learn only 0.3 m above it (PX4: its landed detector)
        self._last_thrust01 = None
        self.tuner = AutoLead(tuning, self.lead_s) if (tuning is not None and tuning.auto
                                                       and self.mode is OutputMode.ATTITUDE) else None

    def encode(self, time_boot_ms: int, out: ControlOutput, state: VehicleState) -> WireSetpoint:
        """The setpoint for ``out``, the controller's answer to ``state`` (the rates need its attitude)."""
        try:
            sp = self._encode(time_boot_ms, out, state)
            values = sp.q_wxyz or sp.rates_frd_rad_s or sp.torque_frd01
            finite = (_isfinite(sp.thrust01) and _isfinite(values[0]) and _isfinite(values[1])
                      and _isfinite(values[2]) and (len(values) == 3 or _isfinite(values[3])))
            ff = sp.rates_frd_rad_s if sp.q_wxyz is not None else None  # the attitude output's feed-forward
            if ff is not None:
                finite = finite and _isfinite(ff[0]) and _isfinite(ff[1]) and _isfinite(ff[2])
        except (ValueError, OverflowError):  # an infinite angle has no wrapped value (found by tests/test_properties)
            finite = False
        if finite:
            self._last_thrust01 = sp.thrust01
        else:
            self.nonfinite += 1
            return self.neutral(time_boot_ms, float(state.euler_rad[2]) if np.isfinite(state.euler_rad[2]) else 0.0,
                                hover=True)
        return sp

    def _encode(self, time_boot_ms: int, out: ControlOutput, state: VehicleState) -> WireSetpoint:
        # scalar arithmetic: the same IEEE operations as the array form (divide, FLU -> FRD, clip to
        # -1..1, which keeps a NaN a NaN for the check above), without NumPy's per-call cost
        mode = self.mode
        if mode is OutputMode.TORQUE:
            thrust01 = min(max(out.thrust_N / self.thrust_max_N, 0.0), 1.0)
            (t0, t1, t2), tm = out.torque_N_m.tolist(), self._torque_max
            u = (_clip(t0 / tm[0], 1.0), _clip(-(t1 / tm[1]), 1.0), _clip(-(t2 / tm[2]), 1.0))
            return _wire(mode, time_boot_ms, thrust01, torque_frd01=u)
        lo, hi = self._thr_range
        thrust_N = out.thrust_N
        if self.hover is not None:
            self._learn(time_boot_ms, state)
            thrust_N = thrust_N * self.hover.scale()
        thrust01 = min(max(thrust_N / self.thrust_max_N, lo), hi)
        if mode is OutputMode.ATTITUDE:
            e0, e1, e2 = out.desired_euler_rad.tolist()
            if self.lead_s > 0.0:  # [setpoint] attitude_lead_s: Theta_d + lead d hat Theta_d/dt (roll, pitch)
                r0, r1, _ = out.desired_euler_rate_rad_s.tolist()
                e0, e1 = e0 + self.lead_s * r0, e1 + self.lead_s * r1
            if self.limited and not math.cos(e0) * math.cos(e1) >= self._cos_tilt_max:
                thrust01, e0, e1 = self._within_tilt(thrust_N, e0, e1, e2)
            if self.tuner is not None:  # [tuning] auto: what is sent against what the vehicle does
                lead = self.tuner.observe(time_boot_ms * 1e-3, e0, e1, state.euler_rad)
                if lead is not None:
                    self.lead_s = lead
            ff = None
            if self.feedforward:
                r = frames.paper_rates_to_frd_body_rates((e0, e1, e2), out.desired_euler_rate_rad_s).tolist()
                ff = self._rates(r[0], r[1], r[2])
            return _wire(mode, time_boot_ms, thrust01, q_wxyz=frames.paper_euler_to_ned_wxyz(e0, e1, e2),
                         rates_frd_rad_s=ff)
        r = frames.paper_rates_to_frd_body_rates(state.euler_rad, out.euler_rate_command_rad_s).tolist()
        return _wire(mode, time_boot_ms, thrust01, rates_frd_rad_s=self._rates(r[0], r[1], r[2]))

    def _learn(self, time_boot_ms: int, state: VehicleState) -> None:
        """One measurement for the hover thrust estimator (hover.py): the low-passed derivative of the vertical
        velocity against the low-passed vertical part of the thrust last sent, once per new state."""
        vz, z = float(state.velocity_m_s[2]), float(state.position_m[2])
        if not (math.isfinite(vz) and math.isfinite(z)):
            return
        if self._z0 is None:
            self._z0 = z
        prev, self._hte_prev = self._hte_prev, (time_boot_ms, vz)
        if prev is None or self._last_thrust01 is None or time_boot_ms <= prev[0]:
            return
        dt = (time_boot_ms - prev[0]) * 1e-3
        tz = self._last_thrust01 * math.cos(float(state.euler_rad[0])) * math.cos(float(state.euler_rad[1]))
        a = dt / (ACC_LOWPASS_S + dt)
        self._acc_f += a * ((vz - prev[1]) / dt - self._acc_f)
        self._tz_f += a * (tz - self._tz_f)
        self.hover.predict(dt)
        if z > self._z0 + 0.3:
            self.hover.fuse(self._acc_f, self._tz_f)

    def _rates(self, p: float, q: float, r: float) -> tuple[float, float, float]:
        """FRD body rates within MC_ROLLRATE_MAX / MC_PITCHRATE_MAX / MPC_YAWRAUTO_MAX ([setpoint] limits) or
        MAX_RATE_RAD_S (a NaN stays a NaN without the limits, for encode's check; with them it becomes 0)."""
        if self.limited:
            return limit_body_rates(p, q, r, self.limits)
        return (_clip(p, MAX_RATE_RAD_S), _clip(q, MAX_RATE_RAD_S), _clip(r, MAX_RATE_RAD_S))

    def _within_tilt(self, thrust_N: float, phi: float, theta: float, psi: float) -> tuple[float, float, float]:
        """An attitude setpoint beyond MPC_TILTMAX_AIR, limited as the thrust vector it stands for (limits.py):
        (thrust01, phi, theta) within every limit; the heading psi kept."""
        self.limited_count += 1
        dx, dy, dz = euler_to_force_direction(phi, theta, psi)
        f = thrust_N if math.isfinite(thrust_N) else self.hover01 * self.thrust_max_N
        fx, fy, fz = limit_force(f * dx, f * dy, f * dz, self.hover01 * self.thrust_max_N, self.limits)
        phi, theta = force_to_euler(fx, fy, fz, psi)
        return math.sqrt(fx * fx + fy * fy + fz * fz) / self.thrust_max_N, phi, theta

    def neutral(self, time_boot_ms: int, yaw_paper_rad: float, hover: bool = False) -> WireSetpoint:
        """PX4's proof of life: thrust 0 (on the ground, before arming) or hover thrust (``hover``: waiting in the
        air for offboard re-entry, so that the first setpoint applied after re-entry does not drop the vehicle),
        level attitude at the present yaw / zero rates / zero torque."""
        thrust01 = self.hover01 if hover else 0.0
        mode = self.mode
        if mode is OutputMode.ATTITUDE:
            q = frames.paper_euler_to_ned_quaternion((0.0, 0.0, yaw_paper_rad))
            return WireSetpoint(mode, time_boot_ms, thrust01, q_wxyz=tuple(q.tolist()))
        if mode is OutputMode.RATES:
            return WireSetpoint(mode, time_boot_ms, thrust01, rates_frd_rad_s=(0.0, 0.0, 0.0))
        return WireSetpoint(mode, time_boot_ms, thrust01, torque_frd01=(0.0, 0.0, 0.0))

    @staticmethod
    def attitude_views(sp: WireSetpoint, out: ControlOutput, state: VehicleState) -> tuple[list, list]:
        """(q, FRD rates) of a step for telemetry, whatever the mode: what was sent, and for the other output modes
        what they would have sent (computed only here, at the telemetry rate)."""
        q = sp.q_wxyz if sp.q_wxyz is not None else frames.paper_euler_to_ned_quaternion(out.desired_euler_rad)
        rates = sp.rates_frd_rad_s if sp.rates_frd_rad_s is not None else \
            frames.paper_rates_to_frd_body_rates(state.euler_rad, out.euler_rate_command_rad_s)
        return [float(v) for v in q], [float(v) for v in rates]
