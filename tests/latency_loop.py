"""An in-process delayed link (issue 10, the latency path without wall clocks): the paper's plant, the service's
latency compensator and a controller in one loop, with the states ``delay_steps`` control periods late at the
controller and its setpoints ``delay_steps`` periods late at the vehicle, both counted in steps of the one clock.

The compensator is the service's own (:class:`offboard.service.latency.LatencyCompensator`), fed as the session feeds
it: each state's ``time_boot_ms`` against the local clock on arrival, and TIMESYNC answers whose round trip is two
delays. Attitude output goes through simbridge's attitude and rate loops (:mod:`simbridge.inner_loop`), as the
built-in vehicle flies it. Nothing here reads a wall clock: the local clock is the step count (plus a fixed offset,
as two machines' clocks differ), so the result is the same on any machine at any load.
"""

from __future__ import annotations

import collections
import math
import random

import numpy as np

from offboard.config import Config
from offboard.control.registry import make_controller
from offboard.control.types import Reference, VehicleState
from offboard.mission import load_mission, start_mission
from offboard.model import frames
from offboard.model.plant import PlantParams, QuadrotorPlant
from offboard.model.scenario import disturbance_from_config, initial_state
from offboard.service.latency import LatencyCompensator
from offboard.service.setpoints import OutputMode
from simbridge.inner_loop import AttitudeRateController

CLOCK_OFFSET_S = 1234.5  # the local clock's zero is not the vehicle's
ATTITUDE_LOOP_DIVIDER = 4  # simbridge's (simbridge/autopilot/behaviours.py): attitude loop at 250 Hz, rates at 1 kHz


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1)))) if len(e) else float("nan")


def delayed_flight(cfg: Config, output: str, delay_steps: int, duration_s: float, controller: str = "ssnn-appc",
                   loss: float = 0.0, seed: int = 0):
    """Fly the paper mission for ``duration_s`` over a link of ``delay_steps`` periods each way that loses each
    state, setpoint and TIMESYNC with probability ``loss`` (seeded). Returns a dict:
    RMS of the true position error over 10-30 s and 40-60 s (the part flown), the largest error after 1 s, whether
    the flight stayed finite and bounded, and the compensator's report."""
    dt = cfg.scenario.dt_s
    mode = OutputMode(output)
    x0 = initial_state(cfg.scenario)
    plant = QuadrotorPlant(PlantParams.from_model(cfg.plant), x0, dt, disturbance_from_config(cfg))
    ctrl = make_controller(controller, cfg)
    source = start_mission(load_mission("paper"), cfg, 0.0, x0[0:3], x0[3:6], float(x0[8]))
    comp = LatencyCompensator(cfg, mode, lockstep=False)
    inner = AttitudeRateController(cfg.plant.inertia_kg_m2, cfg.plant.torque_max_N_m)
    up: collections.deque = collections.deque()  # (arrival step, vehicle ms, 12-state)
    down: collections.deque = collections.deque()  # (arrival step, thrust N, torque, q_sp)
    answers: collections.deque = collections.deque()  # TIMESYNC (arrival step, tc1, ts1)
    meas, ref, ref_ahead = VehicleState(), Reference(), Reference()
    applied = (cfg.model.mass_kg * cfg.model.gravity_m_s2, np.zeros(3), None)
    rate_sp = np.zeros(3)
    errors, n_steps, bounded = [], int(round(duration_s / dt)), True
    rng = random.Random(seed)
    kept = (lambda: loss <= 0.0 or rng.random() >= loss)
    for k in range(n_steps):
        now = CLOCK_OFFSET_S + k * dt
        if kept():
            up.append((k + delay_steps, k, plant.x.copy()))
        ts1 = comp.estimator.request_due(now)
        if ts1 is not None and kept():  # the vehicle answers at k + delay with its clock; we hear it at k + 2 delay
            answers.append((k + 2 * delay_steps, int((k + delay_steps) * dt * 1e9) + 1, ts1))
        while answers and answers[0][0] <= k:
            _, tc1, ts1 = answers.popleft()
            comp.estimator.on_timesync(tc1, ts1, now)
        fresh = None
        while up and up[0][0] <= k:
            fresh = up.popleft()
            comp.estimator.on_state(fresh[1], now)
        if fresh is not None:
            _, ms, x = fresh
            meas.set_from_vector(x)
            t = ms * dt
            h = comp.prepare(meas, ms, now)
            st, r = meas, source.sample(t, ref)
            if h > 0.0:
                st, r = comp.state, source.sample(t + h, ref_ahead)
            out = ctrl.update(t + h, st, r)
            comp.sent(now, out)
            q_sp = tuple(frames.paper_euler_to_ned_quaternion(out.desired_euler_rad))
            if kept():
                down.append((k + delay_steps, float(out.thrust_N), out.torque_N_m.copy(), q_sp))
        while down and down[0][0] <= k:
            _, f, tq, q_sp = down.popleft()
            applied = (f, tq, q_sp)
        f, tq, q_sp = applied
        if mode is not OutputMode.TORQUE and q_sp is not None:
            if k % ATTITUDE_LOOP_DIVIDER == 0:
                rate_sp = inner.attitude_to_rates(tuple(frames.paper_euler_to_ned_quaternion(plant.x[6:9])), q_sp)
            tq = inner.rates_to_torque(plant.x[6:9], plant.x[9:12], rate_sp, dt)
        plant.step(f, tq)
        source.sample(k * dt + dt, ref)
        errors.append(plant.x[0:3] - ref.position_m)
        if not np.all(np.isfinite(plant.x)) or float(np.linalg.norm(errors[-1])) > 100.0:
            bounded = False
            break
    e = np.asarray(errors)
    t_end = np.arange(1, len(e) + 1) * dt
    win = (lambda a, b: e[(t_end >= a) & (t_end < b)])
    return {"rms_10_30": _rms(win(10.0, 30.0)), "rms_40_60": _rms(win(40.0, 60.0)),
            "max_after_1s": float(np.max(np.linalg.norm(win(1.0, math.inf), axis=1))) if len(e) > 1000 else 0.0,
            "bounded": bounded, "flown_s": len(e) * dt, "latency": comp.report()}
