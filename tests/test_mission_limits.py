"""Limits validation: every built-in fits the default limits; each limit broken is refused with what, where, when."""

import math

import pytest

from offboard.mission import (BUILTIN_NAMES, DEFAULT_LIMITS, Circle, Goto, Hover, Land, Mission, MissionLimits,
                              MissionReference, Takeoff, builtin_mission, validate)
from offboard.mission.builtin import ALTITUDE_M

ORIGIN = (0.0, 0.0, 0.0)


def _ref(mission, start=ORIGIN):
    return MissionReference(mission, 0.0, start)


def _limits(**changes):
    base = dict(geofence_min_m=DEFAULT_LIMITS.geofence_min_m, geofence_max_m=DEFAULT_LIMITS.geofence_max_m,
                max_speed_m_s=DEFAULT_LIMITS.max_speed_m_s, max_accel_m_s2=DEFAULT_LIMITS.max_accel_m_s2,
                max_tilt_rad=DEFAULT_LIMITS.max_tilt_rad)
    return MissionLimits(**{**base, **changes})


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_every_builtin_fits_the_default_limits(name):
    ref = _ref(builtin_mission(name), (7.0, 1.0, 0.0) if name == "paper" else ORIGIN)
    assert validate(ref, DEFAULT_LIMITS) == []


@pytest.mark.parametrize("name", [n for n in BUILTIN_NAMES if n != "paper"])
def test_builtins_fly_at_the_chosen_size(name):
    """Values for a real 2 kg quad and the paper's frame alike: 2.5 m up, at most 2 m/s and 2 m/s^2."""
    ref = _ref(builtin_mission(name))
    assert ref.state(ref.end_time_s).position_m[2] == pytest.approx(ALTITUDE_M)
    assert validate(ref, _limits(max_speed_m_s=2.0, max_accel_m_s2=2.0, geofence_min_m=(-5, -5, -0.01),
                                 geofence_max_m=(5, 5, ALTITUDE_M + 0.01))) == []


def test_a_goto_out_of_the_fence_says_what_where_and_when():
    ref = _ref(Mission((Takeoff(2.0), Goto((30.0, 0.0, 2.0)), Land())))
    problems = validate(ref, DEFAULT_LIMITS)
    assert len(problems) == 1, problems
    assert problems[0].startswith("goto (30, 0, 2) leaves the geofence x <= 20 m at t = ")
    t = float(problems[0].split("t = ")[1].split(" s")[0])
    start = ref.plan.segment_starts[1]
    assert start < t < ref.plan.segment_starts[2], "while the goto flies"
    assert ref.state(t + 0.05).position_m[0] > 20.0 > ref.state(t - 0.15).position_m[0]


def test_the_fence_floor_and_each_side_are_checked():
    ref = _ref(Mission((Goto((0.0, -3.0, -2.0)),)))
    problems = validate(ref, _limits(geofence_min_m=(-1.0, -1.0, -0.5)))
    assert any("leaves the geofence y >= -1 m" in p for p in problems)
    assert any("leaves the geofence z >= -0.5 m" in p for p in problems)


def test_speed_acceleration_and_tilt_are_refused_with_their_values():
    fast = Mission((Takeoff(2.0), Circle((0, 0, 2), 8.0, 4.0, 1.0), Land()), max_speed_m_s=4.0, max_accel_m_s2=4.0)
    problems = validate(_ref(fast), _limits(max_speed_m_s=3.0, max_accel_m_s2=1.5, max_tilt_rad=0.1))
    text = "\n".join(problems)
    assert "circle r = 8 m about (0, 0, 2) asks for a speed of 4 m/s, above max_speed_m_s 3, from t = " in text
    assert "asks for an acceleration of" in text and "above max_accel_m_s2 1.5" in text
    assert "asks for a tilt of" in text and "above max_tilt_rad 0.1" in text


def test_tilt_is_the_angle_the_acceleration_demands():
    """atan(|a_xy| / (g + a_z)): a 2 m/s^2 horizontal push tilts 11.5 deg; g given or 9.81."""
    ref = _ref(Mission((Goto((10.0, 0.0, 0.0)),), max_accel_m_s2=2.0, max_speed_m_s=5.0))
    tilt = math.atan(2.0 / 9.81)
    assert validate(ref, _limits(max_tilt_rad=tilt * 1.001)) == []
    assert validate(ref, _limits(max_tilt_rad=tilt * 0.99))
    assert validate(ref, _limits(max_tilt_rad=tilt * 1.001), gravity_m_s2=9.0), "less gravity, more tilt"


def test_an_endless_hold_out_of_the_fence_is_said_once():
    ref = _ref(Mission((Goto((0.0, 0.0, 50.0)), Hover(math.inf))))
    assert len(validate(ref, DEFAULT_LIMITS)) == 1


def test_a_live_plan_is_refused_at_its_time_on_the_flight_clock_and_since_the_command():
    """The time the flight's own clock shows (the progress line's, controller.csv's t_s), and how long after the
    command: neither reads as a time in the past or one far ahead."""
    ref = MissionReference(builtin_mission("figure8"), 0.0, ORIGIN, limits=DEFAULT_LIMITS)
    verdict = ref.goto(40.0, (0.0, 25.0, 2.5))
    t = float(verdict.reason.split("t = ")[1].split(" s")[0])
    after = float(verdict.reason.split(" s (")[1].split(" s after it starts)")[0])
    assert not verdict and 40.0 < t < 80.0 and after == pytest.approx(t - 40.0, abs=0.11), verdict.reason
    # a mission from its start (t = 0): the one time, nothing more to say
    far = MissionReference(Mission((Goto((0.0, 25.0, 2.5)),)), 0.0, ORIGIN)
    (problem,) = validate(far, DEFAULT_LIMITS)
    assert "leaves the geofence y <= 20 m at t = " in problem and "after it starts" not in problem, problem


@pytest.mark.parametrize("bad, match", [
    (dict(geofence_min_m=(1.0, -1.0, 0.0), geofence_max_m=(0.0, 1.0, 1.0)), "must be below"),
    (dict(max_speed_m_s=0.0), "max_speed_m_s must be > 0"),
    (dict(geofence_max_m=(1.0, 1.0)), "3 finite numbers"),
])
def test_bad_limits_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        _limits(**bad)
