"""simbridge, personality ardupilot (issue 3): streams only after a request, copter modes, GUIDED_NOGPS takes
SET_ATTITUDE_TARGET, thrust per GUID_OPTIONS, PARAM_* for its parameters, GUID_TIMEOUT levels without a mode
change, refusals FAILED. Plain pymavlink over loopback.
"""

from __future__ import annotations

import math

import pytest
from scipy.spatial.transform import Rotation

from simbridge.testing import SimbridgeProcess

from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
GUIDED_NOGPS, LAND, STABILIZE, BRAKE = 20, 9, 0, 17


def q_ned(roll=0.0, pitch=0.0, yaw=0.0):
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    return [w, x, y, z]


def set_mode(sb, number, base=1):
    return sb.command(M.MAV_CMD_DO_SET_MODE, base, number)


def test_ardupilot_streams_only_after_a_request_modes_params_refusals():
    with SimbridgeProcess(["--personality", "ardupilot", "--no-disturbance"]) as sb:
        hb = sb.heartbeat
        assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == M.MAV_TYPE_QUADROTOR
        assert hb.custom_mode == STABILIZE and hb.base_mode == 81  # STABILIZE | MANUAL_INPUT | CUSTOM
        assert mavutil.mode_string_v10(hb) == "STABILIZE"
        quiet = sb.collect(1.5)
        assert {m.get_type() for m in quiet} <= {"HEARTBEAT", "STATUSTEXT"}, "streamed before being asked"
        # REQUEST_DATA_STREAM: EXTRA1 (ATTITUDE) at 20 Hz
        sb.conn.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 20, 1)
        att = [m.time_boot_ms for m in sb.collect(1.2, {"ATTITUDE"})]
        assert len(att) >= 5 and all(abs((b - a) - 50) <= 1 for a, b in zip(att, att[1:]))
        # SET_MESSAGE_INTERVAL: LOCAL_POSITION_NED at 50 Hz
        assert sb.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 20000).result == M.MAV_RESULT_ACCEPTED
        lpn = sb.recv("LOCAL_POSITION_NED", 2.0)
        assert lpn is not None and (lpn.x, lpn.y, lpn.z) == pytest.approx((1.0, 7.0, 0.0), abs=1e-5)
        sb.conn.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 0, 0)  # stop
        sb.recv("LOCAL_POSITION_NED", 1.0)
        assert not sb.collect(0.5, {"ATTITUDE"})
        # parameters
        sb.conn.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
        pv = sb.recv("PARAM_VALUE", 2.0, condition=lambda m: m.param_id == "GUID_TIMEOUT")
        assert pv is not None and pv.param_value == pytest.approx(3.0)
        sb.conn.mav.param_set_send(1, 1, b"GUID_OPTIONS", 8, M.MAV_PARAM_TYPE_INT32)
        pv = sb.recv("PARAM_VALUE", 2.0, condition=lambda m: m.param_id == "GUID_OPTIONS")
        assert pv is not None and pv.param_value == 8
        sb.conn.mav.param_request_list_send(1, 1)
        names = {m.param_id for m in sb.collect(1.0, {"PARAM_VALUE"})}
        assert {"GUID_OPTIONS", "GUID_TIMEOUT", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN"} <= names
        # modes and refusals: LAND is not armable -> FAILED; no CUSTOM bit -> DENIED; unknown/unsupported -> FAILED
        assert set_mode(sb, LAND).result == M.MAV_RESULT_ACCEPTED
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_FAILED
        # BRAKE (the service's hold): taken, said in the HEARTBEAT, and not armable (mode.h allows_arming false)
        assert set_mode(sb, BRAKE).result == M.MAV_RESULT_ACCEPTED
        hb = sb.recv("HEARTBEAT", 3.0, condition=lambda m: m.custom_mode == BRAKE)
        assert hb is not None and mavutil.mode_string_v10(hb) == "BRAKE"
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_FAILED
        assert set_mode(sb, GUIDED_NOGPS, base=0).result == M.MAV_RESULT_DENIED
        assert set_mode(sb, 99).result == M.MAV_RESULT_FAILED
        assert set_mode(sb, 3).result == M.MAV_RESULT_FAILED  # AUTO: no mission
        sb.conn.mav.set_mode_send(1, 1, GUIDED_NOGPS)  # ArduPilot acks SET_MODE with command = 11
        ack = sb.recv("COMMAND_ACK", 2.0, condition=lambda m: m.command == 11)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        hb = sb.recv("HEARTBEAT", 3.0, condition=lambda m: m.custom_mode == GUIDED_NOGPS)
        assert hb is not None and mavutil.mode_string_v10(hb) == "GUIDED_NOGPS"
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert sb.command(31337).result == M.MAV_RESULT_UNSUPPORTED


def _fly(sb, q, thrust, steps):
    att = lpn = None
    for _ in range(steps):
        sb.conn.mav.set_attitude_target_send(0, 1, 1, 7, q, 0, 0, 0, thrust)
        f = sb.frame()
        assert f is not None
        att, lpn = f
    return att, lpn


def test_ardupilot_guided_nogps_thrust_means_what_guid_options_says():
    with SimbridgeProcess(["--personality", "ardupilot", "--lockstep", "--no-disturbance"]) as sb:
        assert set_mode(sb, GUIDED_NOGPS).result == M.MAV_RESULT_ACCEPTED
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        sb.conn.mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
        att, lpn = sb.frame()
        q = q_ned(0, 0, att.yaw)
        # GUID_OPTIONS = 0: thrust is a climb rate. 0.7 -> (0.7 - 0.5) * 2 * WPNAV_SPEED_UP 2.5 m/s = 1.0 m/s up
        att, lpn = _fly(sb, q, 0.7, 3000)
        assert -lpn.vz == pytest.approx(1.0, abs=0.05)
        att, lpn = _fly(sb, q, 0.5, 2500)  # 0.5 holds altitude (the vertical PI settles in ~2 s)
        assert abs(lpn.vz) < 0.05
        z_hold = -lpn.z
        assert z_hold > 2.0
        # a THROTTLE_IGNORE setpoint is refused by ArduPilot (no period passes)
        sb.conn.mav.set_attitude_target_send(0, 1, 1, 7 | 64, q, 0, 0, 0, 0.5)
        assert sb.frame(timeout=0.4) is None
        # GUID_OPTIONS bit 3: thrust is thrust. 0.5 * 30 N = 15 N < m g = 19.6 N: it sinks
        sb.conn.mav.param_set_send(1, 1, b"GUID_OPTIONS", 8, M.MAV_PARAM_TYPE_INT32)
        assert sb.recv("PARAM_VALUE", 2.0, condition=lambda m: m.param_id == "GUID_OPTIONS") is not None
        att, lpn = _fly(sb, q, 0.5, 500)
        expected_vz_down = (19.6 - 15.0) / 2.0 * 0.5  # m/s after 0.5 s, drag negligible
        assert lpn.vz == pytest.approx(expected_vz_down, rel=0.05)
        hb = sb.recv("HEARTBEAT", 3.0)
        assert hb.custom_mode == GUIDED_NOGPS


def test_ardupilot_guid_timeout_levels_the_vehicle_without_a_mode_change():
    """Real time: roll 0.15 rad in GUIDED_NOGPS, stop sending; after GUID_TIMEOUT (3 s) it is level, same mode."""
    with SimbridgeProcess(["--personality", "ardupilot", "--no-disturbance", "--rate", "ATTITUDE=50",
                           "--rate", "LOCAL_POSITION_NED=50"]) as sb:
        assert set_mode(sb, GUIDED_NOGPS).result == M.MAV_RESULT_ACCEPTED
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        yaw = sb.recv("ATTITUDE", 2.0).yaw
        t0 = None
        att = None
        for _ in range(5000):  # 1 s climb (thrust 0.6 = 0.5 m/s), then 0.5 s rolled at constant altitude
            att = sb.recv("ATTITUDE", 2.0)
            assert att is not None
            t0 = att.time_boot_ms if t0 is None else t0
            t = (att.time_boot_ms - t0) / 1000.0
            roll, thrust = (0.0, 0.6) if t < 1.0 else (0.15, 0.5)
            sb.conn.mav.set_attitude_target_send(0, 1, 1, 7, q_ned(roll, 0, yaw), 0, 0, 0, thrust)
            if t >= 1.5:
                break
        assert att.roll == pytest.approx(0.15, abs=0.02)
        t_stop = att.time_boot_ms
        rolls = {}
        for _ in range(5000):
            a = sb.recv("ATTITUDE", 2.0)
            assert a is not None
            rolls[a.time_boot_ms - t_stop] = a.roll
            if a.time_boot_ms - t_stop > 4000:
                break
        before = [r for dt, r in rolls.items() if 1000 <= dt <= 2800]
        after = [r for dt, r in rolls.items() if dt >= 3800]
        assert before and all(abs(r - 0.15) < 0.02 for r in before), "levelled before GUID_TIMEOUT"
        assert after and all(abs(r) < 0.01 for r in after), "not level after GUID_TIMEOUT"
        hb = sb.recv("HEARTBEAT", 3.0)
        assert hb.custom_mode == GUIDED_NOGPS  # no mode change
        lpn = sb.recv("LOCAL_POSITION_NED", 2.0)
        assert abs(lpn.vz) < 0.3  # climb rate 0 after the timeout
        stats = sb.stop()
    assert stats["guided_timeouts"] == 1
    assert math.isfinite(stats["sim_time_s"])


# ------------------------------------------------------------------- in process: the personalities' setpoint rules

def _in_process(cfg, personality):
    from offboard.mavlink.protocol import CopterMode
    from simbridge.autopilot import make_autopilot
    from simbridge.options import BridgeOptions
    from simbridge.vehicle import SimVehicle

    ap = make_autopilot(SimVehicle(cfg, disturbance=False), BridgeOptions(personality=personality),
                        log=lambda text: None)
    if personality == "ardupilot":
        assert ap.set_copter_mode(CopterMode.GUIDED_NOGPS)
    enc, parser = M.MAVLink(None, 255, 190), M.MAVLink(None, 1, 1)

    def send(type_mask, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), thrust=0.6):
        (msg,) = parser.parse_buffer(enc.set_attitude_target_encode(0, 1, 1, type_mask, list(q), *rates,
                                                                    thrust).pack(enc))
        return ap.handle(msg)

    return ap, send


def test_px4_and_ardupilot_read_set_attitude_target_by_their_own_rules(cfg):
    """The rows of AttitudeTargetRules, seen from outside: quaternion tolerance and normalising, a NaN or ignored yaw
    rate, THROTTLE_IGNORE, partly ignored rates."""
    from simbridge.autopilot import SetpointKind

    px4, px4_send = _in_process(cfg, "px4")
    ap, ap_send = _in_process(cfg, "ardupilot")
    # |q| = 1.05: PX4 normalises it (and counts the clamp), ArduCopter wants unit length within 1e-3
    assert px4_send(7, q=(1.05, 0.0, 0.0, 0.0)) and px4.setpoint.q == (1.0, 0.0, 0.0, 0.0)
    assert px4.setpoint.kind is SetpointKind.ATTITUDE and px4.counters["setpoints_clamped"] == 1
    assert not ap_send(7, q=(1.05, 0.0, 0.0, 0.0)) and ap.counters["setpoints_rejected_invalid"] == 1
    # body rates with a NaN yaw rate: PX4 flies yaw rate 0, ArduCopter refuses
    assert px4_send(128, rates=(0.1, -0.1, math.nan)) and px4.setpoint.kind is SetpointKind.RATES
    assert px4.setpoint.rates_frd[2] == 0.0
    assert not ap_send(128, rates=(0.1, -0.1, math.nan)) and ap.counters["setpoints_rejected_nonfinite"] == 1
    # yaw rate ignored only: PX4 takes roll and pitch rates; ArduCopter wants all three rates or none
    assert px4_send(128 | 4, rates=(0.1, 0.2, 5.0)) and px4.setpoint.rates_frd[2] == 0.0
    assert not ap_send(128 | 4, rates=(0.1, 0.2, 5.0)) and ap.counters["setpoints_rejected_invalid"] == 2
    # THROTTLE_IGNORE: PX4 keeps the last thrust, ArduCopter refuses
    px4_send(7, thrust=0.25)
    assert px4_send(7 | 64, thrust=0.75) and px4.setpoint.thrust == 0.25
    assert not ap_send(7 | 64) and ap.counters["setpoints_rejected_invalid"] == 3
    # a thrust below 0: clamped to 0 by both (ArduCopter allows -1 only with GUID_OPTIONS bit 3)
    assert px4_send(7, thrust=-0.5) and px4.setpoint.thrust == 0.0
    assert ap_send(7, thrust=-0.5) and ap.setpoint.thrust == 0.0
    ap.params["GUID_OPTIONS"][0] = 8.0
    assert ap_send(7, thrust=-0.5) and ap.setpoint.thrust == -0.5


def test_mode_tables_use_the_shared_wire_vocabulary():
    """The personalities' tables are keyed by the protocol's enums, and what a mode does is a Behaviour."""
    from offboard.mavlink.protocol import CopterMode, PX4Mode
    from simbridge.autopilot import ArduPilotAutopilot, Behaviour, PX4Autopilot

    assert all(isinstance(m, PX4Mode) for m in PX4Autopilot.MODE_BEHAVIOUR)
    assert all(isinstance(m, CopterMode) for m in ArduPilotAutopilot.MODE_BEHAVIOUR)
    for cls in (PX4Autopilot, ArduPilotAutopilot):
        assert all(isinstance(b, Behaviour) for b in cls.MODE_BEHAVIOUR.values())
        assert cls.BOOT_MODE in cls.MODE_BEHAVIOUR
    assert ArduPilotAutopilot.MODE_BEHAVIOUR[CopterMode.GUIDED_NOGPS] is Behaviour.OFFBOARD
    # the service's hand-back holds (BRAKE by default, LOITER by choice) both hold position with no pilot here
    assert ArduPilotAutopilot.MODE_BEHAVIOUR[CopterMode.BRAKE] is Behaviour.HOLD
    assert ArduPilotAutopilot.MODE_BEHAVIOUR[CopterMode.LOITER] is Behaviour.HOLD
    assert PX4Autopilot.MODE_BEHAVIOUR[PX4Mode.OFFBOARD] is Behaviour.OFFBOARD
    assert ArduPilotAutopilot.ARMABLE == {CopterMode.STABILIZE, CopterMode.GUIDED, CopterMode.LOITER,
                                          CopterMode.GUIDED_NOGPS}
