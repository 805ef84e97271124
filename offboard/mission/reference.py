"""A mission as a ``ReferenceSource``: ``MissionReference`` samples the plan at 1 kHz and re-plans on command.

Clocks: ``t_s`` everywhere is the caller's reference clock (the same ``t`` the offline loop and the service pass
to ``sample``); the mission starts at ``start_time_s`` on it.

Re-planning (``goto``, ``hover``, ``replace``) starts the new plan from the reference's own state at ``t_now``
(position, velocity, acceleration, yaw and yaw rate as ``sample`` gives them), so the running reference changes
without a step. A new plan is checked against the reference's ``limits`` before it replaces the running one; a
refused command leaves the running plan exactly as it was. An accepted one keeps the plan it replaced for the
times before the command (one plan back), so the reference stays a function of time across it. The swap is one
attribute assignment, so the control loop may sample while another thread re-plans; two commands must not
re-plan at once (the command plane serialises them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .limits import MissionLimits, moving_duration_s, validate
from .plan import Plan, PlanStart, build_plan, hold_plan, rejoin_plan
from .segments import Goto, Hover, Mission, MissionError

__all__ = ["MissionReference", "Phase", "Verdict", "MAX_LIVE_MOVING_S"]

# OURS: a live re-plan is checked against the limits between two control steps, sampled at 100 Hz; one
# that moves for longer than this (its check: about 15 ms) would stall the loop for seconds (a 1e5 s paper segment:
# 1.5 s), and a vehicle without setpoints for a second leaves offboard. A longer mission flies from a file.
MAX_LIVE_MOVING_S = 600.0


@dataclass(frozen=True)
class Phase:
    """Where the mission is at a time."""

    index: int  # the active segment of the running mission (0-based); len(segments) after an end without land
    kind: str  # its kind ("goto", ...); "land" once at the land marker, "end" after the end of a mission without
    segment_t_s: float  # time since that segment began (s)
    done: bool  # the mission reached land, or its last segment ended (offline, the run ends here)
    land: bool  # done at a land marker: the flight hands the vehicle to the autopilot's LAND
    version: int  # 0 for the mission as started, +1 per accepted re-plan


@dataclass(frozen=True)
class Verdict:
    """The answer to a live command: accepted, or refused with the reason (one line)."""

    accepted: bool
    reason: str

    def __bool__(self) -> bool:
        return self.accepted


class _Buffer:
    """A reference buffer of our own, for reading the reference's state without touching the caller's."""

    def __init__(self):
        self.position_m, self.velocity_m_s, self.acceleration_m_s2 = np.zeros(3), np.zeros(3), np.zeros(3)
        self.yaw_rad = self.yaw_rate_rad_s = 0.0


def _sample(plan: Plan, t_s: float, out):
    if t_s < plan.start_s and plan.previous is not None:  # before the last re-plan: what was flown then
        plan = plan.previous
    cursor = plan.cursor
    piece = plan.pieces[cursor[0]]
    if not piece.t0 <= t_s < piece.t1:  # moved on: find the piece (bisection), remember it
        cursor[0] = plan.locate(t_s)
        piece = plan.pieces[cursor[0]]
    tau = t_s - piece.t0
    piece.sample(tau if tau > 0.0 else 0.0, out)
    yaw = plan.yaw
    if t_s >= yaw.t1_s:
        out.yaw_rad, out.yaw_rate_rad_s = yaw.final_rad, 0.0
    else:
        out.yaw_rad, out.yaw_rate_rad_s = yaw.at(t_s)
    return out


class MissionReference:
    """A mission flown from the vehicle's start state, as a :class:`~offboard.model.scenario.ReferenceSource`.

    ``start_position_m`` (and ``start_velocity_m_s``, default at rest; paper frame) is the vehicle's state when
    the mission starts at ``start_time_s``: it is the mission origin unless the mission's origin is "absolute",
    and the plan starts from it (apart from a paper segment without lead-in). ``start_yaw_rad``, if given, is the
    vehicle's yaw: the reference turns smoothly from it to the mission's yaw (absolute missions keep their yaw
    from t = 0, as the paper's scenario does). ``limits`` check every live command (None: none checked).
    """

    def __init__(self, mission: Mission, start_time_s: float, start_position_m, start_velocity_m_s=None,
                 start_yaw_rad: float | None = None, limits: MissionLimits | None = None,
                 gravity_m_s2: float = 9.81):
        if not isinstance(mission, Mission):
            raise TypeError(f"expected a Mission, got {type(mission).__name__}")
        self.vehicle_origin_m = tuple(float(c) for c in np.asarray(start_position_m, dtype=float).reshape(3))
        velocity = (0.0, 0.0, 0.0) if start_velocity_m_s is None else np.asarray(start_velocity_m_s, float)
        self.limits, self.gravity_m_s2 = limits, float(gravity_m_s2)
        yaw = start_yaw_rad if mission.origin == "vehicle" else None
        self._plan = build_plan(mission, self.origin_for(mission),
                                PlanStart(float(start_time_s), self.vehicle_origin_m, velocity, yaw_rad=yaw))

    # ------------------------------------------------------------------------------------------- the hot path

    def sample(self, t_s: float, out):
        """Fill ``out`` with the reference at ``t_s`` (reference clock) and return it. No allocation."""
        return _sample(self._plan, t_s, out)

    # ----------------------------------------------------------------------------------------------- reading

    @property
    def plan(self) -> Plan:
        """The running plan (what ``validate`` checks)."""
        return self._plan

    @property
    def mission(self) -> Mission:
        """The running mission (after a live command, the command's own one-segment mission)."""
        return self._plan.mission

    @property
    def end_time_s(self) -> float:
        """Reference-clock time at which the running mission is done (inf if it never is, e.g. after a live
        goto or hover): the offline loop runs until here."""
        return self._plan.end_s

    def origin_for(self, mission: Mission) -> tuple[float, float, float]:
        """The origin ``mission``'s positions are relative to: the vehicle's start, or zero if absolute."""
        return (0.0, 0.0, 0.0) if mission.origin == "absolute" else self.vehicle_origin_m

    def phase(self, t_s: float) -> Phase:
        """Which segment is active at ``t_s`` and whether the mission is done."""
        plan = self._plan
        if t_s < plan.start_s and plan.previous is not None:
            plan = plan.previous
        index = plan.pieces[plan.locate(t_s)].index
        begun = plan.segment_starts[index] if index < len(plan.segment_starts) else plan.end_s
        done = t_s >= plan.end_s
        kind = plan.kind(index)
        return Phase(index, kind, max(t_s - begun, 0.0), done, done and plan.land, plan.version)

    def state(self, t_s: float) -> _Buffer:
        """The reference at ``t_s`` in a fresh buffer (for telemetry and tests; the loop uses ``sample``)."""
        return _sample(self._plan, t_s, _Buffer())

    # ------------------------------------------------------------------------------------------ re-planning

    def goto(self, t_s: float, position_m) -> Verdict:
        """Leave the mission and fly to ``position_m`` (relative to the running mission's origin), then hover."""
        try:
            seg = Goto(position_m)
        except MissionError as exc:
            return Verdict(False, f"refused: bad values: {exc}")
        return self._replan(t_s, self._live((seg, Hover(math.inf)), seg.describe()))

    def hover(self, t_s: float) -> Verdict:
        """Leave the mission: stop smoothly where the reference is and hold there."""
        return self._replan(t_s, self._live((Hover(math.inf),), "hover"))

    def replace(self, t_s: float, mission: Mission) -> Verdict:
        """Fly ``mission`` from now on, starting from the reference's current state. A "vehicle" origin means
        the running origin (where the vehicle was when offboard began), so the geofence keeps its place."""
        if not isinstance(mission, Mission):
            return Verdict(False, f"refused: bad values: not a mission ({type(mission).__name__})")
        return self._replan(t_s, mission)

    def rejoin(self, t_s: float, resume: Plan, resume_s: float, position_m, velocity_m_s, yaw_rad: float,
               hold_s: float) -> Verdict:
        """Offboard re-entered at ``t_s`` with the vehicle at ``position_m`` / ``velocity_m_s`` / ``yaw_rad``:
        stop it smoothly there (as quickly as ``limits``' acceleration allows, never ending lower), hold
        ``hold_s``, then re-join ``resume`` (the plan flown when offboard was lost) at its state at ``resume_s``
        (when it was lost), and fly the rest of it from there, later by the time this took
        (:func:`~.plan.rejoin_plan`); within the mission's speed and acceleration limits, checked against
        ``limits`` (the stop is not: it only slows the vehicle down). If the check refuses it (the vehicle is
        outside the fence, say), or the values are bad, the vehicle holds where it stops
        (:func:`~.plan.hold_plan`), and the verdict says why."""
        old = self._plan
        try:
            args = (float(t_s), np.asarray(position_m, float).reshape(3), np.asarray(velocity_m_s, float).reshape(3),
                    float(yaw_rad))
            if not all(np.all(np.isfinite(a)) for a in args) or not math.isfinite(resume_s):
                raise ValueError(f"a non-finite re-entry state or time {args!r}, {resume_s!r}")
            stop = self.limits.max_accel_m_s2 if self.limits is not None else 0.0  # the stop: as quick as allowed
            start = PlanStart(args[0], args[1], args[2], yaw_rad=args[3])
            new = rejoin_plan(resume, float(resume_s), start, float(hold_s), stop, previous=old)
            # (the stop is not judged: it only slows the vehicle down from whatever speed it re-entered at)
            stopping = float(np.linalg.norm(args[2])) >= 1e-9  # (then the plan's first piece is the stop)
            judged = replace(new, pieces=new.pieces[1:], starts=new.starts[1:]) if stopping else new
            problems = validate(judged, self.limits, self.gravity_m_s2) if self.limits is not None else []
        except (MissionError, ValueError) as exc:
            problems = [f"bad values: {exc}"]
        if not problems:
            self._plan = new
            return Verdict(True, f"accepted: re-join {resume.mission.name or 'the mission'} at its t = "
                                 f"{resume_s:.2f} s, {new.delay_s - resume.delay_s:.2f} s later")
        p = np.nan_to_num(np.asarray(position_m, float).reshape(3))
        v = np.nan_to_num(np.asarray(velocity_m_s, float).reshape(3))
        start = PlanStart(float(t_s), p, v, yaw_rad=float(yaw_rad) if math.isfinite(yaw_rad) else 0.0)
        self._plan = hold_plan(resume.mission, resume.origin_m, start,
                               self.limits.max_accel_m_s2 if self.limits is not None else 0.0,
                               version=old.version + 1, previous=old)
        return Verdict(False, "refused: " + "; ".join(problems) + " (holding where the vehicle stops)")

    def _live(self, segments, name: str) -> Mission:
        m = self._plan.mission
        return Mission(segments, name=name, origin=m.origin, yaw_rad=m.yaw_rad, max_speed_m_s=m.max_speed_m_s,
                       max_accel_m_s2=m.max_accel_m_s2)

    def _replan(self, t_s: float, mission: Mission) -> Verdict:
        old = self._plan
        if not (isinstance(t_s, (int, float)) and math.isfinite(t_s) and t_s >= old.start_s):
            return Verdict(False, f"refused: bad values: time {t_s!r} is not a time at or after the running "
                                  f"plan's start ({old.start_s:g} s)")
        now = _sample(old, float(t_s), _Buffer())
        try:
            start = PlanStart(float(t_s), now.position_m, now.velocity_m_s, now.acceleration_m_s2, now.yaw_rad,
                              now.yaw_rate_rad_s)
            new = build_plan(mission, self.origin_for(mission), start, version=old.version + 1, previous=old)
        except (MissionError, ValueError) as exc:
            return Verdict(False, f"refused: bad values: {exc}")
        if self.limits is not None:
            moving = moving_duration_s(new)
            if not moving <= MAX_LIVE_MOVING_S:
                return Verdict(False, f"refused: the new plan moves for {moving:.0f} s, longer than a live command "
                                      f"may ({MAX_LIVE_MOVING_S:g} s: checking it would stall the control loop); "
                                      "fly it as a mission file")
            problems = validate(new, self.limits, self.gravity_m_s2)
            if problems:
                return Verdict(False, "refused: " + "; ".join(problems))
        self._plan = new
        return Verdict(True, f"accepted: {mission.describe()}")
