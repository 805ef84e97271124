"""Paper frame <-> MAVLink frames (docs/design.md §4)."""

import math

import numpy as np
import pytest

from offboard.model import frames


def test_enu_ned_and_flu_frd():
    np.testing.assert_allclose(frames.enu_to_ned([1, 2, 3]), [2, 1, -3])
    np.testing.assert_allclose(frames.ned_to_enu(frames.enu_to_ned([1, 2, 3])), [1, 2, 3])
    np.testing.assert_allclose(frames.flu_to_frd([1, 2, 3]), [1, -2, -3])


def test_yaw_conventions():
    # paper psi = 0 faces +x = east; NED yaw of east is +pi/2
    np.testing.assert_allclose(frames.paper_euler_to_ned_euler([0, 0, 0]), [0, 0, math.pi / 2], atol=1e-12)
    # paper psi = pi/2 faces north: NED yaw 0; paper roll maps to NED roll
    np.testing.assert_allclose(frames.paper_euler_to_ned_euler([0.2, 0, math.pi / 2]), [0.2, 0, 0], atol=1e-12)
    # nose up: paper theta > 0 tilts thrust toward +x (Xi_x = sin(theta) at psi = 0) ... facing east, body x east:
    # tilting thrust forward means nose DOWN in FRD terms: NED pitch = -theta
    rpy = frames.paper_euler_to_ned_euler([0, 0.3, math.pi / 2])
    np.testing.assert_allclose(rpy, [0, -0.3, 0], atol=1e-12)


@pytest.mark.parametrize("e", [[0.1, 0.2, 0.3], [-0.5, 0.4, -2.0], [0.0, 0.0, -math.pi / 4], [1.0, -1.2, 3.0]])
def test_round_trips(e):
    q = frames.paper_euler_to_ned_quaternion(e)
    assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
    np.testing.assert_allclose(frames.ned_quaternion_to_paper_euler(q), e, atol=1e-10)
    np.testing.assert_allclose(frames.ned_euler_to_paper_euler(frames.paper_euler_to_ned_euler(e)), e, atol=1e-10)
    rates = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(frames.body_rates_to_euler_rates(e, frames.euler_rates_to_body_rates(e, rates)),
                               rates, atol=1e-12)
    np.testing.assert_allclose(
        frames.frd_body_rates_to_paper_rates(e, frames.paper_rates_to_frd_body_rates(e, rates)), rates, atol=1e-12)


def test_body_rates_match_the_rotation_derivative():
    """omega_b from W(Theta) dTheta/dt equals the skew part of R^T dR/dt (finite difference)."""
    from scipy.spatial.transform import Rotation

    e0, rates, h = np.array([0.3, -0.4, 1.1]), np.array([0.5, -0.7, 0.9]), 1e-6

    def R(e):
        return Rotation.from_euler("ZYX", [e[2], e[1], e[0]]).as_matrix()

    dR = (R(e0 + h * rates) - R(e0 - h * rates)) / (2 * h)
    S = R(e0).T @ dR
    omega = np.array([S[2, 1], S[0, 2], S[1, 0]])
    np.testing.assert_allclose(frames.euler_rates_to_body_rates(e0, rates), omega, atol=1e-6)


def test_closed_form_euler_map_matches_rotation_matrices():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    for e in rng.uniform([-1.5, -1.5, -3.1], [1.5, 1.5, 3.1], size=(200, 3)):
        yaw, pitch, roll = frames._ned_frd_rotation(e).as_euler("ZYX")
        fast = frames.paper_euler_to_ned_euler(e)
        d = fast - [roll, pitch, yaw]
        d[2] = (d[2] + math.pi) % (2 * math.pi) - math.pi
        assert np.abs(d).max() < 1e-12
        q = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
        np.testing.assert_allclose(frames.ned_euler_to_paper_euler([roll, pitch, yaw]),
                                   frames.ned_quaternion_to_paper_euler([q[3], q[0], q[1], q[2]]), atol=1e-12)


def test_quaternion_matches_the_frame_chain():
    """q of NED <- FRD equals the rotation T_ned_enu R_enu_flu T_flu_frd built from matrices."""
    rng = np.random.default_rng(5)
    for e in rng.uniform([-1.5, -1.5, -3.1], [1.5, 1.5, 3.1], size=(100, 3)):
        x, y, z, w = frames._ned_frd_rotation(e).as_quat()
        q_chain = np.array([w, x, y, z]) * (1 if w >= 0 else -1)
        np.testing.assert_allclose(frames.paper_euler_to_ned_quaternion(e), q_chain, atol=1e-12)


def test_quaternion_is_scipys_to_the_last_bit():
    """The written-out Euler -> quaternion (issue 11: 3 us, not 30) is scipy's composition, operation for operation:
    flights stay bit for bit what they were with Rotation.from_euler."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(11)
    for e in rng.uniform(-7.0, 7.0, size=(20000, 3)):
        roll, pitch, yaw = frames.paper_euler_to_ned_euler(e)
        x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
        want = np.array([w, x, y, z]) if w >= 0 else -np.array([w, x, y, z])
        got = frames.paper_euler_to_ned_quaternion(e)
        assert got.tobytes() == want.tobytes(), e
        wxyz = frames.paper_euler_to_ned_wxyz(*e.tolist())  # (the tuple form the attitude output sends)
        assert type(wxyz) is tuple and np.array(wxyz).tobytes() == want.tobytes(), e


def test_mavlink_state_to_paper_is_the_composed_maps():
    rng = np.random.default_rng(12)
    for v in rng.uniform(-3.0, 3.0, size=(5000, 12)):
        rpy, rates, pos, vel = v[0:3], v[3:6], v[6:9], v[9:12]
        eul = frames.ned_euler_to_paper_euler(rpy)
        want = np.concatenate([frames.ned_to_enu(pos), frames.ned_to_enu(vel), eul,
                               frames.frd_body_rates_to_paper_rates(eul, rates)])
        got = np.zeros((4, 3))
        frames.mavlink_state_to_paper(tuple(v[0:6]), tuple(v[6:12]), *got)
        assert got.ravel().tobytes() == want.tobytes()


def test_paper_state_to_mavlink_is_the_composed_maps():
    rng = np.random.default_rng(13)
    for x in rng.uniform(-3.0, 3.0, size=(5000, 12)):
        want = np.concatenate([frames.paper_euler_to_ned_euler(x[6:9]),
                               frames.paper_rates_to_frd_body_rates(x[6:9], x[9:12]),
                               frames.enu_to_ned(x[0:3]), frames.enu_to_ned(x[3:6])])
        assert np.array(frames.paper_state_to_mavlink(x)).tobytes() == want.tobytes()


def test_tilt_at_heading_points_the_body_z_axis_the_same_way():
    """tilt_at_heading: the same thrust direction (body z in the world, scipy's rotation) at another heading; at the
    same heading, the same roll and pitch."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    for _ in range(200):
        phi, theta = rng.uniform(-1.2, 1.2, 2)
        psi, psi_to = rng.uniform(-math.pi, math.pi, 2)
        a, b = frames.tilt_at_heading(phi, theta, psi, psi_to)
        z_from = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()[:, 2]
        z_to = Rotation.from_euler("ZYX", [psi_to, b, a]).as_matrix()[:, 2]
        np.testing.assert_allclose(z_to, z_from, atol=1e-12)
        np.testing.assert_allclose(frames.tilt_at_heading(phi, theta, psi, psi), (phi, theta), atol=1e-12)
    # the flight that needed it: sent (0.58, -0.56) at yaw 0, the vehicle at yaw -0.25 flew (0.69, -0.39)
    a, b = frames.tilt_at_heading(0.58, -0.56, 0.0, -0.25)
    assert abs(a - 0.696) < 0.002 and abs(b + 0.394) < 0.002
