"""Several plant steps under one held input in one compiled call (offboard/model/plant_fold.py) give the bits of as
many ``step3`` + ``MeasurementNoise.observe`` calls: state, lag, disturbance (65) across its t = 30 s jump, the
estimate model's delay line and the estimates drawn from it, and the stop before a step that starts on the ground."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.config import load_config
from offboard.model.noise import MeasurementNoise
from offboard.model.plant import PlantParams, QuadrotorPlant
from offboard.model.plant_fold import HeldSteps, held_steps
from offboard.paths import CONFIG_DIR
from simbridge.vehicle import LANDED_MAX_CLIMB_M_S, LANDED_ON_GROUND_Z_M, ScenarioClockDisturbance
from offboard.model.scenario import disturbance_from_config

CFG = load_config(CONFIG_DIR / "airframes" / "x500.toml")  # the box (4), a 25 ms motor lag, the realistic estimate


def _pair(x0, start_s=0.0137):
    """Two identical plants with their estimate models (x500's delay line), the scenario clock started."""
    out = []
    for _ in range(2):
        d = ScenarioClockDisturbance(disturbance_from_config(CFG))
        d.start(start_s)
        p = QuadrotorPlant(PlantParams.from_model(CFG.plant), x0, CFG.scenario.dt_s, d, ground=True)
        out.append((p, MeasurementNoise(CFG.noise, CFG.scenario.dt_s)))
    return out


def _general(p, noise, f, tq, n):
    for _ in range(n):
        x = p.step3(f, *tq)
        noise.observe(x)


def _same(a, b):
    (pa, na), (pb, nb) = a, b
    assert pa.steps == pb.steps
    np.testing.assert_array_equal(pa.x, pb.x)
    for attr in ("_actuator", "_applied", "_d"):
        np.testing.assert_array_equal(getattr(pa, attr), getattr(pb, attr))
    assert pa._lag_started == pb._lag_started
    assert (na._head, na._filled) == (nb._head, nb._filled)
    np.testing.assert_array_equal(na._history, nb._history)
    t = pa.t_s
    np.testing.assert_array_equal(na.measure(pa.x, t), nb.measure(pb.x, t))


def test_the_steps_are_the_general_steps_bit_for_bit():
    """Random held inputs (some beyond the box, one NaN), periods of 1-7 steps, 31 s: across the jump of (65)."""
    x0 = np.zeros(12)
    x0[2] = 2.5
    a, b = _pair(x0)
    assert a[1].delay_steps > 0  # the delay line is exercised
    for p, noise in (a, b):  # (a state array the plant made: what the fold takes)
        _general(p, noise, 0.5 * CFG.plant.thrust_max_N, (0.0, 0.0, 0.0), 1)
    h = HeldSteps(*b)
    rng = np.random.default_rng(7)
    fmax, tmax = CFG.plant.thrust_max_N, np.asarray(CFG.plant.torque_max_N_m)
    rounds = 0
    while a[0].steps < 31_000:
        n = int(rng.integers(1, 8))
        f = float(rng.normal(0.6 * fmax, 0.5 * fmax))
        tq = tuple(float(v) for v in rng.normal(0.0, 0.5, 3) * tmax)
        if rounds == 100:
            f = math.nan
        _general(*a, f, tq, n)
        assert held_steps(h, f, tq, n, -1.0, -1.0) == n  # (a ground test that never holds: z >= 0)
        rounds += 1
        if rounds % 997 == 0:
            _same(a, b)
    _same(a, b)


def test_it_stops_before_a_step_that_starts_on_the_ground():
    x0 = np.zeros(12)
    x0[2] = 0.05
    a, b = _pair(x0)
    for p, noise in (a, b):
        _general(p, noise, 0.0, (0.0, 0.0, 0.0), 1)
    h = HeldSteps(*b)
    done = held_steps(h, 0.0, (0.0, 0.0, 0.0), 500, LANDED_ON_GROUND_Z_M, LANDED_MAX_CLIMB_M_S)
    assert 0 < done < 500  # falls, then the step that would start on the ground is left to the caller
    _general(*a, 0.0, (0.0, 0.0, 0.0), done)
    _same(a, b)
    x = b[0].x
    assert x[2] <= LANDED_ON_GROUND_Z_M and x[5] <= LANDED_MAX_CLIMB_M_S
    assert held_steps(h, 0.0, (0.0, 0.0, 0.0), 5, LANDED_ON_GROUND_Z_M, LANDED_MAX_CLIMB_M_S) == 0


@pytest.mark.parametrize("why", ["state set from outside", "not fused"])
def test_it_declines_what_the_general_step_must_do(why):
    x0 = np.zeros(12)
    x0[2] = 2.0
    (p, noise), _ = _pair(x0)
    _general(p, noise, 10.0, (0.0, 0.0, 0.0), 1)
    if why == "state set from outside":
        p.x = p.x.copy()
    else:
        p.fused = False
    assert held_steps(HeldSteps(p, noise), 10.0, (0.0, 0.0, 0.0), 4, -1.0, -1.0) == 0
