"""The motion-capture relay's pose (tests/sitl_mocap.py), from synthetic truth: no PX4 is started. The frame
(north-east-down about the first sample, projected as the judge and EKF2 project), the attitude passed through, the
noise and the covariance it declares, the message PX4 routes to EKF2, and the boot parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sitl_mocap
from simbridge.testing import free_udp_port
from sitl_truth import PX4_EARTH_RADIUS_M
from offboard.mavlink.protocol import M

LAT0, LON0, ALT0_MM = 47.397742, 8.545594, 488000  # SIH's default home (SIH_LOC_LAT0 / LON0), 488 m


class Hil:
    """A HIL_STATE_QUATERNION as PX4 sends it: lat / lon in degE7, alt in mm, quaternion w, x, y, z."""

    def __init__(self, north_m=0.0, east_m=0.0, up_m=0.0, q=(1.0, 0.0, 0.0, 0.0)):
        self.lat = round((LAT0 + math.degrees(north_m / PX4_EARTH_RADIUS_M)) * 1e7)
        self.lon = round((LON0 + math.degrees(east_m / (PX4_EARTH_RADIUS_M * math.cos(math.radians(LAT0))))) * 1e7)
        self.alt = round(ALT0_MM + up_m * 1000.0)
        self.attitude_quaternion = list(q)


@pytest.fixture
def relay(tmp_path):
    r = sitl_mocap.MocapRelay(15, tmp_path, seed=3, noise_m=0.0, noise_rad=0.0,  # (not started: no thread)
                              ports_=(free_udp_port(), free_udp_port()))
    yield r
    r.stop()


def test_the_pose_is_north_east_down_about_the_first_sample(relay):
    first = relay.odometry(Hil())
    assert (first.x, first.y, first.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    yaw90 = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    m = relay.odometry(Hil(north_m=3.0, east_m=-2.0, up_m=1.5, q=yaw90))
    assert m.x == pytest.approx(3.0, abs=0.02) and m.y == pytest.approx(-2.0, abs=0.02)  # (degE7: 1.1 cm)
    assert m.z == pytest.approx(-1.5, abs=1e-3)  # down
    assert np.allclose(m.q, yaw90, atol=1e-6)
    assert m.frame_id == M.MAV_FRAME_LOCAL_NED and m.child_frame_id == M.MAV_FRAME_BODY_FRD
    assert m.estimator_type == M.MAV_ESTIMATOR_TYPE_VISION  # (MOCAP goes where EKF2 does not read)
    assert all(math.isnan(v) for v in (m.vx, m.vy, m.vz, m.rollspeed))  # pose only
    assert relay.sent == 2


def test_the_noise_is_what_the_covariance_says(tmp_path):
    r = sitl_mocap.MocapRelay(15, tmp_path, seed=5, noise_m=0.005, noise_rad=0.005,
                              ports_=(free_udp_port(), free_udp_port()))
    try:
        r.odometry(Hil())
        poses = [r.odometry(Hil(north_m=1.0)) for _ in range(2000)]
    finally:
        r.stop()
    xs = np.array([[p.x, p.y, p.z] for p in poses])
    assert np.allclose(xs.mean(axis=0), [1.0, 0.0, 0.0], atol=0.012)
    assert np.allclose(xs.std(axis=0), 0.005, rtol=0.1)
    qs = np.array([p.q for p in poses])
    assert np.allclose(np.linalg.norm(qs, axis=1), 1.0, atol=1e-6)
    angle = 2 * np.arccos(np.clip(np.abs(qs[:, 0]), 0, 1))
    assert 0.004 < np.median(angle) < 0.02  # a few mrad about a random axis
    cov = poses[0].pose_covariance
    assert cov[0] == cov[6] == cov[11] == pytest.approx(0.005 ** 2)
    assert cov[15] == cov[18] == cov[20] == pytest.approx(0.005 ** 2)


def test_the_boot_parameters_turn_ekf2_to_the_pose():
    env = sitl_mocap.boot_env({"KEEP": "1"})
    assert env["KEEP"] == "1"
    assert env["PX4_PARAM_EKF2_EV_CTRL"] == "11" and env["PX4_PARAM_EKF2_HGT_REF"] == "3"
    for off in ("GPS_CTRL", "BARO_CTRL", "RNG_CTRL"):
        assert env[f"PX4_PARAM_EKF2_{off}"] == "0"
    assert env["PX4_PARAM_EKF2_MAG_TYPE"] == "5"
    assert sitl_mocap.ports(2) == (19412, 19452)
