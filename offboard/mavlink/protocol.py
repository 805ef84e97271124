"""MAVLink vocabulary shared by the service and simbridge: one dialect, the mode tables, masks and magic codes.

Facts and sources: ``../shared/reference/mavlink-autopilots.md`` (PX4 ``px4_custom_mode.h``, ``Commander.cpp``,
``mavlink_receiver.cpp``; ArduCopter ``mode.h``, ``GCS_MAVLink_Copter.cpp``; the MAVLink message definitions).

Importing this module selects MAVLink 2 (``MAVLINK20=1``) before pymavlink is imported, so signing works from the
first packet; import it before ``pymavlink.mavutil``.
"""

from __future__ import annotations

import os
from enum import IntEnum, IntFlag

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink: MAVLink 2 framing from the first packet (signing)
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402  (the one dialect: common + ArduPilot)

__all__ = [
    "M", "DIALECT", "PX4Main", "PX4Mode", "px4_pack", "px4_unpack", "PX4_MODE_NAMES", "px4_mode_name", "PX4_AUTO_SUB",
    "CopterMode", "copter_mode_name", "AttitudeMask", "ATTITUDE_ONLY", "ATTITUDE_AND_RATES", "RATES_ONLY",
    "GUID_OPTIONS_THRUST",
    "ARM_FORCE_MAGIC", "AP_ARM_FORCE_NO_CHECKS", "EARTH_RADIUS_M", "result_name", "GUARDED_MESSAGE_IDS",
    "AUTOPILOT_KINDS",
]

DIALECT = "ardupilotmega"  # pymavlink dialect name for mavutil.mavlink_connection(dialect=...)


# ------------------------------------------------------------------------------------------------------------ PX4

def px4_pack(main: int, sub: int = 0) -> int:
    """PX4 ``px4_custom_mode.h``: main mode in bits 16-23, sub mode in bits 24-31 of HEARTBEAT custom_mode."""
    return ((int(main) & 0xFF) << 16) | ((int(sub) & 0xFF) << 24)


def px4_unpack(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode; the inverse of :func:`px4_pack`."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


class PX4Main(IntEnum):
    """PX4 main modes (``px4_custom_mode.h`` PX4_CUSTOM_MAIN_MODE_*)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    TERMINATION = 10


PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6, "FOLLOW_TARGET": 8,
                "PRECLAND": 9}  # PX4_CUSTOM_SUB_MODE_AUTO_*


class PX4Mode(IntEnum):
    """The PX4 modes simbridge and the service name, as packed custom_mode values."""

    MANUAL = px4_pack(PX4Main.MANUAL)
    ALTCTL = px4_pack(PX4Main.ALTCTL)
    POSCTL = px4_pack(PX4Main.POSCTL)
    AUTO_TAKEOFF = px4_pack(PX4Main.AUTO, 2)
    AUTO_LOITER = px4_pack(PX4Main.AUTO, 3)  # "Hold"
    AUTO_MISSION = px4_pack(PX4Main.AUTO, 4)
    AUTO_RTL = px4_pack(PX4Main.AUTO, 5)
    AUTO_LAND = px4_pack(PX4Main.AUTO, 6)
    ACRO = px4_pack(PX4Main.ACRO)
    OFFBOARD = px4_pack(PX4Main.OFFBOARD)
    STABILIZED = px4_pack(PX4Main.STABILIZED)
    TERMINATION = px4_pack(PX4Main.TERMINATION)

    @property
    def main_sub(self) -> tuple[int, int]:
        return px4_unpack(self.value)


PX4_MODE_NAMES = {m.value: m.name for m in PX4Mode}


def px4_mode_name(custom_mode: int) -> str:
    """A PX4 custom_mode as a name (``AUTO_LOITER``), or ``PX4(main,sub)`` for one not in the table."""
    name = PX4_MODE_NAMES.get(int(custom_mode))
    if name is not None:
        return name
    main, sub = px4_unpack(custom_mode)
    return f"PX4({main},{sub})"


# ----------------------------------------------------------------------------------------------------- ArduCopter

class CopterMode(IntEnum):
    """ArduCopter ``mode.h`` mode numbers (HEARTBEAT custom_mode)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    FLIP = 14
    AUTOTUNE = 15
    POSHOLD = 16
    BRAKE = 17
    THROW = 18
    AVOID_ADSB = 19
    GUIDED_NOGPS = 20
    SMART_RTL = 21
    FLOWHOLD = 22
    FOLLOW = 23
    ZIGZAG = 24
    SYSTEMID = 25
    AUTOROTATE = 26
    AUTO_RTL = 27
    TURTLE = 28


def copter_mode_name(custom_mode: int) -> str:
    try:
        return CopterMode(int(custom_mode)).name
    except ValueError:
        return f"MODE{int(custom_mode)}"


# ------------------------------------------------------------------------------------------------ masks and codes

class AttitudeMask(IntFlag):
    """SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK of the message definitions)."""

    ROLL_RATE_IGNORE = M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE  # 1
    PITCH_RATE_IGNORE = M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE  # 2
    YAW_RATE_IGNORE = M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE  # 4
    THRUST_BODY_SET = 32  # ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET: newer than this pymavlink
    THROTTLE_IGNORE = M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE  # 64
    ATTITUDE_IGNORE = M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128
    RATES_IGNORE = 7  # all three body rates


ATTITUDE_ONLY = AttitudeMask.RATES_IGNORE  # attitude + thrust: what the service's attitude output sends
RATES_ONLY = AttitudeMask.ATTITUDE_IGNORE  # body rates + thrust: the rates output
# attitude + body-rate feed-forward + thrust (issue 20, [setpoint] feedforward): every rate given, as ArduCopter needs
ATTITUDE_AND_RATES = AttitudeMask(0)

# ArduCopter GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust (set) or a climb rate (clear)
GUID_OPTIONS_THRUST = 8
# MAV_CMD_COMPONENT_ARM_DISARM param2: force (MAVLink spec; PX4: disarm in flight; ArduPilot: no checks either way)
ARM_FORCE_MAGIC = 21196
# ArduPilot only: arm without pre-arm checks (GCS.h)
AP_ARM_FORCE_NO_CHECKS = 2989
# WGS-84 equatorial radius: the flat-earth map between the local NED frame and HOME_POSITION's lat/lon
EARTH_RADIUS_M = 6378137.0

AUTOPILOT_KINDS = {M.MAV_AUTOPILOT_PX4: "px4", M.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot"}

# Messages that command or steer a vehicle: with signing on, a vehicle accepts these only signed (docs/design.md §6).
GUARDED_MESSAGE_IDS = frozenset({
    M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT, M.MAVLINK_MSG_ID_SET_MODE,
    M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
    M.MAVLINK_MSG_ID_PARAM_SET, M.MAVLINK_MSG_ID_MANUAL_CONTROL, M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM,
    M.MAVLINK_MSG_ID_SETUP_SIGNING,
})


def result_name(result: int) -> str:
    """MAV_RESULT as its name without the prefix (``TEMPORARILY_REJECTED``); -1 (our timeout) is ``no answer``."""
    if result == -1:
        return "no answer"
    entry = M.enums["MAV_RESULT"].get(int(result))
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else str(result)
