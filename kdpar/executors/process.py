"""``executor: {type: process}``: a pool of worker processes on this machine (the default).

==================  ==========  =========================================================
parameter           default     meaning
==================  ==========  =========================================================
``workers``         CPU count   worker processes (at most one per task: the sampler
                                predicts the task count before the plan, and no more
                                are started)
``retries``         2           retries of a task whose oracle raised, whose worker died
                                or that timed out, after which the render fails naming
                                the task and batch
``task_timeout_s``  3600        seconds one attempt of a task may run: then its worker is
                                killed and the task retried (a hung oracle call, a
                                deadlock); generous, since a task is a whole subspace or
                                row band
==================  ==========  =========================================================

Workers are forked from multiprocessing's fork server (``forkserver``: a fresh
interpreter, started once per main process, that has imported
:data:`~kdpar.executors.fork_server.PRELOAD`; no state of
the main process is inherited, so this is as safe with numba and threads as ``spawn``),
with ``NUMBA_NUM_THREADS=1``, so processes, not threads, share the cores. Each one first
takes the parent's ``os.environ`` and ``sys.path`` as they are when it starts. The pool
starts from a thread (the first fork waits for the server's imports), so the main process
plans meanwhile. Against ``spawn``: a worker is ready (imports, oracle, warm-up) in
0.92-0.99 s instead of 1.00-1.17 s, and the two workers' imports are made once, not twice,
which on two cores leaves the CPU to the main process's prepare and prelude.
Each worker builds its oracle once (:mod:`kdpar.worker` caches it) and runs one task
at a time: the parent hands a task to an idle worker over a pipe (largest tasks first), so
it always knows which task a worker holds. When a worker dies (its pipe closes or its
process sentinel fires) its task goes back to the queue and a new worker replaces it; an
oracle exception comes back as a :class:`~kdpar.executors.faults.Failure` and is retried
the same way. Both count against ``retries`` per task. Workers ignore SIGINT: on Ctrl-C
the parent stops them.

Of the :class:`~kdpar.executors.base.Executor` interface the pool implements all:
``start(config)`` spawns the workers and builds their oracles while the parent builds
its own and plans (``RenderJob`` starts it before its oracle), ``rekey(old, new)`` tells
them the config the tasks will carry (the oracle's preferred batch size),
``on_progress(task_id, points_evaluated)`` is called a few times per second per running
task, ``worker_peak_rss_mb`` and ``worker_cpu_s`` map a worker's pid to its peak RSS (MiB)
and CPU seconds (both reported with each result: the workers are the fork server's
children, so the parent's ``RUSAGE_CHILDREN`` does not count them), ``ready()`` is True
once a worker has finished its warm-up, and ``retried`` counts the failed attempts that
were retried.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Iterator, Sequence
from multiprocessing.connection import wait
from typing import Any, Literal

from pydantic import Field

from kdpar import registry
from kdpar.config import Config, PluginParams
from kdpar.executors import faults, fork_server
from kdpar.executors.base import Executor, TaskFn
from kdpar.executors.fork_server import child_environment
from kdpar.log import logger
from kdpar.memory import live_peak_rss_mb
from kdpar.registry import Plugin
from kdpar.samplers.base import Task, TaskResult

JOIN_TIMEOUT_S = 5.0


def largest_first(tasks: Sequence[Task]) -> list[Task]:
    """Tasks by decreasing sample count (ties by id): the longest-processing-time-first rule
    keeps the last worker from finishing long after the others. The order cannot change the
    image: the film adds results in task-id order."""
    return sorted(tasks, key=lambda t: (-t.samples, t.id))


class ProcessParams(PluginParams):
    type: Literal["process"] = "process"
    workers: int = Field(default_factory=lambda: os.cpu_count() or 1, ge=1, le=1024,
                         description="worker processes (default: the machine's cores)")
    retries: int = Field(default=2, ge=0, le=100,
                         description="retries of a failed task before the render fails")
    task_timeout_s: float = Field(default=3600.0, gt=0,
                                  description="seconds an attempt of a task may run, then "
                                              "it is killed and retried")


def _worker_main(conn) -> None:
    """A worker's loop: receive ``(fn, config, task)``, send back the outcome; then leave
    without the interpreter's teardown (:func:`_leave`)."""
    faults.single_threaded_numba()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            _leave()
        if msg is None:
            _leave()
        if msg[0] == "env":
            _adopt_environment(msg[1], msg[2])
            continue
        if msg[0] == "rekey":
            from kdpar import worker

            worker.rekey(msg[1], msg[2])
            continue
        if msg[0] == "warm":
            _warm(msg[1], msg[2])
            with contextlib.suppress(BrokenPipeError, OSError):
                conn.send(("ready", None, None, 0.0))
            continue
        _, fn, config, task, plugins = msg
        registry.adopt(plugins)

        def report(points: int, task_id: int = task.id) -> None:
            conn.send(("progress", task_id, points, 0.0))

        conn.send(("started", task.id, None, 0.0))   # the attempt's clock starts here
        out = faults.run_guarded(fn, config, task, report)
        kind = "failed" if isinstance(out, faults.Failure) else "done"
        try:
            conn.send((kind, task.id, out, (faults.peak_rss_mb(), faults.cpu_s())))
        except (BrokenPipeError, OSError):
            _leave()


def _adopt_environment(environ: dict[str, str], path: list[str]) -> None:
    """The parent's environment and ``sys.path`` as they are when it starts this worker (a
    worker is forked from the fork server, which has them as they were when it started)."""
    os.environ.clear()
    os.environ.update(environ)
    os.environ["NUMBA_NUM_THREADS"] = "1"
    sys.path[:] = path


def _leave() -> None:
    """End this worker: close its oracles (external programs), flush, and exit at once.
    An interpreter's teardown (every module, numba's and LLVM's state) took 0.45-0.76 s in a
    spawned worker, and the parent waits for it after the last task (the pool's close on
    three_balls, 4 runs); a forked one never runs its ``atexit`` handlers at all."""
    from kdpar import worker

    worker.close_all()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(0)


def _warm(config: Config, plugins: dict[str, dict[str, str]]) -> None:
    """Build this worker's oracle and evaluate one point, and run the sampler on a tiny
    stand-in render (:mod:`kdpar.warm`), so that imports and jitted kernels are loaded
    before the first task (oracles and samplers are pure: nothing else changes)."""
    try:
        import numpy as np

        from kdpar import worker

        registry.adopt(plugins)

        oracle, sampler = worker.worker_objects(config)
        oracle.evaluate(np.full((1, len(oracle.dimensions)), 0.5))
        from kdpar.warm import warm_sampler

        warm_sampler(config, sampler, oracle)   # its kernels, before the first task
    except Exception:  # the first task meets it again, and reports it with retries
        pass


class _Worker:
    def __init__(self, ctx: Any):
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True,
                                name="kdpar-worker")
        with child_environment():
            self.proc.start()
        child.close()
        with contextlib.suppress(OSError):
            self.conn.send(("env", dict(os.environ), list(sys.path)))
        self.task: Task | None = None
        self.started = 0.0
        self.ready = False      # its warm-up is done (or it died: map() deals with that)

    def poll_ready(self) -> bool:
        """Whether this idle worker has finished its warm-up (reads its "ready")."""
        if not self.ready:
            try:
                while self.conn.poll():
                    if self.conn.recv()[0] == "ready":
                        self.ready = True
            except (EOFError, OSError):
                self.ready = True
            if not self.proc.is_alive():
                self.ready = True
        return self.ready

    def stop(self, graceful: bool) -> None:
        if graceful and self.proc.is_alive():
            with contextlib.suppress(OSError):
                self.conn.send(None)
            self.proc.join(JOIN_TIMEOUT_S)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(JOIN_TIMEOUT_S)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


class ProcessExecutor(Executor):
    """A pool that knows which task each worker holds (see the module doc)."""

    def __init__(self, workers: int, retries: int = 2, task_timeout_s: float = 3600.0):
        super().__init__()
        self.workers = workers
        self.retries = retries
        self.task_timeout_s = task_timeout_s
        self._ctx = fork_server.context()
        self._starting: threading.Thread | None = None
        self._pool: list[_Worker] = []
        self._start_lock = threading.Lock()
        self._aborted = False     # abort(): the start thread stops what it forked
        self._start_done = False
        self._rekeys: list[tuple[Config, Config]] = []    # rekey()s, for later forks too

    def start(self, config: Config, tasks: int | None = None) -> None:
        """Start the workers (no more than the ``tasks`` predicted) and let them build their
        oracle for ``config`` now (while the parent builds its own and plans), so that their
        set-up overlaps the parent's."""
        n = self.workers if tasks is None else max(1, min(self.workers, tasks))
        plugins = registry.exported()

        def spawn() -> None:
            try:
                while len(self._pool) < n and not self._aborted:
                    w = _Worker(self._ctx)      # the first fork waits for the fork server
                    with self._start_lock:      # warm, then every rekey so far, in order
                        self._pool.append(w)
                        with contextlib.suppress(OSError):
                            w.conn.send(("warm", config, plugins))
                            for old, new in self._rekeys:
                                w.conn.send(("rekey", old, new))
            finally:    # a fork that failed still leaves the forked ones to stop
                with self._start_lock:
                    self._start_done = True
                    aborted = self._aborted
                if aborted:
                    self._shutdown(graceful=True)

        self._starting = threading.Thread(target=spawn, name="kdpar-pool-start", daemon=True)
        self._starting.start()

    def rekey(self, old: Config, new: Config) -> None:
        """Tell every worker to file the oracle it builds for ``old`` under ``new``: those
        forked now at once, those the start thread forks later after their warm-up
        message (without waiting for them: the first fork waits for the fork server)."""
        with self._start_lock:
            self._rekeys.append((old, new))
            for w in self._pool:
                with contextlib.suppress(OSError):
                    w.conn.send(("rekey", old, new))

    def _started(self) -> None:
        """Wait for :meth:`start`'s thread (the first fork waits for the fork server)."""
        if self._starting is not None:
            self._starting.join()
            self._starting = None

    def ready(self) -> bool:
        """Whether a worker has finished its warm-up (none started: True, map starts them)."""
        if self._starting is not None and self._starting.is_alive():
            return False
        self._started()
        return not self._pool or any(w.task is not None or w.poll_ready() for w in self._pool)

    def map(self, fn: TaskFn, config: Config, tasks: Sequence[Task]) -> Iterator[TaskResult]:
        self._started()
        queue = deque(largest_first(tasks))
        budget = faults.RetryBudget(self.retries)
        busy: list[_Worker] = []
        plugins = registry.exported()
        ok = False
        try:
            while queue or busy:
                self._dispatch(fn, config, plugins, queue, busy)
                done: list[TaskResult] = []
                watched: dict[Any, _Worker] = {}
                for w in busy:
                    watched[w.conn] = w
                    watched[w.proc.sentinel] = w
                for obj in wait(list(watched), timeout=self._time_left(busy)):
                    w = watched[obj]
                    if w.task is None:
                        continue
                    self._collect(w, budget, queue, busy, done)
                self._expire(budget, queue, busy)
                # the idle workers take their next task before the caller handles these
                # results (a checkpoint write of each): they do not wait for it
                self._dispatch(fn, config, plugins, queue, busy)
                yield from done
            ok = True
        finally:
            self.retried += budget.total
            if not ok:
                self._shutdown(graceful=False)

    def _dispatch(self, fn: TaskFn, config: Config, plugins: dict, queue: deque,
                  busy: list) -> None:
        idle = [w for w in self._pool if w.task is None]
        while queue and (idle or len(self._pool) < self.workers):
            w = idle.pop() if idle else self._spawn()
            task = queue.popleft()
            try:
                w.conn.send(("task", fn, config, task, plugins))
            except (BrokenPipeError, OSError):
                queue.appendleft(task)  # the worker died before taking it: not the task's fault
                self._discard(w)
                continue
            w.task = task
            w.started = time.monotonic()
            busy.append(w)

    def _time_left(self, busy: list[_Worker]) -> float | None:
        """Seconds until the first running attempt reaches ``task_timeout_s``."""
        if not busy:
            return None
        return max(0.0, min(w.started for w in busy) + self.task_timeout_s - time.monotonic())

    def _expire(self, budget: faults.RetryBudget, queue: deque, busy: list) -> None:
        """Kill the workers whose attempt ran past ``task_timeout_s``; retry their tasks."""
        now = time.monotonic()
        for w in [w for w in busy if now - w.started >= self.task_timeout_s]:
            task = w.task
            w.task = None
            busy.remove(w)
            self._discard(w)
            self.progress(task.id, 0)
            budget.failed(task.id, f"it ran longer than executor.task_timeout_s = "
                                   f"{self.task_timeout_s:g} s (its worker was stopped)")
            queue.appendleft(task)

    def _collect(self, w: _Worker, budget: faults.RetryBudget, queue: deque, busy: list,
                 done: list) -> None:
        """Read everything ``w`` sent; handle its death if its process ended."""
        dead = False
        while True:
            try:
                if not w.conn.poll():
                    break
                kind, task_id, payload, usage = w.conn.recv()
            except (EOFError, OSError):
                dead = True
                break
            if kind == "ready":
                w.ready = True
                continue
            if kind == "started":
                w.started = time.monotonic()
                continue
            if kind == "progress":
                self.progress(task_id, payload)
                continue
            self.worker_peak_rss_mb[w.proc.pid], self.worker_cpu_s[w.proc.pid] = usage
            task = w.task
            w.task = None
            busy.remove(w)
            if kind == "done":
                done.append(payload)
            else:
                self.progress(task_id, 0)
                budget.failed(task_id, payload.describe())
                queue.appendleft(task)
            return
        if not dead and w.proc.is_alive():
            return  # only progress messages this round
        w.proc.join(JOIN_TIMEOUT_S)
        task = w.task
        w.task = None
        busy.remove(w)
        code = w.proc.exitcode
        self._discard(w)
        self.progress(task.id, 0)
        how = f"signal {-code}" if code is not None and code < 0 else f"exit code {code}"
        budget.failed(task.id, f"its worker process (pid {w.proc.pid}) died ({how})")
        queue.appendleft(task)

    def _spawn(self) -> _Worker:
        w = _Worker(self._ctx)
        self._pool.append(w)
        return w

    def _discard(self, w: _Worker) -> None:
        self._pool.remove(w)
        w.stop(graceful=False)

    def _shutdown(self, graceful: bool) -> None:
        pool, self._pool = self._pool, []
        for w, rss in zip(pool, live_peak_rss_mb([w.proc.pid for w in pool]), strict=True):
            if rss > 0:  # the final peak of every live worker, used or not
                self.worker_peak_rss_mb[w.proc.pid] = rss
        for w in pool:
            if not graceful:
                with contextlib.suppress(OSError):
                    w.proc.terminate()
        for w in pool:
            try:
                w.stop(graceful)
            except Exception as exc:  # a worker that will not stop must not hide the result
                logger.warning("could not stop worker %s: %s", w.proc.pid, exc)

    def close(self) -> None:
        self._started()
        self._shutdown(graceful=True)

    def abort(self) -> None:
        """Close without waiting for the workers' start (a render that failed before its
        first task: an oracle that would not build): the start thread, which may be
        waiting for the fork server, stops the workers it forked once it is done."""
        if self._starting is None:
            self.close()
            return
        with self._start_lock:
            self._aborted = True
            done = self._start_done
        if done:
            self.close()


def _build(config: Config) -> ProcessExecutor:
    p = config.executor
    return ProcessExecutor(p.workers, p.retries, p.task_timeout_s)


PLUGIN = Plugin("process", ProcessParams, _build)
