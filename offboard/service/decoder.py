"""What the vehicle's messages say: its HEARTBEAT (:class:`VehicleInfo`) and its state (:class:`StateDecoder`).

Both are plain data fed by the session; neither knows the autopilot's mode numbering (the dialect does). Frames are
converted by :mod:`offboard.model.frames` only.

Nothing one packet says changes what the service flies: a new mode or armed state in a HEARTBEAT is
believed once ``CONFIRM_HEARTBEATS`` HEARTBEATs in a row say it (or the vehicle ACKed our own request for it), a
new landed state once ``CONFIRM_REPORTS`` EXTENDED_SYS_STATEs in a row say it, and every state message passes the
checks of :mod:`.plausibility` first.

A disarm of an armed vehicle, and ON_GROUND after IN_AIR, end a flight, so they take more (two forged
"disarmed" HEARTBEATs from the vehicle's address ended a flight while the vehicle flew on, armed). Forged messages
can be added to the vehicle's, not take their place (a forger that can drop the vehicle's own is beyond what an
unsigned link can defend against), so such a change is believed only once the old word has gone quiet: no HEARTBEAT
has said armed (no report said IN_AIR) for ``QUIET_S``. A real disarm is seen ``QUIET_S`` later than before.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..control.types import VehicleState
from ..mavlink.protocol import M
from ..model import frames
from .plausibility import StateCheck

__all__ = ["VehicleInfo", "StateDecoder", "STATE_MESSAGES", "CONFIRM_HEARTBEATS", "CONFIRM_REPORTS"]

STATE_MESSAGES = ("ATTITUDE", "LOCAL_POSITION_NED")  # what the controller steps on
CONFIRM_HEARTBEATS = 2  # consecutive HEARTBEATs that must agree before a new mode / armed state is believed
CONFIRM_REPORTS = 2  # consecutive EXTENDED_SYS_STATEs that must agree before a new landed state is believed
# OURS: a disarm in flight (ON_GROUND after IN_AIR) is believed only after this long without a HEARTBEAT
# saying armed (a report saying IN_AIR): a 1 Hz HEARTBEAT with half a second of jitter, or two missed 1 Hz reports
QUIET_S = 1.5
_ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass
class VehicleInfo:
    """The vehicle the service flies, and what its HEARTBEATs say (``base_mode``, ``custom_mode``: believed)."""

    sysid: int
    compid: int
    autopilot: str  # "px4", "ardupilot" or "generic" (offboard.mavlink.protocol.AUTOPILOT_KINDS)
    mav_type: int
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    heartbeats: int = 0
    unconfirmed: int = 0  # HEARTBEATs whose new mode / armed state was not (yet) confirmed
    _pending: tuple | None = None  # (armed, custom_mode) said by the last HEARTBEAT(s), not yet believed
    _pending_count: int = 0
    clock: object = time.monotonic
    _armed_said_s: float = -1e18  # when a HEARTBEAT last said armed (clock())

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def update(self, hb, confirmed: bool = False) -> None:
        """A HEARTBEAT of the vehicle. ``confirmed``: believe it at once (the first one, at discovery)."""
        self.heartbeats += 1
        self.system_status = hb.system_status
        said = (bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), int(hb.custom_mode))
        now = self.clock()
        if said[0]:
            self._armed_said_s = now
        if confirmed or said == (self.armed, self.custom_mode):
            self.base_mode, self.custom_mode = int(hb.base_mode), int(hb.custom_mode)
            self._pending, self._pending_count = None, 0
            return
        self._pending_count = self._pending_count + 1 if said == self._pending else 1
        self._pending = said
        if self.armed and not said[0] and now - self._armed_said_s < QUIET_S:
            self.unconfirmed += 1  # a disarm while HEARTBEATs still say armed: not believed (module docstring)
            return
        if self._pending_count >= CONFIRM_HEARTBEATS:
            self.base_mode, self.custom_mode = int(hb.base_mode), int(hb.custom_mode)
            self._pending, self._pending_count = None, 0
        else:
            self.unconfirmed += 1

    @property
    def said_custom_mode(self) -> int:
        """The custom mode the last HEARTBEAT said, believed or not yet (a change on its way): what the flight loop
        reads to leave offboard at the first HEARTBEAT saying so (``Session.offboard_now``)."""
        return self._pending[1] if self._pending is not None else self.custom_mode

    def assume(self, custom_mode: int | None = None, armed: bool | None = None) -> None:
        """The vehicle ACKed our request for this mode / armed state: believe it now (its HEARTBEATs follow)."""
        if custom_mode is not None:
            self.custom_mode = int(custom_mode)
        if armed is not None:
            if armed:
                self._armed_said_s = self.clock()
            flag = M.MAV_MODE_FLAG_SAFETY_ARMED
            self.base_mode = (self.base_mode | flag) if armed else (self.base_mode & ~flag)
        self._pending, self._pending_count = None, 0


@dataclass
class StateDecoder:
    """ATTITUDE + LOCAL_POSITION_NED -> :class:`VehicleState` in the paper frame.

    Euler rates come from the body rates (ATTITUDE carries FRD body rates). The clock is the messages'
    time_boot_ms. ``fresh(lockstep)`` says whether a new state is ready: in lockstep, when both messages carry
    the same new time stamp; otherwise, on every new ATTITUDE (with the latest position). A message that fails the
    checks of :mod:`.plausibility` (non-finite, out of bounds, a jump of clock or physics) is counted in
    ``rejected`` (by reason in ``check.rejected``) and changes nothing. ``skipped`` counts fresh states that a newer
    one replaced before the loop took them (the loop acts on the newest).
    """

    max_step_ms: float = 250.0
    clock: object = time.monotonic
    att_ms: int = -1
    pos_ms: int = -1
    stepped_ms: int = -1  # time_boot_ms of the last state taken
    att: tuple = _ZERO6  # the last accepted ATTITUDE: roll, pitch, yaw (NED), rollspeed, pitchspeed, yawspeed (FRD)
    pos: tuple = _ZERO6  # the last accepted LOCAL_POSITION_NED: x, y, z, vx, vy, vz
    messages: int = 0
    rejected: int = 0
    skipped: int = 0
    landed_state: int = 0  # EXTENDED_SYS_STATE, believed (0 = unknown, 1 = on ground, 2 = in air, ...)
    # lockstep at the controller's own fast step (simbridge --lockstep-fast-step): every answer carries SYSTEM_TIME,
    # the clock a step is due at, and the state frame only when a new estimate came; fresh = a newer clock
    fast_step: bool = False
    tick_ms: int = -1  # the newest SYSTEM_TIME time_boot_ms
    ticked_ms: int = -1  # the clock of the last state taken
    _landed_said: int = 0
    _landed_count: int = 0
    _in_air_said_s: float = -1e18  # when a report last said IN_AIR (clock())

    def __post_init__(self):
        self.check = StateCheck(self.max_step_ms, self.clock)

    # the last accepted state in MAVLink frames, as arrays
    rpy_ned = property(lambda self: np.array(self.att[:3]))
    rates_frd = property(lambda self: np.array(self.att[3:]))
    pos_ned = property(lambda self: np.array(self.pos[:3]))
    vel_ned = property(lambda self: np.array(self.pos[3:]))

    def feed(self, msg) -> bool:
        """Take ATTITUDE, LOCAL_POSITION_NED or EXTENDED_SYS_STATE; True if it was a state message and accepted."""
        t = msg.get_type()
        if t == "ATTITUDE":
            return self.accept(t, msg.time_boot_ms, (msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed,
                                                     msg.yawspeed))
        if t == "LOCAL_POSITION_NED":
            return self.accept(t, msg.time_boot_ms, (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))
        if t == "EXTENDED_SYS_STATE":
            self._landed(int(msg.landed_state))
        return False

    def accept(self, kind: str, time_ms: int, vals: tuple) -> bool:
        """One state message as its values: ``kind`` "ATTITUDE" (roll, pitch, yaw rad NED, rollspeed, pitchspeed,
        yawspeed rad/s FRD) or "LOCAL_POSITION_NED" (x, y, z m, vx, vy, vz m/s NED), stamped ``time_ms``
        (time_boot_ms); True if it passed the checks and was taken (what :meth:`feed` does with a message)."""
        if not self.check.judge(kind, time_ms, vals):
            self.rejected += 1
            return False
        if kind == "ATTITUDE":
            if time_ms > self.att_ms and self.fresh(False):
                self.skipped += 1
            self.att = vals
            self.att_ms = time_ms
        else:
            self.pos = vals
            self.pos_ms = time_ms
        self.messages += 1
        return True

    def _landed(self, said: int) -> None:
        now = self.clock()
        if said == M.MAV_LANDED_STATE_IN_AIR:
            self._in_air_said_s = now
        if said == self.landed_state or self.landed_state == 0:
            self.landed_state, self._landed_count = said, 0
            return
        self._landed_count = self._landed_count + 1 if said == self._landed_said else 1
        self._landed_said = said
        if self.landed_state == M.MAV_LANDED_STATE_IN_AIR and said == M.MAV_LANDED_STATE_ON_GROUND and \
                now - self._in_air_said_s < QUIET_S:
            return  # on the ground while reports still say in the air: not believed (module docstring)
        if self._landed_count >= CONFIRM_REPORTS:
            self.landed_state, self._landed_count = said, 0

    @property
    def has_state(self) -> bool:
        """Both messages have been heard."""
        return self.att_ms >= 0 and self.pos_ms >= 0

    def tick(self, time_ms: int) -> None:
        """SYSTEM_TIME's time_boot_ms (the fast step's clock); an older one changes nothing."""
        if time_ms > self.tick_ms:
            self.tick_ms = time_ms

    @property
    def new_estimate(self) -> bool:
        """A complete state newer than the last one taken (lockstep: both messages of one time stamp)."""
        return self.has_state and self.att_ms == self.pos_ms and self.att_ms > self.stepped_ms

    @property
    def clock_ms(self) -> int:
        """The time a step is due at: SYSTEM_TIME's at the fast step, else the newest ATTITUDE's."""
        return self.tick_ms if self.fast_step else self.att_ms

    def fresh(self, lockstep: bool) -> bool:
        if not self.has_state:
            return False
        if lockstep and self.fast_step:
            return self.tick_ms > self.ticked_ms
        if lockstep:
            return self.att_ms == self.pos_ms and self.att_ms > self.stepped_ms
        return self.att_ms > self.stepped_ms

    @property
    def yaw_paper_rad(self) -> float:
        """The latest heading, paper frame (for neutral setpoints)."""
        return float(frames.ned_euler_to_paper_euler(self.att[:3])[2])

    def take(self, out: VehicleState) -> int:
        """Fill ``out`` (paper frame) and mark this state used; returns its time_boot_ms."""
        frames.mavlink_state_to_paper(self.att, self.pos, out.position_m, out.velocity_m_s, out.euler_rad,
                                      out.euler_rate_rad_s)
        self.stepped_ms = self.att_ms
        self.ticked_ms = self.tick_ms
        return self.att_ms
