"""The lean path for the few messages a 1 kHz loop exchanges (issue 11): pymavlink's own message classes, CRC extras
and struct layouts, without pymavlink's byte-at-a-time parser and per-message bookkeeping.

* :class:`FrameDecoder` decodes a datagram that is nothing but complete, unsigned MAVLink 2 frames of the ids it was
  given, each with a good CRC, into the same message objects ``MAVLink.parse_buffer`` returns (same class, fields,
  header, ``_msgbuf``, ``_crc``). Anything else (another id, a MAVLink 1 or signed frame, a bad CRC or length, a
  truncated frame, junk) gives None, and the caller hands the datagram to pymavlink, which then counts and reports
  it as it always did. So the lean path changes no verdict: it only skips work on the datagrams that pymavlink
  would have accepted whole. With signing on (a secret key on the ``MAVLink`` object) it is never used: every
  frame then goes through pymavlink and the HMAC-first check of :mod:`.signing`.
* :class:`FramePacker` packs the same bytes as ``msg.pack(mav)`` (MAVLink 2, trailing zeros of the payload stripped,
  the ``MAVLink`` object's sequence number and ids), from the field values alone. With signing on it builds the
  message and lets pymavlink pack and sign it.

Both are checked byte for byte against pymavlink in ``tests/test_mavlink_fastpath.py``.
"""

from __future__ import annotations

import struct
from operator import attrgetter

from .protocol import M

__all__ = ["FrameDecoder", "FramePacker", "StateLane", "STATE_IDS", "lean_capable"]

_V2 = M.PROTOCOL_MARKER_V2
_HEADER = M.HEADER_LEN_V2  # 10
_MIN_FRAME = _HEADER + 2
_FFFF = 0xFFFF
_header_cls = M.MAVLink_header
_new = object.__new__
_v2_header = struct.Struct("<BBBBBBBHB")
_crc_field = struct.Struct("<H")

try:  # pymavlink's own CRC: fastcrc when installed (pymavlink >= 2.4.42 depends on it), else its pure Python one
    from fastcrc import crc16 as _crc16

    _mcrf4xx = _crc16.mcrf4xx
except ImportError:  # pragma: no cover - pymavlink's fallback
    _mcrf4xx = None


def _crc(frame: bytes, end: int, extra: bytes) -> int:
    """CRC-16/MCRF4XX of frame[1:end] and the CRC extra byte, as pymavlink computes it (x25crc)."""
    if _mcrf4xx is not None:
        return _mcrf4xx(extra, _mcrf4xx(frame[1:end], _FFFF))
    c = M.x25crc(frame[1:end])
    c.accumulate(extra)
    return c.crc


def lean_capable(cls) -> bool:
    """A message class the lean path handles: no char fields (pymavlink strips those as strings), no instance
    field (whose __init__ indexes the fields)."""
    return "char" not in cls.fieldtypes and cls.instance_field is None


def _reshape(cls):
    """How the wire-order tuple of ``cls.unpacker`` becomes the constructor's arguments: (start, length) each,
    length 0 for a scalar (pymavlink ``decode``: orders and lengths)."""
    out = []
    for i in range(len(cls.orders)):
        order = cls.orders[i]
        length = cls.lengths[order]
        tip = sum(cls.lengths[:order])
        out.append((tip, 0 if length == 1 else length))
    return tuple(out)


class _Layout:
    __slots__ = ("cls", "unpacker", "size", "extra", "crc_extra", "shape", "scalar_order", "msg_id", "name",
                 "wire_plan", "wire_order", "fields", "template", "scalar_fields")

    def __init__(self, cls):
        if not lean_capable(cls):
            raise ValueError(f"{cls.msgname}: the lean path does not handle char or instance fields")
        self.cls = cls
        self.msg_id = cls.id
        self.name = cls.msgname
        self.unpacker = cls.unpacker
        self.size = cls.unpacker.size
        self.crc_extra = cls.crc_extra
        self.extra = bytes([cls.crc_extra])
        self.shape = _reshape(cls)
        # without arrays the constructor's arguments are the wire tuple re-ordered
        self.scalar_order = tuple(cls.orders) if all(n == 0 for _, n in self.shape) else None
        # packing: the constructor's arguments in wire order, (argument index, array length or 0) each
        self.wire_plan = tuple((cls.fieldnames.index(name), cls.array_lengths[j])
                               for j, name in enumerate(cls.ordered_fieldnames))
        self.wire_order = tuple(i for i, _ in self.wire_plan) if all(k == 0 for _, k in self.wire_plan) else None
        self.fields = attrgetter(*cls.fieldnames)  # a message's constructor arguments, in order
        # what the class's __init__ sets besides the fields (pymavlink's decode then replaces the header & co.)
        proto = cls(*[0 if n == 0 else [0] * n for _, n in self.shape])
        self.template = {k: v for k, v in vars(proto).items() if k not in cls.fieldnames}
        self.scalar_fields = tuple(zip(cls.fieldnames, self.scalar_order)) if self.scalar_order else ()


class FrameDecoder:
    """``FrameDecoder(mav, msg_ids)``; :meth:`decode` a datagram (module docstring)."""

    def __init__(self, mav, msg_ids):
        self.mav = mav
        self.layouts = {}
        for mid in msg_ids:
            self.layouts[int(mid)] = _Layout(M.mavlink_map[int(mid)])
        self.decoded = 0  # messages that took the lean path (the rest went to pymavlink)

    def decode(self, data: bytes) -> list | None:
        """The messages of ``data``, or None when pymavlink must parse it (module docstring)."""
        mav = self.mav
        if mav.signing.secret_key is not None or mav.callback is not None:
            return None
        n = len(data)
        off = 0
        layouts = self.layouts
        frames = []
        while off < n:  # first check every frame: the datagram takes the lean path whole, or not at all
            if n - off < _MIN_FRAME or data[off] != _V2 or data[off + 2] != 0:
                return None
            end = off + _HEADER + data[off + 1]
            if end + 2 > n:
                return None
            lay = layouts.get(data[off + 7] | (data[off + 8] << 8) | (data[off + 9] << 16))
            if lay is None:
                return None
            frame = data[off:end + 2]
            crc = frame[-2] | (frame[-1] << 8)
            if _crc(frame, end - off, lay.extra) != crc:
                return None
            frames.append((lay, frame, crc))
            off = end + 2
        if not frames:
            return None
        out = []
        for lay, frame, crc in frames:
            out.append(self._message(lay, frame, crc))
        self.decoded += len(out)
        mav.total_bytes_received += n
        mav.total_packets_received += len(out)
        return out

    @staticmethod
    def _message(lay: _Layout, frame: bytes, crc: int):
        mlen = frame[1]
        payload = frame[_HEADER:_HEADER + mlen]
        if mlen < lay.size:
            payload += bytes(lay.size - mlen)  # MAVLink 2 strips trailing zeros
        t = lay.unpacker.unpack_from(payload)
        # the object pymavlink's decode builds (its __init__, then the decode's attributes), attribute for attribute
        m = _new(lay.cls)
        d = m.__dict__
        d.update(lay.template)
        if lay.scalar_order is not None:
            for name, o in lay.scalar_fields:
                d[name] = t[o]
        else:
            for name, (s, k) in zip(lay.cls.fieldnames, lay.shape):
                d[name] = t[s] if k == 0 else list(t[s:s + k])
        msgbuf = bytearray(frame)
        d["_msgbuf"] = msgbuf
        d["_payload"] = msgbuf[6:-2]  # (sic: pymavlink's decode keeps msgbuf[6:-2] for MAVLink 2 too)
        d["_crc"] = crc
        h = _new(_header_cls)
        h.__dict__.update(mlen=mlen, seq=frame[4], srcSystem=frame[5], srcComponent=frame[6],
                          msgId=frame[7] | (frame[8] << 8) | (frame[9] << 16), incompat_flags=0,
                          compat_flags=frame[3])
        d["_header"] = h
        return m


class FramePacker:
    """``FramePacker(mav)``; :meth:`pack` the bytes of one message of the ``MAVLink`` object ``mav`` (module
    docstring). ``pack(cls, *args)`` takes the arguments of ``cls``'s constructor, in its order."""

    def __init__(self, mav):
        self.mav = mav
        self._layouts: dict = {}

    def _layout(self, cls) -> _Layout:
        lay = self._layouts.get(cls)
        if lay is None:
            lay = self._layouts[cls] = _Layout(cls)
        return lay

    def pack(self, cls, *args) -> bytes:
        """The framed message, as ``cls(*args).pack(mav)`` gives it; the sequence number moves on as with
        ``mav.send``. With signing on: pymavlink packs (and signs) it."""
        if self.mav.signing.sign_outgoing:
            return self.pack_pymavlink(cls(*args))
        lay = self._layout(cls)
        if lay.wire_order is not None:
            payload = lay.unpacker.pack(*[args[i] for i in lay.wire_order])
        else:
            flat = []
            for i, k in lay.wire_plan:
                if k == 0:
                    flat.append(args[i])
                else:
                    flat.extend(args[i][:k])
            payload = lay.unpacker.pack(*flat)
        return self._frame(lay, payload)

    @property
    def signing(self) -> bool:
        """Outgoing frames are signed: pack with :meth:`pack` (pymavlink packs and signs), not :meth:`pack_wire`."""
        return bool(self.mav.signing.sign_outgoing)

    def pack_wire(self, cls, *values) -> bytes:
        """:meth:`pack` from the payload's values in wire order (``cls.ordered_fieldnames``, each array's elements
        in its place): the hot path's setpoints, with nothing to reorder. Unsigned links only (:attr:`signing`)."""
        lay = self._layouts.get(cls)
        if lay is None:
            lay = self._layout(cls)
        return self._frame(lay, lay.unpacker.pack(*values))

    def pack_message(self, msg) -> bytes:
        """``msg.pack(mav)`` with the sequence number moved on (as ``mav.send``), for a message object; a message
        with char fields, or any with signing on, is pymavlink's to pack."""
        cls = type(msg)
        lay = self._layouts.get(cls)
        if lay is None:
            if not lean_capable(cls):
                return self.pack_pymavlink(msg)
            lay = self._layout(cls)
        if self.mav.signing.sign_outgoing:
            return self.pack_pymavlink(msg)
        args = lay.fields(msg)
        return self.pack(cls, *args) if len(lay.shape) > 1 else self.pack(cls, args)

    def pack_pymavlink(self, msg) -> bytes:
        mav = self.mav
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        return buf

    def _frame(self, lay: _Layout, payload: bytes) -> bytes:
        mav = self.mav
        payload = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 strips trailing zeros, keeping one byte
        mid = lay.msg_id
        head = _v2_header.pack(_V2, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, mid & 0xFFFF,
                               mid >> 16)
        body = head + payload
        buf = body + _crc_field.pack(_crc(body, len(body), lay.extra))
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        return buf


_STATE_PAYLOAD = struct.Struct("<Iffffff")  # ATTITUDE and LOCAL_POSITION_NED: time_boot_ms, then six float32
_STATE_ZEROS = bytes(_STATE_PAYLOAD.size)
_FULL_STATE_FRAME = _HEADER + _STATE_PAYLOAD.size + 2  # 40 bytes: a state frame whose payload kept all 28 bytes
# two such frames (lockstep simbridge's datagram; PX4 sends each in its own): header, payload and CRC of each
_STATE_PAIR = struct.Struct("<" + 2 * ("BBBBBBBHB" + _STATE_PAYLOAD.format[1:] + "H"))
STATE_IDS = (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
_ATT, _LPN = STATE_IDS


class StateLane:
    """The state datagram straight to floats (issue 11): ``decode(data)`` gives, for a datagram that is nothing but
    complete, unsigned MAVLink 2 ATTITUDE / LOCAL_POSITION_NED frames with good CRCs from the vehicle
    (``src = (sysid, compid)``), one ``(name, time_boot_ms, values, frame)`` per frame, in order: the message name
    (``get_type()``), its time stamp, its six floats in wire order (roll, pitch, yaw, rollspeed, pitchspeed,
    yawspeed / x, y, z, vx, vy, vz: the values pymavlink's decode gives, zero-truncated payloads padded as it pads
    them) and the frame's bytes (``get_msgbuf()``, for the tlog). A frame of another id that ``others`` (a
    :class:`FrameDecoder`) decodes comes as its message object, in its place (the streams sent beside the state).
    Anything else gives None and goes the general way (:class:`FrameDecoder`, then pymavlink), which counts it as
    before; so do frames from other ids. Never with signing on, a parse callback, or without fastcrc (pymavlink's
    CRC then; nothing to gain). Checked field for field against pymavlink in ``tests/test_mavlink_fastpath.py``."""

    def __init__(self, mav, others: FrameDecoder | None = None):
        self.mav = mav
        self.others = others.layouts if others is not None else {}
        self.kinds = {}
        for mid in STATE_IDS:
            cls = M.mavlink_map[mid]
            if cls.unpacker.format != _STATE_PAYLOAD.format or tuple(cls.orders) != tuple(range(7)):
                raise ValueError(f"{cls.msgname}: not the layout the state lane reads")
            self.kinds[mid] = (cls.msgname, bytes([cls.crc_extra]))
        self.src = -1  # (sysid << 8) | compid of the vehicle; -1 (none yet): nothing takes the lane
        self.decoded = 0  # messages that took the lane

    @property
    def open(self) -> bool:
        return _mcrf4xx is not None and self.src >= 0

    def pin(self, sysid: int, compid: int) -> None:
        self.src = (int(sysid) << 8) | int(compid)

    def _pair(self, data: bytes) -> list | None:
        """:meth:`decode` of the commonest state datagram in one unpack: an ATTITUDE and a LOCAL_POSITION_NED frame,
        both of full length (40 bytes each), from the vehicle, with good CRCs; None for anything else (and
        :meth:`decode` then reads it frame by frame, with the same verdicts)."""
        u = _STATE_PAIR.unpack(data)  # 0-8 header, 9-15 payload, 16 CRC; the same at 17-33
        src, crc16 = self.src, _mcrf4xx
        if (u[0] != _V2 or u[1] != 28 or u[2] != 0 or ((u[5] << 8) | u[6]) != src or (u[7] | (u[8] << 16)) != _ATT
                or u[17] != _V2 or u[18] != 28 or u[19] != 0 or ((u[22] << 8) | u[23]) != src
                or (u[24] | (u[25] << 16)) != _LPN):
            return None
        kinds = self.kinds
        att, lpn = kinds[_ATT], kinds[_LPN]
        if crc16(att[1], crc16(data[1:38], _FFFF)) != u[16] or crc16(lpn[1], crc16(data[41:78], _FFFF)) != u[33]:
            return None
        return [(att[0], u[9], u[10:16], data[:40]), (lpn[0], u[26], u[27:33], data[40:])]

    def decode(self, data: bytes) -> list | None:
        """The state messages of ``data``, or None when it must go the general way (class docstring)."""
        mav = self.mav
        if mav.signing.secret_key is not None or mav.callback is not None or _mcrf4xx is None:
            return None
        n = len(data)
        out = self._pair(data) if n == 2 * _FULL_STATE_FRAME else None
        if out is None:  # frame by frame
            off, out = 0, []
            kinds, src, crc16, unpack_from = self.kinds, self.src, _mcrf4xx, _STATE_PAYLOAD.unpack_from
            while off < n:  # a bad frame anywhere sends the whole datagram the general way
                if n - off < _MIN_FRAME or data[off] != _V2 or data[off + 2] != 0:
                    return None
                mlen = data[off + 1]
                end = off + _HEADER + mlen
                if end + 2 > n or ((data[off + 5] << 8) | data[off + 6]) != src:
                    return None
                mid = data[off + 7] | (data[off + 8] << 8) | (data[off + 9] << 16)
                kind = kinds.get(mid)
                if kind is None:
                    lay = self.others.get(mid)
                    if lay is None:
                        return None
                    frame, crc = data[off:end + 2], data[end] | (data[end + 1] << 8)
                    if crc16(lay.extra, crc16(frame[1:end - off], _FFFF)) != crc:
                        return None
                    out.append(FrameDecoder._message(lay, frame, crc))
                    off = end + 2
                    continue
                if crc16(kind[1], crc16(data[off + 1:end], _FFFF)) != data[end] | (data[end + 1] << 8):
                    return None
                if mlen >= 28:
                    t = unpack_from(data, off + _HEADER)
                else:  # MAVLink 2 strips the payload's trailing zeros: pad as pymavlink does
                    t = unpack_from(data[off + _HEADER:end] + _STATE_ZEROS[mlen:])
                out.append((kind[0], t[0], t[1:], data[off:end + 2]))
                off = end + 2
        if not out:
            return None
        self.decoded += len(out)
        mav.total_bytes_received += n
        mav.total_packets_received += len(out)
        return out
