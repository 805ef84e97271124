"""The sweep's progress on stderr: a bar with the count, the elapsed time and an estimate of the time left.

On a terminal one line redrawn in place; otherwise one line per finished run (logs, CI). The estimate is the mean
wall time per run finished in this invocation times the runs left (cells skipped as done do not count)."""

from __future__ import annotations

import sys
import time

__all__ = ["SweepProgress", "clock"]


def clock(seconds: float | None) -> str:
    """h:mm:ss or m:ss; '?' when unknown."""
    if seconds is None:
        return "?"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class SweepProgress:
    def __init__(self, total: int, skipped: int, enabled: bool = True, stream=None, width: int = 30):
        self.total, self.skipped, self.enabled, self.width = total, skipped, enabled, width
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.done = 0  # finished in this invocation
        self.failed = 0
        self.t0 = time.monotonic()

    def eta_s(self) -> float | None:
        left = self.total - self.skipped - self.done
        if self.done == 0:
            return None
        return (time.monotonic() - self.t0) / self.done * left

    def line(self, note: str = "") -> str:
        n = self.skipped + self.done
        frac = n / self.total if self.total else 1.0
        fill = int(self.width * frac)
        bar = "#" * fill + "-" * (self.width - fill)
        fail = f", {self.failed} failed" if self.failed else ""
        return (f"sweep [{bar}] {n}/{self.total} ({100 * frac:3.0f}%{fail})  elapsed "
                f"{clock(time.monotonic() - self.t0)}  ETA {clock(self.eta_s())}  {note}")

    def start(self) -> None:
        if self.enabled:
            done = f"{self.skipped} done before, " if self.skipped else ""
            self._write(f"sweep: {self.total} runs, {done}{self.total - self.skipped} to run")

    def update(self, note: str, failed: bool = False) -> None:
        self.done += 1
        self.failed += int(failed)
        if self.enabled:
            self._write(self.line(note), redraw=self.tty)

    def finish(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()

    def _write(self, text: str, redraw: bool = False) -> None:
        if redraw:
            self.stream.write("\r" + text[:160].ljust(160))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
