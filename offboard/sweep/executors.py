"""Where the cells run: a local process pool (the default) or a Dask cluster (``--dask ADDRESS``).

Both call the same :func:`~.cells.run_task` on the same :class:`~.cells.CellTask` values, so both give the same
numbers; the results come back as they finish, to one callback in the sweep's own process (the only writer of the
table). An exception that escapes a task (a worker that died) becomes that cell's error row.

``dask.distributed`` is imported only for ``--dask``; without it that option is a one-line error
(:class:`ExecutorError`), and local sweeps need nothing beyond the base dependencies.
"""

from __future__ import annotations

import multiprocessing
import signal
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Callable, Sequence

from .cells import CellTask, run_task
from .table import RunRow

__all__ = ["ExecutorError", "run_local", "run_dask", "failed_row"]

OnResult = Callable[[RunRow, "bytes | None"], None]
_WAIT_S = 1.0  # how often the waiting loops look up (a Ctrl-C is noticed within this)


class ExecutorError(RuntimeError):
    """The executor cannot be used (no dask, no cluster at that address): one line."""


def failed_row(task: CellTask, exc: BaseException) -> RunRow:
    c = task.cell
    text = " ".join(f"{type(exc).__name__}: {exc}".split())[:500]
    return RunRow(key=c.key, cell=c.index, controller=c.controller, repeat=c.repeat, values=c.values,
                  figures=None, wall_s=0.0, commit="", error=f"worker failed: {text}")


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the sweep, which stops them (a terminal sends it to the whole process group)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and end the workers now (the run in flight is lost; it is not in the table)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # before shutdown forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    for proc in procs:
        proc.join(timeout=5.0)


def run_local(tasks: Sequence[CellTask], workers: int, on_result: OnResult, timeout_s: float) -> None:
    """Run every task on ``workers`` processes (spawned: a fresh interpreter each, as a Dask worker is), calling
    ``on_result`` as each finishes. Bounded: gives up (TimeoutError) after ``timeout_s``."""
    if not tasks:
        return
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(tasks))), mp_context=ctx,
                               initializer=_ignore_sigint)
    deadline = time.monotonic() + timeout_s
    try:
        pending = {pool.submit(run_task, t): t for t in tasks}
        while pending:
            if time.monotonic() > deadline:
                raise TimeoutError(f"the sweep did not finish within {timeout_s:.0f} s")
            done, _ = wait(pending, timeout=_WAIT_S, return_when=FIRST_COMPLETED)
            for fut in done:
                task = pending.pop(fut)
                try:
                    row, blob = fut.result()
                except Exception as exc:  # the worker died (BrokenProcessPool) or could not unpickle
                    row, blob = failed_row(task, exc), None
                on_result(row, blob)
    except BaseException:
        _stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _client(address: str):
    try:
        from distributed import Client
    except ImportError:
        raise ExecutorError("--dask needs dask.distributed, which is not installed: "
                            "pip install 'ssnn-appc-offboard[dask]' (or pip install 'dask[distributed]')") from None
    try:
        return Client(address, timeout=30, set_as_default=False)
    except Exception as exc:  # OSError / TimeoutError from the comm layer
        raise ExecutorError(f"cannot reach the Dask scheduler at {address}: {' '.join(str(exc).split())}") from exc


def run_dask(tasks: Sequence[CellTask], address: str, on_result: OnResult, timeout_s: float) -> None:
    """Run every task on the Dask cluster whose scheduler is at ``address`` (e.g. tcp://127.0.0.1:8786), calling
    ``on_result`` as each finishes. The workers need this package installed (the same version). Bounded."""
    if not tasks:
        return
    client = _client(address)
    from distributed import as_completed

    futures = []
    try:
        futures = client.map(run_task, list(tasks), pure=False)
        by_key = {f.key: t for f, t in zip(futures, tasks)}
        for fut in as_completed(futures, loop=client.loop, timeout=timeout_s):
            task = by_key[fut.key]
            try:
                row, blob = fut.result()
            except Exception as exc:  # KilledWorker, a worker without the package ...
                row, blob = failed_row(task, exc), None
            on_result(row, blob)
            fut.release()
    finally:
        try:
            client.cancel(futures)
        finally:
            client.close()
