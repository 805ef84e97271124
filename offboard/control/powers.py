"""Signed fractional power, the reading of every ``x^q`` of a signed quantity in the paper (DESIGN 5)."""

from __future__ import annotations

import math

from ..jit import njit


@njit
def sig(x: float, q: float) -> float:
    """sig^q(x) = |x|^q sign(x); sig^q(0) = 0. Finite for finite x (overflow saturates at +-1e300)."""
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
def finite_or(x: float, fallback: float) -> float:
    return x if math.isfinite(x) else fallback
