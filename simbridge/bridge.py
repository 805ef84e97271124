"""The running vehicle: plant + autopilot shell + UDP link, in real time or in lockstep (docs/design.md §3).

* Real time (default): the plant steps at 1 kHz against the wall clock (``dt_s`` of the config); streams are
  scheduled on sim time, which tracks the wall clock. If the process falls more than ``MAX_CATCH_UP_STEPS``
  behind (a loaded machine, a suspended process) the clock is re-anchored and the overrun counted.
* Lockstep (``--lockstep``): time stands still until a valid setpoint (SET_ATTITUDE_TARGET or
  SET_ACTUATOR_CONTROL_TARGET) arrives, or a well-formed one addressed to the vehicle that its mode ignores
  (ArduCopter outside guided, counted ``setpoints_ignored_mode``: the clock is the simulator's); each one advances the sim one control period (``lockstep_period_s``,
  1 ms by default) and is answered at once by ATTITUDE then LOCAL_POSITION_NED with the new ``time_boot_ms``
  (= sim time). Other sim-time streams (ATTITUDE_QUATERNION, ATTITUDE_TARGET ...) keep their rates in sim
  time. HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE and SYSTEM_TIME run on the wall clock, so a client can find
  and arm a vehicle whose clock is not moving.
* After a hand-over (issue 21: the vehicle leaves offboard control while armed, for the autopilot's hold or LAND),
  the lockstep clock stands still while nobody steps it; once the stepping client has stopped (a stop is asked for:
  the service's ``--sim`` ends its vehicle with SIGTERM, a test with SIGINT) simbridge first advances its own clock,
  flying that behaviour, for
  ``after_handover_s`` of sim time or until landed and disarmed (:mod:`.ending` says where it ended; ``--ending``).
  In real time the hold is flown on the wall clock as ever, and the same window is watched.
"""

from __future__ import annotations

import json
import signal
import sys
import time

import numpy as np

from offboard.config import load_config
from offboard.mavlink.protocol import M
from offboard.model import plant_fold
from offboard.model.noise import StateSchedule
from offboard.model.plant import QuadrotorPlant

from .autopilot import Autopilot, make_autopilot
from .autopilot.behaviours import Behaviour
from .autopilot.messages import STREAM_NAMES
from .ending import HoldWatch
from . import inner_loop
from .faults import FaultInjector
from .fold import LockstepFold
from .link import LinkSigning, UdpLink
from .options import STREAM_IDS, BridgeOptions
from .vehicle import SimVehicle

TRUTH_EVERY_STEPS = 10  # --truth: a row every 10 plant steps (100 Hz at the 1 ms step)

__all__ = ["SimBridge"]

MAX_CATCH_UP_STEPS = 200
LOCKSTEP_DATAGRAMS_PER_POLL = 1
LOCKSTEP_FRAME = (STREAM_IDS["ATTITUDE"], STREAM_IDS["LOCAL_POSITION_NED"])
WALL_CLOCK_STREAMS = (STREAM_IDS["HEARTBEAT"], STREAM_IDS["SYS_STATUS"], STREAM_IDS["EXTENDED_SYS_STATE"],
                      STREAM_IDS["SYSTEM_TIME"])
LOCKSTEP_EXCLUDED = LOCKSTEP_FRAME + WALL_CLOCK_STREAMS  # the sim-time schedule's part that lockstep sends itself
# after a lockstep hand-over, the self-clocked hold runs this many plant steps (50 ms) between looks at the socket
HOLD_CHUNK_STEPS = 50
OFFBOARD = Behaviour.OFFBOARD


class SimBridge:
    """``SimBridge(options).run()`` serves until stopped (signal, ``duration_s`` of sim time or ``timeout_s``)."""

    def __init__(self, options: BridgeOptions, cfg=None):
        self.options = options
        self.cfg = cfg if cfg is not None else load_config(options.config, options.overrides)
        x0 = None
        if options.initial_position_m is not None or options.initial_yaw_rad is not None:
            from offboard.model.scenario import initial_state

            x0 = initial_state(self.cfg.scenario)
            if options.initial_position_m is not None:
                x0[0:3] = options.initial_position_m
            if options.initial_yaw_rad is not None:
                x0[8] = options.initial_yaw_rad
        self.vehicle = SimVehicle(self.cfg, options.disturbance, x0, push=options.push)
        self._warm_up()
        self.faults = FaultInjector(options.loss, options.delay_ms, options.duplicate, options.seed)
        signing = LinkSigning(options.signing_key, options.signing_state_path) \
            if options.signing_key is not None else None
        self.link = UdpLink(options.bind, options.target, options.sysid, options.compid, signing, self.faults,
                            log=self.log, peers=options.peers)
        if options.lockstep:
            self.link.spin(options.lockstep_spin_s)
        self.autopilot: Autopilot = make_autopilot(self.vehicle, options, self.link.mav, log=self.log,
                                                   link_counters=self.link.counters)
        self.period_steps = max(1, int(round(options.lockstep_period_s / self.vehicle.dt_s)))
        # [noise] state_rate_hz > 0: in lockstep each setpoint buys the gap to the autopilot's next estimate (its
        # rate and jitter, offboard.model.noise.StateSchedule), as the offline loop flies it; else lockstep_period_s
        self.schedule = StateSchedule(self.cfg.noise, self.vehicle.dt_s) if self.cfg.noise.state_rate_hz > 0 \
            else None
        # --lockstep-fast-step: a setpoint buys period_steps, the estimate falls due on the schedule inside them
        self.fast_step = bool(options.lockstep_fast_step and self.schedule is not None)
        self._next_estimate_step = 0
        # a period's plant steps in one compiled call where the per-step round is idle (simbridge/fold.py)
        self._fold = LockstepFold(self, LOCKSTEP_EXCLUDED, TRUTH_EVERY_STEPS) if options.lockstep else None
        self.truth = [] if options.truth_path is not None else None  # --truth rows (TRUTH_EVERY_STEPS)
        # the window after a hand-over (issue 21): off with after_handover_s = 0
        self.hold_watch = HoldWatch(options.after_handover_s, options.hover_radius_m, path=options.ending_path,
                                    log=self.log) if options.after_handover_s > 0 else None
        self._behaviour = self.autopilot.behaviour  # the last behaviour a step saw (a change may be a hand-over)
        self._stop_after_hold = False
        self.running = False
        self.overruns = 0
        self.wall_started = None
        self.cpu_started = None  # process CPU time when serving began (the stats report the CPU spent serving)
        self._last_sig_report = -1e9
        self.handler_errors = 0
        self.stats_error: str | None = None

    # ---------------------------------------------------------------------------------------------------- basics
    def _warm_up(self) -> None:
        """Compile the plant's and the inner loop's kernels (or load them from numba's cache) on scratch copies,
        before the socket opens: a compile at the first setpoint would stall a lockstep client past its state
        timeout."""
        v = self.vehicle
        scratch = QuadrotorPlant(v.params, v.x, v.dt_s)
        scratch.step(0.0, np.zeros(3))
        plant_fold.warm_up(scratch)
        inner_loop.warm_up()

    def log(self, text: str) -> None:
        print(f"simbridge[{self.options.personality}] t={self.vehicle.t_s if hasattr(self, 'vehicle') else 0:.3f}: "
              f"{text}", file=sys.stderr, flush=True)

    @property
    def address(self) -> tuple[str, int]:
        return self.link.local_address

    def stop(self, *_args) -> None:
        """SIGTERM / SIGINT. In lockstep, a hold window still open is flown to its end first (bounded: at most
        ``after_handover_s`` of sim time); a second signal stops at once."""
        w = self.hold_watch
        if self.options.lockstep and w is not None and w.active and not self._stop_after_hold:
            self._stop_after_hold = True
            return
        self.running = False

    def flush(self) -> None:
        ap = self.autopilot
        while ap.outbox:
            box, ap.outbox = ap.outbox, []
            self.link.send_many(box)

    def counters(self) -> dict:
        c = dict(self.autopilot.counters)
        c.update(self.link.counters)
        c.update({f"fault_{k}": v for k, v in self.faults.counts.items()})
        c["signature_rejected_by_msg_id"] = {str(k): v for k, v in self.link.rejected_by_id.items()}
        c["overruns"] = self.overruns
        c["handler_errors"] = self.handler_errors
        c["peers"] = len(self.link.peers)
        c["sim_time_s"] = self.vehicle.t_s
        c["scenario_started_at_s"] = self.vehicle.disturbance.started_at_s
        c["mode"] = self.autopilot.mode_name()
        c["armed"] = self.autopilot.armed
        c["wall_time_s"] = None if self.wall_started is None else time.monotonic() - self.wall_started
        c["cpu_time_s"] = None if self.cpu_started is None else time.process_time() - self.cpu_started
        return c

    def handle_messages(self, msgs) -> int:
        """Dispatch decoded messages; returns how many valid setpoints were among them."""
        ticks = 0
        o, ap = self.options, self.autopilot
        for m in msgs:
            if o.verbose and m.get_type() not in ("SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET"):
                self.log(f"rx {m.get_type()} from {m.get_srcSystem()}/{m.get_srcComponent()}: {m.to_dict()}")
            try:
                valid = ap.handle(m)
            except Exception as exc:  # a bug, not the sender's right: count it, say it, keep flying
                self.handler_errors += 1
                ap.warn_limited("handler_error", f"internal: {m.get_type()} not handled: "
                                                 f"{type(exc).__name__}: {exc}", statustext=False)
                valid = False
            if ap.behaviour is not self._behaviour:  # a mode command (the clock may stand still: no step sees it)
                self._behaviour_changed(self.vehicle.on_ground())
            if valid:
                ticks += 1
                if o.lockstep:
                    self.lockstep_period()
            if ap.outbox:
                self.flush()
        if self.link.new_rejections and self.link.take_new_rejections():
            self.autopilot.counters["signature_rejected"] = self.link.counters["signature_rejected"]
            self.autopilot.warn_limited("signature", f"signing: {self.link.counters['signature_rejected']} "
                                                     f"unsigned/badly signed commands or setpoints ignored")
            self.flush()
        return ticks

    def step(self, exclude=()) -> None:
        """One plant step with the autopilot in the loop, then the sim-time streams that fall due."""
        ap = self.autopilot
        on_ground = ap.tick()
        f, tau = ap.actuation(on_ground)
        vehicle = self.vehicle
        vehicle.step(f, tau)
        if self.truth is not None and vehicle.steps % TRUTH_EVERY_STEPS == 0:
            self._record_truth()
        if ap.behaviour is not self._behaviour:
            self._behaviour_changed(on_ground)
        w = self.hold_watch
        if w is not None and w.active:
            w.observe(vehicle.t_s, vehicle.x)
            if w.due(vehicle.t_s, ap.armed, vehicle.on_ground()):
                self._end_hold()
        due = ap.due_streams(vehicle.steps, exclude)
        if due:
            ap.outbox.extend(due)

    def _behaviour_changed(self, on_ground: bool) -> None:
        """A hand-over opens the hold window: offboard control left while armed and airborne."""
        ap, v, w = self.autopilot, self.vehicle, self.hold_watch
        was, self._behaviour = self._behaviour, ap.behaviour
        if w is None:
            return
        if was is OFFBOARD and ap.armed and not on_ground:
            w.start(v.t_s, v.scenario_time_s, v.x, ap.mode_name(), v.tilt_rad())
        elif ap.behaviour is OFFBOARD and w.active:
            self._end_hold(retaken=True)

    def _end_hold(self, complete: bool = True, retaken: bool = False) -> None:
        v, ap = self.vehicle, self.autopilot
        self.hold_watch.finish(v.t_s, v.x, ap.armed, v.on_ground(), complete=complete, retaken=retaken)
        err = self.hold_watch.write() if self.hold_watch.result is not None else None
        if err is not None:
            self.stats_error = err
            self.log(err)

    def _record_truth(self) -> None:
        """--truth: the true position and the estimate streamed for it (paper frame), on the scenario clock (the
        service's reference clock: both start at offboard entry), so a flight is judged on where the vehicle was."""
        v = self.vehicle
        t = v.scenario_time_s
        if t is not None:
            x, est = v.x, v.sensed()
            self.truth.append((t, x[0], x[1], x[2], est[0], est[1], est[2]))

    def _write_truth(self) -> None:
        path = self.options.truth_path
        try:
            rows = np.array(self.truth, dtype=float).reshape(-1, 7)
            np.savetxt(path, rows, delimiter=",", fmt="%.6f", header="t_s,x_m,y_m,z_m,est_x_m,est_y_m,est_z_m",
                       comments="")
        except OSError as exc:
            self.stats_error = f"cannot write --truth {path}: {exc.strerror or exc}"
            self.log(self.stats_error)

    def lockstep_period(self) -> None:
        """The period a lockstep setpoint buys (``period_steps`` plant steps, or the [noise] schedule's next gap),
        then its answer: what the steps
        queued, then ATTITUDE and LOCAL_POSITION_NED, packed from their fields alone, in one datagram."""
        if self.fast_step:
            self._lockstep_fast_period()
            return
        step, fold = self.step, self._fold.run
        n = self.period_steps if self.schedule is None else self.schedule.next_gap_steps()
        while n > 0:  # (bounded: each round takes at least one step)
            n -= fold(n)
            if n > 0:
                step(LOCKSTEP_EXCLUDED)
                n -= 1
        ap = self.autopilot
        box = ap.outbox
        if box:
            ap.outbox = []
        attitude, position = ap.fields_state()
        self.link.send_state(box, attitude, position)
        if ap.outbox:
            self.flush()

    def _lockstep_fast_period(self) -> None:
        """--lockstep-fast-step: ``period_steps`` plant steps; an estimate that falls due after one of them (the
        schedule's gaps, as offline) is taken there, stamped with its time; the answer is SYSTEM_TIME (the clock: a
        controller step is due) and, if an estimate fell due, that estimate's ATTITUDE and LOCAL_POSITION_NED (the
        newest, if the stream is faster than the step)."""
        step, v, ap = self.step, self.vehicle, self.autopilot
        estimate = None
        for _ in range(self.period_steps):
            step(LOCKSTEP_EXCLUDED)
            if v.steps >= self._next_estimate_step:
                estimate = ap.fields_state()
                self._next_estimate_step = v.steps + self.schedule.next_gap_steps()
        box = ap.outbox
        ap.outbox = []
        box.append(ap.build("SYSTEM_TIME"))
        if estimate is None:
            self.link.send_many(box)
        else:
            self.link.send_state(box, *estimate)
        if ap.outbox:
            self.flush()

    def _flying_hold(self) -> bool:
        """The window after a hand-over is open (in lockstep, simbridge's own clock flies it when nobody steps it)."""
        w = self.hold_watch
        return w is not None and w.active

    def _fly_hold(self) -> None:
        """One chunk of the self-clocked hold: HOLD_CHUNK_STEPS plant steps with every sim-time stream at its
        rate, as in real time."""
        step = self.step
        for _ in range(HOLD_CHUNK_STEPS):
            step()
            if not self._flying_hold() or self._done():
                break
        self.flush()

    def _done(self) -> bool:
        o = self.options
        if o.duration_s is not None and self.vehicle.t_s >= o.duration_s - 1e-9:
            return True
        if o.timeout_s is not None and time.monotonic() - self.wall_started >= o.timeout_s:
            return True
        return False

    # ------------------------------------------------------------------------------------------------------ loops
    def run(self, install_signal_handlers: bool = False) -> dict:
        if install_signal_handlers:
            signal.signal(signal.SIGTERM, self.stop)
            signal.signal(signal.SIGINT, self.stop)
        self.running = True
        self.wall_started = time.monotonic()
        self.cpu_started = time.process_time()
        self.log(f"listening on {self.address[0]}:{self.address[1]}, sending to {self.link.peer[0]}:"
                 f"{self.link.peer[1]}, {'lockstep' if self.options.lockstep else 'real time'}, sysid "
                 f"{self.options.sysid}, disturbance "
                 f"{self.cfg.disturbance.kind if self.vehicle.disturbance.enabled else 'off'}"
                 f"{', sensor noise' if self.vehicle.noise is not None else ''}"
                 f"{', signing' if self.link.signing else ''}")
        try:
            self.autopilot.send(self.autopilot.heartbeat())  # announce at boot, not 1 s later
            self.flush()
            if self.options.lockstep:
                self._run_lockstep()
            else:
                self._run_realtime()
        finally:
            self.flush()
            self.link.save_signing_state(force=True)
            stats = self.counters()
            if self.options.verbose:
                self.log("stats " + json.dumps(stats))
            else:
                rejected = sum(v for k, v in stats.items() if k.startswith("setpoints_rejected"))
                self.log(f"stopped at t={stats.get('sim_time_s', 0.0):.3f}s: {stats.get('setpoints_accepted', 0)} "
                         f"setpoints accepted, {rejected} rejected, {stats.get('signature_rejected', 0)} bad "
                         f"signatures, {stats.get('bad_datagrams', 0)} bad datagrams (--verbose or --stats FILE "
                         "for every counter)")
            w = self.hold_watch
            if w is not None and w.active:
                self._end_hold(complete=False)
            if self.truth is not None:
                self._write_truth()
            if self.options.stats_path is not None:
                try:
                    self.options.stats_path.write_text(json.dumps(stats, indent=1))
                except OSError as exc:
                    self.stats_error = f"cannot write --stats {self.options.stats_path}: {exc.strerror or exc}"
                    self.log(self.stats_error)
            self.link.close()
        return stats

    def _run_realtime(self) -> None:
        dt = self.vehicle.dt_s
        anchor_wall = time.monotonic()
        anchor_step = self.vehicle.steps
        while self.running and not self._done():
            now = time.monotonic()
            behind = int((now - anchor_wall) / dt) - (self.vehicle.steps - anchor_step)
            if behind > MAX_CATCH_UP_STEPS:
                self.overruns += 1
                anchor_wall = now - MAX_CATCH_UP_STEPS * dt
                anchor_step = self.vehicle.steps
                behind = MAX_CATCH_UP_STEPS
            for _ in range(max(0, behind)):
                self.step()
            self.flush()
            next_due = anchor_wall + (self.vehicle.steps - anchor_step + 1) * dt
            self.handle_messages(self.link.poll(next_due - time.monotonic()))
            self.link.save_signing_state()

    def _run_lockstep(self) -> None:
        ap = self.autopilot
        link = self.link
        monotonic = time.monotonic
        next_wall = {mid: monotonic() for mid in WALL_CLOCK_STREAMS}
        dt = self.vehicle.dt_s
        # the wall-clock streams that are on, (id, interval in steps), and the earliest time one falls due: worked out
        # again when the stream table changes (its streams_version moves on) or one of them is sent
        version, wall, earliest = None, (), 0.0
        # the signing state exists from the link's construction or never (UdpLink.__init__)
        save = link.save_signing_state if link.signing_state is not None else None
        handle, poll = self.handle_messages, link.poll
        while self.running and not self._done():
            if self._stop_after_hold and not self._flying_hold():
                break
            now = monotonic()
            if ap.streams_version != version:
                version = ap.streams_version
                intervals = ap.interval_steps
                wall = tuple((mid, intervals[mid]) for mid in WALL_CLOCK_STREAMS if intervals.get(mid, 0))
                earliest = min((next_wall[mid] for mid, _ in wall), default=float("inf"))
            if now >= earliest:
                for mid, n in wall:
                    if now >= next_wall[mid]:
                        ap.send(ap.build(STREAM_NAMES[mid]))
                        next_wall[mid] = now + n * dt
                earliest = min((next_wall[mid] for mid, _ in wall), default=float("inf"))
            if ap.outbox:
                self.flush()
            due = now + 0.1
            if earliest < due:
                due = earliest
            # the client stopped with a hold window open: fly it out on our own clock (it stood still since the
            # hand-over, so this is the flight it would have been); before, a client that re-enters offboard after a
            # hold (a GCS's mode change) steps it as ever
            if self._stop_after_hold and self._flying_hold():
                self._fly_hold()
                due = now  # a look at the socket, no wait
            # one datagram per poll: each setpoint is answered before the next is read, as before, without the
            # syscall that asks whether another is queued
            handle(poll(max(0.0, due - monotonic()), LOCKSTEP_DATAGRAMS_PER_POLL))
            if save is not None:
                save()
