"""Attackers for the hostile-link tests of the service (issue 10): each one its own UDP socket on loopback, plain
pymavlink framing, bounded in time and count, stopped by the test. None of them can send from the vehicle's
address (that takes raw sockets), which is what pinning relies on; they send from their own ports, as an intruder
on the service's port does."""

from __future__ import annotations

import os
import random
import socket
import struct
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402  (plain pymavlink: runs against any version)

__all__ = ["Attacker", "heartbeats", "spoofed_mode", "wild_state", "random_bytes", "truncated_headers",
           "clock_jump", "unknown_flood", "strangers", "frame"]

LOITER = (4 << 16) | (3 << 24)  # PX4 AUTO/LOITER custom_mode (main 4, sub 3)
ARMED_CUSTOM = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def frame(msg, sysid: int = 1, compid: int = 1, seq: int = 0) -> bytes:
    """One MAVLink 2 frame of ``msg`` (an encoded pymavlink message) as ``sysid``/``compid``."""
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq % 256
    return bytes(msg.pack(mav))


_ENC = M.MAVLink(None)


class Attacker(threading.Thread):
    """Runs ``body(sock, port, self)`` on its own socket until :meth:`stop` (or ``limit_s``); counts what it sent and
    what came back to it (``received``: datagrams, with the last one in ``last``)."""

    def __init__(self, port: int, body, limit_s: float = 120.0):
        super().__init__(daemon=True)
        self.port, self.body, self.limit_s = port, body, limit_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.sent = self.received = 0
        self.last = b""
        self._halt = threading.Event()
        self.deadline = time.monotonic() + limit_s

    @property
    def running(self) -> bool:
        return not self._halt.is_set() and time.monotonic() < self.deadline

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, ("127.0.0.1", self.port))
            self.sent += 1
        except OSError:  # the service is not listening (yet, or any more)
            pass

    def drain(self) -> list[bytes]:
        got = []
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (BlockingIOError, OSError):
                return got
            self.received += 1
            self.last = data
            got.append(data)

    def run(self) -> None:
        try:
            self.body(self)
        finally:
            self.sock.close()

    def stop(self) -> "Attacker":
        self._halt.set()
        self.join(10)
        return self

    def wait(self, s: float) -> None:
        self._halt.wait(s)


def heartbeats(sysid: int, period_s: float = 0.02):
    """An impostor autopilot: PX4 quadrotor HEARTBEATs of ``sysid``, disarmed, that answers nothing."""
    def body(a: Attacker) -> None:
        k = 0
        while a.running:
            a.send(frame(_ENC.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                               M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LOITER, M.MAV_STATE_STANDBY),
                         sysid, 1, k))
            k += 1
            a.drain()
            a.wait(period_s)
    return body


def spoofed_mode(period_s: float = 0.01, burst: int = 0):
    """HEARTBEATs as the vehicle (sysid 1, compid 1) saying it is armed in AUTO/LOITER: ``burst`` back to back at
    once (so that a count of them does not depend on how long the flight lasts in wall time), then one every
    ``period_s``."""
    def body(a: Attacker) -> None:
        k = 0
        for _ in range(burst):
            a.send(frame(_ENC.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, ARMED_CUSTOM, LOITER,
                                               M.MAV_STATE_ACTIVE), 1, 1, k))
            k += 1
        while a.running:
            a.send(frame(_ENC.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, ARMED_CUSTOM, LOITER,
                                               M.MAV_STATE_ACTIVE), 1, 1, k))
            k += 1
            a.drain()
            a.wait(period_s)
    return body


def _state_pair(time_ms: int, k: int) -> bytes:
    """ATTITUDE + LOCAL_POSITION_NED as the vehicle, in one datagram: upside down, 20 m off, 10 m/s sideways."""
    att = _ENC.attitude_encode(time_ms & 0xFFFFFFFF, 3.0, 1.0, 2.0, 5.0, -5.0, 5.0)
    pos = _ENC.local_position_ned_encode(time_ms & 0xFFFFFFFF, 20.0, -20.0, 5.0, 10.0, -10.0, 10.0)
    return frame(att, 1, 1, 2 * k) + frame(pos, 1, 1, 2 * k + 1)


def _answered_time_ms(data: bytes) -> int | None:
    """The vehicle time a setpoint that came back to the attacker answers (SET_ACTUATOR_CONTROL_TARGET us /
    SET_ATTITUDE_TARGET ms), if it is one."""
    mav = M.MAVLink(None)
    mav.robust_parsing = True
    try:
        for m in mav.parse_buffer(data) or ():
            if m.get_type() == "SET_ACTUATOR_CONTROL_TARGET":
                return int(m.time_usec // 1000)
            if m.get_type() == "SET_ATTITUDE_TARGET":
                return int(m.time_boot_ms)
    except Exception:
        return None
    return None


def wild_state(period_s: float = 0.002):
    """Wild but finite vehicle state from another address. An attacker that gets the service's setpoints (they went
    to every sender before issue 10) learns the vehicle's clock from them and sends its state as the next one;
    one that gets nothing guesses the clock from the wall time."""
    def body(a: Attacker) -> None:
        a.send(b"\x00")  # one datagram: enough, before issue 10, to be sent every setpoint
        t0, k = time.monotonic(), 0
        while a.running:
            got = [t for t in (_answered_time_ms(d) for d in a.drain()) if t is not None]
            ms = (max(got) + 1) if got else int(1000 + (time.monotonic() - t0) * 1000)
            a.send(_state_pair(ms, k))
            k += 1
            if not got:
                a.wait(period_s)
    return body


def random_bytes(period_s: float = 0.002, seed: int = 1):
    """Datagrams of random bytes (1..300), some starting with a MAVLink magic byte."""
    rng = random.Random(seed)

    def body(a: Attacker) -> None:
        while a.running:
            data = bytearray(rng.randbytes(rng.randint(1, 300)))
            if rng.random() < 0.5:
                data[0] = rng.choice((M.PROTOCOL_MARKER_V1, M.PROTOCOL_MARKER_V2))
            a.send(bytes(data))
            a.drain()
            a.wait(period_s)
    return body


def truncated_headers(period_s: float = 0.005):
    """The parser carry-over: 10-byte datagrams whose MAVLink 2 header claims a 255-byte payload (a parser that runs
    across datagrams waits for 255 more bytes: the vehicle's next replies)."""
    head = struct.pack("<BBBBBBBBBB", M.PROTOCOL_MARKER_V2, 255, 0, 0, 0, 1, 1, 30, 0, 0)

    def body(a: Attacker) -> None:
        while a.running:
            a.send(head)
            a.drain()
            a.wait(period_s)
    return body


def clock_jump():
    """One datagram as the vehicle: ATTITUDE + LOCAL_POSITION_NED with time_boot_ms = 0xFFFFFFF0, level, where
    the vehicle roughly is (so only the clock is wrong)."""
    def body(a: Attacker) -> None:
        ms = 0xFFFFFFF0
        att = _ENC.attitude_encode(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        pos = _ENC.local_position_ned_encode(ms, 1.0, 7.0, -1.0, 0.0, 0.0, 0.0)
        a.send(frame(att, 1, 1, 0) + frame(pos, 1, 1, 1))
        a.wait(0.5)
        a.drain()
    return body


def unknown_flood(signed_like: bool = False, rate_hz: float | None = None, seed: int = 2):
    """MAVLink 2 frames with message ids no dialect knows, from random system ids (each a new per-sender, per-id
    entry for a parser that stores them), mixed with unsigned ATTITUDEs as the vehicle (``signed_like``): as fast as
    one thread can (about 100,000 a second here), or ``rate_hz``."""
    rng = random.Random(seed)

    def body(a: Attacker) -> None:
        k, t0 = 0, time.monotonic()
        while a.running:
            for _ in range(64):
                mid = rng.randrange(20000, 1 << 24)
                payload = os.urandom(rng.randint(1, 40))
                hdr = struct.pack("<BBBBBBBHB", M.PROTOCOL_MARKER_V2, len(payload), 0, 0, k % 256,
                                  rng.randrange(1, 256), rng.randrange(1, 256), mid & 0xFFFF, mid >> 16)
                a.send(hdr + payload + os.urandom(2))
                k += 1
                if signed_like and k % 8 == 0:
                    a.send(frame(_ENC.attitude_encode(k, 0.5, 0.5, 0.5, 0, 0, 0), 1, 1, k))
            a.drain()
            ahead = k / rate_hz - (time.monotonic() - t0) if rate_hz else 0.0
            time.sleep(max(ahead, 0.0))
    return body


def strangers(port: int, n: int = 300, listen_s: float = 1.0, used: set | None = None) -> list[int]:
    """``n`` strangers, each its own socket, send one 3-byte datagram to the service, then listen ``listen_s``;
    how many datagrams each got back. ``used`` collects the (host, port) each stranger sent from: the OS may hand a
    closed stranger's port to a later one, so the distinct count is what the service can have seen."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            socks.append(s)
            if used is not None:
                used.add(s.getsockname())
            s.sendto(b"\xfd\x00\x00", ("127.0.0.1", port))
        got = [0] * n
        end = time.monotonic() + listen_s
        while time.monotonic() < end:
            for i, s in enumerate(socks):
                while True:
                    try:
                        s.recvfrom(65535)
                        got[i] += 1
                    except (BlockingIOError, OSError):
                        break
            time.sleep(0.01)
        return got
    finally:
        for s in socks:
            s.close()
