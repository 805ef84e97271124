"""Scalar helpers every kernel shares: the signed power of docs/design.md §5, clamps, the saturation (4), angle wrapping;
and the cascade's check that its inputs are finite."""

from __future__ import annotations

import math

from ..jit import njit

__all__ = ["sig", "sig_linear_zone", "clamp", "saturate", "wrap_angle", "finite_inputs"]

@njit
def sig(x: float, q: float) -> float:
    """sig^q(x) = |x|^q sign(x), the reading of every ``x^q`` of a signed quantity (docs/design.md §5); sig^q(0) = 0.
    Finite for finite x (a^q is computed on min(a, 1e100) when q > 1)."""
    if x == 0.0:
        return 0.0
    a = abs(x)
    if q > 1.0 and a > 1e100:
        a = 1e100  # keep a^q finite; callers clamp far below this anyway
    v = a ** q
    return v if x > 0.0 else -v


@njit
def sig_linear_zone(x: float, q: float, zone: float) -> float:
    """sig^q(x) with a linear zone: zone^(q-1) x for |x| < zone, sig^q(x) outside (continuous at |x| = zone).

    OURS for q < 1 (noise robustness): sig^q's gain q |x|^(q-1) is unbounded at 0, so at a finite sample rate,
    behind a lag, a measurement noise of any size drives the loop into chatter or a limit cycle. Inside the zone the
    term is linear with the gain zone^(q-1) it has at the zone's edge; outside it is the paper's. The device is the
    standard one for singular fractional powers: Yu, Yu, Shirinzadeh and Man, "Continuous finite-time control for
    robotic manipulators with terminal sliding mode", Automatica 41(11), 2005 (a linear piece near zero); its price
    is that convergence inside the zone is exponential, not finite- or fixed-time. ``zone = 0``: sig^q itself."""
    if zone > 0.0:
        if abs(x) < zone:
            return x * math.exp((q - 1.0) * math.log(zone))
    return sig(x, q)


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


@njit
def finite_inputs(pos, vel, eul, rate, p_d, v_d, psi_d: float) -> bool:
    """Whether a cascade step's measurement and reference are all finite (the 3-vectors and the yaw reference)."""
    finite = math.isfinite(psi_d)
    for i in range(3):
        finite = finite and math.isfinite(pos[i]) and math.isfinite(vel[i]) and math.isfinite(eul[i]) \
            and math.isfinite(rate[i]) and math.isfinite(p_d[i]) and math.isfinite(v_d[i])
    return finite
