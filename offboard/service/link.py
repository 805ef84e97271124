"""The MAVLink link of the service: one vehicle, found by asking, pinned by address; its commands, parameters and
setpoints; the tlog.

pymavlink does the framing and signing (a ``MAVLink`` object, with the shared HMAC-first check of
:mod:`offboard.mavlink.signing`); the socket, the per-datagram parse and the pinning are :mod:`.transport`'s; the
vocabulary (modes, masks, codes) is :mod:`offboard.mavlink.protocol`. What the messages mean is the session's
business (:mod:`.decoder`); what a setpoint holds is :class:`~.setpoints.WireSetpoint`'s. Everything here is I/O.

Discovery (the heartbeat race; the answer race): :mod:`.discovery`. A HEARTBEAT only makes
its sender a *candidate*; each candidate is asked (REQUEST_MESSAGE AUTOPILOT_VERSION, to its address alone); the
vehicle is the one that answers, pinned by address if asked, and two that answer are refused, not raced. From then
on only that address is heard and only it is sent to.
"""

from __future__ import annotations

import collections
import time
from pathlib import Path

from ..mavlink.protocol import ARM_FORCE_MAGIC, ATTITUDE_AND_RATES, ATTITUDE_ONLY, RATES_ONLY, M
from ..mavlink.fastpath import FramePacker, StateLane
from ..mavlink.signing import gcs_allows_unsigned, harden, signing_timestamp_now
from .decoder import VehicleInfo
from .discovery import PROBE_COMMAND, PROBE_INTERVAL_S, WINDOW_S, Discovery
from .setpoints import OutputMode, WireSetpoint
from .tlog import TlogWriter
from .transport import UdpTransport

__all__ = ["MavLink", "LinkError", "VehicleLost"]

# what a vehicle streams, decoded on the lean path when a datagram holds nothing else: the state, and
# the streams PX4 (and simbridge) send beside it
LEAN_IDS = (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_HEARTBEAT,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_ATTITUDE_TARGET,
            M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_ACTUATOR_CONTROL_TARGET)
_ACTUATORS = M.MAVLink_set_actuator_control_target_message
_ATTITUDE_TARGET = M.MAVLink_set_attitude_target_message


class LinkError(RuntimeError):
    """The vehicle could not be reached, refused, or went away. The message says what and what to check."""


class VehicleLost(LinkError):
    """The vehicle was lost in flight: it went silent, disarmed or crashed. The run is ``lost``, not completed."""


class MavLink:
    """A MAVLink 2 link on ``udpin`` ``host:port`` to one vehicle, with a tlog of both directions.

    ``tlog``: the tlog's path (None: no tlog); ``tlog_max_bytes`` caps it (:class:`~.tlog.TlogWriter`)."""

    def __init__(self, host: str, port: int, source_system: int = 255,
                 source_component: int = M.MAV_COMP_ID_ONBOARD_COMPUTER, signing_key: bytes | None = None,
                 tlog: str | Path | None = None, tlog_max_bytes: int | None = None):
        self.url = f"udpin:{host}:{port}"
        try:
            self.transport = UdpTransport(host, port)
        except OSError as exc:
            raise LinkError(f"cannot listen on udp {host}:{port}: {exc.strerror or exc} (is another program "
                            "using the port?)") from exc
        self.url = f"udpin:{host}:{self.transport.local_address[1]}"  # (port 0: the one the system chose)
        self.mav = M.MAVLink(self.transport, source_system, source_component)
        self.transport.attach(self.mav, LEAN_IDS)
        self.lane = StateLane(self.mav, self.transport.lean)
        # the state datagrams of the pinned vehicle, straight to floats: the lane, once the vehicle is pinned (and
        # fastcrc is there)
        self._open_lane: StateLane | None = None
        self.packer = FramePacker(self.mav)  # the setpoints' bytes, as pymavlink packs them (signed: by pymavlink)
        self.signed = signing_key is not None
        self.unsigned_rejected = 0
        if signing_key is not None:
            s = self.mav.signing
            s.secret_key, s.sign_outgoing, s.link_id = bytes(signing_key), True, 0
            s.timestamp = signing_timestamp_now()
            s.allow_unsigned_callback = self._allow_unsigned
            harden(self.mav)  # HMAC before the stream timestamp: a forged far-future frame cannot poison the stream
        self.tlog = TlogWriter(tlog, tlog_max_bytes) if tlog is not None else None
        self.mav.set_send_callback(self._log_sent)
        self.sent = 0
        self.setpoints_framed = 0  # setpoint frames sent (resends too): what a lockstep vehicle's clock moves by
        self.received = 0
        self.other_ids = 0  # messages from the vehicle's address with another sysid/compid: ignored
        self.target: VehicleInfo | None = None
        self._queue: collections.deque = collections.deque()

    def __enter__(self) -> "MavLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def vehicle_address(self):
        return self.transport.pinned

    @property
    def counters(self) -> dict:
        return {**self.transport.counters, "other_ids": self.other_ids,
                "foreign_addresses": len(self.transport.foreign_addresses)}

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
            self.tlog.write(msg.get_msgbuf())

    def close(self) -> None:
        try:
            self.transport.close()
        finally:
            if self.tlog is not None:
                self.tlog.close()

    # -- receiving -----------------------------------------------------------------------------------------------
    def receive(self, timeout_s: float, drain: bool = True) -> list:
        """Everything the vehicle sent that has arrived (waiting up to ``timeout_s`` for the first datagram): message
        objects, and for its state datagrams the state lane's ``(name, time_boot_ms, values, frame)`` tuples
        (:class:`~offboard.mavlink.fastpath.StateLane`: only the vehicle's ids take it, so they are its own).
        ``drain`` False: only the first datagram's (lockstep; :meth:`UdpTransport.poll`)."""
        queue = self._queue
        out = list(queue) if queue else []
        queue.clear()
        lane, tlog = self._open_lane, self.tlog
        for msg, _ in self.transport.poll(0.0 if out else timeout_s, lane, drain):
            if msg.__class__ is tuple:
                self.received += 1
                if tlog is not None:
                    tlog.write(msg[3])
                out.append(msg)
            elif self._from_target(msg):
                out.append(msg)
        return out

    def recv(self, timeout_s: float):
        """The vehicle's next message; None on timeout."""
        if not self._queue:
            deadline = time.monotonic() + timeout_s
            while not self._queue:
                for msg, _ in self.transport.poll(max(0.0, deadline - time.monotonic())):
                    if self._from_target(msg):
                        self._queue.append(msg)
                if time.monotonic() >= deadline:
                    break
        return self._queue.popleft() if self._queue else None

    def _from_target(self, msg) -> bool:
        t = self.target
        if msg.get_srcSystem() != t.sysid or msg.get_srcComponent() != t.compid:
            self.other_ids += 1
            return False
        self.received += 1
        self._log(msg)
        if msg.get_type() == "HEARTBEAT":
            t.update(msg)
        return True

    def is_target_heartbeat(self, msg) -> bool:
        """The vehicle's own HEARTBEAT (its autopilot component, not a camera or a GCS on the same system id)."""
        t = self.target
        return t is not None and msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == t.compid \
            and msg.get_srcSystem() == t.sysid

    # -- discovery -----------------------------------------------------------------------------------------------
    def wait_heartbeat(self, timeout_s: float, sysid: int | None = None, stop=None, address=None,
                       window_s: float | None = None) -> VehicleInfo:
        """Find the vehicle (:mod:`.discovery`): the one autopilot (of ``sysid``, at ``address``, if given) that
        answers. Raise LinkError on timeout or when two answer; ``stop()`` returning True (Ctrl-C) ends the wait
        with KeyboardInterrupt. ``window_s``: how long to listen after the first answer (default WINDOW_S)."""
        found = Discovery(self, LinkError, sysid, address, WINDOW_S if window_s is None else window_s) \
            .run(timeout_s, stop)
        return self._pin(found)

    def log_message(self, msg) -> None:
        """A message heard before the vehicle is pinned, into the tlog (discovery's answers)."""
        self._log(msg)

    def probe(self, c, now: float) -> None:
        """REQUEST_MESSAGE(AUTOPILOT_VERSION) to this discovery candidate's address only."""
        c.probes += 1
        c.next_probe_s = now + PROBE_INTERVAL_S
        self.transport.dest = c.address
        try:
            self.mav.command_long_send(c.info.sysid, c.info.compid, PROBE_COMMAND, 0,
                                       M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        finally:
            self.transport.dest = None

    def _pin(self, c) -> VehicleInfo:
        self.target = c.info
        self.transport.pin(c.address)
        self.lane.pin(c.info.sysid, c.info.compid)
        self._open_lane = self.lane if self.lane.open else None
        return c.info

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

    def arm(self, arm: bool, force: bool = False, **kw) -> int:
        r = self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (1 if arm else 0, ARM_FORCE_MAGIC if force else 0), **kw)
        if r == M.MAV_RESULT_ACCEPTED:
            self.target.assume(armed=arm)
        return r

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
            self.send_attitude(sp.time_boot_ms, sp.q_wxyz, sp.thrust01, sp.rates_frd_rad_s)
        else:
            self.send_rates(sp.time_boot_ms, sp.rates_frd_rad_s, sp.thrust01)

    def send_attitude(self, time_boot_ms: int, q_wxyz, thrust01: float, ff_rates_frd=None) -> None:
        """SET_ATTITUDE_TARGET, attitude + thrust (type_mask 7: body rates ignored), or with ``ff_rates_frd``
        attitude + body-rate feed-forward + thrust (type_mask 0; docs/setpoints.md)."""
        tgt, packer = self.target, self.packer
        if ff_rates_frd is None:
            mask, p, q, r = ATTITUDE_ONLY, 0.0, 0.0, 0.0
        else:
            mask, p, q, r = ATTITUDE_AND_RATES, float(ff_rates_frd[0]), float(ff_rates_frd[1]), float(ff_rates_frd[2])
        if packer.signing:
            self._send_frame(packer.pack(_ATTITUDE_TARGET, time_boot_ms & 0xFFFFFFFF, tgt.sysid, tgt.compid,
                                         mask, [float(v) for v in q_wxyz], p, q, r, float(thrust01)))
            return
        self._send_frame(packer.pack_wire(_ATTITUDE_TARGET, time_boot_ms & 0xFFFFFFFF, float(q_wxyz[0]),
                                          float(q_wxyz[1]), float(q_wxyz[2]), float(q_wxyz[3]), p, q, r,
                                          float(thrust01), tgt.sysid, tgt.compid, mask))

    def send_rates(self, time_boot_ms: int, rates_frd, thrust01: float) -> None:
        """SET_ATTITUDE_TARGET, body rates + thrust (type_mask 128: attitude ignored)."""
        tgt, packer = self.target, self.packer
        if packer.signing:
            self._send_frame(packer.pack(_ATTITUDE_TARGET, time_boot_ms & 0xFFFFFFFF, tgt.sysid, tgt.compid,
                                         RATES_ONLY, [1.0, 0.0, 0.0, 0.0], float(rates_frd[0]), float(rates_frd[1]),
                                         float(rates_frd[2]), float(thrust01)))
            return
        self._send_frame(packer.pack_wire(_ATTITUDE_TARGET, time_boot_ms & 0xFFFFFFFF, 1.0, 0.0, 0.0, 0.0,
                                          float(rates_frd[0]), float(rates_frd[1]), float(rates_frd[2]),
                                          float(thrust01), tgt.sysid, tgt.compid, RATES_ONLY))

    def send_actuators(self, time_usec: int, torque_frd01, thrust01: float) -> None:
        """SET_ACTUATOR_CONTROL_TARGET group 0: [roll, pitch, yaw] torques -1..1 (FRD), throttle 0..1."""
        tgt, packer = self.target, self.packer
        if packer.signing:
            controls = [float(torque_frd01[0]), float(torque_frd01[1]), float(torque_frd01[2]), float(thrust01),
                        0.0, 0.0, 0.0, 0.0]
            self._send_frame(packer.pack(_ACTUATORS, int(time_usec), 0, tgt.sysid, tgt.compid, controls))
            return
        self._send_frame(packer.pack_wire(_ACTUATORS, int(time_usec), float(torque_frd01[0]), float(torque_frd01[1]),
                                          float(torque_frd01[2]), float(thrust01), 0.0, 0.0, 0.0, 0.0, 0, tgt.sysid,
                                          tgt.compid))

    def _send_frame(self, buf: bytes) -> None:
        """A setpoint packed by :attr:`packer`: sent, counted and logged as ``mav.send`` would; then the tlog
        records held are written in a batch (while the vehicle works on this one)."""
        self.transport.write(buf)
        self.sent += 1
        self.setpoints_framed += 1
        if self.tlog is not None:
            self.tlog.write(buf)
            self.tlog.drain_batch()
