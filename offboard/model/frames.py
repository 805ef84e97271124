"""The one frames module: paper frame <-> MAVLink frames (docs/design.md §4).

* Paper world frame: x, y horizontal, z up. We take it as ENU (x east, y north, z up), so
  (x, y, z)_NED = (y, x, -z)_ENU.
* Paper body frame: thrust along body +z, i.e. FLU (forward, left, up). MAVLink's body frame is FRD:
  (x, y, z)_FRD = (x, -y, -z)_FLU.
* Paper attitude: ZYX Euler angles Theta = (phi, theta, psi), R_world<-body = Rz(psi) Ry(theta) Rx(phi) (its third
  column is Xi of (3) times m). The paper's "omega" is dTheta/dt (Euler rates); MAVLink ATTITUDE carries body
  rates (p, q, r) in FRD.

Quaternion maths is scipy's :class:`scipy.spatial.transform.Rotation` (Euler -> quaternion written out with scipy's
arithmetic, for speed); MAVLink orders quaternions [w, x, y, z].
"""

from __future__ import annotations

import math

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation


def _rotation():
    """scipy's Rotation, imported when first needed (scipy.spatial costs 0.3 s at start-up, and the hot paths do
    not need it: a warm start stays quick)."""
    from scipy.spatial.transform import Rotation

    return Rotation

__all__ = [
    "enu_to_ned", "ned_to_enu", "flu_to_frd", "frd_to_flu",
    "euler_rates_to_body_rates", "body_rates_to_euler_rates",
    "paper_euler_to_ned_quaternion", "paper_euler_to_ned_wxyz", "ned_quaternion_to_paper_euler",
    "paper_euler_to_ned_euler", "ned_euler_to_paper_euler",
    "paper_rates_to_frd_body_rates", "frd_body_rates_to_paper_rates", "mavlink_state_to_paper",
    "paper_state_to_mavlink", "tilt_at_heading",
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
    dphi, dtheta, dpsi = euler_rate_rad_s[0], euler_rate_rad_s[1], euler_rate_rad_s[2]  # (indexed: unpacking an
    # array ends on a formatted IndexError, ~2 us)
    sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    return np.array([
        dphi - dpsi * sth,
        dtheta * cphi + dpsi * sphi * cth,
        -dtheta * sphi + dpsi * cphi * cth,
    ])


def body_rates_to_euler_rates(euler_rad, body_rate_rad_s) -> np.ndarray:
    """Inverse of :func:`euler_rates_to_body_rates` (singular at theta = +-pi/2, Assumption 3 excludes it)."""
    phi, theta = euler_rad[0], euler_rad[1]
    p, q, r = body_rate_rad_s[0], body_rate_rad_s[1], body_rate_rad_s[2]
    sphi, cphi, cth = math.sin(phi), math.cos(phi), math.cos(theta)
    tth = math.tan(theta)
    return np.array([
        p + q * sphi * tth + r * cphi * tth,
        q * cphi - r * sphi,
        (q * sphi + r * cphi) / cth,
    ])


def tilt_at_heading(phi: float, theta: float, psi: float, psi_to: float) -> tuple[float, float]:
    """The roll and pitch (rad) that point the body z axis where the attitude (phi, theta, psi) points it, at the
    heading ``psi_to`` instead of ``psi``: the same thrust direction, seen from another yaw.

    With R = Rz(psi) Ry(theta) Rx(phi), the body z axis in the world is Rz(psi) v, v = (s_theta c_phi, -s_phi,
    c_theta c_phi). At the heading psi_to it is Rz(psi_to) v' with v' = Rz(psi - psi_to) v, and v' = (s_theta'
    c_phi', -s_phi', c_theta' c_phi') gives phi' = asin(-v'_y), theta' = atan2(v'_x, v'_z). An autopilot's
    attitude loop turns the thrust direction first and the heading after (PX4's mc_att_control reduced attitude,
    ArduPilot's AC_AttitudeControl thrust-vector-and-heading): with the heading still off, its roll and pitch are
    these, not the ones sent. Plain floats (it runs every control step)."""
    sp, cp, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    vx, vy, vz = st * cp, -sp, ct * cp
    d = psi - psi_to
    sd, cd = math.sin(d), math.cos(d)
    wx, wy = cd * vx - sd * vy, sd * vx + cd * vy
    return math.asin(max(-1.0, min(1.0, -wy))), math.atan2(wx, vz)


def _paper_rotation(euler_rad) -> Rotation:
    phi, theta, psi = euler_rad[0], euler_rad[1], euler_rad[2]
    return _rotation().from_euler("ZYX", [psi, theta, phi])


def _ned_frd_rotation(euler_rad) -> Rotation:
    r_enu_flu = _paper_rotation(euler_rad).as_matrix()
    return _rotation().from_matrix(_ENU_TO_NED @ r_enu_flu @ _FLU_TO_FRD)


def _zyx_quaternion_xyzw(yaw: float, pitch: float, roll: float) -> tuple[float, float, float, float]:
    """Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat() (x, y, z, w), the same arithmetic written out:
    scipy composes the elementary quaternions (z, then y, then x, intrinsic) with its ``_compose_quat``, in this
    order of operations, so the result is the same to the last bit (tests/test_frames.py) at a tenth of the cost
    (3 us, not 30: this runs every control step in the attitude output and in simbridge)."""
    hz, hy, hx = 0.5 * yaw, 0.5 * pitch, 0.5 * roll
    sz, cz, sy, cy, sx, cx = math.sin(hz), math.cos(hz), math.sin(hy), math.cos(hy), math.sin(hx), math.cos(hx)
    # p = (0, 0, sz, cz) composed with q = (0, sy, 0, cy): cross(p_v, q_v) = (-sz sy, 0, 0)
    x1 = cz * 0.0 + cy * 0.0 + (0.0 * 0.0 - sz * sy)
    y1 = cz * sy + cy * 0.0 + (sz * 0.0 - 0.0 * 0.0)
    z1 = cz * 0.0 + cy * sz + (0.0 * sy - 0.0 * 0.0)
    w1 = cz * cy - 0.0 * 0.0 - 0.0 * sy - sz * 0.0
    # then with (sx, 0, 0, cx)
    x = w1 * sx + cx * x1 + (y1 * 0.0 - z1 * 0.0)
    y = w1 * 0.0 + cx * y1 + (z1 * sx - x1 * 0.0)
    z = w1 * 0.0 + cx * z1 + (x1 * 0.0 - y1 * sx)
    w = w1 * cx - x1 * sx - y1 * 0.0 - z1 * 0.0
    return x, y, z, w


def paper_euler_to_ned_quaternion(euler_rad) -> np.ndarray:
    """Paper Euler angles -> MAVLink attitude quaternion [w, x, y, z] (rotation NED <- body FRD), w >= 0."""
    return np.array(paper_euler_to_ned_wxyz(float(euler_rad[0]), float(euler_rad[1]), float(euler_rad[2])))


def paper_euler_to_ned_wxyz(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """:func:`paper_euler_to_ned_quaternion` of (phi, theta, psi) rad as a tuple (w, x, y, z): the same arithmetic
    on floats, without the arrays (it runs every step of the attitude output)."""
    x, y, z, w = _zyx_quaternion_xyzw(math.remainder(math.pi / 2 - psi, 2.0 * math.pi), -theta, phi)
    return (w, x, y, z) if w >= 0 else (-w, -x, -y, -z)


def ned_quaternion_to_paper_euler(q_wxyz) -> np.ndarray:
    """MAVLink quaternion [w, x, y, z] (NED <- FRD) -> paper Euler angles (phi, theta, psi)."""
    w, x, y, z = q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]
    yaw, pitch, roll = _rotation().from_quat([x, y, z, w]).as_euler("ZYX")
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


def mavlink_state_to_paper(att, pos, position, velocity, euler, euler_rate) -> None:
    """ATTITUDE ``att`` (roll, pitch, yaw, FRD body rates) and LOCAL_POSITION_NED ``pos`` (x, y, z, vx, vy, vz) ->
    the paper-frame state, written into the four given 3-arrays: :func:`ned_to_enu`, :func:`ned_euler_to_paper_euler`
    and :func:`frd_body_rates_to_paper_rates` with the same arithmetic, on scalars (the service does this every
    step)."""
    position[0], position[1], position[2] = pos[1], pos[0], -pos[2]
    velocity[0], velocity[1], velocity[2] = pos[4], pos[3], -pos[5]
    phi, theta = att[0], -att[1]
    euler[0], euler[1], euler[2] = phi, theta, math.remainder(math.pi / 2 - att[2], 2.0 * math.pi)
    p, q, r = att[3], -att[4], -att[5]  # FRD -> FLU
    sphi, cphi, cth = math.sin(phi), math.cos(phi), math.cos(theta)
    tth = math.tan(theta)
    euler_rate[0] = p + q * sphi * tth + r * cphi * tth
    euler_rate[1] = q * cphi - r * sphi
    euler_rate[2] = (q * sphi + r * cphi) / cth


def paper_state_to_mavlink(x) -> tuple:
    """The plant's 12-vector [p, v, Theta, dTheta/dt] (paper frame) -> ATTITUDE's (roll, pitch, yaw, rollspeed,
    pitchspeed, yawspeed) and LOCAL_POSITION_NED's (x, y, z, vx, vy, vz), one tuple of 12 floats:
    :func:`paper_euler_to_ned_euler`, :func:`paper_rates_to_frd_body_rates` and :func:`enu_to_ned` with the same
    arithmetic, on scalars (simbridge does this every step)."""
    px, py, pz, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi = x.tolist() if hasattr(x, "tolist") else x
    sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    return (phi, -theta, math.remainder(math.pi / 2 - psi, 2.0 * math.pi),
            dphi - dpsi * sth, -(dtheta * cphi + dpsi * sphi * cth), -(-dtheta * sphi + dpsi * cphi * cth),
            py, px, -pz, vy, vx, -vz)
