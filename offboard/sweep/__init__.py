"""Studies at scale: ``python -m offboard sweep SPEC.toml``.

A spec (:mod:`.spec`) names a base config and mission, axes over any ``--set`` key, the controllers and the
repeats. Every cell (:mod:`.cells`) is flown by the same code as ``simulate`` (``run_simulation`` + ``summarize``),
on a local process pool or a Dask cluster (:mod:`.executors`), into one resumable table (:mod:`.table`), then the
outcome map, the RMS distributions (:mod:`.figures`) and a digest (:mod:`.digest`). :func:`run_sweep` does it all.
"""

from __future__ import annotations

from .executors import ExecutorError
from .run import SweepOptions, SweepResult, default_workers, run_sweep, summary_line
from .spec import Axis, SweepSpec, load_spec
from .table import ResultsTable, RunFigures, RunRow

__all__ = ["Axis", "SweepSpec", "load_spec", "SweepOptions", "SweepResult", "run_sweep", "summary_line",
           "default_workers", "ExecutorError", "ResultsTable", "RunFigures", "RunRow"]
