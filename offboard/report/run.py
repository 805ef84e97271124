"""Reading a run folder (docs/design.md §8): ``controller.csv`` by column name, ``summary.json`` and ``config.json``."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

__all__ = ["ReportError", "load_run", "Run", "DEFAULT_JUMP_S"]

DEFAULT_JUMP_S = 30.0  # the paper's disturbance jump, when a run folder does not say


class ReportError(ValueError):
    """A run folder cannot be read or reported."""


# ----------------------------------------------------------------------------------------------------- reading
def load_run(run_dir) -> tuple[dict[str, np.ndarray], dict]:
    """Read ``controller.csv`` (and ``summary.json`` if present) of a run folder.

    Returns ``(columns, summary)``: a dict column name -> 1-D float array, and the summary dict ({} if absent).
    Raises ReportError (with the path) if the folder or csv is missing or malformed.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ReportError(f"run folder not found: {run_dir}")
    csv = run_dir / "controller.csv"
    if not csv.is_file():
        raise ReportError(f"no controller.csv in run folder: {csv}")
    try:
        with csv.open("r", encoding="utf-8") as fh:
            header = fh.readline().strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ReportError(f"cannot read {csv}: {exc}") from exc
    if header.startswith("#"):
        header = header.lstrip("#").strip()
    names = [n.strip() for n in header.split(",")]
    if not header or any(not n for n in names) or _is_number(names[0]):
        raise ReportError(f"{csv}: first line is not a header of column names")
    if len(set(names)) != len(names):
        raise ReportError(f"{csv}: duplicate column names in header")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data": reported below instead
            data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2, dtype=float)
    except (ValueError, OSError) as exc:
        raise ReportError(f"{csv}: malformed data: {exc}") from exc
    if data.shape[0] == 0:
        raise ReportError(f"{csv}: no data rows")
    if data.shape[1] != len(names):
        raise ReportError(f"{csv}: header has {len(names)} columns but rows have {data.shape[1]}")
    columns = {n: data[:, i].copy() for i, n in enumerate(names)}
    if "t_s" not in columns:
        raise ReportError(f"{csv}: no t_s column")

    summary: dict = {}
    sj = run_dir / "summary.json"
    if sj.is_file():
        try:
            summary = json.loads(sj.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ReportError(f"{sj}: malformed summary: {exc}") from exc
        if not isinstance(summary, dict):
            raise ReportError(f"{sj}: summary is not a JSON object")
    return columns, summary


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True



class Run:
    """One loaded run with safe column access (missing columns read as NaN)."""

    def __init__(self, run_dir, columns: dict[str, np.ndarray], summary: dict):
        self.dir = Path(run_dir)
        self.c = columns
        self.s = summary
        self.t = columns["t_s"]
        self.n = len(self.t)
        self.label = str(summary.get("controller") or self.dir.name)
        self._scenario_cache: dict | None = None

    def has(self, name: str) -> bool:
        return name in self.c

    def __getitem__(self, name: str) -> np.ndarray:
        v = self.c.get(name)
        return v if v is not None else np.full(self.n, np.nan)

    @property
    def t_end(self) -> float:
        return float(np.nanmax(self.t)) if self.n else 0.0

    def _scenario(self) -> dict:
        """The run's scenario settings: config.json's [scenario] (written next to the csv), else {}."""
        if self._scenario_cache is None:
            self._scenario_cache = {}
            cj = self.dir / "config.json"
            try:
                sc = json.loads(cj.read_text(encoding="utf-8")).get("scenario") if cj.is_file() else None
            except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
                sc = None  # the figures do not need it: fall back to the paper's t = 30 s
            if isinstance(sc, dict):
                self._scenario_cache = sc
        return self._scenario_cache

    def jump_s(self) -> float | None:
        """Disturbance jump time if it falls inside the run (else None). From summary.json or config.json's
        scenario (disturbance_jump_s, disturbance), else the paper's 30 s."""
        sc = self._scenario()
        jump = self.s.get("disturbance_jump_s", sc.get("disturbance_jump_s", DEFAULT_JUMP_S))
        if self.s.get("disturbance", sc.get("disturbance")) is False:
            return None
        try:
            jump = float(jump)
        except (TypeError, ValueError):
            return None
        if not np.isfinite(jump) or self.n == 0 or not (float(np.nanmin(self.t)) < jump <= self.t_end):
            return None
        return jump

    def limits(self) -> tuple[float | None, list[float | None]]:
        lim = self.s.get("limits")
        thrust, torque = None, [None, None, None]
        if isinstance(lim, dict):
            thrust = _as_float(lim.get("thrust_N"))
            tq = lim.get("torque_N_m")
            if isinstance(tq, (list, tuple)) and len(tq) == 3:
                torque = [_as_float(v) for v in tq]
        return thrust, torque


def _as_float(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None
