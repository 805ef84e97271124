"""From a mission and a start state to a plan: the chain of trajectory pieces the reference samples.

Planning walks the segments in order, each starting from the state (p, v, a) where the previous one ended, so
the chain has no step in position, velocity or acceleration at any boundary: every piece either starts from that
state (quintics, stops) or starts at rest where a quintic brought the vehicle to rest (holds, curves). The one
exception is asked for by name: a paper segment without a lead-in (the paper's scenario).

After the mission is done (at ``land``, or the end of its last segment) the plan goes on with a smooth stop and
an endless hold, so a loop that samples a little past the end still gets a smooth reference.

Yaw: the plan turns from the start yaw to the mission's along the shorter way on a quintic (at most
``MAX_YAW_RATE_RAD_S`` at its peak, at least 1 s), then holds it. The final value may differ from ``yaw_rad`` by a
multiple of 2 pi: the controllers wrap yaw errors, and a 2 pi jump in the reference would upset their filters.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field, replace

import numpy as np

from .segments import (Circle, Figure8, Goto, Hover, Land, Mission, PaperSegment, Takeoff, curve_timing)
from .trajectory import (PAPER_START, Curve, Hold, MotionLimits, Paper, Poly, Shifted, SpeedRamp, brake, fit_quintic,
                         move, quintic_coefficients)

__all__ = ["Plan", "PlanStart", "YawBlend", "build_plan", "rejoin_plan", "hold_plan", "MAX_YAW_RATE_RAD_S"]

MAX_YAW_RATE_RAD_S = 0.5  # peak yaw rate of a yaw change: a slow, visible turn on any frame (~30 deg/s)
MIN_YAW_TURN_S = 1.0
ZERO3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class PlanStart:
    """The state a plan is laid out from (paper frame), at ``time_s`` on the reference clock."""

    time_s: float
    position_m: tuple | np.ndarray
    velocity_m_s: tuple | np.ndarray = ZERO3
    acceleration_m_s2: tuple | np.ndarray = ZERO3
    yaw_rad: float | None = None  # the yaw to turn from; None: the mission's (build_plan)
    yaw_rate_rad_s: float = 0.0  # its rate (build_plan; a re-join or a hold turns from rest)


@dataclass(frozen=True)
class YawBlend:
    """Yaw on the reference clock: a quintic from t0 to t1 (``coeffs`` in t - t0), then ``final``."""

    t0_s: float
    t1_s: float
    coeffs: tuple[float, ...]
    final_rad: float

    def at(self, t_s: float) -> tuple[float, float]:
        """(yaw, yaw rate) at t_s."""
        if t_s >= self.t1_s:
            return self.final_rad, 0.0
        tau = max(t_s - self.t0_s, 0.0)
        c0, c1, c2, c3, c4, c5 = self.coeffs
        yaw = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
        return yaw, c1 + tau * (2 * c2 + tau * (3 * c3 + tau * (4 * c4 + tau * 5 * c5)))


def _yaw_blend(t_s: float, yaw0: float, rate0: float, target: float) -> YawBlend:
    delta = (target - yaw0 + math.pi) % (2 * math.pi) - math.pi  # the shorter way round
    if delta == 0.0 and rate0 == 0.0:
        return YawBlend(t_s, t_s, (yaw0, 0.0, 0.0, 0.0, 0.0, 0.0), target if yaw0 == target else yaw0)
    T = max(MIN_YAW_TURN_S, 15.0 / 8.0 * abs(delta) / MAX_YAW_RATE_RAD_S)
    c = quintic_coefficients(T, [yaw0], [rate0], [0.0], [yaw0 + delta], [0.0], [0.0])[0]
    return YawBlend(t_s, t_s + T, tuple(float(x) for x in c), yaw0 + delta)


@dataclass(frozen=True)
class Plan:
    """A mission laid out on the reference clock: pieces, when the mission is done, and the yaw."""

    mission: Mission
    origin_m: tuple[float, float, float]  # the mission origin, paper frame
    start_s: float  # reference-clock time the plan starts (the mission start, or the live command)
    end_s: float  # when the mission is done: at its land marker, or the end of its last segment (inf: never)
    land: bool  # it is done at a land marker (the flight hands over to LAND)
    pieces: tuple
    starts: tuple[float, ...]  # the pieces' start times, for the lookup
    segment_starts: tuple[float, ...]  # when each segment (by index) begins
    yaw: YawBlend
    version: int = 0  # 0 for the mission as started, +1 per accepted re-plan
    previous: "Plan | None" = None  # the plan this one replaced (one back), read for times before start_s
    delay_s: float = 0.0  # how much later than planned the mission flies: the re-joins' stops, holds and moves (s)
    cursor: list = field(default_factory=lambda: [0], compare=False, repr=False)  # the piece sampled last

    def locate(self, t_s: float) -> int:
        """Index of the piece active at t_s (the first piece before the plan starts)."""
        return max(bisect.bisect_right(self.starts, t_s) - 1, 0)

    def kind(self, index: int) -> str:
        """The kind of segment ``index``; "end" past the last segment of a mission without land."""
        segs = self.mission.segments
        return segs[index].kind if index < len(segs) else "end"

    def describe(self, index: int) -> str:
        segs = self.mission.segments
        return segs[index].describe() if index < len(segs) else "after the end"


class _Planner:
    """Lays segments end to end from a running state (the state where the last piece ended)."""

    def __init__(self, mission: Mission, origin_m, t_s: float, p, v, a):
        self.m, self.origin = mission, np.asarray(origin_m, dtype=float)
        self.t = float(t_s)
        self.p, self.v, self.a = (np.array(x, dtype=float) for x in (p, v, a))
        self.pieces: list = []
        self.limits = MotionLimits(mission.max_speed_m_s, mission.max_accel_m_s2)

    def add(self, piece) -> None:
        if not piece.t1 > piece.t0:
            return
        self.pieces.append(piece)
        self.t = piece.t1
        if math.isfinite(piece.t1):
            p, v, a = piece.states(np.array([piece.t1 - piece.t0]))
            self.p, self.v, self.a = p[0], v[0], a[0]

    def quintic_to(self, index: int, p1, v1=ZERO3, a1=ZERO3) -> None:
        for T, c in move(self.p, self.v, self.a, p1, v1, a1, self.limits):
            self.add(Poly(self.t, self.t + T, index, c))

    def stop(self, index: int) -> None:
        T, c = brake(self.p, self.v, self.a, self.limits)
        if T > 0:
            self.add(Poly(self.t, self.t + T, index, c))

    def hold(self, index: int, duration_s: float) -> None:
        self.add(Hold(self.t, self.t + duration_s, index, self.p))

    def curve(self, index: int, shape, speed_m_s: float, s0: float, span: float) -> None:
        self.quintic_to(index, shape.point(s0)[:3])
        w, ramp = curve_timing(shape, speed_m_s, self.m.max_accel_m_s2)
        self.add(Curve(self.t, index, shape, SpeedRamp(s0, math.copysign(w, span), ramp, span)))

    # one method per segment kind
    def takeoff(self, i: int, seg: Takeoff) -> None:
        self.quintic_to(i, (self.p[0], self.p[1], self.origin[2] + seg.altitude_m))

    def hover(self, i: int, seg: Hover) -> None:
        self.stop(i)
        self.hold(i, seg.duration_s)

    def goto(self, i: int, seg: Goto) -> None:
        self.quintic_to(i, self.origin + seg.position_m)

    def circle(self, i: int, seg: Circle) -> None:
        shape = seg.shape(self.origin)
        s0 = seg.start_angle_rad
        if s0 is None:  # the nearest point of the circle
            s0 = math.atan2(self.p[1] - shape.cy, self.p[0] - shape.cx)
        span = 2 * math.pi * seg.turns * (-1.0 if seg.clockwise else 1.0)
        self.curve(i, shape, seg.speed_m_s, s0, span)

    def figure8(self, i: int, seg: Figure8) -> None:
        self.curve(i, seg.shape(self.origin), seg.speed_m_s, 0.0, 2 * math.pi * seg.laps)

    def paper(self, i: int, seg: PaperSegment) -> None:
        shift = self.origin + seg.offset_m
        if seg.lead_in:
            p, v, a = PAPER_START
            self.quintic_to(i, shift + p, v, a)
        self.add(Paper(self.t, self.t + seg.duration_s, i, shift))


_STEPS = {Takeoff: _Planner.takeoff, Hover: _Planner.hover, Goto: _Planner.goto, Circle: _Planner.circle,
          Figure8: _Planner.figure8, PaperSegment: _Planner.paper}


def build_plan(mission: Mission, origin_m, start: PlanStart, version: int = 0, previous: Plan | None = None) -> Plan:
    """Lay ``mission`` out from ``start`` (position, velocity, acceleration; paper frame, at ``start.time_s``).

    ``origin_m`` is the mission origin in the paper frame. ``start.yaw_rad`` (with its rate) is the yaw to turn
    from; None starts at the mission's yaw."""
    start_s, yaw_rad, yaw_rate_rad_s = start.time_s, start.yaw_rad, start.yaw_rate_rad_s
    pl = _Planner(mission, origin_m, start_s, start.position_m, start.velocity_m_s, start.acceleration_m_s2)
    segment_starts, land = [], False
    for i, seg in enumerate(mission.segments):
        segment_starts.append(pl.t)
        if isinstance(seg, Land):
            land = True
            break
        _STEPS[type(seg)](pl, i, seg)
    end_s = pl.t
    if math.isfinite(end_s):  # the tail: a smooth stop, then stand still for ever
        tail = len(mission.segments) - 1 if land else len(mission.segments)
        pl.stop(tail)
        pl.hold(tail, math.inf)
    yaw0 = mission.yaw_rad if yaw_rad is None else float(yaw_rad)
    rate0 = 0.0 if yaw_rad is None else float(yaw_rate_rad_s)
    return Plan(mission=mission, origin_m=tuple(float(c) for c in origin_m), start_s=float(start_s), end_s=end_s,
                land=land, pieces=tuple(pl.pieces), starts=tuple(p.t0 for p in pl.pieces),
                segment_starts=tuple(segment_starts), yaw=_yaw_blend(float(start_s), yaw0, rate0, mission.yaw_rad),
                version=version, previous=None if previous is None else replace(previous, previous=None))


def _later(piece, shift_s: float, t0: float):
    """``piece`` flown ``shift_s`` later, from ``t0`` on (a hold stays a Hold: the limits check reads it as one)."""
    if isinstance(piece, Hold):
        return Hold(t0, piece.t1 + shift_s, piece.index, (piece.x, piece.y, piece.z))
    return Shifted(piece, shift_s, t0)


def _stop_above(pl: _Planner, index: int, accel_m_s2: float) -> None:
    """A smooth stop from the planner's state, as quick as ``accel_m_s2`` allows (the mission's speed limit, or the
    state's own speed), that never ends lower than it starts: where the free stop (:func:`brake`) would end, but
    no lower than the start (a vehicle coming down is stopped and brought back up to where the stop began, so a
    re-entry at speed towards the ground stops in the air)."""
    p0, v0 = pl.p.copy(), pl.v.copy()
    if max(float(np.linalg.norm(v0)), float(np.linalg.norm(pl.a))) < 1e-9:
        return
    Tb, cb = brake(p0, v0, pl.a, MotionLimits(pl.m.max_speed_m_s, accel_m_s2))
    stop = np.asarray(Poly(0.0, Tb, index, cb).states(np.array([Tb]))[0][0], dtype=float)
    stop[2] = max(stop[2], p0[2])
    T, c = fit_quintic(p0, v0, pl.a, stop, ZERO3, ZERO3, MotionLimits(pl.m.max_speed_m_s, accel_m_s2))
    if T > 0:
        pl.add(Poly(pl.t, pl.t + T, index, c))


def rejoin_plan(resume: Plan, resume_s: float, start: PlanStart, hold_s: float, stop_accel_m_s2: float = 0.0,
                previous: Plan | None = None) -> Plan:
    """The re-join after a loss of offboard (issue 23): from the vehicle's state ``start`` (position, velocity and
    yaw, paper frame, at ``start.time_s``; its acceleration and yaw rate are taken as zero), a smooth stop
    (:func:`_stop_above`, at up to ``stop_accel_m_s2`` or the mission's acceleration limit, the larger), a hold of
    ``hold_s`` where it stopped, a move
    within the same limits to ``resume``'s state (p, v, a) at ``resume_s`` (where the mission was left), then
    ``resume`` from ``resume_s`` on, later by the time the stop, hold and move took (added to ``delay_s``).
    Nothing of the mission is skipped or flown twice; yaw turns from the vehicle's to the mission's on the plan's
    usual blend."""
    m = resume.mission
    at = resume.locate(resume_s)
    first = resume.pieces[at]
    tau = max(float(resume_s) - first.t0, 0.0)
    p1, v1, a1 = (x[0] for x in first.states(np.array([tau])))
    start_s, yaw_rad = start.time_s, start.yaw_rad
    pl = _Planner(m, resume.origin_m, start_s, start.position_m, start.velocity_m_s, ZERO3)
    index = first.index
    _stop_above(pl, index, max(stop_accel_m_s2, m.max_accel_m_s2))
    pl.hold(index, hold_s)
    pl.quintic_to(index, p1, v1, a1)
    shift = pl.t - (first.t0 + tau)
    for k, piece in enumerate(resume.pieces[at:]):
        pl.pieces.append(_later(piece, shift, pl.t if k == 0 else piece.t0 + shift))
    starts = tuple(t + shift if t >= first.t0 else t for t in resume.segment_starts)
    return Plan(mission=m, origin_m=resume.origin_m, start_s=float(start_s), end_s=resume.end_s + shift,
                land=resume.land, pieces=tuple(pl.pieces), starts=tuple(p.t0 for p in pl.pieces),
                segment_starts=starts, yaw=_yaw_blend(float(start_s), float(yaw_rad), 0.0, resume.yaw.final_rad),
                version=resume.version + 1, previous=None if previous is None else replace(previous, previous=None),
                delay_s=resume.delay_s + shift)


def hold_plan(mission: Mission, origin_m, start: PlanStart, stop_accel_m_s2: float = 0.0, version: int = 0,
              previous: Plan | None = None) -> Plan:
    """The stop of :func:`rejoin_plan` from the vehicle's state ``start`` (as there: its acceleration and yaw rate
    taken as zero), then an endless hold where it stopped (a re-join the limits refused: the vehicle holds until a
    live command)."""
    start_s, yaw_rad = start.time_s, start.yaw_rad
    pl = _Planner(mission, origin_m, start_s, start.position_m, start.velocity_m_s, ZERO3)
    _stop_above(pl, 0, max(stop_accel_m_s2, mission.max_accel_m_s2))
    pl.hold(0, math.inf)
    hover = Mission((Hover(math.inf),), name="hold", origin=mission.origin, yaw_rad=mission.yaw_rad,
                    max_speed_m_s=mission.max_speed_m_s, max_accel_m_s2=mission.max_accel_m_s2)
    return Plan(mission=hover, origin_m=tuple(float(c) for c in origin_m), start_s=float(start_s), end_s=math.inf,
                land=False, pieces=tuple(pl.pieces), starts=tuple(p.t0 for p in pl.pieces), segment_starts=(start_s,),
                yaw=_yaw_blend(float(start_s), float(yaw_rad), 0.0, mission.yaw_rad), version=version,
                previous=None if previous is None else replace(previous, previous=None))
