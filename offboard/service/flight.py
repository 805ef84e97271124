"""The flight loop: one controller step per fresh state message, from offboard entry to the end of the run.

Clocks: the reference clock is the vehicle's (``time_boot_ms`` since offboard entry: simbridge's scenario clock
starts there too); wall time only measures the loop (realtime factor, deadline misses, telemetry rate) and the
lockstep resend. A step is late (a deadline miss) when the state it acts on comes more than 1.5 expected periods
after the previous one. If the vehicle leaves offboard (a pilot, a GCS, a failsafe) the loop stops flying, keeps
the proof of life going, and on re-entry restarts the reference clock with a reset controller.
"""

from __future__ import annotations

import sys
import time

from ..control.types import Controller, Reference
from ..model.scenario import ReferenceSource
from ..recorder import FlightRecorder
from .link import LinkError
from .schema import EnvelopeTopic, NetworkTopic, SetpointTopic, TelemetrySnapshot, VehicleTopic
from .session import Session
from .setpoints import WireSetpoint
from .telemetry import Telemetry

__all__ = ["FlightLoop"]

LOCKSTEP_RESEND_S = 0.5  # a lockstep sim that has not answered for this long lost our setpoint: send it again
LATE_FACTOR = 1.5  # a state later than this many expected periods after the previous one is a deadline miss
PROGRESS_EVERY = 5000  # steps between progress lines (5 s at 1 kHz)


class FlightLoop:
    """Flies ``ctrl`` on the session's vehicle for ``duration_s`` of reference time; records every step."""

    def __init__(self, session: Session, ctrl: Controller, source: ReferenceSource, recorder: FlightRecorder,
                 telemetry: Telemetry | None, duration_s: float, progress: bool):
        self.session = session
        self.ctrl = ctrl
        self.source = source
        self.recorder = recorder
        self.telemetry = telemetry
        self.duration_s = duration_s
        self.progress = progress
        svc = session.cfg.service
        self.telemetry_period_s = 1.0 / svc.telemetry_rate_hz
        period = session.period_s
        self.expected_period_s = period if session.lockstep else max(period, 1.0 / svc.state_rate_hz)
        self.ref = Reference()
        self.t0_ms = 0  # the reference clock's zero (time_boot_ms of offboard entry)
        # the last step: its reference time (s), the controller's output and the setpoint sent for it
        self.t_s: float | None = None
        self.out = None
        self.sp: WireSetpoint | None = None
        self.prev_t_s: float | None = None  # for deadline accounting; None after a (re)start
        self.sent_wall_s = 0.0
        self.next_telemetry_s = 0.0
        self.wall_start_s: float | None = None
        self.wall_end_s: float | None = None
        self.resends = 0
        self.reentries = 0
        self.deadline_misses = 0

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
        self.wall_start_s = self.next_telemetry_s = time.monotonic()
        s.decoder.stepped_ms = s.decoder.att_ms - 1  # step first on the state at offboard entry (lockstep waits)
        try:
            while not s.stop():
                fresh = s.pump(0.05 if s.lockstep else 0.01)
                s.watchdog.check()
                if not fresh:
                    self._resend_if_stalled()
                    continue
                t = (s.decoder.att_ms - self.t0_ms) / 1000.0
                if t > self.duration_s - 0.5 * s.period_s:
                    break
                self._step(s.take_state(), t)
                if s.watchdog.heartbeat_since_offboard_entry() and not s.in_offboard():
                    self._wait_reentry()
        finally:
            self.wall_end_s = time.monotonic()

    def _step(self, ms: int, t: float) -> None:
        s, ref = self.session, self.ref
        st = s.state
        self.source.sample(t, ref)
        t_c0 = time.perf_counter_ns()
        out = self.ctrl.update(t, st, ref)
        sp = s.encoder.encode(ms, out, st)
        s.send(sp)
        self.sent_wall_s = time.monotonic()
        step_ns = time.perf_counter_ns() - t_c0
        if self.prev_t_s is not None and t - self.prev_t_s > LATE_FACTOR * self.expected_period_s:
            self.deadline_misses += 1
        self.prev_t_s = t
        self.recorder.add(t, st, ref, out, step_ns)
        self.t_s, self.out, self.sp = t, out, sp
        if self.telemetry is not None and self.sent_wall_s >= self.next_telemetry_s:
            self.next_telemetry_s = max(self.next_telemetry_s + self.telemetry_period_s, time.monotonic())
            self.telemetry.offer(self.snapshot())
        if self.progress and self.recorder.n % PROGRESS_EVERY == 0:
            print(f"[offboard] t={t:6.2f}s / {self.duration_s:g}s  wall={self.wall_s:5.1f}s", file=sys.stderr,
                  flush=True)

    def _resend_if_stalled(self) -> None:
        """A lost datagram would stall a lockstep sim: send the last setpoint again."""
        s = self.session
        if s.lockstep and self.sp is not None and time.monotonic() - self.sent_wall_s > LOCKSTEP_RESEND_S:
            s.link.send(self.sp)  # not counted in setpoints_sent: the same setpoint, again
            self.sent_wall_s = time.monotonic()
            self.resends += 1

    def _wait_reentry(self) -> None:
        """The vehicle left offboard: stop flying, keep the proof of life going (hover thrust), and when it enters
        offboard again restart the reference clock with a reset controller."""
        s = self.session
        info, timeout_s = s.info, s.cfg.service.reentry_timeout_s
        s.say(f"vehicle {info.sysid} left offboard (now {s.mode_name()}): controller output stopped; waiting "
              f"up to {timeout_s:g} s for it to re-enter offboard")
        self.reentries += 1
        deadline = time.monotonic() + timeout_s
        while not s.in_offboard():
            if time.monotonic() > deadline:
                raise LinkError(f"vehicle {info.sysid} stayed out of offboard (mode {s.mode_name()}) for "
                                f"{timeout_s:g} s; stopping")
            s.check_stop()
            s.keep_alive(0.05, hover=True)
            s.watchdog.check()
        s.watchdog.entered_offboard()
        s.say(f"vehicle {info.sysid} re-entered offboard: controller reset, reference clock restarted")
        self.t0_ms = s.decoder.att_ms
        self.prev_t_s = None
        self.ctrl.reset()
        s.decoder.stepped_ms = s.decoder.att_ms - 1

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
            setpoint=SetpointTopic.of(t, sp, out, q, rates))
