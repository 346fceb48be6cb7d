"""One run, start to finish, as a pure function of its task: ``execute(task) -> record``.

Every executor (in-process, process pool, Dask) calls :func:`execute` with the same plain-dict task
and gets the same plain-dict record back, which is why the stored results do not depend on the
executor. The task carries everything the run needs, its seed included; the worker builds the
problem from its spec (the exoskeleton task once per process, see :func:`harness.problems.build`).

An exception raised by the objective or the method does not escape: the run is recorded as failed
with the error and the evaluations it had used, so nothing is silently dropped.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import sys
import time
import traceback
from typing import Any

import numpy as np

from harness import methods, problems, seeding


def init_worker() -> None:
    """Make a worker process use one thread per run (the executors run one run per core).

    NUMBA_NUM_THREADS only takes effect if set before numba is first imported, so this is called
    as the process pool's initializer and by the Dask worker plugin, before any task runs.
    """
    if "numba" not in sys.modules:
        os.environ["NUMBA_NUM_THREADS"] = "1"
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")


def execute_in_worker(task: dict[str, Any]) -> dict[str, Any]:
    """:func:`execute` in a process that exists to run tasks (a Dask worker): threads first."""
    init_worker()
    return execute(task)


def failed_record(task: dict[str, Any], error: str) -> dict[str, Any]:
    """The record of a run that never returned (its worker died too often, say)."""
    record = {key: value for key, value in task.items() if key != "checkpoints"}
    record.update(status="failed", error=error, evaluations=0, best=float("nan"), best_x="[]",
                  evals_to_target=float("nan"), target=float("nan"), f_opt=float("nan"), dim=0,
                  wall_time_s=0.0, curve_evals=[], curve_best=[])
    record["timestamp"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    return record


def execute(task: dict[str, Any]) -> dict[str, Any]:
    """Run one task; always returns a record (status "ok" or "failed"), never raises."""
    record = failed_record(task, "")
    record["status"] = "ok"
    log = None
    start = time.perf_counter()
    try:
        spec = problems.ProblemSpec(**task["problem"])
        problem = problems.build(spec, noise_seed=seeding.child_seed(task["seed"], 1))
        record.update(dim=problem.dim, target=_nan_if_none(problem.target),
                      f_opt=_nan_if_none(problem.f_opt))
        log = methods.EvaluationLog(problem.evaluate, int(task["budget"]))
        start = time.perf_counter()
        methods.run(task["method"], log, problem.bounds, pop_size=int(task["pop_size"]),
                    seed=int(task["seed"]), options=dict(task["options"]))
    except Exception as exc:  # recorded, not raised: see the module docstring
        record["status"] = "failed"
        record["error"] = f"{type(exc).__name__}: {exc}"
        record["traceback"] = traceback.format_exc(limit=8)
    record["wall_time_s"] = time.perf_counter() - start
    if log is not None and log.evaluations:
        trace = log.best_so_far()
        record["evaluations"] = int(log.evaluations)
        record["best"] = float(log.best)
        record["best_x"] = json.dumps([float(v) for v in log.best_x])
        evals = [c for c in task["checkpoints"] if c <= log.evaluations]
        record["curve_evals"] = evals
        record["curve_best"] = [float(trace[c - 1]) for c in evals]
        if problem.target is not None:
            hits = np.flatnonzero(trace <= problem.target)
            if hits.size:
                record["evals_to_target"] = int(hits[0]) + 1
    record["timestamp"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    return record


def _nan_if_none(value):
    return float("nan") if value is None else float(value)
