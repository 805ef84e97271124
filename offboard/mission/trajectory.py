"""Trajectory maths of a mission: the pieces a plan is made of, each a smooth function of time, no I/O.

A plan (``plan.py``) is a chain of pieces on the reference clock. Each piece maps its local time tau (s, from its
start) to position, velocity and acceleration (paper frame, m, m/s, m/s^2), two ways:

* ``sample(tau, out)`` writes one point into the controller's reference buffer: the 1 kHz control loop calls it,
  so it does plain float arithmetic and writes in place (no array is allocated);
* ``states(tau)`` evaluates a whole array of times at once: validation (``limits.py``) and duration fitting use
  it, where NumPy's vector speed matters and allocation does not.

The pieces:

* :class:`Hold`: stand still.
* :class:`Poly`: a quintic per axis between two states (p, v, a), the minimum-jerk trajectory of Flash & Hogan
  (1985), "The coordination of arm movements", J. Neurosci. 5(7): for given end states the quintic minimises the
  integral of squared jerk; from rest to rest its peak speed is 15/8 D/T and peak acceleration 10/sqrt(3) D/T^2.
  With a non-rest start it is the same optimum with the initial velocity and acceleration as boundary values.
* :class:`Curve`: a closed curve (circle, lemniscate of Gerono) travelled at a parameter rate that ramps up from
  zero and back down to zero, so it is entered and left at rest with zero acceleration.
* :class:`Paper`: the paper's reference (64), shifted by the mission origin.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..model.scenario import reference as paper_reference

__all__ = ["Hold", "Poly", "Curve", "Paper", "CircleShape", "GeronoShape", "SpeedRamp", "quintic_coefficients",
           "fit_quintic", "brake", "move", "MotionLimits", "PAPER_START", "Shifted"]

REST_EPS = 1e-9  # |v|, |a| below this count as at rest (m/s, m/s^2)
MIN_JERK_PEAK_SPEED = 15.0 / 8.0  # rest-to-rest quintic: peak |v| = 15/8 D / T (Flash & Hogan 1985)
MIN_JERK_PEAK_ACCEL = 10.0 / math.sqrt(3.0)  # rest-to-rest quintic: peak |a| = 10/sqrt(3) D / T^2
FIT_SAMPLES = 129  # points per candidate duration when fitting a non-rest quintic to the limits
ZERO3 = (0.0, 0.0, 0.0)
FIT_MARGIN = 0.995  # non-rest fits aim just under the limits: sampled peaks can miss the true peak slightly


# ---------------------------------------------------------------------------------------------------- pieces

class Hold:
    """Stand still at ``position_m`` (v = a = 0)."""

    __slots__ = ("t0", "t1", "index", "x", "y", "z")

    def __init__(self, t0: float, t1: float, index: int, position_m):
        self.t0, self.t1, self.index = t0, t1, index
        self.x, self.y, self.z = (float(c) for c in position_m)

    def sample(self, tau: float, out):
        p, v, a = out.position_m, out.velocity_m_s, out.acceleration_m_s2
        p[0], p[1], p[2] = self.x, self.y, self.z
        v[0] = v[1] = v[2] = a[0] = a[1] = a[2] = 0.0
        return out

    def states(self, tau: np.ndarray):
        n = len(tau)
        return np.tile((self.x, self.y, self.z), (n, 1)), np.zeros((n, 3)), np.zeros((n, 3))


class Poly:
    """A polynomial of degree <= 5 per axis in tau: ``coeffs[axis, k]`` multiplies tau^k."""

    __slots__ = ("t0", "t1", "index", "coeffs", "_p", "_v", "_a")

    def __init__(self, t0: float, t1: float, index: int, coeffs: np.ndarray):
        self.t0, self.t1, self.index = t0, t1, index
        self.coeffs = np.asarray(coeffs, dtype=float).reshape(3, 6)
        c = self.coeffs.tolist()  # Python floats: the scalar path below is faster on them than on NumPy scalars
        self._p = tuple(tuple(row) for row in c)
        self._v = tuple((r[1], 2 * r[2], 3 * r[3], 4 * r[4], 5 * r[5]) for r in c)
        self._a = tuple((2 * r[2], 6 * r[3], 12 * r[4], 20 * r[5]) for r in c)

    def sample(self, tau: float, out):
        p, v, a = out.position_m, out.velocity_m_s, out.acceleration_m_s2
        for i in range(3):  # Horner, one axis at a time
            c0, c1, c2, c3, c4, c5 = self._p[i]
            p[i] = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
            d0, d1, d2, d3, d4 = self._v[i]
            v[i] = d0 + tau * (d1 + tau * (d2 + tau * (d3 + tau * d4)))
            e0, e1, e2, e3 = self._a[i]
            a[i] = e0 + tau * (e1 + tau * (e2 + tau * e3))
        return out

    def states(self, tau: np.ndarray):
        return _poly_states(self.coeffs, np.asarray(tau, dtype=float))


def _poly_states(coeffs: np.ndarray, tau: np.ndarray):
    """(p, v, a), each (len(tau), 3), of per-axis polynomials ``coeffs`` (3, 6)."""
    powers = tau[:, None] ** np.arange(6)  # (n, 6): 1, t, ..., t^5
    k = np.arange(6)
    d1 = coeffs[:, 1:] * k[1:]  # derivative coefficients
    d2 = coeffs[:, 2:] * (k[2:] * (k[2:] - 1))
    return powers @ coeffs.T, powers[:, :5] @ d1.T, powers[:, :4] @ d2.T


class CircleShape:
    """A horizontal circle: centre + r (cos s, sin s, 0); s is the angle (rad)."""

    def __init__(self, centre_m, radius_m: float):
        self.cx, self.cy, self.cz = (float(c) for c in centre_m)
        self.r = float(radius_m)
        self.d1_max = self.r  # max |dC/ds|
        self.d2_max = self.r  # max |d2C/ds2|

    def point(self, s: float):
        """(x, y, z), dC/ds (x, y), d2C/ds2 (x, y) at s (z is flat)."""
        c, n = math.cos(s), math.sin(s)
        r = self.r
        return self.cx + r * c, self.cy + r * n, self.cz, -r * n, r * c, -r * c, -r * n

    def points(self, s: np.ndarray):
        c, n = np.cos(s), np.sin(s)
        r = self.r
        return self.cx + r * c, self.cy + r * n, -r * n, r * c, -r * c, -r * n


class GeronoShape:
    """A figure-eight: centre + (a sin s, b sin 2s, 0), a scaled lemniscate of Gerono.

    The lemniscate of Gerono is x = cos t, y = sin t cos t (x^4 = x^2 - y^2); with t = s + pi/2 and the axes scaled
    it reads (a sin s, b sin 2s) up to reflection, and b = a/2 is Gerono's own proportion. s = 0 is the crossing at
    the centre. The paper's (64) traces the same curve with a = 8 m, b = 4 m and s = 0.3 t (phase-shifted).
    """

    def __init__(self, centre_m, half_length_m: float, half_width_m: float):
        self.cx, self.cy, self.cz = (float(c) for c in centre_m)
        self.a, self.b = float(half_length_m), float(half_width_m)
        s = np.linspace(0.0, 2.0 * math.pi, 4097)
        _, _, dx, dy, ddx, ddy = self.points(s)
        self.d1_max = float(np.max(np.hypot(dx, dy)))  # sqrt(a^2 + 4 b^2), at the crossing
        self.d2_max = float(np.max(np.hypot(ddx, ddy)))

    def point(self, s: float):
        n1, c1 = math.sin(s), math.cos(s)
        n2, c2 = math.sin(2.0 * s), math.cos(2.0 * s)
        a, b = self.a, self.b
        return self.cx + a * n1, self.cy + b * n2, self.cz, a * c1, 2.0 * b * c2, -a * n1, -4.0 * b * n2

    def points(self, s: np.ndarray):
        a, b = self.a, self.b
        return (self.cx + a * np.sin(s), self.cy + b * np.sin(2 * s), a * np.cos(s), 2 * b * np.cos(2 * s),
                -a * np.sin(s), -4 * b * np.sin(2 * s))


class SpeedRamp:
    """The curve parameter s(tau): from rest up to the rate w (rad/s, signed), cruise, and back down to rest.

    The rate follows a smoothstep over each ramp of ``ramp_s``: ds/dt = w (3u^2 - 2u^3), u = tau / ramp_s, so
    d2s/dt2 = 6 w u (1 - u) / ramp_s is zero at both ends of the ramp: position, velocity and acceleration of the
    curve are continuous at entry and exit (the jerk is bounded, 6 |w| / ramp_s^2 in s). Each ramp covers
    w ramp_s / 2 of parameter; the cruise covers the rest of ``span`` (rad, signed like w).
    """

    def __init__(self, s0: float, w: float, ramp_s: float, span: float):
        self.s0, self.w, self.ramp = s0, w, ramp_s
        self.cruise = span / w - ramp_s  # >= 0 (checked by the mission)
        self.duration_s = 2.0 * ramp_s + self.cruise

    def at(self, tau: float):
        """(s, ds/dt, d2s/dt2) at tau."""
        w, tr = self.w, self.ramp
        if tau < tr:
            u = tau / tr
            s = self.s0 + w * tr * u ** 3 * (1.0 - 0.5 * u)
            return s, w * u * u * (3.0 - 2.0 * u), 6.0 * w * u * (1.0 - u) / tr
        tc = tau - tr
        if tc < self.cruise:
            return self.s0 + w * (0.5 * tr + tc), w, 0.0
        u = min((tc - self.cruise) / tr, 1.0)
        s = self.s0 + w * (0.5 * tr + self.cruise + tr * u * (1.0 - u * u + 0.5 * u ** 3))
        return s, w * (1.0 - u * u * (3.0 - 2.0 * u)), -6.0 * w * u * (1.0 - u) / tr

    def many(self, tau: np.ndarray):
        w, tr = self.w, self.ramp
        u_in = np.clip(tau / tr, 0.0, 1.0)
        u_out = np.clip((tau - tr - self.cruise) / tr, 0.0, 1.0)
        tc = np.clip(tau - tr, 0.0, self.cruise)
        s = self.s0 + w * (tr * u_in ** 3 * (1 - 0.5 * u_in) + tc + tr * u_out * (1 - u_out ** 2 + 0.5 * u_out ** 3))
        ds = w * (u_in ** 2 * (3 - 2 * u_in) - u_out ** 2 * (3 - 2 * u_out))
        dds = 6 * w * (u_in * (1 - u_in) - u_out * (1 - u_out)) / tr
        return s, ds, dds


class Curve:
    """A shape travelled by a :class:`SpeedRamp`: v = C'(s) s', a = C''(s) s'^2 + C'(s) s''."""

    __slots__ = ("t0", "t1", "index", "shape", "ramp")

    def __init__(self, t0: float, index: int, shape, ramp: SpeedRamp):
        self.t0, self.t1, self.index = t0, t0 + ramp.duration_s, index
        self.shape, self.ramp = shape, ramp

    def sample(self, tau: float, out):
        s, ds, dds = self.ramp.at(tau)
        x, y, z, dx, dy, ddx, ddy = self.shape.point(s)
        p, v, a = out.position_m, out.velocity_m_s, out.acceleration_m_s2
        p[0], p[1], p[2] = x, y, z
        v[0], v[1], v[2] = dx * ds, dy * ds, 0.0
        ds2 = ds * ds
        a[0], a[1], a[2] = ddx * ds2 + dx * dds, ddy * ds2 + dy * dds, 0.0
        return out

    def states(self, tau: np.ndarray):
        s, ds, dds = self.ramp.many(np.asarray(tau, dtype=float))
        x, y, dx, dy, ddx, ddy = self.shape.points(s)
        z = np.full_like(x, self.shape.cz)
        zero = np.zeros_like(x)
        return (np.column_stack((x, y, z)), np.column_stack((dx * ds, dy * ds, zero)),
                np.column_stack((ddx * ds ** 2 + dx * dds, ddy * ds ** 2 + dy * dds, zero)))


class Shifted:
    """Another piece flown later (a re-join after a loss of offboard, ``plan.rejoin_plan``): it runs from ``t0`` to
    the inner piece's end + ``shift_s``, and at tau gives what the inner piece gives at tau + ``skip_s`` (``skip_s``
    > 0 only for the piece the re-join joins in the middle of)."""

    __slots__ = ("t0", "t1", "index", "inner", "skip_s")

    def __init__(self, inner, shift_s: float, t0: float):
        self.inner, self.index = inner, inner.index
        self.t0, self.t1 = t0, inner.t1 + shift_s
        self.skip_s = t0 - (inner.t0 + shift_s)

    def sample(self, tau: float, out):
        return self.inner.sample(tau + self.skip_s, out)

    def states(self, tau: np.ndarray):
        return self.inner.states(np.asarray(tau, dtype=float) + self.skip_s)


# (64) at t = 0: where a lead-in must arrive to join the paper's reference without a step
PAPER_START = ((8.0, 0.0, 0.0), (0.0, 2.4, 0.5), (-0.72, 0.0, 0.0))


class Paper:
    """The paper's reference (64) from ``offboard.model.scenario``, plus the mission origin.

    With a zero origin and tau = t (the built-in ``paper`` mission) it writes exactly what ``PaperReference``
    writes: the offset is skipped, not added as zeros, so the values are the same bits.
    """

    __slots__ = ("t0", "t1", "index", "offset", "_shift")

    def __init__(self, t0: float, t1: float, index: int, origin_m):
        self.t0, self.t1, self.index = t0, t1, index
        self.offset = tuple(float(c) for c in origin_m)
        self._shift = any(c != 0.0 for c in self.offset)

    def sample(self, tau: float, out):
        paper_reference(tau, 0.0, out)  # the yaw it writes is overwritten by the plan's
        if self._shift:
            p = out.position_m
            p[0] += self.offset[0]
            p[1] += self.offset[1]
            p[2] += self.offset[2]
        return out

    def states(self, tau: np.ndarray):
        t = np.asarray(tau, dtype=float)
        c3, s3, c6, s6 = np.cos(0.3 * t), np.sin(0.3 * t), np.cos(0.6 * t), np.sin(0.6 * t)
        p = np.column_stack((8.0 * c3, 4.0 * s6, 0.5 * t)) + self.offset
        v = np.column_stack((-2.4 * s3, 2.4 * c6, np.full_like(t, 0.5)))
        a = np.column_stack((-0.72 * c3, -1.44 * s6, np.zeros_like(t)))
        return p, v, a


# --------------------------------------------------------------------------------------- quintic and its timing

def quintic_coefficients(T: float, p0, v0, a0, p1, v1, a1) -> np.ndarray:
    """(3, 6) coefficients of the quintic per axis with the given states at tau = 0 and tau = T (T > 0)."""
    p0, v0, a0, p1, v1, a1 = (np.asarray(x, dtype=float) for x in (p0, v0, a0, p1, v1, a1))
    h = p1 - p0 - v0 * T - 0.5 * a0 * T * T  # what the cubic part must still cover
    dv = v1 - v0 - a0 * T
    da = a1 - a0
    c3 = (10.0 * h - 4.0 * dv * T + 0.5 * da * T * T) / T ** 3
    c4 = (-15.0 * h + 7.0 * dv * T - da * T * T) / T ** 4
    c5 = (6.0 * h - 3.0 * dv * T + 0.5 * da * T * T) / T ** 5
    return np.column_stack((p0, v0, 0.5 * a0, c3, c4, c5))


def _peaks(coeffs: np.ndarray, T: float) -> tuple[float, float]:
    _, v, a = _poly_states(coeffs, np.linspace(0.0, T, FIT_SAMPLES))
    return float(np.max(np.linalg.norm(v, axis=1))), float(np.max(np.linalg.norm(a, axis=1)))


def _fit(make, v_lim: float, a_lim: float, max_T: float = 300.0):
    """The shortest T (s) up to ``max_T`` whose quintic ``make(T)`` keeps |v| <= v_lim, |a| <= a_lim (sampled):
    (T, coeffs), or None if none does.

    Candidates grow geometrically from 50 ms, then bisection refines the first that fits."""
    T_prev = 0.0
    for T in 0.05 * 1.12 ** np.arange(200):
        T = min(float(T), max_T)
        vp, ap = _peaks(make(T), T)
        if max(vp / v_lim, ap / a_lim) <= 1.0:
            lo, hi = T_prev, T
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                vp, ap = _peaks(make(mid), mid)
                lo, hi = (lo, mid) if max(vp / v_lim, ap / a_lim) <= 1.0 else (mid, hi)
            return hi, make(hi)
        if T >= max_T:
            return None
        T_prev = T
    return None  # pragma: no cover - the grid passes 300 s


def _closest(make, v_lim: float, a_lim: float) -> tuple[float, np.ndarray]:
    """When nothing fits (a start far beyond the limits): the shortest T within 1 % of the best, up to 300 s.
    Validation then reports what it asks."""
    grid = 0.05 * 1.12 ** np.arange(78)
    worst = np.array([max(vp / v_lim, ap / a_lim) for vp, ap in (_peaks(make(T), T) for T in grid)])
    T = float(grid[int(np.argmax(worst <= 1.01 * worst.min()))])
    return T, make(T)


def _limit(limit: float, *ends: float) -> float:
    """The limit a fit aims at: just under ``limit``, but never under what an end state already has."""
    return max(FIT_MARGIN * limit, max(ends) * (1.0 + 1e-9))


def _norm(x) -> float:
    return float(np.linalg.norm(np.asarray(x, dtype=float)))


class MotionLimits(NamedTuple):
    """The limits a fitted move keeps within (:func:`fit_quintic`, :func:`brake`, :func:`move`)."""

    max_speed_m_s: float
    max_accel_m_s2: float


def fit_quintic(p0, v0, a0, p1, v1, a1, limits: MotionLimits, max_T: float | None = None):
    """The quickest quintic from (p0, v0, a0) to (p1, v1, a1) within the speed and acceleration limits: (T, coeffs).

    From rest to rest the timing is exact (Flash & Hogan's peaks): T = max(15/8 D / v_max, sqrt(10/sqrt(3) D /
    a_max)). Otherwise it is searched. A limit below what an end state already has is raised to it (the end state
    cannot be changed). T = 0 if there is nothing to do. With ``max_T``: None if no quintic that short fits;
    without, the closest to fitting if none fits."""
    max_speed_m_s, max_accel_m_s2 = limits
    ends_at_rest = max(_norm(v0), _norm(a0), _norm(v1), _norm(a1)) < REST_EPS
    if ends_at_rest:
        d = _norm(np.subtract(p1, p0))
        if d < REST_EPS:
            return 0.0, quintic_coefficients(1.0, p0, v0, a0, p0, v0, a0)
        T = max(MIN_JERK_PEAK_SPEED * d / max_speed_m_s, math.sqrt(MIN_JERK_PEAK_ACCEL * d / max_accel_m_s2))
        return (T, quintic_coefficients(T, p0, v0, a0, p1, v1, a1)) if max_T is None or T <= max_T else None
    v_lim = _limit(max_speed_m_s, _norm(v0), _norm(v1))
    a_lim = _limit(max_accel_m_s2, _norm(a0), _norm(a1))

    def make(T):
        return quintic_coefficients(T, p0, v0, a0, p1, v1, a1)

    if max_T is not None:
        return _fit(make, v_lim, a_lim, max_T)
    return _fit(make, v_lim, a_lim) or _closest(make, v_lim, a_lim)


def brake(p0, v0, a0, limits: MotionLimits) -> tuple[float, np.ndarray]:
    """The quickest smooth stop from (p0, v0, a0): (T, coeffs); T = 0 if already at rest.

    Minimum jerk with the stopping point left free (Flash & Hogan's cost, free final position): the natural
    boundary condition makes the fifth-order coefficient vanish, so the stop is a quartic, and it ends at
    p0 + v0 T / 2 + a0 T^2 / 12 (solving v(T) = a(T) = 0)."""
    if max(_norm(v0), _norm(a0)) < REST_EPS:
        return 0.0, quintic_coefficients(1.0, p0, v0, a0, p0, v0, a0)
    p0, v0, a0 = (np.asarray(x, dtype=float) for x in (p0, v0, a0))
    zero = np.zeros(3)
    max_speed_m_s, max_accel_m_s2 = limits

    def make(T):
        return quintic_coefficients(T, p0, v0, a0, p0 + 0.5 * v0 * T + a0 * T * T / 12.0, zero, zero)

    v_lim, a_lim = _limit(max_speed_m_s, _norm(v0)), _limit(max_accel_m_s2, _norm(a0))
    return _fit(make, v_lim, a_lim) or _closest(make, v_lim, a_lim)


def move(p0, v0, a0, p1, v1, a1, limits: MotionLimits) -> list[tuple[float, np.ndarray]]:
    """From (p0, v0, a0) to (p1, v1, a1) within the limits, as one or two quintics [(T, coeffs), ...].

    From rest, one quintic. From a moving start, one quintic if one fits within the time that stopping first
    and then going would take; otherwise the stop, then the quintic from rest. Why: a minimum-jerk quintic
    stretched over a long move carries its start's velocity and acceleration along as terms in T and T^2, and
    swings far off the straight path (several metres on a 30 m goto); stopping first never does."""
    if max(_norm(v0), _norm(a0)) < REST_EPS:
        T, c = fit_quintic(p0, v0, a0, p1, v1, a1, limits)
        return [(T, c)] if T > 0 else []
    Tb, cb = brake(p0, v0, a0, limits)
    stop = _poly_states(cb, np.array([Tb]))[0][0]
    Tg, cg = fit_quintic(stop, ZERO3, ZERO3, p1, v1, a1, limits)
    direct = fit_quintic(p0, v0, a0, p1, v1, a1, limits, max_T=Tb + Tg)
    if direct is not None:
        return [direct]
    return [(Tb, cb)] + ([(Tg, cg)] if Tg > 0 else [])
