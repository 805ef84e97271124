"""The session with one vehicle: the link, what the vehicle's messages say, its watchdog, and the few protocols
every phase uses (receive until a fresh state, neutral setpoints, requests retried with back-off).

The dialects (preflight, leave) and the flight loop work through a :class:`Session`; it owns no phase itself.
"""

from __future__ import annotations

import collections
import sys
import time
from typing import TYPE_CHECKING, Callable

from ..config import Config
from ..control.types import VehicleState
from ..mavlink.protocol import M, result_name
from ..mavlink.signing import load_signing_key
from .decoder import STATE_MESSAGES, StateDecoder, VehicleInfo
from .latency import LatencyCompensator
from .link import LinkError, MavLink, VehicleLost
from .setpoints import SetpointEncoder, WireSetpoint
from .watchdog import Watchdog

if TYPE_CHECKING:
    from .dialects import AutopilotDialect

__all__ = ["Console", "Session", "open_link"]

MAX_MESSAGES = 200  # the console keeps the last this many messages for summary.json
# the service's own HEARTBEAT in real time (MAVLink's 1 Hz, as an onboard controller), every second of the wall or
# of the vehicle's clock, whichever comes first (a SITL at --speedup 5 times out on its own clock): an autopilot can
# see the service stop (ArduCopter's GCS failsafe, FS_GCS_ENABLE, counts HEARTBEATs of its GCS sysid, 255 as ours;
# without one it never fires: docs/results/sitl.md "Faults"). Not in lockstep (the built-in vehicle has no failsafe)
HEARTBEAT_PERIOD_S = 1.0


class Console:
    """The service's messages: on stderr as ``[offboard] ...`` (unless quiet), and kept for summary.json."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.messages: collections.deque[str] = collections.deque(maxlen=MAX_MESSAGES)  # bounded: a long flight
        self.said = 0

    def say(self, text: str) -> None:
        self.said += 1
        self.messages.append(text)
        if not self.quiet:
            print(f"[offboard] {text}", file=sys.stderr, flush=True)


def open_link(host: str, port: int, signing_key_path, tlog_path, tlog_max_mb: float = 0.0) -> MavLink:
    """Listen on ``udpin:host:port`` (as PX4 SITL and simbridge send there), signed when a key file is given; the
    tlog (None: none) capped at ``tlog_max_mb`` (0: no cap)."""
    try:
        key = load_signing_key(signing_key_path) if signing_key_path else None
    except ValueError as exc:
        raise LinkError(str(exc)) from exc
    cap = int(tlog_max_mb * 1024 * 1024) if tlog_max_mb > 0 else None
    try:
        return MavLink(host, port, signing_key=key, tlog=tlog_path, tlog_max_bytes=cap)
    except OSError as exc:  # the tlog could not be created
        raise LinkError(f"cannot write the tlog {tlog_path}: {exc.strerror or exc}") from exc


class Session:
    """A discovered vehicle (``link.target``) and the state of the conversation with it.

    ``stop()`` is the user's request to stop (Ctrl-C): every wait here ends with KeyboardInterrupt when it is set.
    ``took_over`` becomes True once the service armed the vehicle or put it in offboard; only then may it leave.
    """

    def __init__(self, link: MavLink, dialect: "AutopilotDialect", cfg: Config, encoder: SetpointEncoder,
                 console: Console, stop: Callable[[], bool], lockstep: bool, period_s: float):
        self.link = link
        self.info: VehicleInfo = link.target
        self.dialect = dialect
        self.cfg = cfg
        self.encoder = encoder
        self.console = console
        self.stop = stop
        self.lockstep = lockstep
        self.period_s = period_s
        self.decoder = StateDecoder(max_step_ms=max(250.0, 3000.0 * period_s))
        self.fast_step = self.decoder.fast_step = False  # use_fast_step
        self.watchdog = Watchdog(self.info.sysid, cfg.service)
        self.state = VehicleState()  # the last state taken, paper frame
        self.setpoints_sent = 0
        self.took_over = False
        self.airborne = False  # the vehicle said IN_AIR since offboard entry (then ON_GROUND is a crash)
        self.latency = LatencyCompensator(cfg, encoder.mode, lockstep)  # the link's delay: measured, compensated
        self.timesync_answered = 0  # the vehicle's own TIMESYNC requests we answered
        # the ATTITUDE rate the vehicle really streams (Hz of its clock; readiness.measure_rates): the flight
        # loop's expected period in real time. Until it is measured, what was asked
        self.state_rate_hz = cfg.service.state_rate_hz
        self._heartbeat_due = (0.0, 0)  # when our next HEARTBEAT is due: (monotonic s, the vehicle's ms)

    def use_fast_step(self, on: bool) -> None:
        """Lockstep at the controller's own fast step: a step per SYSTEM_TIME, an estimate when one came (decoder).
        Real time has no timer of its own to step on, so there it stays one step per state."""
        self.fast_step = self.decoder.fast_step = bool(on and self.lockstep)

    def say(self, text: str) -> None:
        self.console.say(text)

    def mode_name(self) -> str:
        return self.dialect.mode_name(self.info.custom_mode)

    def in_offboard(self) -> bool:
        return self.dialect.in_offboard(self.info.custom_mode)

    def offboard_now(self) -> bool:
        """In offboard as believed (two HEARTBEATs in a row), and the last HEARTBEAT says so too. A loss of offboard
        is acted on at its first HEARTBEAT: pausing is the safe direction (the same pause a forged pair of
        HEARTBEATs could always ask), and two would leave the mission flying on, recorded, away from a vehicle the
        autopilot already holds, for up to a HEARTBEAT period of wall time: in lockstep, seconds of vehicle time
        (the paper mission's reference at 3.4 m/s ran 6-8 m off). A re-entry still takes two."""
        return self.in_offboard() and self.dialect.in_offboard(self.info.said_custom_mode)

    def check_stop(self) -> None:
        if self.stop():
            raise KeyboardInterrupt

    # -- receiving -------------------------------------------------------------------------------------------
    def on_message(self, msg) -> None:
        """Every message from the vehicle goes here (also those that arrive while waiting for an ACK); a state
        message of the state lane comes as its ``(name, time_boot_ms, values, frame)`` (:meth:`MavLink.receive`)."""
        if msg.__class__ is tuple:
            kind, time_ms, vals, _ = msg
            if self.decoder.accept(kind, time_ms, vals):
                self.watchdog.heard(kind)
                if kind == "ATTITUDE" and not self.lockstep:
                    self.latency.estimator.on_state(time_ms, time.monotonic())
            return
        t = msg.get_type()
        if t in STATE_MESSAGES:
            if self.decoder.feed(msg):
                self.watchdog.heard(t)
                if t == "ATTITUDE" and not self.lockstep:
                    self.latency.estimator.on_state(msg.time_boot_ms, time.monotonic())
        elif t == "EXTENDED_SYS_STATE":
            self.decoder.feed(msg)
        elif t == "HEARTBEAT":
            if self.link.is_target_heartbeat(msg):
                self.watchdog.heard(t)
        elif t == "STATUSTEXT":
            self.say(f"vehicle says: {msg.text}")
        elif t == "TIMESYNC":
            self._on_timesync(msg)
        elif t == "SYSTEM_TIME" and self.fast_step:
            self.decoder.tick(msg.time_boot_ms)

    def _on_timesync(self, msg) -> None:
        """An answer to our TIMESYNC request (the delay estimator's), or the vehicle's own request: answered as
        MAVSDK and MAVROS answer it (tc1 = our clock in ns, ts1 echoed)."""
        if msg.tc1 == 0:
            self.link.mav.timesync_send(time.monotonic_ns(), msg.ts1)
            self.timesync_answered += 1
        else:
            self.latency.estimator.on_timesync(msg.tc1, msg.ts1, time.monotonic())

    def request_timesync(self) -> None:
        """Ask the vehicle for its clock, when the estimator wants a new round trip (never in lockstep)."""
        ts1 = self.latency.estimator.request_due(time.monotonic())
        if ts1 is not None:
            self.link.mav.timesync_send(0, ts1)

    def heartbeat(self) -> None:
        """Our HEARTBEAT, when one is due (real time only: :data:`HEARTBEAT_PERIOD_S`)."""
        if self.lockstep:
            return
        now, ms = time.monotonic(), self.decoder.att_ms  # (ms -1 before any state: the wall decides)
        if now >= self._heartbeat_due[0] or ms >= self._heartbeat_due[1]:
            self._heartbeat_due = (now + HEARTBEAT_PERIOD_S, ms + int(HEARTBEAT_PERIOD_S * 1000))
            self.link.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                         M.MAV_STATE_ACTIVE)

    def pump(self, timeout_s: float) -> bool:
        """Take everything that has arrived (so the state is the newest, not a queued one), then wait up to
        timeout_s for a fresh state; True if a fresh state is ready. In lockstep the vehicle sends one state per
        setpoint, so none newer can be queued behind it: a datagram at a time is taken (``receive``'s ``drain``)."""
        deadline = time.monotonic() + timeout_s
        wait = timeout_s  # (what has arrived is taken at once: the wait ends on the first datagram)
        drain = not self.lockstep
        self.heartbeat()
        while True:
            for msg in self.link.receive(wait, drain):
                self.on_message(msg)
            if self.decoder.fresh(self.lockstep):
                return True
            wait = deadline - time.monotonic()
            if wait <= 0:
                return False

    def take_state(self) -> int:
        """Take the fresh state into ``self.state``; returns its time_boot_ms."""
        return self.decoder.take(self.state)

    def wait_first_state(self) -> None:
        s = self.cfg.service
        deadline = time.monotonic() + s.connect_timeout_s
        while not self.decoder.fresh(False):
            self.check_stop()
            if time.monotonic() > deadline:
                raise LinkError("the vehicle sends HEARTBEAT but no ATTITUDE/LOCAL_POSITION_NED "
                                f"within {s.connect_timeout_s:g} s")
            if self.lockstep and self.decoder.att_ms < 0:
                self.send_neutral()  # a lockstep sim answers a setpoint with the state
            self.pump(0.05)
        self.take_state()

    # -- sending ---------------------------------------------------------------------------------------------
    def send(self, sp: WireSetpoint) -> None:
        self.link.send(sp)
        self.setpoints_sent += 1

    def send_neutral(self, hover: bool = False) -> None:
        """The proof of life (:meth:`SetpointEncoder.neutral`) at the vehicle's latest clock and heading."""
        self.send(self.encoder.neutral(max(self.decoder.att_ms, 0), self.decoder.yaw_paper_rad, hover))
        self.request_timesync()  # (from the first proof of life on: the floor is known by offboard entry)

    def keep_alive(self, timeout_s: float, hover: bool = False) -> None:
        """Receive for up to timeout_s (taking a fresh state), then send the proof of life once."""
        if self.pump(timeout_s):
            self.take_state()
        self.send_neutral(hover)

    def with_retries(self, what: str, request: Callable[[], int]) -> None:
        """Send a request until ACCEPTED, streaming setpoints in between; back-off 0.25, 0.5, 1 ... s."""
        s = self.cfg.service
        delay = 0.25
        for attempt in range(1, s.mode_retries + 1):
            self.check_stop()
            result = request()
            if result == M.MAV_RESULT_ACCEPTED:
                return
            self.say(f"{what}: {result_name(result)} (attempt {attempt}/{s.mode_retries})")
            if result in (M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED):
                break
            end = time.monotonic() + delay
            while time.monotonic() < end and not self.stop():
                self.keep_alive(min(0.02, max(0.0, end - time.monotonic())))
                if not self.lockstep:
                    time.sleep(0.01)
            delay *= 2
        raise LinkError(f"{what} refused by the vehicle; see its messages above")

    # -- helpers for the dialects ------------------------------------------------------------------------------
    def check_in_flight(self) -> None:
        """Raise VehicleLost if the vehicle, which this service flies, disarmed (a crash detector, a failsafe or a
        pilot: not this service) or, having flown, says it is on the ground (a crash or a forced landing). Both
        are believed only when confirmed (:mod:`.decoder`)."""
        info, landed = self.info, self.decoder.landed_state
        if not info.armed:
            raise VehicleLost(f"vehicle {info.sysid} disarmed in flight, not by this service (crashed, or a "
                              "failsafe or a pilot disarmed it)")
        if landed == M.MAV_LANDED_STATE_IN_AIR:
            self.airborne = True
        elif self.airborne and landed == M.MAV_LANDED_STATE_ON_GROUND:
            raise VehicleLost(f"vehicle {info.sysid} is on the ground in flight (crashed or forced down): "
                              "EXTENDED_SYS_STATE says ON_GROUND after IN_AIR")

    def on_ground(self) -> bool:
        """EXTENDED_SYS_STATE's landed state; without it, judged from the last state, if there was one."""
        dec = self.decoder
        if dec.landed_state:
            return dec.landed_state == M.MAV_LANDED_STATE_ON_GROUND
        return dec.pos_ms >= 0 and self.state.position_m[2] <= 0.05 and abs(self.state.velocity_m_s[2]) < 0.1
