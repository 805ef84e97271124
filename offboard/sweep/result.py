"""What a sweep invocation returns (:class:`SweepResult`) and what each invocation logs in OUT/invocations.jsonl:
below both :mod:`.run` (which makes them) and :mod:`.digest` (which reads them)."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from .spec import SweepSpec
from .table import RunRow

__all__ = ["SweepResult", "Invocation", "INVOCATIONS", "log_invocation", "invocations"]


@dataclass
class SweepResult:
    spec: SweepSpec
    out: Path
    rows: list[RunRow]  # the spec's rows in the grid's order (those that exist)
    ran: int = 0
    skipped: int = 0
    failed: int = 0
    wall_s: float = 0.0
    executor: str = ""
    interrupted: bool = False
    written: list[Path] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return len(self.rows) == self.spec.n_cells


INVOCATIONS = "invocations.jsonl"


@dataclass(frozen=True)
class Invocation:
    """One invocation of a sweep, as OUT/invocations.jsonl keeps it (one JSON object a line)."""

    ended: str  # local time, ISO 8601
    executor: str
    ran: int
    skipped: int
    failed: int
    wall_s: float
    interrupted: bool


def log_invocation(out: Path, result: SweepResult) -> None:
    """One line per invocation of the sweep in OUT/invocations.jsonl (the digest sums them)."""
    inv = Invocation(time.strftime("%Y-%m-%dT%H:%M:%S%z"), result.executor, result.ran, result.skipped,
                     result.failed, round(result.wall_s, 3), result.interrupted)
    fd = os.open(out / INVOCATIONS, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, (json.dumps(dataclasses.asdict(inv)) + "\n").encode())
    finally:
        os.close(fd)


def invocations(out: Path) -> list[Invocation]:
    """Every invocation logged in OUT (a line that is not a whole record is skipped)."""
    path = out / INVOCATIONS
    if not path.exists():
        return []
    found = []
    for line in path.read_text().splitlines():
        try:
            found.append(Invocation(**json.loads(line)))
        except (ValueError, TypeError):
            continue
    return found
