"""A hover controller written in the test, flown against ``python -m simbridge --lockstep`` through pymavlink's
SET_ATTITUDE_TARGET: it lifts to 2 m, rolls 0.2 rad from 4 s to 6 s, and levels again. Shared by
tests/test_simbridge_px4.py (the behaviour: what the vehicle did) and bench/bench_lockstep_hover.py (the figure: how
much wall time 10 s of such flight took on this machine)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from scipy.spatial.transform import Rotation

from simbridge.testing import SimbridgeProcess  # sets MAVLINK20 before pymavlink is imported

from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
MASS, G, TMAX = 2.0, 9.8, 30.0  # simbridge's default vehicle: mass kg, gravity m/s^2, full thrust N
MARKS_S = (4.0, 5.9, 10.0)  # flight times (s, the vehicle's clock) of the snapshots returned


def q_ned(roll=0.0, pitch=0.0, yaw=0.0):
    """The FRD-to-NED attitude quaternion [w, x, y, z] of these Euler angles (rad)."""
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    return [w, x, y, z]


@dataclass(frozen=True)
class HoverFlight:
    snapshots: dict  # mark (s, of MARKS_S) -> (ATTITUDE, LOCAL_POSITION_NED) at the first frame at or after it
    yaw0_rad: float  # the heading before arming
    flown_ms: int  # the flight's length on the vehicle's clock
    wall_s: float  # and in wall time (the bench's figure; no test judges it)


def fly_hover(sb: SimbridgeProcess, flight_s: float = 10.0) -> HoverFlight:
    """Arm, OFFBOARD, and fly ``flight_s`` s of lockstep flight from the first frame. Bounded: at most 12 000
    frames, each waited for 2 s."""
    sb.conn.mav.set_attitude_target_send(0, 1, 1, 7, q_ned(), 0, 0, 0, 0.0)
    att, lpn = sb.frame()
    yaw0 = att.yaw
    assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert sb.command(M.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == M.MAV_RESULT_ACCEPTED
    q_level, q_roll = q_ned(0, 0, yaw0), q_ned(0.2, 0, yaw0)
    mav, t_first, snapshots = sb.conn.mav, lpn.time_boot_ms, {}
    wall0 = time.perf_counter()
    for _ in range(12000):
        t = (lpn.time_boot_ms - t_first) / 1000.0
        z, vz = -lpn.z, -lpn.vz
        thrust = MASS * (G + 4.0 * (2.0 - z) - 3.0 * vz) / (TMAX * math.cos(att.roll) * math.cos(att.pitch))
        mav.set_attitude_target_send(0, 1, 1, 7, q_roll if 4.0 <= t < 6.0 else q_level, 0, 0, 0,
                                     min(max(thrust, 0.0), 1.0))
        f = sb.frame()
        assert f is not None, "lockstep answer missing"
        att, lpn = f
        for mark in MARKS_S:
            if mark not in snapshots and lpn.time_boot_ms - t_first >= mark * 1000:
                snapshots[mark] = (att, lpn)
        if lpn.time_boot_ms - t_first >= flight_s * 1000:
            break
    return HoverFlight(snapshots, yaw0, lpn.time_boot_ms - t_first, time.perf_counter() - wall0)
