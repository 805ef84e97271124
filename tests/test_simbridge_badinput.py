"""simbridge: bad input changes nothing (issue 3). Garbage datagrams, wrong target ids, NaN/inf setpoints and, with
signing, unsigned or wrongly signed commands and setpoints. Lockstep makes "changes nothing" exact: a setpoint that
reaches the plant advances the vehicle's clock by one period; one that is refused does not.
"""

from __future__ import annotations

import hashlib
import math
import random
import socket
import time

from simbridge.testing import SimbridgeProcess

from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink


def _raw_socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def _no_frame(sb, wait=0.4):
    return sb.frame(timeout=wait) is None


def test_garbage_wrong_targets_and_nan_setpoints_change_nothing():
    with SimbridgeProcess(["--lockstep"]) as sb:
        mav = sb.conn.mav
        mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
        att, lpn = sb.frame()
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert sb.command(M.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == M.MAV_RESULT_ACCEPTED
        for _ in range(300):  # lift off a little on a valid stream
            mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.8)
            att, lpn = sb.frame()
        t_before, z_before = lpn.time_boot_ms, lpn.z
        vehicle = sb.vehicle_address

        # garbage datagrams, from another socket and from the client's own
        rng = random.Random(3)
        other = _raw_socket()
        try:
            good = mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.8).pack(mav)
            bad_crc = bytearray(good)
            bad_crc[-1] ^= 0xFF
            junk = [bytes(rng.getrandbits(8) for _ in range(n)) for n in (1, 7, 40, 300)]
            junk += [good[:9], bytes(bad_crc), b"\xfd" + bytes(20), b"\xfe\x05" + bytes(3)]
            for j in junk:
                other.sendto(j, vehicle)
                sb.conn.port.sendto(j, vehicle)
        finally:
            other.close()
        assert _no_frame(sb)  # nothing that reached it advanced the plant

        # setpoints for another system or component
        mav.set_attitude_target_send(0, 2, 1, 7, [1, 0, 0, 0], 0, 0, 0, 1.0)
        mav.set_attitude_target_send(0, 1, 42, 7, [1, 0, 0, 0], 0, 0, 0, 1.0)
        mav.set_actuator_control_target_send(0, 0, 7, 1, [1, 1, 1, 1, 0, 0, 0, 0])
        assert _no_frame(sb)
        # NaN / inf in every field a setpoint has, and malformed ones
        nan, inf = math.nan, math.inf
        mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, nan)
        mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, inf)
        mav.set_attitude_target_send(0, 1, 1, 7, [nan, 0, 0, 0], 0, 0, 0, 0.7)
        mav.set_attitude_target_send(0, 1, 1, 128, [1, 0, 0, 0], nan, 0, 0, 0.7)
        mav.set_attitude_target_send(0, 1, 1, 7, [0.1, 0, 0, 0], 0, 0, 0, 0.7)      # far from unit
        mav.set_attitude_target_send(0, 1, 1, 128 | 7, [1, 0, 0, 0], 0, 0, 0, 0.7)  # nothing to control
        mav.set_actuator_control_target_send(0, 0, 1, 1, [nan, 0, 0, 0.7, 0, 0, 0, 0])
        mav.set_actuator_control_target_send(0, 0, 1, 1, [0, 0, 0, -inf, 0, 0, 0, 0])
        mav.set_actuator_control_target_send(0, 3, 1, 1, [0, 0, 0, 0.7, 0, 0, 0, 0])  # group 3
        assert _no_frame(sb)
        assert sb.statustexts("setpoint rejected")
        # commands for another vehicle change nothing either
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196, target=(9, 1), timeout=0.5) is None

        # still alive, same state, and the next valid setpoint advances exactly one period
        mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.6533)
        att, lpn = sb.frame()
        assert lpn.time_boot_ms == t_before + 1
        assert abs(lpn.z - z_before) < 0.01
        hb = sb.recv("HEARTBEAT", 3.0)
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == 6 << 16
        # out of range (finite) is clamped and counted, and does reach the plant
        mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 5.0)
        assert sb.frame() is not None
        stats = sb.stop()
    assert stats["setpoints_rejected_nonfinite"] == 6
    assert stats["setpoints_rejected_invalid"] == 3
    assert stats["setpoints_other_target"] == 3
    assert stats["setpoints_clamped"] >= 1
    assert stats["commands_other_target"] == 1
    assert stats["bad_datagrams"] >= 10


def test_signing_ignores_unsigned_and_wrongly_signed_commands_and_setpoints(tmp_path):
    key = hashlib.sha256(b"simbridge test key").digest()
    key_file = tmp_path / "key.bin"
    key_file.write_bytes(key)
    with SimbridgeProcess(["--lockstep", "--signing-key", str(key_file)], signing_key=key) as sb:
        hb = sb.recv("HEARTBEAT", 3.0)
        assert hb._signed, "outgoing packets are signed"
        vehicle = sb.vehicle_address
        mav = sb.conn.mav
        # the signed client flies it
        mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
        att, lpn = sb.frame()
        t0 = lpn.time_boot_ms
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        # an unsigned and a wrongly signed client: their commands and setpoints are ignored
        intruders = []
        for k in (None, hashlib.sha256(b"wrong key").digest()):
            c = mavutil.mavlink_connection(f"udpout:{vehicle[0]}:{vehicle[1]}", source_system=254,
                                           source_component=190)
            if k is not None:
                c.setup_signing(k, sign_outgoing=True)
            intruders.append(c)
        try:
            for c in intruders:
                c.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
                c.mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 1.0)
                c.mav.set_mode_send(1, 1, 6 << 16)
            assert _no_frame(sb)  # no setpoint of theirs advanced the plant
            assert sb.statustexts("unsigned/badly signed")
            hb = sb.recv("HEARTBEAT", 3.0)
            assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "an unsigned DISARM got through"
            assert hb.custom_mode != 6 << 16
        finally:
            for c in intruders:
                c.close()
        # the signed client still drives it
        mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
        att, lpn = sb.frame()
        assert lpn.time_boot_ms == t0 + 1
        stats = sb.stop()
    assert stats["signature_rejected"] == 6
    assert stats["signature_rejected_by_msg_id"] == {"76": 2, "82": 2, "11": 2}


def test_sys_status_errors_comm_counts_the_links_bad_datagrams(cfg):
    """SYS_STATUS errors_comm is the link's bad-datagram count (it read a key the autopilot never had: always 0)."""
    from simbridge.bridge import SimBridge
    from simbridge.options import BridgeOptions

    bridge = SimBridge(BridgeOptions(), cfg)
    other = _raw_socket()
    try:
        assert bridge.autopilot.build("SYS_STATUS").errors_comm == 0
        for junk in (b"\xfd" + bytes(20), b"\xfe\x05" + bytes(3), bytes(range(40))):
            other.sendto(junk, bridge.address)
        deadline = time.monotonic() + 5.0
        while bridge.link.counters["bad_datagrams"] < 3 and time.monotonic() < deadline:
            bridge.link.poll(0.1)
        bad = bridge.link.counters["bad_datagrams"]
        assert bad >= 3
        assert bridge.autopilot.build("SYS_STATUS").errors_comm == bad
    finally:
        other.close()
        bridge.link.close()


def test_thrust_body_set_without_the_field_is_refused_not_a_crash(cfg):
    """PX4 reads thrust_body when type_mask has THRUST_BODY_SET (32); pymavlink 2.4.50's dialect has no such field,
    and reading it raised AttributeError, which ended the simbridge process. Now it is a counted refusal."""
    from simbridge.autopilot import make_autopilot
    from simbridge.options import BridgeOptions
    from simbridge.vehicle import SimVehicle

    ap = make_autopilot(SimVehicle(cfg, disturbance=False), BridgeOptions(), log=lambda text: None)
    enc, parser = M.MAVLink(None, 255, 190), M.MAVLink(None, 1, 1)
    for tm in (7 | 32, 128 | 32):
        (msg,) = parser.parse_buffer(enc.set_attitude_target_encode(0, 1, 1, tm, [1, 0, 0, 0], 0, 0, 0, 0.7).pack(enc))
        assert ap.handle(msg) is False
    assert ap.counters["setpoints_rejected_invalid"] == 2 and ap.counters["setpoints_accepted"] == 0
    (msg,) = parser.parse_buffer(enc.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.7).pack(enc))
    assert ap.handle(msg) is True  # the next plain setpoint is taken
