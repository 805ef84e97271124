"""What the vehicle's messages say: its HEARTBEAT (:class:`VehicleInfo`) and its state (:class:`StateDecoder`).

Both are plain data fed by the session; neither keeps a wall clock (the watchdog does) nor knows the autopilot's
mode numbering (the dialect does). Frames are converted by :mod:`offboard.model.frames` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..control.types import VehicleState
from ..mavlink.protocol import M
from ..model import frames

__all__ = ["VehicleInfo", "StateDecoder", "STATE_MESSAGES"]

STATE_MESSAGES = ("ATTITUDE", "LOCAL_POSITION_NED")  # what the controller steps on


@dataclass
class VehicleInfo:
    """The vehicle the service flies, and what its last HEARTBEAT said."""

    sysid: int
    compid: int
    autopilot: str  # "px4", "ardupilot" or "generic" (offboard.mavlink.protocol.AUTOPILOT_KINDS)
    mav_type: int
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def update(self, hb) -> None:
        self.base_mode, self.custom_mode, self.system_status = hb.base_mode, hb.custom_mode, hb.system_status


def _zeros3():
    return field(default_factory=lambda: np.zeros(3))


@dataclass
class StateDecoder:
    """ATTITUDE + LOCAL_POSITION_NED -> :class:`VehicleState` in the paper frame.

    Euler rates come from the body rates (ATTITUDE carries FRD body rates). The clock is the messages'
    time_boot_ms. ``fresh(lockstep)`` says whether a new state is ready: in lockstep, when both messages carry
    the same new time stamp; otherwise, on every new ATTITUDE (with the latest position). A message with a
    non-finite field is counted in ``rejected`` and changes nothing.
    """

    att_ms: int = -1
    pos_ms: int = -1
    stepped_ms: int = -1  # time_boot_ms of the last state taken
    rpy_ned: np.ndarray = _zeros3()
    rates_frd: np.ndarray = _zeros3()
    pos_ned: np.ndarray = _zeros3()
    vel_ned: np.ndarray = _zeros3()
    messages: int = 0
    rejected: int = 0
    landed_state: int = 0  # EXTENDED_SYS_STATE (0 = unknown, 1 = on ground, 2 = in air, ...)

    def feed(self, msg) -> bool:
        """Take ATTITUDE, LOCAL_POSITION_NED or EXTENDED_SYS_STATE; True if it was a state message and accepted."""
        t = msg.get_type()
        if t == "ATTITUDE":
            vals = (msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
            if not all(math.isfinite(v) for v in vals):
                self.rejected += 1
                return False
            self.rpy_ned[:] = vals[:3]
            self.rates_frd[:] = vals[3:]
            self.att_ms = msg.time_boot_ms
            self.messages += 1
            return True
        if t == "LOCAL_POSITION_NED":
            vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
            if not all(math.isfinite(v) for v in vals):
                self.rejected += 1
                return False
            self.pos_ned[:] = vals[:3]
            self.vel_ned[:] = vals[3:]
            self.pos_ms = msg.time_boot_ms
            self.messages += 1
            return True
        if t == "EXTENDED_SYS_STATE":
            self.landed_state = int(msg.landed_state)
        return False

    @property
    def has_state(self) -> bool:
        """Both messages have been heard."""
        return self.att_ms >= 0 and self.pos_ms >= 0

    def fresh(self, lockstep: bool) -> bool:
        if not self.has_state:
            return False
        if lockstep:
            return self.att_ms == self.pos_ms and self.att_ms > self.stepped_ms
        return self.att_ms > self.stepped_ms

    @property
    def yaw_paper_rad(self) -> float:
        """The latest heading, paper frame (for neutral setpoints)."""
        return float(frames.ned_euler_to_paper_euler(self.rpy_ned)[2])

    def take(self, out: VehicleState) -> int:
        """Fill ``out`` (paper frame) and mark this state used; returns its time_boot_ms."""
        out.position_m[:] = frames.ned_to_enu(self.pos_ned)
        out.velocity_m_s[:] = frames.ned_to_enu(self.vel_ned)
        eul = frames.ned_euler_to_paper_euler(self.rpy_ned)
        out.euler_rad[:] = eul
        out.euler_rate_rad_s[:] = frames.frd_body_rates_to_paper_rates(eul, self.rates_frd)
        self.stepped_ms = self.att_ms
        return self.att_ms
