"""Does the vehicle follow what it is sent? A residual against the inner loop's known response (issue 23, item 5).

OURS (the paper has no autopilot between its controller and the vehicle). Through ``--output attitude`` or
``rates`` the autopilot's own loop flies what the service sends; an unsigned PARAM_SET of its attitude P gains to 0
(in range: PX4 takes MC_ROLL_P 0 .. 12) leaves it holding its rates at zero whatever attitude it is sent, and a
controller that goes on sending attitudes chases a vehicle that flies away (1,010 m, lockstep). This module says
when the vehicle stopped following, so the service can stop sending what it cannot follow.

Model: the stock loop's closed-loop response per axis as first order, ``y' = (u - y) / tau`` (PX4: the attitude P
loop, ``tau = 1 / MC_ROLL_P``, behind a rate loop ~6 times faster; ``[follow]``), run beside the vehicle and pulled
towards what it measures with a slow leak (``leak_s``), so that the model's own error does not accumulate::

    m' = (u - m) / tau + (y - m) / leak_s,     r = y - m

A vehicle that follows the first-order loop keeps ``r`` near 0 (its departures from first order, and the sensors'
noise, are what the tolerance is for). One that holds still while it is sent ``u`` settles at ``r = (y - u) leak_s /
(leak_s + tau)``: 80 % of the gap for tau = 0.25 s and leak_s = 1 s. Yaw residuals are wrapped to (-pi, pi].

A disturbance also moves ``y`` off the model (the paper's t = 30 s jump: up to 0.09 rad for more than 0.2 s on the
x500), but a loop that still works turns the vehicle back towards its setpoint, while one with its attitude gain at
0 holds its rate at zero. So, given the measured rates ``w`` (``effort_fraction`` k), an axis counts only while the
vehicle is not turning towards its setpoint at k of the loop's own rate: ``w sign(u - y) < k |u - y| / tau``. And an
axis counts only while the vehicle is behind the model: on the model's side of its setpoint and farther from it,
``(u - y)(u - m) > 0`` and ``|u - y| > |u - m|``. One whose gains were zeroed stays put while the model moves on
towards ``u``. A working loop near its tilt limit after the jump runs ahead of the first-order model, past its
setpoint, in real time beside two CPU-bound processes: roll 0.70 rad against 0.68 sent and 0.58 modelled; and 0.58-0.68
rad against 0.52-0.61 sent (rising) and the model below it, farther from the setpoint than the model but on its
other side. Each gave a 0.11-0.13 rad residual for 0.25 s, a false alarm that switched the flight to body rates,
which then lost it. It stopped following when ``|r|`` on an axis stayed above that axis' tolerance, so counted, for
``persistence_s`` without a break.

Plain floats, no allocation per step: the monitor runs once per control step (about 2 us).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["FollowMonitor", "FollowVerdict", "MAX_JUDGED_GAP_S"]

# OURS: a step that comes more than this long after the previous one is not judged (it moves the model, and ends
# any excess being counted). Across such a gap the service's loop was starved (the service says so), the setpoint
# the vehicle flew was stale, and the first-order model's one step over it is coarse: measured in real time beside
# two CPU-bound processes at a 1-min load of ~9, the loop stepped at 9 Hz and a normal flight's 0.101 rad roll
# residual outlasted a 0.15 s persistence, a false alarm that switched the flight to body rates, which a 9 Hz loop
# could not fly. A healthy loop steps every 3-8 ms (125-333 Hz of state); 20 Hz is the service's own floor of a
# state rate it accepts ([service] min_state_rate_hz).
MAX_JUDGED_GAP_S = 0.05

_TWO_PI = 2.0 * math.pi


def _wrap(x: float) -> float:
    return x - _TWO_PI * math.floor((x + math.pi) / _TWO_PI)


@dataclass(frozen=True)
class FollowVerdict:
    """The vehicle stopped following on ``axis`` (0, 1, 2: roll, pitch, yaw) at ``t_s``: ``residual`` (rad or rad/s)
    above ``tolerance`` since ``since_s``."""

    t_s: float
    axis: int
    residual: float
    tolerance: float
    since_s: float


class FollowMonitor:
    """One monitor of three axes (roll, pitch, yaw) of what is sent ``u`` against what is measured ``y``, both in
    the same units (rad for attitudes, rad/s for rates). ``wrap``: the yaw axis is an angle (wrapped residual).
    ``arm_after_s``: nothing is judged before this long after the first step (or :meth:`reset`)."""

    AXES = ("roll", "pitch", "yaw")

    def __init__(self, tau_s, tolerance, persistence_s: float, leak_s: float, arm_after_s: float = 0.0,
                 wrap_yaw: bool = False, effort_fraction: float | None = None):
        self.tau_s = tuple(float(x) for x in tau_s)
        self.tolerance = tuple(float(x) for x in tolerance)
        if len(self.tau_s) != 3 or len(self.tolerance) != 3 or not all(x > 0 for x in self.tau_s + self.tolerance):
            raise ValueError(f"tau_s and tolerance must be 3 positive numbers, got {tau_s!r}, {tolerance!r}")
        if not (persistence_s > 0 and leak_s > 0 and arm_after_s >= 0):
            raise ValueError("persistence_s and leak_s must be > 0, arm_after_s >= 0")
        self.persistence_s, self.leak_s, self.arm_after_s = float(persistence_s), float(leak_s), float(arm_after_s)
        self.wrap_yaw = bool(wrap_yaw)
        self.effort = None if effort_fraction is None else float(effort_fraction)
        self.model = [0.0, 0.0, 0.0]
        self.residual = [0.0, 0.0, 0.0]
        self.peak = [0.0, 0.0, 0.0]  # the largest |residual| judged so far, per axis
        self._since = [math.nan, math.nan, math.nan]  # when each axis' current excess began (NaN: none)
        self._t0: float | None = None
        self._t_prev: float | None = None
        self.verdict: FollowVerdict | None = None

    def reset(self) -> None:
        """A (re)start: the model restarts from the next measurement, the arming delay runs again."""
        self._t0 = self._t_prev = None
        self._since = [math.nan, math.nan, math.nan]
        self.verdict = None

    def step(self, t_s: float, sent, measured, rate=None) -> FollowVerdict | None:
        """One control step: ``sent`` is what went to the vehicle at the last step (it acts on it from then on),
        ``measured`` what the vehicle does now, ``rate`` its derivative (for ``effort_fraction``; None: not used).
        The verdict once the vehicle stopped following (then every step)."""
        if self.verdict is not None:
            return self.verdict
        m, r = self.model, self.residual
        if self._t0 is None:
            self._t0 = self._t_prev = t_s
            for i in range(3):
                m[i], r[i] = float(measured[i]), 0.0
            return None
        dt = t_s - self._t_prev
        if not dt > 0.0:
            return None
        self._t_prev = t_s
        judge = t_s - self._t0 >= self.arm_after_s and dt <= MAX_JUDGED_GAP_S
        if dt > MAX_JUDGED_GAP_S:
            self._since = [math.nan, math.nan, math.nan]  # a starved loop's gap: no excess counted across it
        dt = min(dt, 0.1)  # (a stalled link: one long step would overshoot the model)
        for i in range(3):
            y, u = float(measured[i]), float(sent[i])
            if not (math.isfinite(y) and math.isfinite(u)):
                continue
            if self.wrap_yaw and i == 2:  # follow the measured yaw's branch
                u = y + _wrap(u - y)
                m[i] = y + _wrap(m[i] - y)
            a = dt / self.tau_s[i]
            b = dt / self.leak_s
            m[i] += (a * (u - m[i]) + b * (y - m[i])) / (1.0 + a + b)  # implicit Euler: stable at any dt
            r[i] = ri = y - m[i]
            if not judge:
                continue
            if abs(ri) > self.peak[i]:
                self.peak[i] = abs(ri)
            # behind the model: on the model's side of what it was sent, and farther from it (a vehicle ahead of
            # the model, or past its setpoint beyond it, follows, faster than first order)
            gap, lead = u - y, u - m[i]
            excess = abs(ri) > self.tolerance[i] and gap * lead > 0.0 and abs(gap) > abs(lead)
            if excess and self.effort is not None and rate is not None:
                w = float(rate[i])
                excess = not (w * math.copysign(1.0, gap) >= self.effort * abs(gap) / self.tau_s[i])
            if excess:
                if self._since[i] != self._since[i]:  # NaN: the excess begins now
                    self._since[i] = t_s
                elif t_s - self._since[i] >= self.persistence_s:
                    self.verdict = FollowVerdict(t_s, i, ri, self.tolerance[i], self._since[i])
                    return self.verdict
            else:
                self._since[i] = math.nan
        return None
