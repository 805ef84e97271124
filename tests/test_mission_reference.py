"""MissionReference: the paper built-in is PaperReference bit for bit; every other mission starts from the vehicle's
state and has no step in p, v, a anywhere (segment boundaries, re-plans); phases; live re-planning and refusals."""

import math
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from offboard.control.types import Reference
from offboard.mission import (BUILTIN_NAMES, DEFAULT_LIMITS, Circle, Goto, Hover, Land, Mission, MissionReference,
                              PaperSegment, Takeoff, builtin_mission, load_mission)
from offboard.model.scenario import PaperReference

ROOT = Path(__file__).resolve().parents[1]
PAPER_START_M = (7.0, 1.0, 0.0)  # Section IV: p(0)


def _dense(ref, t0, t1, dt=1e-3):
    ts = np.arange(t0, t1, dt)
    out, r = np.empty((len(ts), 9)), Reference()
    for k, t in enumerate(ts):
        ref.sample(float(t), r)
        out[k] = (*r.position_m, *r.velocity_m_s, *r.acceleration_m_s2)
    return ts, out


def assert_smooth_at(ref, t, eps=1e-9, tol=1e-6):
    """No step in p, v, a across t."""
    a, b = ref.state(t - eps), ref.state(t + eps)
    for name in ("position_m", "velocity_m_s", "acceleration_m_s2"):
        jump = np.abs(getattr(a, name) - getattr(b, name)).max()
        assert jump < tol, f"{name} steps by {jump:.3g} at t = {t:.4f} s"


def assert_smooth(ref, t0, t1, dt=1e-3, max_speed=3.6, max_accel=2.1, max_jerk=50.0):
    """Dense sampling: every 1 ms step moves p, v, a by no more than the bounds allow (no step anywhere), and
    v, a are the derivatives of p, v."""
    ts, x = _dense(ref, t0, t1, dt)
    d = np.abs(np.diff(x, axis=0))
    assert d[:, 0:3].max() <= max_speed * dt * 1.01
    assert d[:, 3:6].max() <= max_accel * dt * 1.01
    assert d[:, 6:9].max() <= max_jerk * dt
    mid = 0.5 * (x[1:] + x[:-1])
    assert np.allclose(np.diff(x[:, 0:3], axis=0) / dt, mid[:, 3:6], atol=1e-3)
    assert np.allclose(np.diff(x[:, 3:6], axis=0) / dt, mid[:, 6:9], atol=5e-3)


def _boundaries(ref):
    return [t for t in ref.plan.starts[1:] if math.isfinite(t)]


# --------------------------------------------------------------------------------------------- the paper

def test_the_paper_builtin_is_paper_reference_bit_for_bit():
    ref, paper = MissionReference(builtin_mission("paper"), 0.0, PAPER_START_M), PaperReference(0.0)
    a, b = Reference(), Reference()
    for k in range(60001):  # the offline loop's clock, t = k dt
        t = k * 0.001
        ref.sample(t, a)
        paper.sample(t, b)
        for name in ("position_m", "velocity_m_s", "acceleration_m_s2"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), (name, t)
        assert (a.yaw_rad, a.yaw_rate_rad_s) == (b.yaw_rad, b.yaw_rate_rad_s)
    assert np.linalg.norm(ref.state(0.0).position_m - PAPER_START_M) == pytest.approx(math.sqrt(2.0)), \
        "the scenario's 1.4 m initial offset is kept"


def test_the_paper_builtin_ends_at_60_s_with_land():
    ref = MissionReference(builtin_mission("paper"), 0.0, PAPER_START_M)
    assert ref.end_time_s == 60.0
    assert ref.phase(59.999).kind == "paper" and not ref.phase(59.999).done
    end = ref.phase(60.0)
    assert end.done and end.land and end.kind == "land"
    assert_smooth(ref, 59.0, 65.0, max_accel=3.0)  # past the end: a smooth stop, not a freeze


# ------------------------------------------------------------------------------------ missions from the vehicle

MISSIONS = [(name, lambda n=name: builtin_mission(n)) for name in BUILTIN_NAMES if name != "paper"] + [
    ("tour.toml", lambda: load_mission(ROOT / "configs" / "missions" / "tour.toml")),
    ("every-kind", lambda: Mission((Circle((2, 1, 1), 1.5, 1.0, 0.75, clockwise=True), PaperSegment(5.0),
                                    Hover(1.0), Goto((-1, -1, 2)), Land()), name="every-kind")),
]


@pytest.mark.parametrize("name, make", MISSIONS, ids=[m[0] for m in MISSIONS])
def test_missions_start_from_the_vehicle_and_never_step(name, make):
    start, vel = np.array([3.0, -2.0, 0.1]), np.array([0.5, 0.2, 0.0])
    ref = MissionReference(make(), 5.0, start, vel)
    first = ref.state(5.0)
    assert np.allclose(first.position_m, start) and np.allclose(first.velocity_m_s, vel)
    assert np.allclose(first.acceleration_m_s2, 0.0)
    assert np.allclose(ref.state(0.0).position_m, start), "before the start: the start"
    for t in _boundaries(ref):
        assert_smooth_at(ref, t)
    assert_smooth(ref, 5.0, ref.end_time_s + 2.0)


def test_the_origin_is_the_vehicle_and_absolute_is_zero():
    goto = (Takeoff(2.0), Goto((1.0, 2.0, 2.0)), Hover(1.0))
    rel = MissionReference(Mission(goto), 0.0, (10.0, 20.0, 5.0))
    ab = MissionReference(Mission(goto, origin="absolute"), 0.0, (10.0, 20.0, 5.0))
    assert np.allclose(rel.state(rel.end_time_s).position_m, (11.0, 22.0, 7.0))
    assert np.allclose(ab.state(ab.end_time_s).position_m, (1.0, 2.0, 2.0))


def test_phases_follow_the_segments():
    ref = MissionReference(builtin_mission("square"), 0.0, (0, 0, 0))
    seen = []
    for t in np.arange(0.0, ref.end_time_s + 1.0, 0.05):
        ph = ref.phase(t)
        if not seen or seen[-1][0] != ph.index:
            seen.append((ph.index, ph.kind, ph.done))
        assert ph.segment_t_s >= 0.0 and ph.version == 0
    kinds = [k for _, k, _ in seen]
    assert kinds == ["takeoff"] + ["goto", "hover"] * 4 + ["land"]
    assert [i for i, _, _ in seen] == list(range(10))
    assert seen[-1][2] and ref.phase(ref.end_time_s).land


def test_a_mission_without_land_ends_with_its_last_segment():
    ref = MissionReference(Mission((Takeoff(2.0), Hover(3.0))), 0.0, (0, 0, 0))
    ph = ref.phase(ref.end_time_s + 1.0)
    assert ph.done and not ph.land and ph.kind == "end"


def test_an_endless_hover_is_never_done():
    ref = MissionReference(Mission((Takeoff(2.0), Hover(math.inf))), 0.0, (0, 0, 0))
    assert ref.end_time_s == math.inf and not ref.phase(1e6).done


def test_yaw_turns_smoothly_from_the_vehicle_the_short_way():
    ref = MissionReference(Mission((Takeoff(2.0), Hover(10.0)), yaw_rad=-3.0), 0.0, (0, 0, 0), start_yaw_rad=3.0)
    ts = np.arange(0.0, 12.0, 0.001)
    yaw = np.array([ref.state(t).yaw_rad for t in ts])
    rate = np.array([ref.state(t).yaw_rate_rad_s for t in ts])
    assert yaw[0] == 3.0 and abs(np.diff(yaw)).max() < 1e-3
    assert yaw[-1] == pytest.approx(-3.0 + 2 * math.pi), "the shorter way: 0.28 rad, not 6 rad"
    assert abs(rate).max() <= 0.5 + 1e-9 and rate[-1] == 0.0
    assert np.allclose(np.diff(yaw) / 0.001, 0.5 * (rate[1:] + rate[:-1]), atol=1e-4)


# ------------------------------------------------------------------------------------------------ re-planning

def _flying(name="figure8", t=20.0):
    ref = MissionReference(builtin_mission(name), 0.0, PAPER_START_M if name == "paper" else (0, 0, 0),
                           limits=DEFAULT_LIMITS)
    assert np.linalg.norm(ref.state(t).velocity_m_s) > 0.5, "moving when the command comes"
    return ref


def test_a_live_goto_from_a_moving_reference_is_smooth_and_arrives():
    ref = _flying()
    verdict = ref.goto(20.0, (3.0, -2.0, 4.0))
    assert verdict and verdict.reason.startswith("accepted")
    for t in [20.0] + _boundaries(ref):
        assert_smooth_at(ref, t)
    assert_smooth(ref, 19.0, 35.0)
    assert ref.phase(20.5).kind == "goto" and ref.phase(20.5).version == 1
    assert ref.end_time_s == math.inf
    final = ref.state(60.0)
    assert np.allclose(final.position_m, (3.0, -2.0, 4.0)) and np.allclose(final.velocity_m_s, 0.0)
    assert ref.phase(60.0).kind == "hover"


def test_a_live_hover_stops_the_paper_flight_smoothly():
    ref = _flying("paper", 20.0)
    assert ref.hover(20.0)
    assert_smooth_at(ref, 20.0)
    assert_smooth(ref, 19.0, 30.0, max_accel=3.0)
    assert np.allclose(ref.state(30.0).velocity_m_s, 0.0) and not ref.phase(30.0).done


def test_replacing_the_mission_midway_is_smooth():
    ref = _flying("square", 5.0)
    assert ref.replace(5.0, builtin_mission("figure8"))
    for t in [5.0] + _boundaries(ref):
        assert_smooth_at(ref, t)
    assert_smooth(ref, 4.0, ref.end_time_s + 1.0)
    assert ref.phase(ref.end_time_s).land and ref.phase(6.0).version == 1 and ref.phase(4.0).version == 0


def test_a_refused_goto_leaves_the_running_plan_unchanged():
    ref = _flying()
    plan = ref.plan
    before = _dense(ref, 15.0, 60.0, 0.01)[1]
    verdict = ref.goto(20.0, (30.0, 0.0, 2.0))
    assert not verdict
    assert "goto (30, 0, 2) leaves the geofence x <= 20 m at t = " in verdict.reason
    assert ref.plan is plan and np.array_equal(_dense(ref, 15.0, 60.0, 0.01)[1], before)
    assert ref.goto(21.0, (3.0, 0.0, 2.0)), "and the flight goes on: the next good command is taken"


@pytest.mark.parametrize("position", ["abc", (1.0, 2.0), (1.0, float("nan"), 2.0), None, (1, 2, True)])
def test_a_goto_with_bad_values_is_refused(position):
    ref = _flying()
    verdict = ref.goto(20.0, position)
    assert not verdict and verdict.reason.startswith("refused: bad values: position_m")


def test_a_command_from_before_the_plan_or_with_a_bad_time_is_refused():
    ref = _flying()
    assert ref.hover(25.0)
    for t in (24.0, float("nan"), "soon"):
        verdict = ref.goto(t, (1.0, 1.0, 2.0))
        assert not verdict and "time" in verdict.reason


def test_replace_refuses_what_is_not_a_mission():
    assert not _flying().replace(20.0, "figure8")


def test_sample_does_not_accumulate_memory():
    """It runs at 1 kHz: no array is allocated per call, nothing grows."""
    ref, out = MissionReference(builtin_mission("figure8"), 0.0, (0, 0, 0)), Reference()
    ref.sample(0.0, out)
    tracemalloc.start()
    base, _ = tracemalloc.get_traced_memory()
    for k in range(5000):
        ref.sample(k * 0.01, out)
    current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert current - base < 1024 and peak - base < 4096
