"""The flight's tlog (docs/design.md §8), size-capped and rotated (a long flight must not fill the disk).

The format is mavutil's: each record is the time (``>Q`` microseconds since the Unix epoch) and the raw MAVLink
frame, so ``mavutil.mavlink_connection("flight.tlog")`` and MAVExplorer read it. With a cap of ``max_bytes`` the
log is two files: ``flight.tlog``, the newest records, and ``flight.tlog.1``, the ones before them. When
``flight.tlog`` reaches half the cap it becomes ``flight.tlog.1`` (replacing the older one) and a new
``flight.tlog`` begins, so the two together never exceed the cap and always hold the most recent traffic (at
least half the cap of it). Each file starts on a record boundary, so each is readable on its own.
"""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path

__all__ = ["TlogWriter"]


_STAMP = struct.Struct(">Q")
PENDING_RECORDS = 512  # records held before they are written at the latest
BATCH_RECORDS = 96  # ... and written after a setpoint once this many are held (about 32 lockstep steps' worth)


class TlogWriter:
    """Append records to ``path``; ``max_bytes`` None (or 0) means no cap. ``rotations`` counts the rotations.

    :meth:`write` only notes the record (its time taken now); :meth:`drain` writes the noted records, which the link
    does after a setpoint has gone out (:meth:`drain_batch`: once ``BATCH_RECORDS`` are held, so one file write
    serves some thirty steps), so the file work happens while the vehicle computes. The records, their
    times and their order are the same as if each were written at once; :meth:`close` writes what is held."""

    def __init__(self, path: str | Path, max_bytes: int | None = None):
        self.path = Path(path)
        self.old_path = self.path.with_name(self.path.name + ".1")
        self.max_bytes = int(max_bytes) if max_bytes else None
        self.limit = None if self.max_bytes is None else max(self.max_bytes // 2, 1)
        self.rotations = 0
        self.written = 0  # bytes in the current file
        self._pending: list = []  # (time s, frame) not yet written
        if self.old_path.exists():  # an old run's rotated half would be mistaken for this run's
            self.old_path.unlink()
        self.file = open(self.path, "wb")

    def write(self, frame: bytes, t_unix_s: float | None = None) -> None:
        """One record: the time (now, or ``t_unix_s``) and one MAVLink frame."""
        if self.file is None:
            return
        p = self._pending
        p.append((time.time() if t_unix_s is None else t_unix_s, frame))
        if len(p) >= PENDING_RECORDS:
            self.drain()

    def drain(self) -> None:
        """Write the records noted so far (rotating the file where the cap says so)."""
        pending = self._pending
        if not pending or self.file is None:
            return
        self._pending = []
        stamp, limit, chunk = _STAMP.pack, self.limit, []
        for t, frame in pending:
            record = stamp(int(t * 1e6) & ~3) + frame
            if limit is not None and self.written + len(record) > limit and self.written > 0:
                self.file.write(b"".join(chunk))
                chunk = []
                self._rotate()
            chunk.append(record)
            self.written += len(record)
        self.file.write(b"".join(chunk))

    def drain_batch(self) -> None:
        """:meth:`drain` once ``BATCH_RECORDS`` records are held (the link's call after each setpoint)."""
        if len(self._pending) >= BATCH_RECORDS:
            self.drain()

    def _rotate(self) -> None:
        self.file.close()
        os.replace(self.path, self.old_path)
        self.file = open(self.path, "wb")
        self.written = 0
        self.rotations += 1

    def size_bytes(self) -> int:
        """Bytes on disk in both files (after a flush)."""
        if self.file is not None:
            self.drain()
            self.file.flush()
        return sum(p.stat().st_size for p in (self.path, self.old_path) if p.exists())

    def close(self) -> None:
        if self.file is None:
            return
        try:
            self.drain()
        finally:
            f, self.file = self.file, None
            try:
                f.flush()
                os.fsync(f.fileno())
            finally:
                f.close()
