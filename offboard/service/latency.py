"""The link's latency: measured from the vehicle's clock and TIMESYNC, reported, and compensated by
predicting the state forward with the controller's model.

**Measured.** Two clocks are compared, the vehicle's (``time_boot_ms`` of its state messages; TIMESYNC's ``tc1``) and
ours (``time.monotonic``):

* every accepted ATTITUDE gives an *offset* o = (local arrival time) - (time_boot_ms). Its minimum over the last
  ``[service] latency_window_s`` belongs to the fastest message of the window; the current offset minus that minimum
  is the *excess*: how much later than the fastest this state arrived (queueing, a late loop). An excess beyond
  ``latency_max_ms`` is not believed to be the link: the vehicle's clock moved (a simulator re-anchored its clock
  after an overrun, a reboot) and the window starts again from the current offset;
* the fastest message's own delay (the *floor*) cannot be seen from one-way time stamps. Where the autopilot answers
  TIMESYNC (PX4's ``mavlink_timesync.cpp`` and ArduPilot's ``handle_timesync`` both do: ``tc1`` = its clock in ns,
  ``ts1`` echoed), the service asks ``[service] timesync_rate_hz`` times a second (``tc1`` = 0, ``ts1`` = our clock in
  ns) and the floor is half the smallest round trip of the window (the link taken to be symmetric). An autopilot that
  never answers leaves the floor at 0: then only the excess is seen and compensated.

The one-way delay of a state is floor + excess. TIMESYNC requests from the vehicle (PX4 sends them on onboard links)
are answered as MAVSDK and MAVROS do (``tc1`` = our clock in ns, ``ts1`` echoed).

**Compensated** (``[service] latency_compensation = "predict"``, the default). A state measured at vehicle time
``t`` (``S`` on our clock: time_boot_ms + minimum offset - floor) is answered by a setpoint that takes effect about
one floor after it is sent. So the controller is given the state at ``now + floor`` (horizon ``H = now + floor - S``,
at most ``latency_max_ms``), predicted by :mod:`offboard.model.predict` from the measured one with the setpoints
already sent, each from the time it takes effect (sent + floor): the model (1)-(4) of ``[model]`` with the sent thrust
and torques in torque output, or with the thrust along each setpoint's commanded attitude Theta_d (38) in attitude
and rates output (the autopilot's attitude loop holds it). The controller is stepped at ``t + H`` with the reference
of ``t + H``. The model's residual against the measured states (the disturbance the model does not know; measured
from the previous state predicted to the present one) is added as a constant acceleration, low-passed with the time
constant ``latency_residual_s`` (0: none). ``"off"`` steps on the measured state as it comes.

In lockstep the sim waits for each setpoint, so there is no delay in vehicle time: the horizon is 0, nothing is
predicted and the flight is the uncompensated one, bit for bit. Nothing here runs in lockstep but the TIMESYNC answer.
"""

from __future__ import annotations

import collections
import math
import time

import numpy as np

from ..config import Config
from ..config_schema import LATENCY_COMPENSATIONS as COMPENSATIONS
from ..control.types import ControlOutput, VehicleState
from ..model.plant import PlantParams
from ..model.predict import ATTITUDE_INPUTS, INPUT_WIDTH, TORQUE_INPUTS, StatePredictorKernel
from .setpoints import OutputMode

__all__ = ["DelayEstimator", "CommandHistory", "LatencyCompensator", "COMPENSATIONS"]

PENDING_REQUESTS = 16  # TIMESYNC requests remembered for their answer (older ones are forgotten: their answer is late)
HISTORY_ROWS = 4096  # setpoints kept for the prediction (4 s at 1 kHz; the horizon is at most latency_max_ms)
# OURS: a horizon under this is none (a tenth of the 1 ms period, and of the 1 ms resolution of time_boot_ms): a link
# without delay flies the uncompensated numbers, not ones a rounding of the clocks moved
MIN_HORIZON_S = 1e-4


class _WindowMin:
    """The minimum of (time, value) samples over the last ``window_s`` (a monotone queue: O(1) per sample)."""

    def __init__(self, window_s: float):
        self.window_s = float(window_s)
        self.q: collections.deque = collections.deque()

    def add(self, t: float, v: float) -> None:
        q = self.q
        while q and q[-1][1] >= v:
            q.pop()
        q.append((t, v))
        while q[0][0] < t - self.window_s:
            q.popleft()

    def clear(self) -> None:
        self.q.clear()

    @property
    def value(self) -> float | None:
        return self.q[0][1] if self.q else None


class DelayEstimator:
    """One-way delay of the vehicle's states (module docstring). Times are our clock's seconds, passed in."""

    def __init__(self, window_s: float = 2.0, max_s: float = 0.1, timesync_rate_hz: float = 10.0):
        self.max_s = float(max_s)
        self.period_s = 1.0 / timesync_rate_hz if timesync_rate_hz > 0 else math.inf
        self._offsets = _WindowMin(window_s)
        self._rtts = _WindowMin(max(window_s, 10.0 * self.period_s if math.isfinite(self.period_s) else 0.0))
        self.offset_s: float | None = None  # the latest state's offset (local arrival - vehicle clock)
        self.rtt_s: float | None = None  # the latest TIMESYNC round trip
        self.clock_offset_s: float | None = None  # vehicle clock - ours, from the latest TIMESYNC (symmetric link)
        self.reanchors = 0  # the vehicle's clock moved by more than max_s: the window started again
        self.timesync_sent = 0
        self.timesync_answers = 0
        self._pending: collections.deque = collections.deque(maxlen=PENDING_REQUESTS)
        self._next_request_s = -math.inf
        self.max_delay_s = 0.0  # the largest one-way delay seen (for the report)
        self._delay_sum_s, self._delay_n = 0.0, 0

    # -- the vehicle's time stamps -----------------------------------------------------------------------------
    def on_state(self, time_boot_ms: int, now_s: float) -> None:
        """An accepted state message stamped ``time_boot_ms``, read at ``now_s``."""
        o = now_s - time_boot_ms / 1000.0
        self._offsets.add(now_s, o)
        if o - self._offsets.value > self.max_s:  # the vehicle's clock moved, not the link: start again from here
            self._offsets.clear()
            self._offsets.add(now_s, o)
            self.reanchors += 1
        self.offset_s = o
        d = self.delay_s
        self.max_delay_s = max(self.max_delay_s, d)
        self._delay_sum_s += d
        self._delay_n += 1

    def restart_stats(self) -> None:
        """The report's mean and largest delay count from here (offboard entry: the flight's figures)."""
        self.max_delay_s, self._delay_sum_s, self._delay_n = 0.0, 0.0, 0

    @property
    def min_offset_s(self) -> float | None:
        return self._offsets.value

    @property
    def excess_s(self) -> float:
        """How much later than the window's fastest message the latest state arrived (0 before any)."""
        if self.offset_s is None:
            return 0.0
        return max(0.0, self.offset_s - self._offsets.value)

    @property
    def floor_s(self) -> float:
        """Half the smallest TIMESYNC round trip of the window; 0 while the autopilot has not answered."""
        rtt = self._rtts.value
        return 0.5 * rtt if rtt is not None else 0.0

    @property
    def delay_s(self) -> float:
        """The latest state's one-way delay: floor + excess."""
        return self.floor_s + self.excess_s

    def sample_time_s(self, time_boot_ms: int) -> float:
        """When (our clock) the vehicle measured the state stamped ``time_boot_ms``."""
        return time_boot_ms / 1000.0 + self._offsets.value - self.floor_s

    # -- TIMESYNC ----------------------------------------------------------------------------------------------
    def request_due(self, now_s: float) -> int | None:
        """``ts1`` (our clock, ns) of a TIMESYNC request to send now, or None if none is due."""
        if now_s < self._next_request_s or not math.isfinite(self.period_s):
            return None
        self._next_request_s = now_s + self.period_s
        ts1 = int(now_s * 1e9)
        self._pending.append(ts1)
        self.timesync_sent += 1
        return ts1

    def on_timesync(self, tc1: int, ts1: int, now_s: float) -> bool:
        """A TIMESYNC from the vehicle; True if it answered one of our requests (and was used)."""
        if tc1 <= 0 or ts1 not in self._pending:
            return False
        self._pending.remove(ts1)
        rtt = now_s - ts1 / 1e9
        if not 0.0 <= rtt < 10.0 * self.max_s + 1.0:  # an answer far too late says nothing about the link now
            return False
        self.rtt_s = rtt
        self._rtts.add(now_s, rtt)
        self.clock_offset_s = tc1 / 1e9 - 0.5 * (ts1 / 1e9 + now_s)
        self.timesync_answers += 1
        return True

    def report(self) -> dict:
        ms = (lambda v: None if v is None else round(1000.0 * v, 3))
        return {"delay_ms": ms(self.delay_s if self.offset_s is not None else None),
                "delay_mean_ms": ms(self._delay_sum_s / self._delay_n if self._delay_n else None),
                "delay_max_ms": ms(self.max_delay_s if self._delay_n else None),
                "floor_ms": ms(self.floor_s), "rtt_ms": ms(self.rtt_s),
                "clock_offset_ms": ms(self.clock_offset_s), "timesync_sent": self.timesync_sent,
                "timesync_answers": self.timesync_answers, "clock_reanchors": self.reanchors}


class CommandHistory:
    """The setpoints sent, as the schedule of inputs the vehicle applies: (time it takes effect, input row)."""

    def __init__(self, rows: int = HISTORY_ROWS):
        self.times = np.zeros(rows)
        self.inputs = np.zeros((rows, INPUT_WIDTH))
        self.n = 0

    def add(self, t_s: float, out: ControlOutput) -> None:
        if self.n and t_s < self.times[self.n - 1]:
            t_s = self.times[self.n - 1]  # (the floor shrank: keep the schedule in order)
        if self.n == len(self.times):  # full: keep the newer half (the horizon is far shorter than either)
            half = self.n // 2
            self.times[:half] = self.times[self.n - half:self.n]
            self.inputs[:half] = self.inputs[self.n - half:self.n]
            self.n = half
        k = self.n
        self.times[k] = t_s
        row = self.inputs[k]
        row[0] = out.thrust_N
        row[1:4] = out.torque_N_m
        row[4:7] = out.desired_euler_rad
        self.n += 1

    def since(self, t_s: float) -> int:
        """Index of the row in effect at ``t_s`` (0 if none is older)."""
        return max(0, int(np.searchsorted(self.times[:self.n], t_s, side="right")) - 1)

    def clear(self) -> None:
        self.n = 0


class LatencyCompensator:
    """The flight loop's side of this module: :meth:`prepare` before a step, :meth:`sent` after its setpoint."""

    def __init__(self, cfg: Config, mode: OutputMode, lockstep: bool):
        sv = cfg.service
        self.mode_name = "lockstep" if lockstep else sv.latency_compensation
        self.enabled = sv.latency_compensation == "predict" and not lockstep
        self.max_s = sv.latency_max_ms / 1000.0
        self.residual_s = sv.latency_residual_s
        self.estimator = DelayEstimator(sv.latency_window_s, self.max_s, 0.0 if lockstep else sv.timesync_rate_hz)
        kind = TORQUE_INPUTS if OutputMode(mode) is OutputMode.TORQUE else ATTITUDE_INPUTS
        self.kernel = StatePredictorKernel(PlantParams.from_model(cfg.model), kind)
        self.history = CommandHistory()
        self.state = VehicleState()  # the predicted state (valid after prepare returned > 0)
        self.d = np.zeros(6)  # the model's residual (m/s^2, rad/s^2), low-passed
        self._rows = (3, 4, 5, 9, 10, 11) if kind == TORQUE_INPUTS else (3, 4, 5)
        self._x = np.zeros(12)
        self._xp = np.zeros(12)
        self._prev: tuple[float, np.ndarray] | None = None  # (S, 12-state) of the last measured state
        self.horizon_s = 0.0
        self.steps = 0  # steps predicted
        self.capped = 0  # steps whose horizon was cut to latency_max_ms
        self.position_catch_ups = 0  # steps whose position was older than their attitude, brought to its time
        self._h_sum, self.horizon_max_s = 0.0, 0.0

    def warm_up(self) -> None:
        """Compile the predictor's kernel (or load it from numba's cache) by predicting once, the way :meth:`prepare`
        calls it, on a throwaway history; nothing of this compensator changes. Called before the vehicle
        is touched, so that no compile lands in a real-time flight (the first prediction would otherwise stall the
        loop for seconds while the vehicle flies on its last setpoint)."""
        hist = CommandHistory(rows=2)
        hist.add(0.0, ControlOutput())
        self.kernel(np.zeros(12), 0.0, 0.001, hist.times[0:hist.n], hist.inputs[0:hist.n], hist.n, np.zeros(6),
                    np.zeros(12))

    def reset(self) -> None:
        """A (re)start of the flight: forget the setpoints and the residual (the estimator keeps measuring)."""
        self.history.clear()
        self.d[:] = 0.0
        self._prev = None
        self.horizon_s = 0.0

    def prepare(self, st: VehicleState, time_boot_ms: int, now_s: float, position_ms: int | None = None) -> float:
        """The horizon H (s) for the state ``st`` stamped ``time_boot_ms``; if > 0, ``self.state`` is ``st``
        predicted by H. 0 when compensation is off, in lockstep, or before anything was measured or sent.
        ``position_ms``: the stamp of its position and velocity when older than its attitude (a vehicle that streams
        LOCAL_POSITION_NED slower than ATTITUDE): they are first brought to the attitude's time."""
        est = self.estimator
        if not self.enabled or est.min_offset_s is None:
            self.horizon_s = 0.0
            return 0.0
        s_t = est.sample_time_s(time_boot_ms)
        h = now_s + est.floor_s - s_t
        if h > self.max_s:
            h = self.max_s
            self.capped += 1
        x = self._x
        x[0:3], x[3:6], x[6:9], x[9:12] = st.position_m, st.velocity_m_s, st.euler_rad, st.euler_rate_rad_s
        hist = self.history
        if hist.n == 0 or not h >= MIN_HORIZON_S:
            self.horizon_s = 0.0
            self._prev = (s_t, x.copy())
            return 0.0
        if position_ms is not None and 0 < time_boot_ms - position_ms <= 1000.0 * self.max_s:
            s_p = est.sample_time_s(position_ms)
            i0 = hist.since(s_p)
            self.kernel(x, s_p, s_t, hist.times[i0:hist.n], hist.inputs[i0:hist.n], hist.n - i0, self.d, self._xp)
            x[0:6] = self._xp[0:6]
            self.position_catch_ups += 1
        self._update_residual(s_t, x)
        i0 = hist.since(s_t)
        self.kernel(x, s_t, s_t + h, hist.times[i0:hist.n], hist.inputs[i0:hist.n], hist.n - i0, self.d, self._xp)
        self.state.set_from_vector(self._xp)
        self.horizon_s = h
        self.steps += 1
        self._h_sum += h
        self.horizon_max_s = max(self.horizon_max_s, h)
        return h

    def _update_residual(self, s_t: float, x: np.ndarray) -> None:
        """The model's miss from the previous measured state to this one, low-passed into ``d``."""
        prev, self._prev = self._prev, (s_t, x.copy())
        if prev is None or self.residual_s <= 0.0:
            return
        s0, x0 = prev
        dt = s_t - s0
        if not 0.0 < dt <= self.max_s:
            return
        hist = self.history
        i0 = hist.since(s0)
        self.kernel(x0, s0, s_t, hist.times[i0:hist.n], hist.inputs[i0:hist.n], hist.n - i0, self.d, self._xp)
        a = min(1.0, dt / self.residual_s)
        for i in self._rows:  # state rows 3-5 (v) and 9-11 (omega) <- d rows 0-2 and 3-5
            miss = (x[i] - self._xp[i]) / dt  # what the model (with d) missed, as an acceleration
            self.d[i - 3 if i < 9 else i - 6] += a * miss
        if not np.all(np.isfinite(self.d)):
            self.d[:] = 0.0

    def sent(self, now_s: float, out: ControlOutput) -> None:
        """The setpoint for ``out`` was sent at ``now_s``: it takes effect one floor later."""
        if self.enabled:
            self.history.add(now_s + self.estimator.floor_s, out)

    def report(self) -> dict:
        r = {"compensation": self.mode_name, **self.estimator.report(),
             "horizon_mean_ms": round(1000.0 * self._h_sum / self.steps, 3) if self.steps else 0.0,
             "horizon_max_ms": round(1000.0 * self.horizon_max_s, 3), "steps_predicted": self.steps,
             "horizon_capped": self.capped, "position_catch_ups": self.position_catch_ups,
             "residual_m_s2": [round(float(v), 4) for v in self.d[:3]]}
        return r
