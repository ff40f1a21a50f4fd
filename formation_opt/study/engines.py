"""Execution engines: a local process pool (default) or an existing Dask distributed
cluster. Both take the same :class:`~formation_opt.study.tasks.Task` list and hand every
finished row to a callback in completion order; neither raises for a failed task."""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import threading
import time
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


#: Seconds between two checks of a pool worker that its parent is still alive.
PARENT_CHECK_S = 1.0


def _exit_with_parent(parent: int) -> None:
    """Exit this process (at once, mid-task) when process ``parent`` is no longer its
    parent: the study was killed, so nobody will read the result."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_CHECK_S)
        os._exit(1)

    threading.Thread(target=watch, name="formation-opt-parent-watch", daemon=True).start()


def _init_worker(parent: int) -> None:
    os.environ.update(THREAD_ENV)  # for anything the worker starts later
    _exit_with_parent(parent)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Terminate a pool's worker processes (the study is being interrupted: their
    tasks' rows would be lost anyway) and shut the pool down without waiting."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(Exception):
            proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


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
                max_workers=min(workers, len(pending)), mp_context=ctx,
                initializer=_init_worker, initargs=(os.getpid(),),
            )  # fmt: skip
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
                _stop_workers(pool)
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


#: Seconds to reach a Dask scheduler before ``--scheduler`` counts as unreachable.
CONNECT_TIMEOUT_S = 2.0
#: Default seconds to wait for a first Dask worker, and for one to come back when a
#: study has none left.
WORKER_TIMEOUT_S = 30.0
#: Seconds between two health checks of the cluster while waiting for results.
POLL_S = 0.2


def connect_dask(scheduler: Any, worker_timeout: float = WORKER_TIMEOUT_S) -> Any:
    """A ``distributed.Client`` on ``scheduler`` with at least one worker connected.

    Parameters
    ----------
    scheduler
        Scheduler address (``tcp://host:port``) or an existing ``distributed.Client``
        (returned as it is, once it has a worker).
    worker_timeout
        Seconds to wait for the first worker.

    Raises
    ------
    ScenarioError
        (``--scheduler``) Dask is not installed, the scheduler cannot be reached within
        :data:`CONNECT_TIMEOUT_S`, or no worker connects within ``worker_timeout``.
    """
    from formation_opt.errors import ScenarioError

    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ScenarioError("--scheduler", "needs Dask: pip install 'formation-opt[dask]'") from exc
    own = not isinstance(scheduler, Client)
    if own:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            raise ScenarioError(
                "--scheduler", f"cannot reach a Dask scheduler at {scheduler!r} within "
                f"{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__}: {one_line(str(exc), 200)})",
            ) from None  # fmt: skip
    else:
        client = scheduler
    try:
        client.wait_for_workers(1, timeout=worker_timeout)
    except (TimeoutError, OSError):
        where = getattr(client.scheduler, "address", scheduler)
        if own:
            client.close()
        raise ScenarioError(
            "--scheduler", f"no Dask worker connected to the scheduler at {where} within "
            f"{worker_timeout:g} s; start workers (`dask worker {where}`) or raise "
            "--worker-timeout",
        ) from None  # fmt: skip
    return client


def _n_workers(client: Any) -> int | None:
    """Workers the scheduler knows now, or None when the scheduler is out of reach."""
    if client.status != "running":
        return None
    try:
        return len(client.scheduler_info(n_workers=-1).get("workers", {}))
    except Exception:  # the connection broke while asking
        return None


def run_dask(
    tasks: Sequence[Task], on_row: OnRow, client: Any, worker_timeout: float = WORKER_TIMEOUT_S
) -> list[tuple[Task, str]]:
    """Run ``tasks`` on a Dask cluster (a client from :func:`connect_dask`).

    Parameters
    ----------
    tasks
        The tasks (the workers must be able to import ``formation_opt``).
    on_row
        Called in the client with each finished row, in completion order.
    client
        A connected ``distributed.Client``.
    worker_timeout
        Seconds the cluster may go without any worker (all died or left) before the
        remaining tasks are given up.

    Returns
    -------
    list of (Task, str)
        The tasks lost to the cluster, each with why: cancelled (the scheduler was lost),
        a worker that died running it (``KilledWorker``), or no worker left. Their rows
        are not results, so ``on_row`` never sees them.

    Notes
    -----
    Workers started by a Dask nanny get ``OMP_NUM_THREADS=1`` etc. by default
    (``distributed.nanny.pre-spawn-environ``); set ``NUMBA_NUM_THREADS=1`` in the
    worker's environment too.
    """
    from distributed import as_completed

    token = uuid.uuid4().hex[:8]
    futures = client.map(
        run_task_obj, list(tasks), pure=False,
        key=[f"formation-opt-study-{token}-{k}" for k in range(len(tasks))],
    )  # fmt: skip
    by_key = {f.key: t for f, t in zip(futures, tasks, strict=True)}
    pending = dict(zip((f.key for f in futures), futures, strict=True))
    lost: list[tuple[Task, str]] = []
    ac = as_completed(futures, loop=client.loop)
    last_worker = time.monotonic()
    try:
        while pending:
            batch = ac.next_batch(block=False)
            if not batch:
                n = _n_workers(client)
                if n:
                    last_worker = time.monotonic()
                elif time.monotonic() - last_worker > worker_timeout:
                    why = ("the scheduler is out of reach" if n is None else
                           "no Dask worker left")  # fmt: skip
                    lost += [(by_key[k], f"{why} for {worker_timeout:g} s") for k in pending]
                    client.cancel(list(pending.values()))
                    break
                time.sleep(POLL_S)
                continue
            for fut in batch:
                task = by_key[fut.key]
                pending.pop(fut.key, None)
                row = None
                if fut.status == "finished":
                    try:
                        row = fut.result()
                    except Exception as exc:  # e.g. the scheduler went away meanwhile
                        lost.append((task, f"{type(exc).__name__}: {exc}"))
                elif fut.status == "error":
                    exc = fut.exception()
                    if type(exc).__name__ == "KilledWorker":
                        lost.append((task, f"KilledWorker: {exc}"))
                    else:
                        row = error_row(task, f"{type(exc).__name__}: {exc}")
                else:  # cancelled (the scheduler was lost) or its data lost
                    lost.append((task, f"{fut.status}: the cluster dropped it"))
                fut.release()
                if row is not None:
                    on_row(row)
    except BaseException:
        with contextlib.suppress(Exception):
            client.cancel(list(pending.values()))
        raise
    return lost
