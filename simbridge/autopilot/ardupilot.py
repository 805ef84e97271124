"""ArduCopter on the wire: MAV_AUTOPILOT_ARDUPILOTMEGA, copter mode numbers, GUIDED_NOGPS (20) and GUIDED (4) take
SET_ATTITUDE_TARGET, thrust per GUID_OPTIONS, GUID_TIMEOUT levels the vehicle, refusals FAILED, no streams until
requested.

Sources: ``mode.h``, ``GCS_Common.cpp`` (_set_mode_common, arming), ``GCS_MAVLink_Copter.cpp``
(SET_ATTITUDE_TARGET), ``GCS_MAVLink_Parameters.cpp`` (stream groups); see
``../shared/reference/mavlink-autopilots.md``.
"""

from __future__ import annotations

import dataclasses
import math

from offboard.mavlink.protocol import AP_ARM_FORCE_NO_CHECKS, ARM_FORCE_MAGIC, GUID_OPTIONS_THRUST, CopterMode, M

from ..inner_loop import level_quaternion_ned
from offboard.model.stock_loops import ardupilot_stock_loop
from .behaviours import ATTITUDE_LOOP_DIVIDER, HOLD, LAND, OFFBOARD, RTL, TAKEOFF, Behaviour
from .core import Autopilot
from .messages import firmware_version
from .setpoints import ARDUPILOT_ATTITUDE_TARGET, KIND_LEVEL, Setpoint, SetpointKind

__all__ = ["ArduPilotAutopilot"]

COPTER_MODE_NAMES = {m.value: m.name for m in CopterMode}
# OURS: the climb-rate thrust compensates the tilt up to 60 deg (thrust / cos(tilt) with cos(tilt) >= 0.5)
TILT_COMPENSATION_MIN_COS = 0.5
CM_PER_M = 100.0  # ArduPilot speed parameters are in cm/s
# OURS: the highest NAV_TAKEOFF altitude (m above home) taken; higher is FAILED rather than a climb without end
TAKEOFF_ALT_MAX_M = 1000.0


class ArduPilotAutopilot(Autopilot):
    """ArduCopter on the wire. Boots in STABILIZE, disarmed, nothing streamed but HEARTBEAT."""

    personality = "ardupilot"
    autopilot_type = M.MAV_AUTOPILOT_ARDUPILOTMEGA
    refuse = M.MAV_RESULT_FAILED
    BOOT_MODE = CopterMode.STABILIZE
    # the modes simbridge flies, and what they do (any other mode number is refused)
    MODE_BEHAVIOUR = {
        CopterMode.STABILIZE: Behaviour.LEVEL_ZERO_THRUST,  # no pilot: level, throttle 0
        CopterMode.GUIDED: Behaviour.HOLD,  # holds position; SET_ATTITUDE_TARGET switches it to angle control
        CopterMode.LOITER: Behaviour.HOLD,
        CopterMode.RTL: Behaviour.RTL,
        CopterMode.LAND: Behaviour.LAND,
        CopterMode.BRAKE: Behaviour.HOLD,
        CopterMode.GUIDED_NOGPS: Behaviour.OFFBOARD,
    }
    # mode.h allows_arming(): STABILIZE, GUIDED, LOITER, GUIDED_NOGPS (not LAND/RTL/BRAKE)
    ARMABLE = frozenset({CopterMode.STABILIZE, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.GUIDED_NOGPS})
    GUIDED_MODES = frozenset({CopterMode.GUIDED, CopterMode.GUIDED_NOGPS})  # take SET_ATTITUDE_TARGET
    # modes that run the NE position controller (HEARTBEAT base_mode GUIDED flag, unless flying setpoints)
    POSITION_CONTROL_MODES = frozenset({CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL, CopterMode.BRAKE})
    ARM_CHECK_SKIP_CODES = (AP_ARM_FORCE_NO_CHECKS, ARM_FORCE_MAGIC)
    DISARM_IN_AIR_MODES = frozenset({CopterMode.STABILIZE})  # manual-throttle modes may disarm in flight
    # REQUEST_DATA_STREAM groups (GCS_MAVLink_Parameters.cpp), restricted to what simbridge makes
    STREAM_GROUPS = {
        M.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS",),
        M.MAV_DATA_STREAM_POSITION: ("LOCAL_POSITION_NED",),
        M.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
        M.MAV_DATA_STREAM_EXTRA3: ("SYSTEM_TIME",),
    }
    ATTITUDE_TARGET_RULES = ARDUPILOT_ATTITUDE_TARGET
    SETPOINT_TIMEOUT_PARAM = "GUID_TIMEOUT"
    ATTITUDE_P_PARAMS = ("ATC_ANG_RLL_P", "ATC_ANG_PIT_P", "ATC_ANG_YAW_P")
    RATE_MAX_PARAMS = ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX")
    SW_VERSION = firmware_version(4, 5, 7)  # OURS: reports ArduCopter 4.5.7 (a 2024 stable release)
    PARAM_ENCODING = M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.guided_timed_out = False
        self.takeoff_alt_m = 0.0  # of the last MAV_CMD_NAV_TAKEOFF (param7)

    # ------------------------------------------------------------------------------------------------ reporting
    def mode_name(self) -> str:
        return COPTER_MODE_NAMES.get(self.custom_mode, str(self.custom_mode))

    def base_mode(self) -> int:
        bm = (M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
              | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.custom_mode in self.POSITION_CONTROL_MODES and self.behaviour is not Behaviour.OFFBOARD:
            bm |= M.MAV_MODE_FLAG_GUIDED_ENABLED  # the NE position controller is running
        if self.armed:
            bm |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return bm

    def system_status(self) -> int:
        if self.failsafe:
            return M.MAV_STATE_CRITICAL
        return M.MAV_STATE_STANDBY if self.vehicle.on_ground() else M.MAV_STATE_ACTIVE

    # ------------------------------------------------------------------------------------------- arming, modes
    def can_arm(self) -> tuple[bool, str]:
        if self.custom_mode not in self.ARMABLE:
            return False, f"Mode not armable ({self.mode_name()})"
        return True, ""

    def auto_disarm_after_s(self):
        d = self.param("DISARM_DELAY")
        return d if d > 0 else None

    def takeoff_altitude(self) -> float:
        return self.takeoff_alt_m

    def land_speed(self) -> float:
        return self.param("LAND_SPEED") / CM_PER_M

    def set_copter_mode(self, number: int, reason: str = "") -> bool:
        if number not in self.MODE_BEHAVIOUR:
            return False
        if number == self.custom_mode:
            return True
        prev = self.mode_name()
        self.custom_mode = int(number)
        self.failsafe = False
        self.guided_timed_out = False
        self.setpoint = None
        self.enter_behaviour(self.MODE_BEHAVIOUR[number])
        if number in self.GUIDED_MODES:
            self.vehicle.start_scenario()
        self.log(f"mode {prev} -> {self.mode_name()}{' (' + reason + ')' if reason else ''}")
        self.send(self.heartbeat())
        return True

    def handle_set_mode_command(self, msg, base: int, p2: float, p3: float) -> int:
        """GCS_Common.cpp _set_mode_common: needs the CUSTOM bit (else DENIED); a refused change is FAILED."""
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return M.MAV_RESULT_DENIED
        if not self.set_copter_mode(int(p2), "GCS command"):
            self.statustext(f"Mode change to {COPTER_MODE_NAMES.get(int(p2), int(p2))} failed",
                            M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_FAILED
        return M.MAV_RESULT_ACCEPTED

    def handle_set_mode_message(self, msg) -> None:
        result = self.handle_set_mode_command(msg, msg.base_mode, float(msg.custom_mode), 0.0)
        self.ack(msg, M.MAVLINK_MSG_ID_SET_MODE, result)  # ArduPilot acks SET_MODE with command = 11

    def personality_command(self, msg, cmd: int, p: tuple) -> int:
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            if (self.custom_mode != CopterMode.GUIDED or not self.armed or not math.isfinite(p[6])
                    or p[6] > TAKEOFF_ALT_MAX_M):
                return M.MAV_RESULT_FAILED
            self.takeoff_alt_m = max(0.0, float(p[6]))
            self.enter_behaviour(Behaviour.TAKEOFF)
            return M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_NAV_LAND:
            return M.MAV_RESULT_ACCEPTED if self.set_copter_mode(CopterMode.LAND, "command") \
                else M.MAV_RESULT_FAILED
        return M.MAV_RESULT_UNSUPPORTED

    # ------------------------------------------------------------------------------------------------ setpoints
    def accept_setpoint_now(self) -> bool:
        return self.custom_mode in self.GUIDED_MODES  # handled only in guided modes

    def thrust_is_thrust(self) -> bool:
        return bool(int(self.param("GUID_OPTIONS")) & GUID_OPTIONS_THRUST)

    def min_thrust(self) -> float:
        return -1.0 if self.thrust_is_thrust() else 0.0

    def accept_setpoint(self, sp: Setpoint) -> None:
        super().accept_setpoint(sp)
        self.guided_timed_out = False
        if self.behaviour is not Behaviour.OFFBOARD:
            self.enter_behaviour(Behaviour.OFFBOARD)  # GUIDED switches to angle/rate control; no mode change

    def check_liveness(self) -> None:
        """GUID_TIMEOUT: angle/rate control without setpoints -> level at current yaw, zero rates, climb 0."""
        if (self.behaviour is OFFBOARD and self.setpoint is not None and not self.guided_timed_out
                and not self.signal_present()):
            self.guided_timed_out = True
            self.counters["guided_timeouts"] += 1
            self.setpoint = Setpoint(SetpointKind.LEVEL, self.t)
            self.log(f"guided timeout ({self.param('GUID_TIMEOUT'):g} s): levelling, climb rate 0, no mode change")

    # ------------------------------------------------------------------------------------------------ inner loop
    def make_stock_loop(self, gains):
        """AC_AttitudeControl_Multi with the ATC_* parameters (offboard.model.stock_loops.ardupilot_stock_loop)."""
        return ardupilot_stock_loop(self.param, gains, self.model.inertia_kg_m2, self.torque_authority(),
                                    self.vehicle.dt_s, self.vehicle.cfg.simbridge.rate_gain_scale)

    # ------------------------------------------------------------------------------------------------ actuation
    def climb_rate_thrust(self, vz_sp: float, on_ground: bool) -> float:
        """ArduCopter's climb-rate meaning of thrust: a vertical speed loop (the position controller's z axis)."""
        x = self.vehicle.x
        if on_ground and vz_sp <= 0.0:
            self.pos.reset()
            return 0.0
        thrust, _ = self.pos.update(x, None, float(x[8]), self.vehicle.dt_s, vz_sp=vz_sp, hold_xy=False)
        c = max(math.cos(x[6]) * math.cos(x[7]), TILT_COMPENSATION_MIN_COS)
        return min(thrust / c, self.model.thrust_max_N)

    def thrust_newtons(self, sp: Setpoint) -> float:
        if self.thrust_is_thrust():
            return max(0.0, sp.thrust) * self.model.thrust_max_N
        up, dn = self.param("WPNAV_SPEED_UP") / CM_PER_M, self.param("WPNAV_SPEED_DN") / CM_PER_M
        t = sp.thrust
        vz = (t - 0.5) * 2.0 * (up if t > 0.5 else dn)  # 0.5 holds altitude, 1 climbs at up, 0 descends at dn
        return self.climb_rate_thrust(vz, self.vehicle.on_ground())

    def offboard_actuation(self, on_ground: bool):
        sp = self.setpoint
        if sp is None or sp.kind is KIND_LEVEL:
            # GUIDED_NOGPS entry or after the guided timeout: level at the current yaw, zero climb rate
            thrust = self.climb_rate_thrust(0.0, on_ground)
            return self.attitude_control(level_quaternion_ned(self.vehicle.yaw_ned()), thrust, on_ground)
        return super().offboard_actuation(on_ground)

    def progress_behaviour(self, on_ground: bool) -> None:
        if self.hold_target is None:
            return
        if self.behaviour is TAKEOFF:
            if self.takeoff_reached():
                self.behaviour = HOLD
        elif self.behaviour is RTL and self.armed and self.over_home():
            self.behaviour = LAND
