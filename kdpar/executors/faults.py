"""What runs around a task in a worker, and how a failed task is reported and retried.

Shared by the ``process`` and ``dask`` executors:

* :func:`run_guarded` runs ``fn(config, task, wrap_oracle=...)`` in the worker; through
  that hook (:mod:`.base`) the worker's oracle is wrapped, for this task only, in a
  :class:`CountingOracle`, which counts the oracle's batches (so that a failure can name
  the batch that raised) and reports the points evaluated so far (finer progress than per
  task). An exception becomes a :class:`Failure` record (plain data) instead of
  unwinding the worker, so the parent decides whether to retry.
* :class:`RetryBudget` counts the failed attempts of each task and raises
  :class:`TaskFailed` once a task has failed more than ``retries`` times.

A task is retried when its oracle raised or when its worker process died (SIGKILL, out of
memory...). Retrying cannot change the image: a task is a pure function of the config and
its id.
"""

from __future__ import annotations

import os
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from kdpar.errors import UserError
from kdpar.executors.base import TaskFn
from kdpar.log import logger

PROGRESS_INTERVAL_S = 0.25


@dataclass
class Failure:
    """A task whose ``fn`` raised: plain data that crosses process boundaries."""

    task_id: int
    message: str
    batch: int | None
    batch_points: int | None
    traceback: str

    def describe(self) -> str:
        where = f" in oracle batch {self.batch} ({self.batch_points} points)" \
            if self.batch is not None else ""
        return f"{self.message}{where}"


class TaskFailed(UserError):
    """A task failed more often than the executor's ``retries`` allow."""

    def __init__(self, task_id: int, attempts: int, reason: str):
        super().__init__(f"task {task_id} failed {attempts} time{'s' * (attempts > 1)}, "
                         f"giving up: {reason}; finished tasks are kept in the checkpoint "
                         "(fix the cause, then rerun with --resume)", None, "executor")
        self.task_id = task_id
        self.attempts = attempts
        self.reason = reason


class RetryBudget:
    """Failed attempts per task id; ``retries`` retries are allowed after the first try."""

    def __init__(self, retries: int):
        self.retries = retries
        self.failures: dict[int, int] = {}

    def failed(self, task_id: int, reason: str) -> None:
        """Record a failure of ``task_id``; raise :class:`TaskFailed` when over budget."""
        n = self.failures[task_id] = self.failures.get(task_id, 0) + 1
        if n > self.retries:
            raise TaskFailed(task_id, n, reason)
        logger.warning("task %d failed (attempt %d of %d), retrying: %s", task_id, n,
                       self.retries + 1, reason)

    @property
    def total(self) -> int:
        return sum(self.failures.values())


class CountingOracle:
    """An oracle proxy for one task: numbers its batches, remembers the batch that raised,
    and reports the points evaluated so far.

    It reaches the worker's oracle through the documented hook of the task function,
    ``fn(config, task, wrap_oracle=counter.wrap)``. Every attribute but ``evaluate`` is
    the wrapped oracle's (jitted kernels included: a sampler that calls one directly
    bypasses the count, and its failures name no batch).
    """

    def __init__(self, report: Callable[[int], None] | None = None):
        self._oracle: Any = None
        self._report = report
        self._last = time.monotonic()
        self.batch = 0
        self.points = 0
        self.failed_batch: int | None = None
        self.failed_points: int | None = None

    def wrap(self, oracle: Any) -> CountingOracle:
        """The ``wrap_oracle`` hook: count ``oracle``'s batches for this task."""
        self._oracle = oracle
        return self

    def evaluate(self, points, want_aux: bool = False):
        self.batch += 1
        try:
            res = self._oracle.evaluate(points, want_aux=want_aux)
        except Exception:
            self.failed_batch, self.failed_points = self.batch, len(points)
            raise
        self.failed_batch = self.failed_points = None  # an error the sampler survived
        self.points += len(points)
        if self._report is not None:
            now = time.monotonic()
            if now - self._last >= PROGRESS_INTERVAL_S:
                self._last = now
                self._report(self.points)
        return res

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._oracle, name)


def run_guarded(fn: TaskFn, config: Any, task: Any,
                report: Callable[[int], None] | None = None) -> Any:
    """``fn(config, task)`` in a worker, its oracle counted: its TaskResult, or a
    :class:`Failure` naming the oracle batch that raised (if it was the oracle)."""
    counter = CountingOracle(report)
    try:
        return fn(config, task, wrap_oracle=counter.wrap)
    except Exception as exc:  # reported to the parent, which retries or gives up
        return Failure(task.id, f"{type(exc).__name__}: {exc}", counter.failed_batch,
                       counter.failed_points, traceback.format_exc())


def peak_rss_mb() -> float:
    """This process's peak RSS (VmHWM), MiB."""
    from kdpar.memory import self_peak_rss_mb

    return self_peak_rss_mb()


def cpu_s() -> float:
    """This process's CPU seconds so far (user + system)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def single_threaded_numba() -> None:
    """Make numba single-threaded in this process (before numba is imported)."""
    os.environ["NUMBA_NUM_THREADS"] = "1"
