"""Missions from TOML files (``--mission FILE``) and by built-in name: ``load_mission(name_or_path)``.

The file format (every key in SI units, angles in rad, positions relative to the mission origin, paper frame:
x, y horizontal, z up)::

    [mission]                  # optional; these are the defaults
    name = ""                  # shown in logs and summaries (default: the file name)
    origin = "vehicle"         # "vehicle": where the vehicle is when the mission starts; "absolute": the frame's 0
    yaw_rad = 0.0              # the yaw flown throughout
    max_speed_m_s = 2.0        # the smoothing's limits: gotos, stops and curve ramps keep within them
    max_accel_m_s2 = 2.0
    tracked_max_error_m = 0.5  # optional: the mission's tracking tolerance (m); absent: [outcome]'s

    [[segment]]                # one table per segment, flown in order
    kind = "takeoff"
    altitude_m = 2.5

    [[segment]]
    kind = "goto"
    position_m = [4.0, 0.0, 2.5]

    [[segment]]
    kind = "land"              # optional, last: hand over to the autopilot's LAND (offline: the run ends)

The kinds and their keys (``=`` gives the default of an optional key):

* ``takeoff``: ``altitude_m`` (above the origin).
* ``hover``: ``duration_s`` (``inf``: until a live command).
* ``goto``: ``position_m``.
* ``circle``: ``centre_m``, ``radius_m``, ``speed_m_s``, ``turns = 1``, ``clockwise = false``,
  ``start_angle_rad`` (default: the point nearest the vehicle).
* ``figure8``: ``centre_m``, ``half_length_m`` (along x), ``half_width_m`` (along y), ``speed_m_s``, ``laps = 1``.
* ``paper``: ``duration_s``, ``lead_in = true``, ``offset_m = [0, 0, 0]`` ((64) starts at (8, 0, 0) + offset_m).
* ``land``: no keys.

Unknown tables, kinds or keys, missing keys, wrong types and bad values are refused with a
:class:`~offboard.config.ConfigError` naming the file, the segment (numbered from 1) and the key. The same
structure, as a dict (e.g. JSON from the command plane), goes through :func:`mission_from_dict`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ..config import ConfigError, check_keys, read_toml
from .builtin import BUILTIN_NAMES, builtin_mission
from .segments import SEGMENT_KINDS, Mission, MissionError

__all__ = ["load_mission", "load_mission_file", "mission_from_dict", "mission_to_dict"]

_MISSION_KEYS = ("name", "origin", "yaw_rad", "max_speed_m_s", "max_accel_m_s2", "tracked_max_error_m")


def _segment(raw, n: int, where: str):
    """Segment number n (from 1) from its table."""
    at = f"{where}: [[segment]] {n}"
    if not isinstance(raw, dict):
        raise ConfigError(f"{at} must be a table, got {raw!r}")
    kind = raw.get("kind")
    if kind is None:
        raise ConfigError(f"{at} has no kind; kinds: {', '.join(SEGMENT_KINDS)}")
    if kind not in SEGMENT_KINDS:
        raise ConfigError(f"{at} has unknown kind {kind!r}; kinds: {', '.join(SEGMENT_KINDS)}")
    cls = SEGMENT_KINDS[kind]
    at = f"{at} ({kind})"
    fields = dataclasses.fields(cls)
    names = [f.name for f in fields]
    check_keys({k: v for k, v in raw.items() if k != "kind"}, names, at)
    missing = [f.name for f in fields if f.name not in raw and f.default is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"{at} is missing key(s) {', '.join(missing)}")
    try:
        return cls(**{k: v for k, v in raw.items() if k != "kind"})
    except MissionError as exc:
        raise ConfigError(f"{at} {exc.key + ': ' if exc.key else ''}{exc.message}") from None


def mission_from_dict(raw: dict, where: str = "<dict>", default_name: str = "") -> Mission:
    """A :class:`Mission` from the parsed file structure (``mission`` table, ``segment`` list of tables)."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: a mission must be a table, got {raw!r}")
    unknown = sorted(set(raw) - {"mission", "segment"})
    if unknown:
        raise ConfigError(f"{where}: unknown table(s) {', '.join(unknown)}; known: [mission], [[segment]]")
    head = raw.get("mission", {})
    if not isinstance(head, dict):
        raise ConfigError(f"{where}: [mission] must be a table, got {head!r}")
    check_keys(head, _MISSION_KEYS, f"{where}: [mission]")
    segments = raw.get("segment")
    if isinstance(segments, dict):
        raise ConfigError(f"{where}: [segment] must be written [[segment]], one table per segment")
    if not isinstance(segments, list) or not segments:
        raise ConfigError(f"{where}: no [[segment]] tables: a mission needs at least one segment")
    parsed = tuple(_segment(s, n, where) for n, s in enumerate(segments, start=1))
    try:
        return Mission(parsed, **{"name": default_name, **head})
    except MissionError as exc:
        if exc.index is not None:
            raise ConfigError(f"{where}: [[segment]] {exc.index + 1} ({exc.kind}) "
                              f"{exc.key + ': ' if exc.key else ''}{exc.message}") from None
        raise ConfigError(f"{where}: [mission] {exc.key + ': ' if exc.key else ''}{exc.message}") from None


def mission_to_dict(mission: Mission) -> dict:
    """The file structure of ``mission`` (round-trips through :func:`mission_from_dict`; JSON-able)."""
    head = {k: getattr(mission, k) for k in _MISSION_KEYS if getattr(mission, k) is not None}
    segments = []
    for seg in mission.segments:
        row = {"kind": seg.kind}
        for f in dataclasses.fields(seg):
            value = getattr(seg, f.name)
            if value is not None:
                row[f.name] = list(value) if isinstance(value, tuple) else value
        segments.append(row)
    return {"mission": head, "segment": segments}


def load_mission_file(path: str | Path) -> Mission:
    """Read and check a mission TOML file; its name defaults to the file's stem."""
    path = Path(path)
    return mission_from_dict(read_toml(path, "mission"), where=str(path), default_name=path.stem)


def load_mission(name_or_path: str | Path) -> Mission:
    """A built-in mission by name (``paper``, ``hover``, ``figure8``, ``square``: names win), else a file."""
    if isinstance(name_or_path, str) and name_or_path in BUILTIN_NAMES:
        return builtin_mission(name_or_path)
    path = Path(name_or_path)
    if not path.exists():
        raise ConfigError(f"unknown mission {str(name_or_path)!r}: not a built-in ({', '.join(BUILTIN_NAMES)}) "
                          "and no such file")
    return load_mission_file(path)
