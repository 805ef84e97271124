"""A second MAVLink link on a real SITL that watches what the vehicle really does, with or without the service.

The fault tests (tests/test_sitl_faults.py on ArduCopter, tests/test_sitl_px4_faults.py on PX4 SIH) open it beside
the service's link, so the vehicle is still seen after the service is gone:

* ArduCopter: ``udpin`` on the port its ``--serial1 udpclient`` sends to; the truth is SIM_STATE (lat_int /
  lon_int degE7, alt m, vd m/s down).
* PX4: ``udpout`` to its GCS link (it listens on 18570 + instance and, once it has heard from us, sends to our
  address); the truth is its ground truth HIL_STATE_QUATERNION (lat / lon degE7, alt mm, vz cm/s down: SIH's own
  state, as tests/sitl_truth.py reads it), mapped with PX4's own projection.

Each truth sample is timed by the vehicle's clock: the time_boot_ms of the last ATTITUDE before it (neither truth
message carries it; as tests/sitl_truth.py). Rows are (wall s, vehicle s, east m, north m, height m over the first
sample, down speed m/s).
"""

from __future__ import annotations

import math
import struct
import threading
import time

from sitl_truth import EARTH_RADIUS_M, px4_project

SIM_STATE, HIL_STATE_QUATERNION = 108, 115
TRUTH_ID = {"arducopter": SIM_STATE, "px4": HIL_STATE_QUATERNION}
# PX4's GCS link streams these at 10-50 Hz of its time unasked (etc/init.d-posix/px4-rc.mavlink): turned off on the
# observer's link (its own, the service's is another), so that a Python thread keeps up at x5
PX4_GCS_STREAMS_OFF = (32, 33, 31, 83, 85, 36, 65, 106)  # LOCAL_POSITION_NED ... OPTICAL_FLOW_RAD


class Observer:
    """A pymavlink link (``url``: ``udpin:...`` or ``udpout:...``) read by a thread until :meth:`close` (bounded by
    ``max_s`` of wall time). It asks for the truth and ATTITUDE at ``rate_hz`` (again every second until the truth
    comes) and keeps ``truth`` rows (module docstring), ``beats`` (wall s, armed, custom mode, system status),
    ``texts`` (wall s, STATUSTEXT) and ``params`` (name: value, from PARAM_VALUE)."""

    def __init__(self, url: str, kind: str, rate_hz: float = 50.0, max_s: float = 300.0):
        from offboard.mavlink.protocol import M  # noqa: F401  (MAVLink 2 before pymavlink.mavutil)
        from pymavlink import mavutil

        self.kind, self.rate_hz, self.outbound = kind, rate_hz, url.startswith("udpout")
        self.conn = mavutil.mavlink_connection(url, source_system=249, source_component=190, dialect="ardupilotmega")
        self.truth, self.beats, self.texts, self.params = [], [], [], {}
        self.att_ms, self.origin, self.asked_s, self.sysid = None, None, 0.0, 1  # (PX4 SITL: instance + 1)
        self.lock, self.done = threading.Lock(), threading.Event()
        self.deadline = time.monotonic() + max_s
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        from offboard.mavlink.protocol import M

        while not self.done.is_set() and time.monotonic() < self.deadline:
            now = time.monotonic()
            # (udpin can answer only once the vehicle has sent; udpout tells PX4 where we are by asking)
            if not self.truth and now - self.asked_s > 1.0 and (self.beats or self.outbound):
                self.asked_s = now
                self._ask(M)
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is not None:
                self._take(msg, time.monotonic(), M)

    def _ask(self, M) -> None:
        asks = [(TRUTH_ID[self.kind], self.rate_hz), (M.MAVLINK_MSG_ID_ATTITUDE, self.rate_hz)]
        if self.kind == "px4":
            asks += [(mid, -1.0) for mid in PX4_GCS_STREAMS_OFF]
        for mid, hz in asks:
            self.conn.mav.command_long_send(self.sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid,
                                            1e6 / hz if hz > 0 else -1, 0, 0, 0, 0, 0)

    def _take(self, msg, now: float, M) -> None:
        t = msg.get_type()
        with self.lock:
            if t == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.sysid = msg.get_srcSystem()
                self.beats.append((now, bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), msg.custom_mode,
                                   msg.system_status))
            elif t == "ATTITUDE":
                self.att_ms = msg.time_boot_ms
            elif t == "STATUSTEXT":
                self.texts.append((now, msg.text))
            elif t == "PARAM_VALUE":
                self.params[msg.param_id] = _param_value(msg, M)
            elif t in ("SIM_STATE", "HIL_STATE_QUATERNION") and self.att_ms is not None:
                self.truth.append(self._row(msg, now))

    def _row(self, msg, now: float) -> tuple:
        if msg.get_type() == "SIM_STATE":
            lat, lon, alt, down = msg.lat_int * 1e-7, msg.lon_int * 1e-7, float(msg.alt), float(msg.vd)
        else:
            lat, lon, alt, down = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, msg.vz * 0.01
        if self.origin is None:
            self.origin = (lat, lon, alt, math.cos(math.radians(lat)))
        o = self.origin
        if self.kind == "px4":  # (EKF2's own map: tests/sitl_truth.py)
            north, east = (float(x) for x in px4_project(lat, lon, o[0], o[1]))
        else:
            north = math.radians(lat - o[0]) * EARTH_RADIUS_M
            east = math.radians(lon - o[1]) * EARTH_RADIUS_M * o[3]
        return now, self.att_ms / 1000.0, east, north, alt - o[2], down

    def last(self):
        with self.lock:
            return (self.truth[-1] if self.truth else None), (self.beats[-1] if self.beats else None)

    def since(self, wall_s: float):
        with self.lock:
            return [r for r in self.truth if r[0] >= wall_s], [b for b in self.beats if b[0] >= wall_s]

    def wait(self, pred, timeout_s: float, what: str) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if pred():
                return
            time.sleep(0.02)
        raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")

    def set_mode(self, mode: int) -> None:
        """DO_SET_MODE to the custom ``mode`` (ArduCopter's number; PX4's packed main / sub mode)."""
        from offboard.mavlink.protocol import M, px4_unpack

        params = px4_unpack(mode) if self.kind == "px4" else (mode, 0)
        self.conn.mav.command_long_send(self.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                        *params, 0, 0, 0, 0)

    def set_param(self, name: str, value: float, timeout_s: float = 10.0) -> None:
        """PARAM_SET (a float, as ArduPilot takes every parameter), asked again every second until PARAM_VALUE
        says ``value`` (wall ``timeout_s``; AssertionError after it)."""
        from offboard.mavlink.protocol import M

        # PARAM_VALUE as read (_param_value): the value, or, for an integer type, the float's bytes as an integer
        # (PX4's encoding; ArduPilot sends the integer's value as a float, which that reading turns into its bytes)
        said = (float(value), struct.unpack("<i", struct.pack("<f", float(value)))[0])
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.conn.mav.param_set_send(self.sysid, 1, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32)
            t_next = time.monotonic() + 1.0
            while time.monotonic() < min(t_next, end):
                with self.lock:
                    if self.params.get(name) in said:
                        return
                time.sleep(0.02)
        raise AssertionError(f"{name} not set to {value:g} within {timeout_s:g} s")

    def read_params(self, names, timeout_s: float = 10.0) -> dict:
        """The vehicle's values of ``names`` (PARAM_REQUEST_READ, asked again every second; wall ``timeout_s``)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self.lock:
                missing = [n for n in names if n not in self.params]
            if not missing:
                break
            for n in missing:
                self.conn.mav.param_request_read_send(self.sysid, 1, n.encode(), -1)
            time.sleep(1.0)
        with self.lock:
            return {n: self.params.get(n) for n in names}

    def close(self) -> None:
        self.done.set()
        self.thread.join(timeout=2.0)
        self.conn.close()


def _param_value(msg, M) -> float:
    """PARAM_VALUE's value; an integer type (PX4 encodes them bytewise in the float) as its integer."""
    if msg.param_type in (M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_UINT32, M.MAV_PARAM_TYPE_INT8,
                          M.MAV_PARAM_TYPE_UINT8, M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_UINT16):
        return struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
    return float(msg.param_value)


def height(obs: Observer) -> float:
    row, _ = obs.last()
    return row[4] if row else 0.0


def armed(obs: Observer) -> bool:
    _, beat = obs.last()
    return bool(beat and beat[1])


def mode(obs: Observer) -> int | None:
    _, beat = obs.last()
    return beat[2] if beat else None


def px4_name(custom_mode: int) -> str:
    from offboard.mavlink.protocol import px4_mode_name

    return px4_mode_name(custom_mode)


def contact(rows) -> tuple:
    """The truth's ground contact in the observer's ``rows``: the first row within 0.05 m of the ground, and the
    largest down speed (m/s) in the 0.3 s of vehicle time before it."""
    touch = next((r for r in rows if r[4] < 0.05), rows[-1])
    return touch, max(r[5] for r in rows if touch[1] - 0.3 <= r[1] <= touch[1])


def land_and_measure(obs: Observer, land_mode: int, timeout_s: float = 120.0) -> dict:
    """The observer's LAND (the autopilot's ``land_mode``); wait for the disarm; the truth at ground contact
    (:func:`contact`)."""
    t0 = time.monotonic()
    for _ in range(5):
        obs.set_mode(land_mode)
        try:
            obs.wait(lambda: mode(obs) == land_mode or not armed(obs), 3.0, "LAND")
            break
        except AssertionError:
            continue
    obs.wait(lambda: not armed(obs), timeout_s, "the disarm after LAND")
    rows, _ = obs.since(t0)
    touch, speed = contact(rows)
    return {"contact_speed_m_s": speed, "land_s": touch[1] - rows[0][1], "from_height_m": rows[0][4]}


def assert_lands_softly(obs: Observer, land_mode: int, since_wall_s: float) -> dict:
    """The observer's LAND (:func:`land_and_measure`) touches down under 1 m/s by the truth; said with the
    vehicle's texts since ``since_wall_s``. The measurement."""
    landed = land_and_measure(obs, land_mode)
    print(f"LAND from {landed['from_height_m']:.2f} m: on the ground after {landed['land_s']:.1f} s, contact "
          f"speed {landed['contact_speed_m_s']:.2f} m/s (truth); it said "
          f"{[t for w, t in obs.texts if w >= since_wall_s]}")
    assert landed["contact_speed_m_s"] < 1.0
    return landed


def dump(rows, path) -> None:
    """The observer's truth rows as CSV (for the docs page's figures and a failure's post-mortem)."""
    with open(path, "w") as f:
        f.write("wall_s,vehicle_s,east_m,north_m,height_m,down_speed_m_s\n")
        f.writelines(",".join(f"{x:.4f}" for x in r) + "\n" for r in rows)
