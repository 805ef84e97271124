"""The runner: one service run from the command line to the run folder (docs/design.md §3, 6, 8).

Phases:
1. **connect**: (``--sim``: start the built-in vehicle,) listen on UDP, wait for an autopilot HEARTBEAT, pick the
   autopilot's dialect (PX4 / ArduPilot), open Zenoh.
2. **preflight** (the dialect's): streams, proof of life, arm, enter offboard, retrying with back-off on refusals.
3. **flight** (:class:`~.flight.FlightLoop`): one controller step per fresh state message; the reference clock
   starts when the vehicle enters offboard (as simbridge's scenario clock does); setpoints per ``--output``.
4. **exit**: on the end of the run, Ctrl-C, or a failure, if this service took the vehicle over: request hold
   (PX4 AUTO/LOITER, ArduPilot BRAKE or ``[service] ardupilot_hold``; LAND with ``--land``), disarm if on the
   ground (EXTENDED_SYS_STATE).
   Everything opened is closed in reverse order (an ExitStack), then the run folder is written once.

Exit codes: 0 flown to the end, 1 stopped early (Ctrl-C, or nothing flown), 2 could not fly (the vehicle was not
found, refused, or was lost: its HEARTBEAT or its state stream stopped for the configured timeouts, or it disarmed
or came down in flight without being told to). A lost vehicle's run is reported ``tracked: false`` with
``lost_at_s`` the last step flown, whatever its errors were until then.

Memory and disk are bounded over a flight of any length: the recorder streams controller.csv to the run
folder as it flies and keeps only running metrics (:mod:`offboard.metrics`), and the tlog is capped
(``[service] tlog_max_mb``, or none with ``--no-tlog``). summary.json reports the service's resident memory at
offboard entry and at the end (``rss_mb``).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from contextlib import ExitStack, contextmanager
from dataclasses import replace
from pathlib import Path

from ..config import Config, config_to_dict, load_config
from ..control.registry import make_controller, warm_up, with_fast_step
from ..mavlink.signing import key_file_warning, load_signing_key
from ..paths import new_run_dir
from ..mission import Mission, judged_by_mission, load_mission, start_mission
from ..model.noise import StateSchedule
from ..model.plant import PlantParams
from ..model.predict import ATTITUDE_INPUTS, TORQUE_INPUTS, StatePredictorKernel
from ..recorder import FlightRecorder, RunInfo
from ..supervisor import make_supervisor
from ..supervisor import warm_up as warm_up_supervisor
from ..runlog import format_table, write_run
from .dialects import dialect_for
from .flight import FlightLoop, FlightOutputs
from .latency import LatencyCompensator
from .link import LinkError, MavLink, VehicleLost
from .options import ServiceOptions
from .session import Console, Session, open_link
from .setpoints import OutputMode, SetpointEncoder
from .affinity import can_split, pin_lockstep
from .simproc import SimProcess, SimStartError

__all__ = ["run_service"]


class StopRequest:
    """Ctrl-C or SIGTERM: the first asks the run to leave offboard and keep its data, a second one aborts."""

    def __init__(self, console: Console):
        self.console = console
        self.requested = False

    def __call__(self) -> bool:
        return self.requested

    def _on_signal(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        self.console.say("Ctrl-C: leaving offboard (Ctrl-C again to abort)")

    @contextmanager
    def installed(self):
        old_int = signal.signal(signal.SIGINT, self._on_signal)
        old_term = signal.signal(signal.SIGTERM, self._on_signal)
        try:
            yield self
        finally:
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)


class ServiceRun:
    """Everything one run opens, and what it learnt; :meth:`execute` flies, :meth:`write_folder` reports."""

    def __init__(self, opts: ServiceOptions, cfg: Config, out_dir: Path):
        self.opts, self.cfg, self.out_dir = opts, cfg, out_dir
        self.period_s = 1.0 / opts.control_rate_hz if opts.control_rate_hz else cfg.scenario.dt_s
        # [estimator] fast_step_hz in lockstep on a [noise] stream: the controller steps on its own grid, a setpoint
        # buying one fast step, the estimate coming on its schedule (simbridge --lockstep-fast-step); real time
        # steps per state (no timer of its own)
        e, n = cfg.estimator, cfg.noise
        self.fast_step = bool(opts.lockstep and e.fast_step_hz > 0 and n.enabled and n.state_rate_hz > 0)
        self.exchange_s = 1.0 / e.fast_step_hz if self.fast_step else self.period_s  # what a setpoint buys
        self.duration_s = opts.duration_s if opts.duration_s is not None else cfg.scenario.duration_s
        self.console = Console(opts.quiet)
        self.mission_arg = opts.mission or cfg.scenario.mission
        self.stop = StopRequest(self.console)
        self.session: Session | None = None
        self.flight: FlightLoop | None = None
        self.lost = False  # the vehicle was lost in flight (VehicleLost)
        self.rss_mb: dict[str, float | None] = {"offboard_entry": None, "end": None}
        self.cpu_s: float | None = None  # this process's CPU time over the flight loop (all threads)
        self.lockstep_cpu: int | None = None  # --sim --lockstep with [service] lockstep_cpu = "shared": the CPU
        self.commands = None  # the Zenoh command plane, with --accept-commands
        self.mission_end_s = float("inf")  # when the mission ends (from its origin; inf: never)

    def execute(self) -> tuple[int, str, bool]:
        """Fly; (exit code, stop reason, completed). Whatever happens, everything opened is closed again."""
        with ExitStack() as stack:
            try:
                self._fly(stack)
                if self.stop():
                    return 1, "stopped by user", False
                if self.flight.handed_over is not None:  # the vehicle is the autopilot's again (hold), by design
                    return 1, self.flight.end_reason, False
                return 0, "", True
            except KeyboardInterrupt:
                return 1, "aborted by user", False
            except VehicleLost as exc:
                self.lost = True
                print(f"error: {exc}", file=sys.stderr)
                return 2, str(exc), False
            except (LinkError, SimStartError) as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2, str(exc), False
            except Exception as exc:  # anything unexpected: still hold, close and write the run folder; say what
                reason = f"internal error: {type(exc).__name__}: {exc}"
                print(f"error: {reason}", file=sys.stderr)
                return 2, reason, False

    def _prepare_controller(self):
        """The controller, compiled (or loaded from the kernel cache) before any vehicle is touched: a compile
        inside the flight would stall the loop past the state timeout. So are the other kernels a flight runs: the
        latency predictor's (real time with ``latency_compensation = "predict"``) and the supervisor's (if
        enabled)."""
        t0 = time.monotonic()
        self.console.say("preparing the controller kernels (compiled on the first run, then loaded from the "
                         "cache) ...")
        o, cfg = self.opts, self.cfg
        ctrl = make_controller(o.controller, cfg, self.period_s)
        if o.lockstep or cfg.estimator.fast_step_hz == 0:  # (real time: no own step grid; say so below)
            kind = TORQUE_INPUTS if o.output == "torque" else ATTITUDE_INPUTS
            ctrl = with_fast_step(ctrl, cfg, StatePredictorKernel(PlantParams.from_model(cfg.model), kind))
        elif cfg.estimator.fast_step_hz > 0:
            self.console.say("[estimator] fast_step_hz is flown in lockstep only: in real time the controller "
                             "steps on each state")
        warm_up(ctrl)
        latency = LatencyCompensator(cfg, OutputMode(o.output), o.lockstep)
        if latency.enabled:
            latency.warm_up()
        if cfg.supervisor.enabled:
            warm_up_supervisor(cfg, ctrl)
        self.console.say(f"controller {ctrl.name} ready in {time.monotonic() - t0:.1f} s")
        return ctrl

    def _fly(self, stack: ExitStack) -> None:
        stack.enter_context(self.stop.installed())
        mission = self._prepare_mission()
        o, cfg, say = self.opts, self.cfg, self.console.say  # (cfg: judged by the mission's tolerance, if it sets one)
        # listen first (what a vehicle sends meanwhile waits in the socket), then start the built-in vehicle, and
        # prepare the controller while it boots (the two start-ups overlap); the vehicle is only
        # touched once the controller is ready
        link = self._listen(stack)
        o = self.opts  # (the port may have moved)
        sim = None
        if o.sim:
            spin_us = cfg.service.lockstep_spin_us if cfg.service.lockstep_cpu == "split" and can_split() else 0.0
            sim = SimProcess.for_service(o, self.exchange_s, ending=self.out_dir / "ending.json",
                                         fast_step=self.fast_step, spin_us=spin_us)
            say("starting the built-in vehicle: " + sim.describe())
            stack.enter_context(sim)
        ctrl = self._prepare_controller()
        if sim is not None:  # its compile is no missing vehicle: the HEARTBEAT timeout starts once it is ready
            waited = sim.wait_ready(cfg.service.sim_start_timeout_s, self.stop, say)
            if waited > 1.0:
                say(f"the built-in vehicle is ready (after {waited:.1f} s more of its start-up)")
        pinned = o.pinned_address or (sim.address if sim is not None else None)
        say(f"listening on udp {o.host}:{o.udp_port}; waiting for "
            + (f"the vehicle at {pinned[0]}:{pinned[1]} to answer ..." if pinned else
               "the autopilot that answers (and for any other, to refuse a choice between two) ..."))
        info = link.wait_heartbeat(cfg.service.connect_timeout_s, o.sysid, stop=self.stop, address=pinned)
        dialect = dialect_for(info)
        say(f"found vehicle sysid {info.sysid} compid {info.compid}: {info.autopilot}, mode "
            f"{dialect.mode_name(info.custom_mode)}, {'armed' if info.armed else 'disarmed'}")
        dialect.refuse_armed(info)
        encoder = SetpointEncoder(OutputMode(o.output), cfg.model, cfg.setpoint, cfg.tuning)
        s = self.session = Session(link, dialect, cfg, encoder, self.console, self.stop, o.lockstep, self.exchange_s)
        s.use_fast_step(self.fast_step)
        if o.lockstep:  # the vehicle's clock moves by what our setpoints buy (plausibility: no state from the future)
            # (with a [noise] state rate, simbridge gives each setpoint the gap to its next estimate: up to this)
            bought = StateSchedule(cfg.noise, cfg.scenario.dt_s).longest_gap_s() if cfg.noise.state_rate_hz > 0 \
                and not self.fast_step else self.exchange_s
            s.decoder.check.pace(lambda: link.setpoints_framed, max(self.exchange_s, bought))
        telemetry = self._open_telemetry(stack, info.sysid) if not o.no_zenoh else None
        stack.callback(self._leave)
        # controller.csv at the stated rate of vehicle time (log_decimation plant steps: 100 Hz), not per loop step
        recorder = FlightRecorder(0, cfg.scenario.log_decimation, ctrl.internals,
                                  spool=self.out_dir / "controller.csv.part", cfg=cfg,
                                  log_period_s=cfg.scenario.log_decimation * cfg.scenario.dt_s)
        commands = self._open_commands(stack, telemetry) if o.accept_commands else None
        supervisor = make_supervisor(cfg, ctrl, output=OutputMode(o.output).value)
        self.flight = FlightLoop(s, ctrl, mission, FlightOutputs(recorder, telemetry, progress=not o.quiet),
                                 self.duration_s, commands=commands, supervisor=supervisor)
        t0_ms = dialect.preflight(s)
        s.watchdog.entered_offboard()
        self.rss_mb["offboard_entry"] = rss_mb()
        say(f"vehicle {info.sysid} armed and in {dialect.offboard_mode}; flying {self._flight_length()} with "
            f"{o.controller}, output {o.output}, mission {mission.name or self.mission_arg}")
        if sim is not None and o.lockstep and cfg.service.lockstep_cpu != "any":
            self.lockstep_cpu, said = pin_lockstep(stack, cfg.service.lockstep_cpu, sim.proc.pid, link.transport,
                                                   cfg.service.lockstep_spin_us)
            say(said)
        cpu0 = time.process_time()
        try:
            self.flight.run(t0_ms)
        finally:
            self.cpu_s = time.process_time() - cpu0
        last = self.flight.recorder.last_t_s
        say(f"flight loop ended at t={last if last is not None else 0.0:.2f}s")
        if self.flight.end_reason:
            say(self.flight.end_reason)
        if self.flight.landing:
            self._land()
        elif self.flight.handed_over is not None:
            say("handing the vehicle back to its autopilot (hold); the last setpoint sent was the step before")

    def _listen(self, stack: ExitStack) -> MavLink:
        """The link on ``--udp``'s port. With ``--sim`` and no ``--udp`` (``auto_port``), a taken default port
        (14550 is QGroundControl's too) is no reason to stop: both ends move to a free loopback port, and say so."""
        o = self.opts
        tlog = None if o.no_tlog else self.out_dir / "flight.tlog"
        try:
            return stack.enter_context(open_link(o.host, o.udp_port, o.key_file, tlog, self.cfg.service.tlog_max_mb))
        except LinkError as exc:
            if not (o.sim and o.auto_port) or isinstance(exc.__cause__, ValueError):  # (a bad key is no port's)
                raise
        link = stack.enter_context(open_link(o.host, 0, o.key_file, tlog, self.cfg.service.tlog_max_mb))
        port = link.transport.local_address[1]
        self.console.say(f"udp {o.host}:{o.udp_port} is taken (by a ground station such as QGroundControl, or "
                         f"another service): this service and the built-in vehicle use udp {o.host}:{port} instead")
        self.opts = replace(o, udp_port=port)
        return link

    def _flight_length(self) -> str:
        """How long the flight is to last, as said: the mission's own length when it ends first (a mission that
        lands at 12.7 s is not "60 s"), else the duration."""
        end = self.mission_end_s
        if end < self.duration_s:
            return f"{end:.1f} s (the mission's end; at most {self.duration_s:g} s)"
        return f"{self.duration_s:g} s"

    def _prepare_mission(self) -> Mission:
        """The mission, checked against the limits before any vehicle is touched (a clear refusal otherwise).
        A vehicle-relative mission is checked from its origin, where it starts."""
        try:
            mission = load_mission(self.mission_arg)
            self.cfg = judged_by_mission(self.cfg, mission)
            # (the vehicle's own start is checked at entry)
            self.mission_end_s = start_mission(mission, self.cfg, 0.0, (0.0, 0.0, 0.0)).end_time_s
        except ValueError as exc:  # ConfigError (the file), MissionError (the plan or the limits)
            raise LinkError(f"{exc} (before the flight: the vehicle was not touched)") from exc
        return mission

    def _open_commands(self, stack: ExitStack, telemetry):
        from .commands import CommandPlane

        if telemetry is None:
            raise LinkError("--accept-commands needs Zenoh (drop --no-zenoh)")
        plane = self.commands = CommandPlane(telemetry.session, telemetry.prefix, say=self.console.say)
        stack.callback(plane.close)
        self.console.say(f"zenoh: accepting commands under {telemetry.prefix}/cmd/ (goto, hover, mission, land, abort)")
        return plane

    def _land(self) -> None:
        """The mission's land marker: the autopilot's LAND, then wait for its disarm on the ground (bounded)."""
        s, svc = self.session, self.cfg.service
        r, asked = s.dialect.request_hold(s, land=True)
        s.say(f"mission: handing the vehicle to the autopilot, requested {asked}: result {r}")
        deadline = time.monotonic() + svc.land_timeout_s
        while s.info.armed and time.monotonic() < deadline:
            s.check_stop()
            s.keep_alive(0.05)  # the proof of life also moves a lockstep vehicle's clock
            s.watchdog.check()
        if s.info.armed:
            raise LinkError(f"vehicle {s.info.sysid} did not land and disarm within {svc.land_timeout_s:g} s "
                            "of LAND")
        s.say(f"vehicle {s.info.sysid} landed and disarmed")
        s.took_over = False  # nothing left to hand back

    def _open_telemetry(self, stack: ExitStack, sysid: int):
        from .telemetry import Telemetry, TelemetryError  # zenoh is imported only when it is used

        o, svc = self.opts, self.cfg.service
        try:
            tel = Telemetry(svc.zenoh_prefix, o.vehicle or f"vehicle{sysid}", o.zenoh_config,
                            config_to_dict(self.cfg), svc.telemetry_rate_hz)
        except TelemetryError as exc:
            raise LinkError(f"zenoh: {exc} (use --zenoh-config FILE or --no-zenoh)") from exc
        # the last step is published once more on close, so subscribers end on what summary.json reports
        stack.callback(lambda: tel.close(self.flight.snapshot() if self.flight is not None else None))
        tel.start()
        self.console.say(f"zenoh: publishing under {tel.prefix}/ ({tel.describe()})")
        return tel

    def _leave(self) -> None:
        """Hand the vehicle back; best effort, never raises. Never touches a vehicle this service did not take."""
        s = self.session
        if s is None or not s.took_over:
            return
        try:
            s.dialect.leave(s, self.opts.land_on_exit)
        except (OSError, LinkError) as exc:
            s.say(f"could not leave offboard cleanly: {exc}")

    @property
    def flight_recorded(self) -> int:
        """The steps recorded (0: nothing was flown)."""
        return 0 if self.flight is None else self.flight.recorder.n

    def write_folder(self, code: int, reason: str, completed: bool) -> int:
        """Write the run folder if anything was flown; returns the exit code (1 if nothing was)."""
        f = self.flight
        self.rss_mb["end"] = rss_mb()
        if f is None or f.recorder.n == 0:
            if f is not None:
                f.recorder.discard()
            return 1 if code == 0 else code
        run = RunInfo(f.ctrl.name, self.cfg, self.duration_s, self.period_s, f.mission.name or self.mission_arg)
        res = f.recorder.result(run, completed=completed, reason=reason, wall_s=f.wall_s,
                                extra=self._summary_extra(), supervision=self._supervision(),
                                simplex=f.ctrl.report() if hasattr(f.ctrl, "switches") else None)
        summary = write_run(res, self.out_dir, self.opts.recording)
        print(format_table([summary]))
        self._tell_switches(summary)
        if not self.opts.quiet:
            print(f"run folder: {self.out_dir}  (figures: python -m offboard report {self.out_dir})")
        return code

    def _tell_switches(self, summary: dict) -> None:
        """Each Simplex switch on the console (``__main__`` then draws its figure into the run folder)."""
        switches = summary.get("safety_switches") or []
        name = summary.get("controller", "the controller")
        for sw in switches:
            back = "" if sw.get("back_at_s") is None else f", back to {name} at {sw['back_at_s']:.3f} s"
            self.console.say(f"simplex: px4-pos took over at {sw['at_s']:.3f} s ({', '.join(sw['reasons'])}){back}")

    def _supervision(self):
        """The supervisor's report, or, when the follow guard handed the vehicle over, that hand-over (the run's
        outcome is then ``handed_over`` with or without a supervisor)."""
        from ..supervisor import AXES, SupervisionReport

        f = self.flight
        rep = None if f.supervisor is None else f.supervisor.report()
        if rep is not None and rep.handed_over_at_s is not None:  # (judged on the controller's clock: the run's)
            rep = SupervisionReport(rep.recoveries_per_axis, rep.handed_over_at_s + f.ctrl_t0_s, rep.handover_reason)
        h = f.handed_over
        if h is not None and h.kind == "not_following":
            recoveries = rep.recoveries_per_axis if rep is not None else tuple(0 for _ in AXES)
            rep = SupervisionReport(recoveries, h.t_s, f"{h.kind}: {h.reason}")
        return rep

    def _summary_extra(self) -> dict:
        """The service's keys of summary.json (after the offline run's keys)."""
        f, s, o = self.flight, self.session, self.opts
        link: MavLink = s.link
        wall, sim_s = f.wall_s, f.recorder.last_t_s
        lost = {"tracked": False, "lost_at_s": sim_s} if self.lost else {}
        return {
            **lost,
            "output": o.output, "autopilot": s.info.autopilot, "lockstep": o.lockstep,
            "vehicle": o.vehicle or f"vehicle{s.info.sysid}",
            "setpoints_sent": s.setpoints_sent, "state_messages": s.decoder.messages,
            "state_messages_rejected": s.decoder.rejected, "unsigned_rejected": link.unsigned_rejected,
            "loop_rate_hz": f.recorder.n / wall if wall else None, "deadline_misses": f.deadline_misses,
            "sim_s": sim_s, "offboard_reentries": f.reentries, "lockstep_resends": f.resends,
            "offboard_rejoins": f.rejoins, "mission_delay_s": f.mission_delay_s,
            "follow_monitor": f.follow.report(),  # does the vehicle follow what it is sent (issue 23)
            "messages": list(self.console.messages)[-50:],
            "realtime_factor": sim_s / wall if wall else None,  # over flown time, not recorded steps
            "link": link.counters, "state_rejected_by_reason": dict(s.decoder.check.rejected),
            "states_skipped": s.decoder.skipped, "heartbeats_unconfirmed": s.info.unconfirmed,
            "nonfinite_setpoints": s.encoder.nonfinite,
            "limited_setpoints": s.encoder.limited_count,
            "tuning": None if getattr(s.encoder, "tuner", None) is None else s.encoder.tuner.report(),
            "hover_thrust": None if s.encoder.hover is None else {
                "file": s.encoder.hover.hover0, "learned": s.encoder.hover.hover,
                "std": s.encoder.hover.state_var ** 0.5, "fused": s.encoder.hover.fused,
                "rejected": s.encoder.hover.rejected}, "rate_warnings": f.rate_warnings,
            "tlog": None if link.tlog is None else {"bytes": link.tlog.size_bytes(), "rotations": link.tlog.rotations,
                                                    "max_mb": self.cfg.service.tlog_max_mb},
            "rss_mb": dict(self.rss_mb),
            "latency": {**s.latency.report(), "timesync_requests_answered": s.timesync_answered},
            "cpu_s": self.cpu_s,  # the service's CPU over the loop (user + system, all threads): cost per step
            "lockstep_cpu": self.lockstep_cpu,  # the CPU the lockstep pair shared (None: not pinned)
            # the vehicle's time_boot_ms (ms) at the reference clock's zero (the first offboard entry: the clock runs
            # on across re-entries): what maps controller.csv's t_s onto the vehicle's clock (and its tlog, which a
            # real flight is judged by)
            "reference_zero_boot_ms": f.t0_ms,
            "stream_rate_hz": s.state_rate_hz,  # the ATTITUDE rate flown on (measured in real time; asked in lockstep)
            "commands": None if self.commands is None else self.commands.report(),  # the Zenoh command plane
        }


def rss_mb() -> float | None:
    """This process's resident memory (MiB), from /proc (None where there is none)."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / (1024 * 1024)
    except (OSError, ValueError, IndexError):
        return None


def run_service(opts: ServiceOptions, after=None) -> int:
    """The whole service; returns the exit code (0 flown to the end, 1 stopped early, 2 could not fly). ``after``
    (a callable, or None) is given the run folder once it is written (``__main__`` draws the Simplex figure)."""
    problem = opts.problem()
    key_file = opts.key_file if problem is None else None
    if key_file is not None:
        flag = "--signing-passphrase" if key_file.passphrase else "--signing-key"
        try:
            load_signing_key(key_file)  # an unreadable, empty or weak key file: say so before anything opens
        except ValueError as exc:
            problem = f"{flag}: {exc}"
        else:
            warning = key_file_warning(key_file)
            if warning is not None:
                print(f"warning: {flag}: {warning}", file=sys.stderr)
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    cfg = load_config(opts.config, opts.overrides)
    opts, cfg = for_output(opts, cfg)
    # a folder this run made is removed again if nothing is flown into it
    out_dir = Path(opts.out_dir) if opts.out_dir is not None else None
    created = out_dir is None or not out_dir.exists()
    try:
        out_dir = new_run_dir(Path("runs"), "flight") if out_dir is None else out_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        where = out_dir if out_dir is not None else Path("runs")
        print(f"error: cannot use {where} as the run folder: {exc.strerror or exc}", file=sys.stderr)
        return 2
    run = ServiceRun(opts, cfg, out_dir)
    code, reason, completed = run.execute()
    code = run.write_folder(code, reason, completed)
    if created and run.flight_recorded == 0:
        _remove_unflown(out_dir, keep_tlog=code == 2)
    elif after is not None and run.flight_recorded:
        after(out_dir)
    return code


def for_output(opts: ServiceOptions, cfg: Config) -> tuple[ServiceOptions, Config]:
    """The options and config to fly: for the attitude and rates outputs (the autopilot flies the inner loop) an
    airframe file's ``[airframe] autopilot_overlay`` (x500.toml -> x500_autopilot.toml) instead of the file, said
    on stdout, so that the obvious command flies; the torque output, or a file without one, as given. The built-in
    vehicle gets the same file."""
    name = cfg.airframe.autopilot_overlay
    if not name or OutputMode(opts.output) is OutputMode.TORQUE:
        return opts, cfg
    given = Path(opts.config)
    overlay = given.parent / name
    cfg = load_config(overlay, opts.overrides)
    if not opts.quiet:
        print(f"--output {opts.output} with {given.name}: flying {overlay} (its outer loop tuned for an autopilot's "
              f"own inner loop); --set airframe.autopilot_overlay='\"\"' flies {given.name} as it is", flush=True)
    return replace(opts, config=overlay), cfg


def _remove_unflown(out_dir: Path, keep_tlog: bool) -> None:
    """Nothing was flown: no run folder (a bad mission, Ctrl-C or no vehicle in the start-up). Kept only for a
    failure whose tlog heard something: that is what the vehicle said, the one clue to why."""
    tlog = out_dir / "flight.tlog"
    if keep_tlog and tlog.exists() and tlog.stat().st_size > 0:
        print(f"nothing was flown; {tlog} holds what the link heard", file=sys.stderr)
        return
    for path in out_dir.iterdir():
        if path.is_file() and (path.name == "flight.tlog" or path.name.startswith("controller.csv.part")):
            path.unlink()
    try:
        out_dir.rmdir()
    except OSError:  # something else is in it: not ours to delete
        pass
