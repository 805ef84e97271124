"""The service's link on a hostile port (issue 10), in process: a fake vehicle and strangers on their own loopback
sockets against one :class:`offboard.service.link.MavLink`. Each datagram is parsed alone; the vehicle is the one
that answers; only its address is heard and only it is sent to; unknown ids and forged signatures change nothing."""

from __future__ import annotations

import inspect
import socket
import struct
import time

import pytest

from hostile import M, frame
from offboard.service import link as link_module
from service_procs import free_port

ENC = M.MAVLink(None)
LOITER = (4 << 16) | (3 << 24)


def _open(port: int, **kw):
    if "url" in inspect.signature(link_module.MavLink).parameters:  # the link of before issue 10: a pymavlink URL
        return link_module.MavLink(f"udpin:127.0.0.1:{port}", **kw)
    return link_module.MavLink("127.0.0.1", port, **kw)


class FakeVehicle:
    """A socket that talks MAVLink as sysid/compid 1/1: HEARTBEATs on demand, and (``answers``) a COMMAND_ACK for
    every COMMAND_LONG it gets. ``key``: signs what it sends."""

    def __init__(self, port: int, sysid: int = 1, answers: bool = True, key: bytes | None = None):
        self.port, self.answers = port, answers
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
        if key is not None:
            s = self.mav.signing
            s.secret_key, s.sign_outgoing, s.link_id = key, True, 0
            s.timestamp = int((time.time() - 1420070400) * 100_000)
        self.got: list = []

    def send(self, msg) -> None:
        self.sock.sendto(bytes(msg.pack(self.mav)), ("127.0.0.1", self.port))

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, ("127.0.0.1", self.port))

    def heartbeat(self, custom_mode: int = LOITER, armed: bool = False) -> None:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        self.send(ENC.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base, custom_mode,
                                       M.MAV_STATE_STANDBY))

    def serve(self) -> list:
        """Read what came; answer commands; returns the messages read."""
        parser = M.MAVLink(None)
        parser.robust_parsing = True
        got = []
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (BlockingIOError, OSError):
                break
            for m in parser.parse_buffer(data) or ():
                got.append(m)
                if m.get_type() == "COMMAND_LONG" and self.answers:
                    self.send(ENC.command_ack_encode(m.command, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 0))
        self.got += got
        return got

    def close(self) -> None:
        self.sock.close()


def _discover(link, vehicles, timeout_s: float = 5.0, first=None):
    """Run the link's discovery while the fake vehicles beat and answer (``first`` beats once before them)."""
    import threading

    done = threading.Event()

    def beat():
        if first is not None:
            first.heartbeat()
            time.sleep(0.05)
        while not done.is_set():
            for v in vehicles:
                v.heartbeat()
                v.serve()
            time.sleep(0.01)
    t = threading.Thread(target=beat, daemon=True)
    t.start()
    try:
        return link.wait_heartbeat(timeout_s)
    finally:
        done.set()
        t.join(2)


def _recv_all(link, seconds: float) -> list:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        m = link.recv(0.02)
        if m is not None:
            out.append(m)
    return out


@pytest.fixture
def pinned():
    """A link that discovered a fake vehicle (sysid 1); yields (link, vehicle, port)."""
    port = free_port()
    link = _open(port)
    veh = FakeVehicle(port)
    try:
        _discover(link, [veh])
        _recv_all(link, 0.1)
        yield link, veh, port
    finally:
        veh.close()
        link.close()


def test_heartbeat_race_the_first_heartbeat_does_not_win():
    """c5da0f8: the first HEARTBEAT chose the vehicle; an impostor that beats first (sysid 7, and one with the
    vehicle's own sysid from another port) captured the service. Now the vehicle is the first that answers."""
    port = free_port()
    link = _open(port)
    impostor7, impostor1 = FakeVehicle(port, sysid=7, answers=False), FakeVehicle(port, sysid=1, answers=False)
    veh = FakeVehicle(port)
    try:
        impostor7.heartbeat()
        impostor1.heartbeat()
        time.sleep(0.05)
        info = _discover(link, [impostor7, impostor1, veh])
        assert info.sysid == 1
        assert link.vehicle_address == veh.sock.getsockname(), "pinned to the address that answered"
        assert any(m.get_type() == "COMMAND_LONG" for m in impostor7.got), "the impostor was asked ..."
    finally:
        for v in (impostor7, impostor1, veh):
            v.close()
        link.close()


def test_each_datagram_is_parsed_alone(pinned):
    """c5da0f8: one parser ran across datagrams, so a 10-byte datagram whose header claims a 255-byte payload
    swallowed the vehicle's next replies. Now each datagram is parsed on its own (here even from the vehicle's own
    address)."""
    link, veh, _ = pinned
    veh.send_raw(struct.pack("<10B", M.PROTOCOL_MARKER_V2, 255, 0, 0, 0, 1, 1, 30, 0, 0))
    veh.send(ENC.attitude_encode(1234, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    got = [m for m in _recv_all(link, 0.3) if m.get_type() == "ATTITUDE"]
    assert [m.time_boot_ms for m in got] == [1234]


def test_strangers_are_neither_heard_nor_answered(pinned):
    """c5da0f8: udpin sent every setpoint to every address that ever sent a datagram, and heard everyone. Now a
    stranger, even one that says it is the vehicle, is counted and ignored, and gets nothing back."""
    link, veh, port = pinned
    stranger = FakeVehicle(port, sysid=1)
    try:
        stranger.heartbeat(custom_mode=LOITER, armed=True)
        stranger.send(ENC.attitude_encode(99, 3.0, 1.0, 0.0, 0.0, 0.0, 0.0))
        stranger.send_raw(b"\xfd\x00\x00")
        heard = _recv_all(link, 0.3)
        assert not any(m.get_type() == "ATTITUDE" for m in heard), "the stranger's state was heard"
        for _ in range(20):
            link.send_attitude(100, (1.0, 0.0, 0.0, 0.0), 0.5)
        time.sleep(0.2)
        assert stranger.serve() == [], "a stranger got datagrams back"
        assert sum(m.get_type() == "SET_ATTITUDE_TARGET" for m in veh.serve()) == 20, "the vehicle got them all"
        assert link.counters["foreign_datagrams"] == 3
    finally:
        stranger.close()


def test_unknown_ids_from_the_vehicle_address_are_dropped_before_any_storage():
    """c5da0f8: with signing on, frames with unknown message ids skipped the signature check and were stored per
    sender and id. Now they are refused at once (no CRC, no signature could be checked)."""
    key = bytes(range(32))
    port = free_port()
    link = _open(port, signing_key=key)
    veh = FakeVehicle(port, key=key)
    try:
        _discover(link, [veh])
        _recv_all(link, 0.1)
        for k in range(500):
            mid = 20000 + k * 997
            veh.send_raw(struct.pack("<BBBBBBBHB", M.PROTOCOL_MARKER_V2, 4, 0, 0, k % 256, 1 + k % 250, 1,
                                     mid & 0xFFFF, mid >> 16) + b"abcd" + b"\x00\x00")
        unsigned = M.MAVLink(None, srcSystem=1, srcComponent=1)
        for k in range(100):  # and unsigned frames as the vehicle: refused, nothing stored for them either
            veh.send_raw(bytes(ENC.attitude_encode(500 + k, 3.0, 0, 0, 0, 0, 0).pack(unsigned)))
        veh.send(ENC.attitude_encode(777, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        heard = _recv_all(link, 0.5)
        assert not any(m.get_type().startswith("UNKNOWN") for m in heard)
        assert [m.time_boot_ms for m in heard if m.get_type() == "ATTITUDE"] == [777]
        assert len(link.mav.signing.stream_timestamps) == 1, "only the vehicle's signed stream is stored"
        assert link.counters["unknown_messages"] == 500 and link.unsigned_rejected == 100
    finally:
        veh.close()
        link.close()


def test_forged_frames_from_the_vehicle_address_change_nothing():
    """Frames signed with a wrong key and a far-future timestamp, even from the vehicle's own address, are refused by
    the HMAC-first check before their timestamp is stored: the vehicle's genuine frames go on being accepted."""
    key = bytes(range(32))
    port = free_port()
    link = _open(port, signing_key=key)
    veh = FakeVehicle(port, key=key)
    forger = M.MAVLink(None, srcSystem=1, srcComponent=1)
    forger.signing.secret_key, forger.signing.sign_outgoing, forger.signing.link_id = bytes(reversed(key)), True, 0
    forger.signing.timestamp = veh.mav.signing.timestamp + 10 * 365 * 86400 * 100_000
    try:
        _discover(link, [veh])
        _recv_all(link, 0.1)
        for _ in range(5):
            veh.send_raw(bytes(ENC.attitude_encode(5, 3.0, 1.0, 0.0, 0.0, 0.0, 0.0).pack(forger)))
        veh.send(ENC.attitude_encode(6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        heard = [m.time_boot_ms for m in _recv_all(link, 0.4) if m.get_type() == "ATTITUDE"]
        assert heard == [6] and link.unsigned_rejected == 5
    finally:
        veh.close()
        link.close()


def test_frame_helper_builds_frames_pymavlink_reads():
    mav = M.MAVLink(None)
    msgs = mav.parse_buffer(frame(ENC.heartbeat_encode(2, 12, 0, 0, 0), 9, 3))
    assert msgs[0].get_type() == "HEARTBEAT" and msgs[0].get_srcSystem() == 9


def test_the_session_acts_on_the_newest_state(pinned, cfg):
    """c5da0f8 read one message at a time and stepped on the first fresh state: behind a queue it flew on old states.
    Now the session drains what has arrived and acts on the newest (counting the ones it skipped)."""
    from offboard.service.dialects import PX4Dialect
    from offboard.service.session import Console, Session
    from offboard.service.setpoints import OutputMode, SetpointEncoder

    link, veh, _ = pinned
    s = Session(link, PX4Dialect(), cfg, SetpointEncoder(OutputMode.TORQUE, cfg.model), Console(True),
                lambda: False, False, 0.001)
    for k in range(10):
        veh.send_raw(frame(ENC.attitude_encode(1000 + k, 0, 0, 0, 0, 0, 0), 1, 1, 2 * k)
                     + frame(ENC.local_position_ned_encode(1000 + k, 0, 0, 0, 0, 0, 0), 1, 1, 2 * k + 1))
    time.sleep(0.1)
    assert s.pump(0.5)
    assert s.take_state() == 1009, "the newest state"
    assert not s.pump(0.05), "and nothing older is left to fly on"
