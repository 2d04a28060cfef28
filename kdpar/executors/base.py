"""The executor protocol. Executors know nothing of trees: they map a function over tasks.

``map(fn, config, tasks)`` calls ``fn(config, task)`` for every task, wherever it likes
(this process, a pool, a cluster), and yields the results as they complete, in any order;
the render combines them in task-id order, so the image does not depend on that order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Protocol

from kdpar.config import Config
from kdpar.samplers.base import Task, TaskResult

TaskFn = Callable[[Config, Task], TaskResult]


class Executor(Protocol):
    def map(self, fn: TaskFn, config: Config, tasks: Sequence[Task]) -> Iterator[TaskResult]:
        """Run ``fn(config, task)`` for each task; yield results as they complete."""
        ...

    def close(self) -> None:
        """Release workers."""
        ...
