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


@contextlib.contextmanager
def child_environment() -> Iterator[None]:
    """``NUMBA_NUM_THREADS=1`` in the environment a child is started with (one thread at a
    time: the server's start and the pool's thread both start children)."""
    with _ENVIRONMENT_LOCK:
        old = os.environ.get("NUMBA_NUM_THREADS")
        os.environ["NUMBA_NUM_THREADS"] = "1"
        try:
            yield
        finally:
            if old is None:
                del os.environ["NUMBA_NUM_THREADS"]
            else:
                os.environ["NUMBA_NUM_THREADS"] = old


def context() -> mp.context.BaseContext:
    """The multiprocessing context of the pool (the fork server, preloading PRELOAD)."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


def start() -> None:
    """Start the fork server from a thread now (its imports take about 0.7 s); a second
    call, or the pool's first fork, finds it running (one server per process)."""
    from multiprocessing import forkserver

    def run() -> None:
        with child_environment(), contextlib.suppress(Exception):  # the pool meets it again
            forkserver.ensure_running()

    context()
    threading.Thread(target=run, name="kdpar-fork-server", daemon=True).start()
