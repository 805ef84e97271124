"""What a mission is: segments, and the mission that strings them together with a yaw, an origin and the limits
its smoothing keeps to. Pure data with checks; ``plan.py`` turns it into a trajectory.

Positions are in the paper frame (x, y horizontal, z up, m), relative to the mission origin: by default
(``origin = "vehicle"``) where the vehicle is when the mission starts, or, with ``origin = "absolute"``, the
paper frame's own zero (what the paper's reference (64) is written in).

Every check that does not depend on where the vehicle starts is made here, when the mission is built, so a bad
mission file fails as it is read: a curve faster than the mission's speed limit, or too tight for its
acceleration limit, or too short to ramp up and down. :class:`MissionError` says which segment and key.
"""

from __future__ import annotations

import math
import types
import typing
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

from ..config import ConfigError, coerce_value
from .trajectory import CircleShape, GeronoShape

__all__ = ["MissionError", "Takeoff", "Hover", "Goto", "Circle", "Figure8", "PaperSegment", "Land", "Segment",
           "Mission", "SEGMENT_KINDS", "ORIGINS", "curve_timing"]

ORIGINS = ("vehicle", "absolute")
# OURS: the sane magnitudes of a mission's numbers, far beyond any multicopter flight and small enough that
# no plan of them overflows a float (a goto to 1e308 m made an infinite duration: an OverflowError, not an error
# line). Positions and lengths within 100 km of the origin, durations within 1e5 s (28 h: no battery lasts), speeds
# and accelerations 0.01..100 (plausibility's bounds), turns and laps up to 1000, angles within one turn either way.
MAX_COORDINATE_M = 1.0e5
MAX_DURATION_S = 1.0e5
MAX_ROUNDS = 1000.0
MAX_ANGLE_RAD = 2 * math.pi
SPEED_RANGE = (0.01, 100.0)  # m/s, and m/s^2 for max_accel_m_s2
MAX_TOLERANCE_M = 100.0  # a tracking tolerance (tracked_max_error_m); the flight also keeps it below the lost threshold
_MAGNITUDES = {"altitude_m": MAX_COORDINATE_M, "radius_m": MAX_COORDINATE_M, "half_length_m": MAX_COORDINATE_M,
               "half_width_m": MAX_COORDINATE_M, "duration_s": MAX_DURATION_S, "speed_m_s": SPEED_RANGE[1],
               "turns": MAX_ROUNDS, "laps": MAX_ROUNDS, "start_angle_rad": MAX_ANGLE_RAD,
               "yaw_rad": MAX_ANGLE_RAD}
CENTRIPETAL_SHARE = 0.9  # a curve may use at most this share of max_accel at cruise: the rest is for its ramps
MIN_RAMP_S = 1.0  # a curve takes at least 1 s to reach its speed: gentle on a real frame, jerk <= ~6 V m/s^3


class MissionError(ValueError):
    """A mission is malformed: says which segment (numbered from 1) and which key."""

    def __init__(self, message: str, index: int | None = None, kind: str | None = None, key: str | None = None):
        self.message, self.index, self.kind, self.key = message, index, kind, key
        super().__init__(str(self))

    def __str__(self) -> str:
        where = []
        if self.index is not None:
            where.append(f"segment {self.index + 1}" + (f" ({self.kind})" if self.kind else ""))
        if self.key:
            where.append(self.key)
        return (" ".join(where) + ": " if where else "") + self.message

    def at(self, index: int, kind: str) -> "MissionError":
        """The same error, placed at segment ``index`` (0-based) of kind ``kind``."""
        return MissionError(self.message, index, kind, self.key)


def _g(x: float) -> str:
    return f"{x:g}"


def _xyz(p) -> str:
    return "(" + ", ".join(_g(c) for c in p) + ")"


class _Checked:
    """Normalises and checks the fields of a segment dataclass from their type hints (frozen-safe)."""

    kind: ClassVar[str]
    positive: ClassVar[tuple[str, ...]] = ()  # fields that must be > 0
    non_negative: ClassVar[tuple[str, ...]] = ()  # fields that must be >= 0
    endless: ClassVar[tuple[str, ...]] = ()  # fields that may also be inf (a hover until a live command)

    def __post_init__(self):
        hints = typing.get_type_hints(type(self))
        for f in fields(self):
            value, hint = getattr(self, f.name), hints[f.name]
            object.__setattr__(self, f.name, _normalise(f.name, value, hint))
        for name in self.positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise MissionError(f"must be a finite number > 0, got {_g(v)}", key=name)
        for name in self.non_negative:
            if not getattr(self, name) >= 0:
                raise MissionError(f"must be >= 0, got {_g(getattr(self, name))}", key=name)
        for f in fields(self):
            _check_magnitude(f.name, getattr(self, f.name), self.endless)


def _check_magnitude(name: str, value, endless=()) -> None:
    """MissionError unless ``value`` (a field or mission key, already normalised) is within its sane magnitude:
    coordinates within MAX_COORDINATE_M, the named fields of ``_MAGNITUDES`` within theirs (inf only if ``endless``
    names the field)."""
    if isinstance(value, tuple):
        if not all(abs(c) <= MAX_COORDINATE_M for c in value):
            raise MissionError(f"must be within {_g(MAX_COORDINATE_M)} m of the origin on every axis, got "
                               f"{list(value)!r}", key=name)
        return
    bound = _MAGNITUDES.get(name)
    if bound is None or not isinstance(value, float) or (math.isinf(value) and value > 0 and name in endless):
        return
    if not abs(value) <= bound:
        raise MissionError(f"must be at most {_g(bound)} in magnitude, got {_g(value)}", key=name)


def _normalise(name: str, value, hint):
    """A field value as its declared type (floats, +-inf allowed: an endless hover; 3-tuples of floats; bools;
    strings), by the config loader's one coercer; its refusal becomes a MissionError on key ``name``."""
    optional = typing.get_origin(hint) in (typing.Union, types.UnionType)
    if optional and value is None:
        return None
    if optional:
        hint = next(a for a in typing.get_args(hint) if a is not type(None))
    try:
        if typing.get_origin(hint) is tuple:
            return tuple(float(v) for v in coerce_value(value, np.ndarray, name, len(typing.get_args(hint))))
        return coerce_value(value, hint, name, None, finite=False)
    except ConfigError as exc:
        raise MissionError(exc.problem, key=name) from None


@dataclass(frozen=True)
class Takeoff(_Checked):
    """Climb (or descend) to ``altitude_m`` above the mission origin, keeping x, y; ends at rest."""

    altitude_m: float
    kind: ClassVar[str] = "takeoff"
    positive: ClassVar = ("altitude_m",)

    def describe(self) -> str:
        return f"takeoff to {_g(self.altitude_m)} m"


@dataclass(frozen=True)
class Hover(_Checked):
    """Come to rest (smoothly, if moving) and hold there for ``duration_s`` (may be inf: until re-planned)."""

    duration_s: float
    kind: ClassVar[str] = "hover"
    non_negative: ClassVar = ("duration_s",)
    endless: ClassVar = ("duration_s",)

    def describe(self) -> str:
        return f"hover {_g(self.duration_s)} s"


@dataclass(frozen=True)
class Goto(_Checked):
    """Fly to ``position_m`` (relative to the origin) on the quickest minimum-jerk path within the mission's
    speed and acceleration limits; ends at rest."""

    position_m: tuple[float, float, float]
    kind: ClassVar[str] = "goto"

    def describe(self) -> str:
        return f"goto {_xyz(self.position_m)}"


@dataclass(frozen=True)
class Circle(_Checked):
    """``turns`` times round a horizontal circle at ``speed_m_s`` (after a ramp up from rest, before a ramp down).

    Starts and ends at ``start_angle_rad`` (from +x, counter-clockwise seen from above), by default the point of
    the circle nearest to where the vehicle is; a smooth goto gets it there first."""

    centre_m: tuple[float, float, float]
    radius_m: float
    speed_m_s: float
    turns: float = 1.0
    clockwise: bool = False
    start_angle_rad: float | None = None
    kind: ClassVar[str] = "circle"
    positive: ClassVar = ("radius_m", "speed_m_s", "turns")

    def shape(self, origin_m=(0.0, 0.0, 0.0)) -> CircleShape:
        return CircleShape(tuple(o + c for o, c in zip(origin_m, self.centre_m)), self.radius_m)

    def describe(self) -> str:
        return f"circle r = {_g(self.radius_m)} m about {_xyz(self.centre_m)}"


@dataclass(frozen=True)
class Figure8(_Checked):
    """``laps`` of a figure-eight (lemniscate of Gerono) about ``centre_m``: ``half_length_m`` along x,
    ``half_width_m`` along y (Gerono's own proportion is half_width = half_length / 2).

    Starts and ends at the centre crossing, where it is fastest (``speed_m_s``); a smooth goto gets it there."""

    centre_m: tuple[float, float, float]
    half_length_m: float
    half_width_m: float
    speed_m_s: float
    laps: float = 1.0
    kind: ClassVar[str] = "figure8"
    positive: ClassVar = ("half_length_m", "half_width_m", "speed_m_s", "laps")

    def shape(self, origin_m=(0.0, 0.0, 0.0)) -> GeronoShape:
        return GeronoShape(tuple(o + c for o, c in zip(origin_m, self.centre_m)), self.half_length_m,
                           self.half_width_m)

    def describe(self) -> str:
        return f"figure8 {_g(2 * self.half_length_m)} x {_g(2 * self.half_width_m)} m about {_xyz(self.centre_m)}"


@dataclass(frozen=True)
class PaperSegment(_Checked):
    """The paper's reference (64) for ``duration_s``, relative to the origin.

    (64) is shifted by ``offset_m``: it starts at (8, 0, 0) + offset_m and climbs 0.5 m/s from there. With
    ``lead_in`` (the default) a smooth goto first joins (64) at its t = 0 state, (8, 0, 0) + offset_m m and
    (0, 2.4, 0.5) m/s, so there is no step. Without, (64) starts at once, step and all: the paper's scenario does
    that by design (the vehicle starts 1.4 m away, at (7, 1, 0))."""

    duration_s: float
    lead_in: bool = True
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kind: ClassVar[str] = "paper"
    positive: ClassVar = ("duration_s",)

    def describe(self) -> str:
        return f"paper reference (64) for {_g(self.duration_s)} s"


@dataclass(frozen=True)
class Land(_Checked):
    """The end: the flight hands the vehicle to the autopilot's LAND here; offline, the run ends here."""

    kind: ClassVar[str] = "land"

    def describe(self) -> str:
        return "land"


Segment = Takeoff | Hover | Goto | Circle | Figure8 | PaperSegment | Land
SEGMENT_KINDS: dict[str, type] = {c.kind: c for c in (Takeoff, Hover, Goto, Circle, Figure8, PaperSegment, Land)}


def curve_timing(shape, speed_m_s: float, max_accel_m_s2: float) -> tuple[float, float]:
    """(parameter rate w > 0 at cruise, rad/s; ramp time, s) for a curve whose fastest point moves at speed_m_s.

    |a| = |C'' s'^2 + C' s''| <= max|C''| w^2 + max|C'| 1.5 w / ramp (the ramp's peak s'' is 1.5 w / ramp), so
    this ramp time keeps |a| <= max_accel everywhere. ValueError if the cruise alone needs too much."""
    w = speed_m_s / shape.d1_max
    cruise_accel = shape.d2_max * w * w
    if cruise_accel > CENTRIPETAL_SHARE * max_accel_m_s2:
        raise ValueError(f"{_g(speed_m_s)} m/s on this curve needs {cruise_accel:.3g} m/s^2, more than "
                         f"{CENTRIPETAL_SHARE:g} x max_accel_m_s2 = {CENTRIPETAL_SHARE * max_accel_m_s2:.3g}: "
                         "lower the speed or widen the curve")
    ramp = max(MIN_RAMP_S, 1.5 * w * shape.d1_max / (max_accel_m_s2 - cruise_accel))
    return w, ramp


@dataclass(frozen=True)
class Mission:
    """Segments flown in order, at one yaw, from a mission origin, smoothed within a speed and acceleration.

    ``max_speed_m_s`` and ``max_accel_m_s2`` time the gotos, stops and curve ramps (they are the smoothing's
    limits, not the safety limits: those are ``MissionLimits``, checked by ``validate``).
    ``tracked_max_error_m`` is the mission's tracking tolerance (issue 21): a run of it is ``tracked`` only if its
    largest true error after the start-up stays below it; None: ``[outcome] tracked_max_error_m`` of the config
    (:func:`~offboard.mission.start.judged_by_mission`)."""

    segments: tuple[Segment, ...]
    name: str = ""
    origin: str = "vehicle"
    yaw_rad: float = 0.0
    max_speed_m_s: float = 2.0
    max_accel_m_s2: float = 2.0
    tracked_max_error_m: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "segments", tuple(self.segments))
        _normalise("name", self.name, str)
        if self.origin not in ORIGINS:
            raise MissionError(f"must be one of {', '.join(ORIGINS)}, got {self.origin!r}", key="origin")
        for key in ("yaw_rad", "max_speed_m_s", "max_accel_m_s2"):
            value = _normalise(key, getattr(self, key), float)
            if not math.isfinite(value) or (key != "yaw_rad" and value <= 0):
                raise MissionError(f"must be a finite number{' > 0' if key != 'yaw_rad' else ''}, got {value!r}",
                                   key=key)
            if key != "yaw_rad" and not SPEED_RANGE[0] <= value <= SPEED_RANGE[1]:
                raise MissionError(f"must be in [{_g(SPEED_RANGE[0])}, {_g(SPEED_RANGE[1])}], got {_g(value)}",
                                   key=key)
            _check_magnitude(key, value)
            object.__setattr__(self, key, value)
        if self.tracked_max_error_m is not None:
            tol = _normalise("tracked_max_error_m", self.tracked_max_error_m, float)
            if not (math.isfinite(tol) and 0 < tol <= MAX_TOLERANCE_M):
                raise MissionError(f"must be a number in (0, {_g(MAX_TOLERANCE_M)}] m, got {tol!r}",
                                   key="tracked_max_error_m")
            object.__setattr__(self, "tracked_max_error_m", tol)
        if not self.segments:
            raise MissionError("a mission needs at least one segment")
        for i, seg in enumerate(self.segments):
            self._check_segment(i, seg)

    def _check_segment(self, i: int, seg) -> None:
        if not isinstance(seg, tuple(SEGMENT_KINDS.values())):
            raise MissionError(f"is not a segment: {seg!r}", index=i)
        last = i == len(self.segments) - 1
        if isinstance(seg, Land) and not last:
            raise MissionError("land must be the last segment", index=i, kind=seg.kind)
        if isinstance(seg, Hover) and math.isinf(seg.duration_s) and not (last or (
                i == len(self.segments) - 2 and isinstance(self.segments[-1], Land))):
            raise MissionError("an endless hover must be the last segment (or just before land)", i, seg.kind,
                               "duration_s")
        if isinstance(seg, (Circle, Figure8)):
            if seg.speed_m_s > self.max_speed_m_s:
                raise MissionError(f"{_g(seg.speed_m_s)} m/s is above the mission's max_speed_m_s "
                                   f"{_g(self.max_speed_m_s)}", i, seg.kind, "speed_m_s")
            try:
                w, ramp = curve_timing(seg.shape(), seg.speed_m_s, self.max_accel_m_s2)
            except ValueError as exc:
                raise MissionError(str(exc), i, seg.kind, "speed_m_s") from None
            rounds = seg.turns if isinstance(seg, Circle) else seg.laps
            if w * ramp > 2 * math.pi * rounds:
                key = "turns" if isinstance(seg, Circle) else "laps"
                raise MissionError(f"{_g(rounds)} is too short to ramp up to {_g(seg.speed_m_s)} m/s and back "
                                   f"(needs {w * ramp / (2 * math.pi):.3g}); more {key} or a lower speed",
                                   i, seg.kind, key)

    def describe(self) -> str:
        return self.name or ", ".join(s.describe() for s in self.segments)
