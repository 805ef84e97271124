"""The service's UDP transport (docs/design.md §6, "Trust"): one socket, each datagram parsed on its own, one
pinned vehicle address, and a count of everything else.

* **Each datagram alone.** The parser's buffer is emptied before every datagram, so a truncated frame (a 10-byte
  datagram whose header claims a 255-byte payload) cannot swallow the bytes of the next datagram. A datagram that
  does not start with a MAVLink magic byte, or is larger than any autopilot sends, is junk and is not parsed.
* **Pinned.** Until the vehicle is chosen (:meth:`pin`) every sender is parsed (discovery needs their HEARTBEATs).
  After that only datagrams from the pinned address (the IP:port the vehicle was discovered on) are parsed; the
  rest are counted by address and dropped before any parsing, so their cost is one ``recvfrom`` and a comparison.
* **Sent only to the vehicle.** :meth:`write` (the pymavlink ``MAVLink`` object's file) sends to ``dest``: the
  pinned address, or, during discovery, the one candidate being probed; with neither it sends nothing.
* **Drained.** :meth:`poll` waits for the first datagram, then reads what is queued (at most ``MAX_DRAIN``), so
  the session acts on the newest state rather than a queued one. The wait and the first read are one blocking
  ``recvfrom`` bounded by ``SO_RCVTIMEO`` (:class:`~offboard.mavlink.udp.BoundedRecv`; ``select`` for a wait shorter
  than the kernel's tick); every other read and every send passes ``MSG_DONTWAIT``.

pymavlink does the framing, CRC and (hardened) signature checks; nothing here keeps state per sender but the
bounded set of foreign addresses kept for the report. The loop's own messages (ATTITUDE, LOCAL_POSITION_NED ...) take
the lean path of :mod:`offboard.mavlink.fastpath` when a datagram holds nothing else and is clean and unsigned: the
same message objects at a fraction of the cost; every other datagram is pymavlink's, as before.
"""

from __future__ import annotations

import select
import socket

from ..mavlink.fastpath import FrameDecoder, StateLane
from ..mavlink.protocol import M
from ..mavlink.udp import DONTWAIT, EMPTY, UNBOUNDED, BoundedRecv

__all__ = ["UdpTransport", "MAX_DATAGRAM_BYTES", "MAX_DRAIN"]

# OURS: a MAVLink 2 frame is at most 280 bytes; PX4 packs several into a datagram of at most its MTU (1500) and
# simbridge into at most 1200. Anything larger is not from an autopilot.
MAX_DATAGRAM_BYTES = 4096
MAX_DRAIN = 4096  # datagrams read per poll: bounds one poll's work under a flood
RCVBUF_BYTES = 4 << 20  # a deep socket buffer, so a burst of junk does not push the vehicle's datagrams out
MAX_FOREIGN_ADDRESSES = 1024  # distinct foreign addresses remembered (for the count of senders); the rest counted
_MAGIC = (M.PROTOCOL_MARKER_V1, M.PROTOCOL_MARKER_V2)


class UdpTransport:
    """``UdpTransport(host, port)``; give it a ``MAVLink`` object with :meth:`attach` (that object writes here)."""

    def __init__(self, host: str, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(True)  # for BoundedRecv's one-syscall wait; every other call passes MSG_DONTWAIT
        self._bounded = BoundedRecv(self.sock)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        except OSError:  # capped by net.core.rmem_max: the default depth is what we get
            pass
        self.local_address = self.sock.getsockname()
        poller = select.poll()
        poller.register(self.sock, select.POLLIN)
        self._queued = poller.poll  # _queued(0): a non-empty list while a datagram (or an error) is queued
        self.mav = None
        self.lean: FrameDecoder | None = None  # the lean decoder of the loop's messages, if any
        self.pinned: tuple[str, int] | None = None
        self.dest: tuple[str, int] | None = None
        self.foreign_addresses: set = set()
        self.counters = {"datagrams_in": 0, "foreign_datagrams": 0, "junk_datagrams": 0, "bad_frames": 0,
                         "truncated_datagrams": 0, "unknown_messages": 0, "signature_rejected": 0,
                         "datagrams_out": 0, "send_errors": 0, "unsent": 0}

    def attach(self, mav, lean_ids=()) -> None:
        """The pymavlink ``MAVLink`` object that parses for this transport and writes to it; ``lean_ids``: the message
        ids a datagram may hold to take the lean path (:mod:`offboard.mavlink.fastpath`: same messages, same
        verdicts, never with signing on)."""
        self.mav = mav
        mav.robust_parsing = True
        self.lean = FrameDecoder(mav, lean_ids) if lean_ids else None

    def spin(self, spin_s: float) -> None:
        """From now on a read spins up to ``spin_s`` for its datagram before it sleeps (:class:`BoundedRecv`)."""
        self._bounded.spin_s = max(0.0, float(spin_s))

    # -- sending -------------------------------------------------------------------------------------------------
    def pin(self, address) -> None:
        """From now on parse only ``address``'s datagrams and send only to it."""
        self.pinned = self.dest = (address[0], int(address[1]))

    def write(self, buf) -> None:
        dest = self.dest
        if dest is None:
            self.counters["unsent"] += 1
            return
        try:
            self.sock.sendto(buf, DONTWAIT, dest)
            self.counters["datagrams_out"] += 1
        except OSError:  # ICMP port unreachable after the vehicle went away: the watchdog reports it
            self.counters["send_errors"] += 1

    # -- receiving -----------------------------------------------------------------------------------------------
    def poll(self, timeout_s: float, lane: StateLane | None = None, drain: bool = True) -> list:
        """Wait up to ``timeout_s`` for a datagram, then drain the socket; the accepted messages as (msg, address).
        With ``lane`` (pinned only), a datagram of nothing but the vehicle's state messages gives the lane's
        ``(name, time_boot_ms, values, frame)`` tuples in place of message objects (:class:`StateLane`).
        (Whether more is queued is asked of a ``poll`` object, not found out by an EAGAIN exception: cheaper.)
        ``drain`` False (lockstep: the vehicle sends one state per setpoint, so none newer can wait behind the one
        read): a bounded read returns its datagram alone, and what else is queued is read by the next call, at once
        (one syscall a step less)."""
        out: list = []
        got = self._bounded.recv(timeout_s)  # the wait and the first read in one syscall, when it can be bounded
        if got is EMPTY:
            return out
        if got is not UNBOUNDED:
            self._take(got[0], got[1], lane, out)
            if not drain or not self._queued(0):
                return out
        elif timeout_s > 0:
            try:
                ready, _, _ = select.select([self.sock], [], [], timeout_s)
            except (InterruptedError, ValueError):
                return out
            if not ready:
                return out
        elif not self._queued(0):
            return out
        recv, take, queued = self.sock.recvfrom, self._take, self._queued
        for _ in range(MAX_DRAIN):
            try:
                data, addr = recv(65535, DONTWAIT)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP errors surface here on Linux; keep reading
                continue
            take(data, addr, lane, out)
            if not queued(0):
                break
        return out

    def _take(self, data: bytes, addr, lane: StateLane | None, out: list) -> None:
        """One datagram: counted; a foreign sender's dropped, the state lane's or the parser's messages appended."""
        self.counters["datagrams_in"] += 1
        if self.pinned is not None and addr != self.pinned:
            self._foreign(addr)
        elif lane is None or len(data) > MAX_DATAGRAM_BYTES or (states := lane.decode(data)) is None:
            self._parse(data, addr, out)
        else:
            for m in states:
                out.append((m, addr))

    def _foreign(self, addr) -> None:
        self.counters["foreign_datagrams"] += 1
        if len(self.foreign_addresses) < MAX_FOREIGN_ADDRESSES:
            self.foreign_addresses.add(addr)

    def _parse(self, data: bytes, addr, out: list) -> None:
        c = self.counters
        if not data or len(data) > MAX_DATAGRAM_BYTES or data[0] not in _MAGIC:
            c["junk_datagrams"] += 1
            return
        if self.lean is not None:
            msgs = self.lean.decode(data)  # None unless pymavlink would accept the whole datagram as it is
            if msgs is not None:
                for m in msgs:
                    out.append((m, addr))
                return
        mav = self.mav
        mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, M.HEADER_LEN_V1 + 2  # this datagram alone
        mav.have_prefix_error = False
        try:
            msgs = mav.parse_buffer(data) or ()
        except Exception:  # robust parsing turns framing errors into BAD_DATA; anything else is junk too
            c["junk_datagrams"] += 1
            return
        for m in msgs:
            if isinstance(m, M.MAVLink_unknown):  # an id we cannot check (no CRC extra, no signature check)
                c["unknown_messages"] += 1
            elif isinstance(m, M.MAVLink_bad_data):
                c["signature_rejected" if "signature" in str(m.reason).lower() else "bad_frames"] += 1
            else:
                out.append((m, addr))
        if mav.buf_len() > 0:  # a frame cut short: dropped with the datagram
            c["truncated_datagrams"] += 1
        mav.buf, mav.buf_index = bytearray(), 0

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
