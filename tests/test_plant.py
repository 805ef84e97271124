"""Plant (1)-(4) against hand-computed accelerations, saturation, RK4 accuracy; scenario (64)-(65)."""

import math

import numpy as np
import pytest

from offboard.control.types import Reference
from offboard.model.plant import PlantParams, QuadrotorPlant, rotor_speed_residual
from offboard.model.scenario import PaperDisturbance, PaperReference, disturbance, initial_state
from simbridge.vehicle import ScenarioClockDisturbance


def reference(t_s: float) -> Reference:
    return PaperReference().sample(t_s, Reference())


@pytest.fixture
def params(cfg):
    return PlantParams.from_model(cfg.model)


def test_hover_is_an_equilibrium(params):
    p = QuadrotorPlant(params, np.zeros(12))
    acc = p.acceleration(2.0 * 9.8, np.zeros(3))
    np.testing.assert_allclose(acc, np.zeros(12), atol=1e-12)


def test_hand_computed_accelerations(params):
    # phi = 0.1, theta = -0.2, psi = 0.3; v = (1, -2, 0.5); Euler rates (0.2, -0.1, 0.3)
    x = np.array([0, 0, 0, 1.0, -2.0, 0.5, 0.1, -0.2, 0.3, 0.2, -0.1, 0.3])
    p = QuadrotorPlant(params, x)
    F, tau = 25.0, np.array([0.5, -1.0, 2.0])
    d = np.array([0.1, 0.2, -0.3, 0.01, -0.02, 0.03])
    acc = p.acceleration(F, tau, d)
    ph, th, ps = 0.1, -0.2, 0.3
    m, K, J = 2.0, 0.012, (1.25, 1.25, 2.5)
    ax = F * (math.cos(ph) * math.sin(th) * math.cos(ps) + math.sin(ph) * math.sin(ps)) / m - K * 1.0 / m + 0.1
    ay = F * (math.cos(ph) * math.sin(th) * math.sin(ps) - math.sin(ph) * math.cos(ps)) / m - K * -2.0 / m + 0.2
    az = F * math.cos(ph) * math.cos(th) / m - 9.8 - K * 0.5 / m - 0.3
    wbar = rotor_speed_residual(F, tau, params.mixer_inverse)
    Jr = 6e-5
    aphi = (-0.1 * 0.3 * (J[1] - J[2]) / J[0] - Jr / J[0] * -0.1 * wbar - K / J[0] * 0.2 + 0.5 / J[0] + 0.01)
    ath = (0.2 * 0.3 * (J[2] - J[0]) / J[1] - Jr / J[1] * 0.2 * wbar - K / J[1] * -0.1 + -1.0 / J[1] - 0.02)
    aps = (0.2 * -0.1 * (J[0] - J[1]) / J[2] - K / J[2] * 0.3 + 2.0 / J[2] + 0.03)
    np.testing.assert_allclose(acc[:3], x[3:6])
    np.testing.assert_allclose(acc[6:9], x[9:12])
    np.testing.assert_allclose(acc[3:6], [ax, ay, az], rtol=1e-12)
    np.testing.assert_allclose(acc[9:12], [aphi, ath, aps], rtol=1e-12)


def test_rotor_residual_inverts_the_mixer(params):
    """omega_bar from (2): build rotor speeds, form the inputs, recover omega_4 + omega_3 - omega_2 - omega_1."""
    w = np.array([1200.0, 1300.0, 1250.0, 1400.0])
    b, c, arm = 2.98e-6, 1.14e-7, 0.2
    w2 = w ** 2
    tau_f = b * w2.sum()
    tau = np.array([arm * b * (w2[2] - w2[0]), arm * b * (w2[3] - w2[1]), c * (-w2[0] + w2[1] - w2[2] + w2[3])])
    assert rotor_speed_residual(tau_f, tau, params.mixer_inverse) == pytest.approx(w[3] + w[2] - w[1] - w[0])


def test_inputs_are_saturated_by_eq4(params):
    p = QuadrotorPlant(params, np.zeros(12))
    f, tq = p.saturate_inputs(1e6, np.array([-1e6, 1.0, np.nan]))
    assert f == params.thrust_max_N
    assert tq.tolist() == [-params.torque_max_N_m[0], 1.0, 0.0]
    f, _ = p.saturate_inputs(math.inf, np.zeros(3))
    assert f == 0.0  # non-finite never reaches the integrator
    a_sat = p.acceleration(1e6, np.zeros(3))
    a_max = p.acceleration(params.thrust_max_N, np.zeros(3))
    np.testing.assert_allclose(a_sat, a_max)


def test_rk4_matches_a_closed_form_climb(params):
    """Level attitude, constant thrust, drag K: v_z(t) = a/k (1 - e^{-k t}) with k = K/m."""
    p = QuadrotorPlant(params, np.zeros(12), dt_s=0.001)
    F = 25.0
    for _ in range(2000):
        p.step(F, np.zeros(3))
    k, a = 0.012 / 2.0, F / 2.0 - 9.8
    t = 2.0
    assert p.x[5] == pytest.approx(a / k * (1 - math.exp(-k * t)), rel=1e-9)
    assert p.x[2] == pytest.approx(a / k * (t - (1 - math.exp(-k * t)) / k), rel=1e-9)
    assert p.t_s == pytest.approx(2.0)


def test_ground_keeps_an_idle_vehicle_up(params):
    p = QuadrotorPlant(params, np.zeros(12), ground=True)
    for _ in range(500):
        p.step(0.0, np.zeros(3))
    assert p.x[2] == 0.0 and p.x[5] == 0.0


def test_scenario_reference_and_disturbance(cfg):
    r = reference(1.3)
    np.testing.assert_allclose(r.position_m, [8 * math.cos(0.39), 4 * math.sin(0.78), 0.65])
    h = 1e-6
    np.testing.assert_allclose(r.velocity_m_s, (reference(1.3 + h).position_m - reference(1.3 - h).position_m) / (2 * h),
                               rtol=1e-6)
    np.testing.assert_allclose(r.acceleration_m_s2,
                               (reference(1.3 + h).velocity_m_s - reference(1.3 - h).velocity_m_s) / (2 * h),
                               rtol=1e-5, atol=1e-8)
    before, after = disturbance(30.0 - 1e-9), disturbance(30.0)
    assert after[0] == pytest.approx(6 * math.sin(12) * math.cos(12))
    assert before[0] == pytest.approx(1.2 * math.sin(6) * math.cos(6), rel=1e-6)
    assert abs(after[0] - before[0]) > 2.0, "the mutation at t = 30 s is a jump"
    off = ScenarioClockDisturbance(PaperDisturbance(True, 30.0))  # simbridge's scenario clock, started at 5 s
    assert np.all(off(35.0) == 0)
    off.start(5.0)
    np.testing.assert_allclose(off(35.0), disturbance(30.0))
    assert np.all(PaperDisturbance(False)(40.0) == 0)
    x0 = initial_state(cfg.scenario)
    np.testing.assert_allclose(x0[:3], [7, 1, 0])
    np.testing.assert_allclose(x0[6:9], [0, 0, -math.pi / 4])
