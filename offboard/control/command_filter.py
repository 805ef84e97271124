"""Adaptive fixed-time command filter, eq. (27)-(29).

Per channel i, with xi = z - hat z (29):

    (27a)  T d(hat z)/dt = sig^qm(xi) + sig^qn(xi) + T hat eta tanh(xi hat eta / sigma)
    (27b)  d(hat eta)/dt = -p1 hat eta^qm - p2 hat eta^qn + |xi|,          hat eta >= 0
    (28)   tilde eta = eta - hat eta  (analysis only)

hat z(0) = z(0) (docs/design.md §5).

**Integration.** The q_n = 3 term is stiff: explicit Euler at 1 ms diverges once |xi| exceeds a few units
(dt * 3 xi^2 / T > 2). We integrate (27a) by backward (implicit) Euler with the input held over the step:

    hat z_{k+1} = hat z_k + dt F(z_k - hat z_{k+1}),   F(xi) = (sig^qm(xi) + sig^qn(xi)) / T + eta tanh(xi eta/sigma)

F is odd and strictly increasing, so the new error xi' solves  xi' + dt F(xi') = z_k - hat z_k  uniquely, with
the sign of the right-hand side and a smaller magnitude: the filter can never overshoot or diverge, at any dt.
The derivative handed to the controller is F(xi') = (hat z_{k+1} - hat z_k) / dt, consistent with the output.
(27b) is integrated the same way (implicitly in hat eta, with |xi'|), which keeps hat eta >= 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..jit import njit
from .bundles import FlatEntry, floats

__all__ = ["solve_monotone", "bank_step", "FilterState", "FilterParams", "CommandFilter"]


@njit
def solve_monotone(target: float, c1: float, c2: float, qm: float, qn: float, c3: float, c4: float,
                   zone: float = 0.0) -> float:
    """The root x in [0, target] of  x + c1 lin^qm(x) + c2 x^qn + c3 tanh(c4 x) = target  (target >= 0, c >= 0),
    with lin^qm(x) = x^qm, or zone^(qm-1) x below ``zone`` (the linear zone; 0 = none, the paper's x^qm).

    The left side is strictly increasing from 0, so the root is unique. Safeguarded Newton: each iterate stays in
    a shrinking bracket, falling back to bisection when Newton would leave it. Converges to ~1e-13 relative.
    """
    if target <= 0.0:
        return 0.0
    slope = 0.0  # lin^qm's gain inside the zone (exp/log: no power of a zero zone is ever formed)
    if zone > 0.0:
        slope = math.exp((qm - 1.0) * math.log(zone))
    lo, hi = 0.0, target
    # start from the larger of the two one-term approximations, clipped into the bracket
    x = target / (1.0 + c1 + c2 * target ** (qn - 1.0) + c3 * c4) if slope == 0.0 else \
        target / (1.0 + c1 + c1 * slope + c2 * target ** (qn - 1.0) + c3 * c4)
    if x <= 0.0 or x >= target:
        x = 0.5 * target
    tol = 1e-13 * (1.0 + target)
    for _ in range(80):
        in_zone = x < zone
        xqm = slope * x if in_zone else x ** qm
        xqn = x ** qn
        th = math.tanh(c4 * x)
        g = x + c1 * xqm + c2 * xqn + c3 * th - target
        if g > 0.0:
            hi = x
        else:
            lo = x
        if abs(g) <= tol or hi - lo <= tol:
            break
        dterm = c1 * slope if in_zone else c1 * qm * xqm / x  # (the paper's expression, bit for bit, outside)
        dg = 1.0 + dterm + c2 * qn * xqn / x + c3 * c4 * (1.0 - th * th)
        xn = x - g / dg
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        x = xn
    return x


class FilterState(NamedTuple):
    """A bank of n filters' state: views of the rows of ``CommandFilter.state``."""

    zhat: np.ndarray  # hat z
    zhat_dot: np.ndarray  # d hat z / dt of the last step, (27a)
    eta_hat: np.ndarray  # hat eta >= 0, (27b)
    xi: np.ndarray  # z - hat z after the last step, (29)
    started: np.ndarray  # 1.0 once hat z(0) = z(0) has been set (channel 0 is read)


class FilterParams(NamedTuple):
    """A bank's parameters, per channel unless noted."""

    T: tuple[float, ...]  # time constants of (27a)
    p1: tuple[float, ...]  # (27b)
    p2: tuple[float, ...]
    sigma: tuple[float, ...]  # (27a)
    q_m: float  # the powers, shared by every channel
    q_n: float
    zone: tuple[float, ...]  # linear zone of sig^q_m in (27a), per channel (0: none, the paper's)


@njit
def bank_step(z: np.ndarray, dt: float, f: FilterState, par: FilterParams) -> None:
    """One implicit-Euler step of (27) for every channel; updates hat z and hat eta in place.

    The first call (``started`` still 0) first sets hat z = z: hat z(0) = z(0). Writes the filter derivative
    (27a) into ``zhat_dot`` and the post-step filtering error (29) into ``xi``. Non-finite inputs hold the filter
    (xi treated as 0) rather than poisoning its state.
    """
    zhat, zhat_dot, eta, xi, started = f.zhat, f.zhat_dot, f.eta_hat, f.xi, f.started
    T, p1, p2, sigma, qm, qn, zone = par.T, par.p1, par.p2, par.sigma, par.q_m, par.q_n, par.zone
    if started[0] == 0.0:
        for i in range(z.shape[0]):
            zhat[i] = z[i] if math.isfinite(z[i]) else 0.0
            started[i] = 1.0
    for i in range(z.shape[0]):
        pre = z[i] - zhat[i]
        if not math.isfinite(pre):
            pre = 0.0
        a = abs(pre)
        e_i = eta[i]
        x = solve_monotone(a, dt / T[i], dt / T[i], qm, qn, dt * e_i, e_i / sigma[i], zone[i])
        new_xi = x if pre >= 0.0 else -x
        rate = (pre - new_xi) / dt  # = F(new_xi), (27a)
        zhat[i] = zhat[i] + dt * rate
        zhat_dot[i] = rate
        xi[i] = new_xi
        # (27b), implicit in eta: eta' + dt (p1 eta'^qm + p2 eta'^qn) = eta + dt |xi'|
        eta[i] = solve_monotone(e_i + dt * x, dt * p1[i], dt * p2[i], qm, qn, 0.0, 0.0)


_BANK_STEP = FlatEntry(bank_step)


@dataclass
class CommandFilter:
    """A bank of n adaptive fixed-time command filters (27)-(29).

    ``step(z, dt)`` returns (hat z, d hat z / dt) for the input z; the first call initialises hat z = z
    (so xi = 0 and the derivative is 0 at start-up). The state lives in one array ``state`` (rows hat z,
    d hat z/dt, hat eta, xi, started); ``zhat``, ``zhat_dot``, ``eta_hat``, ``xi`` and the kernels' bundle
    ``arrays`` (:class:`FilterState`) are views of it. The parameters are the value bundle ``params``.
    """

    time_constant_s: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    q_m: float
    q_n: float
    sigma: np.ndarray
    eta0: np.ndarray
    linear_zone: np.ndarray | None = None  # per channel; None or 0: the paper's sig^q_m (see the module docstring)

    def __post_init__(self):
        n = len(self.time_constant_s)
        rows = [np.asarray(a, dtype=float) for a in (self.time_constant_s, self.p1, self.p2, self.sigma)]
        if not all(len(a) == n for a in rows + [np.asarray(self.eta0)]):
            raise ValueError("command filter parameters must all have the same length")
        if not np.all(rows[0] > 0) or not np.all(rows[3] > 0):
            raise ValueError("filter time constants T and sigma must be > 0")
        self.eta0 = np.maximum(np.asarray(self.eta0, dtype=float), 0.0)
        self.state = np.zeros((5, n))
        self.zhat, self.zhat_dot, self.eta_hat, self.xi = self.state[0], self.state[1], self.state[2], self.state[3]
        self.arrays = FilterState(zhat=self.zhat, zhat_dot=self.zhat_dot, eta_hat=self.eta_hat, xi=self.xi,
                                  started=self.state[4])
        T, p1, p2, sigma = (floats(a) for a in rows)
        zone = np.zeros(n) if self.linear_zone is None else np.asarray(self.linear_zone, dtype=float)
        if zone.shape != (n,) or not np.all(zone >= 0):
            raise ValueError("command filter linear_zone must have one entry >= 0 per channel")
        self.params = FilterParams(T=T, p1=p1, p2=p2, sigma=sigma, q_m=float(self.q_m), q_n=float(self.q_n),
                                   zone=floats(zone))
        self._step = _BANK_STEP.bind(f=self.arrays, par=self.params)
        self.reset()

    def reset(self) -> None:
        self.state[:] = 0.0
        self.state[2] = self.eta0

    def start_at(self, zhat) -> None:
        """A restart with hat z already at ``zhat`` (non-finite entries: 0) instead of at the next input (issue 21:
        the APPC taking the vehicle back starts its filters at what the vehicle is doing); hat eta at eta0."""
        self.reset()
        v = np.asarray(zhat, dtype=float).reshape(self.zhat.shape)
        self.zhat[:] = np.where(np.isfinite(v), v, 0.0)
        self.state[4] = 1.0

    @property
    def started(self) -> bool:
        return bool(self.state[4, 0])

    def step(self, z: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        bound = self._step
        bound.call(np.asarray(z, dtype=float), dt_s, *bound.args)
        return self.zhat, self.zhat_dot
