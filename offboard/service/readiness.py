"""Is the vehicle ready to be flown: the stream rates it grants, its estimator, its prearm checks.

A real autopilot is not ready when its first HEARTBEAT is heard. What the real firmware does (``../shared/sitl/``,
measured; ``../shared/reference/mavlink-autopilots.md``):

* **Stream rates.** ArduCopter refuses SET_MESSAGE_INTERVAL above its scheduler's rate (MAV_RESULT_DENIED and
  "Requested rate for message ID 30 too fast. Increase SCHED_LOOP_RATE"): at SCHED_LOOP_RATE 400 it grants 333 Hz
  (a 3 ms interval) and refuses 400 Hz and more. PX4 SIH accepts 1 kHz and streams what it can (~220 Hz ATTITUDE,
  ~125 Hz LOCAL_POSITION_NED). So a refused rate is asked again at ``RATE_STEP`` times it, down to ``[service]
  min_state_rate_hz``, and the rates really streamed are measured (in the vehicle's time) before the flight: the
  flight loop runs on them.
* **The estimator.** ArduCopter SITL boots, says "EKF3 IMU0 initialised", aligns tilt and yaw, finds GPS, sets its
  origin and only ~42 s (of its time) after boot says "EKF3 IMU0 is using GPS": then its EKF_STATUS_REPORT flags
  are 0x33f and LOCAL_POSITION_NED starts. Its prearm checks (SYS_STATUS health bit PREARM_CHECK) pass before that
  (at ~24 s): arming in GUIDED_NOGPS would be allowed with no position to fly on. PX4 SIH streams ESTIMATOR_STATUS
  (the same flag bits) and LOCAL_POSITION_NED within a few seconds. :func:`wait_ready` waits, bounded by ``[service]
  ready_timeout_s``, until the estimator says attitude, velocity and position are good (when it reports at all) and
  LOCAL_POSITION_NED arrives, saying what is missing every ``PROGRESS_EVERY_S``.
* **Arming.** Prearm checks can still be settling when the estimator is good ("PreArm: ..." texts, COMMAND_ACK
  FAILED from ArduCopter, TEMPORARILY_REJECTED from PX4). :func:`arm` waits while SYS_STATUS says the prearm checks
  fail, then asks about once a second (``ARM_RETRY_S``) for up to ``[service] arm_timeout_s``. Nothing is relaxed:
  no ARMING_CHECK change, no force-arm.

Not in lockstep: the built-in sim's lockstep clock stands still until the first setpoint, and it is ready at once.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING

from ..mavlink.protocol import M, result_name
from .link import LinkError, VehicleLost

if TYPE_CHECKING:
    from .session import Session

__all__ = ["EstimatorWatch", "estimator_missing", "negotiate_rates", "request_reports", "wait_ready",
           "measure_rates", "arm", "spool_up", "RATE_STEP", "SPOOL_THRUST"]

RATE_STEP = 0.8  # a refused stream rate is asked again at this times the rate (1000 -> 800 -> ... -> 328 Hz)
PROGRESS_EVERY_S = 5.0  # wall seconds between the progress lines of the readiness wait
REPORT_GRACE_S = 2.5  # with the estimator report accepted, LOCAL_POSITION_NED alone waits this long for a report
LPOS_STALE_S = 1.0  # LOCAL_POSITION_NED is "arriving" if one came within this (wall) time
REPORT_RATE_HZ = 2.0  # EKF_STATUS_REPORT / ESTIMATOR_STATUS and (ArduPilot) SYS_STATUS, asked at this rate
MEASURE_VEHICLE_S = 1.0  # the stream rates are measured over this much of the vehicle's time ...
MEASURE_WALL_S = 3.0  # ... or this much wall time, whichever ends first
ARM_RETRY_S = 1.0  # between two arm requests while prearm checks settle (ArduPilot runs them at 1 Hz)
SPOOL_THRUST = 0.05  # OURS: thrust (0..1) sent while the motors spool up: positive (ArduCopter's guided angle mode
# takes positive thrust as "take off" and spools to full range), far below hover (~0.37): the vehicle stays down

# EKF_STATUS_FLAGS (ArduPilot EKF_STATUS_REPORT) and ESTIMATOR_STATUS_FLAGS (PX4 ESTIMATOR_STATUS): the same bits
NEEDED = ((M.EKF_ATTITUDE, "attitude"), (M.EKF_VELOCITY_HORIZ, "horizontal velocity"),
          (M.EKF_VELOCITY_VERT, "vertical velocity"), (M.EKF_POS_HORIZ_REL, "horizontal position"),
          (M.EKF_POS_VERT_ABS, "vertical position"))
ESTIMATOR_REPORTS = {"ardupilot": M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, "px4": M.MAVLINK_MSG_ID_ESTIMATOR_STATUS}


def estimator_missing(flags: int, autopilot: str) -> list[str]:
    """What an estimator report's flags say is not good yet ([] = ready to fly on). ArduPilot's constant-position
    mode (no horizontal aiding: no GPS yet) is not ready; PX4 SIH sets that bit in every report, ready or not
    (0x3ff measured), so it is not read there."""
    missing = [name for bit, name in NEEDED if not flags & bit]
    if flags & M.EKF_UNINITIALIZED:
        missing.append("initialisation")
    if autopilot == "ardupilot" and flags & M.EKF_CONST_POS_MODE:
        missing.append("horizontal aiding (constant position mode: no GPS yet)")
    return missing


class EstimatorWatch:
    """What the vehicle says about itself while it gets ready: its last estimator report, SYS_STATUS's prearm
    bit, its last STATUSTEXT."""

    def __init__(self, autopilot: str):
        self.autopilot = autopilot
        self.report_id = ESTIMATOR_REPORTS.get(autopilot)
        self.report_expected = False  # the vehicle accepted our request for its estimator report
        self.flags: int | None = None  # the last report's flags
        self.prearm: bool | None = None  # SYS_STATUS prearm checks pass (None: not reported)
        self.last_text = ""

    def feed(self, msg) -> None:
        if msg.__class__ is tuple:
            return
        t = msg.get_type()
        if t in ("EKF_STATUS_REPORT", "ESTIMATOR_STATUS"):
            self.flags = int(msg.flags)
        elif t == "SYS_STATUS":
            bit = M.MAV_SYS_STATUS_PREARM_CHECK
            if msg.onboard_control_sensors_present & bit:
                self.prearm = bool(msg.onboard_control_sensors_health & bit)
        elif t == "STATUSTEXT":
            self.last_text = msg.text

    def missing(self) -> list[str]:
        return [] if self.flags is None else estimator_missing(self.flags, self.autopilot)


def _receive(s: "Session", watch: EstimatorWatch | None, timeout_s: float) -> list:
    """Take what has arrived (into the session, and the watch), waiting up to timeout_s; the messages."""
    s.heartbeat()
    msgs = s.link.receive(timeout_s)
    for msg in msgs:
        s.on_message(msg)
        if watch is not None:
            watch.feed(msg)
    return msgs


def negotiate_rates(s: "Session") -> dict[int, float]:
    """Ask for ATTITUDE and LOCAL_POSITION_NED at ``[service] state_rate_hz``; each refusal is asked again at
    ``RATE_STEP`` times the rate, down to ``min_state_rate_hz``. {message id: rate granted (Hz)}; LinkError if even
    the lowest is refused. A request that gets no ACK at all is sent again (``mode_retries`` times)."""
    svc = s.cfg.service
    granted = {}
    for mid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
        rate, refusals = svc.state_rate_hz, []
        for _ in range(64):  # (bounded: 0.8^64 of any rate is below any floor)
            r = -1
            for _ in range(svc.mode_retries):  # no answer (the request or its ACK was lost): again
                r = s.link.set_message_interval(mid, rate, on_message=s.on_message)
                if r != -1:
                    break
            if r == M.MAV_RESULT_ACCEPTED:
                granted[mid] = rate
                break
            refusals.append(f"{rate:.0f} Hz: {result_name(r)}")
            rate *= RATE_STEP
            if rate < svc.min_state_rate_hz * (1 - 1e-9):
                raise LinkError(f"the vehicle refused every stream rate for message {mid} from "
                                f"{svc.state_rate_hz:g} Hz down to [service] min_state_rate_hz "
                                f"{svc.min_state_rate_hz:g} Hz ({'; '.join(refusals[-3:])})")
        if refusals:
            s.say(f"SET_MESSAGE_INTERVAL({mid}): refused at {refusals[0]} ... ; granted at {rate:.0f} Hz "
                  f"({len(refusals)} refusals)")
    return granted


def request_reports(s: "Session", watch: EstimatorWatch) -> None:
    """Ask for the estimator report (and, of ArduPilot, which streams nothing unasked, SYS_STATUS) at
    ``REPORT_RATE_HZ``. One attempt each; a vehicle that does not know them (simbridge) is then judged by its
    LOCAL_POSITION_NED alone."""
    if watch.report_id is None:
        return
    r = s.link.set_message_interval(watch.report_id, REPORT_RATE_HZ, on_message=s.on_message)
    watch.report_expected = r == M.MAV_RESULT_ACCEPTED
    if watch.autopilot == "ardupilot":
        s.link.set_message_interval(M.MAVLINK_MSG_ID_SYS_STATUS, REPORT_RATE_HZ, on_message=s.on_message)


def _not_ready(s: "Session", watch: EstimatorWatch, lpos: dict, now: float) -> list[str]:
    """What is still missing (a list of phrases); [] when the vehicle is ready to be flown."""
    missing = [f"estimator: {', '.join(watch.missing())}"] if watch.missing() else []
    if lpos["first"] is None or now - lpos["last"] > LPOS_STALE_S:
        missing.append("LOCAL_POSITION_NED (not arriving)")
    elif watch.flags is None and watch.report_expected and now - lpos["first"] < REPORT_GRACE_S:
        missing.append("an estimator report")
    return missing


def wait_ready(s: "Session", watch: EstimatorWatch) -> float:
    """Wait until the vehicle's estimator is good and its LOCAL_POSITION_NED arrives (module docstring); the wall
    seconds it took. LinkError after ``[service] ready_timeout_s``, saying what was still missing."""
    timeout_s = s.cfg.service.ready_timeout_s
    t0 = time.monotonic()
    deadline, next_say = t0 + timeout_s, t0 + PROGRESS_EVERY_S
    lpos = {"first": None, "last": 0.0, "ms": s.decoder.pos_ms}
    said_wait = False
    while True:
        s.check_stop()
        _receive(s, watch, 0.05)
        now = time.monotonic()
        if s.decoder.pos_ms != lpos["ms"] and s.decoder.pos_ms >= 0:
            lpos["ms"], lpos["last"] = s.decoder.pos_ms, now
            lpos["first"] = lpos["first"] or now
        missing = _not_ready(s, watch, lpos, now)
        if not missing:
            waited = now - t0
            flags = "" if watch.flags is None else f" (estimator flags 0x{watch.flags:x})"
            s.say(f"vehicle ready after {waited:.1f} s: estimator good{flags}, LOCAL_POSITION_NED arriving")
            return waited
        if not said_wait:
            said_wait = True
            s.say(f"waiting up to {timeout_s:g} s ([service] ready_timeout_s) for the vehicle's estimator and "
                  f"local position before arming: {'; '.join(missing)}")
        if now >= deadline:
            said = f"; it last said {watch.last_text!r}" if watch.last_text else ""
            raise LinkError(f"vehicle {s.info.sysid} not ready to fly after {timeout_s:g} s: {'; '.join(missing)}"
                            f"{said} (raise [service] ready_timeout_s for a slow GPS fix)")
        if now >= next_say:
            next_say = now + PROGRESS_EVERY_S
            s.say(f"still waiting ({now - t0:.0f} s of {timeout_s:g} s): {'; '.join(missing)}")
        _check_heartbeat(s, now)


def _check_heartbeat(s: "Session", now: float) -> None:
    """The watchdog's HEARTBEAT rule alone (a booting vehicle's state stream may not have started)."""
    quiet = now - s.watchdog.heartbeat_s
    if quiet > s.watchdog.heartbeat_timeout_s:
        raise VehicleLost(f"vehicle {s.info.sysid} lost while getting ready: no HEARTBEAT for {quiet:.1f} s")


def measure_rates(s: "Session", watch: EstimatorWatch | None = None) -> dict[str, float]:
    """The rates (Hz, of the vehicle's clock) at which ATTITUDE and LOCAL_POSITION_NED really arrive, counted over
    ``MEASURE_VEHICLE_S`` of its time (at most ``MEASURE_WALL_S`` of wall time). {name: Hz} (0: none came)."""
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    count: dict[str, int] = {"ATTITUDE": 0, "LOCAL_POSITION_NED": 0}
    end_wall = time.monotonic() + MEASURE_WALL_S
    while time.monotonic() < end_wall:
        s.check_stop()
        for msg in _receive(s, watch, 0.02):
            kind, ms = (msg[0], msg[1]) if msg.__class__ is tuple else (msg.get_type(), getattr(msg, "time_boot_ms", 0))
            if kind in count and ms != last.get(kind):
                first.setdefault(kind, ms)
                last[kind] = ms
                count[kind] += 1
        att = first.get("ATTITUDE")
        if att is not None and last["ATTITUDE"] - att >= MEASURE_VEHICLE_S * 1000:
            break
    return {k: (1000.0 * (n - 1) / (last[k] - first[k]) if n > 1 and last[k] > first[k] else 0.0)
            for k, n in count.items()}


def arm(s: "Session", watch: EstimatorWatch) -> int:
    """Arm, politely: while SYS_STATUS says the prearm checks fail, wait; then ask about once a second
    (``ARM_RETRY_S``), streaming the proof of life in between, for up to ``[service] arm_timeout_s``. The number of
    refusals. LinkError on DENIED / UNSUPPORTED (it will never arm), or after the timeout, with its last words."""
    svc = s.cfg.service
    t0 = time.monotonic()
    deadline = t0 + svc.arm_timeout_s
    refusals, said_prearm = 0, False
    while True:
        s.check_stop()
        if watch.prearm is False and time.monotonic() < deadline:
            if not said_prearm:
                said_prearm = True
                s.say("the vehicle's prearm checks do not pass yet (SYS_STATUS); waiting before arming")
            _keep_alive(s, watch, 0.25)
            continue
        r = s.link.arm(True, on_message=s.on_message, timeout_s=svc.command_ack_timeout_s)
        if r == M.MAV_RESULT_ACCEPTED:
            if refusals:
                s.say(f"armed after {refusals} refusals ({time.monotonic() - t0:.1f} s)")
            return refusals
        refusals += 1
        if r in (M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED):
            raise LinkError(f"arm {result_name(r)} by the vehicle (it will not arm for this service)")
        if time.monotonic() >= deadline:
            said = f"; it last said {watch.last_text!r}" if watch.last_text else ""
            raise LinkError(f"arm refused by the vehicle for {svc.arm_timeout_s:g} s ([service] arm_timeout_s, "
                            f"{refusals} attempts, last {result_name(r)}){said}")
        if refusals == 1 or refusals % 10 == 0:
            s.say(f"arm: {result_name(r)} (attempt {refusals}); asking again every {ARM_RETRY_S:g} s for up to "
                  f"{svc.arm_timeout_s:g} s while the prearm checks settle")
        _keep_alive(s, watch, ARM_RETRY_S)


def _keep_alive(s: "Session", watch: EstimatorWatch, duration_s: float) -> None:
    """Receive for ``duration_s`` (wall), sending the proof of life about every 20 ms (PX4 wants it before
    OFFBOARD; ArduCopter ignores a setpoint outside its guided modes, and takes thrust 0 on the ground as idle)."""
    end = time.monotonic() + duration_s
    while True:
        left = end - time.monotonic()
        if left <= 0:
            return
        _receive(s, watch, min(0.02, left))
        if s.decoder.fresh(s.lockstep):
            s.take_state()
        s.send_neutral()
        s.watchdog.check()


def spool_up(s: "Session", duration_s: float) -> None:
    """After arming, before the mission clock starts: ``duration_s`` of the vehicle's time (at most 3 times that
    plus 2 s of wall time) of level setpoints at the present yaw with ``SPOOL_THRUST``, so that the motors are at
    full range when the mission's take-off asks for thrust (ArduCopter: 2 s of arming delay, then MOT_SPOOL_TIME;
    flown without it, the take-off reference climbed 2.5 m while the vehicle sat at full thrust on the ground, and
    the controller wound up to 280 N of demand)."""
    start_ms, end_wall = s.decoder.att_ms, time.monotonic() + 3.0 * duration_s + 2.0
    while (s.decoder.att_ms - start_ms) < duration_s * 1000.0 and time.monotonic() < end_wall:
        s.check_stop()
        _receive(s, None, 0.02)
        if s.decoder.fresh(s.lockstep):
            s.take_state()
        sp = s.encoder.neutral(max(s.decoder.att_ms, 0), s.decoder.yaw_paper_rad)
        s.send(dataclasses.replace(sp, thrust01=SPOOL_THRUST))
        s.watchdog.check()
