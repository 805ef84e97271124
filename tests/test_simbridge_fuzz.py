"""Bounded fuzz of simbridge (issue 10): seeded hostile MAVLink (:mod:`mavlink_fuzz`), in process through every
handler and builder, and over loopback to a lockstep simbridge process. Lockstep makes "nothing moved" exact: a
setpoint that reaches the plant advances the vehicle's clock by one period, a refused one does not.

Each process test sends a few thousand datagrams in chunks, each chunk closed by a TIMESYNC barrier (simbridge
answers in order, so every datagram before it has been handled), and takes seconds.
"""

from __future__ import annotations

import hashlib
import random
import socket

import pytest
from mavlink_fuzz import FuzzTraffic

from simbridge.testing import SimbridgeProcess

from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
CHUNKS, CHUNK = 12, 250  # 3000 datagrams a run
BARRIER = 0x5A5A_0000_0000


def _barrier(sb, k: int) -> bool:
    sb.conn.mav.timesync_send(0, BARRIER + k)
    return sb.recv("TIMESYNC", 10.0, condition=lambda m: m.ts1 == BARRIER + k) is not None


def _start_frame(sb) -> int:
    sb.conn.mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
    return sb.frame()[1].time_boot_ms


def _state(sb) -> tuple[bool, int]:
    hb = sb.recv("HEARTBEAT", 3.0)
    return bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), hb.custom_mode


# ------------------------------------------------------------------------------------------------------ in process
@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_in_process_fuzz_every_handler_and_every_reply_packs(cfg, personality):
    """Thousands of hostile, well-formed messages straight into the autopilot, with the plant stepping between
    them; every message it queues (and every message it can build) must pack."""
    from offboard.mavlink.protocol import M as P
    from simbridge.autopilot import make_autopilot
    from simbridge.autopilot.messages import REQUESTABLE
    from simbridge.options import BridgeOptions
    from simbridge.vehicle import SimVehicle

    for seed in range(3):
        v = SimVehicle(cfg, disturbance=False)
        ap = make_autopilot(v, BridgeOptions(personality=personality), log=lambda text: None)
        fz = FuzzTraffic(seed)
        parser, out = P.MAVLink(None, 1, 1), P.MAVLink(None, 1, 1)
        parser.robust_parsing = True
        handled = 0
        for i in range(3000):
            for m in parser.parse_buffer(fz.valid_datagram()) or []:
                ap.handle(m)
                handled += 1
            if i % 7 == 0:
                for _ in range(5):
                    ap.tick()
                    v.step(*ap.actuation())
                    ap.outbox.extend(ap.due_streams(v.steps))
            if i % 100 == 0:
                ap.outbox.extend(ap.build(name) for name in REQUESTABLE.values())
            for m in ap.outbox:
                m.pack(out)  # raises if any field does not fit its wire type
            ap.outbox.clear()
        assert handled >= 3000


def test_fuzz_invalid_datagrams_change_nothing():
    """Random bytes, truncated, bit-flipped and length-lying packets from a stranger and from the client's own port:
    not one of them is a message, so nothing moves."""
    with SimbridgeProcess(["--lockstep", "--no-disturbance"]) as sb:
        t0 = _start_frame(sb)
        before = _state(sb)
        vehicle, fz, rng = sb.vehicle_address, FuzzTraffic(11), random.Random(11)
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for k in range(CHUNKS):
                for _ in range(CHUNK):
                    (other if rng.random() < 0.5 else sb.conn.port).sendto(fz.invalid_datagram(), vehicle)
                assert _barrier(sb, k), f"no answer after chunk {k}:\n{sb.log()}"
        finally:
            other.close()
        assert _state(sb) == before
        sb.conn.mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
        assert sb.frame()[1].time_boot_ms == t0 + 1
        stats = sb.stop()
    assert stats["messages"] == CHUNKS + 2, "a fuzzed datagram got through as a message"
    assert stats["bad_datagrams"] >= CHUNKS * CHUNK and stats["handler_errors"] == 0


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_fuzz_hostile_messages_keep_simbridge_alive(personality):
    """Well-formed messages of every handled type with NaN, inf, huge, negative and out-of-range fields, wrong
    targets and unknown commands, unsigned (so they may arm it or change its mode: that is allowed here)."""
    with SimbridgeProcess(["--lockstep", "--no-disturbance", "--personality", personality]) as sb:
        vehicle, fz, rng = sb.vehicle_address, FuzzTraffic(23 + len(personality)), random.Random(5)
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for k in range(CHUNKS):
                for _ in range(CHUNK):
                    data = fz.valid_datagram() if rng.random() < 0.8 else fz.invalid_datagram()
                    (other if rng.random() < 0.5 else sb.conn.port).sendto(data, vehicle)
                assert _barrier(sb, k), f"no answer after chunk {k}:\n{sb.log()}"
        finally:
            other.close()
        assert sb.proc.poll() is None
        assert sb.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) is not None
        stats = sb.stop()
    assert stats["handler_errors"] == 0 and stats["unpackable_messages"] == 0, stats
    assert stats["messages"] >= 0.8 * CHUNKS * CHUNK and stats["commands"] >= 100


def test_fuzz_with_signing_nothing_unsigned_changes_anything(tmp_path):
    """With signing on, the same traffic unsigned, signed with a wrong key, and replayed copies of the client's own
    signed packets: not armed, same mode, same clock, same parameters, same stream rates."""
    key = hashlib.sha256(b"fuzz key").digest()
    (tmp_path / "key").write_bytes(key)
    with SimbridgeProcess(["--lockstep", "--no-disturbance", "--signing-key", str(tmp_path / "key")],
                          signing_key=key) as sb:
        mav, vehicle = sb.conn.mav, sb.vehicle_address
        # the client's own signed packets, sent once for real (an eavesdropper keeps copies): ARM, a setpoint, DISARM
        captured = [mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav),
                    mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0).pack(mav),
                    mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)]
        for data, reply in zip(captured, ("COMMAND_ACK", "LOCAL_POSITION_NED", "COMMAND_ACK")):
            sb.conn.port.sendto(data, vehicle)
            assert sb.recv(reply, 3.0) is not None
        t0 = _start_frame(sb)
        before = _state(sb)
        assert before[0] is False
        wrong = M.MAVLink(None, 255, 190)
        wrong.signing.secret_key, wrong.signing.sign_outgoing = hashlib.sha256(b"wrong").digest(), True
        wrong.signing.timestamp = 1 << 40  # far in the future, too: it must not poison the stream either
        fz, rng = FuzzTraffic(31), random.Random(31)
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for k in range(CHUNKS):
                for _ in range(CHUNK):
                    r = rng.random()
                    data = (fz.valid_datagram() if r < 0.45 else fz.valid_datagram(enc=wrong) if r < 0.75
                            else rng.choice(captured) if r < 0.8 else fz.invalid_datagram())
                    (other if rng.random() < 0.5 else sb.conn.port).sendto(data, vehicle)
                assert _barrier(sb, k), f"no answer after chunk {k}:\n{sb.log()}"
        finally:
            other.close()
        assert _state(sb) == before
        params = sb.params(max_messages=50)
        from simbridge.options import DEFAULT_PARAMS

        assert params == pytest.approx({k: v for k, (v, _) in DEFAULT_PARAMS["px4"].items()}, rel=1e-6)
        assert sb.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE).result == M.MAV_RESULT_ACCEPTED
        assert sb.recv("MESSAGE_INTERVAL", 3.0).interval_us == 20000
        mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
        assert sb.frame()[1].time_boot_ms == t0 + 1
        stats = sb.stop()
    assert stats["setpoints_accepted"] == 3 and stats["commands"] == 3 and stats["params_rejected"] == 0
    assert stats["signature_rejected"] >= 500 and stats["handler_errors"] == 0 and stats["peers_admitted"] <= 1
