"""The MAVLink link of the service: connection, tlog, binding to the vehicle, commands, parameters, setpoints.

pymavlink does the framing and signing (``mavutil.mavlink_connection``, ``setup_signing``), with the shared
HMAC-first check of :mod:`offboard.mavlink.signing`; the vocabulary (modes, masks, codes) is
:mod:`offboard.mavlink.protocol`. What the messages mean is the session's business (:mod:`.decoder`); what a
setpoint holds is :class:`~.setpoints.WireSetpoint`'s. Everything here is I/O.
"""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path

from ..mavlink.protocol import (ARM_FORCE_MAGIC, ATTITUDE_ONLY, AUTOPILOT_KINDS, DIALECT, RATES_ONLY, CopterMode, M,
                                PX4Mode)
from ..mavlink.signing import gcs_allows_unsigned, harden
from .decoder import VehicleInfo
from .setpoints import OutputMode, WireSetpoint

from pymavlink import mavutil  # noqa: E402  (after protocol, which selects MAVLink 2)

__all__ = ["MavLink", "LinkError"]


class LinkError(RuntimeError):
    """The vehicle could not be reached, refused, or went away. The message says what and what to check."""


class MavLink:
    """A pymavlink connection to one vehicle, with a tlog of both directions.

    ``url``: a pymavlink connection string; the service uses ``udpin:127.0.0.1:PORT`` (listen), as PX4 SITL and
    simbridge send to that port. Once the vehicle is discovered everything is sent to its address only.
    """

    def __init__(self, url: str, source_system: int = 255, source_component: int = M.MAV_COMP_ID_ONBOARD_COMPUTER,
                 signing_key: bytes | None = None, tlog: str | Path | None = None):
        self.url = url
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=source_system,
                                                   source_component=source_component, dialect=DIALECT)
        except OSError as exc:
            raise LinkError(f"cannot open {url}: {exc.strerror or exc} (is another program using the port?)") \
                from exc
        self.mav = self.conn.mav
        self.signed = signing_key is not None
        self.unsigned_rejected = 0
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=self._allow_unsigned)
            harden(self.mav)  # HMAC before the stream timestamp: a forged far-future frame cannot poison the stream
        self.tlog = None
        if tlog is not None:
            self.tlog = open(tlog, "wb")  # both directions, as mavutil's tlog format: >Q usec + message bytes
            self.mav.set_send_callback(self._log_sent)
        self.sent = 0
        self.received = 0
        self.target: VehicleInfo | None = None
        self.vehicle_address = None  # (host, port) the vehicle sends from, once discovered

    def __enter__(self) -> "MavLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- signing and logging -------------------------------------------------------------------------------------
    def _allow_unsigned(self, mav, msg_id) -> bool:
        if gcs_allows_unsigned(msg_id):
            return True
        self.unsigned_rejected += 1
        return False

    def _log_sent(self, msg) -> None:
        self.sent += 1
        self._log(msg)

    def _log(self, msg) -> None:
        if self.tlog is not None:
            self.tlog.write(struct.pack(">Q", int(time.time() * 1e6) & ~3) + msg.get_msgbuf())

    def close(self) -> None:
        try:
            self.conn.close()
        finally:
            if self.tlog is not None:
                self.tlog.flush()
                os.fsync(self.tlog.fileno())
                self.tlog.close()
                self.tlog = None

    # -- receiving -----------------------------------------------------------------------------------------------
    def recv(self, timeout_s: float):
        """Next message from the target (or any vehicle before discovery); None on timeout."""
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if msg is None:
            return None
        if msg.get_type() == "BAD_DATA":
            return None
        self.received += 1
        self._log(msg)
        if self.target is not None and msg.get_srcSystem() != self.target.sysid:
            return None
        if self.is_target_heartbeat(msg):
            self.target.update(msg)
            if self.conn.last_address != self.vehicle_address:
                self._bind_to(self.conn.last_address)  # the vehicle moved (restarted on another port)
        return msg

    def is_target_heartbeat(self, msg) -> bool:
        """The vehicle's own HEARTBEAT (its autopilot component, not a camera or a GCS on the same system id)."""
        t = self.target
        return t is not None and msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == t.compid \
            and msg.get_srcSystem() == t.sysid

    def wait_heartbeat(self, timeout_s: float, sysid: int | None = None, stop=None) -> VehicleInfo:
        """Wait for an autopilot's HEARTBEAT (ignoring GCSs and our own kind); raise LinkError on timeout.
        ``stop()`` returning True (Ctrl-C) ends the wait with KeyboardInterrupt."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if stop is not None and stop():
                raise KeyboardInterrupt
            msg = self.recv(min(0.2, max(0.0, deadline - time.monotonic())))
            if msg is None or msg.get_type() != "HEARTBEAT":
                continue
            if msg.autopilot == M.MAV_AUTOPILOT_INVALID or msg.type in (M.MAV_TYPE_GCS, M.MAV_TYPE_ONBOARD_CONTROLLER):
                continue
            if sysid is not None and msg.get_srcSystem() != sysid:
                continue
            kind = AUTOPILOT_KINDS.get(msg.autopilot, "generic")
            info = VehicleInfo(msg.get_srcSystem(), msg.get_srcComponent(), kind, msg.type)
            info.update(msg)
            self.target = info
            self.conn.target_system, self.conn.target_component = info.sysid, info.compid
            self._bind_to(self.conn.last_address)
            return info
        raise LinkError(f"no vehicle HEARTBEAT on {self.url} within {timeout_s:g} s "
                        "(is the simulator or autopilot running and sending to this port?)")

    def _bind_to(self, address) -> None:
        """From now on send only to the vehicle's address. (pymavlink's udpin would send every packet to every
        address that ever spoke to the port: a second vehicle or an intruder would get our setpoints.)"""
        if address is None or not hasattr(self.conn, "port"):
            return
        self.vehicle_address = address
        sock = self.conn.port

        def write(buf):
            try:
                sock.sendto(buf, self.vehicle_address)
            except OSError:  # e.g. ICMP port unreachable after the vehicle went away: the timeouts report it
                pass

        self.conn.write = write

    # -- commands ------------------------------------------------------------------------------------------------
    def command(self, command: int, params=(0, 0, 0, 0, 0, 0, 0), timeout_s: float = 1.0, on_message=None) -> int:
        """COMMAND_LONG and wait for its COMMAND_ACK; returns MAV_RESULT (or -1 on timeout).

        Messages that arrive meanwhile go to ``on_message`` (so state and heartbeats are not lost).
        """
        tgt = self.target
        p = list(params) + [0] * (7 - len(params))
        self.mav.command_long_send(tgt.sysid, tgt.compid, command, 0, *p)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.recv(max(0.0, deadline - time.monotonic()))
            if msg is None:
                continue
            if msg.get_type() == "COMMAND_ACK" and msg.command == command:
                return int(msg.result)
            if on_message is not None:
                on_message(msg)
        return -1

    def set_message_interval(self, msg_id: int, rate_hz: float, **kw) -> int:
        interval = -1 if rate_hz <= 0 else int(1e6 / rate_hz)
        return self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval), **kw)

    def request_px4_mode(self, mode: PX4Mode, **kw) -> int:
        """DO_SET_MODE with the CUSTOM flag, param2 = main mode, param3 = sub mode (Commander.cpp)."""
        main, sub = mode.main_sub
        return self.command(M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub), **kw)

    def request_ap_mode(self, mode: CopterMode, **kw) -> int:
        return self.command(M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode)), **kw)

    def arm(self, arm: bool, force: bool = False, **kw) -> int:
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (1 if arm else 0, ARM_FORCE_MAGIC if force else 0), **kw)

    def read_param(self, name: str, timeout_s: float = 1.0, on_message=None) -> float | None:
        """PARAM_REQUEST_READ; the value, or None if no PARAM_VALUE came back in time."""
        tgt = self.target
        self.mav.param_request_read_send(tgt.sysid, tgt.compid, name.encode(), -1)
        return self._wait_param(name, timeout_s, on_message)

    def set_param(self, name: str, value: float, timeout_s: float = 1.0, on_message=None) -> float | None:
        """PARAM_SET; the value the vehicle then reports, or None."""
        tgt = self.target
        self.mav.param_set_send(tgt.sysid, tgt.compid, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32)
        return self._wait_param(name, timeout_s, on_message)

    def _wait_param(self, name: str, timeout_s: float, on_message) -> float | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.recv(max(0.0, deadline - time.monotonic()))
            if msg is None:
                continue
            if msg.get_type() == "PARAM_VALUE" and msg.param_id.rstrip("\x00") == name:
                return float(msg.param_value)
            if on_message is not None:
                on_message(msg)
        return None

    # -- setpoints -----------------------------------------------------------------------------------------------
    def send(self, sp: WireSetpoint) -> None:
        """Send one setpoint as its mode's message."""
        if sp.mode is OutputMode.TORQUE:
            self.send_actuators(sp.time_boot_ms * 1000, sp.torque_frd01, sp.thrust01)
        elif sp.mode is OutputMode.ATTITUDE:
            self.send_attitude(sp.time_boot_ms, sp.q_wxyz, sp.thrust01)
        else:
            self.send_rates(sp.time_boot_ms, sp.rates_frd_rad_s, sp.thrust01)

    def send_attitude(self, time_boot_ms: int, q_wxyz, thrust01: float) -> None:
        """SET_ATTITUDE_TARGET, attitude + thrust (type_mask 7: body rates ignored)."""
        tgt = self.target
        self.mav.set_attitude_target_send(time_boot_ms & 0xFFFFFFFF, tgt.sysid, tgt.compid, ATTITUDE_ONLY,
                                          [float(v) for v in q_wxyz], 0.0, 0.0, 0.0, float(thrust01))

    def send_rates(self, time_boot_ms: int, rates_frd, thrust01: float) -> None:
        """SET_ATTITUDE_TARGET, body rates + thrust (type_mask 128: attitude ignored)."""
        tgt = self.target
        self.mav.set_attitude_target_send(time_boot_ms & 0xFFFFFFFF, tgt.sysid, tgt.compid, RATES_ONLY,
                                          [1.0, 0.0, 0.0, 0.0], float(rates_frd[0]), float(rates_frd[1]),
                                          float(rates_frd[2]), float(thrust01))

    def send_actuators(self, time_usec: int, torque_frd01, thrust01: float) -> None:
        """SET_ACTUATOR_CONTROL_TARGET group 0: [roll, pitch, yaw] torques -1..1 (FRD), throttle 0..1."""
        tgt = self.target
        controls = [float(torque_frd01[0]), float(torque_frd01[1]), float(torque_frd01[2]), float(thrust01),
                    0.0, 0.0, 0.0, 0.0]
        self.mav.set_actuator_control_target_send(int(time_usec), 0, tgt.sysid, tgt.compid, controls)
