"""Lockstep on one CPU: the service's flight loop and the built-in vehicle take turns (each waits for
the other's datagram), so they never need two CPUs at once; on one CPU each hand-over is a local wake-up, while
across two it is an inter-processor interrupt, which under a hypervisor costs tens of microseconds (docs/results/speed.md:
60 s at 1 kHz took about half the wall time on one CPU on the 2-vCPU machine it was measured on).

``[service] lockstep_cpu = "shared"`` (the default) pins the flight loop's thread and simbridge's process to one
CPU when the flight starts: the allowed CPU that was idlest over the last 0.1 s (/proc/stat), so that several
lockstep pairs on one machine spread over its CPUs (ties: the CPU the loop is on); ``"any"`` leaves both to the
scheduler. ``"split"`` (issue 19, :class:`CpuSplit`) pins the two to two different CPUs, the two idlest, and each
end then *spins* for the other's datagram (``[service] lockstep_spin_us``; :class:`offboard.mavlink.udp.BoundedRecv`)
instead of sleeping: no wake-up at all, each end's caches its own; the fastest on an idle machine with two CPUs to
spare, and it keeps both busy for the flight. Only with ``--sim --lockstep``:
in real time the vehicle keeps its own clock and must never wait behind the controller. Linux only; elsewhere (or
when the calls fail) nothing is pinned, and the flight says so.
"""

from __future__ import annotations

import os
import time
from contextlib import ExitStack

__all__ = ["can_split", "current_cpu", "idlest_cpu", "idlest_cpus", "pin_lockstep", "CpuShare", "CpuSplit"]

SAMPLE_S = 0.1  # how long the CPUs' idle time is watched before one is chosen


def current_cpu() -> int | None:
    """The CPU the calling thread ran on last (field 39 of /proc/thread-self/stat), None if unknown."""
    try:
        with open("/proc/thread-self/stat") as f:
            stat = f.read()
        return int(stat.rsplit(")", 1)[1].split()[36])  # fields after "(comm)" start at field 3
    except (OSError, ValueError, IndexError):
        return None


def _idle_ticks() -> dict[int, int]:
    """Idle + iowait ticks per CPU since boot (/proc/stat), {} if unreadable."""
    out = {}
    try:
        with open("/proc/stat") as f:
            for line in f:
                if line.startswith("cpu") and line[3:4].isdigit():
                    v = line.split()
                    out[int(v[0][3:])] = int(v[4]) + int(v[5])
    except (OSError, ValueError, IndexError):
        return {}
    return out


def idlest_cpu(allowed: set[int], sample_s: float = SAMPLE_S) -> int:
    """The CPU of ``allowed`` with the most idle time over ``sample_s`` (ties and no data: the current CPU, if
    allowed, else the lowest)."""
    return idlest_cpus(allowed, 1, sample_s)[0]


def idlest_cpus(allowed: set[int], n: int, sample_s: float = SAMPLE_S) -> list[int]:
    """The ``n`` CPUs of ``allowed`` (at most all of them) with the most idle time over ``sample_s``, idlest first
    (ties: the current CPU first, if allowed, then the lowest; no data: the current CPU, then the lowest)."""
    here = current_cpu()
    default = here if here in allowed else min(allowed)
    a = _idle_ticks()
    time.sleep(sample_s)
    b = _idle_ticks()
    idle = {c: b[c] - a[c] for c in allowed if c in a and c in b}
    if not idle:
        idle = {c: 0 for c in allowed}
    return sorted(idle, key=lambda c: (-idle[c], c != default, c))[:n]


class CpuShare:
    """``with CpuShare(sim_pid) as share:`` pins this thread and ``sim_pid`` to one CPU, and gives the thread its
    former CPUs back on exit (simbridge ends with the run). ``share.cpu`` is the CPU (None: nothing pinned, and
    ``share.why`` says why); ``share.cpus`` this thread's and simbridge's (the same one here)."""

    def __init__(self, sim_pid: int):
        self.sim_pid = sim_pid
        self.cpu: int | None = None
        self.cpus: tuple[int, int] | None = None
        self.why = ""
        self._before: set[int] | None = None

    def __enter__(self) -> "CpuShare":
        if not hasattr(os, "sched_setaffinity"):
            self.why = "this OS cannot pin threads"
            return self
        try:
            before = os.sched_getaffinity(0)
            if len(before) < 2:
                self.why = self.TOO_FEW
                return self
            mine, sims = self._choose(before)
            os.sched_setaffinity(self.sim_pid, {sims})
            os.sched_setaffinity(0, {mine})  # (0: the calling thread on Linux, not the whole process)
        except OSError as exc:
            self.why = f"cannot pin: {exc.strerror or exc}"
            return self
        self._before, self.cpu, self.cpus = before, mine, (mine, sims)
        return self

    TOO_FEW = "only one CPU allowed already"

    def _choose(self, allowed: set[int]) -> tuple[int, int]:
        """(this thread's CPU, simbridge's): one CPU, the idlest."""
        cpu = idlest_cpu(allowed)
        return cpu, cpu

    def __exit__(self, *exc) -> None:
        if self._before is not None:
            try:
                os.sched_setaffinity(0, self._before)
            except OSError:
                pass
            self._before = None


class CpuSplit(CpuShare):
    """``with CpuSplit(sim_pid) as split:`` pins this thread to the idlest allowed CPU and ``sim_pid`` to the next
    idlest (``split.cpus``: the two, this thread's first, and ``split.cpu`` this thread's; None: nothing pinned, and
    ``split.why`` says why); this thread gets its former CPUs back on exit (:meth:`CpuShare.__exit__`)."""

    TOO_FEW = "fewer than two CPUs allowed"

    def _choose(self, allowed: set[int]) -> tuple[int, int]:
        """(this thread's CPU, simbridge's): the two idlest."""
        mine, sims = idlest_cpus(allowed, 2)
        return mine, sims


def can_split() -> bool:
    """Whether ``"split"`` can give each end a CPU of its own here (Linux, two or more CPUs allowed): the service asks
    before it starts simbridge spinning, for a spin on a CPU the other end needs only delays the datagram it waits
    for."""
    try:
        return hasattr(os, "sched_getaffinity") and len(os.sched_getaffinity(0)) >= 2
    except OSError:
        return False


def pin_lockstep(stack: ExitStack, mode: str, sim_pid: int, transport, spin_us: float) -> tuple[int | None, str]:
    """The lockstep pair pinned as ``mode`` ("shared" or "split") asks, until ``stack`` closes (this thread then
    gets its CPUs back); with "split" pinned, ``transport``'s reads spin up to ``spin_us`` (its ``spin``). Returns
    the flight loop's CPU (None: not pinned) and the line that says what was done."""
    if mode == "shared":
        share = stack.enter_context(CpuShare(sim_pid))
        return share.cpu, (f"lockstep: flight loop and built-in vehicle on CPU {share.cpu} (they take turns)"
                           if share.cpu is not None else f"lockstep: not pinned to one CPU ({share.why})")
    split = stack.enter_context(CpuSplit(sim_pid))
    if split.cpus is None:
        return None, f"lockstep: not pinned to two CPUs ({split.why}); the flight loop does not spin"
    transport.spin(spin_us * 1e-6)
    return split.cpu, (f"lockstep: flight loop on CPU {split.cpus[0]}, built-in vehicle on CPU {split.cpus[1]}, "
                       f"each spinning up to {spin_us:g} us for the other's datagram")
