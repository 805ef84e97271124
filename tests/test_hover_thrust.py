"""Issue 20: the hover thrust learned in flight (offboard/control/hover.py, after PX4's mc_hover_thrust_estimator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control.hover import HoverThrustEstimator

G = 9.80665


def _fly(true_hover: float, hover0: float, seconds: float = 20.0, rate_hz: float = 200.0, noise: float = 1.0,
         seed: int = 0) -> HoverThrustEstimator:
    """A vehicle whose hover thrust is true_hover, its thrust wandering around it; the measured vertical
    acceleration g T / Th - g with white noise of ``noise`` m/s^2."""
    est = HoverThrustEstimator(hover0)
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    for k in range(int(seconds * rate_hz)):
        thrust = true_hover * (1.0 + 0.1 * math.sin(0.5 * k * dt)) + rng.normal(0.0, 0.01)
        acc = G * thrust / true_hover - G + rng.normal(0.0, noise)
        est.predict(dt)
        est.fuse(acc, thrust)
    return est


@pytest.mark.parametrize("scale", [0.8, 1.0, 1.21])
def test_a_wrong_file_costs_a_transient(scale):
    """The file says hover at 0.5; the vehicle hovers at 0.5 / scale (its thrust scale differs by scale)."""
    est = _fly(0.5 / scale, 0.5)
    assert est.hover == pytest.approx(0.5 / scale, rel=0.02)
    assert est.scale() == pytest.approx(1.0 / scale, rel=0.02)
    assert est.fused > 0.9 * 4000


def test_noise_and_garbage_do_not_move_it_far():
    est = _fly(0.5, 0.5, noise=5.0, seed=1)
    assert est.hover == pytest.approx(0.5, rel=0.03)
    before = est.hover
    for bad in (math.nan, math.inf, -math.inf):
        est.fuse(bad, 0.5)
        est.fuse(0.0, bad)
    assert est.hover == before
    for _ in range(50):  # an outlier burst is gated
        est.predict(0.005)
        est.fuse(200.0, 0.5)
    assert 0.1 <= est.hover <= 0.9 and abs(est.hover - before) < 0.05
