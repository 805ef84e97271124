"""Autopilot dialects: how PX4 and ArduPilot are taken over, named and handed back (docs/design.md §6).

Facts and sources: ``../shared/reference/mavlink-autopilots.md``. A dialect knows its autopilot's mode numbering
(:meth:`~AutopilotDialect.mode_name`, :meth:`~AutopilotDialect.in_offboard`), how to get from a disarmed vehicle to
one that takes the service's setpoints (:meth:`~AutopilotDialect.preflight`), and which mode to hand it back in
(:meth:`~AutopilotDialect.leave`). The conversation itself is the :class:`~.session.Session`'s.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from ..mavlink.protocol import (GUID_OPTIONS_THRUST, CopterMode, M, PX4Mode, copter_mode_name, px4_mode_name,
                                px4_unpack)
from .decoder import VehicleInfo
from .link import LinkError, MavLink
from . import readiness
from .readiness import EstimatorWatch

if TYPE_CHECKING:
    from .session import Session

__all__ = ["AutopilotDialect", "PX4Dialect", "ArduPilotDialect", "dialect_for"]

LANDED_STATE_RATE_HZ = 2.0  # EXTENDED_SYS_STATE asked of ArduCopter (PX4 streams it at 1 Hz by default)
ARMING_DELAY_S = 2.0  # ArduCopter's ARMING_DELAY_SEC (AP_Arming_Copter, fixed): motors off this long after arming
SPOOL_MARGIN_S = 0.25  # OURS: on top of the arming delay and MOT_SPOOL_TIME, before the mission clock starts
SPOOL_READS = 2  # MOT_SPOOL_TIME is asked this many times (1 s each) before the vehicle is taken to have none


_PX4_OFFBOARD = PX4Mode.OFFBOARD.main_sub  # (main, sub) of OFFBOARD

class AutopilotDialect:
    """What differs between autopilots; the shared parts of leaving are here."""

    name = ""
    offboard_mode = ""  # what the service's messages call the mode it flies in

    def mode_name(self, custom_mode: int) -> str:
        raise NotImplementedError

    def in_offboard(self, custom_mode: int) -> bool:
        raise NotImplementedError

    def preflight(self, s: Session) -> int:
        """Make the vehicle take our setpoints: armed, in its offboard mode. Sets ``s.took_over`` once it acted.
        Returns the time_boot_ms (ms) at which the vehicle entered offboard: the reference clock's zero."""
        raise NotImplementedError

    def request_hold(self, s: Session, land: bool) -> tuple[int, str]:
        """Ask for the mode to hand the vehicle back in; (MAV_RESULT, what was asked for)."""
        raise NotImplementedError

    def request_mode(self, link: MavLink, mode: int, **kw) -> int:
        """Ask for the autopilot's ``mode`` (its custom mode) over ``link``; MAV_RESULT (-1: no answer in time)."""
        raise NotImplementedError

    @staticmethod
    def _set_mode(link: MavLink, params: tuple, mode: int, **kw) -> int:
        """DO_SET_MODE with the CUSTOM flag and the dialect's ``params`` after it. An ACCEPTED mode is believed at
        once (the vehicle's HEARTBEATs follow)."""
        r = link.command(M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *params), **kw)
        if r == M.MAV_RESULT_ACCEPTED:
            link.target.assume(custom_mode=int(mode))
        return r

    @staticmethod
    def get_ready(s: Session, watch: EstimatorWatch) -> None:
        """Real time: the estimator report asked for, the vehicle's estimator and local position waited
        for, and the stream rates it really gives measured: the flight loop runs on them (:mod:`.readiness`)."""
        readiness.request_reports(s, watch)
        readiness.wait_ready(s, watch)
        rates = readiness.measure_rates(s, watch)
        att, lpos = rates["ATTITUDE"], rates["LOCAL_POSITION_NED"]
        if att > 0:
            s.state_rate_hz = att
        s.say(f"the vehicle streams ATTITUDE at {att:.0f} Hz and LOCAL_POSITION_NED at {lpos:.0f} Hz (of its "
              f"clock; asked {s.cfg.service.state_rate_hz:g} Hz): the controller steps on each ATTITUDE")

    @staticmethod
    def arm(s: Session, watch: EstimatorWatch) -> None:
        """Arm: in lockstep (the built-in sim) with the usual retries; in real time politely, while the prearm
        checks settle (:func:`.readiness.arm`)."""
        if s.lockstep:
            link, ack_s = s.link, s.cfg.service.command_ack_timeout_s
            s.with_retries("arm", lambda: link.arm(True, on_message=s.on_message, timeout_s=ack_s))
        else:
            readiness.arm(s, watch)

    def refuse_armed(self, info: VehicleInfo) -> None:
        """A vehicle already armed when found is not taken over (LinkError; nothing has been sent to it but the
        discovery's request): the service flies from the ground, and its preflight on a flying vehicle would arm it
        (accepted), spool up at a thrust far below hover and take off from where it is. Measured on ArduCopter SITL
        (docs/results/sitl.md "Faults"): a vehicle left hovering by a killed service."""
        if not info.armed:
            return
        mode = self.mode_name(info.custom_mode)
        orphan = (f" In {mode} with no one sending it setpoints (a service that died?) the autopilot flies its own "
                  "timeout fallback (ArduCopter: level, holding its altitude, no position hold)."
                  if self.in_offboard(info.custom_mode) else "")
        raise LinkError(f"vehicle {info.sysid} is already armed (mode {mode}), perhaps in the air: this service "
                        "takes off from the ground and will not take over an armed vehicle; it was sent no command and no setpoint."
                        + orphan + " Land it (LAND) from a ground station, or wait for its disarm, then start the "
                        "service again")

    def leave(self, s: Session, land: bool) -> None:
        """Hold (or land), and disarm if on the ground. May raise OSError / LinkError (the caller says so)."""
        r, asked = self.request_hold(s, land)
        s.say(f"requested {asked}: result {r}")
        if s.on_ground():
            r = s.link.arm(False, timeout_s=0.5)
            s.say(f"on the ground: disarm result {r}")


REFUSALS = (M.MAV_RESULT_TEMPORARILY_REJECTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED, M.MAV_RESULT_FAILED)


def no_global_position(flags: int | None) -> bool:
    """An estimator report (PX4's ESTIMATOR_STATUS flags) that says the vehicle has a local but no absolute
    horizontal position: EKF2 on vision or motion capture without GPS. None (no report: lockstep) is False."""
    return (flags is not None and bool(flags & M.EKF_POS_HORIZ_REL)
            and not flags & M.EKF_POS_HORIZ_ABS)


class PX4Dialect(AutopilotDialect):
    """PX4: OFFBOARD (main mode 6) after a setpoint stream (proof of life), arm first (OFFBOARD first on a vehicle
    with no global position: :func:`no_global_position`); hold is AUTO/LOITER (LAND where that is refused)."""

    name = "px4"
    offboard_mode = "OFFBOARD"

    def mode_name(self, custom_mode: int) -> str:
        return px4_mode_name(custom_mode)

    def request_mode(self, link: MavLink, mode: PX4Mode, **kw) -> int:
        """DO_SET_MODE with the CUSTOM flag, param2 = main mode, param3 = sub mode (Commander.cpp)."""
        main, sub = mode.main_sub
        return self._set_mode(link, (main, sub), mode, **kw)

    def in_offboard(self, custom_mode: int) -> bool:
        return px4_unpack(custom_mode) == _PX4_OFFBOARD  # (asked every step)

    def preflight(self, s: Session) -> int:
        watch = EstimatorWatch(self.name)
        if not s.lockstep:  # (lockstep answers every setpoint with the state anyway)
            try:
                readiness.negotiate_rates(s)
            except LinkError as exc:  # PX4 streams on its own: fly on what it streams
                s.say(f"{exc}; flying at the vehicle's own stream rate")
        s.wait_first_state()
        if not s.lockstep:
            self.get_ready(s, watch)
        self._prove_life(s)
        link, ack_s = s.link, s.cfg.service.command_ack_timeout_s  # (no setpoint goes out while it waits)
        offboard = (lambda: s.with_retries("OFFBOARD", lambda: self.request_mode(
            link, PX4Mode.OFFBOARD, on_message=s.on_message, timeout_s=ack_s)))
        if no_global_position(watch.flags):
            s.say("the vehicle has no global position (its estimator reports no absolute horizontal position: "
                  "vision or motion capture, no GPS), and PX4 arms a multirotor in its hold (AUTO/LOITER) only "
                  "with one: OFFBOARD first, then arm (the order of PX4's own ROS 2 offboard example)")
            offboard()
            s.took_over = True
            self.arm(s, watch)
        else:
            self.arm(s, watch)
            s.took_over = True
            offboard()
        return s.decoder.att_ms  # the reference clock starts once armed and in offboard

    @staticmethod
    def _prove_life(s: Session) -> None:
        """Neutral setpoints for ``prestream_s`` of vehicle time (sim time in lockstep), or of wall time."""
        prestream_s = s.cfg.service.prestream_s
        t_start_ms, wall_start = s.decoder.att_ms, time.monotonic()
        while True:
            s.send_neutral()
            if s.pump(0.2 if s.lockstep else 0.02):  # (in lockstep: the answer to this setpoint)
                s.take_state()
            elapsed = ((s.decoder.att_ms - t_start_ms) / 1000.0 if s.lockstep else time.monotonic() - wall_start)
            if elapsed >= prestream_s:
                return
            s.watchdog.check()
            s.check_stop()

    def request_hold(self, s: Session, land: bool) -> tuple[int, str]:
        """AUTO/LOITER (AUTO/LAND with ``land``). PX4 refuses LOITER to a multirotor without a global position
        (commander ModeUtil/mode_requirements.cpp: it needs one; LAND needs only a local position), so a refused
        LOITER (an answer of :data:`REFUSALS`) is followed by LAND: the vehicle is never left in OFFBOARD with no one
        flying it. No answer in time is not taken for a refusal. (Measured on PX4 main's SIH without GPS: LOITER in
        flight is accepted, and PX4's own mode fallback flies AUTO.LAND: docs/autopilots.md.)"""
        r = self.request_mode(s.link, PX4Mode.AUTO_LAND if land else PX4Mode.AUTO_LOITER, timeout_s=0.5)
        if land or r not in REFUSALS:  # (no answer, -1, is not a refusal: the hold may have been taken)
            return r, "LAND" if land else "hold (AUTO/LOITER)"
        r_land = self.request_mode(s.link, PX4Mode.AUTO_LAND, timeout_s=0.5)
        return r_land, f"hold (AUTO/LOITER), refused (result {r}), then LAND"


class ArduPilotDialect(AutopilotDialect):
    """ArduCopter: streams only on request, GUID_OPTIONS bit 3 for real thrust, GUIDED_NOGPS then arm (no proof of
    life); hold is BRAKE (or LOITER, ``[service] ardupilot_hold``), or LAND where it is refused (GUIDED_NOGPS
    vehicles may have no GPS)."""

    name = "ardupilot"
    offboard_mode = "GUIDED_NOGPS"

    def mode_name(self, custom_mode: int) -> str:
        return copter_mode_name(custom_mode)

    def request_mode(self, link: MavLink, mode: CopterMode, **kw) -> int:
        """DO_SET_MODE with the CUSTOM flag, param2 = the Copter mode number."""
        return self._set_mode(link, (int(mode),), mode, **kw)

    def in_offboard(self, custom_mode: int) -> bool:
        return custom_mode == CopterMode.GUIDED_NOGPS

    def preflight(self, s: Session) -> int:
        watch = EstimatorWatch(self.name)
        readiness.negotiate_rates(s)  # (it streams nothing unasked: a refusal of every rate is an error)
        # the landed state is watched in flight (a crash); ArduCopter streams EXTENDED_SYS_STATE only on request
        r = s.link.set_message_interval(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, LANDED_STATE_RATE_HZ,
                                        on_message=s.on_message)
        if r != M.MAV_RESULT_ACCEPTED:
            s.say(f"EXTENDED_SYS_STATE answered {r}: the landed state is not watched, only the armed state")
        self._ensure_real_thrust(s)
        spool_s = None
        if not s.lockstep:  # a real ArduCopter: ~42 s of its time from boot to a position (readiness)
            self._shorten_guided_timeout(s)
            self.get_ready(s, watch)
            spool_s = self._spool_time(s)
        # ArduPilot takes attitude setpoints only in GUIDED_NOGPS and needs no proof of life: enter it, arm, then
        # the first setpoints (which, in lockstep, are also what starts the vehicle's clock)
        link, ack_s = s.link, s.cfg.service.command_ack_timeout_s  # (no setpoint goes out while it waits)
        s.with_retries("GUIDED_NOGPS", lambda: self.request_mode(link, CopterMode.GUIDED_NOGPS,
                                                                  on_message=s.on_message, timeout_s=ack_s))
        s.took_over = True
        self.arm(s, watch)
        if spool_s is not None:
            readiness.spool_up(s, spool_s)
        entry_ms = s.decoder.att_ms if s.decoder.att_ms >= 0 else None
        s.wait_first_state()
        # in lockstep the clock stood still until our first setpoint: the mode was entered one period earlier
        return entry_ms if entry_ms is not None else s.decoder.att_ms - int(round(s.period_s * 1000))

    @staticmethod
    def _spool_time(s: Session) -> float | None:
        """How long (its time) an ArduCopter takes from arming to thrust: its fixed arming delay (ARMING_DELAY_SEC,
        2 s: the motors stay off) plus MOT_SPOOL_TIME (ground idle to full range). None for a vehicle without
        MOT_SPOOL_TIME (simbridge: thrust at once)."""
        spool = None
        for _ in range(SPOOL_READS):
            spool = s.link.read_param("MOT_SPOOL_TIME", on_message=s.on_message)
            if spool is not None:
                break
        if spool is None:
            return None
        total = ARMING_DELAY_S + max(0.0, float(spool)) + SPOOL_MARGIN_S
        s.say(f"ArduCopter spools up after arming: {ARMING_DELAY_S:g} s arming delay + MOT_SPOOL_TIME {spool:g} s; "
              f"the mission starts {total:g} s (its time) after arming")
        return total

    @staticmethod
    def _ensure_real_thrust(s: Session) -> None:
        """GUID_OPTIONS bit 3 set: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate."""
        link = s.link
        opt = None
        for _ in range(s.cfg.service.mode_retries):  # (a lost request or answer: ask again)
            opt = link.read_param("GUID_OPTIONS", on_message=s.on_message)
            if opt is not None:
                break
        if opt is None:
            s.say("GUID_OPTIONS could not be read; assuming thrust is real thrust")
        elif not (int(opt) & GUID_OPTIONS_THRUST):
            s.say(f"GUID_OPTIONS = {int(opt)}: thrust would mean climb rate; setting bit 3 (value 8) so "
                  "SET_ATTITUDE_TARGET thrust is real thrust")
            new = link.set_param("GUID_OPTIONS", int(opt) | GUID_OPTIONS_THRUST, on_message=s.on_message)
            if new is None or not (int(new) & GUID_OPTIONS_THRUST):
                raise LinkError("could not set GUID_OPTIONS bit 3; the controller needs real thrust")

    @staticmethod
    def _shorten_guided_timeout(s: Session) -> None:
        """GUID_TIMEOUT (its time) at most ``[service] guided_timeout_s``: how long ArduCopter flies our last
        setpoint once they stop (the service killed, or stalled) before it levels and holds its altitude
        (docs/results/sitl.md "Faults": at the default 3 s a dead service's last take-off setpoint flew the SITL into
        the ground first). A vehicle without the parameter (simbridge) is flown as it is, and said so."""
        want, link = s.cfg.service.guided_timeout_s, s.link
        have = None
        for _ in range(SPOOL_READS):  # (a lost request or answer: ask again)
            have = link.read_param("GUID_TIMEOUT", on_message=s.on_message)
            if have is not None:
                break
        if have is None:
            s.say("GUID_TIMEOUT could not be read: if this service stops, the vehicle flies its last setpoint for "
                  "as long as its own timeout says")
            return
        if have <= want + 1e-6:
            return
        new = link.set_param("GUID_TIMEOUT", want, on_message=s.on_message)
        if new is None or new > want + 1e-3:
            raise LinkError(f"could not set GUID_TIMEOUT to {want:g} s (it is {have:g} s): a stopped service's last "
                            "setpoint would be flown that long")
        s.say(f"GUID_TIMEOUT {have:g} s -> {new:g} s ([service] guided_timeout_s): if this service stops, ArduCopter "
              f"flies its last setpoint for {new:g} s, then levels and holds its altitude in GUIDED_NOGPS")

    def request_hold(self, s: Session, land: bool) -> tuple[int, str]:
        """``[service] ardupilot_hold``: BRAKE (the default; it stops and holds position and altitude with no pilot
        input until a mode change, mode_brake.cpp) or LOITER (for a vehicle with a pilot: it flies the pilot's
        sticks, and with no RC input it came down at 2.49 m/s on SITL, docs/results/sitl.md "Faults"). Both need
        a position estimate; where the hold is refused (no GPS: GUIDED_NOGPS vehicles may have none), LAND, which
        needs none. Not ALT_HOLD: it too flies the throttle stick (simbridge refuses it for that reason)."""
        if land:
            return self.request_mode(s.link, CopterMode.LAND, timeout_s=0.5), "LAND"
        hold = CopterMode.LOITER if s.cfg.service.ardupilot_hold == "loiter" else CopterMode.BRAKE
        r = self.request_mode(s.link, hold, timeout_s=0.5)
        if r == M.MAV_RESULT_ACCEPTED:
            return r, f"hold ({hold.name})"
        s.say(f"{hold.name} answered {r}; asking for LAND instead")
        return self.request_mode(s.link, CopterMode.LAND, timeout_s=0.5), f"LAND ({hold.name} refused)"


_DIALECTS = {d.name: d for d in (PX4Dialect, ArduPilotDialect)}


def dialect_for(info: VehicleInfo) -> AutopilotDialect:
    """The dialect of the vehicle's autopilot; LinkError for one the service cannot take over."""
    cls = _DIALECTS.get(info.autopilot)
    if cls is None:
        raise LinkError(f"vehicle {info.sysid} is neither PX4 nor ArduPilot (autopilot {info.mav_type}); the "
                        "service knows how to enter offboard only on those two")
    return cls()
