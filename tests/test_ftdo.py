"""The ft-do baseline (66)-(69): observer convergence, the paper scenario through the common contract, limits."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from offboard.config import load_config, replace
from offboard.control.ftdo import (FiniteTimeDOController, observer_step, reference_differentiator_matrix,
                                   reference_differentiator_step)
from offboard.control.types import Reference, VehicleState
from offboard.sim import LOG_COLUMNS, run_simulation

ROOT = Path(__file__).parents[1]


@pytest.fixture(scope="module")
def cfg():
    return load_config(ROOT / "configs" / "paper.toml")


def _observe(lams, L, d_of_t, duration_s, dt=1e-3, alpha=-0.006):
    """Feed the observer v from v_dot = b + alpha v + d(t) (RK4, b = sin t known); return t and z2 - d."""
    k = np.array([[lams[0] * L ** (1 / 3)], [lams[1] * L ** 0.5], [lams[2] * L]])
    z = np.zeros((3, 1))
    a = np.array([alpha])
    y, b = np.zeros(1), np.zeros(1)
    v = 0.3
    z[0, 0] = v  # (66) initial state: z1 = v, z2 = z3 = 0
    n = int(round(duration_s / dt))
    err = np.empty(n)
    for i in range(n):
        t = i * dt
        bb = math.sin(t)
        err[i] = z[1, 0] - d_of_t(t)
        y[0], b[0] = v, bb
        observer_step(z, y, b, a, k, dt)

        def f(vv, tt):
            return bb + alpha * vv + d_of_t(tt)
        k1 = f(v, t)
        k2 = f(v + 0.5 * dt * k1, t + 0.5 * dt)
        k3 = f(v + 0.5 * dt * k2, t + 0.5 * dt)
        k4 = f(v + dt * k3, t + dt)
        v += dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.arange(n) * dt, err


def test_observer_converges_to_constant_disturbance_with_table2_gains(cfg):
    p = cfg.ftdo
    t, err = _observe((p.lambda1_p, p.lambda2_p, p.lambda3_p), p.L1, lambda t: 1.0, 25.0)
    late = np.abs(err[t >= 20.0])
    # measured: within 5 % of d = 1 from t = 18.6 s and exact (< 1e-3) afterwards
    assert late.max() < 0.02
    assert abs(err[-1]) < 1e-3


def test_observer_is_exact_when_L_bounds_the_disturbance_curvature(cfg):
    p = cfg.ftdo
    # d = 1.5 sin(0.8 t): |d_ddot| <= 0.96 <= L = 1, so the Levant observer is exact after a finite time
    t, err = _observe((p.lambda1_p, p.lambda2_p, p.lambda3_p), 1.0, lambda t: 1.5 * math.sin(0.8 * t), 15.0)
    assert np.abs(err[t >= 5.0]).max() < 0.01


def test_reference_differentiator_is_exact_and_critically_damped():
    w, dt = 50.0, 1e-3
    phi = reference_differentiator_matrix(w, dt)
    x1, x2, acc = np.zeros(3), np.zeros(3), np.zeros(3)
    r = np.array([0.2, -0.1, 0.0])
    peak = 0.0
    for k in range(200):  # 0.2 s = 10 time constants
        reference_differentiator_step(x1, x2, r, w, phi, acc)
        tt = (k + 1) * dt
        # closed form of a critically damped step response: x1 = r (1 - (1 + w t) e^{-w t})
        np.testing.assert_allclose(x1[:2], r[:2] * (1 - (1 + w * tt) * math.exp(-w * tt)), atol=1e-12)
        peak = max(peak, float(np.max(x1[:2] / np.where(r[:2] != 0, r[:2], 1))))
    assert peak <= 1.0 + 1e-12  # no overshoot
    np.testing.assert_allclose(x1, r, atol=1e-4)
    # psi is taken the short way round: from 3.1 to -3.1 rad is a +0.083 rad move, not -6.2
    x1[:], x2[:] = 0.0, 0.0
    x1[2] = 3.1
    for _ in range(300):
        reference_differentiator_step(x1, x2, np.array([0.0, 0.0, -3.1]), w, phi, acc)
    assert abs(x1[2] - (2 * math.pi - 3.1)) < 1e-4


def test_paper_scenario_10s_through_the_common_contract(cfg):
    r = run_simulation(cfg, "ft-do", 10.0, progress=False)
    assert r.completed and not r.nonfinite and r.nonfinite_events == 0
    e = r.position_error_m
    assert np.all(np.isfinite(e))
    rms = float(np.sqrt(np.mean(np.sum(e[5000:10000] ** 2, axis=1))))
    # measured 0.120 m RMS over 5-10 s (SSNN-APPC: ~0.02 m); the bound leaves room for numerics, not for regressions
    assert rms < 0.25, rms
    assert float(np.abs(e[5000:]).max()) < 0.5
    # the APPF envelope ran as a monitor: rho and eps logged, violations counted per axis
    col = {n: i for i, n in enumerate(LOG_COLUMNS)}
    rho = r.log[:, [col[f"rho_{a}"] for a in ("x", "y", "z", "phi", "theta", "psi")]]
    assert np.all(rho > 0)
    assert r.violations.shape == (6,) and np.all(r.violations >= 0)
    # fields with no meaning for this controller stay 0
    for name in ("xi_x", "eta_hat_x", "neurons_pos", "wnorm_pos", "mu_hat_x", "splits_pos", "prunes_pos"):
        assert np.all(r.log[:, col[name]] == 0.0), name
    # d_hat is the observer's z2: nonzero once the observer has run
    assert np.any(r.log[:, col["d_hat_x"]] != 0.0)


def test_far_start_stays_finite_and_within_limits(cfg):
    far = replace(cfg, scenario__initial_position_m=[-15.0, 20.0, -10.0],
                  scenario__initial_euler_rad=[0.6, -0.6, 2.8])
    r = run_simulation(far, "ft-do", 5.0, progress=False)
    assert r.completed and not r.nonfinite
    col = {n: i for i, n in enumerate(LOG_COLUMNS)}
    thrust = r.log[:, col["thrust_N"]]
    torque = r.log[:, [col["torque_phi"], col["torque_theta"], col["torque_psi"]]]
    assert np.all(np.isfinite(r.log))
    assert np.all((thrust >= 0.0) & (thrust <= cfg.model.thrust_max_N))
    assert np.all(np.abs(torque) <= cfg.model.torque_max_N_m)
    assert r.saturated[:100].any()  # it really was pushed into the limits


def test_extreme_state_single_steps_and_reset(cfg):
    ctrl = FiniteTimeDOController(cfg)
    assert ctrl.name == "ft-do"
    ref = Reference()
    ref.position_m[:] = (8.0, 0.0, 0.0)
    state = VehicleState()
    state.position_m[:] = (1e6, -1e6, 1e5)
    state.velocity_m_s[:] = (1e4, -1e4, 1e3)
    state.euler_rad[:] = (3.0, -1.5, 10.0)
    state.euler_rate_rad_s[:] = (100.0, -100.0, 50.0)
    for k in range(20):
        out = ctrl.update(k * cfg.scenario.dt_s, state, ref)
        assert math.isfinite(out.thrust_N) and 0.0 <= out.thrust_N <= cfg.model.thrust_max_N
        assert np.all(np.isfinite(out.torque_N_m)) and np.all(np.abs(out.torque_N_m) <= cfg.model.torque_max_N_m)
        assert np.all(np.isfinite(out.internals.d_hat)) and np.all(np.isfinite(out.desired_euler_rad))
    # reset() gives back the first step exactly
    ctrl.reset()
    state.position_m[:] = (7.0, 1.0, 0.0)
    state.velocity_m_s[:] = 0.0
    state.euler_rad[:] = (0.0, 0.0, -math.pi / 4)
    state.euler_rate_rad_s[:] = 0.0
    first = ctrl.update(0.0, state, ref)
    f0, tq0, v0 = first.thrust_N, first.torque_N_m.copy(), first.internals.violations.copy()
    ctrl.update(0.001, state, ref)
    ctrl.reset()
    again = ctrl.update(0.0, state, ref)
    assert again.thrust_N == f0 and np.array_equal(again.torque_N_m, tq0)
    assert np.array_equal(again.internals.violations, v0)


def test_rejects_invalid_exponents(cfg):
    with pytest.raises(ValueError):
        FiniteTimeDOController(replace(cfg, ftdo__alpha_p=2.0))
    with pytest.raises(ValueError):
        FiniteTimeDOController(cfg, reaching_power="bogus")


def test_ftdo_integrates_the_measured_interval_so_a_slower_stream_does_not_slow_its_clock():
    """Issue 19: at a 200 Hz state stream each step is 5 ms, not the scenario's 1 ms. The observers and the
    desired-attitude differentiator advance by the time that passed: after 40 ms the filtered desired attitude is
    where the 1 kHz run has it (it used to lag 5x: its clock ran at a fifth of the vehicle's)."""
    from offboard.config import load_config
    from offboard.control.ftdo import FiniteTimeDOController
    from offboard.control.types import Reference, VehicleState
    from offboard.paths import CONFIG_DIR

    cfg = load_config(CONFIG_DIR / "paper.toml")

    def x1_after(step_s: float) -> np.ndarray:
        c = FiniteTimeDOController(cfg)
        st, ref = VehicleState(), Reference()
        st.position_m[:] = [0.0, 0.0, 1.0]
        ref.position_m[:] = [0.0, 0.0, 1.0]
        c.update(0.0, st, ref)  # level: the differentiator starts at no tilt
        ref.position_m[:] = [0.5, 0.0, 1.0]  # then a step: a tilt is asked for, the differentiator follows it
        for k in range(1, int(round(0.04 / step_s)) + 1):
            c.update(k * step_s, st, ref)
        return c.x1.copy()

    fast, slow = x1_after(0.001), x1_after(0.005)
    assert np.linalg.norm(fast) > 1e-3
    np.testing.assert_allclose(slow, fast, rtol=0.15, atol=1e-4)
