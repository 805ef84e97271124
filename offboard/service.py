"""The offboard service: fly a MAVLink vehicle with SSNN-APPC (DESIGN 3, 6, 8).

Phases:
1. **connect**: listen on UDP, wait for an autopilot HEARTBEAT, recognise PX4 / ArduPilot.
2. **preflight**: (ArduPilot) ask for the state streams and make sure GUID_OPTIONS gives real thrust; wait for the
   first state; stream neutral setpoints for ``prestream_s`` (PX4's proof of life); arm; enter OFFBOARD
   (PX4 main mode 6) or GUIDED_NOGPS (ArduPilot 20), retrying with back-off on refusals.
3. **flight**: one controller step per fresh state message; the reference clock starts when the vehicle enters
   offboard (as simbridge's scenario clock does); setpoints per ``--output``.
4. **exit**: on the end of the run, Ctrl-C, or a failure, if this service took the vehicle over: request hold
   (PX4 AUTO/LOITER, ArduPilot ALT_HOLD; LAND with ``--land``), disarm if on the ground (EXTENDED_SYS_STATE),
   and write the run folder.

The vehicle is lost when its HEARTBEAT or its state stream stops for the configured timeouts: the service stops
sending and says so.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from .config import Config, load_config
from .control.registry import make_controller
from .control.types import AXES, AXIS_CHANNEL, CHANNEL_NAMES, Reference, VehicleState
from .link import LinkError, MavLink, StateDecoder
from .mavlink.protocol import GUID_OPTIONS_THRUST, CopterMode, M, PX4Mode, result_name
from .mavlink.signing import load_signing_key
from .model import frames
from .model.scenario import reference_from_config
from .paths import DEFAULT_CONFIG, PACKAGE_PARENT
from .recorder import FlightRecorder, SimulationResult

__all__ = ["ServiceOptions", "run_service", "OUTPUTS"]

OUTPUTS = ("attitude", "rates", "torque")


@dataclass
class ServiceOptions:
    udp_port: int = 14550
    host: str = "127.0.0.1"
    config: Path = DEFAULT_CONFIG
    output: str = "attitude"
    controller: str = "ssnn-appc"
    duration_s: float | None = None
    out_dir: Path | None = None
    sysid: int | None = None  # fly this system (default: the first autopilot heard)
    vehicle: str | None = None  # Zenoh name (default vehicle<sysid>)
    signing_key: Path | None = None
    zenoh_config: Path | None = None
    no_zenoh: bool = False
    sim: bool = False  # start the built-in simbridge first
    lockstep: bool = False
    sim_personality: str = "px4"
    sim_args: list[str] = field(default_factory=list)
    control_rate_hz: float | None = None  # default 1 / scenario dt (1 kHz)
    quiet: bool = False
    land_on_exit: bool = False


class Service:
    def __init__(self, opts: ServiceOptions, cfg: Config):
        self.opts, self.cfg = opts, cfg
        self.period_s = 1.0 / opts.control_rate_hz if opts.control_rate_hz else cfg.scenario.dt_s
        self.duration_s = opts.duration_s if opts.duration_s is not None else cfg.scenario.duration_s
        self.state = VehicleState()
        self.ref = Reference()
        self.stop_requested = False
        self.sim_proc: subprocess.Popen | None = None
        self.telemetry = None
        self.link: MavLink | None = None
        self.reentries = 0
        self.took_over = False  # armed it / put it in offboard: only then does leave() act
        self.resends = 0  # lockstep setpoints sent again after 0.5 s without an answer
        self.wall_s = 0.0
        self.deadline_misses = 0
        self.status = "starting"
        self.messages: list[str] = []

    # -- output ----------------------------------------------------------------------------------------------
    def say(self, text: str) -> None:
        self.messages.append(text)
        if not self.opts.quiet:
            print(f"[offboard] {text}", file=sys.stderr, flush=True)

    # -- the built-in sim --------------------------------------------------------------------------------------
    def start_sim(self) -> None:
        o = self.opts
        cmd = [sys.executable, "-m", "simbridge", "--udp", str(o.udp_port), "--config", str(o.config),
               "--personality", o.sim_personality]
        if o.lockstep:
            cmd += ["--lockstep", "--lockstep-period-ms", f"{self.period_s * 1000:g}"]
        if o.signing_key:
            cmd += ["--signing-key", str(o.signing_key)]
        if o.sysid:
            cmd += ["--sysid", str(o.sysid)]
        cmd += o.sim_args
        self.say("starting the built-in vehicle: " + " ".join(cmd[1:]))
        # the child imports the same simbridge as this process, wherever it is installed or checked out
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (str(PACKAGE_PARENT),
                                                                       os.environ.get("PYTHONPATH")))))
        self.sim_proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                                         stderr=None if not o.quiet else subprocess.DEVNULL)

    def stop_sim(self) -> None:
        p = self.sim_proc
        if p is None:
            return
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        self.sim_proc = None

    # -- helpers -----------------------------------------------------------------------------------------------
    def on_message(self, msg) -> None:
        """Anything received while waiting for an ACK: keep the state and status text."""
        if self.decoder.feed(msg):
            return
        if msg.get_type() == "STATUSTEXT":
            self.say(f"vehicle says: {msg.text}")

    def pump(self, timeout_s: float) -> bool:
        """Receive for up to timeout_s (or until a fresh state); True if a fresh state is ready."""
        deadline = time.monotonic() + timeout_s
        while True:
            if self.decoder.fresh(self.opts.lockstep):
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            msg = self.link.recv(remaining)
            if msg is not None:
                self.on_message(msg)

    def neutral_setpoint(self, hover: bool = False) -> None:
        """PX4's proof of life: thrust 0 (on the ground, before arming) or hover thrust (``hover``: waiting in the
        air for offboard re-entry, so that the first setpoint applied after re-entry does not drop the vehicle),
        level attitude at the present yaw / zero rates / zero torque."""
        ms = max(self.decoder.att_ms, 0)
        m = self.cfg.model
        thrust = min(m.mass_kg * m.gravity_m_s2 / m.thrust_max_N, 1.0) if hover else 0.0
        o = self.opts.output
        if o == "attitude":
            yaw_paper = frames.ned_euler_to_paper_euler(self.decoder.rpy_ned)[2]
            self.link.send_attitude(ms, frames.paper_euler_to_ned_quaternion((0.0, 0.0, yaw_paper)), thrust)
        elif o == "rates":
            self.link.send_rates(ms, (0.0, 0.0, 0.0), thrust)
        else:
            self.link.send_actuators(ms * 1000, (0.0, 0.0, 0.0), thrust)
        self.setpoints_sent += 1

    def check_alive(self) -> None:
        s = self.cfg.service
        now = time.monotonic()
        info = self.link.target
        if now - info.last_heartbeat_s > s.heartbeat_timeout_s:
            raise LinkError(f"vehicle {info.sysid} lost: no HEARTBEAT for {now - info.last_heartbeat_s:.1f} s "
                            f"(heartbeat_timeout_s = {s.heartbeat_timeout_s:g})")
        if now - self.last_state_wall > s.state_timeout_s:
            raise LinkError(f"vehicle {info.sysid} lost: no state message for {now - self.last_state_wall:.1f} s "
                            f"(state_timeout_s = {s.state_timeout_s:g})")
        dec = self.decoder
        if dec.pos_ms >= 0 and dec.att_ms >= 0:
            stale = now - min(dec.att_wall, dec.pos_wall)
            if stale > s.state_timeout_s:
                which = "LOCAL_POSITION_NED" if dec.pos_wall < dec.att_wall else "ATTITUDE"
                raise LinkError(f"vehicle {info.sysid} lost: no {which} for {stale:.1f} s "
                                f"(state_timeout_s = {s.state_timeout_s:g})")

    def with_retries(self, what: str, request) -> None:
        """Send a request until ACCEPTED, streaming setpoints in between; back-off 0.25, 0.5, 1 ... s."""
        s = self.cfg.service
        delay = 0.25
        for attempt in range(1, s.mode_retries + 1):
            if self.stop_requested:
                raise KeyboardInterrupt
            result = request()
            if result == M.MAV_RESULT_ACCEPTED:
                return
            self.say(f"{what}: {result_name(result)} (attempt {attempt}/{s.mode_retries})")
            if result in (M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED):
                break
            end = time.monotonic() + delay
            while time.monotonic() < end and not self.stop_requested:
                if self.pump(min(0.02, max(0.0, end - time.monotonic()))):
                    self.decoder.take(self.state)
                    self.last_state_wall = time.monotonic()
                self.neutral_setpoint()
                if not self.opts.lockstep:
                    time.sleep(0.01)
            delay *= 2
        raise LinkError(f"{what} refused by the vehicle; see its messages above")

    # -- phases ------------------------------------------------------------------------------------------------
    def connect(self) -> None:
        o, s = self.opts, self.cfg.service
        try:
            key = load_signing_key(o.signing_key) if o.signing_key else None
        except ValueError as exc:
            raise LinkError(str(exc)) from exc
        tlog = None
        if self.out_dir is not None:
            tlog = self.out_dir / "flight.tlog"
        self.link = MavLink(f"udpin:{o.host}:{o.udp_port}", signing_key=key, tlog=tlog)
        self.decoder = StateDecoder()
        self.setpoints_sent = 0
        self.say(f"listening on udp {o.host}:{o.udp_port}; waiting for a vehicle HEARTBEAT ...")
        info = self.link.wait_heartbeat(s.connect_timeout_s, o.sysid, stop=lambda: self.stop_requested)
        if info.autopilot == "generic":
            raise LinkError(f"vehicle {info.sysid} is neither PX4 nor ArduPilot (autopilot {info.mav_type}); the "
                            "service knows how to enter offboard only on those two")
        self.say(f"found vehicle sysid {info.sysid} compid {info.compid}: {info.autopilot}, mode "
                 f"{info.mode_name()}, {'armed' if info.armed else 'disarmed'}")
        self.last_state_wall = time.monotonic()

    def preflight(self) -> None:
        s, info = self.cfg.service, self.link.target
        if info.autopilot == "ardupilot":
            for mid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                r = self.link.set_message_interval(mid, s.state_rate_hz, on_message=self.on_message)
                if r != M.MAV_RESULT_ACCEPTED:
                    self.say(f"SET_MESSAGE_INTERVAL({mid}) answered {r}")
            opt = self.link.read_param("GUID_OPTIONS", on_message=self.on_message)
            if opt is None:
                self.say("GUID_OPTIONS could not be read; assuming thrust is real thrust")
            elif not (int(opt) & GUID_OPTIONS_THRUST):
                self.say(f"GUID_OPTIONS = {int(opt)}: thrust would mean climb rate; setting bit 3 (value 8) so "
                         "SET_ATTITUDE_TARGET thrust is real thrust")
                new = self.link.set_param("GUID_OPTIONS", int(opt) | GUID_OPTIONS_THRUST, on_message=self.on_message)
                if new is None or not (int(new) & GUID_OPTIONS_THRUST):
                    raise LinkError("could not set GUID_OPTIONS bit 3; the controller needs real thrust")
            # ArduPilot takes attitude setpoints only in GUIDED_NOGPS and needs no proof of life: enter it, arm,
            # then the first setpoints (which, in lockstep, are also what starts the vehicle's clock)
            link = self.link
            self.with_retries("GUIDED_NOGPS", lambda: link.request_ap_mode(CopterMode.GUIDED_NOGPS, on_message=self.on_message))
            self.took_over = True
            self.with_retries("arm", lambda: link.arm(True, on_message=self.on_message))
            entry_ms = self.decoder.att_ms if self.decoder.att_ms >= 0 else None
            self.wait_first_state()
            # in lockstep the clock stood still until our first setpoint: the mode was entered one period earlier
            self.t0_ms = entry_ms if entry_ms is not None else self.decoder.att_ms - int(round(self.period_s * 1000))
        else:
            if not self.opts.lockstep:  # (lockstep answers every setpoint with the state anyway)
                for mid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                    r = self.link.set_message_interval(mid, s.state_rate_hz, on_message=self.on_message)
                    if r != M.MAV_RESULT_ACCEPTED:
                        self.say(f"SET_MESSAGE_INTERVAL({mid}, {s.state_rate_hz:g} Hz) answered {r}; flying at "
                                 "the vehicle's own stream rate")
            self.wait_first_state()
            # proof of life: prestream_s of vehicle time (sim time in lockstep), or of wall time
            t_start_ms, wall_start = self.decoder.att_ms, time.monotonic()
            while True:
                self.neutral_setpoint()
                if self.pump(0.0 if self.opts.lockstep else 0.02):
                    self.decoder.take(self.state)
                    self.last_state_wall = time.monotonic()
                elapsed = ((self.decoder.att_ms - t_start_ms) / 1000.0 if self.opts.lockstep
                           else time.monotonic() - wall_start)
                if elapsed >= s.prestream_s:
                    break
                if self.opts.lockstep:
                    self.pump(0.2)  # wait for the answer to this setpoint
                self.check_alive()
                if self.stop_requested:
                    raise KeyboardInterrupt
            link = self.link
            self.with_retries("arm", lambda: link.arm(True, on_message=self.on_message))
            self.took_over = True
            self.with_retries("OFFBOARD", lambda: link.request_px4_mode(PX4Mode.OFFBOARD, on_message=self.on_message))
            self.t0_ms = self.decoder.att_ms  # the reference clock starts at offboard entry
        self.offboard_wall = time.monotonic()
        self.say(f"vehicle {info.sysid} armed and in {'GUIDED_NOGPS' if info.autopilot == 'ardupilot' else 'OFFBOARD'}"
                 f"; flying {self.duration_s:g} s with {self.opts.controller}, output {self.opts.output}")

    def wait_first_state(self) -> None:
        s = self.cfg.service
        deadline = time.monotonic() + s.connect_timeout_s
        while not self.decoder.fresh(False):
            if self.stop_requested:
                raise KeyboardInterrupt
            if time.monotonic() > deadline:
                raise LinkError("the vehicle sends HEARTBEAT but no ATTITUDE/LOCAL_POSITION_NED "
                                f"within {s.connect_timeout_s:g} s")
            if self.opts.lockstep and self.decoder.att_ms < 0:
                self.neutral_setpoint()  # a lockstep sim answers a setpoint with the state
            self.pump(0.05)
        self.decoder.take(self.state)
        self.last_state_wall = time.monotonic()

    def fly(self) -> None:
        cfg, o = self.cfg, self.opts
        ctrl = self.ctrl = make_controller(o.controller, cfg, self.period_s)
        source = reference_from_config(cfg)
        n_max = int(math.ceil(self.duration_s / self.period_s)) + 10
        rec = self.rec = FlightRecorder(n_max, cfg.scenario.log_decimation, ctrl.internals)
        m = cfg.model
        t0_ms = self.t0_ms  # the reference clock starts at offboard entry
        tmax_f, tmax_tau = m.thrust_max_N, np.asarray(m.torque_max_N_m, dtype=float)
        link, dec, st, ref = self.link, self.decoder, self.state, self.ref
        next_tel = time.monotonic()
        tel_period = 1.0 / cfg.service.telemetry_rate_hz
        # a step is late when the state it acts on comes more than 1.5 periods after the previous one
        expected_period = self.period_s if o.lockstep else max(self.period_s, 1.0 / cfg.service.state_rate_hz)
        wall0 = self.fly_wall0 = time.monotonic()
        last_t = None
        self.status = "flying"
        dec.stepped_ms = dec.att_ms - 1  # step first on the state at offboard entry (a lockstep sim waits for us)
        last_send, sent_wall = None, 0.0
        while not self.stop_requested:
            fresh = self.pump(0.05 if o.lockstep else 0.01)
            self.check_alive()
            if not fresh:
                if o.lockstep and last_send is not None and time.monotonic() - sent_wall > 0.5:
                    last_send()  # a lost datagram would stall a lockstep sim: send the last setpoint again
                    sent_wall = time.monotonic()
                    self.resends += 1
                continue
            ms = dec.take(st)
            self.last_state_wall = time.monotonic()
            t = (ms - t0_ms) / 1000.0
            if t > self.duration_s - 0.5 * self.period_s:
                break
            source.sample(t, ref)
            t_c0 = time.perf_counter_ns()
            out = ctrl.update(t, st, ref)
            # ---- the setpoint (never NaN: the controller guarantees finite, clamps keep it in range)
            thrust01 = min(max(out.thrust_N / tmax_f, 0.0), 1.0)
            if o.output == "torque":
                u = np.clip(frames.flu_to_frd(out.torque_N_m / tmax_tau), -1, 1)
                last_send = partial(link.send_actuators, ms * 1000, u, thrust01)
            elif o.output == "attitude":
                self.last_q = frames.paper_euler_to_ned_quaternion(out.desired_euler_rad)
                last_send = partial(link.send_attitude, ms, self.last_q, thrust01)
            else:
                rates = frames.paper_rates_to_frd_body_rates(st.euler_rad, out.euler_rate_command_rad_s)
                last_send = partial(link.send_rates, ms, rates, thrust01)
            last_send()
            sent_wall = time.monotonic()
            step_ns = time.perf_counter_ns() - t_c0
            self.setpoints_sent += 1
            if last_t is not None and t - last_t > 1.5 * expected_period:
                self.deadline_misses += 1
            last_t = t
            rec.add(t, st, ref, out, step_ns)
            self.last_out, self.last_t, self.last_thrust01 = out, t, thrust01
            if self.telemetry is not None and time.monotonic() >= next_tel:
                next_tel = max(next_tel + tel_period, time.monotonic())
                ctrl.internals()
                self.telemetry.offer(self.snapshot(t, out, thrust01))
            if rec.n % 5000 == 0 and not o.quiet:
                print(f"[offboard] t={t:6.2f}s / {self.duration_s:g}s  wall={time.monotonic() - wall0:5.1f}s",
                      file=sys.stderr, flush=True)
            info = link.target
            if info.last_heartbeat_s > self.offboard_wall + 0.05 and not info.in_offboard:
                t0_ms = self.wait_reentry()
                last_t = None
                ctrl.reset()
                dec.stepped_ms = dec.att_ms - 1
        self.wall_s = time.monotonic() - wall0

    def wait_reentry(self) -> int:
        """The vehicle left offboard (a pilot, a GCS or a failsafe): stop flying, keep the proof of life going, and
        when it enters offboard again restart the reference clock with a reset controller. Returns the new t0."""
        info, s = self.link.target, self.cfg.service
        self.say(f"vehicle {info.sysid} left offboard (now {info.mode_name()}): controller output stopped; waiting "
                 f"up to {s.reentry_timeout_s:g} s for it to re-enter offboard")
        self.reentries += 1
        deadline = time.monotonic() + s.reentry_timeout_s
        while not info.in_offboard:
            if time.monotonic() > deadline:
                raise LinkError(f"vehicle {info.sysid} stayed out of offboard (mode {info.mode_name()}) for "
                                f"{s.reentry_timeout_s:g} s; stopping")
            if self.stop_requested:
                raise KeyboardInterrupt
            if self.pump(0.05):
                self.decoder.take(self.state)
                self.last_state_wall = time.monotonic()
            self.neutral_setpoint(hover=True)
            self.check_alive()
        self.offboard_wall = time.monotonic()
        self.say(f"vehicle {info.sysid} re-entered offboard: controller reset, reference clock restarted")
        return self.decoder.att_ms

    def snapshot(self, t: float, out, thrust01: float) -> dict:
        """What the Zenoh topics carry (DESIGN 7), as plain data."""
        st, ref, ins, info = self.state, self.ref, out.internals, self.link.target
        axes, ch = AXES, AXIS_CHANNEL
        e = np.concatenate([ins.position_error_m, ins.attitude_error_rad])
        ctrl = self.ctrl
        nets = {}
        for key, nn, sl in (("position", getattr(ctrl, "nn_p", None), slice(0, 3)),
                            ("attitude", getattr(ctrl, "nn_a", None), slice(3, 6))):
            nets[key] = {"neurons": int(nn.n) if nn else 0, "splits": int(nn.counts[0]) if nn else 0,
                         "prunes": int(nn.counts[1]) if nn else 0,
                         "weight_norm": float(nn.weight_norm) if nn else 0.0,
                         "d_hat": ins.d_hat[sl].tolist(), "mu_hat": ins.mu_hat[sl].tolist()}
        return {
            "time_s": t, "sysid": info.sysid,
            "telemetry": {"time_s": t, "mode": info.mode_name(), "armed": info.armed,
                          "position_m": st.position_m.tolist(), "velocity_m_s": st.velocity_m_s.tolist(),
                          "euler_rad": st.euler_rad.tolist(), "euler_rate_rad_s": st.euler_rate_rad_s.tolist(),
                          "reference_m": ref.position_m.tolist(), "position_error_m": ins.position_error_m.tolist(),
                          "attitude_error_rad": ins.attitude_error_rad.tolist()},
            "envelope": {"time_s": t, "axes": {a: {"e": float(e[i]), "rho": float(ins.rho[i]),
                                                   "lower": -float(ins.rho[i]), "upper": float(ins.rho[i]),
                                                   "eps": float(ins.eps[i]), "delta_u": float(ins.delta_u[ch[i]]),
                                                   "violations": int(ins.violations[i])}
                                               for i, a in enumerate(axes)}},
            "ssnn": nets,
            "setpoint": {"time_s": t, "mode": self.opts.output, "thrust": thrust01, "thrust_N": out.thrust_N,
                         "torque_N_m": out.torque_N_m.tolist(),
                         "q": frames.paper_euler_to_ned_quaternion(out.desired_euler_rad).tolist(),
                         "rates_frd_rad_s": frames.paper_rates_to_frd_body_rates(
                             self.state.euler_rad, out.euler_rate_command_rad_s).tolist(),
                         "saturated": dict(zip(CHANNEL_NAMES,
                                               (bool(v) for v in out.saturated)))},
        }

    def leave(self) -> None:
        """Hold (or land) and disarm on the ground; best effort, never raises."""
        link = self.link
        if link is None or link.target is None or not self.took_over:
            return  # never touch a vehicle this service did not take over
        info = link.target
        try:
            if info.autopilot == "ardupilot":
                # ALT_HOLD needs no GPS (GUIDED_NOGPS vehicles may have none); LAND on request
                r = link.request_ap_mode(CopterMode.LAND if self.opts.land_on_exit else CopterMode.ALT_HOLD,
                                         timeout_s=0.5)
                self.say(f"requested {'LAND' if self.opts.land_on_exit else 'ALT_HOLD'}: result {r}")
            else:
                mode = PX4Mode.AUTO_LAND if self.opts.land_on_exit else PX4Mode.AUTO_LOITER
                r = link.request_px4_mode(mode, timeout_s=0.5)
                self.say(f"requested {'LAND' if self.opts.land_on_exit else 'hold (AUTO/LOITER)'}: result {r}")
            dec = self.decoder
            if dec.landed_state:
                on_ground = dec.landed_state == M.MAV_LANDED_STATE_ON_GROUND
            else:  # no EXTENDED_SYS_STATE: judge from the last state, if there was one
                on_ground = dec.pos_ms >= 0 and self.state.position_m[2] <= 0.05 and \
                    abs(self.state.velocity_m_s[2]) < 0.1
            if on_ground:
                r = link.arm(False, timeout_s=0.5)
                self.say(f"on the ground: disarm result {r}")
        except (OSError, LinkError) as exc:
            self.say(f"could not leave offboard cleanly: {exc}")

    @property
    def out_dir(self) -> Path | None:
        return self.opts.out_dir


def _result(svc: Service, completed: bool, reason: str) -> SimulationResult:
    rec, link = svc.rec, svc.link
    sim_s = rec.last_t_s
    extra = {
        "output": svc.opts.output, "autopilot": link.target.autopilot if link.target else None,
        "lockstep": svc.opts.lockstep, "setpoints_sent": svc.setpoints_sent, "state_messages": svc.decoder.messages,
        "state_messages_rejected": svc.decoder.rejected, "unsigned_rejected": link.unsigned_rejected,
        "loop_rate_hz": rec.n / svc.wall_s if svc.wall_s else None,
        "deadline_misses": svc.deadline_misses, "sim_s": sim_s,
        "offboard_reentries": svc.reentries, "lockstep_resends": svc.resends,
        "messages": svc.messages[-50:],
        "realtime_factor": sim_s / svc.wall_s if svc.wall_s else None,
    }
    return rec.result(controller=svc.ctrl.name, cfg=svc.cfg, duration_s=svc.duration_s, dt_s=svc.period_s,
                      completed=completed, reason=reason, wall_s=svc.wall_s, extra=extra)


def run_service(opts: ServiceOptions) -> int:
    """The whole service; returns the exit code (0 flown to the end, 1 stopped early, 2 could not fly)."""
    from .runlog import write_run

    if opts.output not in OUTPUTS:
        print(f"error: --output must be one of {', '.join(OUTPUTS)}", file=sys.stderr)
        return 2
    if opts.control_rate_hz is not None and not (0 < opts.control_rate_hz <= 10000):
        print("error: --control-rate must be in (0, 10000] Hz", file=sys.stderr)
        return 2
    if opts.duration_s is not None and not opts.duration_s > 0:
        print("error: --duration must be > 0", file=sys.stderr)
        return 2
    cfg = load_config(opts.config)
    if opts.out_dir is None:
        opts.out_dir = Path("runs") / time.strftime("flight-%Y%m%d-%H%M%S")
    opts.out_dir = Path(opts.out_dir)
    opts.out_dir.mkdir(parents=True, exist_ok=True)
    svc = Service(opts, cfg)

    def on_signal(signum, frame):
        if svc.stop_requested:
            raise KeyboardInterrupt
        svc.stop_requested = True
        svc.say("Ctrl-C: leaving offboard (Ctrl-C again to abort)")

    old = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    code, reason, completed = 0, "", False
    try:
        if opts.sim:
            svc.start_sim()
        svc.connect()
        if not opts.no_zenoh:
            from .telemetry import Telemetry, TelemetryError
            from .config import config_to_dict

            name = opts.vehicle or f"vehicle{svc.link.target.sysid}"
            try:
                svc.telemetry = Telemetry(cfg.service.zenoh_prefix, name, opts.zenoh_config, config_to_dict(cfg),
                                          cfg.service.telemetry_rate_hz)
                svc.telemetry.start()
                svc.say(f"zenoh: publishing under {svc.telemetry.prefix}/ ({svc.telemetry.describe()})")
            except TelemetryError as exc:
                raise LinkError(f"zenoh: {exc} (use --zenoh-config FILE or --no-zenoh)") from exc
        svc.preflight()
        svc.fly()
        completed = not svc.stop_requested
        if not completed:
            reason, code = "stopped by user", 1
    except KeyboardInterrupt:
        reason, code = "aborted by user", 1
    except LinkError as exc:
        reason, code = str(exc), 2
        print(f"error: {exc}", file=sys.stderr)
    except Exception as exc:  # anything unexpected: still hold, close and write the run folder; say what happened
        reason, code = f"internal error: {type(exc).__name__}: {exc}", 2
        print(f"error: {reason}", file=sys.stderr)
    finally:
        if getattr(svc, "fly_wall0", None) is not None and not svc.wall_s:
            svc.wall_s = time.monotonic() - svc.fly_wall0
        svc.leave()
        if svc.telemetry is not None:
            final = None
            if getattr(svc, "last_out", None) is not None:
                svc.ctrl.internals()
                final = svc.snapshot(svc.last_t, svc.last_out, svc.last_thrust01)
            svc.telemetry.close(final)
        if svc.link is not None:
            svc.link.close()
        svc.stop_sim()
        signal.signal(signal.SIGINT, old)
        signal.signal(signal.SIGTERM, old_term)
    if getattr(svc, "rec", None) is not None and svc.rec.n > 0:
        summary = write_run(_result(svc, completed, reason), opts.out_dir)
        from .runlog import format_table

        print(format_table([summary]))
        if not opts.quiet:
            print(f"run folder: {opts.out_dir}  (figures: python -m offboard report {opts.out_dir})")
        if completed and not summary["completed"]:
            code = 1
    elif code == 0:
        code = 1
    return code
