"""Missions: what the vehicle flies, as a pure package (no I/O but reading a mission file).

A :class:`Mission` is a list of segments (takeoff, hover, goto, circle, figure8, the paper's (64), land) with a
yaw, a mission origin and the limits its smoothing keeps to. :class:`MissionReference` flies one from the
vehicle's start state as a ``ReferenceSource`` (``sample(t, out)``), tells the ``phase`` and re-plans live
(``goto``, ``hover``, ``replace``) without a step. :func:`validate` checks a plan against
:class:`MissionLimits` before it flies. Missions come by built-in name or from TOML (:func:`load_mission`).

Modules, one job each: ``trajectory`` (the maths of the pieces), ``segments`` (the mission as data),
``plan`` (mission + start state -> pieces), ``reference`` (sampling and re-planning), ``limits`` (validation),
``builtin`` (the named missions), ``loader`` (files).
"""

from .builtin import BUILTIN_NAMES, builtin_mission
from .limits import DEFAULT_LIMITS, MissionLimits, validate
from .loader import load_mission, load_mission_file, mission_from_dict, mission_to_dict
from .plan import Plan, build_plan
from .reference import MissionReference, Phase, Verdict
from .start import judged_by_mission, start_mission
from .segments import (SEGMENT_KINDS, Circle, Figure8, Goto, Hover, Land, Mission, MissionError, PaperSegment,
                       Takeoff)

__all__ = ["Mission", "MissionError", "Takeoff", "Hover", "Goto", "Circle", "Figure8", "PaperSegment", "Land",
           "SEGMENT_KINDS", "MissionReference", "Phase", "Verdict", "MissionLimits", "DEFAULT_LIMITS", "validate",
           "Plan", "build_plan", "BUILTIN_NAMES", "builtin_mission", "load_mission", "load_mission_file",
           "mission_from_dict", "mission_to_dict", "start_mission", "judged_by_mission"]
