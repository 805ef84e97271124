"""The cells of a sweep and the one function a worker runs: :func:`run_task` (the same code as ``simulate``).

A cell is one run: the axes' values, a controller and a repeat. Its key is a hash of its resolved values: the
effective configuration (the base, the spec's ``set``, the axes' values and the repeat's seeds, as ``config.json``
would show it, less the file name), the controller, the mission (as its file structure) and the duration. The same
cell has the same key in any sweep, from any folder; change anything it depends on and it is a new cell. A cell
whose configuration does not load is keyed by its --set texts instead (it is recorded as failed).

A :class:`CellTask` carries everything a worker needs (the config document and the mission, not file names), so a
worker of a Dask cluster needs the package installed and nothing else.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass

from ..config import ConfigError, config_from_dict, config_to_dict
from ..mission import Mission, load_mission
from ..mission.loader import mission_to_dict
from .spec import SweepSpec, cell_grid, toml_literal
from .table import RunFigures, RunRow

__all__ = ["Cell", "CellTask", "make_cells", "make_tasks", "run_task", "KEY_VERSION"]

KEY_VERSION = 1  # part of every key: bump it when the meaning of a run changes without its values changing


@dataclass(frozen=True)
class Cell:
    """One run of the sweep."""

    index: int  # its place in the table (the grid's order)
    controller: str
    repeat: int
    values: tuple[tuple[str, object], ...]  # (axis key, value) in the spec's order
    overrides: tuple[str, ...]  # every --set text of this run, in the order applied
    key: str  # hash of the resolved values (module docstring)


@dataclass(frozen=True)
class CellTask:
    """What a worker gets for one cell: nothing in it refers to a file."""

    cell: Cell
    document: dict  # the base config document (offboard.config.read_document)
    where: str  # the base config's name, for error messages
    mission: Mission
    duration_s: float | None
    mcap: bool = False  # also return the run's flight.mcap (bytes)


def _key(spec: SweepSpec, overrides: tuple[str, ...], controller: str, mission: dict) -> str:
    try:
        cfg = config_from_dict(spec.config_document, str(spec.config), overrides)
        resolved: dict = {k: v for k, v in config_to_dict(cfg).items() if k not in ("source", "overrides")}
    except ConfigError:
        resolved = {"base": spec.config_document, "overrides": list(overrides)}
    blob = json.dumps({"v": KEY_VERSION, "config": resolved, "controller": controller, "mission": mission,
                       "duration_s": spec.duration_s}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def make_cells(spec: SweepSpec) -> list[Cell]:
    """Every cell of the spec, in the table's order (:func:`~.spec.cell_grid`)."""
    mission = mission_to_dict(load_mission(spec.mission))
    cells = []
    for i, (values, controller, repeat) in enumerate(cell_grid(spec)):
        overrides = (spec.fixed + tuple(f"{k}={toml_literal(v)}" for k, v in values)
                     + tuple(f"{k}={spec.seed + repeat}" for k in spec.repeat_seeds))
        cells.append(Cell(i, controller, repeat, values, overrides, _key(spec, overrides, controller, mission)))
    return cells


def make_tasks(spec: SweepSpec, cells: list[Cell], mcap: bool = False) -> list[CellTask]:
    mission = load_mission(spec.mission)
    return [CellTask(c, spec.config_document, str(spec.config), mission, spec.duration_s, mcap) for c in cells]


def _error_text(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}"
    return " ".join(text.split())[:500]  # one line in the table


def run_task(task: CellTask) -> tuple[RunRow, bytes | None]:
    """Fly one cell offline, exactly as ``python -m offboard simulate`` does (``run_simulation`` then
    ``summarize``), and return its table row (and its flight.mcap if asked). Never raises: an error is the row's
    ``error``."""
    from ..runlog import git_commit, summarize
    from ..sim import run_simulation

    c = task.cell
    t0 = time.perf_counter()
    blob = None
    try:
        cfg = config_from_dict(task.document, task.where, c.overrides)
        mission = task.mission  # the spec's, unless the cell sets scenario.mission (an axis over missions)
        if any(o.partition("=")[0] == "scenario.mission" for o in c.overrides):
            mission = load_mission(cfg.scenario.mission)
        res = run_simulation(cfg, c.controller, task.duration_s, progress=False, mission=mission)
        summary = summarize(res)
        figures, error, commit = RunFigures.from_summary(summary), "", summary.get("commit") or ""
        if task.mcap:
            from ..foxglove.record import mcap_of_result

            blob = mcap_of_result(res)
    except Exception as exc:  # a failing cell is recorded, not fatal
        figures, error, commit = None, _error_text(exc), git_commit() or ""
    row = RunRow(key=c.key, cell=c.index, controller=c.controller, repeat=c.repeat, values=c.values,
                 figures=figures, wall_s=time.perf_counter() - t0, commit=commit, error=error)
    return row, blob
