"""Offline closed loop: the paper's plant and a controller stepped in one process, no I/O on the hot path.

This is the reference the MAVLink loop must reproduce (docs/design.md §3). ``run_simulation`` returns a
:class:`SimulationResult` with full-rate error histories (for the metrics), a decimated log of every internal
(for ``controller.csv`` and the figures) and the per-step controller time, recorded by the same
:class:`~offboard.recorder.FlightRecorder` as the service's flights. ``LOG_COLUMNS`` and ``SimulationResult`` live in
:mod:`offboard.recorder` and are re-exported here.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Callable

import numpy as np

from .config import Config
from .control.estimator import FastStepFrontEnd
from .control.registry import make_controller, with_fast_step
from .control.types import Reference, VehicleState
from .model.noise import MeasurementNoise, StateSchedule
from .model.plant import PlantParams, QuadrotorPlant
from .model.inner_loops import AttitudeRateController, InnerLoopGains
from .model.predict import ATTITUDE_INPUTS, TORQUE_INPUTS, StatePredictorKernel
from .model.stock_loops import AutopilotInnerLoop, mixer_authority, stock_defaults, stock_loop
from .mission import Mission, judged_by_mission, load_mission, start_mission
from .model.scenario import Disturbance, ReferenceSource, disturbance_from_config, initial_state
from .recorder import LOG_COLUMNS, FlightRecorder, RunInfo, SimulationResult
from .setpoints import OutputMode, SetpointEncoder
from .supervisor import make_supervisor

__all__ = ["run_simulation", "SimulationResult", "LOG_COLUMNS", "Progress", "fast_step_front_end",
           "autopilot_inner_loop", "PlantInputs"]


def fast_step_front_end(ctrl, cfg: Config, kind: int = TORQUE_INPUTS):
    """``ctrl`` behind the fast-step front end when ``[estimator]`` asks for it
    (:func:`offboard.control.registry.with_fast_step`), the predictor of input model ``kind`` (torque output
    offline; ATTITUDE_INPUTS where the autopilot closes the attitude loop) on ``[model]``."""
    e = cfg.estimator
    if not (e.fast_step_hz > 0 or e.delay_s > 0):
        return ctrl
    return with_fast_step(ctrl, cfg, StatePredictorKernel(PlantParams.from_model(cfg.model), kind))


class Progress:
    """A one-line progress display on stderr (a bar on a terminal, a line per 10 % otherwise)."""

    def __init__(self, label: str, total_s: float, enabled: bool = True, stream=None):
        self.label, self.total, self.enabled = label, total_s, enabled
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.next_mark = 0.0
        self.t0 = time.perf_counter()

    def update(self, t_s: float, note: str = "") -> None:
        if not self.enabled:
            return
        frac = min(1.0, t_s / self.total) if self.total > 0 else 1.0
        if frac + 1e-12 < self.next_mark:
            return
        wall = time.perf_counter() - self.t0
        if self.tty:
            bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
            self.stream.write(f"\r{self.label} [{bar}] {100 * frac:5.1f}%  t={t_s:6.2f}s  wall={wall:5.1f}s {note}")
            self.next_mark = frac + 0.005
        else:
            self.stream.write(f"{self.label}: {100 * frac:5.1f}%  t={t_s:6.2f}s  wall={wall:5.1f}s {note}\n")
            self.next_mark = frac + 0.1
        self.stream.flush()

    def done(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _what_to_fly(cfg: Config, x0: np.ndarray, reference: ReferenceSource | None, mission: Mission | None,
                 duration_s: float | None) -> tuple:
    """(cfg, source, name, duration_s, origin) of a run: the reference, or the mission started from x0; cfg judged
    by the mission's tracking tolerance when it sets one (:func:`~offboard.mission.judged_by_mission`)."""
    sc = cfg.scenario
    if reference is not None:
        source, name, end_s = reference, getattr(reference, "name", "custom"), sc.duration_s
    else:
        mission = mission if mission is not None else load_mission(sc.mission)
        source = start_mission(mission, cfg, 0.0, x0[0:3], x0[3:6], float(x0[8]))
        name, end_s = mission.name or sc.mission, source.end_time_s
        cfg = judged_by_mission(cfg, mission)
    origin = source.plan.origin_m if hasattr(source, "plan") else (0.0, 0.0, 0.0)
    duration = (end_s if end_s < float("inf") else sc.duration_s) if duration_s is None else float(duration_s)
    if not duration > 0:
        raise ValueError("duration must be > 0")
    return cfg, source, name, duration, origin


def _controller(cfg: Config, controller: str, dt_s: float) -> tuple:
    """(the controller, behind the fast-step front end if configured; plant steps per fast step, 0: none)."""
    kind = TORQUE_INPUTS if cfg.scenario.output == "torque" else ATTITUDE_INPUTS
    ctrl = fast_step_front_end(make_controller(controller, cfg), cfg, kind)
    fast = isinstance(ctrl, FastStepFrontEnd) and cfg.estimator.fast_step_hz > 0
    return ctrl, max(1, int(round(1.0 / (cfg.estimator.fast_step_hz * dt_s)))) if fast else 0


def autopilot_inner_loop(cfg: Config, dt_s: float) -> tuple:
    """(the setpoint encoder, the autopilot's inner loop) of ``[scenario] output`` "attitude" or "rates": the
    service's :class:`~offboard.setpoints.SetpointEncoder` (its [setpoint] limits, feed-forward and hover thrust
    estimate) and the loop simbridge runs under ``[simbridge] inner_loop`` ("stock": the personality's stock loop
    with its default parameters and ``rate_gain_scale``; "stiff": the stiff profile), on the vehicle ``[plant]``.
    (None, None) for "torque": the controller's torques go to the plant as they are."""
    if cfg.scenario.output == "torque":
        return None, None
    encoder = SetpointEncoder(OutputMode(cfg.scenario.output), cfg.model, cfg.setpoint, cfg.tuning)
    p, sb = PlantParams.from_model(cfg.plant), cfg.simbridge
    if sb.inner_loop == "stock":
        loop = stock_loop(sb.personality, stock_defaults(sb.personality), p.inertia_kg_m2,
                          mixer_authority(p, sb.personality), dt_s, sb.rate_gain_scale)
    else:
        loop = AttitudeRateController(p.inertia_kg_m2, p.torque_max_N_m, InnerLoopGains())
    return encoder, AutopilotInnerLoop(loop, p.thrust_max_N, dt_s)


def _thrust_dip(cfg: Config) -> tuple[float, float, float]:
    """The thrust dip stress (OURS; ``[disturbance] thrust_dip_*``): from and to (s), and the most thrust (N) the
    plant gives in between; (inf, inf, inf) without one."""
    dd = cfg.disturbance
    if dd.thrust_dip_fraction >= 1.0:
        return math.inf, math.inf, math.inf
    return (dd.thrust_dip_start_s, dd.thrust_dip_start_s + dd.thrust_dip_duration_s,
            dd.thrust_dip_fraction * cfg.plant.thrust_max_N)


class PlantInputs:
    """What the plant is given each step: the controller's thrust and torques (``[scenario] output = "torque"``), or
    the setpoint the service would send for them, held until the next controller step, through the autopilot's inner
    loop (:func:`autopilot_inner_loop`); the thrust capped by the thrust dip stress (:func:`_thrust_dip`)."""

    def __init__(self, cfg: Config, dt_s: float):
        self.encoder, self.autopilot = autopilot_inner_loop(cfg, dt_s)
        self.envelope = cfg.envelope  # the file's floors, which [tuning] auto raises from
        self.dip_from, self.dip_to, self.dip_N = _thrust_dip(cfg)
        self.wire = None

    def command(self, t_s: float, out, state: VehicleState, ctrl=None) -> None:
        """A controller step's output ``out`` for ``state``: encoded as the service does (its time_boot_ms = t);
        then [tuning] auto's new position floors, if its last fit raised them, given to ``ctrl``."""
        if self.encoder is not None:
            self.wire = self.encoder.encode(int(round(t_s * 1000.0)), out, state)
            tuner = self.encoder.tuner
            if tuner is not None and tuner.floors_due and ctrl is not None:
                tuner.apply_floors(ctrl, self.envelope)

    def report(self) -> dict:
        """summary.json keys of the encoder: ``tuning`` ([tuning] auto's fits and lead), when it ran."""
        tuner = None if self.encoder is None else self.encoder.tuner
        return {} if tuner is None else {"tuning": tuner.report()}

    def __call__(self, t_s: float, x: np.ndarray, out) -> tuple:
        """(thrust N, torques N m) for the plant step at ``t_s`` from state ``x``, the last output being ``out``."""
        if self.autopilot is None:
            thrust_N, torque = out.thrust_N, out.torque_N_m
        else:
            w = self.wire
            thrust_N, torque = self.autopilot.step(x, w.q_wxyz, w.rates_frd_rad_s, w.thrust01)
        return (min(thrust_N, self.dip_N) if self.dip_from <= t_s < self.dip_to else thrust_N), torque


def run_simulation(cfg: Config, controller: str = "ssnn-appc", duration_s: float | None = None,
                   progress: bool = True, should_stop: Callable[[], bool] | None = None,
                   reference: ReferenceSource | None = None,
                   disturbance: Disturbance | None = None, mission: Mission | None = None) -> SimulationResult:
    """Fly a mission offline (by default ``[scenario] mission``, the paper's reference (64); disturbance (65)).

    The mission starts at t = 0 from the scenario's initial state, within ``[limits]`` (MissionError otherwise), and
    the run lasts ``duration_s`` (default: until the mission's end or land marker, or ``[scenario] duration_s`` for
    a mission without an end). A ``reference`` (any ReferenceSource) replaces the mission.

    The controller is built from ``cfg.model`` (what it believes), the plant from ``cfg.plant`` (what the vehicle
    is). With [noise] on, the controller is given the estimate of :mod:`offboard.model.noise` (late, drifting,
    noisy) at the stream's rate and jitter, and its output is held until its next step: the next estimate, or
    with ``[estimator] fast_step_hz`` its own next step on the predicted state. The metrics' errors are the true
    ones. ``[scenario] output`` "attitude" / "rates": the plant flies the autopilot's answer (:class:`PlantInputs`).
    ``reference``, ``disturbance`` replace the configured ones; ``should_stop`` ends the run, keeping the data.
    With ``[supervisor] enabled`` the supervisor (:mod:`offboard.supervisor`) judges every step: it may re-open
    envelopes, and a hand-over ends the run at that step (its setpoint is recorded but never applied)."""
    sc, dt, x0 = cfg.scenario, cfg.scenario.dt_s, initial_state(cfg.scenario)
    cfg, source, name, duration, origin = _what_to_fly(cfg, x0, reference, mission, duration_s)
    n_steps = int(round(duration / dt))
    ctrl, fast_steps = _controller(cfg, controller, dt)
    sup = make_supervisor(cfg, ctrl, origin)
    dist = disturbance if disturbance is not None else disturbance_from_config(cfg)
    plant = QuadrotorPlant(PlantParams.from_model(cfg.plant), x0, dt, dist)
    noise, schedule = MeasurementNoise(cfg.noise, dt) if cfg.noise.enabled else None, StateSchedule(cfg.noise, dt)
    ref, state, inputs = Reference(), VehicleState.from_vector(plant.x), PlantInputs(cfg, dt)
    # a log row per ~log_decimation plant steps, whatever the state rate
    decimation = max(1, int(round(sc.log_decimation / min(schedule.period_steps, fast_steps or float("inf")))))
    rec = FlightRecorder(n_steps, decimation, ctrl.internals,
                         truth=lambda t, out: plant.lumped_disturbance(out.thrust_N, out.torque_N_m, dist(t)))
    bar = Progress(f"simulate {controller}", duration, progress)
    completed, reason, seen = True, "", getattr(ctrl, "seen", None)
    perf, wall0 = time.perf_counter_ns, time.perf_counter()
    k, next_k, out, last_k = 0, 0, None, 0
    try:
        for k in range(n_steps):
            t = k * dt
            step_now = fast_steps > 0 and (out is None or k - last_k >= fast_steps)
            if k >= next_k:  # a new estimate: a controller step (fast_step_hz: taken, for the next fast step)
                state.set_from_vector(plant.x if noise is None else noise.measure(plant.x, t))
                next_k = k + schedule.next_gap_steps()
                step_now = step_now or not fast_steps
                if fast_steps:
                    ctrl.measure(t, state)
            if step_now:  # its output is held until the next step (fast_step_hz: on the predicted state)
                source.sample(t, ref)
                t0 = perf()
                out = ctrl.predict_step(t, ref) if fast_steps else None
                if out is None:  # (fast_step_hz: no good estimate to predict from: the cascade's own guard)
                    out = ctrl.update(t, state, ref)
                last_k = k
                # the error of what the controller acted on (a front end's state, or the estimate): true metrics
                err = (seen.to_vector() - plant.x) if seen is not None else None if noise is None else noise.last
                rec.add(t, state, ref, out, perf() - t0, err)
                inputs.command(t, out, state, ctrl)
                if sup is not None and sup.step(t, state, ref, out) is not None:
                    h = sup.handover
                    reason = f"handed over to the autopilot at t={t:.3f}s ({h.kind}: {h.reason})"
                    break
            plant.step(*inputs(t, plant.x, out))
            if noise is not None:
                noise.observe(plant.x)
            if not np.all(np.isfinite(plant.x)):
                completed, reason = False, f"plant state became non-finite at t={t:.3f}s"
                break
            if k % 500 == 0:
                bar.update(t)
                if should_stop is not None and should_stop():
                    completed, reason = False, f"stopped by user at t={t:.3f}s"
                    break
    except KeyboardInterrupt:
        completed, reason = False, f"interrupted at t={k * dt:.3f}s"
    if completed:
        bar.update(duration)
    bar.done()
    return rec.result(RunInfo(controller, cfg, duration, dt, name), completed=completed, reason=reason,
                      wall_s=time.perf_counter() - wall0, diverged=reason.startswith("plant"),
                      supervision=None if sup is None else sup.report(), extra=inputs.report(),
                      simplex=ctrl.report() if hasattr(ctrl, "switches") else None)

