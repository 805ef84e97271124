"""APPF (18)-(25) and the saturation auxiliary (19)."""

import math

import numpy as np
import pytest

from offboard.config import replace
from offboard.control.envelope import Envelope, delta_u_step, rho_of, rho_rate_of, transform


def test_rho_starts_at_rho0_and_tends_to_rho_inf_without_saturation(cfg):
    env = Envelope(cfg.envelope)
    e = np.zeros(3)
    env.evaluate(0.0, e, 0)
    env.evaluate(0.0, e, 3)
    np.testing.assert_allclose(env.rho, cfg.envelope.rho0)  # rho_i(0) = rho_0
    for k in range(1, 200):  # 200 s, no saturation: delta_u stays 0
        env.advance(np.zeros(4), 1.0)
        env.evaluate(float(k), e, 0)
        env.evaluate(float(k), e, 3)
    assert np.all(env.delta_u == 0)
    np.testing.assert_allclose(env.rho, cfg.envelope.rho_inf, rtol=1e-9)
    assert env.violations.sum() == 0


def test_rho_grows_under_saturation(cfg):
    env, free = Envelope(cfg.envelope), Envelope(cfg.envelope)  # saturated vs never saturated
    t, dt = 40.0, 0.001  # late, so the decay of (18) is negligible beside the widening
    excess = np.array([5.0, 0.0, 20.0, 0.0])  # thrust and pitch torque saturated
    rho_prev = None
    for k in range(500):
        for x in (env, free):
            x.evaluate(t + k * dt, np.zeros(3), 0)
            x.evaluate(t + k * dt, np.zeros(3), 3)
        if k > 10:  # once delta_u has built up, the saturated envelopes widen even as (18) decays
            assert np.all(env.rho[[0, 1, 2, 4]] > rho_prev[[0, 1, 2, 4]])
        rho_prev = env.rho.copy()
        env.advance(excess, dt)
        free.advance(np.zeros(4), dt)
    assert env.delta_u[0] > 0 and env.delta_u[2] > 0
    assert env.delta_u[1] == 0 and env.delta_u[3] == 0
    grew = env.rho - free.rho
    assert np.all(grew[:3] > 1e-3), "thrust saturation widens x, y, z (docs/design.md §5)"
    assert grew[4] > 1e-3, "pitch saturation widens theta"
    assert grew[3] == 0 and grew[5] == 0, "phi, psi not saturated: unchanged"
    # and delta_u relaxes back once saturation ends
    for k in range(20000):
        env.advance(np.zeros(4), dt)
    assert np.all(env.delta_u < 1e-12)


def test_delta_u_step_is_exact_solution_of_19():
    ks1, ks2, cap = 2.5, 0.01, 30.0
    d, dt = 0.3, 0.01
    exact = d * math.exp(-ks1 * dt) + ks2 * 7.0 / ks1 * (1 - math.exp(-ks1 * dt))
    assert delta_u_step(d, 7.0, ks1, ks2, cap, dt) == pytest.approx(exact, rel=1e-12)
    # the excess is capped (our reading of the min{} in (19)): 1e9 counts as cap
    assert delta_u_step(0.0, 1e9, ks1, ks2, cap, 1e3) == pytest.approx(ks2 * cap / ks1)


def test_transform_matches_finite_differences():
    """(25): d eps/dt = r (de/dt + lambda e), lambda = -rho_dot/rho, along a trajectory e(t), rho(t)."""
    rho0, rho_inf, gamma, k1, k2 = 4.0, 0.1, 0.2, 0.9, 1.5

    def delta(t):  # a smooth saturation auxiliary history
        return 0.3 * (1 + math.sin(2 * t))

    def delta_dot(t):
        return 0.6 * math.cos(2 * t)

    def e_of(t):
        return 0.8 * rho_of(t, delta(t), rho0, rho_inf, gamma, k1, k2) * math.sin(3 * t)

    def eps_of(t):
        return transform(e_of(t), rho_of(t, delta(t), rho0, rho_inf, gamma, k1, k2), 0.0, 1.0, 1.0, 0.999)[0]

    h = 1e-6
    for t in np.linspace(0.1, 5.0, 17):
        rho = rho_of(t, delta(t), rho0, rho_inf, gamma, k1, k2)
        rho_dot = rho_rate_of(t, delta(t), delta_dot(t), rho0, rho_inf, gamma, k1, k2)
        rho_fd = (rho_of(t + h, delta(t + h), rho0, rho_inf, gamma, k1, k2)
                  - rho_of(t - h, delta(t - h), rho0, rho_inf, gamma, k1, k2)) / (2 * h)
        assert rho_dot == pytest.approx(rho_fd, rel=1e-6, abs=1e-8)
        e = e_of(t)
        e_dot = (e_of(t + h) - e_of(t - h)) / (2 * h)
        eps, r, lam, violated = transform(e, rho, rho_dot, 1.0, 1.0, 0.999)
        assert not violated
        assert eps == pytest.approx(math.tan(math.pi * e / (2 * rho)), rel=1e-12)  # (24)
        eps_fd = (eps_of(t + h) - eps_of(t - h)) / (2 * h)
        assert r * (e_dot + lam * e) == pytest.approx(eps_fd, rel=1e-5, abs=1e-7)


def test_asymmetric_envelope_derivative():
    """With beta != beta_bar the generalised transform still satisfies (25) (d eps / de = r)."""
    rho, blo, bhi = 0.5, 0.5, 1.5
    for e in np.linspace(-0.24, 0.74, 9):
        eps, r, _, violated = transform(e, rho, 0.0, blo, bhi, 0.999)
        assert not violated
        h = 1e-7
        d = (transform(e + h, rho, 0.0, blo, bhi, 0.999)[0] - transform(e - h, rho, 0.0, blo, bhi, 0.999)[0]) / (2 * h)
        assert r == pytest.approx(d, rel=1e-5)
    assert transform(-0.25, rho, 0.0, blo, bhi, 0.999)[3] and transform(0.75, rho, 0.0, blo, bhi, 0.999)[3]


@pytest.mark.parametrize("e", [0.1, 0.0999999, 0.1000001, -0.1, 1.0, -1e6, 1e300, math.inf, -math.inf])
def test_transform_is_finite_at_and_beyond_the_envelope(e):
    eps, r, lam, violated = transform(e, 0.1, -0.01, 1.0, 1.0, 0.999)
    assert math.isfinite(eps) and math.isfinite(r) and math.isfinite(lam)
    assert violated == (abs(e) >= 0.1)
    assert abs(eps) <= math.tan(0.4995 * math.pi) * (1 + 1e-12)


def test_violations_are_counted_per_axis(cfg):
    env = Envelope(replace(cfg, envelope__rho0=[4.0] * 6).envelope)
    env.evaluate(0.0, np.array([5.0, 0.0, -4.0]), 0)  # x outside, z exactly on the bound
    env.evaluate(0.0, np.array([0.0, 3.9, 0.0]), 3)
    assert env.violations.tolist() == [1, 0, 1, 0, 0, 0]
    assert np.all(np.isfinite(env.eps))
