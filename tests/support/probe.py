"""A task function that reports on the worker it runs in (for executor tests)."""

from __future__ import annotations

import os

from kdpar import worker
from kdpar.samplers.base import TaskResult


def probe(config, task, wrap_oracle=None) -> TaskResult:
    """A TaskResult whose stats say how numba is set up here and which oracle ran."""
    import numba

    oracle, _ = worker.worker_objects(config)
    return TaskResult(id=task.id, window=(0, 0, 0, 0), channels={}, samples=task.samples,
                      evaluations=0, stats={
                          "pid": os.getpid(), "oracle": id(oracle),
                          "env": os.environ.get("NUMBA_NUM_THREADS"),
                          "probe_env": os.environ.get("KDPAR_TEST_PROBE"),
                          "numba_threads": numba.config.NUMBA_NUM_THREADS})
