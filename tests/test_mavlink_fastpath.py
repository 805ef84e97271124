"""The lean MAVLink path (offboard/mavlink/fastpath.py) against pymavlink, byte for byte and field for field: it
decodes what pymavlink decodes, packs what pymavlink packs, and leaves every other datagram to pymavlink."""

from __future__ import annotations

import random

import pytest

from offboard.mavlink.fastpath import FrameDecoder, FramePacker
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
