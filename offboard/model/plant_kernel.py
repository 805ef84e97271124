"""The plant's whole step in one compiled kernel (issue 11): the box saturation (4), the optional first-order motor
lag, the disturbance (65) at the RK4 stage times, RK4 over (1) and the ground contact, with no allocation (the
caller passes the new state vector and a scratch array).

It performs the same floating-point operations in the same order as the step of :class:`~.plant.QuadrotorPlant`
built from the separate pieces (``saturate_inputs``, ``_lagged``, the disturbance's Python ``__call__``,
``_rk4_step``, the ground check), so it gives the same bits; ``tests/test_plant_kernel.py`` checks that step for
step. numba's ``math.sin`` / ``math.cos`` call the same libm as CPython's (no SVML), which the tests check too.

Disturbance modes (``DIST_*``): none; the paper's (65) on a scenario clock, computed in the kernel from
(start_s, jump_s, scale, jump_scale); or three vectors computed by the caller (any other disturbance).
The rotor airframes (``rotors.py``) keep the general path of the plant.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import njit
from .plant import plant_derivative, rotor_speed_residual

__all__ = ["DIST_NONE", "DIST_PAPER", "DIST_GIVEN", "fused_step", "kernel_constants", "paper_disturbance_into"]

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


# the layout of ``fused_step``'s ``consts`` (see :func:`kernel_constants`)
C_MASS, C_G, C_JR, C_THRUST_MAX, C_LAG_KEEP, C_DT = 0, 1, 2, 3, 4, 5
C_J, C_KP, C_KA, C_TORQUE_MAX = slice(6, 9), slice(9, 12), slice(12, 15), slice(15, 18)


def kernel_constants(params, dt_s: float, lag_keep: float) -> np.ndarray:
    """The plant's numbers in one array for :func:`fused_step` (one argument to unbox, not ten): mass (kg), g
    (m/s^2), J_r (kg m^2), tau_f,max (N), the lag's kept share, dt (s), J (3, kg m^2), K_p (3), K_a (3),
    tau_max (3, N m)."""
    c = np.empty(18)
    c[C_MASS], c[C_G], c[C_JR] = params.mass_kg, params.gravity_m_s2, params.rotor_inertia_kg_m2
    c[C_THRUST_MAX], c[C_LAG_KEEP], c[C_DT] = params.thrust_max_N, lag_keep, dt_s
    c[C_J], c[C_KP], c[C_KA] = params.inertia_kg_m2, params.drag_position, params.drag_attitude
    c[C_TORQUE_MAX] = params.torque_max_N_m
    return c


@njit
def fused_step(x: np.ndarray, thrust_N: float, tau0: float, tau1: float, tau2: float, t0: float, dist_mode: int,
               dist: np.ndarray, given: np.ndarray, actuator: np.ndarray, lag_started: bool, ground: bool,
               consts: np.ndarray, mixer_inverse: np.ndarray, applied: np.ndarray, d: np.ndarray, work: np.ndarray,
               out: np.ndarray) -> None:
    """One plant step of (1)-(4) (see the module docstring) at plant time ``t0`` (s); writes the new state into
    ``out`` (12, not ``x``). The plant's numbers are ``consts`` (:func:`kernel_constants`). Writes the inputs that
    acted into ``applied`` = [tau_f (N), tau (3, N m)], the stage disturbances into ``d`` (3 x 6), and advances the
    lag state ``actuator`` (4) when the lag's kept share > 0 (``lag_started`` False: it starts at this input).
    ``work`` (6 x 12) is scratch: the RK4 stages, the stage state and the inputs. (Nothing is allocated or returned:
    a returned array costs its boxing, about a microsecond a step.)"""
    mass, g, Jr, thrust_max = consts[0], consts[1], consts[2], consts[3]
    lag_keep, dt = consts[4], consts[5]
    J, Kp, Ka, torque_max = consts[6:9], consts[9:12], consts[12:15], consts[15:18]
    # (4): non-finite demands become 0, then the box
    f = thrust_N if math.isfinite(thrust_N) else 0.0
    lo = -thrust_max
    if lo > f:  # (Python's max(f, lo), min(f, hi): the same zero signs)
        f = lo
    if thrust_max < f:
        f = thrust_max
    tq = work[5, 0:3]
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
    omega_bar = rotor_speed_residual(f, tq, mixer_inverse)
    # RK4 with the inputs held (zero-order hold), the disturbance at the stage times
    k1, k2, k3, k4, s = work[0], work[1], work[2], work[3], work[4]
    h = 0.5 * dt
    plant_derivative(x, f, tq, d[0], mass, g, J, Kp, Ka, Jr, omega_bar, k1)
    for i in range(12):
        s[i] = x[i] + h * k1[i]
    plant_derivative(s, f, tq, d[1], mass, g, J, Kp, Ka, Jr, omega_bar, k2)
    for i in range(12):
        s[i] = x[i] + h * k2[i]
    plant_derivative(s, f, tq, d[1], mass, g, J, Kp, Ka, Jr, omega_bar, k3)
    for i in range(12):
        s[i] = x[i] + dt * k3[i]
    plant_derivative(s, f, tq, d[2], mass, g, J, Kp, Ka, Jr, omega_bar, k4)
    w = dt / 6.0
    for i in range(12):
        out[i] = x[i] + w * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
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
