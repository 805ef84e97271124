"""Seeded MAVLink fuzz traffic for simbridge's tests (issue 10): well-formed messages of every type simbridge handles
with hostile field values (NaN, inf, huge, negative, out-of-range ids, wrong targets), and invalid datagrams (random
bytes, truncated, bit-flipped and header-mangled packets). ``random.Random(seed)`` makes every run the same.

Plain ``random`` rather than ``hypothesis``: the generator walks pymavlink's own field tables, so it covers every
field of every handled message without a strategy per message, and a seed reproduces a failure exactly.
"""

from __future__ import annotations

import math
import random

import offboard.mavlink.protocol  # noqa: F401  (MAVLink 2, our dialect)
from offboard.mavlink.protocol import M

__all__ = ["HANDLED", "COMMANDS", "FuzzTraffic"]

# every message simbridge has a handler for (simbridge.autopilot: _on_<NAME>), and some it ignores
HANDLED = ("COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET",
           "REQUEST_DATA_STREAM", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "PARAM_SET", "TIMESYNC")
IGNORED = ("HEARTBEAT", "SYSTEM_TIME", "PING", "RADIO_STATUS", "MANUAL_CONTROL", "SET_POSITION_TARGET_LOCAL_NED",
           "ATTITUDE", "LOCAL_POSITION_NED", "STATUSTEXT", "COMMAND_ACK")
# every command simbridge answers, and a few it does not
COMMANDS = (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_SET_MESSAGE_INTERVAL,
            M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
            M.MAV_CMD_GET_HOME_POSITION, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
            M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_DO_FLIGHTTERMINATION, 0, 1, 65535, 31000)
FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 1e30, -1e30, 3e9, -3e9, 3.4e38, -3.4e38,
          1e-45, 2.0**31, 2.0**32, 21196.0, 6.0, 29.0, 90.0, 180.0, 3e6, 1e7, -1.8, 511.0, 30.0, 242.0, 148.0)
INT_RANGES = {"int8_t": (-2**7, 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-2**15, 2**15 - 1),
              "uint16_t": (0, 2**16 - 1), "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
              "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1)}
# COMMAND param1: message ids (the streams, AUTOPILOT_VERSION), arm/disarm, base modes, booleans
PARAM1 = (0.0, 1.0, 0.0, 1.0, 29.0, 30.0, 31.0, 32.0, 1.0, 2.0, 83.0, 140.0, 148.0, 242.0, 245.0, 9999.0)
PARAM_NAMES = (b"MC_ROLL_P", b"MC_ROLLRATE_MAX", b"SIM_RATE_BW_Y", b"COM_OF_LOSS_T", b"GUID_OPTIONS", b"LAND_SPEED",
               b"DISARM_DELAY", b"GUID_TIMEOUT", b"MIS_TAKEOFF_ALT", b"NOPE", b"", b"\xff\xfe\x00x")


class FuzzTraffic:
    """``FuzzTraffic(seed)``: :meth:`message` builds a hostile but well-formed message, :meth:`valid_datagram` its
    packed bytes, :meth:`invalid_datagram` a datagram that must not parse into anything."""

    def __init__(self, seed: int, sysid: int = 1, compid: int = 1, src=(255, 190)):
        self.rng = random.Random(seed)
        self.sysid, self.compid = sysid, compid
        self.enc = M.MAVLink(None, src[0], src[1])
        self.enc.robust_parsing = True

    # ----------------------------------------------------------------------------------------------- values
    def _float(self) -> float:
        r = self.rng
        return r.choice(FLOATS) if r.random() < 0.6 else r.uniform(-1e4, 1e4) * r.choice((1e-3, 1.0, 1e3))

    def _int(self, ftype: str, name: str) -> int:
        r = self.rng
        lo, hi = INT_RANGES[ftype]
        if name == "target_system":
            return r.choice((0, self.sysid, self.sysid, self.sysid, 2, 255))
        if name == "target_component":
            return r.choice((0, self.compid, self.compid, 42, 255))
        if name == "command":
            return r.choice(COMMANDS)
        if name in ("x", "y") and ftype == "int32_t" and r.random() < 0.5:  # COMMAND_INT degE7
            return r.choice((0, 473977420, 85455940, 900000001, -900000001, lo, hi))
        if name == "param_index":
            return r.choice((-1, -1, 0, 5, 12, 13, 100, lo, hi))
        v = r.random()
        if v < 0.3:
            return r.choice((lo, hi, 0, 1))
        if v < 0.6:
            return r.randint(max(lo, -300), min(hi, 300))
        return r.randint(lo, hi)

    def _field(self, cls, i: int):
        name, ftype = cls.fieldnames[i], cls.fieldtypes[i]
        if name == "param1" and self.rng.random() < 0.6:
            return self.rng.choice(PARAM1)
        length = cls.array_lengths[cls.orders[i]]
        if ftype == "char":
            if name == "param_id" and self.rng.random() < 0.7:
                return self.rng.choice(PARAM_NAMES)[:length]
            return bytes(self.rng.randrange(256) for _ in range(self.rng.randint(0, length)))
        one = self._float if ftype in ("float", "double") else (lambda: self._int(ftype, name))
        if length:
            return [one() for _ in range(length)]
        return one()

    # --------------------------------------------------------------------------------------------- messages
    def message(self, name: str | None = None):
        r = self.rng
        if name is None:
            name = r.choice(HANDLED) if r.random() < 0.9 else r.choice(IGNORED)
        cls = getattr(M, f"MAVLink_{name.lower()}_message")
        return cls(*(self._field(cls, i) for i in range(len(cls.fieldnames))))

    def valid_datagram(self, name: str | None = None, enc=None) -> bytes:
        r = self.rng
        enc = enc or self.enc
        data = b"".join(self.message(name).pack(enc) for _ in range(1 if r.random() < 0.8 else r.randint(2, 4)))
        return data

    def invalid_datagram(self) -> bytes:
        """Random bytes, or a packed message truncated, bit-flipped (the CRC then fails) or with a mangled header."""
        r = self.rng
        kind = r.random()
        if kind < 0.25:
            return bytes(r.randrange(256) for _ in range(r.choice((1, 2, 3, 10, 40, 280, r.randint(1, 600)))))
        good = bytearray(self.message().pack(self.enc))
        if kind < 0.45:
            return bytes(good[:r.randint(1, len(good) - 1)])
        if kind < 0.8:
            for bit in r.sample(range(8, 8 * len(good)), r.randint(1, 3)):  # one to three distinct bits: CRC-16
                good[bit // 8] ^= 1 << (bit % 8)  # catches every such error (an unknown id: no CRC to check)
            return bytes(good)
        if kind < 0.9:
            good[1] = r.choice([n for n in (0, 1, 255, (good[1] + 1) % 256) if n != good[1]])  # a lying length
            return bytes(good)
        return bytes([0xFD, 255]) + bytes(r.randrange(256) for _ in range(r.randint(0, 8)))  # claims 255 bytes
