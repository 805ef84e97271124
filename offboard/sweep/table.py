"""The sweep's results table: ``results.csv``, one row per run, typed as :class:`RunRow` / :class:`RunFigures`.

Columns, in order: ``key`` (the cell's hash), ``cell`` (its place in the grid), ``controller``, ``repeat``, one
column per axis (named by its --set key, the value as TOML text: ``2.5``, ``true``, ``[50.0, 50.0, 50.0]``), the
summary's figures (:class:`RunFigures`, the names of summary.json flattened: ``rms_position_10_30_m`` is
``rms_position_m["10-30"]``), then ``wall_s``, ``commit`` and ``error`` (empty for a run that ran).

Each row is appended as one ``write`` of one line on a file opened for appending, then flushed to the disk, by the
one process that writes the table (the sweep's): an interruption loses at most the run in flight, never a row
written. A last line without its newline (a crash in the middle of that write) is dropped on reading. When the
sweep ends the table is rewritten in the grid's order (to a temporary file, then renamed).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import typing
from dataclasses import dataclass
from pathlib import Path

from ..config import ConfigError, toml_literal, toml_value

__all__ = ["RunFigures", "RunRow", "ResultsTable", "FIGURE_FIELDS"]


@dataclass(frozen=True)
class RunFigures:
    """The figures of one run's summary.json that the table keeps (offboard.runlog.summarize)."""

    outcome: str  # tracked, recovered, handed_over, lost; "not_judged" for a run shorter than the settle time
    tracked: bool | None
    lost_at_s: float | None
    handed_over_at_s: float | None
    handover_reason: str
    recoveries: int
    max_position_error_m: float | None  # after the settle time
    rms_position_10_30_m: float | None
    rms_position_40_60_m: float | None
    rms_attitude_10_60_rad: float | None
    max_position_error_after_30_m: float | None
    envelope_violations: int
    saturation_fraction: float
    neurons_position_final: int
    neurons_attitude_final: int
    ran_to_end: bool  # summary.json ran_to_end (issue 21; before it "completed")
    nonfinite: bool
    simulated_s: float
    stop_reason: str

    @classmethod
    def from_summary(cls, s: dict) -> "RunFigures":
        n = s["neurons"]
        return cls(
            outcome=s["outcome"] or "not_judged", tracked=s["tracked"], lost_at_s=s["lost_at_s"],
            handed_over_at_s=s["handed_over_at_s"], handover_reason=s["handover_reason"],
            recoveries=int(s["recoveries"]), max_position_error_m=s["max_position_error_m"],
            rms_position_10_30_m=s["rms_position_m"].get("10-30"),
            rms_position_40_60_m=s["rms_position_m"].get("40-60"),
            rms_attitude_10_60_rad=s["rms_attitude_rad"].get("10-60"),
            max_position_error_after_30_m=s["max_abs_position_error_m"]["after_30"],
            envelope_violations=int(s["envelope_violations"]), saturation_fraction=float(s["saturation_fraction"]),
            neurons_position_final=int(n["position"]["final"]), neurons_attitude_final=int(n["attitude"]["final"]),
            ran_to_end=bool(s["ran_to_end"] if "ran_to_end" in s else s["completed"]), nonfinite=bool(s["nonfinite"]), simulated_s=float(s["simulated_s"]),
            stop_reason=" ".join(str(s["stop_reason"]).split()))


FIGURE_FIELDS = tuple(f.name for f in dataclasses.fields(RunFigures))
_FIGURE_TYPES = typing.get_type_hints(RunFigures)


@dataclass(frozen=True)
class RunRow:
    """One row of the table: which run, its figures (None when it failed) and its error."""

    key: str
    cell: int
    controller: str
    repeat: int
    values: tuple[tuple[str, object], ...]  # (axis key, value)
    figures: RunFigures | None
    wall_s: float
    commit: str
    error: str = ""

    @property
    def ok(self) -> bool:
        return not self.error and self.figures is not None

    @property
    def outcome(self) -> str:
        return self.figures.outcome if self.ok else "error"

    def value(self, key: str):
        return dict(self.values)[key]


def _text(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v) if not isinstance(v, (list, tuple)) else toml_literal(v)


def _parse(text: str, tp):
    if text == "":
        return "" if tp is str else None
    base = next((a for a in typing.get_args(tp) if a is not type(None)), tp)
    if base is bool:
        return text == "true"
    return base(text)


class ResultsTable:
    """``results.csv`` of one sweep: read what is there, append rows as runs finish, rewrite in order at the end."""

    def __init__(self, path: str | Path, axis_keys: typing.Sequence[str]):
        self.path = Path(path)
        self.axis_keys = tuple(axis_keys)
        self.columns = ("key", "cell", "controller", "repeat") + self.axis_keys + FIGURE_FIELDS + (
            "wall_s", "commit", "error")

    def _line(self, cols) -> bytes:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(cols)
        return buf.getvalue().encode()

    def _row_line(self, row: RunRow) -> bytes:
        vals = dict(row.values)
        figs = [""] * len(FIGURE_FIELDS) if row.figures is None else [
            _text(getattr(row.figures, f)) for f in FIGURE_FIELDS]
        cols = [row.key, row.cell, row.controller, row.repeat] + [_text(vals.get(k)) for k in self.axis_keys]
        return self._line(cols + figs + [f"{row.wall_s:.3f}", row.commit, " ".join(row.error.split())])

    def read(self) -> list[RunRow]:
        """The rows written so far ([] without a file). A partial last line is dropped (and cut from the file);
        a table with other columns (another spec's) is a ConfigError."""
        if not self.path.exists():
            return []
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            data = data[:data.rfind(b"\n") + 1]
            with open(self.path, "r+b") as f:
                f.truncate(len(data))
        lines = list(csv.reader(io.StringIO(data.decode())))
        if not lines:
            return []
        if tuple(lines[0]) != self.columns:
            raise ConfigError(f"{self.path} has other columns than this sweep's (another spec?): use another --out "
                              f"or remove it")
        return [self._from_cols(cols) for cols in lines[1:] if cols]

    def _from_cols(self, cols: list[str]) -> RunRow:
        d = dict(zip(self.columns, cols))
        values = tuple((k, toml_value(d[k])) for k in self.axis_keys)
        figures = None
        if not d["error"]:
            figures = RunFigures(**{f: _parse(d[f], _FIGURE_TYPES[f]) for f in FIGURE_FIELDS})
        return RunRow(key=d["key"], cell=int(d["cell"]), controller=d["controller"], repeat=int(d["repeat"]),
                      values=values, figures=figures, wall_s=float(d["wall_s"] or 0.0), commit=d["commit"],
                      error=d["error"])

    def append(self, row: RunRow) -> None:
        """One row, as one write of one line, flushed to the disk (the header first on a new file)."""
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            if os.fstat(fd).st_size == 0:
                os.write(fd, self._line(self.columns))
            os.write(fd, self._row_line(row))
            os.fsync(fd)
        finally:
            os.close(fd)

    def rewrite(self, rows: typing.Iterable[RunRow]) -> None:
        """The whole table in this order, replacing the file at once."""
        tmp = self.path.with_suffix(".csv.tmp")
        with open(tmp, "wb") as f:
            f.write(self._line(self.columns))
            for row in rows:
                f.write(self._row_line(row))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
