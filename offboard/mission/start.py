"""Starting a mission: the one place a flight (offline or over MAVLink) turns a mission into its reference."""

from __future__ import annotations

from ..config import Config
from .limits import MissionLimits, validate
from .reference import MissionReference
from .segments import Mission, MissionError

__all__ = ["start_mission"]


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
