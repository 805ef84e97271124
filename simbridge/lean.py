"""simbridge's lockstep hot path on the wire (issue 11): the setpoint in, the state frame out, with less Python than
pymavlink's objects and :mod:`offboard.mavlink.fastpath`'s general ones.

* :class:`SetpointDecoder` takes a datagram that is exactly one complete, unsigned MAVLink 2 SET_ACTUATOR_CONTROL_TARGET
  or SET_ATTITUDE_TARGET frame with a good CRC (the frames :class:`~offboard.mavlink.fastpath.FrameDecoder` accepts,
  checked the same way) and returns a :class:`LeanMessage`: the message's fields (the values pymavlink decodes) and
  its header, without pymavlink's message object. The autopilot's handlers read only those, so they run unchanged:
  same verdicts, same counters. Anything else (signing on, another id, several frames, a bad CRC ...) gives None and
  takes the general path.
* :class:`FieldPacker` packs a message from its constructor's arguments into the bytes ``FramePacker.pack`` gives
  (MAVLink 2, trailing zeros of the payload stripped, the ``MAVLink`` object's sequence number and ids), for
  scalar-only messages, with signing off (else it hands over to ``FramePacker``); and the lockstep state frame
  (ATTITUDE + LOCAL_POSITION_NED) in one go.

Both are checked against pymavlink in ``tests/test_simbridge_lean.py``.
"""

from __future__ import annotations

import struct

from offboard.mavlink.protocol import M

try:  # pymavlink's CRC when installed (fastpath uses the same); without it the general path packs and decodes
    from fastcrc import crc16 as _crc16

    _mcrf4xx = _crc16.mcrf4xx
except ImportError:  # pragma: no cover
    _mcrf4xx = None

__all__ = ["LeanMessage", "SetpointDecoder", "FieldPacker", "LEAN_SETPOINT_CLASSES", "STATE_PAIR_CLASSES"]

_V2 = M.PROTOCOL_MARKER_V2
_HEADER = M.HEADER_LEN_V2  # 10
_v2_header = struct.Struct("<BBBBBBBHB")
_crc_field = struct.Struct("<H")
LEAN_SETPOINT_CLASSES = (M.MAVLink_set_actuator_control_target_message, M.MAVLink_set_attitude_target_message)
STATE_PAIR_CLASSES = (M.MAVLink_attitude_message, M.MAVLink_local_position_ned_message)  # the lockstep frame
# both frames of the lockstep state datagram, header, payload (time_boot_ms, six float32) and CRC each
_STATE_PAYLOAD = "Iffffff"
_STATE_PAIR = struct.Struct("<" + 2 * ("BBBBBBBHB" + _STATE_PAYLOAD + "H"))
_PAIR_ERRORS = (struct.error, OverflowError, ValueError, TypeError)  # (link.PACK_ERRORS)


class LeanMessage:
    """A decoded message as the handlers see it: its fields as attributes (arrays as lists, as pymavlink gives them)
    and pymavlink's header accessors."""

    __slots__ = ("__dict__", "_name", "_msg_id", "_src_system", "_src_component", "_seq")

    def get_type(self) -> str:
        return self._name

    def get_msgId(self) -> int:
        return self._msg_id

    def get_srcSystem(self) -> int:
        return self._src_system

    def get_srcComponent(self) -> int:
        return self._src_component

    def get_seq(self) -> int:
        return self._seq

    def to_dict(self) -> dict:
        return {"mavpackettype": self._name, **self.__dict__}


class _Plan:
    """One message class's wire layout: its struct, CRC extra, and where each field sits in the unpacked tuple."""

    __slots__ = ("cls", "name", "msg_id", "unpacker", "size", "extra", "fields", "wire_order")

    def __init__(self, cls):
        self.cls, self.name, self.msg_id = cls, cls.msgname, cls.id
        self.unpacker, self.size, self.extra = cls.unpacker, cls.unpacker.size, bytes([cls.crc_extra])
        fields, at = [], 0
        for name, n in zip(cls.ordered_fieldnames, cls.array_lengths):
            fields.append((name, at, n))
            at += n if n else 1
        self.fields = tuple(fields)  # (name, index in the unpacked tuple, array length or 0), in wire order
        order = [cls.fieldnames.index(name) for name in cls.ordered_fieldnames]
        self.wire_order = None if order == list(range(len(order))) else tuple(order)


class SetpointDecoder:
    """``SetpointDecoder(mav)``; :meth:`decode` a datagram (module docstring)."""

    def __init__(self, mav, classes=LEAN_SETPOINT_CLASSES):
        self.mav = mav
        self.plans = {cls.id: _Plan(cls) for cls in classes}
        self.decoded = 0

    def decode(self, data: bytes) -> LeanMessage | None:
        mav = self.mav
        n = len(data)
        if (_mcrf4xx is None or n < _HEADER + 2 or data[0] != _V2 or data[2] != 0 or _HEADER + data[1] + 2 != n
                or mav.signing.secret_key is not None or mav.callback is not None):
            return None
        plan = self.plans.get(data[7] | (data[8] << 8) | (data[9] << 16))
        if plan is None:
            return None
        end = n - 2
        crc = data[end] | (data[end + 1] << 8)
        if _mcrf4xx(plan.extra, _mcrf4xx(data[1:end], 0xFFFF)) != crc:
            return None
        if end - _HEADER < plan.size:  # MAVLink 2 strips trailing zeros
            t = plan.unpacker.unpack(data[_HEADER:end] + bytes(plan.size - (end - _HEADER)))
        else:
            t = plan.unpacker.unpack_from(data, _HEADER)
        m = LeanMessage()
        d = m.__dict__
        for name, i, k in plan.fields:
            d[name] = t[i] if k == 0 else list(t[i:i + k])
        m._name, m._msg_id = plan.name, plan.msg_id
        m._seq, m._src_system, m._src_component = data[4], data[5], data[6]
        self.decoded += 1
        mav.total_bytes_received += n
        mav.total_packets_received += 1
        return m


class FieldPacker:
    """``FieldPacker(mav, packer)``: :meth:`pack` ``(cls, args)`` as ``packer.pack(cls, *args)`` does (the
    ``FramePacker`` of the same ``mav``), with fewer steps for scalar-only classes."""

    def __init__(self, mav, packer):
        self.mav = mav
        self.packer = packer
        self._plans: dict = {}
        att, lpn = STATE_PAIR_CLASSES
        # the state pair's layout: both messages must be time_boot_ms then six floats, in constructor order
        self._pair = None
        if all(c.unpacker.format == "<" + _STATE_PAYLOAD and tuple(c.orders) == tuple(range(7)) for c in (att, lpn)):
            self._pair = (att.id, bytes([att.crc_extra]), lpn.id, bytes([lpn.crc_extra]))

    def pack_state_pair(self, attitude, position) -> bytes | None:
        """ATTITUDE then LOCAL_POSITION_NED from their fields, as :meth:`pack` of each in turn gives them (the same
        bytes, sequence numbers and counters), in one ``struct`` call (issue 11: the lockstep frame, every step).
        None, and nothing counted, when the caller must pack them one by one: a payload that would lose trailing
        zeros (a last field of +0.0), a field that does not fit its type, signing on, or pymavlink's CRC."""
        mav, pair = self.mav, self._pair
        if pair is None or _mcrf4xx is None or mav.signing.sign_outgoing:
            return None
        att_id, att_extra, lpn_id, lpn_extra = pair
        seq, sysid, compid = mav.seq, mav.srcSystem, mav.srcComponent
        try:
            data = _STATE_PAIR.pack(_V2, 28, 0, 0, seq, sysid, compid, att_id & 0xFFFF, att_id >> 16, *attitude, 0,
                                    _V2, 28, 0, 0, (seq + 1) % 256, sysid, compid, lpn_id & 0xFFFF, lpn_id >> 16,
                                    *position, 0)
        except _PAIR_ERRORS:
            return None
        if data[37] == 0 or data[77] == 0:  # MAVLink 2 would strip the payload's trailing zeros
            return None
        buf = bytearray(data)
        _crc_field.pack_into(buf, 38, _mcrf4xx(att_extra, _mcrf4xx(data[1:38], 0xFFFF)))
        _crc_field.pack_into(buf, 78, _mcrf4xx(lpn_extra, _mcrf4xx(data[41:78], 0xFFFF)))
        mav.seq = (seq + 2) % 256
        mav.total_packets_sent += 2
        mav.total_bytes_sent += 80
        return bytes(buf)

    def pack(self, cls, args) -> bytes:
        mav = self.mav
        plan = self._plans.get(cls)
        if plan is None:
            plan = self._plans[cls] = _Plan(cls) if all(k == 0 for k in cls.array_lengths) else False
        if plan is False or _mcrf4xx is None or mav.signing.sign_outgoing:
            return self.packer.pack(cls, *args)
        order = plan.wire_order
        payload = plan.unpacker.pack(*args) if order is None else plan.unpacker.pack(*[args[i] for i in order])
        body = payload.rstrip(b"\0") or b"\0"  # (at least one byte stays)
        mid = plan.msg_id
        frame = _v2_header.pack(_V2, len(body), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, mid & 0xFFFF,
                                mid >> 16) + body
        buf = frame + _crc_field.pack(_mcrf4xx(plan.extra, _mcrf4xx(frame[1:], 0xFFFF)))
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        return buf
