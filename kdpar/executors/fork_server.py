"""The process pool's fork server: started once per main process, as early as a render
knows it will use the pool (:func:`start`), so that its imports overlap the render's own
start (loading the config: about 0.5 s). Nothing of kdpar is imported here: the CLI calls
:func:`start` before it loads the config.

:mod:`kdpar.executors.process` forks its workers from this server.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import threading
from collections.abc import Iterator

# imported once by the fork server, in this order: every worker forked from it starts with
# them (server_setup: numba's set-up of its CPU target). No scipy of kdpar's own: the
# default samplers and oracles import none (one that does imports it in its worker);
# numba's set-up imports scipy.linalg.cython_blas itself, to find a BLAS
PRELOAD = ["kdpar.executors.process", "kdpar.worker", "kdpar.warm", "kdpar.samplers.kdpar",
           "kdpar.samplers.sobol", "oracles.analytic", "oracles.functions",
           "kdpar.executors.server_setup"]
_ENVIRONMENT_LOCK = threading.Lock()     # around a child's start (child_environment)
WARM_ENV = "KDPAR_SERVER_WARM"           # the sampler the server warms (server_setup)
_starter: threading.Thread | None = None  # the first start()'s thread


@contextlib.contextmanager
def child_environment(extra: dict[str, str] | None = None) -> Iterator[None]:
    """``NUMBA_NUM_THREADS=1`` (and ``extra``) in the environment a child is started with
    (one thread at a time: the server's start and the pool's thread both start children)."""
    values = {"NUMBA_NUM_THREADS": "1", **(extra or {})}
    with _ENVIRONMENT_LOCK:
        old = {key: os.environ.get(key) for key in values}
        os.environ.update(values)
        try:
            yield
        finally:
            for key, value in old.items():
                if value is None:
                    del os.environ[key]
                else:
                    os.environ[key] = value


def sampler_spec(sampler) -> str:
    """What :func:`start` tells the server of a render's sampler (its config block):
    ``"TYPE"``, or ``"TYPE:PRESET"`` for a sampler with presets."""
    preset = getattr(sampler, "preset", None)
    return f"{sampler.type}:{preset}" if preset else sampler.type


def context() -> mp.context.BaseContext:
    """The multiprocessing context of the pool (the fork server, preloading PRELOAD)."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


def start(sampler: str | None = None) -> threading.Thread:
    """Start the fork server from a thread now (its imports take about 0.7 s); a second
    call returns the first one's thread, and the pool's first fork finds the server
    running (one server per process, told what the first call said). Returns the thread
    (joined: the server runs).

    ``sampler`` (:func:`sampler_spec`, or several, comma-separated: a sweep's): the
    render's sampler, whose kernels the server then loads once for every worker it forks
    (:func:`kdpar.warm.warm_builtin`, told through :data:`WARM_ENV` in the server's
    environment only)."""
    global _starter
    from multiprocessing import forkserver

    extra = {WARM_ENV: sampler} if sampler else None

    def run() -> None:
        with child_environment(extra), contextlib.suppress(Exception):  # the pool meets it again
            forkserver.ensure_running()

    context()
    with _ENVIRONMENT_LOCK:
        if _starter is None:
            _starter = threading.Thread(target=run, name="kdpar-fork-server", daemon=True)
            _starter.start()
        return _starter
