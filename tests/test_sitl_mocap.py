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


def test_junk_on_the_relays_port_is_dropped_and_the_truth_still_flows(tmp_path):
    """The relay's loopback port is open to any sender: junk, a truncated frame, another message and a flood of
    them are dropped without a pose or an error; a HIL_STATE_QUATERNION among them still comes out as ODOMETRY."""
    import socket
    import time

    from pymavlink.dialects.v20 import common

    listen, px4 = free_udp_port(), free_udp_port()
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", px4))
    sink.settimeout(20.0)  # (pymavlink's robust parsing of a kilobyte of junk takes tens of ms a datagram)
    r = sitl_mocap.MocapRelay(15, tmp_path, seed=1, ports_=(listen, px4))
    r.rate_set = 0  # (no PX4 shell to raise the stream's rate: not asked)
    r.start()
    mav = common.MAVLink(None, srcSystem=1, srcComponent=1)
    src = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        hb = mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav)
        for junk in (b"", b"\x00" * 300, b"\xfd\x09", hb[:-3], hb, bytes(range(256)) * 4):
            for _ in range(20):
                src.sendto(junk, ("127.0.0.1", listen))
        h = Hil(north_m=1.0)
        msg = mav.hil_state_quaternion_encode(0, h.attitude_quaternion, 0, 0, 0, h.lat, h.lon, h.alt, 0, 0, 0,
                                              0, 0, 0, 0, 0)
        src.sendto(msg.pack(mav), ("127.0.0.1", listen))
        data, _ = sink.recvfrom(4096)
        out = common.MAVLink(None).parse_buffer(data)
        assert [m.get_type() for m in out] == ["ODOMETRY"]
        deadline = time.monotonic() + 5.0
        while r.truth_seen < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert r.truth_seen == 1 and r.sent == 1 and r.errors == 0
    finally:
        src.close()
        sink.close()
        r.stop()
