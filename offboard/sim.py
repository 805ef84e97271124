"""Offline closed loop: the paper's plant and a controller stepped in one process, no I/O on the hot path.

This is the reference the MAVLink loop must reproduce (DESIGN 3). ``run_simulation`` returns a
:class:`SimulationResult` with full-rate error histories (for the metrics), a decimated log of every internal
(for ``controller.csv`` and the figures) and the per-step controller time.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .config import Config
from .control.registry import make_controller
from .control.types import ATTITUDE_AXES, AXES, CHANNELS, POSITION_AXES, Reference, VehicleState
from .model.plant import PlantParams, QuadrotorPlant
from .model.scenario import (Disturbance, ReferenceSource, disturbance_from_config, initial_state,
                             reference_from_config)

__all__ = ["run_simulation", "SimulationResult", "LOG_COLUMNS"]

def _cols(prefix: str, names) -> list[str]:
    return [f"{prefix}_{n}" for n in names]


XYZ, EUL, AX6, CH4 = POSITION_AXES, ATTITUDE_AXES, AXES, CHANNELS

# controller.csv columns, in order (units in docs/telemetry: m, m/s, rad, rad/s, N, N m)
LOG_COLUMNS: list[str] = (
    ["t_s"]
    + _cols("pos", XYZ) + _cols("vel", XYZ) + _cols("euler", EUL) + _cols("euler_rate", EUL)
    + _cols("ref_pos", XYZ)
    + _cols("e_pos", XYZ) + _cols("e_vel", XYZ) + _cols("e_att", EUL) + _cols("e_rate", EUL)
    + _cols("euler_d", EUL) + _cols("euler_d_filt", EUL)
    + _cols("rho", AX6) + _cols("eps", AX6) + _cols("delta_u", CH4)
    + _cols("xi", AX6) + _cols("eta_hat", AX6)
    + ["thrust_demand_N", "thrust_N"] + _cols("torque_demand", EUL) + _cols("torque", EUL) + _cols("sat", CH4)
    + _cols("rate_cmd", EUL)
    + ["neurons_pos", "neurons_att", "splits_pos", "splits_att", "prunes_pos", "prunes_att",
       "wnorm_pos", "wnorm_att"]
    + _cols("d_hat", AX6) + _cols("d_true", AX6) + _cols("mu_hat", AX6)  # d_true: lumped D = f + d of (44)
    + ["violations_total", "nonfinite_events"]
)


@dataclass
class SimulationResult:
    controller: str
    cfg: Config
    duration_s: float
    dt_s: float
    completed: bool
    nonfinite: bool
    time_s: np.ndarray  # full rate
    position_error_m: np.ndarray  # (N, 3)
    attitude_error_rad: np.ndarray  # (N, 3)
    saturated: np.ndarray  # (N, 4) bool
    neurons: np.ndarray  # (N, 2)
    step_time_ns: np.ndarray  # (N,)
    log: np.ndarray  # (rows, len(LOG_COLUMNS))
    violations: np.ndarray  # (6,) per axis
    nonfinite_events: int
    splits: tuple[int, int] = (0, 0)
    prunes: tuple[int, int] = (0, 0)
    stop_reason: str = ""
    wall_s: float = 0.0
    extra: dict = field(default_factory=dict)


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


def run_simulation(cfg: Config, controller: str = "ssnn-appc", duration_s: float | None = None,
                   progress: bool = True, should_stop: Callable[[], bool] | None = None,
                   reference: ReferenceSource | None = None,
                   disturbance: Disturbance | None = None) -> SimulationResult:
    """Fly the configured scenario offline (by default the paper's: reference (64), disturbance (65)).

    ``reference`` and ``disturbance`` replace the configured ones. ``should_stop`` (e.g. Ctrl-C flag) ends the run
    early, keeping the data."""
    sc = cfg.scenario
    dt = sc.dt_s
    duration = sc.duration_s if duration_s is None else float(duration_s)
    if not duration > 0:
        raise ValueError("duration must be > 0")
    n_steps = int(round(duration / dt))
    ctrl = make_controller(controller, cfg)
    dist = disturbance if disturbance is not None else disturbance_from_config(cfg)
    source = reference if reference is not None else reference_from_config(cfg)
    plant = QuadrotorPlant(PlantParams.from_model(cfg.model), initial_state(sc), dt, dist)
    ref = Reference()
    state = VehicleState.from_vector(plant.x)

    dec = sc.log_decimation
    log = np.zeros((n_steps // dec + 1, len(LOG_COLUMNS)))
    t_hist = np.arange(n_steps) * dt
    e_pos = np.zeros((n_steps, 3))
    e_att = np.zeros((n_steps, 3))
    sat = np.zeros((n_steps, 4), dtype=bool)
    neurons = np.zeros((n_steps, 2), dtype=np.int64)
    step_ns = np.zeros(n_steps, dtype=np.int64)
    bar = Progress(f"simulate {controller}", duration, progress)
    completed, reason, rows = True, "", 0
    perf = time.perf_counter_ns
    wall0 = time.perf_counter()
    k = 0
    try:
        for k in range(n_steps):
            t = k * dt
            source.sample(t, ref)
            x = plant.x
            state.set_from_vector(x)
            t0 = perf()
            out = ctrl.update(t, state, ref)
            step_ns[k] = perf() - t0
            ins = out.internals
            e_pos[k] = ins.position_error_m
            e_att[k] = ins.attitude_error_rad
            sat[k] = out.saturated
            neurons[k] = ins.neurons
            if k % dec == 0:
                ctrl.internals()
                log[rows] = _log_row(t, x, ref, out, plant.lumped_disturbance(out.thrust_N, out.torque_N_m, dist(t)))
                rows += 1
            plant.step(out.thrust_N, out.torque_N_m)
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
    n_done = k + 1 if completed or reason.startswith("plant") else k
    if completed:
        bar.update(duration)
    bar.done()
    ins = ctrl.internals()
    log_arr = log[:rows]
    nonfinite = (not completed and reason.startswith("plant")) or ins.nonfinite_events > 0 or \
        not bool(np.all(np.isfinite(log_arr)))
    return SimulationResult(
        controller=controller, cfg=cfg, duration_s=duration, dt_s=dt, completed=completed, nonfinite=nonfinite,
        time_s=t_hist[:n_done], position_error_m=e_pos[:n_done], attitude_error_rad=e_att[:n_done],
        saturated=sat[:n_done], neurons=neurons[:n_done], step_time_ns=step_ns[:n_done], log=log_arr,
        violations=ins.violations.copy(), nonfinite_events=int(ins.nonfinite_events),
        splits=(int(ins.splits[0]), int(ins.splits[1])), prunes=(int(ins.prunes[0]), int(ins.prunes[1])),
        stop_reason=reason, wall_s=time.perf_counter() - wall0)


def _log_row(t, x, ref, out, d_true) -> np.ndarray:
    ins = out.internals
    wn = ins.weight_norm
    return np.concatenate([
        [t], x, ref.position_m,
        ins.position_error_m, ins.velocity_error_m_s, ins.attitude_error_rad, ins.rate_error_rad_s,
        out.desired_euler_rad, ins.desired_euler_filtered_rad,
        ins.rho, ins.eps, ins.delta_u, ins.filter_error, ins.eta_hat,
        [out.thrust_demand_N, out.thrust_N], out.torque_demand_N_m, out.torque_N_m, out.saturated.astype(float),
        out.euler_rate_command_rad_s,
        ins.neurons, ins.splits, ins.prunes, wn,
        ins.d_hat, d_true, ins.mu_hat,
        [ins.violations.sum(), ins.nonfinite_events],
    ])
