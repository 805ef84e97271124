"""The paper's simulation scenario (Section IV): reference (64), mutational disturbance (65), initial state."""

from __future__ import annotations

import math

import numpy as np

from .config import ScenarioParams
from .control.types import Reference

__all__ = ["reference", "disturbance", "initial_state", "PaperDisturbance"]


def reference(t_s: float, yaw_rad: float = 0.0, out: Reference | None = None) -> Reference:
    """Eq. (64): x_d = 8 cos(0.3 t), y_d = 4 sin(0.6 t), z_d = 0.5 t, with analytic first and second derivatives."""
    r = out if out is not None else Reference()
    c3, s3 = math.cos(0.3 * t_s), math.sin(0.3 * t_s)
    c6, s6 = math.cos(0.6 * t_s), math.sin(0.6 * t_s)
    r.position_m[:] = (8.0 * c3, 4.0 * s6, 0.5 * t_s)
    r.velocity_m_s[:] = (-2.4 * s3, 2.4 * c6, 0.5)
    r.acceleration_m_s2[:] = (-0.72 * c3, -1.44 * s6, 0.0)
    r.yaw_rad = yaw_rad
    r.yaw_rate_rad_s = 0.0
    return r


def disturbance(t_s: float, jump_s: float = 30.0) -> np.ndarray:
    """Eq. (65): [d_x, d_y, d_z] (m/s^2) and [d_phi, d_theta, d_psi] (rad/s^2), mutating at t = jump_s."""
    t = t_s
    if t < jump_s:
        return np.array([
            1.2 * math.sin(0.2 * t) * math.cos(0.2 * t),
            1.6 * math.cos(0.1 * t) * math.sin(0.3 * t),
            1.3 * math.sin(0.4 * t) * math.cos(0.2 * t),
            0.3 * math.sin(0.2 * t) * math.cos(0.2 * t),
            0.2 * math.cos(0.2 * t) * math.sin(0.1 * t),
            0.5 * math.sin(0.2 * t) * math.cos(0.3 * t),
        ])
    return np.array([
        6.0 * math.sin(0.4 * t) * math.cos(0.4 * t),
        6.0 * math.cos(0.2 * t) * math.sin(0.4 * t),
        6.0 * math.sin(0.4 * t) * math.cos(0.4 * t),
        2.0 * math.sin(0.4 * t) * math.cos(0.4 * t),
        2.0 * math.cos(0.2 * t) * math.sin(0.4 * t),
        2.0 * math.sin(0.4 * t) * math.cos(0.3 * t),
    ])


class PaperDisturbance:
    """Eq. (65) as a plant disturbance callable, with an on/off switch and a time offset.

    ``offset_s`` shifts the scenario clock: simbridge starts the scenario when OFFBOARD is first entered.
    """

    def __init__(self, enabled: bool = True, jump_s: float = 30.0, offset_s: float = 0.0):
        self.enabled = enabled
        self.jump_s = jump_s
        self.offset_s = offset_s

    def __call__(self, t_s: float) -> np.ndarray:
        if not self.enabled:
            return np.zeros(6)
        return disturbance(t_s - self.offset_s, self.jump_s)


def initial_state(sc: ScenarioParams) -> np.ndarray:
    """Section IV: p(0) = [7, 1, 0] m, Theta(0) = [0, 0, -pi/4], at rest."""
    x = np.zeros(12)
    x[0:3] = sc.initial_position_m
    x[6:9] = sc.initial_euler_rad
    return x
