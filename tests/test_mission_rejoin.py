"""The re-join after a loss of offboard (issue 23, item 2; MissionReference.rejoin, plan.rejoin_plan), offline, for
every built-in mission: it starts at the vehicle's own state (no step), stops it without ever going lower than
where the stop began, holds, moves within the mission's limits, and from then on is the mission's own plan later by
``delay_s`` (nothing restarted from the absolute start, nothing skipped). 2e0221c restarted the mission at its
start: the paper's (8, 0, 0) at t = 0 from wherever the vehicle was."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.config import load_config
from offboard.mission import BUILTIN_NAMES, builtin_mission, start_mission
from offboard.mission.limits import MissionLimits

CFG = load_config("configs/paper.toml")


@pytest.mark.parametrize("name", BUILTIN_NAMES)
@pytest.mark.parametrize("velocity", [(0.0, 0.0, 0.0), (2.0, -1.0, -2.0), (-1.0, 3.0, 1.0)])
def test_the_rejoin_starts_at_the_vehicle_stops_it_in_the_air_and_resumes_the_mission(name, velocity):
    start = (7.0, 1.0, 0.0) if name == "paper" else (0.0, 0.0, 0.0)
    src = start_mission(builtin_mission(name), CFG, 0.0, start)
    plan = src.plan
    t_left, t_re = 8.0, 11.0
    p = src.state(t_left).position_m + np.array([0.4, -0.3, 0.3])  # the autopilot's hold left it here
    v = np.array(velocity)
    verdict = src.rejoin(t_re, plan, t_left, p, v, 0.2, 1.0)
    assert verdict.accepted, verdict.reason
    new = src.plan
    d = new.delay_s - plan.delay_s
    assert d > t_re - t_left
    first = src.state(t_re)
    assert np.allclose(first.position_m, p) and np.allclose(first.velocity_m_s, v), "no step at the re-entry"
    ts = np.arange(t_re, t_left + d + 5.0, 0.002)
    pos = np.array([src.state(t).position_m for t in ts])
    vel = np.array([src.state(t).velocity_m_s for t in ts])
    acc = np.array([src.state(t).acceleration_m_s2 for t in ts])
    stop_end = int(np.argmax((np.linalg.norm(vel, axis=1) < 1e-6) & (ts > t_re)))
    assert pos[:stop_end + 1, 2].min() >= p[2] - 0.6 * max(0.0, -v[2]) ** 2, "the stop dives"
    assert pos[stop_end, 2] >= p[2] - 1e-9, "the stop ends lower than it began"
    limits = MissionLimits.from_config(CFG.limits)
    assert np.linalg.norm(acc, axis=1).max() <= limits.max_accel_m_s2 * 1.001
    after = ts >= t_left + d
    assert after.sum() > 100
    again = np.array([plan_state(plan, t - d) for t in ts[after]])
    assert np.abs(pos[after] - again).max() < 1e-9, "after the re-join: the mission's own plan, d later"
    assert new.end_s == pytest.approx(plan.end_s + d)
    if name == "paper":  # (2e0221c: back to (8, 0, 0) at t = 0, whatever the vehicle's height)
        assert np.linalg.norm(pos - np.array([8.0, 0.0, 0.0]), axis=1).min() > 2.0


def plan_state(plan, t):
    from offboard.mission.reference import _Buffer, _sample

    return _sample(plan, t, _Buffer()).position_m.copy()


def test_a_rejoin_the_limits_refuse_holds_where_the_vehicle_stops():
    src = start_mission(builtin_mission("square"), CFG, 0.0, (0.0, 0.0, 0.0))
    plan = src.plan
    outside = np.array([30.0, 0.0, 3.0])  # beyond the 20 m geofence: the move back would start outside it
    verdict = src.rejoin(10.0, plan, 6.0, outside, np.array([1.0, 0.0, -1.0]), 0.0, 1.0)
    assert not verdict.accepted and "geofence" in verdict.reason, verdict.reason
    later = src.state(20.0)
    assert np.allclose(later.velocity_m_s, 0.0) and later.position_m[2] >= 3.0 - 1e-9
    assert np.linalg.norm(later.position_m[:2] - outside[:2]) < 3.0
