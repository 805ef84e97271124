"""simbridge's lean lockstep wire path (simbridge/lean.py, issue 11) changes no verdict and no byte: a setpoint
datagram decoded without pymavlink's object gives the fields pymavlink decodes, and the same counters, setpoints and
states as the general path, accepted or refused for each reason; the state frame packs to pymavlink's bytes."""

from __future__ import annotations

import dataclasses
import math
import os
import socket

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from offboard.mavlink.fastpath import FramePacker  # noqa: E402
from offboard.mavlink.protocol import PX4Main  # noqa: E402
from offboard.mavlink.protocol import M  # noqa: E402
from simbridge.bridge import SimBridge  # noqa: E402
from simbridge.lean import FieldPacker, SetpointDecoder  # noqa: E402
from simbridge.options import BridgeOptions  # noqa: E402

SENDER = ("127.0.0.1", 40123)


def _enc(sysid=255, compid=190):
    return M.MAVLink(None, sysid, compid)


def _pymavlink(data: bytes):
    mav = M.MAVLink(None, 1, 1)
    mav.robust_parsing = True
    return mav.parse_buffer(data) or []


def _actuator(enc, controls, target=(1, 1), group=0, t=0):
    controls = (list(controls) + [0.0] * 8)[:8]
    return enc.set_actuator_control_target_encode(t, group, target[0], target[1], controls).pack(enc)


def _attitude(enc, type_mask, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), thrust=0.7, target=(1, 1), t=0):
    return enc.set_attitude_target_encode(t, target[0], target[1], type_mask, list(q), *rates, thrust).pack(enc)


def test_decoded_fields_and_header_are_pymavlinks():
    enc = _enc()
    dec = SetpointDecoder(M.MAVLink(None, 1, 1))
    rng = np.random.default_rng(1)
    specials = [0.0, -0.0, math.nan, math.inf, -math.inf, 1e-40, 2.0]
    for k in range(400):
        v = [float(np.float32(rng.normal())) if rng.uniform() < 0.7 else specials[rng.integers(len(specials))]
             for _ in range(9)]
        if k % 5 == 0:
            v = [0.0] * 9  # all-zero payloads: MAVLink 2 strips the trailing zeros
        datas = [_actuator(enc, v[:8], target=(k % 3, k % 2), group=k % 2, t=k),
                 _attitude(enc, k % 256, v[:4], v[4:7], v[7], target=(k % 3, 1), t=k)]
        for data in datas:
            lean, (ref,) = dec.decode(data), _pymavlink(data)
            assert lean is not None and lean.get_type() == ref.get_type() and lean.get_msgId() == ref.get_msgId()
            assert (lean.get_srcSystem(), lean.get_srcComponent(), lean.get_seq()) == \
                (ref.get_srcSystem(), ref.get_srcComponent(), ref.get_seq())
            for name in ref.get_fieldnames():
                a, b = getattr(lean, name), getattr(ref, name)
                assert np.array(a, dtype=float).tobytes() == np.array(b, dtype=float).tobytes(), name


def test_anything_but_one_clean_setpoint_frame_is_left_to_pymavlink():
    enc = _enc()
    dec = SetpointDecoder(M.MAVLink(None, 1, 1))
    good = _actuator(enc, [0.1] * 8)
    assert dec.decode(good) is not None
    bad_crc = good[:-1] + bytes([good[-1] ^ 1])
    heartbeat = enc.heartbeat_encode(6, 8, 0, 0, 0).pack(enc)
    v1 = M.MAVLink(None, 255, 190)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    for data in (bad_crc, good[:-3], good + good, good + b"\0", heartbeat, b"", good[:5], bytes(len(good))):
        assert dec.decode(data) is None
    keyed = M.MAVLink(None, 1, 1)
    keyed.signing.secret_key = bytes(32)
    assert SetpointDecoder(keyed).decode(good) is None


def test_field_packer_is_frame_packers_bytes():
    a, b = M.MAVLink(None, 1, 1), M.MAVLink(None, 1, 1)
    lean, ref = FieldPacker(a, FramePacker(a)), FramePacker(b)
    rng = np.random.default_rng(2)
    for k in range(600):
        vals = [float(x) for x in rng.normal(size=6)]
        if k % 4 == 0:
            vals[-3:] = [0.0, -0.0, 0.0]
        if k % 9 == 0:
            vals = [0.0] * 6
        for cls in (M.MAVLink_attitude_message, M.MAVLink_local_position_ned_message):
            args = (k * 7 % 2**32, *vals)
            assert lean.pack(cls, args) == ref.pack(cls, *args)
    assert (a.seq, a.total_packets_sent, a.total_bytes_sent) == (b.seq, b.total_packets_sent, b.total_bytes_sent)
    a.signing.sign_outgoing = True  # signing: pymavlink's packing, untouched
    assert lean.pack is not None


def test_state_pair_is_frame_packers_two_frames():
    """The lockstep frame in one go (issue 11): FramePacker's ATTITUDE then LOCAL_POSITION_NED, byte for byte, with
    the same sequence numbers and counters, across the sequence wrap; None (nothing counted) for what must be packed
    one by one: a last field of +0.0 (trailing zeros stripped), a value beyond float32, a clock beyond uint32."""
    a, b = M.MAVLink(None, 1, 1), M.MAVLink(None, 1, 1)
    lean, ref = FieldPacker(a, FramePacker(a)), FramePacker(b)
    rng = np.random.default_rng(3)
    packed = refused = 0
    for k in range(700):
        att = [k * 7 % 2**32] + [float(x) for x in rng.normal(size=6)]
        pos = [k * 7 % 2**32] + [float(x) for x in rng.normal(size=6) * 50.0]
        if k % 5 == 0:
            (att if k % 2 else pos)[-1] = 0.0
        if k % 7 == 0:
            att[-1] = -0.0  # a sign bit: no trailing zero
        if k % 50 == 0:
            pos[3] = 1e39
        if k % 51 == 0:
            att[0] = 2**32
        before = (a.seq, a.total_packets_sent, a.total_bytes_sent)
        data = lean.pack_state_pair(tuple(att), tuple(pos))
        if data is None:
            refused += 1
            assert (a.seq, a.total_packets_sent, a.total_bytes_sent) == before
            a.seq = b.seq  # (the caller then packs them one by one: here, the reference does)
            continue
        packed += 1
        assert data == ref.pack(M.MAVLink_attitude_message, *att) + ref.pack(M.MAVLink_local_position_ned_message, *pos)
        assert (a.seq, a.total_packets_sent, a.total_bytes_sent) == (b.seq, b.total_packets_sent, b.total_bytes_sent)
    assert packed > 400 and refused > 100
    a.signing.sign_outgoing = True  # signing: never in one go
    assert lean.pack_state_pair((1, *[0.5] * 6), (1, *[0.5] * 6)) is None


def _bridge(lean: bool):
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    b = SimBridge(BridgeOptions(lockstep=True, target=sink.getsockname()))
    if not lean:
        b.link.lean_setpoint.plans = {}  # every datagram through pymavlink (and the general FrameDecoder)
        b.link.lean.layouts = {}
    return b, sink


def _feed(b, sink, data: bytes) -> None:
    b.handle_messages(b.link._parse(data, SENDER))
    while True:
        try:
            sink.recvfrom(65535)
        except BlockingIOError:
            break


def _script(output: str) -> list[bytes]:
    enc = _enc()
    px4 = []
    for i in range(30):
        px4.append(_actuator(enc, [0.0, 0.0, 0.0, 0.9]) if output == "torque" else _attitude(enc, 7, thrust=0.9))
    px4.append(enc.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(enc))
    px4.append(enc.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1 | 128, PX4Main.OFFBOARD, 0, 0, 0, 0, 0)
               .pack(enc))
    nan, inf = math.nan, math.inf
    if output == "torque":
        cases = [[0.1, -0.2, 0.3, 0.9], [2.0, -3.0, 0.0, 1.5], [0.0, 0.0, 0.0, -0.5], [nan, 0, 0, 0.9],
                 [0, inf, 0, 0.9], [0, 0, 0, nan]]
        for k, c in enumerate(cases * 40):
            px4.append(_actuator(enc, c + [0.0] * 4, target=[(1, 1), (2, 1), (1, 5), (0, 0)][k % 4],
                                 group=1 if k % 17 == 0 else 0))
    else:
        for k in range(240):
            tm = [7, 7 | 64, 128, 128 | 4, 0, 7 | 32, 255, 7][k % 8]
            q = [(1.0, 0.0, 0.0, 0.0), (0.99, 0.1, 0.0, 0.0), (1.3, 0, 0, 0), (nan, 0, 0, 0)][k % 4]
            rates = [(0.1, -0.1, 0.2), (nan, 0, 0), (9.0, 0.0, inf)][k % 3]
            thrust = [0.8, 1.4, -0.2, nan][k % 4]
            px4.append(_attitude(enc, tm, q, rates, thrust, target=[(1, 1), (3, 1), (1, 1), (1, 0)][k % 4]))
    return px4


def _setpoint(sp) -> tuple:
    return tuple(np.asarray(v, dtype=float).tobytes() if isinstance(v, (tuple, list, np.ndarray)) else v
                 for v in dataclasses.astuple(sp))


@pytest.mark.parametrize("output", ["torque", "attitude"])
def test_lean_and_general_paths_give_the_same_verdicts_counters_and_states(output):
    runs = []
    for lean in (True, False):
        b, sink = _bridge(lean)
        try:
            for data in _script(output):
                _feed(b, sink, data)
            c = b.counters()
            for k in ("wall_time_s", "cpu_time_s"):
                c.pop(k)
            runs.append((c, b.vehicle.x.tobytes(), _setpoint(b.autopilot.setpoint), b.link.lean_setpoint.decoded))
        finally:
            b.link.close()
            sink.close()
    (c1, x1, sp1, n1), (c2, x2, sp2, n2) = runs
    assert n1 > 200 and n2 == 0  # the lean path did carry the setpoints, the other run none
    assert c1 == c2 and x1 == x2 and sp1 == sp2
    assert c1["setpoints_accepted"] > 30 and c1["setpoints_other_target"] > 0
    assert c1["setpoints_rejected_nonfinite"] > 0 and c1["setpoints_clamped"] > 0
    if output == "torque":
        assert c1["setpoints_rejected_invalid"] > 0  # group 1


def test_lockstep_read_waits_no_longer_than_asked_and_reads_one_datagram():
    """Lockstep's read is one blocking recvfrom bounded by SO_RCVTIMEO, never above the timeout asked for."""
    import struct

    from simbridge.link import UdpLink

    link = UdpLink(target=("127.0.0.1", 9))
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        used = 0
        for timeout_s in (0.001, 0.0015, 0.0042, 0.01, 0.05, 0.1, 7.0):
            assert link.poll(timeout_s, 1) == []
            sec, usec = struct.unpack("@ll", link.sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, 16))
            bound_us = sec * 1_000_000 + usec
            assert bound_us > 0 and link._bounded._kept_s == bound_us * 1e-6
            used += bound_us <= timeout_s * 1e6  # (else the kernel's tick is longer: poll waited its usual way)
        assert used >= 3
        enc = _enc()
        for k in range(3):
            other.sendto(_actuator(enc, [0.1, 0.2, 0.3, 0.4], t=k), link.local_address)
        got = [link.poll(1.0, 1) for _ in range(3)]
        assert [len(g) for g in got] == [1, 1, 1] and [g[0].time_usec for g in got] == [0, 1, 2]
        assert link.counters["datagrams_in"] == 3
    finally:
        other.close()
        link.close()


def test_datagrams_fill_each_up_to_the_limit_in_order():
    """send_many's datagrams: the frames in order, each datagram filled while it stays within MAX_DATAGRAM_BYTES
    (a longer frame alone), as the batch it replaced filled them."""
    from simbridge.link import MAX_DATAGRAM_BYTES, datagrams

    def batched(frames):
        out, batch = [], bytearray()
        for d in frames:
            if batch and len(batch) + len(d) > MAX_DATAGRAM_BYTES:
                out.append(bytes(batch))
                batch.clear()
            batch.extend(d)
        if batch:
            out.append(bytes(batch))
        return out

    rng = np.random.default_rng(1)
    for k in range(400):
        frames = [rng.integers(0, 256, int(rng.integers(1, 700)), dtype=np.uint8).tobytes()
                  for _ in range(int(rng.integers(1, 9)))]
        if k % 3 == 0:
            frames = [bytearray(f) for f in frames]  # (pymavlink's pack gives bytearrays)
        got = datagrams(frames)
        assert got == batched(frames) and all(type(d) is bytes and len(d) > 0 for d in got)
        assert b"".join(got) == b"".join(frames)
    big = bytes(MAX_DATAGRAM_BYTES + 5)
    assert datagrams([b"a", big, b"b"]) == [b"a", big, b"b"]
    assert datagrams([bytes(600), bytes(600)]) == [bytes(1200)]


def test_state_fields_are_the_messages_fields():
    """fields_state (the lockstep frame, one read of the clock and the state) gives ATTITUDE's and
    LOCAL_POSITION_NED's fields as their builders do, step after step."""
    from offboard.config import load_config
    from offboard.paths import DEFAULT_CONFIG
    from simbridge.autopilot import make_autopilot
    from simbridge.vehicle import SimVehicle

    ap = make_autopilot(SimVehicle(load_config(DEFAULT_CONFIG)), BridgeOptions(), log=lambda text: None)
    names = {"ATTITUDE": ("time_boot_ms", "roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"),
             "LOCAL_POSITION_NED": ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz")}
    for k in range(30):
        ap.vehicle.step(18.0 + k, np.array([0.01, -0.02, 0.03]))
        attitude, position = ap.fields_state()
        assert attitude == ap.fields_ATTITUDE() and position == ap.fields_LOCAL_POSITION_NED()
        for fields, msg in ((attitude, ap._msg_ATTITUDE()), (position, ap._msg_LOCAL_POSITION_NED())):
            assert fields == tuple(getattr(msg, n) for n in names[msg.get_type()])
        assert attitude[0] == ap.vehicle.time_boot_ms == k + 1


def test_handler_attribute_is_the_handlers_name_interned_once():
    from simbridge.autopilot.core import handler_attribute

    a = handler_attribute("SET_ACTUATOR_CONTROL_TARGET")
    assert a == "_on_SET_ACTUATOR_CONTROL_TARGET" and handler_attribute("SET_ACTUATOR_CONTROL_TARGET") is a
    assert handler_attribute("".join(["HEART", "BEAT"])) is handler_attribute("HEARTBEAT") == "_on_HEARTBEAT"
