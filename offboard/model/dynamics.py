"""Eq. (1)'s right-hand side and its RK4 step: the one integrator of the plant model, shared by the plant's general
step (:class:`~.plant.QuadrotorPlant`), its fused kernel (:mod:`.plant_kernel`) and the predictor (:mod:`.predict`).

The plant's numbers travel as one float64 array, the **plant constants** (:func:`plant_constants`), read by the
named indices and slices ``C_*`` below (one argument for a kernel to unbox, not ten). An RK4 step works in one
scratch array ``work`` (6 x 12) whose rows are named ``W_*``: the four stages, the stage state, and the inputs held
over the step (``W_INPUT``, laid out by the ``U_*`` names: tau_f, tau, the commanded attitude, omega_bar).

Two input models (``kind``): ``TORQUE_INPUTS``, the full (1) with the held thrust and torques; ``ATTITUDE_INPUTS``,
(1)'s translational rows with the thrust along the held commanded attitude and the attitude advanced at its rate
(the predictor's model of an autopilot that closes the attitude loop, :mod:`.predict`).
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import njit

__all__ = ["C_MASS", "C_G", "C_JR", "C_THRUST_MAX", "C_LAG_KEEP", "C_DT", "C_J", "C_KP", "C_KA", "C_TORQUE_MAX",
           "N_CONSTANTS", "TORQUE_INPUTS", "ATTITUDE_INPUTS", "W_K1", "W_K2", "W_K3", "W_K4", "W_STAGE", "W_INPUT",
           "U_F", "U_TAU", "U_ATT", "U_OMEGA_BAR", "plant_constants", "rotor_speed_residual",
           "translational_derivative", "plant_derivative", "attitude_hold_derivative", "rk4_step"]

# the layout of the plant constants (see :func:`plant_constants`)
C_MASS, C_G, C_JR, C_THRUST_MAX, C_LAG_KEEP, C_DT = 0, 1, 2, 3, 4, 5
C_J, C_KP, C_KA, C_TORQUE_MAX = slice(6, 9), slice(9, 12), slice(12, 15), slice(15, 18)
N_CONSTANTS = 18

TORQUE_INPUTS = 0
ATTITUDE_INPUTS = 1

# the rows of an RK4 step's scratch array (6 x 12), and the layout of its input row
W_K1, W_K2, W_K3, W_K4, W_STAGE, W_INPUT = 0, 1, 2, 3, 4, 5
U_F, U_TAU, U_ATT, U_OMEGA_BAR = 0, slice(1, 4), slice(4, 7), 7


def plant_constants(params, dt_s: float, lag_keep: float = 0.0) -> np.ndarray:
    """The plant's numbers (a :class:`~.plant.PlantParams`) in one array: mass (kg), g (m/s^2), J_r (kg m^2),
    tau_f,max (N), the motor lag's kept share over one step, dt (s), J (3, kg m^2), K_p (3), K_a (3), tau_max (3,
    N m)."""
    c = np.empty(N_CONSTANTS)
    c[C_MASS], c[C_G], c[C_JR] = params.mass_kg, params.gravity_m_s2, params.rotor_inertia_kg_m2
    c[C_THRUST_MAX], c[C_LAG_KEEP], c[C_DT] = params.thrust_max_N, lag_keep, dt_s
    c[C_J], c[C_KP], c[C_KA] = params.inertia_kg_m2, params.drag_position, params.drag_attitude
    c[C_TORQUE_MAX] = params.torque_max_N_m
    return c


@njit
def rotor_speed_residual(tau_f: float, tau: np.ndarray, mixer_inverse: np.ndarray) -> float:
    """omega_bar of (1): the residual rotor speed omega_4 + omega_3 - omega_2 - omega_1 (rad/s).

    The paper writes F_4 + F_3 - F_2 - F_1 and calls it a bounded disturbance; the gyroscopic term needs rotor
    speeds, which we recover from the (saturated) inputs by inverting (2). Negative squares are clipped to 0.
    """
    u0, u1, u2, u3 = tau_f, tau[0], tau[1], tau[2]
    s = np.empty(4)
    for i in range(4):
        w2 = mixer_inverse[i, 0] * u0 + mixer_inverse[i, 1] * u1 + mixer_inverse[i, 2] * u2 + mixer_inverse[i, 3] * u3
        s[i] = math.sqrt(w2) if w2 > 0.0 else 0.0
    return s[3] + s[2] - s[1] - s[0]


@njit
def translational_derivative(x: np.ndarray, phi: float, theta: float, psi: float, tau_f: float, d: np.ndarray,
                             c: np.ndarray, out: np.ndarray) -> None:
    """(1) rows 1-3 into ``out[0:6]``: p' = v, v' = thrust along the body z axis of the attitude (phi, theta, psi)
    (rad), gravity, drag K/m and the disturbance d_v; ``c`` the plant constants. The plant passes its own attitude;
    the predictor (:mod:`.predict`) the commanded one."""
    mass, g = c[C_MASS], c[C_G]
    Kp = c[C_KP]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3] = tau_f * (cphi * sth * cpsi + sphi * spsi) / mass - Kp[0] * x[3] / mass + d[0]
    out[4] = tau_f * (cphi * sth * spsi - sphi * cpsi) / mass - Kp[1] * x[4] / mass + d[1]
    out[5] = tau_f * (cphi * cth) / mass - g - Kp[2] * x[5] / mass + d[2]


@njit
def plant_derivative(x: np.ndarray, tau_f: float, tau: np.ndarray, d: np.ndarray, c: np.ndarray, omega_bar: float,
                     out: np.ndarray) -> None:
    """Right-hand side of eq. (1) (equivalently (3)) with already-saturated inputs; d = [d_v (3), d_omega (3)],
    ``c`` the plant constants."""
    dphi, dtheta, dpsi = x[9], x[10], x[11]
    translational_derivative(x, x[6], x[7], x[8], tau_f, d, c, out)
    out[6] = dphi
    out[7] = dtheta
    out[8] = dpsi
    # rotational dynamics, (1) rows 4-6 (Euler-angle form, as in the paper)
    J, Ka, Jr = c[C_J], c[C_KA], c[C_JR]
    Jx, Jy, Jz = J[0], J[1], J[2]
    out[9] = dtheta * dpsi * (Jy - Jz) / Jx - Jr / Jx * dtheta * omega_bar - Ka[0] / Jx * dphi + tau[0] / Jx + d[3]
    out[10] = dphi * dpsi * (Jz - Jx) / Jy - Jr / Jy * dphi * omega_bar - Ka[1] / Jy * dtheta + tau[1] / Jy + d[4]
    out[11] = dphi * dtheta * (Jx - Jy) / Jz - Ka[2] / Jz * dpsi + tau[2] / Jz + d[5]


@njit
def attitude_hold_derivative(x: np.ndarray, tau_f: float, att: np.ndarray, d: np.ndarray, c: np.ndarray,
                             out: np.ndarray) -> None:
    """(1)'s translational rows with the thrust along the commanded attitude ``att``; Theta at its rate (no
    torque)."""
    translational_derivative(x, att[0], att[1], att[2], tau_f, d, c, out)
    out[6] = x[9]
    out[7] = x[10]
    out[8] = x[11]
    out[9] = 0.0
    out[10] = 0.0
    out[11] = 0.0


@njit
def _derivative(kind: int, x: np.ndarray, u: np.ndarray, tau: np.ndarray, att: np.ndarray, d: np.ndarray,
                c: np.ndarray, out: np.ndarray) -> None:
    if kind == TORQUE_INPUTS:
        plant_derivative(x, u[U_F], tau, d, c, u[U_OMEGA_BAR], out)
    else:
        attitude_hold_derivative(x, u[U_F], att, d, c, out)


@njit
def rk4_step(kind: int, x: np.ndarray, d: np.ndarray, h: float, c: np.ndarray, work: np.ndarray,
             out: np.ndarray) -> None:
    """One classic RK4 step of length ``h`` (s) from ``x`` into ``out`` (12; may be ``x`` itself), the inputs
    ``work[W_INPUT]`` held over it (zero-order hold) and the disturbance ``d`` (3 x 6) at the stage times: the
    start, the middle (stages 2 and 3) and the end. ``c`` the plant constants; the other rows of ``work`` are
    scratch."""
    u = work[W_INPUT]
    tau, att = u[U_TAU], u[U_ATT]
    k1, k2, k3, k4, s = work[W_K1], work[W_K2], work[W_K3], work[W_K4], work[W_STAGE]
    half = 0.5 * h
    _derivative(kind, x, u, tau, att, d[0], c, k1)
    for i in range(12):
        s[i] = x[i] + half * k1[i]
    _derivative(kind, s, u, tau, att, d[1], c, k2)
    for i in range(12):
        s[i] = x[i] + half * k2[i]
    _derivative(kind, s, u, tau, att, d[1], c, k3)
    for i in range(12):
        s[i] = x[i] + h * k3[i]
    _derivative(kind, s, u, tau, att, d[2], c, k4)
    w = h / 6.0
    for i in range(12):
        out[i] = x[i] + w * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
