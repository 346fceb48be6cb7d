"""Where runs execute: in this process, in a pool of processes, or on a Dask cluster.

Each executor takes a list of tasks and yields one record per task as runs complete (in any
order); the runner stores each record as it arrives. All three call the same
:func:`harness.worker.execute`, so the stored results are identical whichever one ran them.

``process`` (the default) uses a "spawn" pool, one run per worker at a time; each worker limits
numba/BLAS to one thread (:func:`harness.worker.init_worker`) and keeps its built problems between
runs, so the exoskeleton kernels are loaded once per worker. If a worker process dies, the pool is
rebuilt and the unfinished runs are submitted again (up to ``MAX_ATTEMPTS`` times each).

``dask`` submits to an existing scheduler (``--scheduler tcp://host:port``, e.g. a SLURM cluster
started with dask-jobqueue) or to a ``LocalCluster`` on 127.0.0.1 that it starts and stops itself.
Tasks are submitted as impure (each has its own key: never merged with an equal-looking one),
with retries; the scheduler re-runs tasks of a worker that died, and results stream back through
``as_completed``.
"""

from __future__ import annotations

import multiprocessing
import os
import uuid
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from harness import worker

EXECUTORS = ("serial", "process", "dask")
MAX_ATTEMPTS = 3


def make(name: str, *, workers: int | None = None, scheduler: str | None = None):
    if name == "serial":
        return SerialExecutor()
    if name == "process":
        return ProcessExecutor(workers)
    if name == "dask":
        return DaskExecutor(workers, scheduler)
    raise ValueError(f"unknown executor {name!r}; valid choices: {', '.join(EXECUTORS)}")


def default_workers() -> int:
    return os.cpu_count() or 1


class SerialExecutor:
    """Runs in this process, one after the other: simplest to debug, and the reference."""

    description = "serial"

    def run(self, tasks: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        for task in tasks:
            yield worker.execute(task)


class ProcessExecutor:
    """A pool of spawned worker processes on this machine."""

    def __init__(self, workers: int | None = None):
        self.workers = workers or default_workers()
        self.description = f"process ({self.workers} workers)"

    def run(self, tasks: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        context = multiprocessing.get_context("spawn")
        attempts = {id(task): 0 for task in tasks}
        pending = list(tasks)
        while pending:
            pool = ProcessPoolExecutor(min(self.workers, len(pending)), mp_context=context,
                                       initializer=worker.init_worker)
            futures = {pool.submit(worker.execute, task): task for task in pending}
            pending = []
            try:
                for future in as_completed(futures):
                    task = futures[future]
                    try:
                        record = future.result()
                    except BrokenProcessPool:
                        attempts[id(task)] += 1
                        if attempts[id(task)] >= MAX_ATTEMPTS:
                            yield worker.failed_record(
                                task, f"worker process died {MAX_ATTEMPTS} times")
                        else:
                            pending.append(task)
                        continue
                    yield record
            finally:
                pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """A Dask cluster: an existing one at ``scheduler``, or a LocalCluster on loopback."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        self.workers = workers or default_workers()
        self.scheduler = scheduler
        self.description = (f"dask ({scheduler})" if scheduler
                            else f"dask (LocalCluster, {self.workers} workers)")

    def run(self, tasks: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed

        cluster = None
        if self.scheduler:
            client = Client(self.scheduler)
        else:
            cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=":0",
                                   env={"NUMBA_NUM_THREADS": "1"})
            client = Client(cluster)
        try:
            futures = {}
            for task in tasks:
                key = f"harness-{task['problem']['name']}-{task['method']}-{task['run']}-" \
                      f"{uuid.uuid4().hex[:8]}"
                future = client.submit(worker.execute_in_worker, task, key=key, pure=False,
                                       retries=MAX_ATTEMPTS - 1)
                futures[future.key] = (future, task)
            for future in dask_completed([f for f, _ in futures.values()]):
                task = futures[future.key][1]
                try:
                    record = future.result()
                except Exception as exc:  # e.g. KilledWorker after repeated worker deaths
                    record = worker.failed_record(task, f"{type(exc).__name__}: {exc}")
                future.release()
                yield record
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
