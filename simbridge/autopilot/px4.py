"""PX4 on the wire: MAV_AUTOPILOT_PX4, packed custom_mode (main << 16 | sub << 24), OFFBOARD (main 6) only with a
live setpoint stream, COM_OF_LOSS_T -> AUTO/LOITER failsafe, refusals TEMPORARILY_REJECTED.

Sources: ``Commander.cpp`` (DO_SET_MODE, arming), ``mavlink_receiver.cpp`` (SET_MODE, SET_ATTITUDE_TARGET,
SET_ACTUATOR_CONTROL_TARGET), ``offboardCheck.cpp``; see ``../shared/reference/mavlink-autopilots.md``.
"""

from __future__ import annotations

import dataclasses
import math

from offboard.mavlink.protocol import PX4_AUTO_SUB, PX4_MODE_NAMES, M, PX4Main, PX4Mode, px4_pack, px4_unpack

from offboard.model.stock_loops import px4_stock_loop
from .behaviours import RTL, TAKEOFF, Behaviour
from .core import Autopilot
from .messages import firmware_version, geodetic_problem, geodetic_to_ned
from .setpoints import PX4_ATTITUDE_TARGET, SetpointKind

__all__ = ["PX4Autopilot"]

OFFBOARD_MODE = int(PX4Mode.OFFBOARD)  # (a plain int for the per-step check: an IntEnum member costs ~80 ns a read)


class PX4Autopilot(Autopilot):
    """PX4 on the wire. Boots in AUTO/LOITER (Hold), disarmed, STANDBY."""

    personality = "px4"
    autopilot_type = M.MAV_AUTOPILOT_PX4
    refuse = M.MAV_RESULT_TEMPORARILY_REJECTED
    BOOT_MODE = PX4Mode.AUTO_LOITER
    # what each mode flies (any other: hold)
    MODE_BEHAVIOUR = {PX4Mode.OFFBOARD: Behaviour.OFFBOARD, PX4Mode.AUTO_LOITER: Behaviour.HOLD,
                      PX4Mode.AUTO_LAND: Behaviour.LAND, PX4Mode.AUTO_TAKEOFF: Behaviour.TAKEOFF,
                      PX4Mode.AUTO_RTL: Behaviour.RTL, PX4Mode.TERMINATION: Behaviour.TERMINATE}
    NOT_ARMABLE = frozenset({PX4Mode.AUTO_LAND, PX4Mode.AUTO_RTL, PX4Mode.TERMINATION})
    # DO_SET_MODE main AUTO: the sub modes simbridge flies, and those it refuses
    AUTO_SUBS_FLOWN = frozenset(PX4_AUTO_SUB[n] for n in ("LOITER", "LAND", "TAKEOFF", "RTL"))
    AUTO_SUBS_REFUSED = frozenset(PX4_AUTO_SUB[n] for n in ("MISSION", "FOLLOW_TARGET", "PRECLAND", "READY"))
    # main modes that need a pilot (manual control input)
    MANUAL_MAINS = frozenset({PX4Main.MANUAL, PX4Main.ALTCTL, PX4Main.POSCTL, PX4Main.ACRO, PX4Main.STABILIZED})
    # commands that are a mode change: command -> (mode, STATUSTEXT said after it)
    MODE_COMMANDS = {M.MAV_CMD_NAV_LAND: (PX4Mode.AUTO_LAND, "Landing at current position"),
                     M.MAV_CMD_NAV_TAKEOFF: (PX4Mode.AUTO_TAKEOFF, None),
                     M.MAV_CMD_NAV_RETURN_TO_LAUNCH: (PX4Mode.AUTO_RTL, "Returning to launch")}
    ATTITUDE_TARGET_RULES = PX4_ATTITUDE_TARGET
    ACCEPTS_ACTUATOR_CONTROL = True
    SETPOINT_TIMEOUT_PARAM = "COM_OF_LOSS_T"
    ATTITUDE_P_PARAMS = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P")
    RATE_MAX_PARAMS = ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")
    # OURS: v1.13.3 (release): the last PX4 line that still took SET_ACTUATOR_CONTROL_TARGET, which simbridge does
    SW_VERSION = firmware_version(1, 13, 3)
    PARAM_ENCODING = M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE

    # ------------------------------------------------------------------------------------------------ reporting
    def mode_name(self) -> str:
        return PX4_MODE_NAMES.get(self.custom_mode, hex(self.custom_mode))

    def base_mode(self) -> int:
        bm = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            bm |= M.MAV_MODE_FLAG_SAFETY_ARMED
        main, _ = px4_unpack(self.custom_mode)
        if main == PX4Main.AUTO:
            bm |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        elif main == PX4Main.OFFBOARD:
            if self.setpoint is not None and self.setpoint.kind is SetpointKind.ATTITUDE:
                bm |= M.MAV_MODE_FLAG_STABILIZE_ENABLED  # attitude control on; rates/actuator only: not
        return bm

    def system_status(self) -> int:
        if self.custom_mode == PX4Mode.TERMINATION:
            return M.MAV_STATE_FLIGHT_TERMINATION
        if not self.armed:
            return M.MAV_STATE_STANDBY
        return M.MAV_STATE_CRITICAL if self.failsafe else M.MAV_STATE_ACTIVE

    # ------------------------------------------------------------------------------------------- arming, modes
    def can_arm(self) -> tuple[bool, str]:
        if self.custom_mode in self.NOT_ARMABLE:
            return False, f"{self.mode_name()} mode prevents arming"
        if self.custom_mode == PX4Mode.OFFBOARD and not self.signal_present():
            return False, "no offboard signal"
        return True, ""

    def auto_disarm_after_s(self):
        return self.param("COM_DISARM_LAND") if self.took_off else self.param("COM_DISARM_PRFLT")

    def takeoff_altitude(self) -> float:
        return self.param("MIS_TAKEOFF_ALT")

    def land_speed(self) -> float:
        return self.param("MPC_LAND_SPEED")

    def set_px4_mode(self, cm: int, reason: str = "", failsafe: bool = False) -> None:
        if cm == self.custom_mode:
            return
        prev = self.mode_name()
        self.custom_mode = int(cm)
        self.failsafe = failsafe
        b = self.MODE_BEHAVIOUR.get(self.custom_mode, Behaviour.HOLD)
        self.enter_behaviour(b)
        if b is Behaviour.OFFBOARD:
            self.vehicle.start_scenario()
        self.log(f"mode {prev} -> {self.mode_name()}{' (' + reason + ')' if reason else ''}")
        self.send(self.heartbeat())  # announce the change now, not at the next 1 Hz beat

    def handle_set_mode_command(self, msg, base: int, p2: float, p3: float) -> int:
        """Commander.cpp VEHICLE_CMD_DO_SET_MODE."""
        main, sub = int(p2), int(p3)
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            # "use base mode": AUTO -> mission, MANUAL_INPUT -> manual modes; none of which simbridge can fly
            if base & (M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED):
                self.statustext("Switching mode is currently not possible", M.MAV_SEVERITY_CRITICAL)
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            return M.MAV_RESULT_ACCEPTED  # PX4: nothing requested, nothing changed, ACCEPTED
        if main == PX4Main.OFFBOARD:
            if not self.signal_present():
                self.statustext("Switching to Offboard is currently not possible", M.MAV_SEVERITY_CRITICAL)
                self.statustext("No offboard signal", M.MAV_SEVERITY_CRITICAL)
                self.log("OFFBOARD refused: no setpoint stream")
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            self.set_px4_mode(PX4Mode.OFFBOARD, "command")
            return M.MAV_RESULT_ACCEPTED
        if main == PX4Main.AUTO:
            if sub == 0:
                sub = PX4_AUTO_SUB["MISSION"]
            if sub in self.AUTO_SUBS_FLOWN:
                self.set_px4_mode(px4_pack(PX4Main.AUTO, sub), "command")
                return M.MAV_RESULT_ACCEPTED
            text = ("Switching to this mode is currently not possible" if sub in self.AUTO_SUBS_REFUSED
                    else "Unsupported auto mode")
            self.statustext(text, M.MAV_SEVERITY_CRITICAL)
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if main in self.MANUAL_MAINS:
            self.statustext("Switching mode is currently not possible", M.MAV_SEVERITY_CRITICAL)
            self.statustext("No manual control input", M.MAV_SEVERITY_CRITICAL)
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        # unknown main mode: Commander leaves desired_nav_state unset -> no change, ACCEPTED
        return M.MAV_RESULT_ACCEPTED

    def handle_set_mode_message(self, msg) -> None:
        """mavlink_receiver.cpp: unpacks SET_MODE into a DO_SET_MODE; sends no ACK of its own."""
        main, sub = px4_unpack(msg.custom_mode)
        self.handle_set_mode_command(msg, msg.base_mode, float(main), float(sub))

    def personality_command(self, msg, cmd: int, p: tuple) -> int:
        if cmd in self.MODE_COMMANDS:
            mode, text = self.MODE_COMMANDS[cmd]
            self.set_px4_mode(mode, "command")
            if text:
                self.statustext(text)
            return M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_DO_SET_HOME:
            if p[0] > 0.5:  # param1 1: use the current position
                self.home_ned = self.vehicle.position_ned()
                return M.MAV_RESULT_ACCEPTED
            problem = geodetic_problem(p[4], p[5], p[6])
            if problem is not None:  # (PX4 Commander: DENIED unless finite; OURS: and a place on earth)
                self.counters["commands_denied_range"] += 1
                self.warn_limited("set_home", f"DO_SET_HOME denied: {problem}")
                return M.MAV_RESULT_DENIED
            o = self.options
            self.home_ned = geodetic_to_ned(p[4], p[5], p[6], (o.origin_lat_deg, o.origin_lon_deg, o.origin_alt_m))
            return M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_DO_FLIGHTTERMINATION:
            if not (math.isfinite(p[0]) and p[0] > 0.5) or not self.armed:
                return M.MAV_RESULT_DENIED
            self.set_px4_mode(PX4Mode.TERMINATION, "command")
            self.statustext("Flight termination active", M.MAV_SEVERITY_EMERGENCY)
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_UNSUPPORTED

    # ------------------------------------------------------------------------------------------------ inner loop
    def make_stock_loop(self, gains):
        """mc_att_control + mc_rate_control with the MC_* parameters (offboard.model.stock_loops.px4_stock_loop)."""
        return px4_stock_loop(self.param, gains, self.model.inertia_kg_m2, self.torque_authority(), self.vehicle.dt_s,
                              self.vehicle.cfg.simbridge.rate_gain_scale)

    # ------------------------------------------------------------------------------------------------- per step
    def check_liveness(self) -> None:
        if self.custom_mode == OFFBOARD_MODE and not self.signal_present():
            self.counters["failsafe_offboard_loss"] += 1
            self.set_px4_mode(PX4Mode.AUTO_LOITER, "offboard signal lost", failsafe=True)
            self.statustext("Failsafe activated: offboard signal lost", M.MAV_SEVERITY_CRITICAL)
            self.statustext("Switching to Hold", M.MAV_SEVERITY_INFO)

    def progress_behaviour(self, on_ground: bool) -> None:
        if not self.armed or self.hold_target is None:
            return
        if self.behaviour is TAKEOFF and self.takeoff_reached():
            target = self.hold_target.copy()
            self.set_px4_mode(PX4Mode.AUTO_LOITER, "takeoff complete")
            self.hold_target = target  # hold at the takeoff altitude, not where the climb was when it ended
        elif self.behaviour is RTL and self.over_home():
            self.behaviour = Behaviour.LAND  # RTL's land phase, still reported as AUTO/RTL
