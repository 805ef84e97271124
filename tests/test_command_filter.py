"""Adaptive fixed-time command filter (27)-(29), integrated by backward Euler."""

import math

import numpy as np
import pytest

from offboard.control.command_filter import CommandFilter, solve_monotone


def make(T=0.02, n=1, sigma=0.05, p=0.05):
    return CommandFilter(np.full(n, T), np.full(n, p), np.full(n, p), 0.6, 3.0, np.full(n, sigma), np.zeros(n))


def test_starts_at_its_input():
    f = make()
    zhat, zdot = f.step(np.array([3.7]), 0.001)
    assert zhat[0] == 3.7 and zdot[0] == 0.0 and f.xi[0] == 0.0  # hat z(0) = z(0)


def test_reaches_a_step_without_overshoot():
    f = make(T=0.1)
    f.step(np.array([0.0]), 0.001)
    out = []
    for _ in range(3000):
        zhat, zdot = f.step(np.array([10.0]), 0.001)
        out.append(zhat[0])
    out = np.array(out)
    assert np.all(np.diff(out) >= -1e-12), "monotone approach"
    assert out.max() <= 10.0 + 1e-9, "no overshoot (backward Euler keeps the sign of xi)"
    assert abs(out[-1] - 10.0) < 1e-3
    # fixed-time flavour: from 10 units away the error is below 1 % within 0.5 s
    assert abs(out[499] - 10.0) < 0.1
    assert f.eta_hat[0] >= 0.0


@pytest.mark.parametrize("dt", [0.001, 0.01, 0.1])
def test_stable_where_explicit_euler_diverges(dt):
    """|xi| = 50 with T = 0.02: explicit Euler's q_n = 3 term has dt 3 xi^2 / T >> 2. Ours stays bounded."""
    f = make(T=0.02)
    f.step(np.array([0.0]), dt)
    prev = 50.0
    for _ in range(200):
        f.step(np.array([50.0]), dt)
        err = abs(50.0 - f.zhat[0])
        assert err <= prev + 1e-12 and math.isfinite(f.zhat_dot[0])
        prev = err
    assert prev < 1e-2
    # explicit Euler on the same equation blows up in two steps
    xi = 50.0
    for _ in range(2):
        xi = xi - dt * (abs(xi) ** 0.6 * np.sign(xi) + xi ** 3) / 0.02
    assert abs(xi) > 1e6


def test_tracks_a_sinusoid_and_its_derivative():
    f = make(T=0.02)
    dt, w = 0.001, 2.0
    errs, derrs = [], []
    for k in range(6000):
        t = k * dt
        zhat, zdot = f.step(np.array([math.sin(w * t)]), dt)
        if t > 2.0:
            errs.append(zhat[0] - math.sin(w * t))
            derrs.append(zdot[0] - w * math.cos(w * t))
    assert np.max(np.abs(errs)) < 0.05
    assert np.sqrt(np.mean(np.square(derrs))) < 0.1 * w  # derivative within 10 % RMS of its amplitude


def test_derivative_is_consistent_with_output():
    f = make(T=0.05, n=3)
    dt = 0.001
    f.step(np.zeros(3), dt)
    prev = f.zhat.copy()
    for k in range(100):
        zhat, zdot = f.step(np.array([1.0, -2.0, math.sin(k * 0.1)]), dt)
        np.testing.assert_allclose((zhat - prev) / dt, zdot, rtol=1e-9, atol=1e-9)
        prev = zhat.copy()


def test_nonfinite_input_holds_the_filter():
    f = make(n=2)
    f.step(np.array([1.0, 1.0]), 0.001)
    f.step(np.array([np.nan, np.inf]), 0.001)
    assert np.all(np.isfinite(f.state))
    assert np.all(f.zhat == 1.0)


@pytest.mark.parametrize("target", [0.0, 1e-12, 1e-3, 0.7, 5.0, 1e3, 1e8])
def test_solver_finds_the_root(target):
    c1 = c2 = 0.05
    x = solve_monotone(target, c1, c2, 0.6, 3.0, 0.001, 20.0)
    assert 0.0 <= x <= target
    def g(v):
        return v + c1 * v ** 0.6 + c2 * v ** 3 + 0.001 * math.tanh(20.0 * v)

    d = 2e-13 * (1 + target)  # the solver's tolerance on x
    assert g(max(x - d, 0.0)) <= target <= g(x + d)
