"""The lean MAVLink path (offboard/mavlink/fastpath.py) against pymavlink, byte for byte and field for field: it
decodes what pymavlink decodes, packs what pymavlink packs, and leaves every other datagram to pymavlink."""

from __future__ import annotations

import random

import pytest

from offboard.mavlink.fastpath import FrameDecoder, FramePacker, StateLane
from offboard.mavlink.protocol import M

HOT = (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
       M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET)


def _mav(sysid=1, compid=1):
    m = M.MAVLink(None, sysid, compid)
    m.robust_parsing = True
    return m


def _parse(data: bytes):
    mav = _mav(255, 191)
    return mav.parse_buffer(data) or []


def _random_messages(rng: random.Random, mav):
    f = lambda: rng.choice([0.0, -0.0, rng.uniform(-1e3, 1e3), rng.uniform(-1, 1)])  # noqa: E731
    yield mav.attitude_encode(rng.randrange(2**32), f(), f(), f(), f(), f(), f())
    yield mav.local_position_ned_encode(rng.randrange(2**32), f(), f(), f(), f(), f(), f())
    yield mav.set_actuator_control_target_encode(rng.randrange(2**64), rng.randrange(4), rng.randrange(256),
                                                 rng.randrange(256), [f() for _ in range(8)])
    yield mav.set_attitude_target_encode(rng.randrange(2**32), rng.randrange(256), rng.randrange(256),
                                         rng.randrange(256), [f(), f(), f(), f()], f(), f(), f(), f())


def _same(a, b):
    assert type(a) is type(b)
    assert a.to_dict() == b.to_dict()
    assert bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())
    assert a.get_crc() == b.get_crc() and bytes(a.get_payload()) == bytes(b.get_payload())
    assert vars(a.get_header()) == vars(b.get_header())
    assert a.get_signed() == b.get_signed() and a.get_link_id() == b.get_link_id()


def test_decodes_what_pymavlink_decodes():
    rng = random.Random(11)
    sender = _mav()
    for _ in range(300):
        msgs = list(_random_messages(rng, sender))
        rng.shuffle(msgs)
        data = b"".join(bytes(m.pack(sender)) for m in msgs[:rng.randint(1, 4)])
        lean = FrameDecoder(_mav(255, 191), HOT).decode(data)
        ref = _parse(data)
        assert lean is not None and len(lean) == len(ref)
        for a, b in zip(lean, ref):
            _same(a, b)


def test_leaves_everything_else_to_pymavlink():
    sender = _mav()
    att = bytes(sender.attitude_encode(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(sender))
    hb = bytes(sender.heartbeat_encode(2, 12, 0, 0, 4, 3).pack(sender))
    dec = FrameDecoder(_mav(255, 191), HOT)
    bad_crc = att[:-1] + bytes([att[-1] ^ 1])
    v1 = M.MAVLink(None, 1, 1)
    v1_frame = bytes(sender.attitude_encode(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(v1, force_mavlink1=True))
    for data in (hb, att + hb, bad_crc, att[:-3], att + b"\x00", b"\x00" + att, v1_frame, b"", att[:5]):
        assert dec.decode(data) is None, data
    signed = _mav()
    signed.signing.secret_key, signed.signing.sign_outgoing = bytes(32), True
    assert dec.decode(bytes(signed.attitude_encode(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(signed))) is None
    keyed = _mav(255, 191)
    keyed.signing.secret_key = bytes(32)  # a signed link: everything through pymavlink and the HMAC-first check
    assert FrameDecoder(keyed, HOT).decode(att) is None


def test_packs_what_pymavlink_packs():
    rng = random.Random(12)
    ref_mav, lean_mav = _mav(7, 9), _mav(7, 9)
    packer = FramePacker(lean_mav)
    for _ in range(300):
        for m in _random_messages(rng, ref_mav):
            args = [getattr(m, n) for n in m.fieldnames]
            want = bytes(m.pack(ref_mav))
            ref_mav.seq = (ref_mav.seq + 1) % 256
            assert packer.pack(type(m), *args) == want
    assert lean_mav.seq == ref_mav.seq


def test_packs_signed_through_pymavlink():
    key = bytes(range(32))
    a, b = _mav(), _mav()
    for mav in (a, b):
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id, mav.signing.timestamp = key, True, 0, 1
    msg = a.attitude_encode(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    want = bytes(msg.pack(a))
    got = FramePacker(b).pack(M.MAVLink_attitude_message, 5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    assert got == want and b.signing.timestamp == a.signing.timestamp


def test_refuses_char_messages():
    with pytest.raises(ValueError):
        FrameDecoder(_mav(), (M.MAVLINK_MSG_ID_STATUSTEXT,))


def test_packs_message_objects_as_pymavlink_sends_them():
    rng = random.Random(13)
    ref_mav, lean_mav = _mav(3, 4), _mav(3, 4)
    packer = FramePacker(lean_mav)
    for _ in range(100):
        msgs = list(_random_messages(rng, ref_mav)) + [ref_mav.statustext_encode(4, b"hello"),
                                                       ref_mav.heartbeat_encode(2, 12, 0, 0, 4, 3)]
        for m in msgs:
            got = packer.pack_message(m)
            want = bytes(m.pack(ref_mav))
            ref_mav.seq = (ref_mav.seq + 1) % 256
            assert got == want


# -- the state lane (issue 11: the state datagram straight to floats) --------------------------------------------------

STREAMS = (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_ATTITUDE_TARGET)


def _lane(mav=None, sysid=1, compid=1):
    mav = mav or _mav(255, 191)
    lane = StateLane(mav, FrameDecoder(mav, (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
                                       + STREAMS))
    lane.pin(sysid, compid)
    return lane


def _state_messages(rng: random.Random, mav):
    """ATTITUDE / LOCAL_POSITION_NED with values whose payloads MAVLink 2 truncates (trailing zeros) now and then."""
    def f():
        return rng.choice([0.0, 0.0, -0.0, rng.uniform(-1e3, 1e3), rng.uniform(-1, 1), float("nan"), float("inf")])
    for enc in (mav.attitude_encode, mav.local_position_ned_encode):
        vals = [f() for _ in range(6)]
        cut = rng.randrange(7)
        vals[cut:] = [0.0] * (6 - cut)  # the tail zero: a truncated payload (down to the time stamp, or less)
        yield enc(rng.choice([0, 1, 255, 65536, rng.randrange(2**32)]), *vals)


def _as_lane(m) -> tuple:
    """What the lane gives for a pymavlink state message."""
    names = ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed") if m.get_type() == "ATTITUDE" else \
        ("x", "y", "z", "vx", "vy", "vz")
    return m.get_type(), m.time_boot_ms, tuple(getattr(m, n) for n in names), bytes(m.get_msgbuf())


def _same_values(a, b):
    """Field for field, NaN equal to NaN (and -0.0 told from 0.0)."""
    assert a[0] == b[0] and a[1] == b[1] and a[3] == b[3]
    assert [repr(x) for x in a[2]] == [repr(x) for x in b[2]]


def test_the_state_lane_decodes_what_pymavlink_decodes():
    rng = random.Random(21)
    sender = _mav()
    truncated = 0
    for _ in range(500):
        msgs = list(_state_messages(rng, sender))
        if rng.random() < 0.3:  # the streams sent beside the state, in the same datagram
            msgs.append(sender.heartbeat_encode(2, 12, 0, 0, 4, 3))
            msgs.append(sender.attitude_quaternion_encode(7, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3, [0.0] * 4))
        rng.shuffle(msgs)
        frames = [bytes(m.pack(sender)) for m in msgs[:rng.randint(1, len(msgs))]]
        truncated += sum(f[1] < 28 for f in frames if f[7] in (30, 32))
        data = b"".join(frames)
        ref = _parse(data)
        got = _lane().decode(data)
        if not any(m.get_type() in ("ATTITUDE", "LOCAL_POSITION_NED") for m in ref) and got is None:
            continue
        assert got is not None and len(got) == len(ref)
        for a, b in zip(got, ref):
            if isinstance(a, tuple):
                _same_values(a, _as_lane(b))
            else:
                _same(a, b)
    assert truncated > 100, "the truncated payloads were tried"


def test_the_state_lane_leaves_everything_else_to_the_general_path():
    """Whatever pymavlink would refuse or count (bad CRC, cut frames, junk, MAVLink 1, signed frames, other ids,
    ids no decoder knows), and any datagram holding one, goes the general way whole: the lane gives None."""
    sender, other = _mav(1, 1), _mav(1, 2)
    att = bytes(sender.attitude_encode(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(sender))
    pos = bytes(sender.local_position_ned_encode(5, 1.0, 2.0, 3.0, 0.1, 0.2, 0.3).pack(sender))
    foreign = bytes(other.attitude_encode(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(other))
    unknown = bytes(sender.sys_status_encode(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(sender))
    v1 = M.MAVLink(None, 1, 1)
    v1_frame = bytes(v1.attitude_encode(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(v1, force_mavlink1=True))
    signed = _mav()
    signed.signing.secret_key, signed.signing.sign_outgoing = bytes(32), True
    signed_frame = bytes(signed.attitude_encode(5, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(signed))
    lane = _lane()
    assert lane.decode(att + pos) is not None
    for bad in (att[:-1] + bytes([att[-1] ^ 1]), pos[:-3], att[:5], b"", b"\x00" + att, att + b"\x00", foreign,
                unknown, v1_frame, signed_frame):
        for data in (bad, att + bad, bad + pos):
            if data in (att, pos, att + pos):  # (b"" beside a good frame)
                continue
            assert lane.decode(data) is None, data
    assert StateLane(_mav(255, 191)).decode(att) is None, "no vehicle pinned: nothing takes the lane"
    keyed = _mav(255, 191)
    keyed.signing.secret_key = bytes(32)
    assert _lane(keyed).decode(att + pos) is None, "signing on: pymavlink and the HMAC-first check"


def test_the_state_lane_counts_as_pymavlink_does():
    sender = _mav()
    data = bytes(sender.attitude_encode(5, 0.1, 0, 0, 0, 0, 0).pack(sender)) + \
        bytes(sender.local_position_ned_encode(5, 1.0, 0, 0, 0, 0, 0).pack(sender))
    ref_mav, lane = _mav(255, 191), _lane()
    ref_mav.parse_buffer(data)
    lane.decode(data)
    assert (lane.mav.total_bytes_received, lane.mav.total_packets_received) == \
        (ref_mav.total_bytes_received, ref_mav.total_packets_received) == (len(data), 2)


def test_packs_wire_order_values_as_pymavlink_packs():
    """The setpoints' bytes (SET_ACTUATOR_CONTROL_TARGET, SET_ATTITUDE_TARGET) from wire-order values, trailing
    zeros stripped as pymavlink strips them."""
    rng = random.Random(22)
    ref_mav, lean_mav = _mav(255, 191), _mav(255, 191)
    packer = FramePacker(lean_mav)
    assert not packer.signing
    for _ in range(500):
        f = lambda: rng.choice([0.0, -0.0, rng.uniform(-1, 1)])  # noqa: E731
        c = [f() for _ in range(4)] + [0.0] * 4
        a = ref_mav.set_actuator_control_target_encode(rng.choice([0, rng.randrange(2**64)]), 0,
                                                       rng.choice([0, 1]), rng.choice([0, 1]), c)
        q = [f() for _ in range(4)]
        b = ref_mav.set_attitude_target_encode(rng.randrange(2**32), rng.choice([0, 1]), rng.choice([0, 1]),
                                               rng.choice([0, 7, 128]), q, f(), f(), f(), f())
        for m in (a, b):
            wire = []
            for name in m.ordered_fieldnames:
                v = getattr(m, name)
                wire += v if isinstance(v, list) else [v]
            want = bytes(m.pack(ref_mav))
            ref_mav.seq = (ref_mav.seq + 1) % 256
            assert packer.pack_wire(type(m), *wire) == want
    assert lean_mav.seq == ref_mav.seq


def test_the_state_lane_reads_the_full_length_pair_in_one_unpack_with_the_same_verdicts():
    """Lockstep simbridge's datagram, ATTITUDE then LOCAL_POSITION_NED, both of full length (80 bytes), takes one
    unpack (``StateLane._pair``). Every byte of it corrupted in turn: the lane gives what pymavlink accepts, or None
    (the general way), never anything pymavlink would refuse; and the pair in the other order is read frame by frame."""
    sender = _mav()
    att = bytes(sender.attitude_encode(77, 0.1, -0.2, 0.3, 0.4, -0.5, 0.6).pack(sender))
    pos = bytes(sender.local_position_ned_encode(77, 1.0, -2.0, 3.0, 0.1, 0.2, -0.3).pack(sender))
    data = att + pos
    assert len(att) == len(pos) == 40
    lane = _lane()
    assert lane._pair(data) is not None, "the clean pair takes the one-unpack path"
    want = [_as_lane(m) for m in _parse(data)]
    got = lane.decode(data)
    for a, b in zip(got, want, strict=True):
        _same_values(a, b)
    for i in range(len(data)):  # (the CRC covers every byte but the magic: each corruption is refused)
        for flip in (0x01, 0x80, 0xFF):
            bad = data[:i] + bytes([data[i] ^ flip]) + data[i + 1:]
            ref = [m for m in _parse(bad) if m.get_type() in ("ATTITUDE", "LOCAL_POSITION_NED")]
            assert len(ref) < 2 and _lane().decode(bad) is None, (i, flip)
    for seq in (0, 200, 255):  # what differs between good pairs: the sequence, the time, the values
        sender.seq = seq
        good = bytes(sender.attitude_encode(seq, 0.5, 0.25, -1.0, 2.0, 3.0, -4.0).pack(sender)) + \
            bytes(sender.local_position_ned_encode(seq, -5.0, 6.0, 7.0, 8.0, 9.0, 1.5).pack(sender))
        assert _lane()._pair(good) is not None
        for a, b in zip(_lane().decode(good), _parse(good), strict=True):
            _same_values(a, _as_lane(b))
    assert _lane(sysid=2)._pair(data) is None and _lane(sysid=2).decode(data) is None, "another vehicle's"
    other = _mav(1, 2)
    other_att = bytes(other.attitude_encode(77, 0.1, -0.2, 0.3, 0.4, -0.5, 0.6).pack(other))
    other_pos = bytes(other.local_position_ned_encode(77, 1.0, -2.0, 3.0, 0.1, 0.2, -0.3).pack(other))
    for mixed in (att + other_pos, other_att + pos):
        assert _lane().decode(mixed) is None, "one frame from another component"
    swapped = _lane().decode(pos + att)
    assert [g[0] for g in swapped] == ["LOCAL_POSITION_NED", "ATTITUDE"]
    assert _lane()._pair(pos + att) is None
