"""The flight's tlog (DESIGN 8), size-capped and rotated (issue 10: a long flight must not fill the disk).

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


class TlogWriter:
    """Append records to ``path``; ``max_bytes`` None (or 0) means no cap. ``rotations`` counts the rotations."""

    def __init__(self, path: str | Path, max_bytes: int | None = None):
        self.path = Path(path)
        self.old_path = self.path.with_name(self.path.name + ".1")
        self.max_bytes = int(max_bytes) if max_bytes else None
        self.limit = None if self.max_bytes is None else max(self.max_bytes // 2, 1)
        self.rotations = 0
        self.written = 0  # bytes in the current file
        if self.old_path.exists():  # an old run's rotated half would be mistaken for this run's
            self.old_path.unlink()
        self.file = open(self.path, "wb")

    def write(self, frame: bytes, t_unix_s: float | None = None) -> None:
        """One record: the time (now, or ``t_unix_s``) and one MAVLink frame."""
        if self.file is None:
            return
        t = time.time() if t_unix_s is None else t_unix_s
        record = struct.pack(">Q", int(t * 1e6) & ~3) + frame
        if self.limit is not None and self.written + len(record) > self.limit and self.written > 0:
            self._rotate()
        self.file.write(record)
        self.written += len(record)

    def _rotate(self) -> None:
        self.file.close()
        os.replace(self.path, self.old_path)
        self.file = open(self.path, "wb")
        self.written = 0
        self.rotations += 1

    def size_bytes(self) -> int:
        """Bytes on disk in both files (after a flush)."""
        if self.file is not None:
            self.file.flush()
        return sum(p.stat().st_size for p in (self.path, self.old_path) if p.exists())

    def close(self) -> None:
        f, self.file = self.file, None
        if f is None:
            return
        try:
            f.flush()
            os.fsync(f.fileno())
        finally:
            f.close()
