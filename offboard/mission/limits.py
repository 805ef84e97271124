"""Safety limits a planned reference must keep, checked before it is flown: ``validate(plan, limits)``.

The check samples every piece of the plan densely (``rate_hz``, 100 Hz by default: at the speeds we fly, under
5 cm between samples) and a hold by its two ends (it is constant), so it sees the reference exactly as the
controller will get it, curves and stops included. It answers with one line per problem, the first time each
segment breaks each limit: what, where and when ("goto (30, 0, 2) leaves the geofence x <= 20 m at t = 4.1 s"),
with t on the reference clock (the flight's t, as the progress line and controller.csv show it) and, for a plan
that starts later (a live command), how long after its start as well ("at t = 86.6 s (16.6 s after it starts)").

Tilt is the attitude the reference's acceleration demands of a thrust-vectoring vehicle: the thrust must supply
a + g z_hat, so the tilt from vertical is atan(|a_xy| / (g + a_z)); past 90 deg when g + a_z < 0 (a demand to
fall faster than gravity, which no quadrotor can meet upright).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .trajectory import Hold

__all__ = ["MissionLimits", "DEFAULT_LIMITS", "validate", "moving_duration_s", "GRAVITY_M_S2"]

GRAVITY_M_S2 = 9.81
TOLERANCE = 1e-6  # relative slack on each limit: a goto timed to reach the speed limit exactly is not "above" it
AXES = "xyz"
MAX_SAMPLES = 1_000_000  # per piece: 10 000 s at 100 Hz


@dataclass(frozen=True)
class MissionLimits:
    """What the reference may ask: a geofence box (relative to the mission origin, paper frame, z up) and the
    peak speed, acceleration and tilt. The ``[limits]`` config section has the same keys, in the same units."""

    geofence_min_m: tuple[float, float, float]
    geofence_max_m: tuple[float, float, float]
    max_speed_m_s: float
    max_accel_m_s2: float
    max_tilt_rad: float

    @classmethod
    def from_config(cls, limits) -> "MissionLimits":
        """From the config's ``[limits]`` section (:class:`offboard.config.LimitsConfig`, the same keys)."""
        return cls(tuple(limits.geofence_min_m), tuple(limits.geofence_max_m), limits.max_speed_m_s,
                   limits.max_accel_m_s2, limits.max_tilt_rad)

    def __post_init__(self):
        for name in ("geofence_min_m", "geofence_max_m"):
            value = tuple(float(c) for c in getattr(self, name))
            if len(value) != 3 or not all(math.isfinite(c) for c in value):
                raise ValueError(f"{name} must be 3 finite numbers [x, y, z], got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        if not all(lo < hi for lo, hi in zip(self.geofence_min_m, self.geofence_max_m)):
            raise ValueError(f"geofence_min_m {self.geofence_min_m} must be below geofence_max_m "
                             f"{self.geofence_max_m} on every axis")
        for name in ("max_speed_m_s", "max_accel_m_s2", "max_tilt_rad"):
            value = float(getattr(self, name))
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
            object.__setattr__(self, name, value)


# Wide enough for every built-in mission, the paper's included (it climbs to 30 m at up to 3.43 m/s within
# |x| <= 8 m, |y| <= 4 m), small enough to catch a typo in a waypoint: 20 m either way, 0.5 m below the start
# (the ground, when the vehicle starts on it), 35 m up. 5 m/s and 5 m/s^2 are twice what the built-ins ask
# (2 m/s, 2 m/s^2, and the paper's 3.43 m/s, 1.5 m/s^2) and well within a 2 kg quad. 0.6 rad (34 deg) of tilt
# leaves a thrust/weight of 2 a margin of 1.6 for the controller's corrections.
DEFAULT_LIMITS = MissionLimits(geofence_min_m=(-20.0, -20.0, -0.5), geofence_max_m=(20.0, 20.0, 35.0),
                               max_speed_m_s=5.0, max_accel_m_s2=5.0, max_tilt_rad=0.6)


def _first_above(values: np.ndarray, limit: float):
    """Index of the first value above limit (with the tolerance), or None."""
    over = values > limit + TOLERANCE * max(abs(limit), 1.0)
    return int(np.argmax(over)) if over.any() else None


def _when(t_s: float, start_s: float, word: str = "at") -> str:
    """A time of the reference clock as a message says it; for a plan that starts later (a live command), also how
    long after its start, so a refusal never reads as a time in the past or far ahead."""
    return f"{word} t = {t_s:.1f} s" + (f" ({t_s - start_s:.1f} s after it starts)" if start_s > 0 else "")


def _piece_problems(label: str, times: np.ndarray, states, origin, limits: MissionLimits, g: float,
                    start_s: float = 0.0):
    """(key, time, message) of each limit this stretch of reference breaks, at the first time it does;
    ``times`` on the reference clock, the plan starting at ``start_s``; ``states``: the stretch's (position,
    velocity, acceleration) at those times (``Piece.states``)."""
    p, v, a = states
    out = []
    rel = p - origin
    for k, axis in enumerate(AXES):
        hi, lo = limits.geofence_max_m[k], limits.geofence_min_m[k]
        for j, bound, side in ((_first_above(rel[:, k], hi), hi, "<="), (_first_above(-rel[:, k], -lo), lo, ">=")):
            if j is not None:
                out.append((f"fence {axis}{side}", times[j],
                            f"{label} leaves the geofence {axis} {side} {bound:g} m {_when(times[j], start_s)}"))
    tilt = np.arctan2(np.hypot(a[:, 0], a[:, 1]), g + a[:, 2])
    for name, values, limit, unit, what in (
            ("max_speed_m_s", np.linalg.norm(v, axis=1), limits.max_speed_m_s, "m/s", "a speed of"),
            ("max_accel_m_s2", np.linalg.norm(a, axis=1), limits.max_accel_m_s2, "m/s^2", "an acceleration of"),
            ("max_tilt_rad", tilt, limits.max_tilt_rad, "rad", "a tilt of")):
        j = _first_above(values, limit)
        if j is not None:
            out.append((name, times[j], f"{label} asks for {what} {float(np.max(values)):.3g} {unit}, above "
                                        f"{name} {limit:g}, {_when(times[j], start_s, 'from')}"))
    return out


def moving_duration_s(plan) -> float:
    """How long ``plan`` (a Plan, or anything with a ``.plan``) moves: the summed durations of its pieces other than
    holds. What :func:`validate` samples at ``rate_hz``, so its cost (about 0.25 us a sample here)."""
    plan = getattr(plan, "plan", plan)
    return float(sum(p.t1 - p.t0 for p in plan.pieces if not isinstance(p, Hold)))


def validate(plan, limits: MissionLimits, gravity_m_s2: float = GRAVITY_M_S2, rate_hz: float = 100.0) -> list[str]:
    """Problems of a planned reference against ``limits``: empty if it may fly.

    ``plan`` is a :class:`~offboard.mission.plan.Plan` or anything with a ``.plan`` (a ``MissionReference``).
    One line per segment and limit broken, in the order they happen."""
    plan = getattr(plan, "plan", plan)
    origin = np.asarray(plan.origin_m, dtype=float)
    seen, keys, found = set(), set(), []
    for piece in plan.pieces:
        # a hold, or the stop after the end, sits where the piece before it ended: say nothing already said
        repeats = isinstance(piece, Hold) or piece.t0 >= plan.end_s
        duration = piece.t1 - piece.t0
        if isinstance(piece, Hold):
            taus = np.array([0.0, min(duration, 1.0)])  # constant: its ends say it all
        elif not math.isfinite(duration):  # (the segments' magnitude checks keep plans finite: never flown)
            found.append((piece.t0, f"{plan.describe(piece.index)} has no finite duration "
                                                   f"({duration!r} s)"))
            continue
        else:  # (capped, so that a typo of a duration cannot exhaust memory: it is refused anyway)
            count = duration * rate_hz
            taus = np.linspace(0.0, duration, MAX_SAMPLES if not count < MAX_SAMPLES else
                               max(2, int(math.ceil(count)) + 1))
        label = "the stop at the end" if piece.t0 >= plan.end_s else plan.describe(piece.index)
        times = piece.t0 + taus  # the reference clock's (the flight's t), which the progress line shows
        for key, t, message in _piece_problems(label, times, piece.states(taus), origin, limits,
                                               float(gravity_m_s2), plan.start_s):
            if (piece.index, key) not in seen and not (repeats and key in keys):
                seen.add((piece.index, key))
                keys.add(key)
                found.append((t, message))
    return [message for _, message in sorted(found, key=lambda x: x[0])]
