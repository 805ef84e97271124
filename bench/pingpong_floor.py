"""The bare round trip of one datagram between two Python processes on 127.0.0.1, the three ways a lockstep pair can
wait (issue 19, docs/results/speed.md "A CPU each, spinning"; not a test):

  * same-block - both on one CPU, each sleeping in recv (``[service] lockstep_cpu = "shared"``);
  * diff-block - on two CPUs, each sleeping (the wake-up is an inter-processor interrupt);
  * diff-spin  - on two CPUs, each asking with MSG_DONTWAIT until it comes (``"split"``).

Each mode ``--repeats`` times, ``--round-trips`` each (120-byte datagrams); the median and range of the mean round
trip. The echo process is a child started and ended (by PID) here; every wait is bounded.

    python bench/pingpong_floor.py [--round-trips 20000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import struct
import sys
import time

MODES = ("same-block", "diff-block", "diff-spin")
WAIT_S = 5.0  # the longest any one datagram may take before the run is called failed


def _recv(sock: socket.socket, spin: bool) -> bytes:
    if not spin:
        return sock.recv(2048)
    end = time.monotonic() + WAIT_S
    while time.monotonic() < end:
        try:
            return sock.recv(2048, socket.MSG_DONTWAIT)
        except BlockingIOError:
            pass
    raise TimeoutError("no datagram within the wait")


def one(mode: str, n: int) -> float:
    """The mean round trip (us) of ``n`` exchanges in ``mode``."""
    cpus = sorted(os.sched_getaffinity(0))
    a_cpu, b_cpu = (cpus[0], cpus[0]) if mode.startswith("same") else (cpus[0], cpus[1 % len(cpus)])
    spin = mode.endswith("spin")
    a, b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    for s in (a, b):  # a kernel bound on a blocking read (SO_RCVTIMEO), as BoundedRecv's: Python's own socket
        # timeout would add a poll before every read, spinning ones included
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, struct.pack("@ll", int(WAIT_S), 0))
    pid = os.fork()
    if pid == 0:  # the echo
        try:
            os.sched_setaffinity(0, {b_cpu})
            for _ in range(n + 1):
                b.sendto(_recv(b, spin), a.getsockname())
        finally:
            os._exit(0)
    try:
        os.sched_setaffinity(0, {a_cpu})
        msg = b"x" * 120
        a.sendto(msg, b.getsockname())  # (one to warm up)
        _recv(a, spin)
        t0 = time.perf_counter()
        for _ in range(n):
            a.sendto(msg, b.getsockname())
            _recv(a, spin)
        return 1e6 * (time.perf_counter() - t0) / n
    finally:
        os.sched_setaffinity(0, set(cpus))
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass
        os.waitpid(pid, 0)
        a.close()
        b.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--round-trips", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    if not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2:
        print("needs Linux and two allowed CPUs", file=sys.stderr)
        return 2
    res = {m: [] for m in MODES}
    for _ in range(a.repeats):  # the modes interleaved, so the host's drift falls on all three
        for m in MODES:
            res[m].append(one(m, a.round_trips))
    print(f"| mode | runs | round trip us (median, range) |\n|---|---|---|")
    for m, v in res.items():
        print(f"| {m} | {len(v)} | {statistics.median(v):.1f} ({min(v):.1f}-{max(v):.1f}) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
