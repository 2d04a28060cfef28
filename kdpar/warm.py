"""A worker's warm-up of its sampler: the numba kernels a task calls, loaded from numba's
cache while the main process plans (issue 13: a worker's first task paid them); and, for
the main process, numba's own one-time set-up on a thread (:func:`init_numba_in_background`),
and for the fork server the same set-up once, inherited by every worker it forks
(:mod:`kdpar.executors.server_setup`), with the kernels of the render's sampler
(:func:`warm_builtin`).

The sampler runs a tiny render (8 x 8 pixels) of the same config through its plan, its
prelude and replan when it has them, and its tasks, against a stand-in oracle with the real
one's dimensions, outputs and camera: the kernels meet the same argument types, and no
external program (POV-Ray, Blender) is called. Samplers are pure, so nothing the render
computes afterwards changes.
"""

from __future__ import annotations

import threading

import numpy as np

from kdpar.config import Config
from kdpar.oracle import Oracle, OracleResult

SIZE = 8
SPP = 16     # at most: the kernels' argument types do not depend on spp


class StandIn:
    """An oracle with ``oracle``'s dimensions, outputs and camera and a smooth, varying
    closed form (so that the sampler's error and outlier paths are taken)."""

    def __init__(self, oracle: Oracle):
        self.dimensions = tuple(oracle.dimensions)
        self.provides_aux = bool(oracle.provides_aux)
        camera = getattr(oracle, "camera_info", None)
        if camera is not None:
            self.camera_info = camera

    def evaluate(self, points: np.ndarray, want_aux: bool = False) -> OracleResult:
        v = 0.5 + 0.5 * np.sin(7.0 * points.sum(axis=1))
        rgb = np.repeat(v[:, None], 3, axis=1)
        if not (want_aux and self.provides_aux):
            return OracleResult(rgb)
        return OracleResult(rgb, np.full(len(points), 2.0), np.zeros((len(points), 3)))

    def referenced_files(self) -> list:
        return []

    def close(self) -> None:
        pass


def warm_sampler(config: Config, sampler, oracle: Oracle) -> None:
    """Run ``sampler`` on an 8 x 8 copy of ``config`` (at most 16 spp) against
    :class:`StandIn`."""
    tiny = config.replace(
        image=config.image.model_copy(update={"width": SIZE, "height": SIZE}),
        samples=config.samples.model_copy(update={"spp": min(config.samples.spp, SPP)}))
    stand_in = StandIn(oracle)
    plan = sampler.plan(tiny, stand_in)
    if plan.prelude:
        done = [sampler.run_task(tiny, t, stand_in) for t in plan.prelude]
        plan = sampler.replan(tiny, stand_in, plan, done)
    for task in plan.tasks:
        sampler.run_task(tiny, task, stand_in)


def warm_builtin(spec: str) -> None:
    """Load the kernels of the samplers ``spec`` names (comma-separated items of
    :func:`kdpar.executors.fork_server.sampler_spec`; nothing when empty) by
    :func:`warm_sampler` on a built-in render each: the closed-form ``edge`` (2-D), 8 x 8,
    with that sampler type and preset and every other parameter at its default. The fork
    server does it once (:mod:`kdpar.executors.server_setup`), so every worker it forks
    starts with them: a kdpar worker's warm-up on three_balls took 0.47-0.52 s of CPU,
    0.10 s after (before, each worker of each render loaded them again: in a sweep, every
    render). The kernels' argument types do not depend on the dimensions or the scene:
    after this warm-up, those of three_balls (3-D), billiards, street and blurred_shadow
    (7-D) found every kernel loaded. Parameters that take other code paths (another
    ``counts``, ``noise_removal``) leave theirs to the worker's own warm-up, as before.
    Failing quietly: the worker's warm-up loads what this did not."""
    from kdpar import worker
    from kdpar.config.load import validate_config

    for item in filter(None, spec.split(",")):
        kind, _, preset = item.partition(":")
        try:
            config = validate_config({
                "oracle": {"type": "function", "name": "edge"},
                "image": {"width": SIZE, "height": SIZE}, "samples": {"spp": SPP},
                "sampler": {"type": kind, **({"preset": preset} if preset else {})},
                "executor": {"type": "serial"}, "output": {"dir": "."}})
            oracle = worker.build_oracle(config)
            try:
                warm_sampler(config, worker.build_sampler(config), oracle)
            finally:
                oracle.close()
        except Exception:
            pass


def init_numba() -> None:
    """numba's one-time set-up of its CPU target (the registries it loads at a process's
    first jitted call: about 0.5 s in a fresh process, most of it imports and LLVM), under
    numba's compiler lock. Failing quietly: the first jitted call does it then."""
    try:
        from numba.core.compiler_lock import global_compiler_lock
        from numba.core.registry import cpu_target

        with global_compiler_lock:
            cpu_target.target_context.refresh()
    except Exception:
        pass


def init_numba_in_background() -> threading.Thread:
    """Start :func:`init_numba` on a daemon thread (part of it runs outside the GIL), so
    that it overlaps loading the config. The main process's first kernel (kdpar's prepare)
    then finds it done, or waits on the lock for the rest of it. Nothing a render computes
    depends on when it runs."""
    thread = threading.Thread(target=init_numba, name="kdpar-numba-init", daemon=True)
    thread.start()
    return thread
