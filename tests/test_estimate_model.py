"""The realistic estimate (offboard/model/noise.py), its schedule, the Kalman front end and the linear zones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.config import ConfigError, load_config
from offboard.config_schema import NoiseConfig
from offboard.control.command_filter import CommandFilter, solve_monotone
from offboard.control.estimator import EstimatorParams, PositionKalman
from offboard.control.numerics import sig, sig_linear_zone
from offboard.control.registry import make_controller
from offboard.control.types import Reference, VehicleState
from offboard.model.noise import MeasurementNoise, StateSchedule
from offboard.paths import CONFIG_DIR


def test_the_realistic_profile_fills_what_is_not_written_and_a_written_key_wins():
    cfg = load_config(CONFIG_DIR / "paper.toml", ["noise.profile=realistic", "noise.jitter=0.3"])
    n = cfg.noise
    assert (n.position_m, n.velocity_m_s, n.attitude_rad, n.rate_rad_s) == (0.002, 0.01, 0.002, 0.005)
    assert (n.position_drift_m, n.delay_s, n.state_rate_hz) == (0.02, 0.005, 200.0)
    assert n.jitter == 0.3 and n.enabled
    paper = load_config(CONFIG_DIR / "paper.toml")
    assert paper.noise.profile == "none" and not paper.noise.enabled and paper.noise.state_rate_hz == 0.0
    for f in ("x500", "sih", "ardupilot_quad", "x500_autopilot", "sih_autopilot", "ardupilot_quad_autopilot"):
        assert load_config(CONFIG_DIR / "airframes" / f"{f}.toml").noise.profile == "realistic", f
    with pytest.raises(ConfigError, match="profile"):
        load_config(CONFIG_DIR / "paper.toml", ["noise.profile=perfect"])
    with pytest.raises(ConfigError, match="jitter"):
        load_config(CONFIG_DIR / "paper.toml", ["noise.jitter=1.0"])


def test_the_drift_is_a_stationary_gauss_markov_process_with_its_time_constant():
    cfg = NoiseConfig(position_drift_m=0.02, drift_time_constant_s=2.0, seed=3)
    m = MeasurementNoise(cfg, 0.001)
    x = np.zeros(12)
    b = np.array([m.measure(x, 0.01 * k)[0:3] for k in range(40000)])  # 400 s at 100 Hz
    assert abs(b.std() - 0.02) < 0.003  # stationary standard deviation
    lag = int(2.0 / 0.01)  # autocorrelation at one time constant is exp(-1)
    rho = np.mean([np.corrcoef(b[:-lag, i], b[lag:, i])[0, 1] for i in range(3)])
    assert abs(rho - math.exp(-1.0)) < 0.08
    # no white noise configured: the velocity, attitude and rates are exact
    assert np.all(m.last[6:] == 0.0)


def test_the_delay_is_whole_plant_steps_of_the_recorded_truth():
    m = MeasurementNoise(NoiseConfig(delay_s=0.005), 0.001)
    assert m.enabled and m.delay_steps == 5
    for k in range(20):
        x = np.full(12, float(k))
        m.observe(x)
        est = m.measure(x, 0.001 * k)
        assert est[0] == max(0, k - 5)  # the truth of 5 steps ago (the first steps: the oldest known)
        assert m.last[0] == est[0] - k  # measured - true now


def test_the_schedule_gives_the_rate_and_spreads_the_gaps_by_the_jitter():
    s = StateSchedule(NoiseConfig(state_rate_hz=200.0, jitter=0.3, seed=1), 0.001)
    gaps = np.array([s.next_gap_steps() for _ in range(5000)])
    assert gaps.min() >= 4 and gaps.max() <= 7  # 5 ms +- 30 %, on the 1 ms grid
    assert abs(gaps.mean() - 5.0) < 0.05
    assert StateSchedule(NoiseConfig(), 0.001).every_step
    assert [StateSchedule(NoiseConfig(state_rate_hz=100.0), 0.001).next_gap_steps() for _ in range(3)] == [10] * 3


def test_the_kalman_filter_cuts_white_noise_and_follows_a_disturbance_step():
    rng = np.random.default_rng(0)
    kf = PositionKalman(EstimatorParams(0.002, 0.01, 100.0))
    dt, p, v, errs = 0.005, np.zeros(3), np.zeros(3), []
    for k in range(4000):  # 20 s at 200 Hz; an unmodelled 2 m/s^2 push on x from t = 10 s
        d = np.array([2.0 if k * dt >= 10.0 else 0.0, 0.0, 0.0])
        v = v + d * dt
        p = p + v * dt
        ph, vh = kf.step(k * dt, p + rng.normal(0, 0.002, 3), v + rng.normal(0, 0.01, 3), np.zeros(3))
        errs.append(np.r_[ph - p, vh - v, kf.s[0, 2]])
    e = np.array(errs)
    assert np.all(np.isfinite(e))
    assert e[1000:1900, 0:3].std() < 0.3 * 0.002 and e[1000:1900, 3:6].std() < 0.8 * 0.01  # quieter than measured
    assert np.abs(e[2100:, 0]).max() < 0.01  # the step is absorbed by d within ~0.5 s
    assert abs(e[3000:, 6].mean() - 2.0) < 0.1  # d estimates the push


def test_the_linear_zone_is_continuous_and_zero_is_the_papers_power():
    for q in (0.6, 0.8):
        for zone in (0.01, 0.5):
            assert sig_linear_zone(zone, q, zone) == pytest.approx(sig(zone, q))
            assert sig_linear_zone(-zone * 0.999999, q, zone) == pytest.approx(sig(-zone, q), rel=1e-5)
            assert sig_linear_zone(zone / 2, q, zone) == pytest.approx(zone ** (q - 1) * zone / 2)
        for x in (-2.0, -1e-9, 0.0, 3e-7, 1.5):
            assert sig_linear_zone(x, q, 0.0) == sig(x, q)
    # the filter's solve with a zone is the root of its own equation
    for target in (1e-6, 0.05, 2.0):
        x = solve_monotone(target, 0.05, 0.05, 0.6, 3.0, 0.0, 0.0, 0.2)
        lin = 0.2 ** -0.4 * x if x < 0.2 else x ** 0.6
        assert x + 0.05 * lin + 0.05 * x ** 3 == pytest.approx(target, rel=1e-10)


def test_a_filter_with_a_linear_zone_no_longer_differentiates_noise_in_one_step():
    """The paper's filter near xi = 0 hands on (z_k - hat z_k)/dt: the input's noise over dt. With a zone its
    derivative is that of a linear low-pass: far smaller."""
    rng = np.random.default_rng(1)
    z = rng.normal(0.0, 0.002, 5000)

    def derivative_std(zone):
        f = CommandFilter(np.array([0.02]), np.array([0.05]), np.array([0.05]), 0.6, 3.0, np.array([0.05]),
                          np.array([0.0]), None if zone is None else np.array([zone]))
        return np.std([f.step(np.array([zk]), 0.001)[1][0] for zk in z])

    paper, zoned = derivative_std(None), derivative_std(0.2)
    assert paper > 0.5  # 2 mrad of noise in, ~0.85 rad/s out: a gain of ~400 /s
    assert zoned < 0.35 * paper


def test_the_kalman_front_end_wraps_the_appc_family_only_and_never_emits_nonfinite():
    cfg = load_config(CONFIG_DIR / "airframes" / "x500.toml")
    ctrl = make_controller("ssnn-appc", cfg)
    assert type(ctrl).__name__ == "KalmanFrontEnd" and hasattr(ctrl, "reopen_envelope")
    assert type(make_controller("ft-do", cfg)).__name__ != "KalmanFrontEnd"
    st, ref = VehicleState(), Reference()
    st.position_m[:] = ref.position_m[:] = [0.0, 0.0, 1.0]
    for k in range(5):
        out = ctrl.update(0.005 * k, st, ref)
        assert math.isfinite(out.thrust_N) and np.all(np.isfinite(out.torque_N_m))
    st.position_m[0] = float("nan")
    out = ctrl.update(0.03, st, ref)
    assert math.isfinite(out.thrust_N) and np.all(np.isfinite(out.torque_N_m))
    assert np.all(np.isfinite(ctrl.kf.s))  # the NaN never entered the filter
