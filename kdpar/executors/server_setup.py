"""The fork server's last preload (:data:`~kdpar.executors.fork_server.PRELOAD`): numba's
one-time set-up of its CPU target, made once in the server, so that every worker forked
from it starts with it instead of paying it at its first jitted call, its oracle's first
batch (0.19-0.22 s of CPU a worker, three_balls; 0.17 s once in the server). Then
``gc.freeze()``: the objects of the preload live as long as a worker does, so its
collector's full passes skip them (and do not touch, so copy, the pages it shares with
the server).

Importing this module is the set-up. The server imports nothing of the render's config,
so the kernels themselves are still loaded by each worker's warm-up (:mod:`kdpar.warm`).
"""

import gc

from kdpar.warm import init_numba

init_numba()
gc.freeze()
