"""The one frames module: paper frame <-> MAVLink frames (DESIGN 4).

* Paper world frame: x, y horizontal, z up. We take it as ENU (x east, y north, z up), so
  (x, y, z)_NED = (y, x, -z)_ENU.
* Paper body frame: thrust along body +z, i.e. FLU (forward, left, up). MAVLink's body frame is FRD:
  (x, y, z)_FRD = (x, -y, -z)_FLU.
* Paper attitude: ZYX Euler angles Theta = (phi, theta, psi), R_world<-body = Rz(psi) Ry(theta) Rx(phi) (its third
  column is Xi of (3) times m). The paper's "omega" is dTheta/dt (Euler rates); MAVLink ATTITUDE carries body
  rates (p, q, r) in FRD.

Quaternion maths is scipy's :class:`scipy.spatial.transform.Rotation`; MAVLink orders quaternions [w, x, y, z].
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "enu_to_ned", "ned_to_enu", "flu_to_frd", "frd_to_flu",
    "euler_rates_to_body_rates", "body_rates_to_euler_rates",
    "paper_euler_to_ned_quaternion", "ned_quaternion_to_paper_euler",
    "paper_euler_to_ned_euler", "ned_euler_to_paper_euler",
    "paper_rates_to_frd_body_rates", "frd_body_rates_to_paper_rates",
]

_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # its own inverse
_FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])  # its own inverse


def enu_to_ned(v) -> np.ndarray:
    """World vector, paper/ENU -> NED: (x, y, z)_NED = (y, x, -z)_ENU."""
    v = np.asarray(v, dtype=float)
    return np.array([v[1], v[0], -v[2]])


ned_to_enu = enu_to_ned  # the map is an involution


def flu_to_frd(v) -> np.ndarray:
    """Body vector, FLU -> FRD."""
    v = np.asarray(v, dtype=float)
    return np.array([v[0], -v[1], -v[2]])


frd_to_flu = flu_to_frd


def euler_rates_to_body_rates(euler_rad, euler_rate_rad_s) -> np.ndarray:
    """ZYX kinematics: body rates (FLU, p q r) from Euler rates: omega_b = W(phi, theta) dTheta/dt."""
    phi, theta = euler_rad[0], euler_rad[1]
    dphi, dtheta, dpsi = euler_rate_rad_s
    sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    return np.array([
        dphi - dpsi * sth,
        dtheta * cphi + dpsi * sphi * cth,
        -dtheta * sphi + dpsi * cphi * cth,
    ])


def body_rates_to_euler_rates(euler_rad, body_rate_rad_s) -> np.ndarray:
    """Inverse of :func:`euler_rates_to_body_rates` (singular at theta = +-pi/2, Assumption 3 excludes it)."""
    phi, theta = euler_rad[0], euler_rad[1]
    p, q, r = body_rate_rad_s
    sphi, cphi, cth = math.sin(phi), math.cos(phi), math.cos(theta)
    tth = math.tan(theta)
    return np.array([
        p + q * sphi * tth + r * cphi * tth,
        q * cphi - r * sphi,
        (q * sphi + r * cphi) / cth,
    ])


def _paper_rotation(euler_rad) -> Rotation:
    phi, theta, psi = euler_rad
    return Rotation.from_euler("ZYX", [psi, theta, phi])


def _ned_frd_rotation(euler_rad) -> Rotation:
    r_enu_flu = _paper_rotation(euler_rad).as_matrix()
    return Rotation.from_matrix(_ENU_TO_NED @ r_enu_flu @ _FLU_TO_FRD)


def paper_euler_to_ned_quaternion(euler_rad) -> np.ndarray:
    """Paper Euler angles -> MAVLink attitude quaternion [w, x, y, z] (rotation NED <- body FRD), w >= 0."""
    roll, pitch, yaw = paper_euler_to_ned_euler(euler_rad)
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q


def ned_quaternion_to_paper_euler(q_wxyz) -> np.ndarray:
    """MAVLink quaternion [w, x, y, z] (NED <- FRD) -> paper Euler angles (phi, theta, psi)."""
    w, x, y, z = q_wxyz
    yaw, pitch, roll = Rotation.from_quat([x, y, z, w]).as_euler("ZYX")
    return ned_euler_to_paper_euler((roll, pitch, yaw))


def paper_euler_to_ned_euler(euler_rad) -> np.ndarray:
    """Paper Euler -> MAVLink ATTITUDE (roll, pitch, yaw), ZYX about NED/FRD axes.

    Closed form of R_ned_frd = T R_enu_flu T_b (checked against scipy in tests/test_frames.py):
    roll = phi, pitch = -theta, yaw = pi/2 - psi (wrapped to [-pi, pi] by ``math.remainder``). Cheap enough for every
    control step.
    """
    return np.array([euler_rad[0], -euler_rad[1], math.remainder(math.pi / 2 - euler_rad[2], 2.0 * math.pi)])


def ned_euler_to_paper_euler(rpy_rad) -> np.ndarray:
    """MAVLink (roll, pitch, yaw) -> paper Euler (phi, theta, psi); inverse of :func:`paper_euler_to_ned_euler`."""
    return np.array([rpy_rad[0], -rpy_rad[1], math.remainder(math.pi / 2 - rpy_rad[2], 2.0 * math.pi)])


def paper_rates_to_frd_body_rates(euler_rad, euler_rate_rad_s) -> np.ndarray:
    """Paper Euler rates -> MAVLink body rates (rollspeed, pitchspeed, yawspeed) in FRD."""
    return flu_to_frd(euler_rates_to_body_rates(euler_rad, euler_rate_rad_s))


def frd_body_rates_to_paper_rates(euler_rad, body_rate_frd_rad_s) -> np.ndarray:
    """MAVLink FRD body rates -> paper Euler rates."""
    return body_rates_to_euler_rates(euler_rad, frd_to_flu(body_rate_frd_rad_s))
