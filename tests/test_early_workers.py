"""A render's workers start before its oracle is built (kdpar.render.RenderJob), and a
config changed after their start (the oracle's preferred batch size) is handed to them
so that they keep the oracle they built (Executor.rekey)."""

from __future__ import annotations

import numpy as np

from kdpar import render, worker
from kdpar.executors.process import ProcessExecutor, ProcessParams
from kdpar.samplers.base import Task
from tests.helpers import function_config


def _probe(config, task, wrap_oracle=None):
    """In the worker, before the task builds anything: is an oracle filed under this
    task's config, and how many does the process hold?"""
    return worker._key(config) in worker._cache, len(worker._cache)


def _configs():
    a = function_config("edge", sampler="kdpar")
    b = a.model_copy(update={"sampler": a.sampler.model_copy(update={"batch_size": 96})})
    return a, b


def _probe_after(rekey: bool, forked: bool = False):
    a, b = _configs()
    pool = ProcessExecutor(1)
    try:
        pool.start(a, 1)
        if forked:        # the worker exists: rekey sends at once (else after its fork)
            pool._started()
        if rekey:
            pool.rekey(a, b)
        return list(pool.map(_probe, b, [Task(id=0, samples=1)]))
    finally:
        pool.close()


def test_a_rekeyed_worker_files_its_oracle_under_the_new_config():
    assert _probe_after(rekey=True) == [(True, 1)]
    assert _probe_after(rekey=True, forked=True) == [(True, 1)]
    assert _probe_after(rekey=False) == [(False, 1)]   # it would build another


def test_the_workers_start_before_the_main_process_builds_its_oracle(monkeypatch, tmp_path):
    events = []
    start, objects = render.start_executor, worker.worker_objects

    def starting(config, tasks=None):
        events.append(("start", tasks))
        return start(config, tasks)

    def building(config):
        events.append(("oracle", None))
        return objects(config)

    monkeypatch.setattr(render, "start_executor", starting)
    monkeypatch.setattr(worker, "worker_objects", building)
    serial = function_config("edge", 32, 32, 4, sampler="kdpar", out=tmp_path)
    cfg = serial.model_copy(update={"executor": ProcessParams(workers=2)})
    with render.RenderJob(cfg) as job:
        image = job.run().image
    assert events[0][0] == "start" and events[1][0] == "oracle"
    assert [e for e, _ in events].count("start") == 1     # run() took the started one
    np.testing.assert_array_equal(image, render.render(serial).image)   # bit for bit


def test_the_early_prediction_bounds_the_one_the_oracle_allows():
    # before the oracle says its dimensions, no fewer workers than the real prediction
    for name in ("edge", "moving_edge", "soft_shadow", "blurred_shadow"):
        cfg = function_config(name, 256, 256, 16, sampler="kdpar")
        sampler = worker.build_sampler(cfg)
        dims = tuple(worker.build_oracle(cfg).dimensions)
        assert render.most_tasks(sampler, cfg) >= sampler.predict_tasks(cfg, dims) >= 1


def test_abort_leaves_no_worker_behind():
    a, _ = _configs()
    pool = ProcessExecutor(2)
    pool.start(a, 2)
    starting = pool._starting
    pool.abort()                 # returns at once; the start thread stops what it forked
    starting.join(60)
    assert not starting.is_alive()
    assert pool._pool == []


def test_a_render_whose_oracle_fails_stops_its_early_workers(tmp_path, monkeypatch):
    started = []
    start = render.start_executor

    def recording(config, tasks=None):
        started.append(start(config, tasks))
        return started[-1]

    monkeypatch.setattr(render, "start_executor", recording)
    a, _ = _configs()
    cfg = a.model_copy(update={"executor": ProcessParams(workers=2),
                               "oracle": a.oracle.model_copy(update={"name": "no_such"})})
    try:
        render.RenderJob(cfg)
    except Exception:
        pass
    else:
        raise AssertionError("an unknown integrand built")
    (pool,) = started
    if pool._starting is not None:
        pool._starting.join(60)
    assert pool._pool == []
