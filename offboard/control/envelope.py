"""Adjustable prescribed performance function (APPF), eq. (18)-(25), with the saturation auxiliary (19).

Per axis i (x, y, z, phi, theta, psi):

* (18)  rho_i(t) = (rho_0 - rho_inf) exp(-gamma t) + rho_inf + k1 (exp(k2 delta_u) - 1), with rho_0 > rho_inf
        (docs/design.md §5: the paper's text has the inequality reversed) so rho_i(0) = rho_0 when delta_u(0) = 0.
* (19)  d delta_u / dt = -ks1 delta_u + ks2 min{|tau - sat(tau)|, cap}; delta_{u,f} (thrust) drives x, y, z and
        delta_{u,phi/theta/psi} drive the attitude axes. ``cap`` is our reading of the "min" (docs/design.md §5).
* (20)  -beta rho < e < beta_bar rho.
* (23)/(24)  eps = tan(pi s / 2) with s = (2 e / rho - (beta_bar - beta)) / (beta + beta_bar); for
        beta = beta_bar = 1 this is the paper's eps = tan(pi e / (2 rho)).
* (25)  d eps / dt = r (de/dt + lambda e), r = pi / ((beta + beta_bar) rho) sec^2(pi s / 2), lambda = -rho_dot/rho.

tan() is singular at the envelope: past ``clamp_fraction`` of it, s is clamped so eps and r stay finite, and every
step with the error on or outside the envelope is counted as a violation.

Reading switch ([readings] rho_dot_delta_u, default on): rho_dot in lambda of (25) is the whole derivative of (18),
including k1 k2 exp(k2 delta_u) d delta_u/dt; off, that term is dropped (the delta_u term still widens rho itself).

Envelope recovery (OURS, not in the paper; docs/results/stress.md "Graceful degradation"): (18) is evaluated per axis as
rho_i(t) = (R_i - rho_inf) exp(-gamma (t - t_i)) + rho_inf + k1 (exp(k2 delta_u) - 1), with R_i = rho_0 and t_i = 0
until :meth:`Envelope.reopen` restarts the decay of axis i at t_i from a larger R_i (the supervisor,
``offboard.supervisor``, decides when). Without a reopen this is (18) exactly, bit for bit.

Containment (OURS, [envelope] contain_ratio > 0; docs/results/stress-simplex.md section 8): (20) is the APPF's
promise, and under saturation (19) widens the envelope too slowly to keep it. Measured on the paper frame: a push
(disturbance x2 at 30 s, a 15 N wind step) drives the attitude error past rho_phi/theta within 50-200 ms of torque
saturation; (24)'s tan then sits at its clamp, (47)'s r eps reaches 1e9 N m, the saturated torque loses its
damping and the vehicle flips. :func:`contain_axes` keeps the promise in the same step: an axis whose |e| has
reached contain_ratio rho restarts its decay (18) from |e| / contain_fraction (the reopen law above), and the
transform is evaluated again: with beta = beta_bar = 1 the eps the cascade uses never exceeds tan(pi contain_ratio
/ 2) (3.08 at 0.8), and a restarted axis reads tan(pi contain_fraction / 2) (1 at 0.5). Each such step is counted in
``contained``. :func:`hold_position_floors`: the position loop's stiffness near e = 0 is r eps ~ (pi / (2 rho))^2
(1/s^2 per m of rho: 200 at the paper's 0.1 m floor, a 14 rad/s loop), more than a torque-saturated attitude loop
can follow; while roll or pitch torque stays saturated ([envelope] saturated_floor_after_s in a row) the position
envelopes are held at least ``saturated_floor_m`` wide, and decay by (18) again after it. Counted in ``floored``.
Both off (0): the paper's law, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..config import EnvelopeConfig
from ..jit import njit
from .bundles import FlatEntry, carve, floats
from .types import AXIS_CHANNEL

__all__ = ["rho_of", "rho_rate_of", "transform", "delta_u_step", "delta_u_rate", "evaluate_axes", "advance_auxiliary",
           "restart_decay", "contain_axes", "evaluate_contained", "hold_position_floors", "EnvelopeState",
           "EnvelopeParams", "Envelope"]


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


class EnvelopeState(NamedTuple):
    """What the six envelopes and four auxiliaries carry from step to step (views of :class:`Envelope`)."""

    delta_u: np.ndarray  # (19) per channel [f, phi, theta, psi]
    delta_u_dot: np.ndarray  # its rate, for rho_dot
    rho: np.ndarray  # (18) per axis [x, y, z, phi, theta, psi], last evaluation
    eps: np.ndarray  # (24)
    r: np.ndarray  # r of (25)
    lam: np.ndarray  # lambda of (25)
    violations: np.ndarray  # int64 per axis: steps with e on or outside (20)
    rho_start: np.ndarray  # R_i: the rho_0 of (18)'s decay per axis; rho_0 until a recovery restarts it (OURS)
    t_start: np.ndarray  # t_i: when that decay started (s); 0 until a recovery
    contained: np.ndarray  # int64 per axis: steps whose envelope contain_axes widened (OURS)
    floored: np.ndarray  # int64 per axis (x, y, z used): steps hold_position_floors widened (OURS)
    saturated_run_s: np.ndarray  # [0]: how long roll or pitch torque has been saturated in a row (s)
    unwidened: np.ndarray  # int64 per axis: steps outside (18)/(20) as printed, no restart (with either one on)


class EnvelopeParams(NamedTuple):
    """The APPF's configuration ([envelope]): per axis (6) unless noted."""

    rho0: tuple[float, ...]  # (18)
    rho_inf: tuple[float, ...]
    gamma: tuple[float, ...]
    k1: tuple[float, ...]
    k2: tuple[float, ...]
    beta_lo: tuple[float, ...]  # beta of (20)
    beta_hi: tuple[float, ...]  # beta_bar of (20)
    cap: tuple[float, ...]  # per channel (4): the "min" of (19)
    clamp_fraction: float
    ks1: float  # (19)
    ks2: float
    rho_dot_delta_u: bool  # [readings]: the delta_u term of rho_dot
    contain_ratio: float  # containment (module docstring; 0: off)
    contain_fraction: float
    floor_m: float  # the position floor held under torque saturation (m; 0: off)
    floor_after_s: float  # after this long of it (s)


@njit
def evaluate_axes(t: float, e: np.ndarray, first_axis: int, st: EnvelopeState, par: EnvelopeParams) -> None:
    """(18), its derivative, and (22)-(25) for axes first_axis .. first_axis + len(e) - 1, into ``st``.

    (18)'s decay of axis i runs from st.rho_start[i] at st.t_start[i] (rho_0 at 0 unless a recovery restarted it)."""
    delta_u, delta_u_dot, rho_out, eps_out, r_out, lam_out = st.delta_u, st.delta_u_dot, st.rho, st.eps, st.r, st.lam
    rho0, t0, rho_inf, gamma, k1, k2 = st.rho_start, st.t_start, par.rho_inf, par.gamma, par.k1, par.k2
    beta_lo, beta_hi, clamp_fraction, violations = par.beta_lo, par.beta_hi, par.clamp_fraction, st.violations
    for j in range(e.shape[0]):
        i = first_axis + j
        ch = AXIS_CHANNEL[i]  # x, y, z <- thrust; phi, theta, psi <- own torque
        tau = t - t0[i]
        rho = rho_of(tau, delta_u[ch], rho0[i], rho_inf[i], gamma[i], k1[i], k2[i])
        if par.rho_dot_delta_u:
            rho_dot = rho_rate_of(tau, delta_u[ch], delta_u_dot[ch], rho0[i], rho_inf[i], gamma[i], k1[i], k2[i])
        else:  # the reading switched off: only the exponential decay of (18) in rho_dot
            rho_dot = rho_rate_of(tau, 0.0, 0.0, rho0[i], rho_inf[i], gamma[i], k1[i], k2[i])
        eps, r, lam, violated = transform(e[j], rho, rho_dot, beta_lo[i], beta_hi[i], clamp_fraction)
        rho_out[i] = rho
        eps_out[i] = eps
        r_out[i] = r
        lam_out[i] = lam
        if violated:
            violations[i] += 1


@njit
def advance_auxiliary(excess: np.ndarray, dt: float, st: EnvelopeState, par: EnvelopeParams) -> None:
    """(19) over one step for every channel, with excess = tau - sat(tau) held."""
    delta_u, delta_u_dot, cap, ks1, ks2 = st.delta_u, st.delta_u_dot, par.cap, par.ks1, par.ks2
    for c in range(delta_u.shape[0]):
        delta_u[c] = delta_u_step(delta_u[c], excess[c], ks1, ks2, cap[c], dt)
        delta_u_dot[c] = delta_u_rate(delta_u[c], excess[c], ks1, ks2, cap[c])


@njit
def restart_decay(t: float, i: int, rho_want: float, st: EnvelopeState, par: EnvelopeParams,
                  keep_decay: bool = True) -> float:
    """The reopen law (module docstring): restart (18)'s decay of axis i at t so that rho is at least ``rho_want``
    there. The new R_i is rho_want less the delta_u term, never below rho_inf, and with ``keep_decay`` never below
    the decaying part it replaces (a reopen never narrows the envelope); returns it. The next evaluation uses it."""
    k1, k2, rho_inf = par.k1[i], par.k2[i], par.rho_inf[i]
    start = max(rho_want - k1 * (math.exp(k2 * st.delta_u[AXIS_CHANNEL[i]]) - 1.0), rho_inf)
    if keep_decay:
        start = max(start, rho_of(t - st.t_start[i], 0.0, st.rho_start[i], rho_inf, par.gamma[i], k1, k2))
    st.rho_start[i] = start
    st.t_start[i] = t
    return start


@njit
def contain_axes(t: float, e: np.ndarray, first_axis: int, st: EnvelopeState, par: EnvelopeParams) -> None:
    """Containment (module docstring), after :func:`evaluate_axes` of the same axes and step: an axis whose |e|
    has reached contain_ratio of its rho restarts from |e| / contain_fraction, counted in ``contained``; the
    widened axes are evaluated again (a step already outside (20) stays counted in ``violations``). With the
    containment or the torque floor on, the step is also counted against (18) as printed (rho_0 at t = 0, never
    restarted, this step's delta_u) in ``unwidened``: what the widenings hid."""
    ratio = par.contain_ratio
    if not (ratio > 0.0 or par.floor_m > 0.0):
        return
    for j in range(e.shape[0]):
        i = first_axis + j
        rho = rho_of(t, st.delta_u[AXIS_CHANNEL[i]], par.rho0[i], par.rho_inf[i], par.gamma[i], par.k1[i], par.k2[i])
        if not (-par.beta_lo[i] * rho < e[j] < par.beta_hi[i] * rho):
            st.unwidened[i] += 1
    if not ratio > 0.0:
        return
    again = False
    for j in range(e.shape[0]):
        i = first_axis + j
        a = abs(e[j])
        if a > ratio * st.rho[i] and math.isfinite(a):
            restart_decay(t, i, a / par.contain_fraction, st, par)
            st.contained[i] += 1
            again = True
    if again:
        violations = st.violations.copy()
        evaluate_axes(t, e, first_axis, st, par)
        st.violations[:] = violations  # (the step is counted once, against the envelope before it was widened)


@njit
def evaluate_contained(t: float, e: np.ndarray, first_axis: int, st: EnvelopeState, par: EnvelopeParams) -> None:
    """:func:`evaluate_axes`, then :func:`contain_axes`: the cascade's envelope step for a group of axes."""
    evaluate_axes(t, e, first_axis, st, par)
    contain_axes(t, e, first_axis, st, par)


@njit
def hold_position_floors(t: float, dt: float, torque_saturated: bool, st: EnvelopeState,
                         par: EnvelopeParams) -> None:
    """The position floor under torque saturation (module docstring), at the end of a step: ``torque_saturated``
    says roll or pitch torque was saturated this step; once that has lasted floor_after_s, each position axis whose
    rho is below floor_m restarts so that rho is floor_m (counted in ``floored``). rho itself is held there, (19)'s
    delta_u term included: as that term grows under the saturation, the decaying part R_i is lowered to match
    (``keep_decay`` off), so the floor is a floor on rho, not a margin added to (19)'s widening (a containment's
    wider envelope is never narrowed: rho is then above floor_m and nothing is restarted)."""
    if not par.floor_m > 0.0:
        return
    run = st.saturated_run_s[0] + dt if torque_saturated else 0.0
    st.saturated_run_s[0] = run
    if run >= par.floor_after_s:
        for i in range(3):
            if st.rho[i] < par.floor_m:
                restart_decay(t, i, par.floor_m, st, par, False)
                st.floored[i] += 1


_EVALUATE = FlatEntry(evaluate_axes)
_ADVANCE = FlatEntry(advance_auxiliary)
_CONTAIN = FlatEntry(contain_axes)
_HOLD = FlatEntry(hold_position_floors)


@dataclass
class Envelope:
    """The six APPF envelopes and the four saturation auxiliaries, with violation counts.

    Use: ``evaluate(t, e_p, 0)`` for the position axes, ``evaluate(t, e_a, 3)`` for the attitude axes, then,
    once the step's demands are known, ``advance(excess, dt)`` with excess = tau - sat(tau) per channel
    [f, phi, theta, psi]. Results of the last evaluation are in ``rho``, ``eps``, ``r``, ``lam`` (6 each).
    """

    cfg: EnvelopeConfig
    rho_dot_delta_u: bool = True  # [readings] rho_dot_delta_u
    delta_u: np.ndarray = field(default_factory=lambda: np.zeros(4))
    delta_u_dot: np.ndarray = field(default_factory=lambda: np.zeros(4))
    rho: np.ndarray = field(default_factory=lambda: np.zeros(6))
    eps: np.ndarray = field(default_factory=lambda: np.zeros(6))
    r: np.ndarray = field(default_factory=lambda: np.zeros(6))
    lam: np.ndarray = field(default_factory=lambda: np.zeros(6))
    violations: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=np.int64))
    rho_start: np.ndarray = field(default_factory=lambda: np.zeros(6))
    t_start: np.ndarray = field(default_factory=lambda: np.zeros(6))
    recoveries: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=np.int64))  # reopen() per axis
    contained: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=np.int64))  # contain_axes per axis
    floored: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=np.int64))  # hold_position_floors
    saturated_run_s: np.ndarray = field(default_factory=lambda: np.zeros(1))
    unwidened: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=np.int64))

    def __post_init__(self):
        c = self.cfg
        self.params = EnvelopeParams(rho0=floats(c.rho0), rho_inf=floats(c.rho_inf), gamma=floats(c.gamma_1_s),
                                     k1=floats(c.k1), k2=floats(c.k2), beta_lo=floats(c.beta_lower),
                                     beta_hi=floats(c.beta_upper), cap=floats(c.excess_cap),
                                     clamp_fraction=float(c.clamp_fraction), ks1=float(c.ks1), ks2=float(c.ks2),
                                     rho_dot_delta_u=bool(self.rho_dot_delta_u), contain_ratio=float(c.contain_ratio),
                                     contain_fraction=float(c.contain_fraction), floor_m=float(c.saturated_floor_m),
                                     floor_after_s=float(c.saturated_floor_after_s))
        carve([(self, n) for n in ("delta_u", "delta_u_dot", "rho", "eps", "r", "lam", "rho_start", "t_start",
                                   "saturated_run_s")])
        carve([(self, n) for n in ("violations", "recoveries", "contained", "floored", "unwidened")], np.int64)
        self.state = EnvelopeState(delta_u=self.delta_u, delta_u_dot=self.delta_u_dot, rho=self.rho, eps=self.eps,
                                   r=self.r, lam=self.lam, violations=self.violations, rho_start=self.rho_start,
                                   t_start=self.t_start, contained=self.contained, floored=self.floored,
                                   saturated_run_s=self.saturated_run_s, unwidened=self.unwidened)
        self._bind()
        self.reset()

    def _bind(self) -> None:
        self._evaluate = _EVALUATE.bind(st=self.state, par=self.params)
        self._advance = _ADVANCE.bind(st=self.state, par=self.params)
        self._contain = _CONTAIN.bind(st=self.state, par=self.params)
        self._hold = _HOLD.bind(st=self.state, par=self.params)

    def set_floors(self, rho_inf_pos_m) -> None:
        """The position floors rho_inf (x, y, z, m) replaced, the attitude floors and the state kept (OURS:
        [tuning] auto). Each must be finite, > 0 and below its rho0 ((18) needs rho0 > rho_inf)."""
        new = [float(v) for v in rho_inf_pos_m]
        p = self.params
        if len(new) != 3 or not all(math.isfinite(v) and 0.0 < v < r0 for v, r0 in zip(new, p.rho0[:3])):
            raise ValueError(f"position floors must be 3 finite values in (0, rho0), got {rho_inf_pos_m}")
        self.params = p._replace(rho_inf=tuple(new) + tuple(p.rho_inf[3:]))
        self._bind()

    def reset(self) -> None:
        for a in self.state:
            a[:] = 0
        self.rho_start[:] = self.params.rho0
        self.recoveries[:] = 0

    def reopen(self, axis: int, t_s: float, rho_m: float) -> float:
        """Envelope recovery (OURS): restart (18)'s decay of ``axis`` at ``t_s`` so that rho is at least ``rho_m``
        there (units of the axis), then let it decay again at the same gamma towards rho_inf.

        The new R_i is ``rho_m`` less the delta_u term, never below the decaying part it replaces (a reopen never
        narrows the envelope) nor below rho_inf. Counted in ``recoveries``; returns the new R_i. The next
        ``evaluate`` uses it."""
        if not (0 <= axis < 6 and math.isfinite(t_s) and math.isfinite(rho_m)):
            raise ValueError(f"reopen needs an axis 0..5 and a finite time and rho, got {axis}, {t_s}, {rho_m}")
        start = restart_decay(float(t_s), int(axis), float(rho_m), self.state, self.params)
        self.recoveries[axis] += 1
        return start

    def evaluate(self, t_s: float, e: np.ndarray, first_axis: int) -> None:
        bound = self._evaluate
        bound.call(t_s, np.asarray(e, dtype=float), first_axis, *bound.args)

    def advance(self, excess: np.ndarray, dt_s: float) -> None:
        bound = self._advance
        bound.call(np.asarray(excess, dtype=float), dt_s, *bound.args)

    def contain(self, t_s: float, e: np.ndarray, first_axis: int) -> None:
        """:func:`contain_axes` (after ``evaluate`` of the same axes and step)."""
        bound = self._contain
        bound.call(t_s, np.asarray(e, dtype=float), first_axis, *bound.args)

    def hold_floors(self, t_s: float, dt_s: float, torque_saturated: bool) -> None:
        """:func:`hold_position_floors` (after ``advance``)."""
        bound = self._hold
        bound.call(t_s, dt_s, bool(torque_saturated), *bound.args)
