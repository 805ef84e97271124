"""The rotors behind (4) (OURS: the paper's plant has none; ``[model]``/``[plant]`` ``rotor_layout`` "x" or "plus").

The paper's saturation (4) is a box on the four channels. A real quadrotor's limits are its four rotors: a demand
(tau_f, tau_phi, tau_theta, tau_psi) is allocated to rotor thrusts, each rotor saturates, and so the torque left
shrinks near full thrust and near idle (docs/airframes.md section 0). One step of :func:`rotor_step`, per rotor:

1. **Allocation** (the mixer): the demand in the paper's channels -> rotor thrust fractions s_i = T_i / T_max of the
   frame's true geometry (:func:`effectiveness`), in the mixer's linear space s in [0, 1].
2. **Desaturation** (OURS, after PX4's ``ControlAllocationSequentialDesaturation`` with MC_AIRMODE 0 and
   ArduCopter's ``AP_MotorsMatrix::output_armed_stabilizing``, which both put roll and pitch before yaw): roll and
   pitch first (their spread scaled into [0, 1], the collective lowered so they fit under full thrust; at idle the
   collective is not raised, roll and pitch are scaled down instead, as without airmode), then yaw, scaled so every
   rotor stays in [0, 1].
3. **Thrust model inverse**: the command u_i the mixer sends for s_i, assuming T / T_max = (1 - f) u + f u^2 with
   f = ``thrust_model_factor`` (PX4 THR_MDL_FAC, ArduCopter MOT_THST_EXPO: the same form).
4. **Motor lag**: a first-order lag of u_i (``motor_time_constant_s``; PX4 SIH: ``SIH_T_TAU`` on u; gz: the rotor
   speed, linear in u), advanced exactly over the step with the command held.
5. **Thrust curve**: the rotor's real thrust T_i = T_max (c0 + c1 u + c2 u^2) (``rotor_thrust_curve``; gz x500:
   omega = 150 + 850 u and T = k omega^2, so (0.15 + 0.85 u)^2).
6. The achieved thrust and torques: the effectiveness matrix times T_i.

With the curve the mixer assumes, no lag and no rotor saturated, the output is the demand (to rounding).

The rotors' numbers travel as one float64 array, the **rotor constants** (:func:`rotor_constants`), read by the
named indices and slices ``RC_*`` (one argument to unbox, not six).
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import njit

__all__ = ["effectiveness", "rotor_step", "thrust_command", "normalised_torque_authority", "rotor_constants",
           "RC_THRUST_MAX", "RC_MODEL_FACTOR", "RC_KEEP", "RC_CURVE", "RC_B", "RC_B_INV", "N_ROTOR_CONSTANTS"]

# the layout of the rotor constants (see :func:`rotor_constants`; the 4 x 4 matrices row-major)
RC_THRUST_MAX, RC_MODEL_FACTOR, RC_KEEP = 0, 1, 2
RC_CURVE, RC_B, RC_B_INV = slice(3, 6), slice(6, 22), slice(22, 38)
N_ROTOR_CONSTANTS = 38


def rotor_constants(params, keep: float) -> np.ndarray:
    """The rotors' numbers (a :class:`~.plant.PlantParams` with rotors) in one array: T_max per rotor (N), the
    thrust model factor f, the lag's kept share over one step ``keep`` = exp(-dt / tau) (0 = no lag), the thrust
    curve [c0, c1, c2], B (4 x 4, :func:`effectiveness`) and its inverse."""
    c = np.empty(N_ROTOR_CONSTANTS)
    c[RC_THRUST_MAX], c[RC_MODEL_FACTOR], c[RC_KEEP] = params.rotor_thrust_max_N, params.thrust_model_factor, keep
    c[RC_CURVE] = params.rotor_thrust_curve
    c[RC_B] = np.asarray(params.rotor_B, float).reshape(16)
    c[RC_B_INV] = np.asarray(params.rotor_B_inv, float).reshape(16)
    return c


def effectiveness(layout: str, lever_m: float, yaw_moment_N_m_per_N: float) -> np.ndarray:
    """4x4 B: [tau_f, tau_phi, tau_theta, tau_psi] = B [T_1 .. T_4] in the paper's channels (z up, torques about
    body x forward, y left, z up). "plus": the paper's (2) (rotors 1, 3 on the x axis, 2, 4 on y); "x": rotors
    at (+l, -l), (-l, +l), (+l, +l), (-l, -l) (PX4's quad-X numbering: front-right, rear-left, front-left,
    rear-right; the first two spin one way, the last two the other)."""
    l, k = float(lever_m), float(yaw_moment_N_m_per_N)
    if layout == "plus":  # eq. (2) in thrusts: tau_phi = l (T3 - T1), tau_theta = l (T4 - T2)
        return np.array([[1.0, 1.0, 1.0, 1.0], [-l, 0.0, l, 0.0], [0.0, -l, 0.0, l], [-k, k, -k, k]])
    if layout == "x":  # tau_phi = sum y_i T_i, tau_theta = -sum x_i T_i
        return np.array([[1.0, 1.0, 1.0, 1.0], [-l, l, l, -l], [-l, l, -l, l], [k, k, -k, -k]])
    raise ValueError(f"unknown rotor layout {layout!r}; expected 'x' or 'plus'")


def normalised_torque_authority(layout: str, lever_m: float, yaw_moment_N_m_per_N: float, rotor_thrust_max_N: float,
                                personality: str) -> np.ndarray:
    """N m per unit of an autopilot's normalised torque (roll, pitch, yaw), for its mixer's normalisation.

    * PX4 (``ControlAllocationPseudoInverse::updateControlAllocationMatrixScale``, normalize_rpy): the roll and
      pitch columns of the mixer are scaled to an RMS of 1 / sqrt(2) over the rotors that act, the yaw column to a
      maximum of 1. Torque 1 then moves each acting rotor by 1 / sqrt(2) (roll, pitch) or 1 (yaw) of its range.
    * ArduCopter (``AP_MotorsMatrix::normalise_rpy_factors``): each factor scaled to a largest magnitude of 0.5.
    The range of a rotor is T_max (the mixer works in linearised thrust)."""
    B = effectiveness(layout, lever_m, yaw_moment_N_m_per_N)
    rp, yaw = (1.0 / math.sqrt(2.0), 1.0) if personality == "px4" else (0.5, 0.5)
    out = np.empty(3)
    for axis, share in ((0, rp), (1, rp), (2, yaw)):
        row = B[1 + axis]
        out[axis] = float(np.sum(np.abs(row))) * share * rotor_thrust_max_N
    return out


@njit
def thrust_command(s: float, f: float) -> float:
    """The command u in [0, 1] whose assumed thrust (1 - f) u + f u^2 is the fraction s (PX4 THR_MDL_FAC's and
    ArduCopter's MOT_THST_EXPO's inverse)."""
    if s <= 0.0:
        return 0.0
    if s >= 1.0:
        return 1.0
    if f <= 1e-9:
        return s
    return (-(1.0 - f) + math.sqrt((1.0 - f) * (1.0 - f) + 4.0 * f * s)) / (2.0 * f)


@njit
def rotor_step(f_dem: float, tau_dem: np.ndarray, rotor: np.ndarray, u: np.ndarray, started: bool,
               out: np.ndarray) -> None:
    """One step of the module docstring for the demand ``f_dem`` (N), ``tau_dem`` (3, N m); ``rotor`` the rotor
    constants (:func:`rotor_constants`). ``u`` (4) is the lagged command, updated in place (``started`` False: it
    starts at this step's command). ``out`` = achieved [tau_f, tau (3)]."""
    rotor_max_N, model_factor, keep = rotor[RC_THRUST_MAX], rotor[RC_MODEL_FACTOR], rotor[RC_KEEP]
    curve, B, B_inv = rotor[RC_CURVE], rotor[RC_B].reshape((4, 4)), rotor[RC_B_INV].reshape((4, 4))
    s = np.empty(4)
    d = np.empty(4)
    y = np.empty(4)
    c = f_dem / (4.0 * rotor_max_N)
    for i in range(4):  # roll/pitch part and yaw part of the allocation, in fractions of T_max
        d[i] = (B_inv[i, 1] * tau_dem[0] + B_inv[i, 2] * tau_dem[1]) / rotor_max_N
        y[i] = B_inv[i, 3] * tau_dem[2] / rotor_max_N
    lo, hi = d.min(), d.max()
    if hi - lo > 1.0:  # the roll/pitch spread alone exceeds a rotor's range
        k = 1.0 / (hi - lo)
        for i in range(4):
            d[i] *= k
        lo, hi = lo * k, hi * k
    c = min(max(c, 0.0), 1.0)
    if c + hi > 1.0:  # near full thrust: lower the collective for roll and pitch
        c = 1.0 - hi
    if c + lo < 0.0:  # near idle: keep the collective, shrink roll and pitch (no airmode)
        k = c / -lo if lo < 0.0 else 0.0
        for i in range(4):
            d[i] *= k
    k = 1.0  # yaw: the largest share that keeps every rotor in range
    for i in range(4):
        base = c + d[i]
        if y[i] > 0.0 and base + y[i] > 1.0:
            k = min(k, max(1.0 - base, 0.0) / y[i])
        elif y[i] < 0.0 and base + y[i] < 0.0:
            k = min(k, max(base, 0.0) / -y[i])
    for i in range(4):
        s[i] = min(max(c + d[i] + k * y[i], 0.0), 1.0)
        cmd = thrust_command(s[i], model_factor)
        u[i] = cmd if not started else keep * u[i] + (1.0 - keep) * cmd
    for r in range(4):
        out[r] = 0.0
    for i in range(4):
        t = rotor_max_N * (curve[0] + curve[1] * u[i] + curve[2] * u[i] * u[i])
        for r in range(4):
            out[r] += B[r, i] * t
