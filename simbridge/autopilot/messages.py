"""Messages out: one builder per message the vehicle sends (``_msg_<NAME>``), the stream table and its schedule
(:meth:`MessagesMixin.due_streams`), and the flat-earth map between the local NED frame and HOME_POSITION's
latitude and longitude."""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from offboard.mavlink.protocol import EARTH_RADIUS_M, M

from ..options import DEFAULT_RATES_HZ, STREAM_IDS
from .behaviours import Behaviour

__all__ = ["MessagesMixin", "STREAM_NAMES", "REQUESTABLE", "firmware_version", "ned_to_geodetic", "geodetic_to_ned",
           "geodetic_problem", "int32"]

STREAM_NAMES = {v: k for k, v in STREAM_IDS.items()}
# what REQUEST_MESSAGE can ask for: every stream, and AUTOPILOT_VERSION
REQUESTABLE = {**STREAM_NAMES, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: "AUTOPILOT_VERSION"}

# what SYS_STATUS says is present, enabled and (but for the prearm check while arming is refused) healthy
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
           | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_PREARM_CHECK)
UINT16_MAX = 65535
# HEARTBEAT mavlink_version: MAVLink protocol version 3 (the field says "MAVLink version, not writable by user")
MAVLINK_PROTOCOL_VERSION = 3
# AUTOPILOT_VERSION: the custom version fields and the uid (ASCII "SSNN" in the top half, the sysid below)
CUSTOM_VERSION = list(b"simbrdg\0")
UID_BASE = 0x5353_4E4E_0000_0000



def firmware_version(major: int, minor: int, patch: int, kind: int = M.FIRMWARE_VERSION_TYPE_OFFICIAL) -> int:
    """AUTOPILOT_VERSION flight_sw_version: major, minor, patch and FIRMWARE_VERSION_TYPE, one byte each."""
    return (major << 24) | (minor << 16) | (patch << 8) | kind


# ------------------------------------------------------------------------------------------------------- geodesy

def ned_to_geodetic(ned, origin: tuple[float, float, float]) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of a local NED point; ``origin`` = (lat, lon, alt) of the local frame."""
    lat0, lon0, alt0 = origin
    n, e, d = ned
    lat = lat0 + math.degrees(n / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - d


# OURS: a home (DO_SET_HOME) lies between 1 km below sea level (the Dead Sea shore is at -430 m) and 100 km above it;
# the flat-earth map and HOME_POSITION's int32 millimetres (+-2147 km) both hold there
HOME_ALT_RANGE_M = (-1000.0, 100_000.0)
INT32_MIN, INT32_MAX = -2**31, 2**31 - 1


def geodetic_problem(lat: float, lon: float, alt: float) -> str | None:
    """Why (lat deg, lon deg, alt m AMSL) cannot be a home position (None if it can)."""
    if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
        return "not finite"
    if not -90.0 <= lat <= 90.0 or not -180.0 <= lon <= 180.0:
        return f"latitude {lat:g} / longitude {lon:g} out of range"
    lo, hi = HOME_ALT_RANGE_M
    if not lo <= alt <= hi:
        return f"altitude {alt:g} m outside {lo:g}..{hi:g} m"
    return None


def int32(value: float) -> int:
    """``value`` rounded to an int32 wire field, saturated (0 if not finite): a builder never makes an unpackable
    message, whatever state it reports."""
    if not math.isfinite(value):
        return 0
    return int(min(max(round(value), INT32_MIN), INT32_MAX))


def geodetic_to_ned(lat: float, lon: float, alt: float, origin: tuple[float, float, float]) -> np.ndarray:
    """The inverse of :func:`ned_to_geodetic`."""
    lat0, lon0, alt0 = origin
    n = math.radians(lat - lat0) * EARTH_RADIUS_M
    e = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return np.array([n, e, alt0 - alt])


# stream name -> its builder's attribute "_msg_<NAME>", interned (getattr with a fresh string misses the type's
# attribute cache; see core.handler_attribute)
_BUILDER_ATTRIBUTES = {name: sys.intern("_msg_" + name) for name in REQUESTABLE.values()}


class _DueSchedule:
    """What :meth:`MessagesMixin.due_streams` works out from the stream table once, not at every step: the streams
    that are on and not excluded, ``(interval, builder attribute)`` in table order, and the next step at which one
    of them falls due. Valid while the table stays at ``version`` (:meth:`MessagesMixin.set_stream_interval` moves
    it on) and for the one ``exclude`` it was made for. ``last < step < next``: nothing is due at ``step``, as
    ``step % n != 0`` for every interval ``n`` there (``next`` is the least multiple above ``last``)."""

    __slots__ = ("streams", "exclude", "version", "last", "next")

    def __init__(self, intervals: dict, exclude, version: int):
        self.streams = tuple((n, _BUILDER_ATTRIBUTES[STREAM_NAMES[mid]]) for mid, n in intervals.items()
                             if n and mid not in exclude)
        self.exclude, self.version = exclude, version
        self.last = self.next = 0  # (nothing is skipped until moved_to has run once)

    def moved_to(self, step: int) -> None:
        """``step`` was answered in full: until the next multiple of an interval, nothing is due."""
        self.last = step
        self.next = min(((step // n + 1) * n for n, _ in self.streams), default=step + 2**62)


class MessagesMixin:
    """Builds what the vehicle says; owns the stream table (:attr:`interval_steps`, message id -> plant steps,
    0 = off). The personality supplies :attr:`SW_VERSION`, :attr:`PARAM_ENCODING` and the hooks :meth:`mode_name`,
    :meth:`base_mode`, :meth:`system_status` and :meth:`can_arm` (for SYS_STATUS)."""

    SW_VERSION = 0  # AUTOPILOT_VERSION flight_sw_version (see :func:`firmware_version`)
    PARAM_ENCODING = 0  # the MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_* bit of the personality

    def _init_streams(self) -> None:
        rates = dict(DEFAULT_RATES_HZ[self.personality])
        for k, v in self.options.rates_hz.items():
            if k not in rates:
                raise ValueError(f"unknown stream {k!r}; known: {', '.join(rates)}")
            rates[k] = float(v)
        self.default_interval_steps = {STREAM_IDS[k]: self.hz_to_steps(v) for k, v in rates.items()}
        self.interval_steps = dict(self.default_interval_steps)
        self.streams_version = 0  # moves on at every change of interval_steps (set_stream_interval)
        self._due = None  # due_streams' schedule (_DueSchedule), valid for one streams_version and one exclude

    def set_stream_interval(self, mid: int, steps: int) -> None:
        """Stream ``mid`` every ``steps`` plant steps (0 = off). The one place :attr:`interval_steps` changes after
        boot: it moves :attr:`streams_version` on, which invalidates what was worked out from the table (the
        schedule of :meth:`due_streams`, the bridge's wall-clock streams)."""
        self.interval_steps[mid] = steps
        self.streams_version += 1
        self._due = None

    def hz_to_steps(self, hz: float) -> int:
        """A stream rate as an interval in plant steps (0 = off)."""
        if not hz > 0:
            return 0
        return max(1, int(round(1.0 / (hz * self.vehicle.dt_s))))

    def due_streams(self, step: int, exclude=()) -> list | tuple:
        """Messages whose interval divides ``step`` (sim-time scheduling), except the ``exclude`` ids; in the order
        of the stream table. Most steps nothing is due: the schedule (:class:`_DueSchedule`) knows the next step at
        which something is, and answers an empty tuple before it without looking at the table."""
        due = self._due
        if due is None or due.exclude is not exclude or due.version != self.streams_version:
            due = self._due = _DueSchedule(self.interval_steps, exclude, self.streams_version)
        elif due.last < step < due.next:
            return ()
        out = []
        for n, attribute in due.streams:
            if step % n == 0:
                out.append(getattr(self, attribute)())
        due.moved_to(step)
        return out

    def build(self, name: str):
        """The message ``name`` (a key of :data:`REQUESTABLE`'s values) as the vehicle would send it now."""
        fn = getattr(self, _BUILDER_ATTRIBUTES.get(name) or "_msg_" + name, None)
        if fn is None:
            raise KeyError(name)
        return fn()

    def heartbeat(self):
        return self._msg_HEARTBEAT()

    # ----------------------------------------------------------------------------------------- personality hooks
    def mode_name(self) -> str:
        raise NotImplementedError

    def base_mode(self) -> int:
        raise NotImplementedError

    def system_status(self) -> int:
        raise NotImplementedError

    def capabilities(self) -> int:
        return (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | self.PARAM_ENCODING)

    # --------------------------------------------------------------------------------------------------- builders
    def landed_state(self) -> int:
        if self.vehicle.on_ground():
            return M.MAV_LANDED_STATE_ON_GROUND
        if self.behaviour is Behaviour.TAKEOFF:
            return M.MAV_LANDED_STATE_TAKEOFF
        if self.behaviour is Behaviour.LAND:
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    def _msg_HEARTBEAT(self):
        return self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, self.autopilot_type, self.base_mode(),
                                         self.custom_mode, self.system_status(), MAVLINK_PROTOCOL_VERSION)

    def _msg_ATTITUDE(self):
        return self.mav.attitude_encode(*self.fields_ATTITUDE())

    def fields_ATTITUDE(self) -> tuple:
        """ATTITUDE's fields now."""
        return self.fields_state()[0]

    def fields_state(self) -> tuple[tuple, tuple]:
        """ATTITUDE's and LOCAL_POSITION_NED's fields now, from one read of the clock and of the state: the lockstep
        frame packs these without building the messages (they go out every step)."""
        v = self.vehicle
        t = v.time_boot_ms
        s = v.mavlink_state()
        return (t, s[0], s[1], s[2], s[3], s[4], s[5]), (t, s[6], s[7], s[8], s[9], s[10], s[11])

    def _msg_ATTITUDE_QUATERNION(self):
        v = self.vehicle
        q = v.quaternion_ned()
        w = v.body_rates_frd()
        return self.mav.attitude_quaternion_encode(v.time_boot_ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2],
                                                   [0, 0, 0, 0])

    def _msg_LOCAL_POSITION_NED(self):
        return self.mav.local_position_ned_encode(*self.fields_LOCAL_POSITION_NED())

    def fields_LOCAL_POSITION_NED(self) -> tuple:
        """LOCAL_POSITION_NED's fields now."""
        return self.fields_state()[1]

    def _msg_ATTITUDE_TARGET(self):
        r = self.last_rate_sp
        return self.mav.attitude_target_encode(self.vehicle.time_boot_ms, self.last_type_mask, list(self.last_q_sp),
                                               r[0], r[1], r[2], max(0.0, min(1.0, self.last_thrust_norm)))

    def _msg_ACTUATOR_CONTROL_TARGET(self):
        c = [float(self.last_torque_norm[0]), float(self.last_torque_norm[1]), float(self.last_torque_norm[2]),
             float(self.last_thrust_norm), 0.0, 0.0, 0.0, 0.0]
        return self.mav.actuator_control_target_encode(self.vehicle.time_boot_us, 0, c)

    def _msg_SYS_STATUS(self):
        health = SENSORS
        if not self.can_arm()[0]:
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        errors = min(self.link_counters.get("bad_datagrams", 0), UINT16_MAX)
        # OURS: load 10 %, battery 16.2 V, current and remaining unknown (-1), no drops; errors_comm
        return self.mav.sys_status_encode(SENSORS, SENSORS, health, 100, 16200, -1, -1, 0, errors, 0, 0, 0, 0)

    def _msg_EXTENDED_SYS_STATE(self):
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, self.landed_state())

    def _msg_SYSTEM_TIME(self):
        return self.mav.system_time_encode(int(time.time() * 1e6), self.vehicle.time_boot_ms)

    def _msg_HOME_POSITION(self):
        o = self.options
        n, e, d = (float(c) for c in self.home_ned)
        lat, lon, alt = ned_to_geodetic((n, e, d), (o.origin_lat_deg, o.origin_lon_deg, o.origin_alt_m))
        return self.mav.home_position_encode(int32(lat * 1e7), int32(lon * 1e7), int32(alt * 1000),
                                             n, e, d, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self.vehicle.time_boot_us)

    def _msg_AUTOPILOT_VERSION(self):
        c = CUSTOM_VERSION
        return self.mav.autopilot_version_encode(self.capabilities(), self.SW_VERSION, 0, 0, 0, c, c, c, 0, 0,
                                                 UID_BASE | self.sysid)
