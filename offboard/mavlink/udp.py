"""The wire's UDP side: a wait and a read in one syscall, :class:`BoundedRecv`, shared by the service's
transport and simbridge's link.

A lockstep loop spends most of its time waiting for the other end's one datagram. Waiting with ``select`` or ``poll``
and then reading is two syscalls, and two wake-ups' worth of kernel work; a blocking ``recvfrom`` whose wait is
bounded by ``SO_RCVTIMEO`` is one. The socket must then be in blocking mode, so every *other* read and every send
on it passes ``MSG_DONTWAIT`` (:data:`DONTWAIT`), which behaves as on a non-blocking socket.

The kernel rounds ``SO_RCVTIMEO`` *up* to its clock tick (4 ms at HZ = 250). A bound is never allowed to become
longer than the caller asked: :meth:`BoundedRecv.recv` answers :data:`UNBOUNDED` when the bound the kernel keeps
exceeds the time asked, and the caller waits its usual way.

With :attr:`BoundedRecv.spin_s` above 0 (``[service] lockstep_cpu = "split"``, simbridge ``--lockstep-spin-us``) a
read first asks the socket again and again, without sleeping, for up to that long, and only then sleeps in the
bounded read: when the two ends of a lockstep loop each have a CPU of their own, the datagram is then taken within
a microsecond or two of its arrival, with no wake-up (a sleeping reader on another CPU is woken by an
inter-processor interrupt, tens of microseconds under a hypervisor). It costs a CPU for as long as it spins; on a
CPU the other end needs it would only delay the datagram it waits for, so it is for ends on CPUs of their own.
"""

from __future__ import annotations

import math
import socket
import struct
import time

__all__ = ["BoundedRecv", "DONTWAIT", "EMPTY", "UNBOUNDED", "RCVTIMEO_MAX_MS", "free_port", "receive_bound_ms"]

# OURS: the longest SO_RCVTIMEO of the blocking read (ms; a power of two, as every bound is); also how late a stop
# request may be seen at most
RCVTIMEO_MAX_MS = 64
DONTWAIT = socket.MSG_DONTWAIT
EMPTY = ()  # recv: nothing arrived within the bound (or an ICMP error surfaced instead of a datagram)
UNBOUNDED = None  # recv: this wait cannot be bounded as asked; wait another way
_timeval = struct.Struct("@ll")  # struct timeval (s, us)
MAX_SPIN_S = 0.1  # the longest spin a BoundedRecv takes (s): a guard on the option's range


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port on 127.0.0.1 that was free a moment ago (bind port 0, read it, close): UDP, or TCP with
    ``kind=socket.SOCK_STREAM``. The one helper: the service's ``--sim``, the test support and bench/ use it."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def receive_bound_ms(timeout_s: float) -> int:
    """The SO_RCVTIMEO (ms) of a read within ``timeout_s``: the longest of 1, 2, 4 ... :data:`RCVTIMEO_MAX_MS` ms
    not above it (1 if none is). Waits of 64 ms and more, the lockstep loops' usual ones, get the longest at once."""
    ms_asked = timeout_s * 1000.0
    if ms_asked >= RCVTIMEO_MAX_MS:
        return RCVTIMEO_MAX_MS
    if not ms_asked >= 2.0:  # (NaN too)
        return 1
    return 1 << int(math.log2(ms_asked))  # (exact: log2 of a power of two is exact in IEEE arithmetic)


class BoundedRecv:
    """``BoundedRecv(sock)``: :meth:`recv` waits for and reads one datagram of ``sock`` (a blocking UDP socket)."""

    def __init__(self, sock: socket.socket, spin_s: float = 0.0):
        self.sock = sock
        self.spin_s = spin_s  # spin (poll without sleeping) up to this long before the bounded read (s; 0: never)
        self._ms = -1  # the SO_RCVTIMEO asked for now (ms; -1: none set) ...
        self._kept_s = 0.0  # ... and the one the kernel keeps (s: rounded up to its tick)

    def recv(self, timeout_s: float):
        """``(data, address)`` of one datagram that arrives within ``timeout_s`` (at least 1 ms), :data:`EMPTY` if
        none did, or :data:`UNBOUNDED`. The bound is the longest of 1, 2, 4 ... :data:`RCVTIMEO_MAX_MS` ms not above
        ``timeout_s`` (a shorter wait only means the caller asks again for the rest), set again only when that
        changes."""
        if not timeout_s >= 0.001:  # (NaN too)
            return UNBOUNDED
        ms = receive_bound_ms(timeout_s)
        if ms != self._ms:
            sock = self.sock
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, _timeval.pack(0, ms * 1000))
            sec, usec = _timeval.unpack(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, _timeval.size))
            self._ms, self._kept_s = ms, sec + usec * 1e-6
        if self._kept_s > timeout_s:
            return UNBOUNDED
        if self.spin_s > 0.0:
            got = self._spin(min(self.spin_s, timeout_s, MAX_SPIN_S))
            if got is not UNBOUNDED:
                return got
        try:
            return self.sock.recvfrom(65535)
        except OSError:  # EAGAIN: nothing within the bound; ICMP errors surface here on Linux too
            return EMPTY

    def _spin(self, spin_s: float):
        """A datagram taken by asking without sleeping for up to ``spin_s``; :data:`EMPTY` on an ICMP error (as the
        bounded read answers one); :data:`UNBOUNDED` if none came (the caller then sleeps in the bounded read; its
        wait may end up to ``spin_s`` after the caller's: the bound of a wait is its own, the spin's is extra)."""
        recv, clock = self.sock.recvfrom, time.perf_counter
        end = clock() + spin_s
        while True:
            try:
                return recv(65535, DONTWAIT)
            except BlockingIOError:
                pass
            except OSError:
                return EMPTY
            if clock() >= end:
                return UNBOUNDED
