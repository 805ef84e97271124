"""What a flight records, offline or over MAVLink: one recorder, one log row, one :class:`SimulationResult`.

The offline loop (:func:`offboard.sim.run_simulation`) and the service's flight loop record the same things in the
same shapes, so ``summary.json`` and ``controller.csv`` (docs/design.md §8) mean the same for both:

* full-rate histories for the metrics: time, position and attitude errors, saturation flags, neuron counts and the
  controller's step time;
* a row of :data:`LOG_COLUMNS` (every internal) for ``controller.csv`` and the figures: every ``decimation``-th step
  (offline, where the steps are the fixed plant step), or with ``log_period_s`` the first step at or after each
  multiple of it on the flight's own clock (the service, whose steps follow the vehicle's state messages: its
  rows are then at the stated rate of vehicle time however fast or slow the loop runs, and never more often).

The recorder grows when a flight runs longer than planned (offboard re-entries restart the reference clock), so
it never drops data; with the right size hint (the offline loop knows its step count) it never grows at all.

A service flight may last any time, so its recorder is *bounded* (``spool=PATH``): the full-rate
histories are folded into :class:`~offboard.metrics.RunningMetrics` every ``CHUNK_STEPS`` steps and forgotten, and
the log rows are appended every ``LOG_CHUNK_ROWS`` rows to a binary spool beside the ``spool`` path (``.f64``: the
rows' float64 values as they are, a copy of bytes), which :meth:`FlightRecorder.result` turns into the ``spool`` file,
controller.csv's text, chunk by chunk after the flight (formatting a row's 110 values as text costs some
60 us, 6 us a step of a 1 kHz loop at decimation 10; writing their bytes costs next to nothing). Its memory is then the
same after a minute or a day; the summary metrics are the same (see :mod:`offboard.metrics` for the one
approximation), and so is the text, byte for byte.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .config import Config
from .supervision import SupervisionReport
from .control.types import (ATTITUDE_AXES, AXES, CHANNELS, POSITION_AXES, ControlOutput, Internals, Reference,
                            VehicleState)
from .metrics import RunningMetrics

__all__ = ["LOG_COLUMNS", "SimulationResult", "RunInfo", "FlightRecorder", "log_row", "CHUNK_STEPS", "LOG_CHUNK_ROWS"]

CHUNK_STEPS = 8192  # a bounded recorder folds its full-rate histories into the metrics this often
# ... and appends its log rows to the binary spool this often (14 KB of bytes)
LOG_CHUNK_ROWS = 16
TEXT_CHUNK_ROWS = 4096  # rows turned into controller.csv's text at a time after the flight (3.6 MB of floats)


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
_D_TRUE = [LOG_COLUMNS.index(c) for c in _cols("d_true", AX6)]
_ROW_FORMAT = ",".join(["%.9g"] * len(LOG_COLUMNS)) + "\n"  # one controller.csv row, as np.savetxt writes it


@dataclass
class SimulationResult:
    """A recorded run, offline or flown: what :func:`offboard.runlog.write_run` turns into a run folder."""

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
    extra: dict = field(default_factory=dict)  # more summary.json keys (the service's link statistics)
    mission: str = "paper"  # what was flown (the reference's name), summary.json "mission"
    supervision: SupervisionReport | None = None  # recoveries and hand-over; None: no supervisor ran
    # the Simplex switch's report (issue 21, offboard.control.simplex): the safety controller's seconds, its
    # switches and their reasons; None: no Simplex ran
    simplex: dict | None = None
    # the controller's own envelope widenings per axis (Internals ``contained``, ``floored``; OURS); None: not kept
    contained: np.ndarray | None = None
    floored: np.ndarray | None = None
    violations_unwidened: np.ndarray | None = None  # (6,) Internals ``violations_unwidened``; None: = violations
    # a bounded recorder's run: the metrics folded so far (the histories above then hold only the last chunk) and
    # the file controller.csv's rows were streamed to (``log`` is then empty)
    metrics: RunningMetrics | None = None
    log_path: Path | None = None


@dataclass(frozen=True)
class RunInfo:
    """What a run was, as :class:`SimulationResult` keeps it (the fields of the same names): the controller's name,
    the configuration, the run's duration and step (s) and the mission flown."""

    controller: str
    cfg: Config
    duration_s: float
    dt_s: float
    mission: str = "paper"


def _widenings(ins: Internals) -> dict:
    """The controller's own envelope widenings of a run (SimulationResult ``contained``, ``floored``,
    ``violations_unwidened``), copied out of its internals."""
    unwidened = ins.violations_unwidened
    return {"contained": ins.contained.copy(), "floored": ins.floored.copy(),
            "violations_unwidened": None if unwidened is None else unwidened.copy()}


def log_row(t_s: float, state: VehicleState, ref: Reference, out: ControlOutput, d_true: np.ndarray) -> np.ndarray:
    """One row of :data:`LOG_COLUMNS`. ``out.internals`` must be current (call ``ctrl.internals()`` first)."""
    ins = out.internals
    return np.concatenate([
        [t_s], state.position_m, state.velocity_m_s, state.euler_rad, state.euler_rate_rad_s, ref.position_m,
        ins.position_error_m, ins.velocity_error_m_s, ins.attitude_error_rad, ins.rate_error_rad_s,
        out.desired_euler_rad, ins.desired_euler_filtered_rad,
        ins.rho, ins.eps, ins.delta_u, ins.filter_error, ins.eta_hat,
        [out.thrust_demand_N, out.thrust_N], out.torque_demand_N_m, out.torque_N_m, out.saturated.astype(float),
        out.euler_rate_command_rad_s,
        ins.neurons, ins.splits, ins.prunes, ins.weight_norm,
        ins.d_hat, d_true, ins.mu_hat,
        [ins.violations.sum(), ins.nonfinite_events],
    ])


class FlightRecorder:
    """Records one controller's steps; :meth:`result` builds the :class:`SimulationResult`.

    ``internals`` is the controller's ``internals()``: called only on logged steps, because bringing every
    internal up to date costs more than a step. ``truth(t_s, out)`` gives the lumped disturbance D the plant really
    felt, for the ``d_true`` columns; without it (a real or remote vehicle: nobody knows) they are NaN, and NaN there
    does not count as a non-finite value. ``spool`` (a file path) makes the recorder bounded (module docstring);
    its metrics then need ``cfg`` (the disturbance jump and the tracking rule).
    """

    def __init__(self, n_hint: int, decimation: int, internals: Callable[[], Internals],
                 truth: Callable[[float, ControlOutput], np.ndarray] | None = None, spool: Path | None = None,
                 cfg: Config | None = None, log_period_s: float | None = None):
        self.spool = Path(spool) if spool is not None else None
        if log_period_s is not None and not log_period_s > 0:
            raise ValueError(f"log_period_s must be > 0, got {log_period_s}")
        self.log_period_s = log_period_s
        self._next_log_s = -np.inf  # (log_period_s) the clock time of the next row
        n = max(int(n_hint), 1) if self.spool is None else CHUNK_STEPS
        self.decimation = int(decimation)
        self.internals = internals
        self.truth = truth
        self.n = 0  # steps recorded
        self._base = 0  # steps folded into the metrics and forgotten (bounded recorder)
        self.t = np.zeros(n)
        self.e_pos = np.zeros((n, 3))
        self.e_att = np.zeros((n, 3))
        self.sat = np.zeros((n, 4), dtype=bool)
        self.neurons = np.zeros((n, 2), dtype=np.int64)
        self.step_ns = np.zeros(n, dtype=np.int64)
        rows = n // self.decimation + 1 if self.spool is None else LOG_CHUNK_ROWS
        self.log = np.zeros((rows, len(LOG_COLUMNS)))
        self.rows = 0  # rows of self.log filled
        self.rows_written = 0  # rows appended to the spool file
        self._no_truth = np.full(6, np.nan)
        self.metrics = None
        self._last = None  # (t, e_pos, e_att) of the last step folded (bounded recorder)
        self._spool_file = None
        self._log_finite = True  # every row was finite where it must be (bounded: found after the flight)
        if self.spool is not None:
            if cfg is None:
                raise ValueError("a bounded recorder (spool) needs cfg for its metrics")
            self.metrics = RunningMetrics(cfg.disturbance.jump_s, cfg.outcome.lost_threshold_m, cfg.outcome.settle_s,
                                          cfg.outcome.tracked_max_error_m, cfg.outcome.startup_lost_threshold_m)
            self.binary_spool = self.spool.with_name(self.spool.name + ".f64")
            self._spool_file = open(self.binary_spool, "wb")

    def add(self, t_s: float, state: VehicleState, ref: Reference, out: ControlOutput, step_ns: int,
            sensor_error: np.ndarray | None = None) -> None:
        """Record one step: ``state`` and ``ref`` are what the controller was given, ``out`` what it returned.

        ``sensor_error`` (offline with [noise]: measured - true 12-vector state) is taken out of the errors of the
        metrics, so they are the true errors; controller.csv keeps what the controller saw."""
        k = self.n - self._base
        if k >= len(self.t):
            self._grow() if self.spool is None else self._fold()
            k = self.n - self._base
        ins = out.internals
        self.t[k] = t_s
        self.e_pos[k] = ins.position_error_m
        self.e_att[k] = ins.attitude_error_rad
        if sensor_error is not None:
            self.e_pos[k] -= sensor_error[0:3]
            self.e_att[k] -= sensor_error[6:9]
        self.sat[k] = out.saturated
        self.neurons[k] = ins.neurons
        self.step_ns[k] = step_ns
        if self._logs(t_s):
            self.internals()
            if self.rows >= len(self.log):
                if self.spool is None:
                    self.log = np.concatenate([self.log, np.zeros_like(self.log)])
                else:
                    self._flush_rows()
            d_true = self.truth(t_s, out) if self.truth is not None else self._no_truth
            self.log[self.rows] = log_row(t_s, state, ref, out, d_true)
            self.rows += 1
        self.n += 1

    def _logs(self, t_s: float) -> bool:
        """Whether the step at ``t_s`` gets a log row (module docstring)."""
        period = self.log_period_s
        if period is None:
            return self.n % self.decimation == 0
        tol = 1e-6 * period  # (a clock in whole ms, or k * dt, lands on the multiple within rounding)
        if t_s + tol < self._next_log_s - period:  # the clock went back (a re-entry restarts it): start again
            self._next_log_s = -np.inf
        if t_s + tol < self._next_log_s:
            return False
        self._next_log_s = (np.floor(t_s / period + 1e-6) + 1.0) * period
        return True

    def _grow(self) -> None:
        """Double the full-rate histories (amortised O(1) per step)."""
        self.t, self.e_pos, self.e_att, self.sat, self.neurons, self.step_ns = (
            np.concatenate([a, np.zeros_like(a)])
            for a in (self.t, self.e_pos, self.e_att, self.sat, self.neurons, self.step_ns))

    def _fold(self) -> None:
        """Bounded: fold the held steps into the metrics and start the chunk again."""
        k = self.n - self._base
        self.metrics.fold(self.t[:k], self.e_pos[:k], self.e_att[:k], self.sat[:k], self.neurons[:k],
                          self.step_ns[:k])
        self._last = (self.t[k - 1], self.e_pos[k - 1].copy(), self.e_att[k - 1].copy()) if k else None
        self._base = self.n

    def _flush_rows(self) -> None:
        """Bounded: append the held log rows to the binary spool (their float64 bytes; checked after the flight)."""
        if self.rows:
            self._spool_file.write(self.log[:self.rows].tobytes())
        self.rows_written += self.rows
        self.rows = 0

    def _write_text(self) -> None:
        """Bounded, after the flight: the binary spool as controller.csv's text in the ``spool`` file (np.savetxt's
        text: ``%.9g``, ",", formatted in one ``%`` per chunk), each value checked finite where it must be (not
        ``d_true`` without a truth), then the binary spool deleted."""
        width = len(LOG_COLUMNS)
        checked = np.ones(width, dtype=bool)
        if self.truth is None:
            checked[_D_TRUE] = False
        with open(self.binary_spool, "rb") as src, open(self.spool, "w") as dst:
            dst.write(",".join(LOG_COLUMNS) + "\n")
            while chunk := src.read(TEXT_CHUNK_ROWS * width * 8):
                rows = np.frombuffer(chunk, dtype=np.float64).reshape(-1, width)
                self._log_finite = self._log_finite and bool(np.isfinite(rows[:, checked]).all())
                dst.write((_ROW_FORMAT * len(rows)) % tuple(rows.ravel().tolist()))
        self.binary_spool.unlink()

    @property
    def last_t_s(self) -> float | None:
        k = self.n - self._base
        if k:
            return float(self.t[k - 1])
        return float(self._last[0]) if self.n else None

    def result(self, run: RunInfo, *, completed: bool, reason: str = "", wall_s: float = 0.0, diverged: bool = False,
               extra: dict | None = None, supervision: SupervisionReport | None = None,
               simplex: dict | None = None) -> SimulationResult:
        """The run as recorded. ``diverged``: the run stopped because the plant state became non-finite.
        ``supervision``: the supervisor's report (``Supervisor.report()``), if one ran. A bounded recorder's spool
        file is complete (and closed) after this; the result names it in ``log_path``."""
        ins = self.internals()
        if self.spool is not None:
            return self._bounded_result(ins, controller=run.controller, cfg=run.cfg, duration_s=run.duration_s,
                                        dt_s=run.dt_s, completed=completed, reason=reason, wall_s=wall_s,
                                        diverged=diverged, extra=extra, mission=run.mission, supervision=supervision,
                                        simplex=simplex)
        n, log = self.n, self.log[:self.rows]
        checked = log if self.truth is not None else np.delete(log, _D_TRUE, axis=1)
        nonfinite = diverged or ins.nonfinite_events > 0 or not bool(np.all(np.isfinite(checked)))
        return SimulationResult(
            controller=run.controller, cfg=run.cfg, duration_s=run.duration_s, dt_s=run.dt_s, completed=completed,
            nonfinite=nonfinite, time_s=self.t[:n], position_error_m=self.e_pos[:n],
            attitude_error_rad=self.e_att[:n], saturated=self.sat[:n], neurons=self.neurons[:n],
            step_time_ns=self.step_ns[:n], log=log, violations=ins.violations.copy(),
            nonfinite_events=int(ins.nonfinite_events), splits=(int(ins.splits[0]), int(ins.splits[1])),
            prunes=(int(ins.prunes[0]), int(ins.prunes[1])), stop_reason=reason, wall_s=wall_s,
            extra=dict(extra or {}), mission=run.mission, supervision=supervision, simplex=simplex,
            **_widenings(ins))

    def _bounded_result(self, ins: Internals, *, cfg: Config, diverged: bool, extra, reason: str,
                        **kw) -> SimulationResult:
        k = self.n - self._base
        held = (self.t[:k].copy(), self.e_pos[:k].copy(), self.e_att[:k].copy(), self.sat[:k].copy(),
                self.neurons[:k].copy(), self.step_ns[:k].copy())
        if k:
            self._fold()
        if self._spool_file is not None:
            self._flush_rows()
            self._spool_file.close()
            self._spool_file = None
            self._write_text()  # (also finds whether every row was finite)
        nonfinite = diverged or ins.nonfinite_events > 0 or not self._log_finite
        return SimulationResult(
            cfg=cfg, nonfinite=nonfinite, time_s=held[0], position_error_m=held[1], attitude_error_rad=held[2],
            saturated=held[3], neurons=held[4], step_time_ns=held[5], log=np.zeros((0, len(LOG_COLUMNS))),
            violations=ins.violations.copy(), nonfinite_events=int(ins.nonfinite_events),
            splits=(int(ins.splits[0]), int(ins.splits[1])), prunes=(int(ins.prunes[0]), int(ins.prunes[1])),
            stop_reason=reason, extra=dict(extra or {}), metrics=self.metrics, log_path=self.spool,
            **_widenings(ins), **kw)

    def discard(self) -> None:
        """Close and delete a bounded recorder's spool file (nothing was flown worth a run folder)."""
        if self._spool_file is not None:
            self._spool_file.close()
            self._spool_file = None
        if self.spool is not None:
            for path in (self.spool, self.binary_spool):
                if path.exists():
                    path.unlink()
