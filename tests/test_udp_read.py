"""offboard.mavlink.udp.BoundedRecv (issue 11): the wait and the read in one blocking recvfrom bounded by SO_RCVTIMEO,
never bounded longer than asked; and the service's transport on it (a blocking socket that never blocks a send
or a drain)."""

from __future__ import annotations

import socket
import struct
import threading
import time

import pytest

from offboard.service.transport import UdpTransport
from offboard.mavlink.udp import EMPTY, RCVTIMEO_MAX_MS, UNBOUNDED, BoundedRecv


def _pair():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    return rx, tx


def _bound_s(sock) -> float:
    sec, usec = struct.unpack("@ll", sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, 16))
    return sec + usec * 1e-6


def test_reads_one_datagram_and_says_when_none_came():
    rx, tx = _pair()
    try:
        b = BoundedRecv(rx)
        tx.sendto(b"one", rx.getsockname())
        tx.sendto(b"two", rx.getsockname())
        assert b.recv(0.5)[0] == b"one" and b.recv(0.5)[0] == b"two"
        assert b.recv(0.01) is EMPTY
    finally:
        rx.close()
        tx.close()


def test_the_bound_is_never_longer_than_asked():
    rx, tx = _pair()
    try:
        b = BoundedRecv(rx)
        assert b.recv(0.0005) is UNBOUNDED, "under a millisecond: the caller waits its own way"
        used = 0
        for timeout_s in (0.001, 0.0015, 0.0042, 0.01, 0.05, 0.1, 7.0):
            got = b.recv(timeout_s)
            kept = _bound_s(rx)
            assert 0.0 < kept <= RCVTIMEO_MAX_MS / 1000.0 + 0.02  # (the kernel rounds up to its tick)
            if got is UNBOUNDED:
                assert kept > timeout_s, "refused only when the kernel's bound is longer than asked"
            else:
                assert got is EMPTY and kept <= timeout_s
                used += 1
        assert used >= 3, "the longer waits are bounded reads"
    finally:
        rx.close()
        tx.close()


@pytest.fixture
def transport():
    """A service transport on loopback and a socket that sends to it; three junk datagrams queued (junk, so nothing
    needs parsing: each is counted). Loopback delivers within ``sendto``: they are queued when it returns."""
    t = UdpTransport("127.0.0.1", 0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        yield t, tx
    finally:
        tx.close()
        t.close()


def _queue_three(t, tx) -> None:
    for k in range(3):
        tx.sendto(b"junk%d" % k, t.local_address)


def test_the_transport_drains_and_never_blocks_on_an_empty_socket(transport):
    t, tx = transport
    assert t.sock.getblocking(), "blocking: the bounded read needs it"
    assert t.poll(0.0) == [] and t.poll(0.0005) == [], "an empty socket and a short wait return at once"
    _queue_three(t, tx)
    assert t.poll(0.5) == [] and t.counters["datagrams_in"] == 3, "one wait, then what is queued, drained"
    t.dest = tx.getsockname()
    t.write(b"x")  # MSG_DONTWAIT: a send never waits
    assert t.counters["datagrams_out"] == 1


def test_without_drain_a_read_takes_one_datagram_and_the_next_reads_the_rest(transport):
    """Lockstep's read (drain False): the first datagram alone; what is queued behind it is read by the next calls."""
    t, tx = transport
    _queue_three(t, tx)
    for n in (1, 2, 3):
        assert t.poll(0.5, drain=False) == [] and t.counters["datagrams_in"] == n
    assert t.poll(0.5) == [] and t.counters["datagrams_in"] == 3  # (drained by default; empty now)


def test_the_bound_is_the_longest_power_of_two_not_above_the_wait():
    """receive_bound_ms gives what the doubling loop it replaced gave (simbridge's, then the service's), edges,
    NaN and infinities included."""
    import math

    from offboard.mavlink.udp import receive_bound_ms

    def doubling(timeout_s):
        ms = 1
        while ms < RCVTIMEO_MAX_MS and 2 * ms <= timeout_s * 1000.0:
            ms *= 2
        return ms

    edges = [0.0, -1.0, 0.0009, 0.001, 0.00199, 0.002, 0.0039, 0.004, 0.0319, 0.032, 0.0639, 0.064, 0.0640001, 0.1,
             7.0, 3600.0, math.inf, -math.inf, math.nan]
    for t in edges + [k * 0.2 / 4000 for k in range(4001)]:
        assert receive_bound_ms(t) == doubling(t), t
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        assert BoundedRecv(sock).recv(math.nan) is UNBOUNDED


def test_a_spin_takes_a_datagram_that_comes_while_it_spins():
    rx, tx = _pair()
    try:
        b = BoundedRecv(rx, spin_s=0.5)
        timer = threading.Timer(0.02, lambda: tx.sendto(b"late", rx.getsockname()))
        timer.start()
        t0 = time.perf_counter()
        got = b.recv(2.0)
        assert got is not EMPTY and got is not UNBOUNDED and got[0] == b"late"
        timer.join()
        tx.sendto(b"queued", rx.getsockname())
        assert b.recv(0.5)[0] == b"queued", "one already queued: the first ask takes it"
        assert time.perf_counter() - t0 < 2.0
    finally:
        rx.close()
        tx.close()


def test_a_spin_that_sees_nothing_ends_in_the_bounded_read():
    rx, tx = _pair()
    try:
        b = BoundedRecv(rx, spin_s=0.005)
        t0 = time.perf_counter()
        assert b.recv(0.02) is EMPTY  # the spin's 5 ms, then the bounded read's 16 ms
        assert time.perf_counter() - t0 >= 0.005 + 0.016 - 0.002
        b.spin_s = 10.0  # beyond any sane option: the spin is capped at MAX_SPIN_S, and never longer than asked
        t0 = time.perf_counter()
        assert b.recv(0.004) is EMPTY
        assert time.perf_counter() - t0 < 1.0
        assert b.recv(0.0005) is UNBOUNDED, "under a millisecond: no spin, the caller waits its own way"
    finally:
        rx.close()
        tx.close()


def test_the_transport_spins_when_asked():
    t = UdpTransport("127.0.0.1", 0)
    try:
        assert t._bounded.spin_s == 0.0, "off unless asked ([service] lockstep_cpu = 'split')"
        t.spin(0.001)
        assert t._bounded.spin_s == 0.001
        t.spin(-3)
        assert t._bounded.spin_s == 0.0
    finally:
        t.sock.close()
