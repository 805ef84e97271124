"""A whole sweep: the spec's cells, minus those already in the table, run where asked; then figures and digest.

Output folder (``--out``, default ``runs/sweep-<name>``):

* ``results.csv``: one row per run (:mod:`.table`), appended as each run finishes;
* ``outcome_map.png``, ``rms.png``, ``digest.md``: written when every cell has a row (:mod:`.figures`,
  :mod:`.digest`);
* ``spec.toml``: a copy of the spec as run; ``runs/<key>/flight.mcap`` with ``--mcap``.

Resuming: a cell whose key (:mod:`.cells`) has a row without an error is done and skipped; a failed cell is run
again (its new row replaces the old one when the table is rewritten). Ctrl-C (or SIGTERM) stops the workers, keeps
every row written, and the next invocation carries on.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import time
from dataclasses import dataclass
from pathlib import Path

from .cells import Cell, make_cells, make_tasks
from .digest import write_digest
from .executors import run_dask, run_local
from .figures import outcome_map, rms_figure
from .progress import SweepProgress, clock
from .result import SweepResult, invocations, log_invocation  # noqa: F401  (invocations: for the callers of before)
from .spec import load_spec, toml_literal
from .table import ResultsTable, RunRow

__all__ = ["SweepOptions", "SweepResult", "run_sweep", "default_workers", "ordered_rows"]


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class SweepOptions:
    spec: Path
    out: Path | None = None
    workers: int | None = None  # None: the core count
    dask: str | None = None  # a scheduler address: run on that cluster instead
    mcap: bool = False
    quiet: bool = False
    figures: bool = True
    timeout_s: float = 7 * 24 * 3600.0  # every wait is bounded; a sweep can be long


def ordered_rows(cells: list[Cell], rows: list[RunRow]) -> tuple[list[RunRow], list[RunRow]]:
    """(the spec's rows in the grid's order, the rows of cells not in the spec); a later row of the same key wins
    over an earlier one (a failed cell run again)."""
    latest: dict[str, RunRow] = {}
    for r in rows:
        if r.key not in latest or r.ok or not latest[r.key].ok:
            latest[r.key] = r
    mine = [latest.pop(c.key) for c in cells if c.key in latest]
    return mine, list(latest.values())


def _write_mcap(out: Path, key: str, blob: bytes) -> None:
    folder = out / "runs" / key
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / "flight.mcap.tmp"
    tmp.write_bytes(blob)
    os.replace(tmp, folder / "flight.mcap")


def _note(row: RunRow) -> str:
    vals = " ".join(f"{k}={toml_literal(v)}" for k, v in row.values)
    return f"last: {row.controller} {vals} -> {row.outcome if row.ok else 'ERROR ' + row.error[:60]}"


class _Signals:
    """While the sweep runs, Ctrl-C and SIGTERM stop it (rows kept), even when the shell that started it in the
    background left SIGINT ignored. Inside :meth:`holding` a stop waits until the block is done, so that a row
    written to the table is always counted with it (the interrupt came between the two once: a resumed sweep's
    record said "ran 0" of an invocation that had written its row)."""

    def __init__(self):
        self.held, self.pending = 0, False

    @contextlib.contextmanager
    def holding(self):
        self.held += 1
        try:
            yield
        finally:
            self.held -= 1
            if not self.held and self.pending:
                self.pending = False
                raise KeyboardInterrupt

    def __enter__(self):
        def handler(signum, frame):
            if self.held:
                self.pending = True
                return
            raise KeyboardInterrupt

        self.old = {}
        try:
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.old[sig] = signal.signal(sig, handler)
        except ValueError:  # not the main thread: leave the signals alone
            pass
        return self

    def __exit__(self, *exc):
        for sig, old in self.old.items():
            signal.signal(sig, old)


def run_sweep(opts: SweepOptions) -> SweepResult:
    """Run (or resume) the sweep of ``opts.spec``; ConfigError for a bad spec, ExecutorError for --dask trouble."""
    spec = load_spec(opts.spec)
    out = Path(opts.out) if opts.out else Path("runs") / f"sweep-{spec.name}"
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(spec.path, out / "spec.toml")
    cells = make_cells(spec)
    table = ResultsTable(out / "results.csv", [a.key for a in spec.axes])
    done = {r.key for r in table.read() if r.ok}
    todo = [c for c in cells if c.key not in done]
    workers = opts.workers or default_workers()
    executor = f"dask {opts.dask}" if opts.dask else f"local, {workers} workers"
    result = SweepResult(spec, out, [], skipped=len(cells) - len(todo), executor=executor)
    bar = SweepProgress(len(cells), result.skipped, enabled=not opts.quiet)
    bar.start()

    signals = _Signals()

    def on_result(row: RunRow, blob: bytes | None) -> None:
        with signals.holding():  # the row and its count together (an interrupt in the mcap write keeps both)
            table.append(row)
            result.ran += 1
            result.failed += int(not row.ok)
        if blob is not None:
            _write_mcap(out, row.key, blob)
        bar.update(_note(row), failed=not row.ok)

    t0 = time.monotonic()
    tasks = make_tasks(spec, todo, mcap=opts.mcap)
    try:
        with signals:
            if opts.dask:
                run_dask(tasks, opts.dask, on_result, opts.timeout_s)
            else:
                run_local(tasks, workers, on_result, opts.timeout_s)
    except KeyboardInterrupt:
        result.interrupted = True
    finally:
        bar.finish()
        result.wall_s = time.monotonic() - t0
    mine, others = ordered_rows(cells, table.read())
    table.rewrite(mine + others)
    result.rows = mine
    log_invocation(out, result)
    if result.complete and opts.figures:
        result.written = _outputs(result, others)
    return result


def _outputs(result: SweepResult, others: list[RunRow]) -> list[Path]:

    out = result.out
    paths = [outcome_map(result.spec, result.rows, out / "outcome_map.png"),
             rms_figure(result.spec, result.rows, out / "rms.png")]
    paths.append(write_digest(result, out / "digest.md", extra_rows=len(others)))
    return paths


def summary_line(result: SweepResult) -> str:
    n = len(result.rows)
    state = "interrupted" if result.interrupted else ("done" if result.complete else "incomplete")
    fails = sum(1 for r in result.rows if not r.ok)
    return (f"sweep {result.spec.name}: {state}, {n}/{result.spec.n_cells} runs in the table ({fails} failed); "
            f"this time ran {result.ran}, skipped {result.skipped} done, {clock(result.wall_s)} "
            f"({result.executor}) -> {result.out}")
