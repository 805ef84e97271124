"""Setpoint limits as PX4's multicopter position controller keeps them (issue 20): pure math, no I/O.

What an autopilot's own position controller never asks of its attitude loop, the service must not ask either. PX4
(PX4/PX4-Autopilot ``src/modules/mc_pos_control/``) keeps these on every attitude setpoint it makes:

* **tilt**: ``PositionControl::_accelerationControl`` tilts the body z axis at most MPC_TILTMAX_AIR from the
  vertical (``ControlMath::limitTilt``), keeping the vertical thrust the acceleration asks for (the collective is
  divided by cos(tilt)), so the horizontal part gives way;
* **thrust range**: the collective at least MPC_THR_MIN (``collective_thrust = min(collective_thrust,
  -_lim_thr_min)``, NED), at most MPC_THR_MAX;
* **priority**: ``PositionControl::_velocityControl``, "Prioritize vertical control while keeping a horizontal
  margin": the horizontal thrust first gets up to MPC_THR_XY_MARG, the vertical then what MPC_THR_MAX leaves of that
  (sqrt(MPC_THR_MAX^2 - min(|T_xy|, MPC_THR_XY_MARG)^2)), the horizontal the rest (sqrt(MPC_THR_MAX^2 - T_z^2)).
  (The issue calls it "horizontal before vertical"; PX4's order is this one: a horizontal margin, then vertical,
  then horizontal. The pieces are ``px4_pos.limit_tilt`` and ``px4_pos.limit_thrust``, the px4-pos yardstick's own.)
* **body rates**: mc_att_control clamps its rate setpoint to MC_ROLLRATE_MAX / MC_PITCHRATE_MAX (220 deg/s), and
  the position controller's yaw setpoint moves at most MPC_YAWRAUTO_MAX (60 deg/s in
  ``multicopter_autonomous_params.yaml``); the body rates we send (the ``rates`` output, and the feed-forward of the
  ``attitude`` output) are clamped to these.

Readings (OURS):

* The thrust vector is the one of (38), m (u_x, u_y, u_z + g) in the paper frame (z up): PX4 with
  MPC_ACC_DECOUPLE = 0 (the tilt follows the whole acceleration, as (38) does). Normalised thrust 1 is the model's
  ``thrust_max_N``.
* After the priority step the tilt is limited once more and the collective raised to MPC_THR_MIN once more along
  its direction, so that the result is within every limit for any parameters the schema admits (PX4's margin
  step can tilt the vector when MPC_THR_XY_MARG > sin MPC_TILTMAX_AIR; with the stock values it never does).
* A non-finite input gives ``fallback`` (the caller's hover thrust, straight up), clamped to the thrust range.

Guarantees, for every input including NaN, inf and huge values (``tests/test_setpoint_limits.py``, by property):
the result is finite, its tilt is at most ``tilt_max``, its magnitude within [thr_min, thr_max] thrust_max_N, each
body rate within its limit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ..jit import jitable
from .px4_pos import limit_thrust, limit_tilt

__all__ = ["SetpointLimits", "limit_force", "allocate_saturated", "limit_body_rates", "force_to_euler",
           "euler_to_force_direction", "tilt_of_euler", "limits_from_config"]


class SetpointLimits(NamedTuple):
    """The limits as the kernels take them (a value bundle); built from ``[setpoint]`` by :func:`limits_from_config`."""

    enabled: bool
    tilt_max_rad: float  # MPC_TILTMAX_AIR
    thrust_min: float  # MPC_THR_MIN, normalised (of thrust_max_N)
    thrust_max: float  # MPC_THR_MAX, normalised
    thrust_xy_margin: float  # MPC_THR_XY_MARG, normalised
    thrust_max_N: float  # the model's thrust_max_N: normalised thrust 1
    roll_rate_max_rad_s: float  # MC_ROLLRATE_MAX
    pitch_rate_max_rad_s: float  # MC_PITCHRATE_MAX
    yaw_rate_max_rad_s: float  # MPC_YAWRAUTO_MAX


def limits_from_config(setpoint, thrust_max_N: float) -> SetpointLimits:
    """:class:`SetpointLimits` of a ``[setpoint]`` section (``config_schema.SetpointConfig``) and the model's
    thrust_max_N."""
    return SetpointLimits(bool(setpoint.limits), float(setpoint.tilt_max_rad), float(setpoint.thrust_min),
                          float(setpoint.thrust_max), float(setpoint.thrust_xy_margin), float(thrust_max_N),
                          float(setpoint.roll_rate_max_rad_s), float(setpoint.pitch_rate_max_rad_s),
                          float(setpoint.yaw_rate_max_rad_s))


@jitable
def _tilt_clip(tx: float, ty: float, tz: float, tilt_max: float):
    """The horizontal part scaled down so that the tilt is at most tilt_max, the vertical kept (tz > 0)."""
    nxy = math.hypot(tx, ty)
    xy_max = tz * math.tan(tilt_max)
    if nxy > xy_max:
        s = xy_max / nxy
        return tx * s, ty * s, tz
    return tx, ty, tz


@jitable
def limit_force(fx: float, fy: float, fz: float, fallback_N: float, lim: SetpointLimits):
    """The thrust vector (N, paper frame, z up) within the limits, in PX4's order (module docstring): tilt (the
    vertical kept), MPC_THR_MIN, the priority step (MPC_THR_XY_MARG, MPC_THR_MAX), then tilt and MPC_THR_MIN once
    more. Returns (fx, fy, fz) in N."""
    tmax_N = lim.thrust_max_N
    thr_min, thr_max = lim.thrust_min, lim.thrust_max
    if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
        f = fallback_N / tmax_N
        if not math.isfinite(f):
            f = thr_min
        f = min(max(f, thr_min), thr_max)
        return 0.0, 0.0, f * tmax_N
    # normalised; scaled by its largest component first so that no square overflows
    big = max(abs(fx), abs(fy), abs(fz))
    if big == 0.0:
        return 0.0, 0.0, thr_min * tmax_N
    ux, uy, uz = fx / big, fy / big, fz / big
    n = math.sqrt(ux * ux + uy * uy + uz * uz)
    bx, by, bz = ux / n, uy / n, uz / n
    if not bz >= math.cos(lim.tilt_max_rad):  # ControlMath::limitTilt (only where it bites: its corner case for a
        bx, by, bz = limit_tilt(bx, by, bz, lim.tilt_max_rad)  # near-vertical vector would turn a small tilt)
    # the collective that keeps the vertical demand (PX4: thrust_ned_z / cos(tilt)), at least MPC_THR_MIN
    tz_demand = fz / tmax_N
    collective = tz_demand / bz if tz_demand > 0.0 else 0.0
    if not collective >= thr_min:
        collective = thr_min
    if collective > 4.0 * thr_max:  # (a huge demand: the priority step below takes it to MPC_THR_MAX anyway)
        collective = 4.0 * thr_max
    tx, ty, tz = limit_thrust(bx * collective, by * collective, bz * collective, thr_max, lim.thrust_xy_margin)
    # once more (module docstring): tilt, then MPC_THR_MIN along the direction
    tx, ty, tz = _tilt_clip(tx, ty, tz, lim.tilt_max_rad)
    norm = math.sqrt(tx * tx + ty * ty + tz * tz)
    if norm < thr_min:
        if norm > 0.0:
            s = thr_min / norm
            tx, ty, tz = tx * s, ty * s, tz * s
        else:
            tx, ty, tz = 0.0, 0.0, thr_min
    elif norm > thr_max:
        s = thr_max / norm
        tx, ty, tz = tx * s, ty * s, tz * s
    return tx * tmax_N, ty * tmax_N, tz * tmax_N


@jitable
def allocate_saturated(fx: float, fy: float, fz: float, thrust_max_N: float, margin: float):
    """A thrust vector (N, paper frame, z up, fz > 0) longer than ``thrust_max_N`` brought within it by PX4's
    position controller's allocation (``limit_thrust``, PositionControl::_velocityControl: the horizontal first up
    to ``margin`` of thrust_max, then the vertical, then the horizontal what is left), not clipped along its
    direction as (4) does ([controller] saturation_allocation, OURS; docs/results/stress-simplex.md section 10).
    Returns (fx, fy, fz, the magnitude before, N); a vector within thrust_max (or non-finite) comes back as it is,
    with NaN for the magnitude. At exactly thrust_max the two allocations agree: the change is continuous."""
    tx, ty, tz = fx / thrust_max_N, fy / thrust_max_N, fz / thrust_max_N
    big = max(abs(tx), abs(ty), abs(tz))  # (scaled first: no square overflows)
    n = big * math.sqrt((tx / big) ** 2 + (ty / big) ** 2 + (tz / big) ** 2) if big > 0.0 else 0.0
    if not n > 1.0:
        return fx, fy, fz, math.nan
    tx, ty, tz = limit_thrust(tx, ty, tz, 1.0, margin)  # (no square of a component: no overflow)
    return tx * thrust_max_N, ty * thrust_max_N, tz * thrust_max_N, n * thrust_max_N


@jitable
def limit_body_rates(p: float, q: float, r: float, lim: SetpointLimits):
    """FRD body rates clamped to MC_ROLLRATE_MAX, MC_PITCHRATE_MAX and MPC_YAWRAUTO_MAX; a non-finite one is 0."""
    rp, rq, rr = lim.roll_rate_max_rad_s, lim.pitch_rate_max_rad_s, lim.yaw_rate_max_rad_s
    p = min(max(p, -rp), rp) if math.isfinite(p) else 0.0
    q = min(max(q, -rq), rq) if math.isfinite(q) else 0.0
    r = min(max(r, -rr), rr) if math.isfinite(r) else 0.0
    return p, q, r


@jitable
def euler_to_force_direction(phi: float, theta: float, psi: float):
    """The unit body z axis in the paper frame of the ZYX attitude (phi, theta, psi): the direction of the thrust
    that (38) turns into that attitude."""
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), \
        math.sin(psi)
    return cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf


@jitable
def force_to_euler(fx: float, fy: float, fz: float, psi: float):
    """(38) on a thrust vector: (phi_d, theta_d) of the attitude whose body z is along (fx, fy, fz) (fz > 0) at
    heading psi: phi = asin((f_x sin psi - f_y cos psi) / |f|), theta = atan2(f_x cos psi + f_y sin psi, f_z)."""
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    s, c = math.sin(psi), math.cos(psi)
    arg = (fx * s - fy * c) / n if n > 0.0 else 0.0
    arg = min(max(arg, -1.0), 1.0)
    return math.asin(arg), math.atan2(fx * c + fy * s, fz)


@jitable
def tilt_of_euler(phi: float, theta: float) -> float:
    """The angle between the body z axis and the vertical of a ZYX attitude: acos(cos phi cos theta)."""
    return math.acos(min(max(math.cos(phi) * math.cos(theta), -1.0), 1.0))
