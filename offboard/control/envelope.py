"""Adjustable prescribed performance function (APPF), eq. (18)-(25), with the saturation auxiliary (19).

Per axis i (x, y, z, phi, theta, psi):

* (18)  rho_i(t) = (rho_0 - rho_inf) exp(-gamma t) + rho_inf + k1 (exp(k2 delta_u) - 1), with rho_0 > rho_inf
        (DESIGN 5: the paper's text has the inequality reversed) so rho_i(0) = rho_0 when delta_u(0) = 0.
* (19)  d delta_u / dt = -ks1 delta_u + ks2 min{|tau - sat(tau)|, cap}; delta_{u,f} (thrust) drives x, y, z and
        delta_{u,phi/theta/psi} drive the attitude axes. ``cap`` is our reading of the "min" (DESIGN 5).
* (20)  -beta rho < e < beta_bar rho.
* (23)/(24)  eps = tan(pi s / 2) with s = (2 e / rho - (beta_bar - beta)) / (beta + beta_bar); for
        beta = beta_bar = 1 this is the paper's eps = tan(pi e / (2 rho)).
* (25)  d eps / dt = r (de/dt + lambda e), r = pi / ((beta + beta_bar) rho) sec^2(pi s / 2), lambda = -rho_dot/rho.

tan() is singular at the envelope: past ``clamp_fraction`` of it, s is clamped so eps and r stay finite, and every
step with the error on or outside the envelope is counted as a violation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..config import EnvelopeConfig
from ..jit import njit

__all__ = ["rho_of", "rho_rate_of", "transform", "delta_u_step", "delta_u_rate", "evaluate_axes", "advance_auxiliary",
           "Envelope"]


@njit
def rho_of(t: float, delta_u: float, rho0: float, rho_inf: float, gamma: float, k1: float, k2: float) -> float:
    """Eq. (18)."""
    return (rho0 - rho_inf) * math.exp(-gamma * t) + rho_inf + k1 * (math.exp(k2 * delta_u) - 1.0)


@njit
def rho_rate_of(t: float, delta_u: float, delta_u_dot: float, rho0: float, rho_inf: float, gamma: float,
                k1: float, k2: float) -> float:
    """Time derivative of (18): -gamma (rho0 - rho_inf) exp(-gamma t) + k1 k2 exp(k2 delta_u) d delta_u/dt."""
    return -gamma * (rho0 - rho_inf) * math.exp(-gamma * t) + k1 * k2 * math.exp(k2 * delta_u) * delta_u_dot


@njit
def delta_u_rate(delta_u: float, excess: float, ks1: float, ks2: float, cap: float) -> float:
    """Eq. (19): d delta_u/dt = -ks1 delta_u + ks2 min{|tau - sat(tau)|, cap}."""
    return -ks1 * delta_u + ks2 * min(abs(excess), cap)


@njit
def delta_u_step(delta_u: float, excess: float, ks1: float, ks2: float, cap: float, dt: float) -> float:
    """Exact solution of (19) over one step with the excess held: stable for any ks1 and dt."""
    a = math.exp(-ks1 * dt)
    return delta_u * a + ks2 * min(abs(excess), cap) / ks1 * (1.0 - a)


@njit
def transform(e: float, rho: float, rho_dot: float, beta_lo: float, beta_hi: float, clamp_fraction: float):
    """Eq. (22)-(25). Returns (eps, r, lambda, violated).

    ``violated`` is True when e is on or outside (20). s is clamped to +-clamp_fraction so eps, r stay finite.
    """
    width = beta_lo + beta_hi
    s = (2.0 * e / rho - (beta_hi - beta_lo)) / width
    violated = not (-beta_lo * rho < e < beta_hi * rho)
    if s > clamp_fraction:
        s = clamp_fraction
    elif s < -clamp_fraction:
        s = -clamp_fraction
    half = 0.5 * math.pi * s
    eps = math.tan(half)  # (24)
    c = math.cos(half)
    r = math.pi / (width * rho) / (c * c)  # r of (25)
    lam = -rho_dot / rho  # lambda of (25)
    return eps, r, lam, violated


# rows of the packed parameter array ``Envelope.params`` (7 x 6 axes)
P_RHO0, P_RHOINF, P_GAMMA, P_K1, P_K2, P_BLO, P_BHI = range(7)


@njit
def evaluate_axes(t: float, e: np.ndarray, first_axis: int, delta_u: np.ndarray, delta_u_dot: np.ndarray,
                  P: np.ndarray, clamp_fraction: float, rho_out: np.ndarray, eps_out: np.ndarray, r_out: np.ndarray,
                  lam_out: np.ndarray, violations: np.ndarray) -> None:
    """(18), its derivative, and (22)-(25) for axes first_axis .. first_axis + len(e) - 1."""
    for j in range(e.shape[0]):
        i = first_axis + j
        ch = 0 if i < 3 else i - 2  # types.AXIS_CHANNEL: x, y, z <- thrust; phi, theta, psi <- own torque
        rho = rho_of(t, delta_u[ch], P[P_RHO0, i], P[P_RHOINF, i], P[P_GAMMA, i], P[P_K1, i], P[P_K2, i])
        rho_dot = rho_rate_of(t, delta_u[ch], delta_u_dot[ch], P[P_RHO0, i], P[P_RHOINF, i], P[P_GAMMA, i],
                              P[P_K1, i], P[P_K2, i])
        eps, r, lam, violated = transform(e[j], rho, rho_dot, P[P_BLO, i], P[P_BHI, i], clamp_fraction)
        rho_out[i] = rho
        eps_out[i] = eps
        r_out[i] = r
        lam_out[i] = lam
        if violated:
            violations[i] += 1


@njit
def advance_auxiliary(delta_u: np.ndarray, delta_u_dot: np.ndarray, excess: np.ndarray, ks1: float, ks2: float,
             cap: np.ndarray, dt: float) -> None:
    for c in range(delta_u.shape[0]):
        delta_u[c] = delta_u_step(delta_u[c], excess[c], ks1, ks2, cap[c], dt)
        delta_u_dot[c] = delta_u_rate(delta_u[c], excess[c], ks1, ks2, cap[c])


@dataclass
class Envelope:
    """The six APPF envelopes and the four saturation auxiliaries, with violation counts.

    Use: ``evaluate(t, e_p, 0)`` for the position axes, ``evaluate(t, e_a, 3)`` for the attitude axes, then,
    once the step's demands are known, ``advance(excess, dt)`` with excess = tau - sat(tau) per channel
    [f, phi, theta, psi]. Results of the last evaluation are in ``rho``, ``eps``, ``r``, ``lam`` (6 each).
    """

    cfg: EnvelopeConfig
    delta_u: np.ndarray = field(default_factory=lambda: np.zeros(4))
    delta_u_dot: np.ndarray = field(default_factory=lambda: np.zeros(4))
    rho: np.ndarray = field(default_factory=lambda: np.zeros(6))
    eps: np.ndarray = field(default_factory=lambda: np.zeros(6))
    r: np.ndarray = field(default_factory=lambda: np.zeros(6))
    lam: np.ndarray = field(default_factory=lambda: np.zeros(6))
    violations: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=np.int64))

    def __post_init__(self):
        c = self.cfg
        self.params = np.vstack([c.rho0, c.rho_inf, c.gamma_1_s, c.k1, c.k2, c.beta_lower, c.beta_upper])
        self.cap = np.array(c.excess_cap, dtype=float)

    def reset(self) -> None:
        for a in (self.delta_u, self.delta_u_dot, self.rho, self.eps, self.r, self.lam, self.violations):
            a[:] = 0

    def evaluate(self, t_s: float, e: np.ndarray, first_axis: int) -> None:
        evaluate_axes(t_s, np.asarray(e, dtype=float), first_axis, self.delta_u, self.delta_u_dot, self.params,
                      self.cfg.clamp_fraction, self.rho, self.eps, self.r, self.lam, self.violations)

    def advance(self, excess: np.ndarray, dt_s: float) -> None:
        advance_auxiliary(self.delta_u, self.delta_u_dot, np.asarray(excess, dtype=float), self.cfg.ks1,
                          self.cfg.ks2, self.cap, dt_s)
