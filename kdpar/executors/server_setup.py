"""The fork server's last preload (:data:`~kdpar.executors.fork_server.PRELOAD`): numba's
one-time set-up of its CPU target, made once in the server, so that every worker forked
from it starts with it instead of paying it at its first jitted call, its oracle's first
batch (0.19-0.22 s of CPU a worker, three_balls; 0.17 s once in the server). Then
``gc.freeze()``: the objects of the preload live as long as a worker does, so its
collector's full passes skip them (and do not touch, so copy, the pages it shares with
the server).

Between the two, the kernels of the render's sampler when the process that started the
server named it (:data:`~kdpar.executors.fork_server.WARM_ENV`, its type and preset: the
server sees nothing else of the config): :func:`kdpar.warm.warm_builtin` runs it on a
built-in 8 x 8 render, so that each worker's own warm-up (:mod:`kdpar.warm`, on the real
config) finds them loaded. The variable is removed here: workers take the main process's
environment anyway.

Importing this module is the set-up.
"""

import gc
import os

from kdpar.executors.fork_server import WARM_ENV
from kdpar.warm import init_numba, warm_builtin

init_numba()
warm_builtin(os.environ.pop(WARM_ENV, ""))
gc.freeze()
