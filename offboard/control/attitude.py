"""Attitude extraction, eq. (37)-(38): from the position loop's desired acceleration to thrust and desired roll and
pitch. Used by the SSNN-APPC cascade and the ft-do baseline."""

from __future__ import annotations

import math

import numpy as np

from ..jit import njit

__all__ = ["extract_attitude"]


@njit
def extract_attitude(u: np.ndarray, psi_d: float, mass: float, g: float, min_vertical: float, out: np.ndarray):
    """(38): thrust and desired roll/pitch from the desired acceleration u_p = (37).

    Guards (docs/design.md §5): u_z + g is kept >= min_vertical > 0; the arcsin argument is clamped to [-1, 1].
    Writes [phi_d, theta_d, psi_d] into out and returns tau_f.
    """
    ux, uy = u[0], u[1]
    uzg = u[2] + g
    if not uzg >= min_vertical:  # also catches NaN
        uzg = min_vertical
    tau_f = mass * math.sqrt(ux * ux + uy * uy + uzg * uzg)
    s, c = math.sin(psi_d), math.cos(psi_d)
    arg = (ux * s - uy * c) * mass / tau_f
    if arg > 1.0:
        arg = 1.0
    elif arg < -1.0:
        arg = -1.0
    out[0] = math.asin(arg)
    out[1] = math.atan2(ux * c + uy * s, uzg)
    out[2] = psi_d
    return tau_f
