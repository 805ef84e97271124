"""Scalar helpers every kernel shares: the signed power of DESIGN 5, clamps, the saturation (4), angle wrapping."""

from __future__ import annotations

import math

from ..jit import njit

__all__ = ["sig", "clamp", "saturate", "wrap_angle"]

@njit
def sig(x: float, q: float) -> float:
    """sig^q(x) = |x|^q sign(x), the reading of every ``x^q`` of a signed quantity (DESIGN 5); sig^q(0) = 0.
    Finite for finite x (a^q is computed on min(a, 1e100) when q > 1)."""
    if x == 0.0:
        return 0.0
    a = abs(x)
    if q > 1.0 and a > 1e100:
        a = 1e100  # keep a^q finite; callers clamp far below this anyway
    v = a ** q
    return v if x > 0.0 else -v


@njit
def clamp(x: float, lo: float, hi: float) -> float:
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit
def saturate(value: float, limit: float) -> float:
    """Eq. (4): sat(tau) = tau_max sign(tau) if |tau| > tau_max, else tau (the controller's model of its limits)."""
    return clamp(value, -limit, limit)


@njit
def wrap_angle(a: float) -> float:
    """Wrap to [-pi, pi): a - 2 pi floor((a + pi) / (2 pi)); pi itself maps to -pi."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))
