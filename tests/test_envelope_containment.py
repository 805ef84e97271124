"""The envelope kept around the error (OURS, offboard/control/envelope.py "Containment"): the containment, the
position floor under torque saturation, the count against (18) as printed, and what they do to a flight."""

import dataclasses
import math

import numpy as np
import pytest

from offboard.config import ConfigError, load_config
from offboard.control.envelope import Envelope

PAPER = "configs/paper.toml"


def _on(cfg, ratio=0.8, fraction=0.5, floor=0.4, after=0.02):
    return dataclasses.replace(cfg.envelope, contain_ratio=ratio, contain_fraction=fraction, saturated_floor_m=floor,
                   saturated_floor_after_s=after)


def _late(env: Envelope, t: float = 60.0) -> None:
    """Every envelope at its floor (rho_inf): (18) decayed, no saturation."""
    env.evaluate(t, np.zeros(3), 0)
    env.evaluate(t, np.zeros(3), 3)


def test_an_error_near_its_envelope_restarts_it_around_the_error(cfg):
    env = Envelope(_on(cfg))
    _late(env)
    rho = env.rho.copy()
    e = np.array([0.9 * rho[0], 0.5 * rho[1], -0.95 * rho[2]])  # x and z past 0.8 rho, y not
    env.evaluate(60.0, e, 0)
    env.contain(60.0, e, 0)
    assert env.contained[:3].tolist() == [1, 0, 1]
    assert env.rho[0] == pytest.approx(abs(e[0]) / 0.5) and env.rho[2] == pytest.approx(abs(e[2]) / 0.5)
    assert env.rho[1] == rho[1]
    np.testing.assert_allclose(env.eps[[0, 2]], [math.tan(math.pi / 4), -math.tan(math.pi / 4)])  # |e| = rho / 2
    assert env.violations.sum() == 0
    # (18) decays from there: one second later it is narrower again, never below rho_inf
    env.evaluate(61.0, np.zeros(3), 0)
    assert rho[0] < env.rho[0] < abs(e[0]) / 0.5


def test_a_step_already_outside_is_counted_once_and_brought_back_inside(cfg):
    env = Envelope(_on(cfg))
    _late(env)
    e = np.array([3.0 * env.rho[3], 0.0, 0.0])  # phi three envelopes out
    env.evaluate(60.0, e, 3)
    env.contain(60.0, e, 3)
    assert env.violations[3] == 1 and env.contained[3] == 1
    assert math.isfinite(env.eps[3]) and abs(env.eps[3]) == pytest.approx(1.0)
    assert env.unwidened[3] == 1  # and against (18) as printed, which never widened


def test_off_is_the_paper_law_bit_for_bit(cfg):
    off, on_far = Envelope(_on(cfg, ratio=0.0, floor=0.0)), Envelope(_on(cfg))
    for env in (off, on_far):
        _late(env)
    e = np.array([0.5, -0.05, 0.02])  # x far outside
    for env in (off, on_far):
        env.evaluate(60.0, e, 0)
        env.contain(60.0, e, 0)
        env.hold_floors(60.0, 1.0, True)
    assert off.contained.sum() == 0 and off.floored.sum() == 0 and off.unwidened.sum() == 0
    assert off.violations[0] == 1 and abs(off.eps[0]) > 600  # (24) at its clamp, as printed
    assert on_far.contained[0] == 1 and abs(on_far.eps[0]) == pytest.approx(1.0)


def test_the_position_floor_holds_under_sustained_torque_saturation_only(cfg):
    env = Envelope(_on(cfg, floor=0.4, after=0.02))
    dt, t = 0.001, 60.0
    for k in range(15):  # 15 ms of roll saturation: below the 20 ms
        _late(env, t)
        env.advance(np.zeros(4), dt)
        env.hold_floors(t, dt, True)
        t += dt
    assert env.floored.sum() == 0
    for k in range(10):  # past 20 ms: the position envelopes are held at 0.4 m, the attitude ones untouched
        _late(env, t)
        env.advance(np.array([0.0, 30.0, 0.0, 0.0]), dt)
        env.hold_floors(t, dt, True)
        t += dt
    _late(env, t)
    assert env.floored[:3].tolist() == [6, 6, 6] and env.floored[3:].sum() == 0
    np.testing.assert_allclose(env.rho[:3], 0.4, rtol=1e-3)
    assert np.all(env.rho_start[3:] == cfg.envelope.rho0[3:]) and np.all(env.t_start[3:] == 0.0)  # not restarted
    # the saturation ends: the run resets and (18) decays back towards rho_inf
    env.hold_floors(t, dt, False)
    assert env.saturated_run_s[0] == 0.0
    _late(env, t + 10.0)
    assert np.all(env.rho[:3] < 0.2)


def test_the_floor_never_narrows_a_wider_envelope(cfg):
    env = Envelope(_on(cfg, floor=0.4))
    _late(env)
    e = np.array([0.6, 0.0, 0.0])
    env.evaluate(60.0, e, 0)
    env.contain(60.0, e, 0)  # x: 1.2 m
    for k in range(40):
        env.advance(np.zeros(4), 0.001)
        env.hold_floors(60.0, 0.001, True)
    env.evaluate(60.0, e, 0)
    assert env.rho[0] == pytest.approx(1.2) and env.floored[0] == 0 and env.floored[1] > 0


@pytest.mark.parametrize("ratio, fraction", [(0.5, 0.5), (0.5, 0.8)])
def test_a_containment_that_would_not_contain_is_refused(ratio, fraction):
    with pytest.raises(ConfigError, match="contain_fraction < contain_ratio"):
        load_config(PAPER, [f"envelope.contain_ratio={ratio}", f"envelope.contain_fraction={fraction}"])


# ---------------------------------------------------------------------------------------------------- flights
PAPER_LAW = ("envelope.contain_ratio=0", "envelope.saturated_floor_m=0", "controller.saturation_allocation=direction")


def _stress(name: str, duration_s: float, extra=()):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    import stress  # bench/stress.py: the matrix's stresses and its per-run check

    r = stress.run_cell(name, "ssnn-appc", False, duration_s, "paper", extra=tuple(extra))
    assert r["setpoints_sane"] and not r["nonfinite"], r
    return r


@pytest.mark.parametrize("name, duration_s", [("disturbance-x2", 36.0), ("wind-step", 42.0), ("noise", 20.0)])
def test_a_push_that_loses_the_paper_law_is_flown_through(name, duration_s):
    """Supervisor off, paper frame (docs/results/stress-simplex.md section 8): with the paper's law the run is lost
    (2 m) within a second or two of the push (the realistic estimate: at 17.2 s); with paper.toml's containment and
    torque floor it is not lost, stays under 1 m, and says what it did: degraded, the widenings counted, and the
    steps outside (18) as printed too. (Inertia x2, once here, is lost in its start-up since the start-up is judged:
    18 m off at 3 s, tests/test_stress.py.)"""
    law = _stress(name, duration_s, PAPER_LAW)
    assert law["outcome"] == "lost", law
    kept = _stress(name, duration_s)
    assert kept["outcome"] in ("tracked", "degraded") and kept["lost_at_s"] is None, kept
    assert kept["max_position_error_m"] < 1.0, kept["max_position_error_m"]
    if kept["outcome"] == "degraded":
        assert any("widened by the controller" in w for w in kept["degraded_reasons"]), kept["degraded_reasons"]


def test_the_paper_run_never_widens_its_own_envelope():
    """The paper's own run (Table 1, (64), (65)) is flown by the printed law: nothing contained or floored, and the
    figures of docs/results are unchanged (tests/test_paper_scenario.py holds them to four digits)."""
    from offboard.runlog import summarize
    from offboard.sim import run_simulation

    s = summarize(run_simulation(load_config(PAPER), "ssnn-appc", 40.0, progress=False))
    assert s["envelope_contained"] == 0 and s["envelope_floored"] == 0, s
    assert s["envelope_violations_unwidened"] == s["envelope_violations"] == 0
    assert s["outcome"] == "tracked" and s["rms_position_m"]["10-30"] == pytest.approx(0.0222, abs=5e-5)
