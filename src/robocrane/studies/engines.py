"""Where the poses of a study are evaluated: in-process, local processes or Dask.

A study is cut into :class:`Task` s — a crane/load (the kernel's constants, 58
numbers), a :class:`~robocrane.studies.grid.PoseGrid` and a flat cell range —
so a task is a few hundred bytes and the worker builds its own poses. Each
task's answer is the per-cell summary (:class:`TaskResult`); the runner puts
the answers back by cell index, so the result is the same whatever the engine,
the number of workers or the order in which the tasks finish.

Engines:

* :class:`LocalEngine` — one process (the default);
* :class:`ProcessEngine` — ``--workers N`` local processes (spawned);
* :class:`DaskEngine` — a Dask cluster: an existing scheduler
  (``--scheduler tcp://HOST:PORT``) or a local cluster of N worker processes
  (``--dask-local N``) bound to 127.0.0.1 with no dashboard.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from robocrane.errors import RobocraneError
from robocrane.studies import _kernel as K
from robocrane.studies.evaluate import evaluate_raw
from robocrane.studies.grid import PoseGrid

MIN_TASK_POSES = 1 << 14
MAX_TASK_POSES = 1 << 20
"""Task sizes: ≥ 16 k poses (≈ 2 ms of kernel time, far above the per-task overhead)
and ≤ 1 M poses (≈ 0.15 s, ~30 MB of answers), so progress moves and work balances."""
TASKS_PER_WORKER = 4


class EngineError(RobocraneError):
    """An engine could not be started or lost its workers."""


@dataclass(frozen=True)
class Task:
    """One chunk of work: cells ``[start, stop)`` of ``grid`` for case ``case``."""

    case: int
    consts: NDArray[np.float64]
    grid: PoseGrid
    start: int
    stop: int


@dataclass(frozen=True)
class TaskResult:
    """Per-cell summary of a task (cables 0-based, status bits of the evaluator)."""

    case: int
    start: int
    min_margin: NDArray[np.float64]
    max_tension: NDArray[np.float64]
    limiting: NDArray[np.int8]
    status: NDArray[np.uint8]


_SCRATCH: dict[str, NDArray[np.float64]] = {}


def _scratch(name: str, shape: tuple[int, int]) -> NDArray[np.float64]:
    """A C-contiguous view of shape ``shape`` of a per-process buffer reused from task to
    task (fresh memory costs a page fault per 4 KiB, as much as evaluating the poses)."""
    size = shape[0] * shape[1]
    buf = _SCRATCH.get(name)
    if buf is None or buf.size < size:
        buf = _SCRATCH[name] = np.empty(size)
    return buf[:size].reshape(shape)


def run_task(task: Task) -> TaskResult:
    """Evaluate one task (runs on a worker)."""
    n = task.stop - task.start
    poses = task.grid.poses(task.start, task.stop, out=_scratch("poses", (n, 6)))
    raw = evaluate_raw(task.consts, poses, _scratch("fields", (K.N_FIELDS, n)))
    return TaskResult(
        task.case,
        task.start,
        raw[K.F_MIN_MARGIN].copy(),
        raw[K.F_MAX_TENSION].copy(),
        raw[K.F_LIMITING].astype(np.int8),
        raw[K.F_STATUS].astype(np.uint8),
    )


def task_size(total: int, workers: int) -> int:
    """Poses per task for ``total`` poses over ``workers`` workers (see the bounds above)."""
    want = -(-total // max(1, workers * TASKS_PER_WORKER))
    return int(min(MAX_TASK_POSES, max(MIN_TASK_POSES, want)))


def split(case: int, consts: NDArray[np.float64], grid: PoseGrid, size: int) -> list[Task]:
    """Cut one case's grid into tasks of at most ``size`` cells."""
    return [Task(case, consts, grid, s, min(s + size, grid.size))
            for s in range(0, grid.size, size)]


class Engine(Protocol):
    """Runs tasks and yields their results as they finish."""

    name: str
    workers: int

    def run(self, tasks: list[Task]) -> Iterator[TaskResult]: ...

    def close(self) -> None: ...

    def describe(self) -> dict[str, Any]: ...


class LocalEngine:
    """Everything in this process, one task after the other."""

    name = "local"
    workers = 1

    def run(self, tasks: list[Task]) -> Iterator[TaskResult]:
        for t in tasks:
            yield run_task(t)

    def close(self) -> None:
        pass

    def describe(self) -> dict[str, Any]:
        return {"engine": self.name, "workers": 1}


def _warm_up() -> int:
    """Load the compiled kernel in a fresh worker (from numba's on-disk cache)."""
    from robocrane.studies import _paired

    for kernel in (K.evaluate_poses, _paired.paired_poses):
        kernel(np.zeros((1, 6)), np.zeros(K.N_CONSTS), np.empty((K.N_FIELDS, 1)))
    return 0


class ProcessEngine:
    """``workers`` local processes (spawned, so safe next to threads)."""

    name = "processes"

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise EngineError(f"--workers must be at least 1, got {workers}")
        self.workers = workers
        ctx = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
        for f in [self._pool.submit(_warm_up) for _ in range(workers)]:
            f.result()

    def run(self, tasks: list[Task]) -> Iterator[TaskResult]:
        futures = [self._pool.submit(run_task, t) for t in tasks]
        for f in as_completed(futures):
            yield f.result()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def describe(self) -> dict[str, Any]:
        return {"engine": self.name, "workers": self.workers}


LOOPBACK_HTTP = {"dashboard": False, "dashboard_address": "127.0.0.1:0"}
"""The scheduler's small HTTP server (health, metrics) on loopback, any free port, no
dashboard (with ``dashboard_address=None`` alone it would try port 8787)."""


class DaskEngine:
    """A Dask cluster: connect to ``scheduler`` or start a local one of ``local_workers``."""

    name = "dask"

    def __init__(self, scheduler: str | None = None, local_workers: int | None = None) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - dask is an optional extra
            raise EngineError("the Dask engine needs dask[distributed] "
                              "(pip install 'robocrane[dask]')") from None
        self._cluster: Any = None
        try:
            if scheduler is not None:
                self._client = Client(scheduler, timeout="5s")
                self.address = scheduler
            else:
                n = int(local_workers or 1)
                if n < 1:
                    raise EngineError(f"--dask-local must be at least 1, got {n}")
                self._cluster = LocalCluster(
                    n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                    dashboard_address=None, silence_logs=40, scheduler_kwargs=LOOPBACK_HTTP,
                )
                self._client = Client(self._cluster)
                self.address = self._cluster.scheduler_address
        except EngineError:
            raise
        except (OSError, TimeoutError) as exc:
            self.close()
            raise EngineError(f"cannot reach the Dask scheduler {scheduler!r}: {exc}") from None
        info = self._client.scheduler_info()
        self.workers = max(1, len(info.get("workers", {})))
        self._client.run(_warm_up)

    def run(self, tasks: list[Task]) -> Iterator[TaskResult]:
        from distributed import as_completed as dask_completed

        futures = self._client.map(run_task, tasks, pure=False)
        for f in dask_completed(futures):
            yield f.result()

    def close(self) -> None:
        client = getattr(self, "_client", None)
        if client is not None:
            client.close()
        if self._cluster is not None:
            self._cluster.close()

    def describe(self) -> dict[str, Any]:
        return {"engine": self.name, "workers": self.workers, "scheduler": self.address}


def make_engine(
    workers: int | None = None, dask_local: int | None = None, scheduler: str | None = None
) -> LocalEngine | ProcessEngine | DaskEngine:
    """The engine the command-line options ask for (at most one of them)."""
    given = [x is not None for x in (workers, dask_local, scheduler)]
    if sum(given) > 1:
        raise EngineError("give at most one of --workers, --dask-local, --scheduler")
    if scheduler is not None:
        if not scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
            raise EngineError(f"--scheduler must be an address like tcp://HOST:PORT, "
                              f"got {scheduler!r}")
        return DaskEngine(scheduler=scheduler)
    if dask_local is not None:
        return DaskEngine(local_workers=dask_local)
    if workers is not None and workers < 1:
        raise EngineError(f"--workers must be at least 1, got {workers}")
    if workers is not None and workers > 1:
        return ProcessEngine(workers)
    return LocalEngine()
