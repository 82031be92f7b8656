"""Running per-take work in parallel: in this process, in local worker
processes (joblib's loky backend), or on Dask workers (a scheduler address,
or a local cluster started for the run).

Tasks are small tuples of arguments and results are small (workers write
bulky arrays to files themselves, see :func:`~sparsemocap.database.compute_take_shard`);
:meth:`Runner.map` yields ``(index, result)`` in completion order and the
caller puts them back in input order, so the outcome never depends on the
number or the kind of workers.

Dask is optional (``pip install sparsemocap[dask]``).  A worker that dies
mid-task is replaced and its task run again by the Dask scheduler
(``distributed.scheduler.allowed-failures`` times, 3 by default); tasks must
therefore be idempotent, which writing a shard under a fixed name by one
rename is.
"""

from __future__ import annotations

import functools
import logging
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from .errors import SparsemocapError

__all__ = ["Runner", "describe", "cpu_count"]


def _indexed(fn: Callable[..., Any], index: int, args: tuple) -> tuple[int, Any]:
    return index, fn(*args)


class Runner:
    """Where per-take tasks run.

    Args:
        jobs: local worker processes (1: in this process).
        scheduler: address of a running Dask scheduler (``tcp://host:8786``).
        dask_local: start a local Dask cluster of this many single-threaded
            worker processes, listening on the loopback interface only.
    """

    def __init__(self, jobs: int = 1, scheduler: str | None = None, dask_local: int | None = None) -> None:
        if scheduler and dask_local:
            raise SparsemocapError("give either a Dask scheduler address or --dask-local N, not both")
        if dask_local is not None and dask_local < 1:
            raise SparsemocapError(f"--dask-local needs at least one worker, got {dask_local}")
        if jobs < 1:
            raise SparsemocapError(f"--jobs needs at least one process, got {jobs}")
        self.jobs = int(jobs)
        self.scheduler = scheduler
        self.dask_local = dask_local
        self._client = None
        self._cluster = None

    @property
    def uses_dask(self) -> bool:
        return bool(self.scheduler or self.dask_local)

    @property
    def workers(self) -> int:
        """Number of workers (for Dask, those connected now)."""
        if self.uses_dask:
            return len(self.client().scheduler_info()["workers"])
        return self.jobs

    # -- Dask ----------------------------------------------------------------
    def client(self):
        """The Dask client (the cluster is started or joined on first use)."""
        if self._client is None:
            try:
                from distributed import Client, LocalCluster
            except ImportError as exc:
                raise SparsemocapError(
                    "Dask is not installed: pip install 'sparsemocap[dask]' (dask, distributed)"
                ) from exc
            if self.dask_local:
                self._cluster = LocalCluster(
                    n_workers=int(self.dask_local),
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address="127.0.0.1:0",  # loopback only, any free port
                    memory_limit=0,
                    silence_logs=logging.ERROR,
                )
                self._client = Client(self._cluster)
            else:
                try:
                    self._client = Client(self.scheduler, timeout="20s")
                except OSError as exc:
                    raise SparsemocapError(
                        f"Dask scheduler {self.scheduler}: cannot connect ({exc})"
                    ) from exc
        return self._client

    def close(self) -> None:
        """Disconnect from Dask and stop a local cluster started here."""
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def __enter__(self) -> Runner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- running ---------------------------------------------------------------
    def map(self, fn: Callable[..., Any], tasks: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        """Run ``fn(*task)`` for every task; yield ``(index, result)`` as they finish.

        An exception raised by a task (a bug: tasks report bad input in their
        result) stops the run and is raised here."""
        tasks = list(tasks)
        if not tasks:
            return
        if self.uses_dask:
            yield from self._map_dask(fn, tasks)
        elif self.jobs == 1 or len(tasks) == 1:
            for i, t in enumerate(tasks):
                yield i, fn(*t)
        else:
            yield from self._map_joblib(fn, tasks)

    def _map_joblib(self, fn: Callable[..., Any], tasks: list[tuple]) -> Iterator[tuple[int, Any]]:
        from joblib import Parallel, delayed

        parallel = Parallel(
            n_jobs=min(self.jobs, len(tasks)), backend="loky", return_as="generator_unordered", batch_size=1
        )
        yield from parallel(delayed(_indexed)(fn, i, t) for i, t in enumerate(tasks))

    def _map_dask(self, fn: Callable[..., Any], tasks: list[tuple]) -> Iterator[tuple[int, Any]]:
        from distributed import as_completed

        client = self.client()
        call = functools.partial(_indexed, fn)
        futures = client.map(call, range(len(tasks)), tasks, pure=False)
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()


def describe(jobs: int = 1, scheduler: str | None = None, dask_local: int | None = None) -> str:
    """A short phrase for logs: where the tasks run."""
    if scheduler:
        return f"Dask scheduler {scheduler}"
    if dask_local:
        return f"local Dask cluster of {dask_local} worker(s)"
    return f"{jobs} process(es)" if jobs > 1 else "this process"


def cpu_count() -> int:
    """Usable cores (the affinity mask where the system has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1
