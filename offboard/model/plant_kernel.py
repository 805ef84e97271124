"""The plant's whole step in one compiled kernel (issue 11): the box saturation (4), the optional first-order motor
lag, the disturbance (65) at the RK4 stage times, RK4 over (1) and the ground contact, with no allocation (the
caller passes the new state vector and a scratch array).

It performs the same floating-point operations in the same order as the step of :class:`~.plant.QuadrotorPlant`
built from the separate pieces (``saturate_inputs``, ``_lagged``, the disturbance's Python ``__call__``,
``dynamics.rk4_step``, the ground check), so it gives the same bits; ``tests/test_plant_kernel.py`` checks that step for
step. numba's ``math.sin`` / ``math.cos`` call the same libm as CPython's (no SVML), which the tests check too.

Disturbance modes (``DIST_*``): none; the paper's (65) on a scenario clock, computed in the kernel from
(start_s, jump_s, scale, jump_scale); or three vectors computed by the caller (any other disturbance).
The rotor airframes (``rotors.py``) keep the general path of the plant.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import njit
from .dynamics import (C_DT, C_G, C_LAG_KEEP, C_MASS, C_THRUST_MAX, C_TORQUE_MAX, TORQUE_INPUTS, U_F, U_OMEGA_BAR,
                       U_TAU, W_INPUT, rk4_step, rotor_speed_residual)

__all__ = ["DIST_NONE", "DIST_PAPER", "DIST_GIVEN", "fused_step", "paper_disturbance_into"]

DIST_NONE = 0  # d = 0
DIST_PAPER = 1  # (65) of (t - start_s), scaled as PaperDisturbance does
DIST_GIVEN = 2  # the caller's three vectors (d0, dm, d1)


@njit
def paper_disturbance_into(t: float, jump_s: float, scale: float, jump_scale: float, out: np.ndarray) -> None:
    """Eq. (65) at scenario time ``t`` (s) into ``out`` (6): [d_v (m/s^2), d_omega (rad/s^2)], times
    ``scale * jump_scale`` after the jump (PaperDisturbance); the operations of ``scenario.disturbance``."""
    if t < jump_s:
        s2, c2 = math.sin(0.2 * t), math.cos(0.2 * t)
        out[0] = 1.2 * s2 * c2
        out[1] = 1.6 * math.cos(0.1 * t) * math.sin(0.3 * t)
        out[2] = 1.3 * math.sin(0.4 * t) * c2
        out[3] = 0.3 * s2 * c2
        out[4] = 0.2 * c2 * math.sin(0.1 * t)
        out[5] = 0.5 * s2 * math.cos(0.3 * t)
    else:
        s4, c4 = math.sin(0.4 * t), math.cos(0.4 * t)
        c2 = math.cos(0.2 * t)
        out[0] = 6.0 * s4 * c4
        out[1] = 6.0 * c2 * s4
        out[2] = 6.0 * s4 * c4
        out[3] = 2.0 * s4 * c4
        out[4] = 2.0 * c2 * s4
        out[5] = 2.0 * s4 * math.cos(0.3 * t)
    k = scale * (jump_scale if t >= jump_s else 1.0)
    if k != 1.0:  # 1 leaves (65) bit for bit
        for i in range(6):
            out[i] *= k


@njit
def _disturbances(mode: int, t0: float, dt: float, dist: np.ndarray, given: np.ndarray, d: np.ndarray) -> None:
    """d[0], d[1], d[2] = the disturbance at t0, t0 + dt/2, t0 + dt (plant clock, s). ``dist`` = [start_s,
    jump_s, scale, jump_scale] (DIST_PAPER); ``given`` (3 x 6) the caller's vectors (DIST_GIVEN)."""
    if mode == DIST_PAPER:
        start = dist[0]
        paper_disturbance_into(t0 - start, dist[1], dist[2], dist[3], d[0])
        paper_disturbance_into((t0 + 0.5 * dt) - start, dist[1], dist[2], dist[3], d[1])
        paper_disturbance_into((t0 + dt) - start, dist[1], dist[2], dist[3], d[2])
    elif mode == DIST_GIVEN:
        d[:, :] = given
    else:
        d[:, :] = 0.0


@njit
def fused_step(x: np.ndarray, thrust_N: float, tau0: float, tau1: float, tau2: float, t0: float, dist_mode: int,
               dist: np.ndarray, given: np.ndarray, actuator: np.ndarray, lag_started: bool, ground: bool,
               consts: np.ndarray, mixer_inverse: np.ndarray, applied: np.ndarray, d: np.ndarray, work: np.ndarray,
               out: np.ndarray) -> None:
    """One plant step of (1)-(4) (see the module docstring) at plant time ``t0`` (s); writes the new state into
    ``out`` (12, not ``x``). The plant's numbers are ``consts`` (:func:`.dynamics.plant_constants`). Writes the
    inputs that acted into ``applied`` = [tau_f (N), tau (3, N m)], the stage disturbances into ``d`` (3 x 6), and advances the
    lag state ``actuator`` (4) when the lag's kept share > 0 (``lag_started`` False: it starts at this input).
    ``work`` (6 x 12) is :func:`.dynamics.rk4_step`'s scratch: the RK4 stages, the stage state and the inputs.
    (Nothing is allocated or returned: a returned array costs its boxing, about a microsecond a step.)"""
    mass, g, thrust_max = consts[C_MASS], consts[C_G], consts[C_THRUST_MAX]
    lag_keep, dt = consts[C_LAG_KEEP], consts[C_DT]
    torque_max = consts[C_TORQUE_MAX]
    # (4): non-finite demands become 0, then the box
    f = thrust_N if math.isfinite(thrust_N) else 0.0
    lo = -thrust_max
    if lo > f:  # (Python's max(f, lo), min(f, hi): the same zero signs)
        f = lo
    if thrust_max < f:
        f = thrust_max
    u = work[W_INPUT]
    tq = u[U_TAU]
    tq[0], tq[1], tq[2] = tau0, tau1, tau2
    for i in range(3):
        v = tq[i] if math.isfinite(tq[i]) else 0.0
        m = torque_max[i]
        if v < -m:
            v = -m
        elif v > m:
            v = m
        tq[i] = v
    if lag_keep > 0.0:  # the first-order lag, exact for the input held over the step (OURS)
        if not lag_started:
            actuator[0] = f
            actuator[1:4] = tq
        else:
            k = lag_keep
            actuator[0] = k * actuator[0] + (1.0 - k) * f
            for i in range(3):
                actuator[1 + i] = k * actuator[1 + i] + (1.0 - k) * tq[i]
        f = actuator[0]
        tq[:] = actuator[1:4]
    _disturbances(dist_mode, t0, dt, dist, given, d)
    u[U_F] = f
    u[U_OMEGA_BAR] = rotor_speed_residual(f, tq, mixer_inverse)
    rk4_step(TORQUE_INPUTS, x, d, dt, consts, work, out)  # the inputs held (zero-order hold), d at the stage times
    if ground and out[2] <= 0.0:
        out[2] = 0.0
        if out[5] < 0.0:
            out[5] = 0.0
        if f * math.cos(out[6]) * math.cos(out[7]) <= mass * g:  # resting on the ground: no sliding, no tipping
            out[3] = 0.0
            out[4] = 0.0
            out[9] = 0.0
            out[10] = 0.0
            out[11] = 0.0
    applied[0] = f
    applied[1:4] = tq
