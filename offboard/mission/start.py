"""Starting a mission: the one place a flight (offline or over MAVLink) turns a mission into its reference."""

from __future__ import annotations

import dataclasses

from ..config import Config, ConfigError
from .limits import MissionLimits, validate
from .reference import MissionReference
from .segments import Mission, MissionError

__all__ = ["start_mission", "judged_by_mission"]


def start_mission(mission: Mission, cfg: Config, start_time_s: float, position_m, velocity_m_s=None,
                  yaw_rad: float | None = None) -> MissionReference:
    """``mission`` flown from a start state (paper frame), checked against ``cfg``'s ``[limits]``; MissionError
    (a ValueError) naming every breach otherwise. Live re-plans are checked against the same limits."""
    limits = MissionLimits.from_config(cfg.limits)
    g = cfg.model.gravity_m_s2
    ref = MissionReference(mission, start_time_s, position_m, velocity_m_s, start_yaw_rad=yaw_rad, limits=limits,
                           gravity_m_s2=g)
    problems = validate(ref, limits, gravity_m_s2=g)
    if problems:
        raise MissionError(f"mission {mission.name or '(unnamed)'} refused by [limits]: " + "; ".join(problems))
    return ref


def judged_by_mission(cfg: Config, mission: Mission | None) -> Config:
    """``cfg`` with the mission's tracking tolerance as ``[outcome] tracked_max_error_m`` (issue 21: "tracked:
    within the mission's tolerance, set in the mission file"); ``cfg`` itself when the mission sets none (or there
    is no mission). A run is judged by the tolerance of the mission it starts with; a mission sent in flight keeps
    the run's. ConfigError when the tolerance is not below ``[outcome] lost_threshold_m``: a run lost at 2 m
    cannot be tracked at 2 m or more."""
    tol = getattr(mission, "tracked_max_error_m", None)
    if tol is None:
        return cfg
    lost = cfg.outcome.lost_threshold_m
    if not tol < lost:
        raise ConfigError(f"mission {mission.name or '(unnamed)'}: tracked_max_error_m = {tol:g} m must be below "
                          f"[outcome] lost_threshold_m = {lost:g} m")
    return dataclasses.replace(cfg, outcome=dataclasses.replace(cfg.outcome, tracked_max_error_m=float(tol)))
