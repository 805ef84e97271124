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

Everything of the plant's own that the kernel reads or writes, but the states, is one float64 array, the **step
buffer** (:func:`step_buffer`), read by the named slices ``S_*`` (one array for a Python caller to pass, not nine:
each array argument costs its unboxing at every step). Its flags (the disturbance mode, whether the lag has started,
the ground) are floats, exact for 0, 1 and 2.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import njit
from .dynamics import (C_DT, C_G, C_LAG_KEEP, C_MASS, C_THRUST_MAX, C_TORQUE_MAX, TORQUE_INPUTS, U_F, U_OMEGA_BAR,
                       U_TAU, W_INPUT, rk4_step, rotor_speed_residual)

__all__ = ["DIST_NONE", "DIST_PAPER", "DIST_GIVEN", "S_DIST_MODE", "S_LAG_STARTED", "S_GROUND", "S_DIST", "S_GIVEN",
           "S_ACTUATOR", "S_CONSTS", "S_MIXER_INVERSE", "S_APPLIED", "S_D", "S_WORK", "N_STEP_BUFFER", "step_buffer",
           "fused_step", "paper_disturbance_into"]

DIST_NONE = 0  # d = 0
DIST_PAPER = 1  # (65) of (t - start_s), scaled as PaperDisturbance does
DIST_GIVEN = 2  # the caller's three vectors (d0, dm, d1)

# the layout of the step buffer (see :func:`step_buffer`): three flags, then the arrays (2-D ones row-major)
S_DIST_MODE, S_LAG_STARTED, S_GROUND = 0, 1, 2
S_DIST = slice(3, 7)  # the paper's (65): start_s, jump_s, scale, jump_scale
S_GIVEN = slice(7, 25)  # 3 x 6: the caller's disturbance at the RK4 stage times (DIST_GIVEN)
S_ACTUATOR = slice(25, 29)  # the lag's state: [tau_f (N), tau (3, N m)]
S_CONSTS = slice(29, 47)  # the plant constants (.dynamics.plant_constants)
S_MIXER_INVERSE = slice(47, 63)  # 4 x 4: (2) inverted
S_APPLIED = slice(63, 67)  # the inputs that acted over the last step: [tau_f (N), tau (3, N m)]
S_D = slice(67, 85)  # 3 x 6: the disturbance at the last step's RK4 stage times
S_WORK = slice(85, 157)  # 6 x 12: .dynamics.rk4_step's scratch
N_STEP_BUFFER = 157


def step_buffer(consts: np.ndarray, mixer_inverse: np.ndarray, ground: bool) -> np.ndarray:
    """A new step buffer (layout ``S_*``): the plant constants ``consts``, ``mixer_inverse`` (4 x 4) and the ground
    flag written, the disturbance mode DIST_NONE, the lag not started and every other part zero."""
    b = np.zeros(N_STEP_BUFFER)
    b[S_CONSTS] = consts
    b[S_MIXER_INVERSE] = np.asarray(mixer_inverse, float).reshape(16)
    b[S_GROUND] = 1.0 if ground else 0.0
    return b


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
def fused_step(x: np.ndarray, thrust_N: float, tau0: float, tau1: float, tau2: float, t0: float, plant: np.ndarray,
               out: np.ndarray) -> None:
    """One plant step of (1)-(4) (see the module docstring) at plant time ``t0`` (s); writes the new state into
    ``out`` (12, not ``x``). ``plant`` is the step buffer (layout ``S_*``): the plant's numbers are its constants
    (:func:`.dynamics.plant_constants`), the disturbance mode is ``plant[S_DIST_MODE]``. Writes the inputs that acted
    into its ``S_APPLIED`` = [tau_f (N), tau (3, N m)], the stage disturbances into ``S_D`` (3 x 6), and advances the
    lag state ``S_ACTUATOR`` (4) when the lag's kept share > 0 (``plant[S_LAG_STARTED]`` 0: it starts at this
    input; the caller sets the flag). ``S_WORK`` (6 x 12) is :func:`.dynamics.rk4_step`'s scratch: the RK4 stages,
    the stage state and the inputs. (Nothing is allocated or returned: a returned array costs its boxing, about a
    microsecond a step.)"""
    dist_mode, lag_started, ground = int(plant[S_DIST_MODE]), plant[S_LAG_STARTED] != 0.0, plant[S_GROUND] != 0.0
    dist, given, actuator = plant[S_DIST], plant[S_GIVEN].reshape((3, 6)), plant[S_ACTUATOR]
    consts, mixer_inverse, applied = plant[S_CONSTS], plant[S_MIXER_INVERSE].reshape((4, 4)), plant[S_APPLIED]
    d, work = plant[S_D].reshape((3, 6)), plant[S_WORK].reshape((6, 12))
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
