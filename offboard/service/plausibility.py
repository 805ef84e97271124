"""What a state message may say, given the one accepted before it (docs/design.md §6 "checks every state message
for plausibility").

Every ATTITUDE and LOCAL_POSITION_NED is checked before the decoder takes it:

* **finite** and within absolute bounds no multicopter leaves (speed, body rates, local position);
* **its clock**: ``time_boot_ms`` never goes back (per message kind), and goes forward at most
  ``max_step_ms`` plus ``MAX_CLOCK_RATE`` times the wall time since the last accepted state. One packet that says
  ``0xFFFFFFF0`` is refused, and the vehicle's real clock goes on. A vehicle that reboots (its clock restarts at 0)
  is refused until the watchdog calls it lost: the service hands it back rather than chase it. **In lockstep**
  (a forged state 20 ms ahead locked every real one out as "clock went back") the vehicle's clock moves
  only by the periods the service's setpoints buy (:meth:`StateCheck.pace`): a state further ahead of the newest
  accepted one than ``PACE_FACTOR`` times the periods sent since (plus ``PACE_SLACK_MS``) is refused as forged, so
  the real states are never locked out (so the service must be the lockstep vehicle's only client, at its period);
* **its physics**: the move from the last accepted message of its kind, over the vehicle time between them, must be
  one a vehicle can make: position by at most the distance the last velocity and ``MAX_ACCEL_M_S2`` cover, speed
  up by at most what ``MAX_ACCEL_M_S2`` gives (down by anything: a crash stops a vehicle at once), attitude by the rotation (the angle between the two orientations, so Euler
  singularities do not matter) that ``MAX_RATE_RAD_S`` gives, each plus a slack for sensor noise and estimator
  corrections.

The bounds are OURS, chosen far above any multicopter (10 g, 100 m/s, 50 rad/s: PX4's rate limits top out at
1800 deg/s = 31 rad/s), so they refuse only what no vehicle does. A real estimator reset that jumps further is
refused too: the state then stops and the watchdog hands the vehicle back.
"""

from __future__ import annotations

import math

__all__ = ["StateCheck", "attitude_problem", "position_problem", "rotation_angle_rad", "MAX_CLOCK_RATE"]

MAX_SPEED_M_S = 100.0
MAX_ACCEL_M_S2 = 100.0
MAX_RATE_RAD_S = 50.0
MAX_POSITION_M = 1.0e6  # a local frame 1000 km across
POSITION_SLACK_M = 0.5
VELOCITY_SLACK_M_S = 1.0
ATTITUDE_SLACK_RAD = 0.2
MAX_CLOCK_RATE = 100.0  # vehicle ms per wall ms at most (a lockstep sim runs faster than real time)
# OURS (lockstep): a setpoint buys one period; twice that covers a setpoint the link delivered twice, and 1 ms the
# rounding of time_boot_ms to whole milliseconds
PACE_FACTOR = 2.0
PACE_SLACK_MS = 1.0
AHEAD_OF_PACE = "ahead of the setpoints sent"


def _quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def rotation_angle_rad(a, b) -> float:
    """The angle (rad, 0..pi) of the rotation between two ZYX Euler attitudes (roll, pitch, yaw)."""
    qa, qb = _quat(*a), _quat(*b)
    dot = abs(qa[0] * qb[0] + qa[1] * qb[1] + qa[2] * qb[2] + qa[3] * qb[3])
    return 2.0 * math.acos(min(dot, 1.0))


_isfinite = math.isfinite
_TWO_PI = 2 * math.pi


def _attitude_range(r, p, y, wx, wy, wz) -> str | None:
    """The checks of one ATTITUDE on its own (finite, body rates and angles in range), or None."""
    if not (_isfinite(r) and _isfinite(p) and _isfinite(y) and _isfinite(wx) and _isfinite(wy) and _isfinite(wz)):
        return "non-finite"
    if abs(wx) > MAX_RATE_RAD_S or abs(wy) > MAX_RATE_RAD_S or abs(wz) > MAX_RATE_RAD_S:
        return "body rates beyond any vehicle"
    if abs(r) > _TWO_PI or abs(p) > _TWO_PI or abs(y) > _TWO_PI:
        return "angles out of range"
    return None


def _position_range(x, y, z, vx, vy, vz) -> tuple[str | None, float]:
    """The checks of one LOCAL_POSITION_NED on its own (finite, position and speed in range) and its speed (m/s)."""
    if not (_isfinite(x) and _isfinite(y) and _isfinite(z) and _isfinite(vx) and _isfinite(vy) and _isfinite(vz)):
        return "non-finite", 0.0
    speed_now = math.hypot(vx, vy, vz)
    if abs(x) > MAX_POSITION_M or abs(y) > MAX_POSITION_M or abs(z) > MAX_POSITION_M or speed_now > MAX_SPEED_M_S:
        return "position or speed beyond any vehicle", speed_now
    return None, speed_now


def attitude_problem(vals, prev, dt_s: float) -> str | None:
    """Why ATTITUDE ``vals`` (roll, pitch, yaw, p, q, r) is implausible after ``prev`` (or None for the first), or
    None if it is plausible. (Written out, not as generator expressions: this runs every step.)"""
    why = _attitude_range(*vals)
    if why is not None:
        return why
    r, p, y = vals[0], vals[1], vals[2]
    if prev is not None and rotation_angle_rad((r, p, y), prev[:3]) > ATTITUDE_SLACK_RAD + MAX_RATE_RAD_S * dt_s:
        return "attitude jump"
    return None


def position_problem(vals, prev, dt_s: float) -> str | None:
    """Why LOCAL_POSITION_NED ``vals`` (x, y, z, vx, vy, vz) is implausible after ``prev``, or None."""
    why, speed_now = _position_range(*vals)
    if why is not None:
        return why
    if prev is None:
        return None
    speed = math.hypot(prev[3], prev[4], prev[5])
    moved = math.dist(vals[:3], prev[:3])
    if moved > POSITION_SLACK_M + (speed + MAX_ACCEL_M_S2 * dt_s) * dt_s:
        return "position jump"
    if speed_now > speed + VELOCITY_SLACK_M_S + MAX_ACCEL_M_S2 * dt_s:
        return "velocity jump"  # (slowing down is always possible: an impact stops a vehicle at once)
    return None


class StateCheck:
    """The clock rule of the module docstring, plus the last accepted values per message kind.

    ``clock()`` is the wall clock (monotonic seconds), injectable for tests. ``max_step_ms`` is the largest step
    of the vehicle's clock between two messages that needs no wall time to explain it (a lockstep period, or the
    bursts of a real link).

    :meth:`judge` gives the verdicts of :func:`attitude_problem` and :func:`position_problem` (same order of checks,
    same arithmetic) with the last accepted message's quaternion and speed kept rather than computed again, and one
    reading of the clock per message (this runs twice a step); ``tests/test_service_guards.py`` checks it
    against those functions."""

    def __init__(self, max_step_ms: float, clock):
        self.max_step_ms = float(max_step_ms)
        self.clock = clock
        self.last_ms: dict[str, int] = {}
        self.last_vals: dict[str, tuple] = {}
        self.latest_ms = -1  # the newest accepted time_boot_ms, either kind
        self.latest_wall_s = 0.0
        self.rejected: dict[str, int] = {}
        self._last_angles: tuple | None = None  # (roll, pitch, yaw) of the last accepted ATTITUDE
        self._last_speed_m_s = 0.0  # |v| of the last accepted LOCAL_POSITION_NED
        self._paid = None  # lockstep (pace): how many setpoints were sent so far; None in real time
        self._pace_ms = 0.0  # ... the vehicle ms each one buys (PACE_FACTOR periods)
        self._paid_at_latest = 0  # ... and how many had been sent when latest_ms was accepted

    def pace(self, setpoints_sent, period_s: float) -> None:
        """Lockstep: the vehicle's clock moves one ``period_s`` per setpoint, and ``setpoints_sent()`` counts them
        (every one, resends included). From now on a state further ahead than the setpoints sent since the newest
        accepted state can have bought is refused (module docstring)."""
        self._paid = setpoints_sent
        self._pace_ms = PACE_FACTOR * period_s * 1000.0
        self._paid_at_latest = setpoints_sent()

    def judge(self, kind: str, time_ms: int, vals: tuple) -> bool:
        """True (and remembered) if the message is plausible; otherwise counted under its reason."""
        time_ms = int(time_ms)
        now = self.clock()
        last = self.last_ms.get(kind)
        if last is not None and time_ms < last:
            why = "clock went back"
        elif self.latest_ms >= 0 and time_ms - self.latest_ms > \
                self.max_step_ms + MAX_CLOCK_RATE * (max(0.0, now - self.latest_wall_s) * 1000.0):
            why = "clock jump"
        elif self._paid is not None and self.latest_ms >= 0 and time_ms - self.latest_ms > \
                (self._paid() - self._paid_at_latest) * self._pace_ms + PACE_SLACK_MS:
            why = AHEAD_OF_PACE
        else:
            dt_s = 0.0 if last is None else (time_ms - last) / 1000.0
            why = self._attitude(vals, last is not None, dt_s) if kind == "ATTITUDE" else \
                self._position(vals, self.last_vals.get(kind), dt_s)
        if why is not None:
            self.rejected[why] = self.rejected.get(why, 0) + 1
            return False
        self.last_ms[kind] = time_ms
        self.last_vals[kind] = vals
        if time_ms > self.latest_ms:
            self.latest_ms = time_ms
            if self._paid is not None:
                self._paid_at_latest = self._paid()
        self.latest_wall_s = now
        return True

    def _attitude(self, vals, has_prev: bool, dt_s: float) -> str | None:
        """:func:`attitude_problem`, the previous angles kept (they become this one's when accepted).

        The rotation angle between two ZYX attitudes is at most |d roll| + |d pitch| + |d yaw|: the angle is a
        metric on the rotations, unchanged by a rotation applied on either side, so the triangle inequality through
        the two intermediate attitudes (one angle changed at a time) bounds it by the three elementary rotations'
        angles. A message within the limit by that bound (nearly every message of a flying vehicle: not one whose yaw
        wraps at +-pi) needs no quaternions (this runs every step); one beyond it gets the exact angle."""
        why = _attitude_range(*vals)
        if why is not None:
            return why
        r, p, y = vals[0], vals[1], vals[2]
        if has_prev:
            limit = ATTITUDE_SLACK_RAD + MAX_RATE_RAD_S * dt_s
            pr, pp, py = self._last_angles
            if abs(r - pr) + abs(p - pp) + abs(y - py) > limit:
                qa, qb = _quat(r, p, y), _quat(pr, pp, py)
                dot = abs(qa[0] * qb[0] + qa[1] * qb[1] + qa[2] * qb[2] + qa[3] * qb[3])
                if 2.0 * math.acos(min(dot, 1.0)) > limit:
                    return "attitude jump"
        self._last_angles = (r, p, y)  # (judge keeps them only on acceptance: nothing below can refuse)
        return None

    def _position(self, vals, prev, dt_s: float) -> str | None:
        """:func:`position_problem`, the previous speed kept."""
        why, speed_now = _position_range(*vals)
        if why is not None:
            return why
        if prev is not None:
            speed = self._last_speed_m_s
            if math.dist(vals[:3], prev[:3]) > POSITION_SLACK_M + (speed + MAX_ACCEL_M_S2 * dt_s) * dt_s:
                return "position jump"
            if speed_now > speed + VELOCITY_SLACK_M_S + MAX_ACCEL_M_S2 * dt_s:
                return "velocity jump"
        self._last_speed_m_s = speed_now
        return None
