"""Study knobs (issue 8): disturbance kinds and scale, sensor noise, reading switches, SSNN centre layouts, and the
plant that differs from the model. Short runs; the full-length figures are in test_outcome.py."""

import math

import numpy as np
import pytest

from offboard.config import replace
from offboard.control.cascade import LoopGains, virtual_control
from offboard.control.envelope import Envelope
from offboard.control.ftdo import FiniteTimeDOController, observer_step
from offboard.control.ssnn import SelfStructuringNetwork, initial_centres, lattice_generator
from offboard.model.noise import MeasurementNoise
from offboard.model.scenario import (GustDisturbance, NoDisturbance, PaperDisturbance, disturbance,
                                     disturbance_from_config)
from offboard.sim import run_simulation
from simbridge.vehicle import SimVehicle

TIMES = np.arange(0.0, 60.0, 0.37)


# ------------------------------------------------------------------------------------------------- disturbance

def test_paper_kind_is_eq65_and_scale_multiplies_the_whole_d(cfg):
    paper = disturbance_from_config(cfg)
    assert isinstance(paper, PaperDisturbance)
    for t in TIMES:
        assert np.array_equal(paper(t), disturbance(t, 30.0))  # bit for bit at scale 1
    double = disturbance_from_config(replace(cfg, disturbance__scale=2.0))
    for t in TIMES:
        np.testing.assert_allclose(double(t), 2.0 * disturbance(t, 30.0), rtol=0, atol=0)
    early = disturbance_from_config(replace(cfg, disturbance__jump_s=12.0))
    assert np.array_equal(early(13.0), disturbance(13.0, 12.0)) and not np.array_equal(early(13.0), paper(13.0))


def test_none_kind_is_zero(cfg):
    none = disturbance_from_config(replace(cfg, disturbance__kind="none"))
    assert isinstance(none, NoDisturbance) and all(not none(t).any() for t in TIMES)


def _gust(cfg, **over):
    return disturbance_from_config(replace(cfg, disturbance__kind="gust",
                                           **{f"disturbance__{k}": v for k, v in over.items()}))


def test_gusts_are_seeded_and_a_pure_function_of_time(cfg):
    g = _gust(cfg, gust_peak_rad_s2=0.3)
    assert isinstance(g, GustDisturbance)
    forward = np.array([g(t) for t in TIMES])
    again = _gust(cfg, gust_peak_rad_s2=0.3)
    backward = np.array([again(t) for t in TIMES[::-1]])[::-1]  # any order of sampling: the same d(t)
    np.testing.assert_array_equal(forward, backward)
    other = np.array([_gust(cfg, gust_peak_rad_s2=0.3, seed=1)(t) for t in TIMES])
    assert not np.allclose(forward, other)
    # steady wind plus gusts that never exceed their peak (1-cosine: 0 at both ends)
    wind = cfg.disturbance.wind_m_s2
    gust_part = forward[:, :3] - wind
    assert np.all(np.linalg.norm(gust_part, axis=1) <= cfg.disturbance.gust_peak_m_s2 + 1e-12)
    assert np.all(np.abs(forward[:, 3:]) <= 0.3 + 1e-12)
    assert np.linalg.norm(gust_part, axis=1).max() > 0.5, "gusts happen"
    assert np.mean(np.linalg.norm(gust_part, axis=1) < 1e-12) > 0.3, "and between them only the wind"


def test_one_gust_per_period_in_its_own_period(cfg):
    g = _gust(cfg)
    for k in range(30):
        start, peak = g.gust(k)
        assert k * 5.0 <= start <= (k + 1) * 5.0 - 2.0
        assert np.linalg.norm(peak[:3]) == pytest.approx(1.0)
        mid = g(start + 1.0)  # the top of the 1-cosine
        np.testing.assert_allclose(mid[:3], cfg.disturbance.wind_m_s2 + peak[:3], atol=1e-12)


def test_gust_scale_and_a_quiet_plant(cfg):
    g1, g3 = _gust(cfg), _gust(cfg, scale=3.0)
    for t in TIMES:
        np.testing.assert_allclose(g3(t), 3.0 * g1(t), rtol=1e-12, atol=1e-15)
    r = run_simulation(replace(cfg, disturbance__kind="gust"), "ssnn-appc", 3.0, progress=False)
    assert r.completed and not r.nonfinite


# ------------------------------------------------------------------------------------------------------ noise

def test_noise_same_seed_same_numbers_other_seed_others(cfg):
    c = replace(cfg, noise__position_m=0.01, noise__rate_rad_s=0.002)
    a, b = MeasurementNoise(c.noise), MeasurementNoise(c.noise)
    x = np.arange(12.0)
    draws_a = np.array([a.measure(x) for _ in range(50)])
    draws_b = np.array([b.measure(x) for _ in range(50)])
    np.testing.assert_array_equal(draws_a, draws_b)
    other = MeasurementNoise(replace(c, noise__seed=1).noise)
    assert not np.allclose(draws_a, np.array([other.measure(x) for _ in range(50)]))
    n = draws_a - x
    assert np.all(n[:, 3:9] == 0), "velocity and attitude noise are off"
    assert 0.005 < n[:, 0:3].std() < 0.02 and 0.001 < n[:, 9:12].std() < 0.004
    assert not cfg.noise.enabled and not MeasurementNoise(cfg.noise).enabled


def test_offline_noise_is_reproducible_from_its_seed(cfg):
    noisy = replace(cfg, noise__position_m=0.02, noise__velocity_m_s=0.02, noise__attitude_rad=0.002,
                    noise__rate_rad_s=0.005, noise__seed=3)
    r1 = run_simulation(noisy, "ssnn-appc", 1.0, progress=False)
    r2 = run_simulation(noisy, "ssnn-appc", 1.0, progress=False)
    r3 = run_simulation(replace(noisy, noise__seed=4), "ssnn-appc", 1.0, progress=False)
    clean = run_simulation(cfg, "ssnn-appc", 1.0, progress=False)
    np.testing.assert_array_equal(r1.log, r2.log)
    assert not np.array_equal(r1.log, r3.log) and not np.array_equal(r1.log, clean.log)
    assert r1.completed and not r1.nonfinite
    # the metrics' errors are the true ones: measured - noise, not the controller's noisy e_p1
    from offboard.sim import LOG_COLUMNS

    col = LOG_COLUMNS.index("e_pos_x")
    assert not np.allclose(r1.log[:, col], r1.position_error_m[::10, 0])


def test_simbridge_senses_with_noise_and_flies_the_plant(cfg):
    noisy = replace(cfg, plant__mass_kg=2.5, noise__position_m=0.05, noise__seed=9)
    v1, v2 = SimVehicle(noisy), SimVehicle(noisy)
    assert v1.params.mass_kg == 2.5 and SimVehicle(cfg).params.mass_kg == 2.0
    seq1, seq2 = [], []
    for _ in range(5):
        for v, seq in ((v1, seq1), (v2, seq2)):
            seq.append(v.position_ned().copy())
            assert np.array_equal(v.position_ned(), seq[-1]), "one draw per plant step"
            v.step(0.0, np.zeros(3))
    np.testing.assert_array_equal(seq1, seq2)
    truth = np.array([7.0, 1.0, 0.0])  # on the ground at p(0): x (the truth) has no noise
    assert np.array_equal(v1.x[0:3], truth) and not np.allclose(seq1[-1], [1.0, 7.0, 0.0])
    quiet = SimVehicle(cfg)
    assert np.array_equal(quiet.position_ned(), [1.0, 7.0, -0.0])


def test_simbridge_disturbance_follows_the_config(cfg):
    assert SimVehicle(cfg).disturbance.enabled
    assert not SimVehicle(cfg, disturbance=False).disturbance.enabled  # --no-disturbance
    assert not SimVehicle(replace(cfg, disturbance__kind="none")).disturbance.enabled
    v = SimVehicle(replace(cfg, disturbance__scale=0.5))
    v.start_scenario()
    np.testing.assert_allclose(v.disturbance(40.0), 0.5 * disturbance(40.0, 30.0))


# -------------------------------------------------------------------------------------------- plant vs model

def test_only_the_plant_gets_heavier(cfg):
    heavy = replace(cfg, plant__mass_kg=2.5)
    r_same = run_simulation(cfg, "ssnn-appc", 1.0, progress=False)
    r_heavy = run_simulation(heavy, "ssnn-appc", 1.0, progress=False)
    assert not np.allclose(r_same.position_error_m, r_heavy.position_error_m)
    from offboard.control.registry import make_controller

    assert make_controller("ssnn-appc", heavy).params.mass == 2.0, "the controller still believes 2 kg"


# ---------------------------------------------------------------------------------------------------- readings

def test_minus_e_switch_is_exactly_the_e_term(cfg):
    e, eps, r, lam = np.array([0.3, -0.2, 0.1]), np.array([0.4, -0.3, 0.2, 0, 0, 0]), np.full(6, 2.0), np.full(6, 0.1)
    env = Envelope(cfg.envelope).state._replace(eps=eps, r=r, lam=lam)
    gains = LoopGains((0.15,) * 3, (0.15,) * 3, 0.6, 3.0, 0.0)
    ref = np.array([1.0, 2.0, 3.0])
    on, off = np.empty(3), np.empty(3)
    virtual_control(ref, e, 0, env, gains, on)
    virtual_control(ref, e, 0, env, gains, off, False)
    np.testing.assert_allclose(off - on, e, rtol=1e-12)


def _short(cfg, controller="ssnn-appc", seconds=2.0):
    return run_simulation(cfg, controller, seconds, progress=False)


def test_defaults_are_the_readings_of_the_paper_run(cfg):
    explicit = replace(cfg, readings__minus_e_term=True, readings__rho_dot_delta_u=True,
                       readings__ftdo_observer="textbook")
    np.testing.assert_array_equal(_short(cfg).log, _short(explicit).log)


@pytest.mark.parametrize("key, value", [("minus_e_term", False), ("rho_dot_delta_u", False)])
def test_each_reading_switch_changes_the_flight(cfg, key, value):
    """Start-up saturates all four channels (delta_u > 0), so both readings act in the first 2 s."""
    base, switched = _short(cfg), _short(replace(cfg, **{f"readings__{key}": value}))
    assert switched.completed and not switched.nonfinite
    assert not np.allclose(base.position_error_m, switched.position_error_m)


def test_printed_ftdo_observer(cfg):
    printed = replace(cfg, readings__ftdo_observer="printed")
    c = FiniteTimeDOController(printed)
    L1, L2 = cfg.ftdo.L1, cfg.ftdo.L2
    np.testing.assert_allclose(c.observer_gains[:, 0], np.array([4.0, 3.0, 3.0]) * L1 ** (1 / 3))
    np.testing.assert_allclose(c.observer_gains[:, 5], np.array([1.0, 3.0, 3.0]) * L2 ** (1 / 3))
    np.testing.assert_allclose(FiniteTimeDOController(cfg).observer_gains[:, 0],
                               [4.0 * L1 ** (1 / 3), 3.0 * L1 ** 0.5, 3.0 * L1])
    # the last line, as printed, is linear in (z3 - nu2); the textbook one is a sign
    z = np.array([[0.1], [0.0], [0.5]])  # z1 off the measurement y = 0
    zp, zt = z.copy(), z.copy()
    k = np.ones((3, 1))
    observer_step(zp, np.zeros(1), np.zeros(1), np.zeros(1), k, 0.1, True)
    observer_step(zt, np.zeros(1), np.zeros(1), np.zeros(1), k, 0.1)
    nu1 = -(0.1 ** (2 / 3))
    nu2 = -math.sqrt(-nu1) + 0.5
    assert zp[2, 0] == pytest.approx(0.5 - 0.1 * (0.5 - nu2)) and zt[2, 0] == pytest.approx(0.5 - 0.1)
    assert not np.allclose(_short(printed, "ft-do").position_error_m, _short(cfg, "ft-do").position_error_m)


# ------------------------------------------------------------------------------------------- centre layouts

def test_centre_layouts(cfg):
    grid = np.linspace(-5, 5, 21)
    diag = initial_centres("diagonal", 21, 6, -5, 5)
    np.testing.assert_array_equal(diag, np.repeat(grid[:, None], 6, axis=1))
    lat = initial_centres("lattice", 21, 6, -5, 5)
    assert lattice_generator(21, 6) == 2
    for k in range(6):  # a Latin hypercube: every input takes every grid value once
        np.testing.assert_array_equal(np.sort(lat[:, k]), grid)
    assert np.array_equal(lat[10], np.zeros(6)), "the middle centre is the origin, as on the diagonal"
    dist = min(np.linalg.norm(lat[i] - lat[j]) for i in range(21) for j in range(i))
    assert dist > 7.0 > 1.3 > min(np.linalg.norm(diag[i] - diag[j]) for i in range(21) for j in range(i))
    np.testing.assert_array_equal(initial_centres("lattice", 21, 6, -5, 5), lat)  # deterministic
    r0, r0b, r1 = (initial_centres("random", 21, 6, -5, 5, s) for s in (0, 0, 1))
    assert np.array_equal(r0, r0b) and not np.allclose(r0, r1) and np.all(np.abs(r0) <= 5)
    c = replace(cfg, ssnn__centre_layout="lattice").ssnn
    nn = SelfStructuringNetwork(c, 6, 3, c.kw1, c.kw2, c.kmu1, c.upsilon1, c.kp5, c.kp6)
    np.testing.assert_array_equal(nn.centres[:21], lat)
    nn.centres[:] = 0.0
    nn.reset()
    np.testing.assert_array_equal(nn.centres[:21], lat)
    assert math.isclose(np.linalg.norm(nn.centres[21:]), 0.0)


def test_layout_changes_the_network_not_the_contract(cfg):
    r = _short(replace(cfg, ssnn__centre_layout="random", ssnn__centre_seed=5))
    assert r.completed and not r.nonfinite and r.neurons[0, 0] == 21
