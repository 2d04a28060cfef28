"""The executor interface. Executors know nothing of trees: they map a function over tasks.

:class:`Executor` is the whole of what the render needs of an executor; ``map`` is the one
method every executor must write, the rest have working defaults:

===========================  ==============================================================
member                       meaning
===========================  ==============================================================
``start(config, tasks)``     start workers now (while the main process builds its oracle
                             and plans); ``tasks`` bounds the sampler's prediction of
                             the task count, so that no more workers than tasks are
                             started. Default: nothing.
``rekey(old, new)``          the config became ``new`` after ``start(old)`` (the oracle's
                             preferred batch size): workers may keep the oracle they
                             built for ``old``. Default: nothing (they build another).
``map(fn, config, tasks)``   call ``fn(config, task)`` for every task, wherever it likes
                             (this process, a pool, a cluster), and yield the results as
                             they complete, in any order
``ready()``                  whether a worker can start a task now (False while every
                             one is still starting: then the render may run a prelude
                             task in this process meanwhile). Default: True.
``close()``                  release the workers. Default: nothing.
``abort()``                  release them before any task ran, without waiting for
                             their start (a render whose oracle would not build).
                             Default: ``close()``.
``on_progress``              set by the render: ``on_progress(task_id, points)`` with the
                             points a running task has evaluated so far (an executor may
                             never call it; a finished task counts anyway)
``worker_peak_rss_mb``       ``{worker: peak RSS in MiB}`` of the workers that ran tasks;
                             empty when the tasks ran in this process
``worker_cpu_s``             ``{worker: CPU seconds}`` at its last result, where the
                             executor learns it (stats.json ``worker_cpu_s``: their sum)
``retried``                  failed attempts that were retried (``retried_tasks``)
===========================  ==============================================================

The render combines results in task-id order, so the image does not depend on the order
in which ``map`` yields them.

A task function is ``fn(config, task, wrap_oracle=None) -> TaskResult``
(:func:`kdpar.worker.run_task`). ``wrap_oracle`` is the hook of the fault layer
(:mod:`kdpar.executors.faults`): when given, the worker's oracle is passed through it for
this task only, so the executor can count the oracle's batches without knowing anything of
the worker's state.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol

from kdpar.config import Config
from kdpar.oracle import Oracle
from kdpar.samplers.base import Task, TaskResult

OracleWrap = Callable[[Oracle], Oracle]
ProgressFn = Callable[[int, int], None]   # task id, points evaluated so far


class TaskFn(Protocol):
    def __call__(self, config: Config, task: Task,
                 wrap_oracle: OracleWrap | None = None) -> TaskResult: ...


class Executor(ABC):
    """Base class of every executor (see the module docstring)."""

    def __init__(self) -> None:
        self.on_progress: ProgressFn | None = None
        self.worker_peak_rss_mb: dict[Any, float] = {}
        self.worker_cpu_s: dict[Any, float] = {}
        self.retried = 0

    def start(self, config: Config, tasks: int | None = None) -> None:
        """Start workers for about ``tasks`` tasks of ``config`` (optional; default none)."""
        return None

    def rekey(self, old: Config, new: Config) -> None:
        """The render's config became ``new`` after :meth:`start` was given ``old`` (the
        oracle's preferred batch size: same oracle, other sampler parameters), so that
        workers keep the oracle they built (optional; default: they build another)."""
        return None

    def abort(self) -> None:
        """Release workers without waiting for their start, before any task ran (default:
        :meth:`close`)."""
        self.close()

    @abstractmethod
    def map(self, fn: TaskFn, config: Config, tasks: Sequence[Task]) -> Iterator[TaskResult]:
        """Run ``fn(config, task)`` for each task; yield results as they complete."""

    def ready(self) -> bool:
        """Whether a worker can start a task now (default: always)."""
        return True

    def close(self) -> None:
        """Release workers (default: nothing to release)."""
        return None

    def progress(self, task_id: int, points: int) -> None:
        """Report ``points`` evaluated so far by the running task ``task_id``."""
        if self.on_progress is not None:
            self.on_progress(task_id, points)
