"""Execution engines: a local process pool (default) or an existing Dask distributed
cluster. Both take the same :class:`~formation_opt.study.tasks.Task` list and hand every
finished row to a callback in completion order; neither raises for a failed task."""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from formation_opt.study.tasks import Task, one_line, run_task_obj

log = logging.getLogger(__name__)

THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}
"""One BLAS / OpenMP / numba thread per worker: parallelism comes from the processes."""

OnRow = Callable[[dict[str, Any]], None]


def default_workers() -> int:
    """Number of cores available to this process."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def error_row(task: Task, message: str) -> dict[str, Any]:
    """The row of a task the engine could not run (e.g. its worker died)."""
    row = task.columns()
    row.update(error=one_line(message), task_wall_s=None)
    return row


@contextlib.contextmanager
def environment(values: Mapping[str, str]) -> Iterator[None]:
    """Set environment variables for the duration of the block (spawned workers inherit
    them before they import numpy or numba), then restore the previous values."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _init_worker() -> None:
    os.environ.update(THREAD_ENV)  # for anything the worker starts later


def run_local(
    tasks: Sequence[Task],
    on_row: OnRow,
    workers: int | None = None,
    max_restarts: int = 2,
    fn: Callable[[Task], dict[str, Any]] = run_task_obj,
) -> None:
    """Run ``tasks`` on a pool of ``workers`` spawned processes.

    Parameters
    ----------
    tasks
        The tasks.
    on_row
        Called in the parent with each finished row, in completion order.
    workers
        Pool size (default :func:`default_workers`).
    max_restarts
        If a worker process dies (the pool breaks), the unfinished tasks are resubmitted
        to a new pool up to this many times; after that they become error rows.
    fn
        The task function (module-level, importable by the workers); default
        :func:`~formation_opt.study.tasks.run_task_obj`.
    """
    workers = max(1, workers or default_workers())
    pending = list(tasks)
    restarts = 0
    ctx = multiprocessing.get_context("spawn")
    while pending:
        broken: list[Task] = []
        with environment(THREAD_ENV):
            pool = ProcessPoolExecutor(
                max_workers=min(workers, len(pending)), mp_context=ctx, initializer=_init_worker
            )
            try:
                futures = {pool.submit(fn, t): t for t in pending}
                not_done = set(futures)
                while not_done:
                    done, not_done = wait(not_done, return_when=FIRST_COMPLETED)
                    for fut in sorted(done, key=lambda f: futures[f].key):
                        task = futures[fut]
                        try:
                            row = fut.result()
                        except BrokenProcessPool:
                            broken.append(task)
                            continue
                        except Exception as exc:  # e.g. unpicklable result
                            row = error_row(task, f"{type(exc).__name__}: {exc}")
                        on_row(row)
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
            pool.shutdown(wait=True)
        if not broken:
            return
        restarts += 1
        if restarts > max_restarts:
            for task in broken:
                on_row(error_row(task, "BrokenProcessPool: a worker process died while "
                                       "this task was pending or running"))  # fmt: skip
            return
        log.warning("a worker process died; resubmitting %d unfinished tasks", len(broken))
        pending = sorted(broken, key=lambda t: t.key)


def run_dask(tasks: Sequence[Task], on_row: OnRow, scheduler: Any) -> None:
    """Run ``tasks`` on an existing Dask distributed cluster.

    Parameters
    ----------
    tasks
        The tasks (the workers must be able to import ``formation_opt``).
    on_row
        Called in the client with each finished row, in completion order.
    scheduler
        Scheduler address (``tcp://host:port``) or a ``distributed.Client``.

    Notes
    -----
    Workers started by a Dask nanny get ``OMP_NUM_THREADS=1`` etc. by default
    (``distributed.nanny.pre-spawn-environ``); set ``NUMBA_NUM_THREADS=1`` in the
    worker's environment too.
    """
    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # pragma: no cover - depends on the install
        from formation_opt.errors import ScenarioError

        raise ScenarioError("--scheduler", "needs Dask: pip install 'formation-opt[dask]'") from exc
    own = not isinstance(scheduler, Client)
    if own:
        try:
            client = Client(scheduler, timeout="30s")
        except (OSError, TimeoutError, ValueError) as exc:
            from formation_opt.errors import ScenarioError

            raise ScenarioError(
                "--scheduler", f"cannot reach a Dask scheduler at {scheduler!r} ({exc})"
            ) from None
    else:
        client = scheduler
    try:
        token = uuid.uuid4().hex[:8]
        futures = client.map(
            run_task_obj, list(tasks), pure=False,
            key=[f"formation-opt-study-{token}-{k}" for k in range(len(tasks))],
        )  # fmt: skip
        by_key = {f.key: t for f, t in zip(futures, tasks, strict=True)}
        try:
            for fut in as_completed(futures):
                task = by_key[fut.key]
                if fut.status == "finished":
                    row = fut.result()
                elif fut.status == "cancelled":
                    row = error_row(task, "CancelledError: the task was cancelled on the cluster")
                else:  # e.g. KilledWorker: the worker died running it
                    exc = fut.exception()
                    row = error_row(task, f"{type(exc).__name__}: {exc}")
                fut.release()
                on_row(row)
        except BaseException:
            client.cancel(futures)
            raise
    finally:
        if own:
            client.close()
