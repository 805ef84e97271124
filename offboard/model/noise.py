"""What an autopilot's estimator hands an offboard computer ([noise]): the true state, late, drifting and noisy.

``MeasurementNoise(cfg.noise, dt_s)`` is the estimator error model; ``StateSchedule(cfg.noise, dt_s)`` says at which
plant steps a new estimate is streamed. Both run the same way offline (``offboard.sim``) and in simbridge
(``simbridge.vehicle``), so a sweep maps what a MAVLink flight meets.

Error model, on the plant's 12-vector x = [p, v, Theta, omega] (paper frame), at time t:

    measured(t) = x(t - delay_s) + b(t) + w,     w ~ N(0, diag(sigma_white^2))         white, a new draw per estimate
    b = [b_p, b_v, 0, 0]: first-order Gauss-Markov drift per axis of p and v, time constant tau = drift_time_constant_s,
    stationary standard deviation sigma_drift, advanced exactly over the time since the last estimate:
        b(t + h) = a b(t) + sigma_drift sqrt(1 - a^2) n,   a = exp(-h / tau),  n ~ N(0, 1)
    (the exact discretisation of the first-order Gauss-Markov process db = -b/tau dt + sigma sqrt(2/tau) dW;
    Maybeck, "Stochastic Models, Estimation and Control" vol. 1 (1979), ch. 4, the standard model of a slowly
    correlated sensor or navigation error). The delay is a whole number of plant steps (``observe`` keeps the truth of the last ones).

``noise.last`` is measured - true (the truth of *now*), so the run log can take the estimator's error out of the
metrics: outcomes are judged by the true flight.

Profiles (``[noise] profile``): ``"none"`` (default: every key as written, 0 = off: the paper's noiseless 1 kHz
truth) and ``"realistic"`` (``configs/noise/realistic.toml``: the levels and rates of a PX4 EKF2 / ArduPilot EKF3
estimate on an onboard link, each cited); a key written in the file or by --set overrides its profile value.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import NoiseConfig
from ..jit import njit

__all__ = ["MeasurementNoise", "StateSchedule"]

NORMALS_CHUNK = 4096  # standard normals drawn per call of the generator (the same stream as one draw per use)

# the layout of the error model's one array (MeasurementNoise: std, drift, _b, _est and last are its views)
ERR_STD, ERR_DRIFT, ERR_B = slice(0, 12), slice(12, 18), slice(18, 24)  # white sigma (12), the drift b, its factor
ERR_EST, ERR_LAST = slice(24, 36), slice(36, 48)  # the estimate, measured - true
N_ERR = 48


@njit
def _measure_kernel(err: np.ndarray, z: np.ndarray, i: int, delayed: np.ndarray, a: float, advance: bool,
                    drifting: bool, x: np.ndarray) -> int:
    """:meth:`MeasurementNoise.measure`'s arithmetic in one call, in its order, on the error model's array ``err``
    (``ERR_*``): est = std z + delayed; the drift advanced (drift = a drift + b z) and added to p, v; last = est - x.
    ``z[i:]`` are the next standard normals; returns the index after the ones used."""
    std, drift, b, est, last = err[ERR_STD], err[ERR_DRIFT], err[ERR_B], err[ERR_EST], err[ERR_LAST]
    for k in range(12):
        est[k] = z[i + k] * std[k]
    i += 12
    for k in range(12):
        est[k] += delayed[k]
    if drifting:
        if advance:
            for k in range(6):
                drift[k] *= a
            for k in range(6):
                drift[k] += b[k] * z[i + k]
            i += 6
        for k in range(6):
            est[k] += drift[k]
    for k in range(12):
        last[k] = est[k] - x[k]
    return i


class MeasurementNoise:
    """The estimator error model of the module docstring: delay + Gauss-Markov drift + white noise, one generator.

    ``measure(x, t_s)`` returns the estimate for the true state ``x`` at time ``t_s``; with a delay, ``observe(x)``
    must be called once per plant step (after it) so the model knows the recent truth. The same seed and the same
    sequence of calls give the same numbers."""

    def __init__(self, cfg: NoiseConfig, dt_s: float = 0.001):
        self._err = err = np.zeros(N_ERR)  # (the kernel's one array: these are views of it)
        self.std = err[ERR_STD]
        self.std[:] = np.repeat([cfg.position_m, cfg.velocity_m_s, cfg.attitude_rad, cfg.rate_rad_s], 3)
        self.drift_std = np.repeat([cfg.position_drift_m, cfg.velocity_drift_m_s], 3).astype(float)
        self.tau_s = float(cfg.drift_time_constant_s)
        self.rng = np.random.default_rng(cfg.seed)
        self.drift = err[ERR_DRIFT]
        self.drift[:] = self.rng.standard_normal(6) * self.drift_std  # stationary start
        self.delay_steps = int(round(cfg.delay_s / dt_s)) if cfg.delay_s > 0 else 0
        self._history = np.zeros((self.delay_steps + 1, 12))  # ring buffer of the truth of the last steps
        self._filled = 0
        self._head = 0
        self._t_prev: float | None = None
        self.last = err[ERR_LAST]  # the error of the last estimate (measured - true now)
        self._est = err[ERR_EST]
        self._drifting = bool(np.any(self.drift_std > 0))
        self._h, self._a, self._b = -1.0, 1.0, err[ERR_B]  # the drift's step and factors, kept while h repeats
        # the white and drift draws, from one buffer of the generator's standard normals (drawn NORMALS_CHUNK at a
        # time: the same numbers in the same order as one draw per use, at a fraction of the calls)
        self._z, self._zi = np.zeros(0), 0

    @property
    def enabled(self) -> bool:
        return bool(np.any(self.std > 0) or np.any(self.drift_std > 0) or self.delay_steps > 0)

    def observe(self, x: np.ndarray) -> None:
        """Record the truth of one plant step (needed only with a delay)."""
        if self.delay_steps:
            self._head = (self._head + 1) % len(self._history)
            self._history[self._head] = x
            self._filled = min(self._filled + 1, len(self._history))

    def _delayed(self, x: np.ndarray) -> np.ndarray:
        if not self.delay_steps or self._filled == 0:
            return x
        back = min(self.delay_steps, self._filled - 1)
        return self._history[(self._head - back) % len(self._history)]

    def measure(self, x: np.ndarray, t_s: float | None = None) -> np.ndarray:
        """The estimate of ``x`` (the truth now) at ``t_s``: a new draw for every call (the caller keeps what it
        needs). Without ``t_s`` the drift does not move (the white part still does). (Preallocated: simbridge calls
        this once per plant step.)"""
        est = self._est
        advance = bool(self._drifting and t_s is not None and self._t_prev is not None and t_s > self._t_prev)
        if advance:
            h = t_s - self._t_prev
            if h != self._h:  # (a steady stream: the same step, the same factors)
                self._h, self._a = h, math.exp(-h / self.tau_s)
                np.multiply(self.drift_std, math.sqrt(1.0 - self._a * self._a), out=self._b)
        if self._zi + 18 > len(self._z):  # the generator's next chunk, after what is left of this one
            self._z = np.concatenate((self._z[self._zi:], self.rng.standard_normal(NORMALS_CHUNK)))
            self._zi = 0
        self._zi = _measure_kernel(self._err, self._z, self._zi, self._delayed(x), self._a, advance, self._drifting,
                                   np.ascontiguousarray(x, dtype=np.float64))
        if t_s is not None:
            self._t_prev = t_s
        return est.copy()


class StateSchedule:
    """When the autopilot streams a new estimate: every ``1 / state_rate_hz`` s, each gap spread uniformly by
    +-``jitter`` of the period, on the plant's step grid (at least one step). ``state_rate_hz = 0``: every plant
    step (the paper's 1 kHz). A generator of its own (seed ``seed + 1``), so the noise draws do not move with the
    spacing."""

    def __init__(self, cfg: NoiseConfig, dt_s: float):
        self.dt_s = float(dt_s)
        self.period_steps = (1.0 / cfg.state_rate_hz / self.dt_s) if cfg.state_rate_hz > 0 else 1.0
        self.jitter = float(cfg.jitter)
        self.rng = np.random.default_rng(cfg.seed + 1)

    @property
    def every_step(self) -> bool:
        return self.period_steps <= 1.0 and self.jitter == 0.0

    def longest_gap_s(self) -> float:
        """The longest gap :meth:`next_gap_steps` can give (s): what one lockstep setpoint can buy at most."""
        if self.every_step:
            return self.dt_s
        return max(1, int(round(self.period_steps * (1.0 + self.jitter)))) * self.dt_s

    def next_gap_steps(self) -> int:
        """Plant steps until the next estimate."""
        if self.every_step:
            return 1
        gap = self.period_steps
        if self.jitter > 0.0:
            gap *= 1.0 + self.jitter * (2.0 * self.rng.random() - 1.0)
        return max(1, int(round(gap)))
