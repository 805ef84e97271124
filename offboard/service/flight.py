"""The flight loop: one controller step per fresh state message, from offboard entry to the end of the run.

Clocks: the reference clock is the vehicle's (``time_boot_ms`` since offboard entry: simbridge's scenario clock
starts there too); wall time only measures the loop (realtime factor, deadline misses, telemetry rate) and the
lockstep resend. A step is late (a deadline miss) when the state it acts on comes more than 1.5 expected periods
after the previous one: the longer of the configured period and the stream's own (the running mean of its on-time
gaps, so an autopilot that streams at 200 Hz is not late at every step). The controller integrates the measured
interval between the states' vehicle times (``time_boot_ms``), so a skipped or late state never slows its clock: a
gap of up to 0.1 s is integrated as it is, a longer one (a stalled link) as one nominal step; a state with no newer
time than the last is not a fresh state and steps nothing.

Leaving offboard and re-entering it (issue 23: safe by construction). If the vehicle says it left offboard (a pilot,
a GCS, a failsafe, or a forged HEARTBEAT on an unsigned link: nothing tells them apart) the mission pauses and the
loop steps the controller on a reference that is the vehicle's own position at rest, recording nothing. Those
setpoints only brake: an autopilot out of offboard ignores them, and a vehicle that is in offboard (it re-entered
before two HEARTBEATs say so, or a forged HEARTBEAT said it left) is held. (Two we tried and measured: the neutral
hover setpoint let a vehicle under a forged "hold" sink 2.5 m to the ground in the 5 s before its own HEARTBEATs
were believed again; a fixed hold point wound the controller up against the autopilot's own hold, and the
re-entered vehicle, flown on it before the re-entry was seen, dived into the ground.) On re-entry the controller is
reset (its clock, the one its envelope decays on and the supervisor judges on, restarts there) and the reference
starts from the vehicle's own state: a smooth stop where it is, a hold
of ``[service] reentry_hold_s``, then a move within the mission's speed and acceleration limits to the mission's
state at the time it was left, and the rest of the mission from there (:meth:`MissionReference.rejoin`). Nothing is
restarted from the mission's absolute start and nothing skipped. The reference clock runs on (``t`` is the
vehicle's time since the first offboard entry, as simbridge's scenario clock and its ``--truth`` are); the run's
duration counts mission time, so it is extended by the time out of offboard and the re-join (``mission_delay_s``).

Follow guard (issue 23, :mod:`.following`): with ``[follow] enabled`` every step first asks whether the vehicle
still follows the attitudes (or rates) it is sent; if not, the encoder sends body rates from that step on, or the
vehicle is handed over as on a supervisor's hand-over.

What it flies is a mission (:mod:`offboard.mission`), started at offboard entry from the vehicle's state there: its
origin is where the vehicle is then (or the world's, for an absolute mission such as the paper's). The loop ends
at the run's duration, at the end of the mission, or at its land marker (``landing``: the runner then hands the
vehicle to the autopilot's LAND); live commands (:mod:`.commands`) are applied between steps.

Supervisor hook (issue 9): given a :class:`~offboard.supervisor.Supervisor`, the loop asks it about every step
before that step's setpoint is sent. On a hand-over the setpoint is not sent, ``handed_over`` holds the decision
(time, limit, reason) and the loop ends: the runner then asks the autopilot for its hold (or LAND) and records
``supervisor.report()``. Without one (the default) nothing changes.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import math

import numpy as np

from ..control.types import Controller, Reference
from ..mission import (BUILTIN_NAMES, Mission, MissionError, MissionReference, builtin_mission, mission_from_dict,
                       start_mission)
from ..recorder import FlightRecorder
from ..supervisor import Handover, Supervisor
from .commands import Command, CommandPlane
from .following import FollowGuard
from .link import LinkError
from .schema import (EnvelopeTopic, LinkTopic, NetworkTopic, SetpointTopic, TelemetrySnapshot, TuningTopic,
                     VehicleTopic)
from .session import Session
from .setpoints import OutputMode, WireSetpoint
from .telemetry import Telemetry

__all__ = ["FlightLoop", "FlightOutputs"]

MONITOR_EVERY_S = 5.0  # wall seconds between the loop's looks at its own rate and at what the link ignored
SKIPPED_WARN_FRACTION = 0.05  # more fresh states than this replaced unstepped: the loop cannot keep up
LOCKSTEP_RESEND_S = 0.5  # a lockstep sim that has not answered for this long lost our setpoint: send it again
LATE_FACTOR = 1.5  # a state later than this many expected periods after the previous one is a deadline miss
STREAM_PERIOD_GAIN = 0.02  # the running mean of the stream's on-time gaps (its period) follows them this fast
PROGRESS_EVERY = 5000  # steps between progress lines (5 s at 1 kHz)


@dataclass(frozen=True)
class FlightOutputs:
    """Where a flight reports: the recorder (every step), the live telemetry (None: no Zenoh) and the terminal's
    progress lines."""

    recorder: FlightRecorder
    telemetry: Telemetry | None = None
    progress: bool = False


class FlightLoop:
    """Flies ``ctrl`` on the session's vehicle for ``duration_s`` of reference time; records every step."""

    def __init__(self, session: Session, ctrl: Controller, mission: Mission, outputs: FlightOutputs, duration_s: float,
                 commands: CommandPlane | None = None, supervisor: Supervisor | None = None):
        self.session = session
        self.ctrl = ctrl
        self.mission = mission
        self.source: MissionReference | None = None  # built at offboard entry, from the vehicle's state there
        self.commands = commands
        self.landing = False  # the mission (or cmd/land) reached its land marker: hand over to the autopilot's LAND
        self.aborted = False  # cmd/abort: stop flying, hand the vehicle to the autopilot's hold
        self.end_reason = ""  # why the loop ended before the duration, if it did
        self.supervisor = supervisor  # judges every step before its setpoint is sent (None: no supervisor)
        self.handed_over: Handover | None = None  # the supervisor handed the vehicle over: stop, ask for hold
        self.recorder = outputs.recorder
        self.telemetry = outputs.telemetry
        self.duration_s = duration_s
        self.progress = outputs.progress
        svc = session.cfg.service
        self.telemetry_period_s = 1.0 / svc.telemetry_rate_hz
        period = session.period_s
        self.expected_period_s = period if session.lockstep else max(period, 1.0 / svc.state_rate_hz)
        self.ref = Reference()
        self.ref_ahead = Reference()  # the reference at the predicted state's time (latency compensation)
        self.latency = session.latency
        self._sensor_error = np.zeros(12)  # predicted - measured, as the recorder takes it out of the metrics
        self.t0_ms = 0  # the reference clock's zero (time_boot_ms of offboard entry)
        # the last step: its reference time (s), the controller's output and the setpoint sent for it
        self.t_s: float | None = None
        self.out = None
        self.sp: WireSetpoint | None = None
        self.prev_t_s: float | None = None  # for deadline accounting; None after a (re)start
        self.stream_period_s: float | None = None  # the running mean of the on-time gaps between states
        self.sent_wall_s = 0.0
        self.next_telemetry_s = 0.0
        self.wall_start_s: float | None = None
        self.wall_end_s: float | None = None
        self.resends = 0
        self.reentries = 0
        self.ctrl_t0_s = 0.0  # the reference time of the controller's last reset (its own clock starts there)
        self.mission_delay_s = 0.0  # how much later than planned the mission flies: time out of offboard + re-joins
        self.rejoins: list[dict] = []  # one per re-entry: when, from where, what the re-join was
        self.follow = FollowGuard(session.cfg.follow, session.encoder.mode)  # does the vehicle follow? (issue 23)
        self.deadline_misses = 0
        self._estimate_t: float | None = None  # the fast step: the new estimate's reference time (None: none came)
        self.rate_warnings = 0
        self._monitor_s = 0.0
        self._seen: dict = {}  # counters at the last look (the monitor reports what changed)

    @property
    def wall_s(self) -> float:
        """Wall time of the loop so far (to its end once it has ended); 0 before it started."""
        if self.wall_start_s is None:
            return 0.0
        end = self.wall_end_s if self.wall_end_s is not None else time.monotonic()
        return end - self.wall_start_s

    def run(self, t0_ms: int) -> None:
        """Fly until the duration is flown or the user asks to stop; LinkError if the vehicle is lost."""
        s = self.session
        self.t0_ms = t0_ms
        if not s.lockstep:  # the rate the vehicle really streams, measured in preflight (readiness.measure_rates)
            self.expected_period_s = max(s.period_s, 1.0 / s.state_rate_hz)
        self.wall_start_s = self.next_telemetry_s = time.monotonic()
        self._monitor_s = self.wall_start_s + MONITOR_EVERY_S
        self._seen = self._counts()
        self.source = self._start_mission(self.mission)
        s.decoder.stepped_ms = s.decoder.att_ms - 1  # step first on the state at offboard entry (lockstep waits)
        s.decoder.ticked_ms = s.decoder.tick_ms - 1
        s.decoder.skipped = 0  # (counted in flight only)
        self.latency.estimator.restart_stats()  # (the delay's mean and largest: the flight's)
        try:
            while not s.stop() and not self.aborted and self.handed_over is None:
                fresh = s.pump(0.05 if s.lockstep else 0.01)
                s.watchdog.check()
                s.check_in_flight()
                if time.monotonic() >= self._monitor_s:
                    self._monitor()
                if not fresh:
                    self._resend_if_stalled()
                    continue
                t = (s.decoder.clock_ms - self.t0_ms) / 1000.0
                if t - self.mission_delay_s > self.duration_s - 0.5 * s.period_s or self._mission_over(t):
                    break
                new = s.decoder.new_estimate
                ms = s.take_state()
                if s.fast_step:  # the estimate's own time, if one came; the step's is the clock's
                    self._estimate_t = (ms - self.t0_ms) / 1000.0 if new else None
                    ms = s.decoder.tick_ms
                self._step(ms, t)
                if not s.lockstep:  # (in lockstep the delay estimator never asks: no TIMESYNC, latency.py)
                    s.request_timesync()
                if self.commands is not None and not self.commands.queue.empty():
                    self.commands.poll(lambda cmd: self._apply(cmd, t))
                if s.watchdog.heartbeat_since_offboard_entry() and not s.offboard_now():
                    self._wait_reentry()
        finally:
            self.wall_end_s = time.monotonic()

    def _start_mission(self, mission: Mission) -> MissionReference:
        """The mission from the vehicle's state now (the reference clock's zero), within [limits]; a refusal here
        (the vehicle is not where the mission may start from) ends the flight, handing the vehicle back."""
        st = self.session.state
        try:
            source = start_mission(mission, self.session.cfg, 0.0, st.position_m, st.velocity_m_s,
                                   float(st.euler_rad[2]))
        except MissionError as exc:
            raise LinkError(f"{exc} (at offboard entry, from the vehicle's state there)") from exc
        if self.supervisor is not None:
            self.supervisor.start(source.plan.origin_m)
        return source

    def _mission_over(self, t: float) -> bool:
        """True at the mission's end or land marker (then ``landing``); cheap until the mission's end time."""
        if self.landing:
            return True
        if t < self.source.end_time_s:
            return False
        ph = self.source.phase(t)
        if ph.land:
            self.landing, self.end_reason = True, f"mission {self.mission.name or ''} reached land at t={t:.2f}s"
        elif ph.done:
            self.end_reason = f"mission {self.mission.name or ''} ended at t={t:.2f}s"
        return ph.done

    def _apply(self, cmd: Command, t: float) -> str | None:
        """A live command between two steps; None if accepted, else why not."""
        src = self.source
        if cmd.kind == "goto":
            verdict = src.goto(t, cmd.args["position_m"])
        elif cmd.kind == "hover":
            verdict = src.hover(t)
        elif cmd.kind == "mission":
            # a name is a built-in only: a path from the network must never make the service read a file
            name = cmd.args.get("name")
            if name is not None and name not in BUILTIN_NAMES:
                return f"no built-in mission {name!r}; built-ins: {', '.join(BUILTIN_NAMES)} (or send toml)"
            mission = builtin_mission(name) if name is not None else \
                mission_from_dict(_toml(cmd.args["toml"]), "cmd/mission")
            verdict = src.replace(t, mission)
        elif cmd.kind == "land":
            self.landing, self.end_reason = True, f"cmd/land at t={t:.2f}s"
            return None
        else:  # abort
            self.aborted, self.end_reason = True, f"cmd/abort at t={t:.2f}s"
            return None
        return None if verdict.accepted else verdict.reason

    def _step(self, ms: int, t: float) -> None:
        """One step on the state stamped ``ms`` (reference time ``t``). With latency compensation the controller is
        given the state predicted H ahead and the reference of t + H (:mod:`.latency`); what is recorded, judged
        and published stays the measured state against the reference of t."""
        s, ref, lat = self.session, self.ref, self.latency
        st = s.state
        h = lat.prepare(st, ms, time.monotonic(), s.decoder.pos_ms) if lat.enabled else 0.0
        self.source.sample(t, ref)
        t_c0 = time.perf_counter_ns()
        st_c, ref_c = st, ref
        if h > 0.0:
            st_c, ref_c = lat.state, self.source.sample(t + h, self.ref_ahead)
        out = self._control(t + h - self.ctrl_t0_s, st_c, ref_c)
        if self.supervisor is not None and self._handed_over(t, st, ref, out, t_c0):
            return
        if self.follow.active and self._not_followed(t, st, ref, out, t_c0):
            return
        sp = s.encoder.encode(ms, out, st_c)
        tuner = getattr(s.encoder, "tuner", None)  # (a stand-in encoder has none)
        if tuner is not None and tuner.floors_due:  # [tuning] auto raised the floors
            tuner.apply_floors(self.ctrl, s.cfg.envelope)
        s.send(sp)
        self.sent_wall_s = time.monotonic()
        lat.sent(self.sent_wall_s, out)
        step_ns = time.perf_counter_ns() - t_c0
        if self.prev_t_s is not None:
            gap = t - self.prev_t_s  # late against what the stream really gives (a 200 Hz estimate is not late)
            if gap > LATE_FACTOR * max(self.expected_period_s, self.stream_period_s or gap):
                self.deadline_misses += 1
            else:
                self.stream_period_s = gap if self.stream_period_s is None else \
                    (1.0 - STREAM_PERIOD_GAIN) * self.stream_period_s + STREAM_PERIOD_GAIN * gap
        self.prev_t_s = t
        self.recorder.add(t, st, ref, out, step_ns, None if h == 0.0 else self._ahead_error(st, st_c, ref, ref_c))
        self.t_s, self.out, self.sp = t, out, sp
        if self.telemetry is not None and self.sent_wall_s >= self.next_telemetry_s:
            self.next_telemetry_s = max(self.next_telemetry_s + self.telemetry_period_s, time.monotonic())
            self.telemetry.offer(self.snapshot())
        if self.progress and self.recorder.n % PROGRESS_EVERY == 0:
            print(f"[offboard] t={t:6.2f}s / {min(self.duration_s, self.source.end_time_s):.1f}s  "
                  f"wall={self.wall_s:5.1f}s", file=sys.stderr, flush=True)  # (the mission's end, if sooner)

    def _control(self, t_c: float, st, ref: Reference):
        """The controller's step at its time ``t_c`` on ``st``; at the fast step (lockstep, [estimator]
        fast_step_hz), a new estimate is taken first at its own time, and the step is on the state the front end
        predicts for ``t_c`` (as the offline loop does); before any good estimate, on ``st`` itself."""
        ctrl = self.ctrl
        if self.session.fast_step and hasattr(ctrl, "predict_step"):
            if self._estimate_t is not None:
                ctrl.measure(self._estimate_t - self.ctrl_t0_s, st)
            out = ctrl.predict_step(t_c, ref)
            if out is not None:
                return out
        return ctrl.update(t_c, st, ref)

    def _ahead_error(self, st, ahead, ref: Reference, ref_ahead: Reference) -> np.ndarray:
        """What the recorder takes out of the controller's errors (its ``sensor_error``) so that the metrics are the
        measured state's against the reference of its own time: (predicted - reference ahead) - (measured -
        reference now) in position, predicted - measured in attitude."""
        e = self._sensor_error
        e[0:3] = (ahead.position_m - ref_ahead.position_m) - (st.position_m - ref.position_m)
        e[6:9] = ahead.euler_rad - st.euler_rad
        return e

    def _handed_over(self, t: float, st, ref: Reference, out, t_c0_ns: int) -> bool:
        """Ask the supervisor about this step; on a hand-over record the step (its setpoint is not sent), keep
        the decision in ``handed_over`` and say why the loop ends."""
        h = self.supervisor.step(t - self.ctrl_t0_s, st, ref, out)  # (on the controller's clock: its envelope's)
        if h is None:
            return False
        self.handed_over = h
        self.end_reason = f"supervisor hands the vehicle over at t={t:.2f}s ({h.kind}: {h.reason})"
        self.recorder.add(t, st, ref, out, time.perf_counter_ns() - t_c0_ns)
        return True

    def _not_followed(self, t: float, st, ref: Reference, out, t_c0_ns: int) -> bool:
        """The follow guard's look at this step (:mod:`.following`): on a fall-back to rates the encoder sends
        body rates from this step on; on a hand-over the step is recorded, its setpoint not sent, and the loop
        ends (True)."""
        action = self.follow.step(t, st, out)
        if action is None:
            return False
        s = self.session
        if action == "rates":
            s.encoder.mode = OutputMode.RATES
            s.say(f"t={t:.3f}s: {self.follow.reason}; sending body rates from now on (they bypass the attitude "
                  "P gains), watched on the rate loop's response")
            return False
        self.handed_over = Handover(t, "not_following", self.follow.reason)
        self.end_reason = f"the vehicle is handed over at t={t:.2f}s: {self.follow.reason}"
        s.say(self.end_reason)
        self.recorder.add(t, st, ref, out, time.perf_counter_ns() - t_c0_ns)
        return True

    def _resend_if_stalled(self) -> None:
        """A lost datagram would stall a lockstep sim: send the last setpoint again."""
        s = self.session
        if s.lockstep and self.sp is not None and time.monotonic() - self.sent_wall_s > LOCKSTEP_RESEND_S:
            s.link.send(self.sp)  # not counted in setpoints_sent: the same setpoint, again
            self.sent_wall_s = time.monotonic()
            self.resends += 1

    def _wait_reentry(self) -> None:
        """The vehicle left offboard: stop flying the mission, hold where the vehicle is (:meth:`_hold_step`), and
        when it enters offboard again reset the controller and re-join the mission (:meth:`_rejoin`)."""
        s = self.session
        info, timeout_s = s.info, s.cfg.service.reentry_timeout_s
        t_left = self.t_s if self.t_s is not None else 0.0  # the last step flown in offboard
        resume = self.source.plan
        s.say(f"vehicle {info.sysid} left offboard (now {s.dialect.mode_name(info.said_custom_mode)}) at "
              f"t={t_left:.2f}s: mission paused, "
              f"holding where the vehicle is; waiting up to {timeout_s:g} s for it to re-enter offboard")
        self.reentries += 1
        deadline = time.monotonic() + timeout_s
        while not s.offboard_now():
            if time.monotonic() > deadline:
                raise LinkError(f"vehicle {info.sysid} stayed out of offboard (mode {s.mode_name()}) for "
                                f"{timeout_s:g} s; stopping")
            s.check_stop()
            if s.pump(0.05 if s.lockstep else 0.01):
                self._hold_step(s.take_state())
            elif self.sp is not None and time.monotonic() - self.sent_wall_s > \
                    (LOCKSTEP_RESEND_S if s.lockstep else 0.05):
                s.link.send(self.sp)  # the proof of life when no state came (a lockstep sim: the stall resend)
                self.sent_wall_s = time.monotonic()
            s.watchdog.check()
            s.check_in_flight()
        s.watchdog.entered_offboard()
        self._rejoin(resume, t_left)

    def _hold_step(self, ms: int) -> None:
        """One step out of offboard, recorded nowhere: the controller with the reference where the vehicle is now,
        at rest (so it has no position error to wind up on while an autopilot flies, and only brakes: what a
        vehicle that re-entered, or never left, may be given at any moment)."""
        s, ref = self.session, self.ref
        st = s.state
        t = (ms - self.t0_ms) / 1000.0
        ref.position_m[:] = st.position_m
        ref.velocity_m_s[:] = 0.0
        ref.acceleration_m_s2[:] = 0.0
        ref.yaw_rad, ref.yaw_rate_rad_s = float(st.euler_rad[2]), 0.0
        out = self.ctrl.update(t - self.ctrl_t0_s, st, ref)
        self.sp = s.encoder.encode(ms, out, st)
        s.send(self.sp)
        self.sent_wall_s = time.monotonic()

    def _rejoin(self, resume, t_left: float) -> None:
        """Offboard re-entered: a reset controller on a reference that starts from the vehicle's state, stops it,
        holds, and re-joins ``resume`` where it was left at ``t_left`` (:meth:`MissionReference.rejoin`)."""
        s = self.session
        st = s.state
        t_re = (s.decoder.att_ms - self.t0_ms) / 1000.0
        hold_s = s.cfg.service.reentry_hold_s
        busy_s = time.monotonic()
        verdict = self.source.rejoin(t_re, resume, t_left, st.position_m, st.velocity_m_s, float(st.euler_rad[2]),
                                     hold_s)
        s.watchdog.excuse(busy_s)  # (planning and checking the re-join read nothing: not the vehicle's silence)
        plan = self.source.plan
        late = plan.delay_s - resume.delay_s if verdict.accepted else math.inf  # (time out of offboard included)
        if verdict.accepted:
            self.mission_delay_s += late
        self.rejoins.append({"left_s": t_left, "reentered_s": t_re, "accepted": verdict.accepted,
                             "reason": verdict.reason, "mission_delay_s": late if verdict.accepted else None,
                             "position_m": [float(c) for c in st.position_m],
                             "speed_m_s": float(np.linalg.norm(st.velocity_m_s))})
        s.say(f"vehicle {s.info.sysid} re-entered offboard at t={t_re:.2f}s: controller reset; the reference stops "
              f"where the vehicle is, holds {hold_s:g} s, then re-joins the mission where it was left (t="
              f"{t_left:.2f}s): {verdict.reason}" + (f"; the mission now runs {self.mission_delay_s:.2f} s late"
                                                     if verdict.accepted else ""))
        self.ctrl.reset()
        self.follow.reset()
        self.ctrl_t0_s = t_re
        self.latency.reset()
        if self.supervisor is not None:
            self.supervisor.start(plan.origin_m)
        self.prev_t_s = None
        s.decoder.stepped_ms = s.decoder.att_ms - 1

    def _counts(self) -> dict:
        s = self.session
        c = s.link.counters
        return {"steps": self.recorder.n, "skipped": s.decoder.skipped, "rejected": s.decoder.rejected,
                "foreign": c["foreign_datagrams"], "senders": c["foreign_addresses"],
                "junk": c["junk_datagrams"] + c["bad_frames"] + c["truncated_datagrams"] + c["unknown_messages"]
                + c["other_ids"] + s.link.unsigned_rejected}

    def _monitor(self) -> None:
        """Every MONITOR_EVERY_S: say if the loop fell behind the vehicle's states (it acts on the newest, so it
        skips the others) and what the link refused or ignored meanwhile; one line each at most."""
        s, now = self.session, time.monotonic()
        seen, self._seen = self._seen, self._counts()
        d = {k: self._seen[k] - seen[k] for k in seen}
        window = MONITOR_EVERY_S + max(0.0, now - self._monitor_s)
        self._monitor_s = now + MONITOR_EVERY_S
        offered = d["steps"] + d["skipped"]
        if offered and d["skipped"] > SKIPPED_WARN_FRACTION * offered:
            self.rate_warnings += 1
            s.say(f"the loop cannot keep up with the vehicle's states: stepped {d['steps']} of {offered} in the "
                  f"last {window:.0f} s ({d['steps'] / window:.0f} Hz), each time on the newest")
        if d["foreign"]:
            s.say(f"ignored {d['foreign']} datagrams from other addresses than the vehicle's in the last "
                  f"{window:.0f} s ({self._seen['senders']} senders so far)")
        if d["junk"] or d["rejected"]:
            s.say(f"refused from the vehicle's address in the last {window:.0f} s: {d['junk']} bad, unsigned or "
                  f"foreign-id messages, {d['rejected']} implausible states "
                  f"({', '.join(f'{k}: {v}' for k, v in s.decoder.check.rejected.items()) or 'none'} so far)")

    def snapshot(self) -> TelemetrySnapshot | None:
        """The last step as the Zenoh topics show it; None before the first step."""
        if self.sp is None:
            return None
        s, t, out, sp = self.session, self.t_s, self.out, self.sp
        ins = self.ctrl.internals()
        q, rates = s.encoder.attitude_views(sp, out, s.state)
        return TelemetrySnapshot(
            time_s=t, sysid=s.info.sysid,
            telemetry=VehicleTopic.of(t, s.mode_name(), s.info.armed, s.state, self.ref, ins),
            envelope=EnvelopeTopic.of(t, ins),
            ssnn_position=NetworkTopic.of(ins, 0), ssnn_attitude=NetworkTopic.of(ins, 1),
            setpoint=SetpointTopic.of(t, sp, out, q, rates), link=self._link_topic(t),
            tuning=TuningTopic.of(t, getattr(s.encoder, "tuner", None)))

    def _link_topic(self, t: float) -> LinkTopic:
        lat = self.latency
        est = lat.estimator
        return LinkTopic.of(t, lat.mode_name, est.delay_s, est.rtt_s, lat.horizon_s, est.timesync_answers)


def _toml(text: str) -> dict:
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"mission is not valid TOML: {exc}") from None
