"""The attitude response the autopilot actually gives, identified in flight: pure math, no I/O.

What is fitted: the autopilot's inner loop from what the service sends to what the vehicle does, per roll and pitch
axis, as a first-order lag with a dead time (FOPDT), in discrete time at the sample interval h:

    y[k+1] = a y[k] + b u[k - n] + c,    a = exp(-h / T),  T = -h / ln(a),  delay = n h,  gain = b / (1 - a)

u: the commanded attitude (rad, ``attitude`` output: what SET_ATTITUDE_TARGET carried, the lead included) or body
rate (rad/s, ``rates`` output); y: the measured one (the state estimate the controller is given). This is the
ARX(1, 1, n) model, fitted by linear least squares (``numpy.linalg.lstsq``) on the regressors [y[k], u[k - n], 1]
(with one bias column per axis when the axes are stacked); the dead time n is the one of 0..max_delay that leaves the
smallest residual. Source: L. Ljung, *System Identification: Theory for the User*, 2nd ed., Prentice Hall 1999,
section 4.2 (the ARX model structure: eq. 4.7 and the linear regression form 4.13) and section 7.3 (its least-squares
estimate, eq. 7.34), and the delay chosen by the loss function over candidate structures (section 16.4). PX4's own
autotuner identifies its rate loops the same way, an ARX model fitted by (recursive) least squares
(PX4/PX4-Autopilot ``src/modules/mc_autotune_attitude_control/`` with ``src/lib/system_identification/arx_rls.hpp``),
but on a steps-and-chirp excitation it injects; here the mission itself is the excitation (no extra manoeuvre): a
window is fitted only when the command moves enough (``min_excitation``, the standard deviation of u), and the fit
is reported only when it explains the data (``min_r2``) with 0 < a < 1 (a stable, non-oscillating lag).

Bias: an equation-error fit with noise on y is biased towards a smaller T (Ljung section 7.3); the estimate's
attitude noise (configs/noise/realistic.toml, ~1 mrad) is small against figure8's ~0.1-0.4 rad of command.

Measured in closed loop (figure8 through PX4's stock loop, offline), that equation-error fit is not stable enough to
tune from: over 2-s refits T ranged 0.3-4 s as the lead it set changed u's spectrum (a response of several lags in
series is no first-order lag, and the fit weights whatever frequencies u holds). The tuner therefore uses
:func:`fit_delay`, the equivalent lag at the outer loop's frequencies (u and y prefiltered alike): on the same
flights 0.21-0.24 s at stock rate gains and 0.28-0.30 s at x0.3, window after window.

:class:`InnerLoopIdentifier` keeps the last ``window_s`` of samples (one every ``sample_s``) in a ring buffer and fits
on demand. :func:`lead_for` turns a fit into the lead on Theta_d that cancels it (setpoints.py ``attitude_lead_s``:
Theta_d + T_lead d Theta_d/dt is the inverse of a first-order lag T_lead).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LagFit", "fit_lag", "fit_delay", "InnerLoopIdentifier", "lead_for"]


@dataclass(frozen=True)
class LagFit:
    """One FOPDT fit: time constant T (s), dead time (s), static gain (-), the share of y's variance explained (r2),
    the samples used, and the window's excitation (std of u, in u's unit)."""

    time_constant_s: float
    delay_s: float
    gain: float
    r2: float
    samples: int
    excitation: float

    def as_dict(self) -> dict:
        return {"time_constant_s": self.time_constant_s, "delay_s": self.delay_s, "gain": self.gain,
                "r2": self.r2, "samples": self.samples, "excitation": self.excitation}


def _regression(u: np.ndarray, y: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Y) of ARX(1, 1, n) for samples (k, axes): rows [y[k], u[k - n], one-hot bias per axis] -> y[k + 1]."""
    k_len, axes = y.shape
    rows = k_len - 1 - n
    yk, uk, y1 = y[n:k_len - 1], u[0:rows], y[n + 1:k_len]
    bias = np.broadcast_to(np.eye(axes), (rows, axes, axes))
    phi = np.concatenate([yk[..., None], uk[..., None], bias], axis=2).reshape(rows * axes, 2 + axes)
    return phi, y1.reshape(rows * axes)


def fit_lag(u: np.ndarray, y: np.ndarray, sample_s: float, max_delay_s: float = 0.2,
            min_excitation: float = 0.0, min_r2: float = 0.9) -> LagFit | None:
    """The FOPDT fit (module docstring) of samples ``u``, ``y`` (shape (K,) or (K, axes), one every ``sample_s``),
    the axes stacked with a common a, b and one bias each; the dead time scanned over 0..``max_delay_s``. None when
    the data cannot give one: too few finite samples, the excitation below ``min_excitation``, no stable
    non-oscillating lag (0 < a < 1, b > 0), or r2 below ``min_r2``."""
    u2 = np.asarray(u, dtype=float).reshape(len(u), -1)
    y2 = np.asarray(y, dtype=float).reshape(len(y), -1)
    if u2.shape != y2.shape or not (sample_s > 0 and math.isfinite(sample_s)):
        return None
    if not (np.all(np.isfinite(u2)) and np.all(np.isfinite(y2))):
        return None
    n_max = max(0, int(round(max_delay_s / sample_s)))
    if len(u2) < n_max + 10:
        return None
    excitation = float(np.mean(np.std(u2, axis=0)))
    if not excitation >= min_excitation or excitation == 0.0:
        return None
    best = None
    for n in range(n_max + 1):
        phi, target = _regression(u2, y2, n)
        theta, res, rank, _ = np.linalg.lstsq(phi, target, rcond=None)
        if rank < phi.shape[1]:
            continue
        sse = float(res[0]) if res.size else float(np.sum((phi @ theta - target) ** 2))
        if best is None or sse < best[0]:
            best = (sse, n, theta, target)
    if best is None:
        return None
    sse, n, theta, target = best
    a, b = float(theta[0]), float(theta[1])
    var = float(np.sum((target - target.mean()) ** 2))
    r2 = 1.0 - sse / var if var > 0 else 0.0
    if not (0.0 < a < 1.0 and b > 0.0 and r2 >= min_r2):
        return None
    return LagFit(time_constant_s=-sample_s / math.log(a), delay_s=n * sample_s, gain=b / (1.0 - a), r2=r2,
                  samples=int(target.size), excitation=excitation)


def fit_delay(u: np.ndarray, y: np.ndarray, sample_s: float, max_delay_s: float = 0.6, prefilter_hz: float = 1.5,
              min_excitation: float = 0.0, min_r2: float = 0.9) -> LagFit | None:
    """The equivalent lag of the response at the outer loop's frequencies: y(t) ~ g u(t - tau) + c per axis, fitted
    by least squares for every tau in 0..``max_delay_s`` (one sample apart) on u and y low-passed alike by a
    zero-phase 2nd-order Butterworth at ``prefilter_hz`` (``scipy.signal.sosfiltfilt``), the tau of the smallest
    residual. The same prefilter on input and output leaves their relation unchanged and weights the fit towards
    its passband (Ljung 1999, section 14.4, prefiltering); the delay of the best match is the time-delay estimate
    of correlation analysis (Ljung section 6.1; Knapp and Carter, IEEE Trans. ASSP 24(4), 1976). For a lag T with
    a dead time d at omega << 1/T the phase is omega (T + d): tau estimates T + d, the lead that cancels it.
    Returned as a :class:`LagFit` with time_constant_s 0 and delay_s = tau; None as :func:`fit_lag`."""
    from scipy import signal  # (only here: the rest of the module is numpy)

    u2 = np.asarray(u, dtype=float).reshape(len(u), -1)
    y2 = np.asarray(y, dtype=float).reshape(len(y), -1)
    if u2.shape != y2.shape or not (sample_s > 0 and math.isfinite(sample_s)) or not 0 < prefilter_hz < 0.5 / sample_s:
        return None
    if not (np.all(np.isfinite(u2)) and np.all(np.isfinite(y2))):
        return None
    n_max = max(0, int(round(max_delay_s / sample_s)))
    if len(u2) < 2 * n_max + 20:
        return None
    excitation = float(np.mean(np.std(u2, axis=0)))
    if not excitation >= min_excitation or excitation == 0.0:
        return None
    sos = signal.butter(2, prefilter_hz, fs=1.0 / sample_s, output="sos")
    uf, yf = signal.sosfiltfilt(sos, u2, axis=0), signal.sosfiltfilt(sos, y2, axis=0)
    k_len, axes = yf.shape
    target = yf[n_max:].T.reshape(-1)  # the same samples of y for every tau (comparable residuals)
    best = None
    for n in range(n_max + 1):
        ud = uf[n_max - n:k_len - n]
        phi = np.zeros((axes, len(ud), 1 + axes))
        for i in range(axes):
            phi[i, :, 0], phi[i, :, 1 + i] = ud[:, i], 1.0
        theta, res, rank, _ = np.linalg.lstsq(phi.reshape(-1, 1 + axes), target, rcond=None)
        if rank < 1 + axes:
            continue
        sse = float(res[0]) if res.size else float(np.sum((phi.reshape(-1, 1 + axes) @ theta - target) ** 2))
        if best is None or sse < best[0]:
            best = (sse, n, float(theta[0]))
    if best is None:
        return None
    sse, n, g = best
    var = float(np.sum((target - np.repeat(yf[n_max:].mean(axis=0), k_len - n_max)) ** 2))
    r2 = 1.0 - sse / var if var > 0 else 0.0
    if not (g > 0.0 and r2 >= min_r2):
        return None
    return LagFit(time_constant_s=0.0, delay_s=n * sample_s, gain=g, r2=r2, samples=int(target.size),
                  excitation=excitation)


class InnerLoopIdentifier:
    """The last ``window_s`` of (commanded, measured) samples of ``axes`` axes, one kept every ``sample_s`` (the
    first call after each interval), and their fit (:func:`fit_lag`) on demand."""

    def __init__(self, axes: int = 2, sample_s: float = 0.01, window_s: float = 4.0, max_delay_s: float = 0.6,
                 min_excitation: float = 0.02, min_r2: float = 0.9, prefilter_hz: float = 1.5):
        if not (sample_s > 0 and window_s > 10 * sample_s and axes >= 1):
            raise ValueError("InnerLoopIdentifier needs sample_s > 0, window_s > 10 sample_s and axes >= 1")
        self.sample_s, self.max_delay_s = float(sample_s), float(max_delay_s)
        self.min_excitation, self.min_r2 = float(min_excitation), float(min_r2)
        self.prefilter_hz = float(prefilter_hz)
        self.size = int(round(window_s / sample_s))
        self._u = np.zeros((self.size, axes))
        self._y = np.zeros((self.size, axes))
        self.count = 0  # samples kept so far (the buffer holds the last ``size``)
        self._next_s = -math.inf

    def add(self, t_s: float, commanded, measured) -> bool:
        """Keep one sample if ``sample_s`` has passed since the last kept one; a non-finite sample is not kept (and
        a gap restarts the window: the fit needs consecutive samples). Returns whether it was kept."""
        if not math.isfinite(t_s) or t_s < self._next_s:
            return False
        u, y = np.asarray(commanded, dtype=float), np.asarray(measured, dtype=float)
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
            self.count = 0
            return False
        if self.count and t_s > self._next_s + self.sample_s:  # a gap of more than one sample: start again
            self.count = 0
        i = self.count % self.size
        self._u[i], self._y[i] = u, y
        self.count += 1
        self._next_s = (t_s if self._next_s == -math.inf or self.count == 1 else self._next_s) + self.sample_s
        return True

    def window(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, y) of the window, oldest first."""
        n = min(self.count, self.size)
        if self.count <= self.size:
            return self._u[:n].copy(), self._y[:n].copy()
        i = self.count % self.size
        return np.roll(self._u, -i, axis=0), np.roll(self._y, -i, axis=0)

    def fit(self) -> LagFit | None:
        """The equivalent lag of the window (:func:`fit_delay`; None until it is full, or when it gives none)."""
        if self.count < self.size:
            return None
        u, y = self.window()
        return fit_delay(u, y, self.sample_s, self.max_delay_s, self.prefilter_hz, self.min_excitation, self.min_r2)

    def fit_fopdt(self) -> LagFit | None:
        """The window's first-order-plus-dead-time fit (:func:`fit_lag`, dead times up to 0.2 s), for comparison."""
        if self.count < self.size:
            return None
        u, y = self.window()
        return fit_lag(u, y, self.sample_s, min(self.max_delay_s, 0.2), self.min_excitation, self.min_r2)


def lead_for(fit: LagFit | None, lead_max_s: float, delay_share: float = 1.0) -> float | None:
    """The lead on Theta_d (s) that cancels the fitted lag: T plus ``delay_share`` of the dead time (a lead of a
    first-order inverse can only cancel a dead time approximately, e^{-s d} ~ 1 / (1 + s d)), within [0,
    ``lead_max_s``]; None without a fit."""
    if fit is None:
        return None
    lead = fit.time_constant_s + delay_share * fit.delay_s
    return min(max(lead, 0.0), lead_max_s) if math.isfinite(lead) else None
