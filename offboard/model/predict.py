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
from .dynamics import (ATTITUDE_INPUTS, C_DT, C_THRUST_MAX, C_TORQUE_MAX, N_CONSTANTS, TORQUE_INPUTS, U_ATT, U_F,
                       U_OMEGA_BAR, U_TAU, W_INPUT, plant_constants, rk4_step, rotor_speed_residual)
from .plant import PlantParams

__all__ = ["TORQUE_INPUTS", "ATTITUDE_INPUTS", "INPUT_WIDTH", "M_KIND", "M_CONSTS", "M_MIXER_INVERSE",
           "N_MODEL", "predictor_model", "predict_state", "StatePredictorKernel"]

INPUT_WIDTH = 7  # one input row: [tau_f (N), tau_phi, tau_theta, tau_psi (N m), phi_d, theta_d, psi_d (rad)]
MAX_SUBSTEPS = 100_000  # a bound on one call's loop (a horizon of 100 s at 1 ms: far beyond any use)

# the layout of the predictor's model array (see :func:`predictor_model`; the mixer inverse row-major)
M_KIND, M_CONSTS, M_MIXER_INVERSE = 0, slice(1, 1 + N_CONSTANTS), slice(1 + N_CONSTANTS, 17 + N_CONSTANTS)
N_MODEL = 17 + N_CONSTANTS


def predictor_model(params: PlantParams, kind: int, max_step_s: float) -> np.ndarray:
    """What :func:`predict_state` predicts with, in one array (``M_*``): the input model ``kind`` (exact as a
    float), the plant constants (:func:`.dynamics.plant_constants`, their step ``C_DT`` the longest sub-step
    ``max_step_s``) and (2)'s mixer inverse (4 x 4)."""
    m = np.empty(N_MODEL)
    m[M_KIND] = kind
    m[M_CONSTS] = plant_constants(params, max_step_s)
    m[M_MIXER_INVERSE] = np.asarray(params.mixer_inverse, float).reshape(16)
    return m


@njit
def predict_state(x0: np.ndarray, span_s: tuple, times: np.ndarray, inputs: np.ndarray, n: int, d: np.ndarray,
                  model: np.ndarray, out: np.ndarray) -> int:
    """``out`` = the 12-state ``x0`` at time ``t0`` moved forward to ``t1`` (``span_s`` = (t0, t1), s) under the
    schedule: input row ``inputs[i]`` acts from ``times[i]`` (increasing) until ``times[i + 1]``; before ``times[0]``
    the first row acts, after ``times[n - 1]`` the last. Returns the number of RK4 sub-steps taken (0: ``t1 <= t0``
    or no input, ``out`` = ``x0``). ``model``: :func:`predictor_model` (the input model, the plant constants, whose
    ``C_DT`` is the longest sub-step, and the mixer inverse)."""
    t0, t1 = span_s
    kind, consts = int(model[M_KIND]), model[M_CONSTS]
    mixer_inverse, max_step = model[M_MIXER_INVERSE].reshape((4, 4)), consts[C_DT]
    for i in range(12):
        out[i] = x0[i]
    if not t1 > t0 or n <= 0 or not max_step > 0.0:
        return 0
    thrust_max, torque_max = consts[C_THRUST_MAX], consts[C_TORQUE_MAX]
    work = np.empty((6, 12))  # rk4_step's scratch: the stages and the held inputs
    u = work[W_INPUT]
    tq, att = u[U_TAU], u[U_ATT]
    stages = np.empty((3, 6))  # d, the same at every stage time
    for j in range(3):
        stages[j, :] = d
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
        u[U_F] = f
        u[U_OMEGA_BAR] = rotor_speed_residual(f, tq, mixer_inverse) if kind == TORQUE_INPUTS else 0.0
        span = end - s
        if span > 0.0:
            m = int(math.ceil(span / max_step - 1e-9))
            m = max(1, m)
            h = span / m
            for _ in range(m):
                rk4_step(kind, out, stages, h, consts, work, out)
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
        self._model = predictor_model(params, self.kind, self.max_step_s)

    def __call__(self, x0: np.ndarray, t0: float, t1: float, times: np.ndarray, inputs: np.ndarray, n: int,
                 d: np.ndarray, out: np.ndarray) -> int:
        return predict_state(x0, (t0, t1), times, inputs, n, d, self._model, out)
