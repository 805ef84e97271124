"""The fused plant kernel (offboard/model/plant_kernel.py, issue 11) gives the bits of the general step: (4), the
motor lag, the disturbance (65) (on a scenario clock, with its t = 30 s jump), RK4 over (1) and the ground, step
for step, with saturated and non-finite demands."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from offboard.config import load_config
from offboard.model.plant import PlantParams, QuadrotorPlant
from offboard.model.plant_kernel import paper_disturbance_into
from offboard.model.scenario import (ChannelScaled, GustDisturbance, NoDisturbance, PaperDisturbance, disturbance,
                                     initial_state)
from offboard.paths import DEFAULT_CONFIG
from simbridge.vehicle import ScenarioClockDisturbance

CFG = load_config(DEFAULT_CONFIG)


def _fly(params, fused: bool, make_dist, ground: bool, steps: int, seed: int = 3) -> np.ndarray:
    """Random demands around hover, beyond the box (4) and sometimes NaN / inf; every step's state, inputs that
    acted and disturbance, as one array."""
    p = QuadrotorPlant(params, initial_state(CFG.scenario), 0.001, make_dist(), ground=ground)
    p.fused = fused and p.fused
    rng = np.random.default_rng(seed)
    fmax = params.thrust_max_N
    rows = []
    for k in range(steps):
        f = rng.normal(0.45 * fmax, 0.6 * fmax)
        tq = rng.normal(0.0, 1.5, 3) * params.torque_max_N_m
        if k % 997 == 0:
            f = math.nan
        if k % 1231 == 0:
            tq[1] = math.inf
        if k % 1409 == 0:
            tq[2] = -math.nan
        x = p.step(f, tq)
        rows.append(np.concatenate([x, [p.last_thrust_N], p.last_torque_N_m, p.last_disturbance]))
    return np.array(rows)


def _clock(inner, start_s=0.2345):
    def make():
        c = ScenarioClockDisturbance(inner())
        c.start(start_s)
        return c
    return make


CASES = {
    "paper": lambda: PaperDisturbance(True, 30.0),
    "paper-clock": _clock(lambda: PaperDisturbance(True, 30.0)),
    "paper-scaled": _clock(lambda: PaperDisturbance(True, 30.0, scale=0.7, jump_scale=2.5)),
    "off": lambda: PaperDisturbance(False),
    "none": NoDisturbance,
    "clock-not-started": lambda: ScenarioClockDisturbance(PaperDisturbance(True, 30.0)),
    "gust": lambda: GustDisturbance((0.3, -0.2, 0.0), 1.5, 0.8, 4.0, 1.0, seed=5),
    "channel-scaled-clock": _clock(lambda: ChannelScaled(PaperDisturbance(True, 30.0), [1, 2, 0.5, 1, 1, 3])),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("lag_s", [0.0, 0.025])
def test_fused_step_is_the_general_step_bit_for_bit(case, lag_s):
    params = dataclasses.replace(PlantParams.from_model(CFG.plant), motor_time_constant_s=lag_s)
    steps = 31500 if case.startswith("paper") else 4000  # the paper cases cross the t = 30 s jump
    for ground in (True, False):
        general = _fly(params, False, CASES[case], ground, steps)
        fused = _fly(params, True, CASES[case], ground, steps)
        assert general.tobytes() == fused.tobytes(), (case, lag_s, ground)


def test_step3_is_step():
    params = PlantParams.from_model(CFG.plant)
    a = QuadrotorPlant(params, initial_state(CFG.scenario), 0.001, PaperDisturbance(), ground=True)
    b = QuadrotorPlant(params, initial_state(CFG.scenario), 0.001, PaperDisturbance(), ground=True)
    for k in range(500):
        tq = (0.01 * math.sin(k), -0.02, 0.5 * math.cos(k))
        assert a.step(20.0 + k % 7, np.array(tq)).tobytes() == b.step3(20.0 + k % 7, *tq).tobytes()


def test_scenario_clock_kernel_spec_is_worked_out_at_the_start():
    """ScenarioClockDisturbance keeps its kernel_spec from construction to start() and from start() on (the plant
    reads it every step): zero before the start, (65) from it, and the start happens once."""
    from offboard.model.scenario import KERNEL_NONE

    c = ScenarioClockDisturbance(PaperDisturbance(True, 30.0, scale=0.7, jump_scale=2.5))
    assert c.kernel_spec() == KERNEL_NONE and c.started_at_s is None
    c.start(1.25)
    assert c.kernel_spec() == (1, 1.25, 30.0, 0.7, 2.5) and c.started_at_s == 1.25
    c.start(9.0)  # the scenario clock starts once
    assert c.kernel_spec() == (1, 1.25, 30.0, 0.7, 2.5) and c.started_at_s == 1.25
    for inner, after in ((None, KERNEL_NONE), (PaperDisturbance(False), KERNEL_NONE),
                         (GustDisturbance((0.3, -0.2, 0.0), 1.5, 0.8, 4.0, 1.0, seed=5), None)):
        d = ScenarioClockDisturbance(inner)
        assert d.kernel_spec() == KERNEL_NONE
        d.start(2.0)
        assert d.kernel_spec() == after
    with pytest.raises(AttributeError):
        c.started_at_s = 3.0  # (read-only: the spec could not follow)
    with pytest.raises(AttributeError):
        c.inner = None


@pytest.mark.parametrize("inner", ["paper", "gust"])
def test_scenario_clock_started_mid_flight_is_the_general_step_bit_for_bit(inner):
    """The start of the scenario clock during a flight (simbridge's OFFBOARD entry) reaches the fused kernel at the
    step it happens, as it reaches the general step."""
    params = PlantParams.from_model(CFG.plant)
    make = {"paper": lambda: PaperDisturbance(True, 0.9),
            "gust": lambda: GustDisturbance((0.3, -0.2, 0.0), 1.5, 0.8, 0.5, 0.2, seed=5)}[inner]
    runs = []
    for fused in (False, True):
        clock = ScenarioClockDisturbance(make())
        p = QuadrotorPlant(params, initial_state(CFG.scenario), 0.001, clock, ground=False)
        p.fused = fused and p.fused
        rows = []
        for k in range(2500):
            if k == 700:
                clock.start(p.t_s)
            rows.append(np.concatenate([p.step(19.0 + k % 5, np.array([0.01, -0.02, 0.005])), p.last_disturbance]))
        runs.append(np.array(rows))
    assert np.any(runs[0][701:, 12:] != 0.0) and not np.any(runs[0][:700, 12:])
    assert runs[0].tobytes() == runs[1].tobytes()


def test_kernel_disturbance_is_eq_65_bit_for_bit():
    """numba's sin and cos are CPython's (the same libm): (65) in the kernel is (65) in scenario.py."""
    out = np.empty(6)
    rng = np.random.default_rng(0)
    ts = np.concatenate([np.arange(0, 62000) * 0.0005, rng.uniform(-50.0, 200.0, 20000), [29.9995, 30.0, 30.0005]])
    for t in ts.tolist():
        paper_disturbance_into(t, 30.0, 1.0, 1.0, out)
        assert out.tobytes() == disturbance(t, 30.0).tobytes(), t
    for t in (1.0, 31.0):
        paper_disturbance_into(t, 30.0, 0.5, 3.0, out)
        assert out.tobytes() == PaperDisturbance(True, 30.0, 0.5, 3.0)(t).tobytes()


def test_rotor_airframes_keep_the_general_path():
    x500 = load_config(Path(__file__).resolve().parent.parent / "configs" / "airframes" / "x500_autopilot.toml")
    params = PlantParams.from_model(x500.plant)
    assert params.rotors and not QuadrotorPlant(params, np.zeros(12)).fused


def test_a_state_set_from_outside_is_read_as_floats():
    """The fused step calls its kernel's compiled entry, which reads the state as float64 in C order without the
    dispatcher's type check (issue 11): a state assigned from outside (integers, a strided view) is made such first,
    so the step is the one from the same state as floats; a state of the wrong length is refused."""
    params = PlantParams.from_model(CFG.plant)
    tau = np.array([0.1, -0.1, 0.05])
    want = QuadrotorPlant(params, np.arange(12, dtype=float)).step(20.0, tau)
    for given in (np.arange(12), np.arange(24, dtype=float)[::2] / 2.0):
        plant = QuadrotorPlant(params, np.zeros(12))
        plant.step(20.0, tau)
        plant.x = given
        assert plant.step(20.0, tau).tobytes() == want.tobytes()
    plant = QuadrotorPlant(params, np.zeros(12))
    plant.x = np.zeros(13)
    with pytest.raises(ValueError):
        plant.step(20.0, tau)
