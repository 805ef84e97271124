"""MAVLink 2 signing, shared by both ends: key files, the signing clock, and the HMAC-first signature check.

pymavlink frames and signs (``MAVLink.signing``); this module adds one hardening that both the service and simbridge
install with :func:`harden`: the HMAC is compared **before** the stream timestamp is stored. Stock pymavlink
(2.4.50 ``check_signature``) stores ``(link_id, sysid, compid) -> timestamp`` first, so one forged packet with a
far-future timestamp would make every later genuine packet of that stream look like a replay (DESIGN 6).
"""

from __future__ import annotations

import hashlib
import hmac
import re
import time
import types
from pathlib import Path

from .protocol import GUARDED_MESSAGE_IDS, M

__all__ = ["load_signing_key", "signing_timestamp_now", "harden", "check_signature_hmac_first",
           "vehicle_allows_unsigned", "gcs_allows_unsigned", "SIGNING_EPOCH_UNIX_S"]

SIGNING_EPOCH_UNIX_S = 1420070400  # MAVLink signing time counts 10 us units from 2015-01-01 00:00 UTC


def load_signing_key(path: str | Path) -> bytes:
    """A MAVLink 2 signing key file (both the service and simbridge read keys with this): 32 raw bytes, or
    64 hex digits, or else a passphrase (key = sha256(passphrase), as MAVProxy's ``signing setup`` does).
    Surrounding whitespace of a text file is ignored. Raises ValueError for an empty or unreadable file."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read signing key {path}: {exc.strerror or exc}") from exc
    if len(raw) == 32:
        return raw
    text = raw.decode("utf-8", "replace").strip()
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    if not text:
        raise ValueError(f"signing key file {path} is empty")
    return hashlib.sha256(text.encode("utf-8")).digest()


def signing_timestamp_now() -> int:
    """MAVLink signing time now: 10 us units since 2015-01-01 00:00 UTC."""
    return int(max(time.time() - SIGNING_EPOCH_UNIX_S, 0) * 100_000)


def check_signature_hmac_first(mav, msgbuf, src_system: int, src_component: int) -> bool:
    """pymavlink's ``check_signature`` with the HMAC compared first: a badly signed packet changes nothing.

    Only a packet signed with our key reaches the stock check (replay window, stream timestamps, our clock)."""
    digest = hashlib.new("sha256", bytes(mav.signing.secret_key) + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False
    return type(mav).check_signature(mav, msgbuf, src_system, src_component)


def harden(mav) -> None:
    """Install :func:`check_signature_hmac_first` on a pymavlink ``MAVLink`` object (either end of the link)."""
    mav.check_signature = types.MethodType(check_signature_hmac_first, mav)


def vehicle_allows_unsigned(msg_id: int) -> bool:
    """A signed vehicle's policy for unsigned or badly signed packets: telemetry-like messages pass, commands and
    setpoints (:data:`~offboard.mavlink.protocol.GUARDED_MESSAGE_IDS`) do not."""
    return msg_id not in GUARDED_MESSAGE_IDS


def gcs_allows_unsigned(msg_id: int) -> bool:
    """A signed offboard program's policy: nothing unsigned is trusted but RADIO_STATUS (a local radio's own
    report, which radios send unsigned)."""
    return msg_id == M.MAVLINK_MSG_ID_RADIO_STATUS
