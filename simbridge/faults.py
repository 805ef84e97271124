"""Seeded fault injection on datagrams, in both directions: loss, fixed delay, duplication.

Each direction has its own ``random.Random`` derived from the seed, so a run with the same seed and the same
traffic drops and duplicates the same datagrams. Delay is network delay, on the wall clock, in both modes.
"""

from __future__ import annotations

import heapq
import itertools
import random

__all__ = ["FaultInjector"]


class FaultInjector:
    def __init__(self, loss: float = 0.0, delay_ms: float = 0.0, duplicate: float = 0.0, seed: int = 0):
        for name, p in (("loss", loss), ("duplicate", duplicate)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"--{name} must be a probability in [0, 1], got {p}")
        if not delay_ms >= 0.0:
            raise ValueError(f"--delay-ms must be >= 0, got {delay_ms}")
        self.loss, self.delay_s, self.duplicate = float(loss), float(delay_ms) / 1000.0, float(duplicate)
        self.rng = {"in": random.Random(f"{seed}/in"), "out": random.Random(f"{seed}/out")}
        self.queue: list = []  # heap of (release_time, seq, direction, data, addr)
        self._seq = itertools.count()
        self.counts = {"in_dropped": 0, "out_dropped": 0, "in_duplicated": 0, "out_duplicated": 0,
                       "in_delayed": 0, "out_delayed": 0}

    @property
    def active(self) -> bool:
        return self.loss > 0 or self.delay_s > 0 or self.duplicate > 0

    def apply(self, direction: str, data: bytes, addr, now: float) -> list:
        """Datagrams to pass on right now as [(data, addr)]; delayed ones are queued for :meth:`due`."""
        rng = self.rng[direction]
        if self.loss > 0 and rng.random() < self.loss:
            self.counts[f"{direction}_dropped"] += 1
            return []
        copies = 1
        if self.duplicate > 0 and rng.random() < self.duplicate:
            copies = 2
            self.counts[f"{direction}_duplicated"] += 1
        if self.delay_s > 0:
            for _ in range(copies):
                heapq.heappush(self.queue, (now + self.delay_s, next(self._seq), direction, data, addr))
            self.counts[f"{direction}_delayed"] += copies
            return []
        return [(data, addr)] * copies

    def due(self, now: float) -> list:
        """Delayed datagrams whose time has come, as [(direction, data, addr)], in order."""
        out = []
        while self.queue and self.queue[0][0] <= now:
            _, _, direction, data, addr = heapq.heappop(self.queue)
            out.append((direction, data, addr))
        return out

    def next_release(self) -> float | None:
        return self.queue[0][0] if self.queue else None
