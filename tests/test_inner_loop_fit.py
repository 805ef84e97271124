"""The inner-loop identification (inner_loop_fit.py): it recovers a known lag and dead time, and refuses to answer
when the data cannot give one."""

import math

import numpy as np
import pytest
from scipy import signal

from offboard.control.inner_loop_fit import InnerLoopIdentifier, fit_delay, fit_lag, lead_for

H = 0.01


def _command(seconds: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, seconds, H)
    return t, 0.3 * np.sin(2 * np.pi * 0.3 * t) + 0.1 * np.sin(2 * np.pi * 1.1 * t + 0.4)


def _fopdt_discrete(u: np.ndarray, tau_s: float, delay_steps: int, gain: float = 1.0) -> np.ndarray:
    a = math.exp(-H / tau_s)
    y = np.zeros_like(u)
    for k in range(len(u) - 1):
        y[k + 1] = a * y[k] + gain * (1 - a) * (u[k - delay_steps] if k >= delay_steps else 0.0)
    return y


@pytest.mark.parametrize("tau_s,delay_steps", [(0.25, 5), (0.08, 0), (0.45, 12)])
def test_the_discrete_model_is_recovered_exactly(tau_s, delay_steps):
    _, u = _command()
    fit = fit_lag(u, _fopdt_discrete(u, tau_s, delay_steps), H, max_delay_s=0.2)
    assert fit is not None
    assert fit.time_constant_s == pytest.approx(tau_s, rel=1e-6)
    assert fit.delay_s == pytest.approx(delay_steps * H)
    assert fit.gain == pytest.approx(1.0, rel=1e-6)
    assert fit.r2 > 0.999999


def test_a_continuous_lag_with_noise_is_recovered_within_ten_percent():
    t, u = _command(6.0)
    _, y, _ = signal.lsim(signal.TransferFunction([1.0], [0.3, 1.0]), u, t)
    y = np.concatenate([np.zeros(6), y[:-6]]) + np.random.default_rng(0).normal(0.0, 0.001, len(y))
    fit = fit_lag(u, y, H, max_delay_s=0.2)
    assert fit is not None
    assert fit.time_constant_s == pytest.approx(0.3, rel=0.1)
    assert abs(fit.delay_s - 0.06) <= 0.021


def test_two_axes_share_the_lag_and_keep_their_own_offsets():
    _, u = _command()
    u2 = np.stack([u, -0.5 * u + 0.05], axis=1)
    y2 = np.stack([_fopdt_discrete(u2[:, i], 0.2, 3) for i in range(2)], axis=1) + np.array([0.01, -0.02])
    fit = fit_lag(u2, y2, H)
    assert fit is not None and fit.time_constant_s == pytest.approx(0.2, rel=1e-3) and fit.delay_s == pytest.approx(0.03)


def test_no_answer_without_excitation_nan_or_a_response_that_is_not_a_lag():
    _, u = _command()
    assert fit_lag(np.full_like(u, 0.1), np.full_like(u, 0.1), H) is None  # the command does not move
    assert fit_lag(0.001 * u, _fopdt_discrete(0.001 * u, 0.2, 2), H, min_excitation=0.02) is None
    bad = u.copy()
    bad[10] = math.nan
    assert fit_lag(bad, _fopdt_discrete(u, 0.2, 2), H) is None
    # an oscillating (underdamped, 2nd-order) response explained badly by a first-order lag: not used at r2 0.999
    t = np.arange(0.0, 4.0, H)
    _, y, _ = signal.lsim(signal.TransferFunction([100.0], [1.0, 2.0, 100.0]), u, t)
    fit = fit_lag(u, y, H, min_r2=0.999)
    assert fit is None or fit.r2 >= 0.999
    assert fit_lag(u, -_fopdt_discrete(u, 0.2, 2), H) is None  # a reversed response (b < 0) is no lag


def test_the_identifier_fits_only_a_full_window_of_consecutive_samples():
    _, u = _command(6.0)
    y = _fopdt_discrete(u, 0.25, 4)
    ident = InnerLoopIdentifier(axes=1, sample_s=H, window_s=2.0)
    kept = 0
    for k in range(len(u)):
        for sub in range(5):  # called at 500 Hz: one sample in five kept
            kept += ident.add(k * H + sub * H / 5, (u[k],), (y[k],))
        if k == 150:
            assert ident.fit() is None  # 1.5 s of a 2 s window
    assert kept == len(u)
    fit = ident.fit_fopdt()
    assert fit is not None and fit.time_constant_s == pytest.approx(0.25, rel=1e-6) and fit.delay_s == pytest.approx(0.04)
    # the equivalent lag the tuner uses: T + dead time (0.29 s) at low frequency, less with this command's 1.1 Hz
    # part (a lag's phase grows slower than omega T)
    lag = ident.fit()
    assert lag is not None and 0.2 <= lag.delay_s <= 0.29
    ident.add(len(u) * H + 1.0, (0.0,), (0.0,))  # a gap: the window starts again
    assert ident.fit() is None


def test_the_lead_is_the_time_constant_within_its_cap():
    _, u = _command()
    fit = fit_lag(u, _fopdt_discrete(u, 0.3, 5), H)
    assert lead_for(fit, 0.6, delay_share=0.0) == pytest.approx(0.3, rel=1e-6)
    assert lead_for(fit, 0.6) == pytest.approx(0.35, rel=1e-6)
    assert lead_for(fit, 0.2) == 0.2
    assert lead_for(None, 0.6) is None


def _slow_command(seconds: float = 6.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, seconds, H)  # figure8-like: well below the prefilter's 1.5 Hz
    return t, 0.3 * np.sin(2 * np.pi * 0.15 * t) + 0.1 * np.sin(2 * np.pi * 0.4 * t + 0.4)


def test_the_equivalent_lag_of_a_pure_delay_is_the_delay():
    _, u = _slow_command()
    y = 0.9 * np.concatenate([np.zeros(23), u[:-23]]) + 0.02
    fit = fit_delay(u, y, H, max_delay_s=0.6)
    assert fit is not None and fit.delay_s == pytest.approx(0.23) and fit.gain == pytest.approx(0.9, rel=1e-3)


@pytest.mark.parametrize("tau_s,delay_s", [(0.2, 0.05), (0.1, 0.12), (0.3, 0.0)])
def test_the_equivalent_lag_of_a_slowly_driven_lag_is_its_time_constant_plus_dead_time(tau_s, delay_s):
    t, u = _slow_command()
    _, y, _ = signal.lsim(signal.TransferFunction([1.0], [tau_s, 1.0]), u, t)
    n = int(round(delay_s / H))
    y = np.concatenate([np.zeros(n), y[:len(y) - n]]) + np.random.default_rng(1).normal(0.0, 0.001, len(y))
    fit = fit_delay(u, y, H, max_delay_s=0.6)
    assert fit is not None and abs(fit.delay_s - (tau_s + delay_s)) <= 0.03, fit
    assert lead_for(fit, 0.6) == pytest.approx(fit.delay_s)


def test_no_equivalent_lag_without_excitation_or_for_a_reversed_response():
    _, u = _slow_command()
    assert fit_delay(np.full_like(u, 0.1), np.full_like(u, 0.1), H) is None
    assert fit_delay(u, -np.concatenate([np.zeros(10), u[:-10]]), H) is None
    assert fit_delay(u[:50], u[:50], H, max_delay_s=0.6) is None  # shorter than two scans of the delay


def test_auto_lead_sets_the_lead_and_raises_the_floors_of_the_controller_it_flies():
    """[tuning] auto in the encoder (setpoints.AutoLead): a vehicle whose attitude follows what is sent 0.3 s late
    gets a 0.3 s lead after first_fit_s, the floors 0.4 m x 0.3 / 0.25 on the cascade; none in the rates output."""
    from pathlib import Path

    from offboard.config import load_config
    from offboard.control.registry import make_controller
    from offboard.setpoints import AutoLead, OutputMode, SetpointEncoder

    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "airframes" / "x500_px4_attitude.toml")
    assert cfg.tuning.auto and cfg.tuning.floors_reference_lag_s == 0.25
    assert SetpointEncoder(OutputMode.RATES, cfg.model, cfg.setpoint, cfg.tuning).tuner is None
    tuner = SetpointEncoder(OutputMode.ATTITUDE, cfg.model, cfg.setpoint, cfg.tuning).tuner
    assert isinstance(tuner, AutoLead) and tuner.lead_s == 0.25  # the file's until the first fit
    t, u = _slow_command(12.0)
    lag = 30  # 0.3 s
    for k in range(len(t)):  # 5 ms steps of the 200 Hz estimate
        for half in (0.0, 0.005):
            j = max(k - lag, 0)
            tuner.observe(t[k] + half, u[k], 0.5 * u[k], (u[j], 0.5 * u[j], 0.0))
    assert len(tuner.fits) >= 2 and all(f is not None for _, f, _ in tuner.fits)
    assert tuner.lead_s == pytest.approx(0.3, abs=0.011)
    assert tuner.floors_due and tuner.floor_scale == pytest.approx(tuner.lead_s / 0.25)
    ctrl = make_controller("ssnn-appc", cfg)
    floors = tuner.apply_floors(ctrl, cfg.envelope)
    assert floors == pytest.approx([0.4 * tuner.floor_scale] * 3) and not tuner.floors_due
    inner = ctrl
    while not hasattr(inner, "envelope"):
        inner = inner.inner
    assert inner.envelope.params.rho_inf[:3] == pytest.approx(tuple(floors))
    assert inner.envelope.params.rho_inf[3:] == tuple(cfg.envelope.rho_inf[3:].tolist())
    assert tuner.report()["floors_m"] == floors and tuner.report()["lead_s"] == tuner.lead_s
    assert tuner.apply_floors(make_controller("px4-pos", cfg), cfg.envelope) is None  # no floors of its own
