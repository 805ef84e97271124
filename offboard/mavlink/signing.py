"""MAVLink 2 signing, shared by both ends: key files, the signing clock, and the HMAC-first signature check.

pymavlink frames and signs (``MAVLink.signing``); this module adds one hardening that both the service and simbridge
install with :func:`harden`: the HMAC is compared **before** the stream timestamp is stored. Stock pymavlink
(2.4.50 ``check_signature``) stores ``(link_id, sysid, compid) -> timestamp`` first, so one forged packet with a
far-future timestamp would make every later genuine packet of that stream look like a replay (docs/design.md §6).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import re
import stat
import tempfile
import time
import types
from dataclasses import dataclass
from pathlib import Path

from .protocol import GUARDED_MESSAGE_IDS, M

__all__ = ["load_signing_key", "KeyFile", "key_file_warning", "signing_timestamp_now", "harden", "check_signature_hmac_first",
           "vehicle_allows_unsigned", "gcs_allows_unsigned", "SIGNING_EPOCH_UNIX_S", "SigningState"]

SIGNING_EPOCH_UNIX_S = 1420070400  # MAVLink signing time counts 10 us units from 2015-01-01 00:00 UTC


MAX_KEY_FILE_BYTES = 4096  # OURS: a key file is 32 bytes, 64 hex digits or a passphrase line; no more is read
MIN_PASSPHRASE_CHARS = 8  # OURS: shorter passphrases are refused
MAX_PASSPHRASE_BYTES = 1024


@dataclass(frozen=True)
class KeyFile:
    """Where a signing key comes from: ``path``, and whether the file holds a passphrase (``--signing-passphrase``)
    rather than the key itself (``--signing-key``). :func:`load_signing_key` takes one of these or a plain path."""

    path: Path
    passphrase: bool = False

    def __fspath__(self) -> str:  # (so that it can be named in messages and passed on as the file it is)
        return str(self.path)

    def __str__(self) -> str:
        return str(self.path)


def load_signing_key(source, passphrase: bool = False) -> bytes:
    """A MAVLink 2 signing key (both the service and simbridge read keys with this), from ``source`` (a path or a
    :class:`KeyFile`). A key file holds exactly 32 raw bytes, or 64 hex digits (whitespace around them ignored);
    anything else is a ValueError that says what the file holds (a 1-byte, 31- or 33-byte, 63- or
    65-digit or 20 MB file was taken as a passphrase, silently). A key of one repeated byte (32 NUL bytes) is
    refused. With ``passphrase`` (or a KeyFile that says so) the file holds a passphrase of at least
    MIN_PASSPHRASE_CHARS characters on one line, and the key is sha256(passphrase), as MAVProxy's ``signing setup``."""
    if isinstance(source, KeyFile):
        path, passphrase = source.path, source.passphrase or passphrase
    else:
        path = Path(source)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_KEY_FILE_BYTES + 1)
    except OSError as exc:
        raise ValueError(f"cannot read signing key {path}: {exc.strerror or exc}") from exc
    if len(raw) > MAX_KEY_FILE_BYTES:
        raise ValueError(f"signing key file {path} is larger than {MAX_KEY_FILE_BYTES} bytes: not a key")
    if passphrase:
        return _passphrase_key(raw, path)
    if len(raw) == 32:
        return _strong(raw, path)
    text = raw.decode("ascii", "replace").strip()
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return _strong(bytes.fromhex(text), path)
    if not raw.strip():
        raise ValueError(f"signing key file {path} is empty")
    what = f"{len(text)} hex digits" if re.fullmatch(r"[0-9a-fA-F]+", text) else f"{len(raw)} bytes"
    raise ValueError(f"signing key file {path} holds {what}: a key is exactly 32 raw bytes or 64 hex digits "
                     "(for a passphrase, use --signing-passphrase FILE)")


def _strong(key: bytes, path) -> bytes:
    if len(set(key)) == 1:
        raise ValueError(f"signing key file {path} is one byte (0x{key[0]:02x}) repeated 32 times: not a key")
    return key


def _passphrase_key(raw: bytes, path) -> bytes:
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise ValueError(f"passphrase file {path} is not UTF-8 text") from None
    if "\n" in text or len(text.encode("utf-8")) > MAX_PASSPHRASE_BYTES:
        raise ValueError(f"passphrase file {path} must hold one line of at most {MAX_PASSPHRASE_BYTES} bytes")
    if len(text) < MIN_PASSPHRASE_CHARS:
        raise ValueError(f"passphrase in {path} has {len(text)} characters; at least {MIN_PASSPHRASE_CHARS}")
    return hashlib.sha256(text.encode("utf-8")).digest()


def key_file_warning(source) -> str | None:
    """A warning if the key file can be read by other users than its owner (group or others), else None."""
    path = source.path if isinstance(source, KeyFile) else Path(source)
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None
    if mode & (stat.S_IRGRP | stat.S_IROTH):
        return (f"signing key file {path} is readable by other users (mode {stat.S_IMODE(mode):04o}): anyone who "
                f"reads it can sign as this link; chmod 600 {path}")
    return None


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


class SigningState:
    """The signing stream timestamps of one ``MAVLink`` object, persisted in a small JSON file across restarts.

    MAVLink accepts a *new* stream whose timestamp is at most a minute behind the receiver's clock, so a receiver that
    forgets its stream table on restart accepts a signed packet captured up to a minute earlier (a replayed ARM).
    :meth:`restore` reloads the table written by :meth:`save` (only for the same key: the file holds a fingerprint
    of it, never the key), so a stream resumes where it stopped and a replay inside the window is refused; our own
    outgoing timestamp restarts above the saved one (ArduPilot's ``GCS_Signing.cpp`` saves its timestamp too).
    Writes are atomic (a temporary file in the same folder, then ``os.replace``): a reader finds the old file or the
    new one, never half of one."""

    MAX_STREAMS = 4096  # OURS: streams kept in the file (the newest); only well-signed streams are ever stored

    def __init__(self, path: str | Path, key: bytes):
        self.path = Path(path)
        self.fingerprint = hashlib.sha256(b"ssnn-appc signing state\0" + bytes(key)).hexdigest()[:16]

    @staticmethod
    def default_path(key_path: str | Path, name: str) -> Path:
        """``KEYFILE.<name>.signing-state``: next to the key, one file per user of the key (``name``)."""
        key_path = Path(key_path)
        return key_path.with_name(f"{key_path.name}.{name}.signing-state")

    def check_writable(self) -> None:
        """Raises ValueError unless the state file can be written (tested by writing it: call before restore)."""
        folder = self.path.parent
        if not folder.is_dir():
            raise ValueError(f"signing state {self.path}: folder {folder} does not exist")
        if self.path.is_dir():
            raise ValueError(f"signing state {self.path} is a folder")
        try:
            fd, tmp = tempfile.mkstemp(prefix=".signing-", dir=folder)
            os.close(fd)
            os.unlink(tmp)
        except OSError as exc:
            raise ValueError(f"signing state {self.path}: cannot write in {folder}: {exc.strerror or exc}") from exc

    def restore(self, signing) -> int:
        """Load the saved streams into ``signing`` (a ``MAVLinkSigning``); returns how many. A missing file, one of
        another key or an unreadable one restores nothing (raises ValueError only for a corrupt file)."""
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return 0
        except OSError as exc:
            raise ValueError(f"cannot read signing state {self.path}: {exc.strerror or exc}") from exc
        try:
            data = json.loads(text)
            if data.get("key") != self.fingerprint:
                return 0
            streams = {(int(a), int(b), int(c)): int(t) for a, b, c, t in data.get("streams", [])}
            own = int(data.get("timestamp", 0))
        except (ValueError, TypeError, AttributeError) as exc:
            raise ValueError(f"signing state {self.path} is corrupt (delete it to start afresh): {exc}") from exc
        for k, t in streams.items():
            if t > signing.stream_timestamps.get(k, -1):
                signing.stream_timestamps[k] = t
        signing.timestamp = max(int(signing.timestamp), own + 1)
        return len(streams)

    def save(self, signing) -> None:
        """Write the stream table and our timestamp atomically. Raises OSError if the write fails."""
        streams = sorted(signing.stream_timestamps.items(), key=lambda kv: kv[1])[-self.MAX_STREAMS:]
        data = {"key": self.fingerprint, "timestamp": int(signing.timestamp),
                "streams": [[k[0], k[1], k[2], int(t)] for k, t in streams]}
        fd, tmp = tempfile.mkstemp(prefix=".signing-", dir=self.path.parent)
        try:
            with os.fdopen(fd, "w") as f:  # no fsync: the rename is atomic against a crash of the process, and
                json.dump(data, f)  # an fsync (milliseconds on some disks) would stall a 1 kHz loop once a second
            os.replace(tmp, self.path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
