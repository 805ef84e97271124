"""What the vehicle flies and what pushes it: the ``ReferenceSource`` and ``Disturbance`` interfaces, with the
paper's simulation scenario (Section IV) as one implementation of each: reference (64), mutational disturbance (65),
initial state.

* A :class:`ReferenceSource` maps time to what to track: ``sample(t_s, out)`` fills position, velocity,
  acceleration (paper frame, m, m/s, m/s^2), yaw and yaw rate (rad, rad/s) into ``out`` and returns it. ``out`` is
  any object with those attributes (the controller's ``Reference``; the model layer does not import the controller).
* A :class:`Disturbance` maps time to the plant's external disturbance ``[d_v (3, m/s^2), d_omega (3, rad/s^2)]``.

The offline loop, the service and simbridge take these interfaces; :func:`reference_from_config` and
:func:`disturbance_from_config` build the configured ones.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from ..config import Config, ScenarioParams

__all__ = ["ReferenceSource", "ReferenceBuffer", "Disturbance", "PaperReference", "PaperDisturbance",
           "NoDisturbance", "reference", "disturbance", "initial_state", "reference_from_config",
           "disturbance_from_config"]


class ReferenceBuffer(Protocol):
    """Where a :class:`ReferenceSource` writes (``offboard.control.types.Reference`` is one)."""

    position_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray
    yaw_rad: float
    yaw_rate_rad_s: float


class ReferenceSource(Protocol):
    """t (s, since the reference started) -> position, velocity, acceleration and yaw to track."""

    def sample(self, t_s: float, out: ReferenceBuffer) -> ReferenceBuffer: ...


class Disturbance(Protocol):
    """t (s, on the scenario clock) -> [d_v (3, m/s^2), d_omega (3, rad/s^2)] acting on the plant (1)."""

    def __call__(self, t_s: float) -> np.ndarray: ...


# ---------------------------------------------------------------------------------------------------- eq. (64)

def reference(t_s: float, yaw_rad: float, out: ReferenceBuffer) -> ReferenceBuffer:
    """Eq. (64): x_d = 8 cos(0.3 t), y_d = 4 sin(0.6 t), z_d = 0.5 t, with analytic first and second derivatives."""
    c3, s3 = math.cos(0.3 * t_s), math.sin(0.3 * t_s)
    c6, s6 = math.cos(0.6 * t_s), math.sin(0.6 * t_s)
    out.position_m[:] = (8.0 * c3, 4.0 * s6, 0.5 * t_s)
    out.velocity_m_s[:] = (-2.4 * s3, 2.4 * c6, 0.5)
    out.acceleration_m_s2[:] = (-0.72 * c3, -1.44 * s6, 0.0)
    out.yaw_rad = yaw_rad
    out.yaw_rate_rad_s = 0.0
    return out


class PaperReference:
    """Eq. (64) as a :class:`ReferenceSource`, at a constant desired yaw (Section IV: psi_d = 0)."""

    def __init__(self, yaw_rad: float = 0.0):
        self.yaw_rad = float(yaw_rad)

    def sample(self, t_s: float, out: ReferenceBuffer) -> ReferenceBuffer:
        return reference(t_s, self.yaw_rad, out)


# ---------------------------------------------------------------------------------------------------- eq. (65)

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
    """Eq. (65) as a :class:`Disturbance`, with an on/off switch and the jump time."""

    def __init__(self, enabled: bool = True, jump_s: float = 30.0):
        self.enabled = enabled
        self.jump_s = jump_s

    def __call__(self, t_s: float) -> np.ndarray:
        if not self.enabled:
            return np.zeros(6)
        return disturbance(t_s, self.jump_s)


class NoDisturbance:
    """No external disturbance."""

    def __call__(self, t_s: float) -> np.ndarray:
        return np.zeros(6)


# ------------------------------------------------------------------------------------------------- Section IV

def initial_state(sc: ScenarioParams) -> np.ndarray:
    """Section IV: p(0) = [7, 1, 0] m, Theta(0) = [0, 0, -pi/4], at rest."""
    x = np.zeros(12)
    x[0:3] = sc.initial_position_m
    x[6:9] = sc.initial_euler_rad
    return x


def reference_from_config(cfg: Config) -> ReferenceSource:
    """The configured reference: today the paper's (64) at ``[scenario] desired_yaw_rad``."""
    return PaperReference(cfg.scenario.desired_yaw_rad)


def disturbance_from_config(cfg: Config) -> Disturbance:
    """The configured disturbance: the paper's (65) if ``[scenario] disturbance``, with its jump time."""
    return PaperDisturbance(cfg.scenario.disturbance, cfg.scenario.disturbance_jump_s)
