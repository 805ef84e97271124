"""The plant model (1)-(4) run forward from a measured state under a schedule of inputs: the latency compensation's
predictor (issue 10; :mod:`offboard.service.latency` decides the horizon and keeps the schedule).

A state measured ``H`` seconds before the setpoint computed from it takes effect is moved forward by ``H`` with the
inputs the vehicle applies meanwhile: the setpoints already sent, each from the time it takes effect until the next
one does. Two input models, one per kind of setpoint:

* ``TORQUE_INPUTS`` (torque output): the full model (1) with the sent thrust and torques, saturated by (4), and the
  gyroscopic term from the rotor speeds of (2), exactly as :class:`~offboard.model.plant.QuadrotorPlant` integrates
  the vehicle;
* ``ATTITUDE_INPUTS`` (attitude and rates outputs: the autopilot closes the attitude loop): the translational rows of
  (1) with the sent thrust along each setpoint's commanded attitude Theta_d of (38) (the autopilot's attitude loop,
  much faster than the position loop, is taken to hold it), and the attitude advanced at its measured rate (the
  rotational rows without torque: the autopilot's torques are not known here).

``d`` (6: m/s^2, rad/s^2) is a constant acceleration added to (1) over the horizon: the residual of the model
against the measured states, estimated by the caller (zero: the model alone). The motor lag of ``[model]
motor_time_constant_s`` is ignored, as the controllers ignore it. Integration: RK4 with the input held, sub-steps of
at most ``max_step`` seconds, a new sub-step at every change of input. Pure arithmetic: no allocation per sub-step
beyond the RK4 stages, compiled by numba.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import njit
from .plant import PlantParams, plant_derivative, rotor_speed_residual, translational_derivative

__all__ = ["TORQUE_INPUTS", "ATTITUDE_INPUTS", "INPUT_WIDTH", "predict_state", "StatePredictorKernel"]

TORQUE_INPUTS = 0
ATTITUDE_INPUTS = 1
INPUT_WIDTH = 7  # one input row: [tau_f (N), tau_phi, tau_theta, tau_psi (N m), phi_d, theta_d, psi_d (rad)]
MAX_SUBSTEPS = 100_000  # a bound on one call's loop (a horizon of 100 s at 1 ms: far beyond any use)


@njit
def _attitude_derivative(x: np.ndarray, tau_f: float, att: np.ndarray, d: np.ndarray, mass: float, g: float,
                         Kp: np.ndarray, out: np.ndarray) -> None:
    """(1)'s translational rows with the thrust along the commanded attitude ``att``; Theta at its rate (no torque)."""
    translational_derivative(x, att[0], att[1], att[2], tau_f, d, mass, g, Kp, out)
    out[6] = x[9]
    out[7] = x[10]
    out[8] = x[11]
    out[9] = 0.0
    out[10] = 0.0
    out[11] = 0.0


@njit
def _derivative(kind: int, x: np.ndarray, f: float, tq: np.ndarray, att: np.ndarray, d: np.ndarray, mass: float,
                g: float, J: np.ndarray, Kp: np.ndarray, Ka: np.ndarray, Jr: float, omega_bar: float,
                out: np.ndarray) -> None:
    if kind == TORQUE_INPUTS:
        plant_derivative(x, f, tq, d, mass, g, J, Kp, Ka, Jr, omega_bar, out)
    else:
        _attitude_derivative(x, f, att, d, mass, g, Kp, out)


@njit
def _rk4(kind: int, x: np.ndarray, dt: float, f: float, tq: np.ndarray, att: np.ndarray, d: np.ndarray,
         mass: float, g: float, J: np.ndarray, Kp: np.ndarray, Ka: np.ndarray, Jr: float, omega_bar: float,
         k1: np.ndarray, k2: np.ndarray, k3: np.ndarray, k4: np.ndarray, tmp: np.ndarray) -> None:
    """One RK4 step of ``x`` in place, the input held."""
    _derivative(kind, x, f, tq, att, d, mass, g, J, Kp, Ka, Jr, omega_bar, k1)
    for i in range(12):
        tmp[i] = x[i] + 0.5 * dt * k1[i]
    _derivative(kind, tmp, f, tq, att, d, mass, g, J, Kp, Ka, Jr, omega_bar, k2)
    for i in range(12):
        tmp[i] = x[i] + 0.5 * dt * k2[i]
    _derivative(kind, tmp, f, tq, att, d, mass, g, J, Kp, Ka, Jr, omega_bar, k3)
    for i in range(12):
        tmp[i] = x[i] + dt * k3[i]
    _derivative(kind, tmp, f, tq, att, d, mass, g, J, Kp, Ka, Jr, omega_bar, k4)
    for i in range(12):
        x[i] += (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit
def predict_state(kind: int, x0: np.ndarray, t0: float, t1: float, times: np.ndarray, inputs: np.ndarray, n: int,
                  d: np.ndarray, max_step: float, mass: float, g: float, J: np.ndarray, Kp: np.ndarray,
                  Ka: np.ndarray, Jr: float, thrust_max: float, torque_max: np.ndarray, mixer_inverse: np.ndarray,
                  out: np.ndarray) -> int:
    """``out`` = the 12-state ``x0`` at time ``t0`` moved forward to ``t1`` under the schedule: input row ``inputs[i]``
    acts from ``times[i]`` (increasing) until ``times[i + 1]``; before ``times[0]`` the first row acts, after
    ``times[n - 1]`` the last. Returns the number of RK4 sub-steps taken (0: ``t1 <= t0`` or no input, ``out`` =
    ``x0``)."""
    for i in range(12):
        out[i] = x0[i]
    if not t1 > t0 or n <= 0 or not max_step > 0.0:
        return 0
    k1, k2, k3, k4, tmp = np.empty(12), np.empty(12), np.empty(12), np.empty(12), np.empty(12)
    tq, att = np.empty(3), np.empty(3)
    i = 0
    while i + 1 < n and times[i + 1] <= t0:  # the row in effect at t0
        i += 1
    s, steps = t0, 0
    while s < t1 and steps < MAX_SUBSTEPS:
        end = t1
        if i + 1 < n and times[i + 1] < t1:
            end = max(times[i + 1], s)
        f = min(max(inputs[i, 0], -thrust_max), thrust_max) if math.isfinite(inputs[i, 0]) else 0.0
        for j in range(3):
            v = inputs[i, 1 + j]
            tq[j] = min(max(v, -torque_max[j]), torque_max[j]) if math.isfinite(v) else 0.0
            att[j] = inputs[i, 4 + j] if math.isfinite(inputs[i, 4 + j]) else x0[6 + j]
        omega_bar = rotor_speed_residual(f, tq, mixer_inverse) if kind == TORQUE_INPUTS else 0.0
        span = end - s
        if span > 0.0:
            m = int(math.ceil(span / max_step - 1e-9))
            m = max(1, m)
            h = span / m
            for _ in range(m):
                _rk4(kind, out, h, f, tq, att, d, mass, g, J, Kp, Ka, Jr, omega_bar, k1, k2, k3, k4, tmp)
            steps += m
        s = end
        if i + 1 < n and times[i + 1] <= s:
            i += 1
    return steps


class StatePredictorKernel:
    """:func:`predict_state` bound to one model's parameters (the controller's ``[model]``)."""

    def __init__(self, params: PlantParams, kind: int, max_step_s: float = 0.001):
        if kind not in (TORQUE_INPUTS, ATTITUDE_INPUTS):
            raise ValueError(f"unknown input model {kind}")
        self.p = params
        self.kind = int(kind)
        self.max_step_s = float(max_step_s)

    def __call__(self, x0: np.ndarray, t0: float, t1: float, times: np.ndarray, inputs: np.ndarray, n: int,
                 d: np.ndarray, out: np.ndarray) -> int:
        p = self.p
        return predict_state(self.kind, x0, t0, t1, times, inputs, n, d, self.max_step_s, p.mass_kg, p.gravity_m_s2,
                             p.inertia_kg_m2, p.drag_position, p.drag_attitude, p.rotor_inertia_kg_m2,
                             p.thrust_max_N, p.torque_max_N_m, p.mixer_inverse, out)
