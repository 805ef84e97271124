"""UDP transport with pymavlink framing and MAVLink 2 signing (no hand-written framing or CRC).

One socket, bound to ``bind`` (loopback by default). It sends to ``target`` until someone talks to it, then
answers the last sender (as PX4 does with its remote port). Every datagram is parsed on its own, so a truncated
or garbage datagram cannot corrupt the next one. With a signing key, outgoing packets are signed and incoming
commands and setpoints (:data:`offboard.mavlink.protocol.GUARDED_MESSAGE_IDS`) must carry a good signature; the
rest (HEARTBEAT, TIMESYNC, parameter reads) may be unsigned, as telemetry is harmless. The signature check is the
shared HMAC-first one of :mod:`offboard.mavlink.signing`.
"""

from __future__ import annotations

import select
import socket
import time

from offboard.mavlink.protocol import M as mavlink2
from offboard.mavlink.signing import harden, signing_timestamp_now, vehicle_allows_unsigned

from .faults import FaultInjector

__all__ = ["UdpLink"]

MAX_DATAGRAMS_PER_POLL = 512  # bound on one poll's receive loop
# OURS: messages queued together go out in one datagram of at most this many bytes (PX4 also packs several
# messages per UDP datagram); 1200 stays under any path MTU.
MAX_DATAGRAM_BYTES = 1200


class UdpLink:
    def __init__(self, bind=("127.0.0.1", 0), target=("127.0.0.1", 14550), sysid: int = 1, compid: int = 1,
                 signing_key: bytes | None = None, faults: FaultInjector | None = None, log=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(tuple(bind))
        self.sock.setblocking(False)
        self.local_address = self.sock.getsockname()
        self.peer = (target[0], int(target[1]))  # the latest peer (or the configured target until one speaks)
        # every peer heard within PEER_TIMEOUT_S gets the streams, so a GCS and an offboard program can share
        # the vehicle (as PX4's GCS and API links do on their two ports)
        self.peers: dict[tuple[str, int], float] = {}
        self.faults = faults if faults is not None and faults.active else None
        self._log = log or (lambda text: None)
        self.mav = mavlink2.MAVLink(self, sysid, compid)
        harden(self.mav)
        self.mav.robust_parsing = True
        self.signing = signing_key is not None
        self.counters = {"datagrams_in": 0, "datagrams_out": 0, "bad_datagrams": 0, "signature_rejected": 0,
                         "send_errors": 0}
        self.rejected_by_id: dict[int, int] = {}
        self._batch: bytearray | None = None
        self._new_rejections = 0
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("a MAVLink signing key is 32 bytes")
            s = self.mav.signing
            s.secret_key = bytes(signing_key)
            s.sign_outgoing = True
            s.link_id = 0
            s.timestamp = signing_timestamp_now()
            s.allow_unsigned_callback = self._allow_unsigned

    # --------------------------------------------------------------------------------------------------- signing
    def _allow_unsigned(self, mav, msg_id: int) -> bool:
        """Called for unsigned and badly signed packets: commands and setpoints are refused (and counted)."""
        if not vehicle_allows_unsigned(msg_id):
            self.rejected_by_id[msg_id] = self.rejected_by_id.get(msg_id, 0) + 1
            return False
        return True

    def take_new_rejections(self) -> int:
        n, self._new_rejections = self._new_rejections, 0
        return n

    # ---------------------------------------------------------------------------------------------------- output
    def write(self, buf) -> None:
        """pymavlink's MAVLink.send() calls this with a framed (and, if signing, signed) packet."""
        data = bytes(buf)
        if self._batch is not None:
            if self._batch and len(self._batch) + len(data) > MAX_DATAGRAM_BYTES:
                self._emit(bytes(self._batch))
                self._batch.clear()
            self._batch.extend(data)
            return
        self._emit(data)

    PEER_TIMEOUT_S = 5.0

    def _destinations(self):
        now = time.monotonic()
        live = [a for a, t in self.peers.items() if now - t <= self.PEER_TIMEOUT_S]
        return live or [self.peer]

    def _emit(self, data: bytes) -> None:
        for peer in self._destinations():
            if self.faults is not None:
                for d, a in self.faults.apply("out", data, peer, time.monotonic()):
                    self._sendto(d, a)
            else:
                self._sendto(data, peer)

    def _sendto(self, data: bytes, addr) -> None:
        try:
            self.sock.sendto(data, addr)
            self.counters["datagrams_out"] += 1
        except OSError:  # e.g. ECONNREFUSED after an ICMP port-unreachable: nobody listening yet
            self.counters["send_errors"] += 1

    def send(self, msg) -> None:
        self.mav.send(msg)

    def send_many(self, msgs) -> None:
        """Frame ``msgs`` and send them packed into as few datagrams as fit MAX_DATAGRAM_BYTES."""
        self._batch = bytearray()
        try:
            for m in msgs:
                self.mav.send(m)
            if self._batch:
                self._emit(bytes(self._batch))
        finally:
            self._batch = None

    # ----------------------------------------------------------------------------------------------------- input
    def next_fault_release(self) -> float | None:
        return self.faults.next_release() if self.faults is not None else None

    def poll(self, timeout_s: float) -> list:
        """Wait up to ``timeout_s`` for datagrams; return the decoded, accepted messages."""
        out: list = []
        release = self.next_fault_release()
        if release is not None:
            timeout_s = min(timeout_s, release - time.monotonic())
        try:
            ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        except (InterruptedError, ValueError):
            ready = []
        if ready:
            now = time.monotonic()
            for _ in range(MAX_DATAGRAMS_PER_POLL):
                try:
                    data, addr = self.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # ICMP errors surface here on Linux; ignore and keep reading
                    continue
                if self.faults is not None:
                    for d, a in self.faults.apply("in", data, addr, now):
                        out.extend(self._parse(d, a))
                else:
                    out.extend(self._parse(data, addr))
        if self.faults is not None:
            for direction, d, a in self.faults.due(time.monotonic()):
                if direction == "in":
                    out.extend(self._parse(d, a))
                else:
                    self._sendto(d, a)
        return out

    def _parse(self, data: bytes, addr) -> list:
        self.counters["datagrams_in"] += 1
        mav = self.mav
        # parse each datagram on its own: drop whatever a previous bad datagram left in the parser
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # robust_parsing turns framing errors into BAD_DATA; anything else is garbage too
            self.counters["bad_datagrams"] += 1
            return []
        good = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                if "signature" in str(getattr(m, "reason", "")).lower():
                    self.counters["signature_rejected"] += 1
                    self._new_rejections += 1
                else:
                    self.counters["bad_datagrams"] += 1
                continue
            good.append(m)
        # a leftover partial packet (truncated datagram) is garbage as well
        if mav.buf_len() > 0:
            self.counters["bad_datagrams"] += 1
        if good and (not self.signing or any(getattr(m, "_signed", False) for m in good)):
            self.peer = (addr[0], addr[1])
            self.peers[self.peer] = time.monotonic()
        return good

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
