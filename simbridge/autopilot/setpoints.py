"""Offboard setpoints: the :class:`Setpoint` value, and the checks SET_ATTITUDE_TARGET and
SET_ACTUATOR_CONTROL_TARGET pass before a setpoint is kept.

Where PX4 and ArduCopter differ only in data (quaternion tolerance, which type_mask combinations they take, what
THROTTLE_IGNORE means), the difference is an :class:`AttitudeTargetRules` row of the personality; what thrust
*means* once accepted is the personality's :meth:`~simbridge.autopilot.behaviours.BehavioursMixin.thrust_newtons`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from offboard.mavlink.protocol import AttitudeMask

__all__ = ["SetpointKind", "Setpoint", "AttitudeTargetRules", "PX4_ATTITUDE_TARGET", "ARDUPILOT_ATTITUDE_TARGET",
           "SetpointsMixin", "finite"]

# OURS: a quaternion further than this from unit length that PX4 normalises is counted as clamped
QUATERNION_NORMALISED_COUNTS_AS_CLAMPED = 1e-3


class SetpointKind(str, Enum):
    """What an accepted setpoint steers."""

    ATTITUDE = "attitude"  # q + thrust
    RATES = "rates"  # FRD body rates + thrust
    ACTUATOR = "actuator"  # normalised torques FRD -1..1 + thrust 0..1 (SET_ACTUATOR_CONTROL_TARGET group 0)
    LEVEL = "level"  # ArduCopter after GUID_TIMEOUT: level at the current yaw, climb rate 0


# the kinds as module globals for the per-step code: reading a member off its Enum class costs about 60 ns more than
# a global on Python 3.11 (the handlers and the actuation run every lockstep step)
KIND_ATTITUDE, KIND_RATES, KIND_ACTUATOR, KIND_LEVEL = (SetpointKind.ATTITUDE, SetpointKind.RATES,
                                                        SetpointKind.ACTUATOR, SetpointKind.LEVEL)


@dataclass(slots=True)
class Setpoint:
    """A validated offboard setpoint. ``thrust`` is the normalised value as received (after clamping); what it
    means (thrust or climb rate) is the personality's business. (Slots: one is made per lockstep step.)"""

    kind: SetpointKind
    t_s: float
    type_mask: int = 0
    q: tuple = (1.0, 0.0, 0.0, 0.0)
    rates_frd: np.ndarray | tuple = (0.0, 0.0, 0.0)  # rad/s, FRD (an array for a rates setpoint)
    thrust: float = 0.0
    torque_norm_frd: tuple[float, float, float] = (0.0, 0.0, 0.0)  # -1..1, FRD (SET_ACTUATOR_CONTROL_TARGET)


@dataclass(frozen=True)
class AttitudeTargetRules:
    """How an autopilot reads SET_ATTITUDE_TARGET (multicopter branch)."""

    quaternion_tolerance: float  # |q| must be within this of 1
    normalise_quaternion: bool  # then q / |q| is flown (else q as sent)
    throttle_ignore_keeps_thrust: bool  # THROTTLE_IGNORE: keep the last thrust (else the setpoint is refused)
    thrust_body: bool  # THRUST_BODY_SET: thrust = -thrust_body[2]
    rates_all_or_none: bool  # the three rate-ignore bits must agree (else: roll and pitch decide, yaw optional)
    # what an attitude setpoint's body rates feed forward (issue 20): "yaw" (PX4 mavlink_receiver.cpp: only
    # body_yaw_rate, as the attitude setpoint's yaw_sp_move_rate; roll and pitch rates are not read with an
    # attitude) or "body" (ArduCopter: the three as ang_vel_body of ModeGuided::set_angle -> input_quaternion)
    attitude_feedforward: str = "yaw"


# mavlink_receiver.cpp handle_message_set_attitude_target
PX4_ATTITUDE_TARGET = AttitudeTargetRules(quaternion_tolerance=0.1, normalise_quaternion=True,
                                          throttle_ignore_keeps_thrust=True, thrust_body=True,
                                          rates_all_or_none=False)
# GCS_MAVLink_Copter.cpp handle_message_set_attitude_target
ARDUPILOT_ATTITUDE_TARGET = AttitudeTargetRules(quaternion_tolerance=1e-3, normalise_quaternion=False,
                                                throttle_ignore_keeps_thrust=False, thrust_body=False,
                                                rates_all_or_none=True, attitude_feedforward="body")

# the type_mask bits as plain ints: IntFlag arithmetic costs about 1 us an operation, and this runs per setpoint
ATTITUDE_IGNORE = int(AttitudeMask.ATTITUDE_IGNORE)
THROTTLE_IGNORE = int(AttitudeMask.THROTTLE_IGNORE)
THRUST_BODY_SET = int(AttitudeMask.THRUST_BODY_SET)
RATES_IGNORE = int(AttitudeMask.RATES_IGNORE)
ROLL_PITCH_RATE_IGNORE = int(AttitudeMask.ROLL_RATE_IGNORE | AttitudeMask.PITCH_RATE_IGNORE)
YAW_RATE_IGNORE = int(AttitudeMask.YAW_RATE_IGNORE)


def quaternion_norm(q) -> float:
    """|q| of a 4-tuple: sum() of the squares, as the handlers always computed it (same bits)."""
    return math.sqrt(sum((q[0] * q[0], q[1] * q[1], q[2] * q[2], q[3] * q[3])))


def finite(*values) -> bool:
    return all(math.isfinite(v) for v in values)


class SetpointsMixin:
    """SET_ATTITUDE_TARGET / SET_ACTUATOR_CONTROL_TARGET in; :attr:`setpoint` and :attr:`last_setpoint_s` out.

    The personality supplies :attr:`ATTITUDE_TARGET_RULES`, :attr:`ACCEPTS_ACTUATOR_CONTROL`,
    :attr:`SETPOINT_TIMEOUT_PARAM` and the hooks :meth:`accept_setpoint_now` and :meth:`min_thrust`."""

    ATTITUDE_TARGET_RULES: AttitudeTargetRules
    ACCEPTS_ACTUATOR_CONTROL = False  # SET_ACTUATOR_CONTROL_TARGET group 0 (PX4 <= 1.13)
    SETPOINT_TIMEOUT_PARAM: str  # the setpoint stream counts as live for this many seconds

    def _init_setpoints(self) -> None:
        self.setpoint: Setpoint | None = None
        self.last_setpoint_s: float | None = None
        self._setpoint_ticked = False  # a valid setpoint arrived in the last handle() (lockstep uses it)

    # ----------------------------------------------------------------------------------------- personality hooks
    def accept_setpoint_now(self) -> bool:
        """Whether a setpoint received now is kept (PX4 keeps all as proof of life; AP only in guided)."""
        return True

    def min_thrust(self) -> float:
        """The lowest normalised thrust a SET_ATTITUDE_TARGET may carry."""
        return 0.0

    def signal_present(self) -> bool:
        """A setpoint arrived within the personality's timeout (PX4 offboardCheck.cpp: COM_OF_LOSS_T; ArduCopter:
        GUID_TIMEOUT)."""
        last = self.last_setpoint_s  # (every step: the parameter read as param() does, without the call)
        return last is not None and self.t - last < self.params[self.SETPOINT_TIMEOUT_PARAM][0]

    # --------------------------------------------------------------------------------------------------- handlers
    def _on_SET_ATTITUDE_TARGET(self, msg) -> None:
        if not self.for_us(msg.target_system, msg.target_component):
            self.counters["setpoints_other_target"] += 1
            return
        if not self.accept_setpoint_now():
            # ignored by the mode (ArduCopter outside guided), but the simulator's lockstep clock still advances on
            # a well-formed setpoint addressed to the vehicle: the clock is the simulator's, not the autopilot's
            self.counters["setpoints_ignored_mode"] += 1
            self._setpoint_ticked = self._well_formed(msg)
            return
        sp = self.parse_attitude_target(msg)
        if sp is not None:
            self.accept_setpoint(sp)

    def _on_SET_ACTUATOR_CONTROL_TARGET(self, msg) -> None:
        """PX4 <= 1.13: group 0 = roll, pitch, yaw (-1..1), throttle (0..1); applied directly in OFFBOARD."""
        if not self.ACCEPTS_ACTUATOR_CONTROL:
            self.counters["unsupported_messages"] += 1
            return
        if not self.for_us(msg.target_system, msg.target_component):
            self.counters["setpoints_other_target"] += 1
            return
        if msg.group_mlx != 0:
            self.reject("setpoints_rejected_invalid", f"actuator group {msg.group_mlx} (only 0 is supported)")
            return
        c = msg.controls
        c0, c1, c2, c3 = float(c[0]), float(c[1]), float(c[2]), float(c[3])
        isf = math.isfinite  # (scalar checks: this runs at every lockstep step)
        if not (isf(c0) and isf(c1) and isf(c2) and isf(c3)):
            self.reject("setpoints_rejected_nonfinite", "non-finite actuator control")
            return
        if not (-1.0 <= c0 <= 1.0 and -1.0 <= c1 <= 1.0 and -1.0 <= c2 <= 1.0 and 0.0 <= c3 <= 1.0):
            c0, c1, c2 = self.clamp(c0, -1.0, 1.0), self.clamp(c1, -1.0, 1.0), self.clamp(c2, -1.0, 1.0)
            c3 = self.clamp(c3, 0.0, 1.0)
        self.accept_setpoint(Setpoint(KIND_ACTUATOR, self.t, 0, thrust=c3, torque_norm_frd=(c0, c1, c2)))

    @staticmethod
    def _well_formed(msg) -> bool:
        """A SET_ATTITUDE_TARGET whose thrust and attitude (or, with the attitude ignored, rates) are finite."""
        if not finite(float(msg.thrust)):
            return False
        if not msg.type_mask & ATTITUDE_IGNORE:
            return finite(*(float(c) for c in msg.q))
        return finite(float(msg.body_roll_rate), float(msg.body_pitch_rate))

    def accept_setpoint(self, sp: Setpoint) -> None:
        """Keep ``sp``, made by a handler now: its ``t_s`` is the time it arrived."""
        self.setpoint = sp
        self.last_setpoint_s = sp.t_s
        self.counters["setpoints_accepted"] += 1
        self._setpoint_ticked = True

    # ---------------------------------------------------------------------------------------------------- checks
    def reject(self, counter: str, why: str) -> None:
        self.counters[counter] += 1
        self.warn_limited(counter, f"setpoint rejected: {why}")

    def clamp(self, value: float, lo: float, hi: float) -> float:
        if value < lo or value > hi:
            self.counters["setpoints_clamped"] += 1
            return min(max(value, lo), hi)
        return value

    def checked_quaternion(self, msg, tolerance: float):
        """(msg.q as a tuple, its norm) if finite and of unit length within ``tolerance``; else counted, said, and
        None."""
        c = msg.q
        q = (float(c[0]), float(c[1]), float(c[2]), float(c[3]))
        isf = math.isfinite
        if not (isf(q[0]) and isf(q[1]) and isf(q[2]) and isf(q[3])):
            self.reject("setpoints_rejected_nonfinite", "non-finite quaternion")
            return None
        n = quaternion_norm(q)
        if abs(n - 1.0) > tolerance:
            self.reject("setpoints_rejected_invalid", f"quaternion not unit length ({n:.4f})")
            return None
        return q, n

    def parse_attitude_target(self, msg) -> Setpoint | None:
        """SET_ATTITUDE_TARGET -> an attitude or a rates setpoint under :attr:`ATTITUDE_TARGET_RULES`, or None
        (counted and said)."""
        rules = self.ATTITUDE_TARGET_RULES
        tm = msg.type_mask
        if tm & THROTTLE_IGNORE and not rules.throttle_ignore_keeps_thrust:
            self.reject("setpoints_rejected_invalid", "THROTTLE_IGNORE set")
            return None
        if rules.rates_all_or_none and (tm & RATES_IGNORE) not in (0, RATES_IGNORE):
            self.reject("setpoints_rejected_invalid", f"type_mask {tm}: some but not all rates ignored")
            return None
        att = not tm & ATTITUDE_IGNORE
        rates = not tm & ROLL_PITCH_RATE_IGNORE  # roll and pitch rates given (PX4: yaw may be ignored or NaN)
        if not att and not rates:
            self.reject("setpoints_rejected_invalid", f"type_mask {tm}: neither attitude nor rates")
            return None
        thrust = self._attitude_target_thrust(msg, rules)
        if thrust is None:
            return None
        if att:
            checked = self.checked_quaternion(msg, rules.quaternion_tolerance)
            if checked is None:
                return None
            q, n = checked
            if rules.normalise_quaternion:
                if abs(n - 1.0) > QUATERNION_NORMALISED_COUNTS_AS_CLAMPED:
                    self.counters["setpoints_clamped"] += 1
                q = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
            return Setpoint(KIND_ATTITUDE, self.t, tm, q=q, thrust=thrust,
                            rates_frd=self._attitude_feedforward(msg, rules))
        r = [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate]
        if not finite(*(r if rules.rates_all_or_none else r[:2])):
            self.reject("setpoints_rejected_nonfinite", "non-finite body rate")
            return None
        if tm & YAW_RATE_IGNORE or not math.isfinite(r[2]):
            r[2] = 0.0
        lim = self.att.gains.rate_max_rad_s
        rates_frd = np.array([self.clamp(float(r[i]), -lim[i], lim[i]) for i in range(3)])
        return Setpoint(KIND_RATES, self.t, tm, rates_frd=rates_frd, thrust=thrust)

    def _attitude_feedforward(self, msg, rules: AttitudeTargetRules) -> tuple[float, float, float]:
        """The body-rate feed-forward (FRD, rad/s) of an attitude setpoint, as the personality reads it (rules'
        ``attitude_feedforward``); zeros when the mask ignores the rates or a rate is not finite; within the rate
        limits (PX4 MC_*RATE_MAX, ArduCopter ang_vel_limit)."""
        tm = msg.type_mask
        lim = self.att.gains.rate_max_rad_s
        if rules.attitude_feedforward == "body":
            if tm & RATES_IGNORE:
                return (0.0, 0.0, 0.0)
            r = (float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate))
            if not finite(*r):
                return (0.0, 0.0, 0.0)
            return tuple(self.clamp(r[i], -lim[i], lim[i]) for i in range(3))
        y = float(msg.body_yaw_rate)
        if tm & YAW_RATE_IGNORE or not math.isfinite(y):
            return (0.0, 0.0, 0.0)
        return (0.0, 0.0, self.clamp(y, -lim[2], lim[2]))

    def _attitude_target_thrust(self, msg, rules: AttitudeTargetRules) -> float | None:
        tm = msg.type_mask
        if tm & THRUST_BODY_SET and rules.thrust_body:
            tb = getattr(msg, "thrust_body", None)
            if tb is None:  # the dialect (pymavlink 2.4.50) predates the field: the sender's thrust is unreadable
                self.reject("setpoints_rejected_invalid", "THRUST_BODY_SET: no thrust_body in this dialect")
                return None
            if not finite(*tb):
                self.reject("setpoints_rejected_nonfinite", "non-finite thrust_body")
                return None
            return self.clamp(-float(tb[2]), 0.0, 1.0)
        if tm & THROTTLE_IGNORE:  # (only reached when the rules keep the thrust)
            return self.setpoint.thrust if self.setpoint is not None else 0.0
        if not math.isfinite(msg.thrust):
            self.reject("setpoints_rejected_nonfinite", "non-finite thrust")
            return None
        return self.clamp(float(msg.thrust), self.min_thrust(), 1.0)
