"""Finding the vehicle (the heartbeat race; the answer race): who on the port is the autopilot
the service flies.

A HEARTBEAT of an autopilot only makes its sender a *candidate* (address, sysid, compid); each candidate is asked
(COMMAND_LONG REQUEST_MESSAGE AUTOPILOT_VERSION, sent to its address alone), and a candidate *answers* with the
COMMAND_ACK or the AUTOPILOT_VERSION, from the same address and ids. At 2e0221c the first to answer was the vehicle,
so a fake PX4 on another port that answered first was flown (3,474 setpoints in 20 s) and the real vehicle got
nothing. Now the choice cannot be raced:

* **Pinned by address** (``--vehicle-address HOST:PORT``, and ``--sim``, whose vehicle's port the service chooses):
  only that address is a candidate; nothing else on the port is even asked.
* **Otherwise the service listens for a window** (``WINDOW_S`` after the first answer, long enough for an autopilot
  that beats at 1 Hz to be heard and asked). One autopilot answered: it is the vehicle. Two or more: the service
  refuses to choose and names them all, unless ``--sysid`` leaves one (``--sysid`` filters the candidates).
* **With signing** only a signed vehicle counts: the link drops every unsigned or badly signed message before it is
  parsed into one (:func:`offboard.mavlink.signing.gcs_allows_unsigned`), so an unsigned fake is never a candidate.

What an unsigned link cannot promise: a fake that answers from the vehicle's own address (raw sockets, or a program
on the path) is the vehicle as far as anything on the wire can tell; only signing tells them apart.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from ..mavlink.protocol import AUTOPILOT_KINDS, M
from .decoder import VehicleInfo

__all__ = ["Candidate", "Discovery", "WINDOW_S", "PROBE_INTERVAL_S", "PROBES_PER_CANDIDATE", "MAX_CANDIDATES"]

PROBE_INTERVAL_S = 0.25  # a candidate is asked again this often ...
PROBES_PER_CANDIDATE = 8  # ... this many times at most
MAX_CANDIDATES = 32  # candidates remembered at once (a flood of fake HEARTBEATs evicts the oldest unanswered)
# OURS: how long to go on listening after the first answer: an autopilot's HEARTBEAT comes at 1 Hz, then our request
# and its answer (0.25 s between requests): 1.5 s hears and asks every autopilot on the port
WINDOW_S = 1.5
PROBE_COMMAND = M.MAV_CMD_REQUEST_MESSAGE
NOT_VEHICLES = (M.MAV_TYPE_GCS, M.MAV_TYPE_ONBOARD_CONTROLLER)


@dataclass
class Candidate:
    address: tuple
    info: VehicleInfo
    probes: int = 0
    next_probe_s: float = 0.0
    answered: bool = False

    def describe(self) -> str:
        i = self.info
        return f"sysid {i.sysid} compid {i.compid} ({i.autopilot}) at {self.address[0]}:{self.address[1]}"


class Discovery:
    """One search for the vehicle on ``link`` (a :class:`~.link.MavLink`): :meth:`run` returns the candidate chosen
    (the caller pins it) or raises the link's error (``error``: LinkError) with what was heard."""

    def __init__(self, link, error, sysid: int | None = None, address: tuple | None = None,
                 window_s: float = WINDOW_S):
        self.link, self.error = link, error
        self.sysid = sysid
        self.address = None if address is None else (str(address[0]), int(address[1]))
        self.window_s = window_s
        self.candidates: dict[tuple, Candidate] = {}
        self.answered: list[Candidate] = []

    def run(self, timeout_s: float, stop=None) -> Candidate:
        deadline = time.monotonic() + timeout_s
        window_end = None
        while time.monotonic() < (deadline if window_end is None else window_end):
            if stop is not None and stop():
                raise KeyboardInterrupt
            end = deadline if window_end is None else window_end
            for msg, addr in self.link.transport.poll(min(0.05, max(0.0, end - time.monotonic()))):
                c = self._message(msg, addr)
                if c is not None and not c.answered:
                    c.answered = True
                    self.answered.append(c)
                    if self.address is not None:
                        return c  # the one address asked for: nobody else was asked
                    if window_end is None:
                        window_end = time.monotonic() + self.window_s
            now = time.monotonic()
            for c in self.candidates.values():
                if not c.answered and c.probes < PROBES_PER_CANDIDATE and now >= c.next_probe_s:
                    self.link.probe(c, now)
        return self._verdict(timeout_s)

    def _verdict(self, timeout_s: float) -> Candidate:
        url = self.link.url
        if len(self.answered) == 1:
            return self.answered[0]
        if len(self.answered) > 1:
            raise self.error(
                f"{len(self.answered)} autopilots answered on {url}: "
                f"{'; '.join(c.describe() for c in self.answered[:6])}. Refusing to choose between them (one "
                "may be an impostor): pin the vehicle with --vehicle-address HOST:PORT"
                + (" (or --sysid N, where their system ids differ)" if self.sysid is None else ""))
        heard = [c.describe() for c in self.candidates.values()]
        if heard:
            raise self.error(f"no vehicle answered on {url} within {timeout_s:g} s: HEARTBEAT from "
                             f"{', '.join(heard[:4])} but no answer to REQUEST_MESSAGE (an impostor, or an autopilot "
                             "that cannot hear us: check where it sends)")
        where = f" from {self.address[0]}:{self.address[1]}" if self.address is not None else ""
        raise self.error(f"no vehicle HEARTBEAT{where} on {url} within {timeout_s:g} s "
                         "(is the simulator or autopilot running and sending to this port?)")

    def _message(self, msg, addr) -> Candidate | None:
        """Take one message heard during discovery; the candidate it is an answer of, if it is one."""
        if self.address is not None and (addr[0], addr[1]) != self.address:
            return None
        key = (addr, msg.get_srcSystem(), msg.get_srcComponent())
        t = msg.get_type()
        if t == "HEARTBEAT":
            self._heartbeat(msg, addr, key)
            return None
        c = self.candidates.get(key)
        if c is None or c.probes == 0:
            return None
        if (t == "COMMAND_ACK" and msg.command == PROBE_COMMAND) or t == "AUTOPILOT_VERSION":
            self.link.log_message(msg)
            return c
        return None

    def _heartbeat(self, msg, addr, key) -> None:
        if msg.autopilot == M.MAV_AUTOPILOT_INVALID or msg.type in NOT_VEHICLES:
            return
        if self.sysid is not None and key[1] != self.sysid:
            return
        candidates = self.candidates
        c = candidates.get(key)
        if c is None:
            if len(candidates) >= MAX_CANDIDATES:
                unanswered = [k for k in candidates if not candidates[k].answered]
                if not unanswered:
                    return
                oldest = min(unanswered, key=lambda k: (candidates[k].probes < PROBES_PER_CANDIDATE,
                                                        candidates[k].next_probe_s))
                del candidates[oldest]
            info = VehicleInfo(key[1], key[2], AUTOPILOT_KINDS.get(msg.autopilot, "generic"), msg.type)
            c = candidates[key] = Candidate(addr, info)
        c.info.update(msg, confirmed=True)
