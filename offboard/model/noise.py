"""Sensor noise ([noise]): what the controller measures is the plant's state plus Gaussian noise.

``MeasurementNoise(cfg.noise).measure(x)`` returns x + n for the plant's 12-vector x = [p, v, Theta, omega] (paper
frame), with n ~ N(0, diag(sigma^2)) and sigma the configured standard deviation of each group (position m,
velocity m/s, Euler angles rad, Euler rates rad/s). One generator seeded by ``seed`` draws 12 numbers per call, so
the same seed and the same sequence of calls give the same numbers, and another seed others. OURS: the paper's
study has no sensor noise; the default is off.
"""

from __future__ import annotations

import numpy as np

from ..config import NoiseConfig

__all__ = ["MeasurementNoise"]


class MeasurementNoise:
    """Gaussian noise on the 12-vector state, per group standard deviations, one seeded generator."""

    def __init__(self, cfg: NoiseConfig):
        self.std = np.repeat([cfg.position_m, cfg.velocity_m_s, cfg.attitude_rad, cfg.rate_rad_s], 3).astype(float)
        self.rng = np.random.default_rng(cfg.seed)
        self.last = np.zeros(12)  # the noise of the last measurement (measured - true)

    @property
    def enabled(self) -> bool:
        return bool(np.any(self.std > 0))

    def measure(self, x: np.ndarray) -> np.ndarray:
        """x + n: a new draw for every call (the caller keeps what it needs)."""
        self.last = self.rng.standard_normal(12) * self.std
        return x + self.last
