"""The watchdog: every wall clock of the link's health in one object (docs/design.md §6).

The vehicle is lost when its HEARTBEAT stops for ``heartbeat_timeout_s``, or its state for ``state_timeout_s``:
no state message at all, or one of ATTITUDE / LOCAL_POSITION_NED gone quiet while the other goes on. The session
tells the watchdog what it heard (:meth:`heard`, as it reads each message); :meth:`check` judges, on every step
and in every wait, and raises :class:`~.link.VehicleLost` with what went quiet and for how long.

The times are those at which the service read the messages, so a service that was itself held up (a loaded
machine) finds the vehicle's messages waiting in its socket and does not call a vehicle lost that kept talking.
"""

from __future__ import annotations

import time
from typing import Callable

from ..config import ServiceConfig
from .link import VehicleLost

__all__ = ["Watchdog"]

# after entering offboard, a HEARTBEAT this much later is new enough to say the vehicle has left it (one sent
# before the mode change may still be on its way)
HEARTBEAT_AFTER_ENTRY_S = 0.05


class Watchdog:
    """Arrival times (``clock()``, monotonic seconds) of the vehicle's messages, and the timeouts they must meet."""

    def __init__(self, sysid: int, service: ServiceConfig, clock: Callable[[], float] = time.monotonic):
        self.sysid = sysid
        self.heartbeat_timeout_s = service.heartbeat_timeout_s
        self.state_timeout_s = service.state_timeout_s
        self.clock = clock
        now = clock()
        self.heartbeat_s = now  # the vehicle's last HEARTBEAT (discovery is the first)
        self.state_s = now  # last accepted state message of either kind (discovery starts the clock)
        self.attitude_s: float | None = None  # last accepted ATTITUDE / LOCAL_POSITION_NED
        self.position_s: float | None = None
        self.offboard_since_s = now  # when the vehicle last entered offboard

    def heard(self, msg_type: str) -> None:
        """The vehicle's HEARTBEAT, or an accepted ATTITUDE / LOCAL_POSITION_NED, arrived now."""
        now = self.clock()
        if msg_type == "HEARTBEAT":
            self.heartbeat_s = now
        elif msg_type == "ATTITUDE":
            self.attitude_s = self.state_s = now
        elif msg_type == "LOCAL_POSITION_NED":
            self.position_s = self.state_s = now

    def excuse(self, since_s: float) -> None:
        """The service itself was busy from ``since_s`` (``clock()``) to now, reading nothing (a re-join's planning
        and limits check, seconds on a loaded machine): that span is not the vehicle's silence, so every clock
        moves on by it. (A lockstep vehicle says nothing until it is stepped again: it was called lost on it.)"""
        span = max(0.0, self.clock() - since_s)
        self.heartbeat_s += span
        self.state_s += span
        if self.attitude_s is not None:
            self.attitude_s += span
        if self.position_s is not None:
            self.position_s += span

    def entered_offboard(self) -> None:
        self.offboard_since_s = self.clock()

    def heartbeat_since_offboard_entry(self) -> bool:
        """A HEARTBEAT sent after the vehicle entered offboard has arrived: its mode is current."""
        return self.heartbeat_s > self.offboard_since_s + HEARTBEAT_AFTER_ENTRY_S

    def check(self) -> None:
        """Raise VehicleLost if the vehicle is lost."""
        now, sysid = self.clock(), self.sysid
        if now - self.heartbeat_s > self.heartbeat_timeout_s:
            raise VehicleLost(f"vehicle {sysid} lost: no HEARTBEAT for {now - self.heartbeat_s:.1f} s "
                            f"(heartbeat_timeout_s = {self.heartbeat_timeout_s:g})")
        if now - self.state_s > self.state_timeout_s:
            raise VehicleLost(f"vehicle {sysid} lost: no state message for {now - self.state_s:.1f} s "
                            f"(state_timeout_s = {self.state_timeout_s:g})")
        if self.attitude_s is not None and self.position_s is not None:
            stale = now - min(self.attitude_s, self.position_s)
            if stale > self.state_timeout_s:
                which = "LOCAL_POSITION_NED" if self.position_s < self.attitude_s else "ATTITUDE"
                raise VehicleLost(f"vehicle {sysid} lost: no {which} for {stale:.1f} s "
                                f"(state_timeout_s = {self.state_timeout_s:g})")
