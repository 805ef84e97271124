"""Mission files and names: built-in names win, the shipped files load, every malformed file is refused with a
ConfigError naming the file, the segment and the key; the mission package stays pure."""

import json
from pathlib import Path

import pytest

from offboard.config import ConfigError
from offboard.mission import (BUILTIN_NAMES, Circle, Hover, Land, Mission, MissionError, builtin_mission,
                              load_mission, mission_from_dict, mission_to_dict)

from test_import_rules import IO_LIBRARIES, imported_modules, project_modules

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "configs" / "missions"

GOOD = """
[mission]
origin = "vehicle"
max_speed_m_s = 2.0

[[segment]]
kind = "takeoff"
altitude_m = 2.5

[[segment]]
kind = "circle"
centre_m = [3.0, 0.0, 2.5]
radius_m = 3.0
speed_m_s = 1.5

[[segment]]
kind = "land"
"""


def _write(tmp_path, text, name="m.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_builtin_names_resolve_first(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _write(tmp_path, GOOD, name="square")  # a file named like a built-in does not shadow it
    for name in BUILTIN_NAMES:
        assert load_mission(name) == builtin_mission(name)


def test_the_shipped_square_file_is_the_builtin():
    assert load_mission(MISSIONS / "square.toml") == builtin_mission("square")


def test_a_good_file_loads_with_its_defaults(tmp_path):
    m = load_mission(str(_write(tmp_path, GOOD)))
    assert m.name == "m" and m.origin == "vehicle" and m.max_accel_m_s2 == 2.0
    assert m.segments[1] == Circle((3.0, 0.0, 2.5), 3.0, 1.5) and m.segments[1].turns == 1.0
    assert isinstance(m.segments[-1], Land)


def test_endless_hover_from_toml_inf(tmp_path):
    m = load_mission(_write(tmp_path, '[[segment]]\nkind = "hover"\nduration_s = inf\n'))
    assert m.segments == (Hover(float("inf")),)


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_missions_round_trip_through_their_dict_and_json(name):
    m = builtin_mission(name)
    assert mission_from_dict(json.loads(json.dumps(mission_to_dict(m)))) == m


@pytest.mark.parametrize("text, expected", [
    ('[[segment]]\nkind = "spiral"\n', r"\[\[segment\]\] 1 has unknown kind 'spiral'; kinds: takeoff, hover, goto"),
    ('[[segment]]\naltitude_m = 2.0\n', r"\[\[segment\]\] 1 has no kind"),
    ('[[segment]]\nkind = "takeoff"\naltitude = 2.0\n', r"\[\[segment\]\] 1 \(takeoff\) has unknown key\(s\) "
                                                        r"altitude; known: altitude_m"),
    ('[[segment]]\nkind = "hover"\nduration_s = 1.0\n[[segment]]\nkind = "goto"\n',
     r"\[\[segment\]\] 2 \(goto\) is missing key\(s\) position_m"),
    ('[[segment]]\nkind = "goto"\nposition_m = [1.0, 2.0]\n',
     r"\[\[segment\]\] 1 \(goto\) position_m: must have 3 entries, got 2"),
    ('[[segment]]\nkind = "goto"\nposition_m = "home"\n', r"\[\[segment\]\] 1 \(goto\) position_m: must be a list"),
    ('[[segment]]\nkind = "hover"\nduration_s = "long"\n', r"\(hover\) duration_s: must be a number, got 'long'"),
    ('[[segment]]\nkind = "hover"\nduration_s = -1.0\n', r"\(hover\) duration_s: must be >= 0, got -1"),
    ('[[segment]]\nkind = "paper"\nduration_s = 5.0\nlead_in = 1\n', r"\(paper\) lead_in: must be true or false"),
    ('[[segment]]\nkind = "circle"\ncentre_m = [0, 0, 2]\nradius_m = 0.0\nspeed_m_s = 1.0\n',
     r"\(circle\) radius_m: must be a finite number > 0"),
    ('[[segment]]\nkind = "circle"\ncentre_m = [0, 0, 2]\nradius_m = 1.0\nspeed_m_s = 3.0\n',
     r"\[\[segment\]\] 1 \(circle\) speed_m_s: 3 m/s is above the mission's max_speed_m_s 2"),
    ('[[segment]]\nkind = "circle"\ncentre_m = [0, 0, 2]\nradius_m = 1.0\nspeed_m_s = 1.5\n',
     r"\(circle\) speed_m_s: 1.5 m/s on this curve needs 2.25 m/s\^2"),
    ('[[segment]]\nkind = "figure8"\ncentre_m = [0, 0, 2]\nhalf_length_m = 4.0\nhalf_width_m = 2.0\n'
     'speed_m_s = 1.5\nlaps = 0.01\n', r"\(figure8\) laps: 0.01 is too short to ramp up"),
    ('[[segment]]\nkind = "land"\n[[segment]]\nkind = "hover"\nduration_s = 1.0\n',
     r"\[\[segment\]\] 1 \(land\) land must be the last segment"),
    ('[[segment]]\nkind = "hover"\nduration_s = inf\n[[segment]]\nkind = "goto"\nposition_m = [0, 0, 1]\n',
     r"\[\[segment\]\] 1 \(hover\) duration_s: an endless hover must be the last"),
    ('[mission]\norigin = "home"\n[[segment]]\nkind = "land"\n',
     r"\[mission\] origin: must be one of vehicle, absolute"),
    ('[mission]\nmax_speed_m_s = "fast"\n[[segment]]\nkind = "land"\n', r"\[mission\] max_speed_m_s: must be a num"),
    ('[mission]\nspeed = 1.0\n[[segment]]\nkind = "land"\n', r"\[mission\] has unknown key\(s\) speed; known: name"),
    ('[mission]\nname = "empty"\n', r"no \[\[segment\]\] tables"),
    ('[misson]\n[[segment]]\nkind = "land"\n', r"unknown table\(s\) misson; known: \[mission\], \[\[segment\]\]"),
    ('[segment]\nkind = "land"\n', r"\[segment\] must be written \[\[segment\]\]"),
    ('[[segment]]\nkind = "goto"\nposition_m = [0, 0\n', r"not valid TOML"),
])
def test_a_malformed_file_is_refused_naming_file_segment_and_key(tmp_path, text, expected):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError, match=expected) as info:
        load_mission(path)
    message = str(info.value)
    assert message.startswith(str(path) + ": ") and "\n" not in message


@pytest.mark.parametrize("table, key, value, kind", [
    ('[[segment]]\nkind = "goto"\n', "position_m", '"home"', "vec3"),
    ('[[segment]]\nkind = "paper"\nduration_s = 5.0\n', "lead_in", "1", bool),
    ('[[segment]]\nkind = "hover"\n', "duration_s", "nan", float),
    ('[mission]\n', "yaw_rad", "[0.0]", float),
    ('[mission]\n', "name", "3", str),
])
def test_a_bad_type_is_refused_in_the_config_loaders_words(tmp_path, table, key, value, kind):
    """One coercer for configs and missions: a mission's bad value is refused with coerce_value's own problem text,
    after the mission file and the place in it."""
    import numpy as np

    from offboard.config import coerce_value, toml_value

    text = table + f"{key} = {value}\n" + ("" if table.startswith("[[") else '[[segment]]\nkind = "land"\n')
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    with pytest.raises(ConfigError) as config_says:
        coerce_value(toml_value(value), np.ndarray if kind == "vec3" else kind, key, 3 if kind == "vec3" else None,
                     finite=False)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and message.endswith(f"{key}: {config_says.value.problem}"), message


def test_an_unknown_name_is_refused_listing_the_builtins():
    with pytest.raises(ConfigError, match=r"unknown mission 'circle': not a built-in \(paper, hover, figure8, "
                                          r"square\) and no such file"):
        load_mission("circle")


def test_missions_built_in_code_are_checked_too():
    with pytest.raises(MissionError, match=r"segment 1 \(circle\) speed_m_s: 3 m/s is above"):
        Mission((Circle((0, 0, 2), 5.0, 3.0),))
    with pytest.raises(MissionError, match="at least one segment"):
        Mission(())


def test_the_mission_package_is_pure():
    """No I/O library, and of the project only the shared layers (config, model) and itself: the offline loop,
    the service and simbridge may all use it."""
    checked, bad = 0, []
    for path, module, is_package in project_modules():
        if not module.startswith("offboard.mission"):
            continue
        checked += 1
        for line, name in imported_modules(path.read_text(), module, is_package):
            root = name.split(".")[0]
            if root in IO_LIBRARIES or (root in ("offboard", "simbridge") and not name.startswith(
                    ("offboard.mission", "offboard.config", "offboard.model"))):
                bad.append(f"{module}:{line} imports {name}")
    assert checked >= 7 and not bad, bad
