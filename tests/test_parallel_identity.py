"""Bit-identical pixel buffers across the serial executor and process pools of 1 and 2."""

from __future__ import annotations

from typing import Literal

import numpy as np
import pytest

from kdpar import registry
from kdpar.config import PluginParams
from kdpar.config.load import validate_config
from kdpar.executors.base import Executor
from kdpar.registry import Plugin
from kdpar.render import render
from tests.support.render_util import assert_bit_identical, make_config, raw_config, render_to


@pytest.mark.parametrize("sampler", ["sobol", pytest.param("random", marks=pytest.mark.slow),
                                     pytest.param("stratified", marks=pytest.mark.slow)])
def test_process_pool_is_bit_identical_to_serial(tmp_path, sampler):
    ref_buf, ref_exr, ref_stats = render_to(make_config(tmp_path / "s", sampler=sampler),
                                            tmp_path / "s")
    assert ref_stats["tasks"] == 4
    assert ref_stats["executor"] == "serial"
    workers = (1, 2) if sampler == "sobol" else (2,)
    for n in workers:
        out = tmp_path / f"p{n}"
        cfg = make_config(out, sampler=sampler, executor={"type": "process", "workers": n})
        buf, exr, stats = render_to(cfg, out)
        assert_bit_identical(buf, ref_buf)
        assert_bit_identical(exr, ref_exr)
        assert stats["samples"] == ref_stats["samples"] == 64 * 64 * 256
        assert stats["config_hash"] == ref_stats["config_hash"]
        assert stats["retried_tasks"] == 0
        assert stats["peak_rss_worker_mb"] > 0
        assert stats["peak_rss_mb"] > stats["peak_rss_worker_mb"]
    # not trivially equal: a real image close to the exact one
    assert ref_stats["metrics"]["mse"] < 1e-3
    assert np.ptp(ref_exr) > 0.5


def test_process_is_the_default_executor(tmp_path):
    raw = raw_config(tmp_path)
    del raw["executor"]
    cfg = validate_config(raw)
    assert cfg.executor.type == "process"
    assert cfg.executor.workers >= 1
    assert validate_config(raw_config(tmp_path)).executor.type == "serial"


def test_kdpar_sampler_is_bit_identical_across_executors_and_resume(tmp_path):
    """One task per subspace; its plan (prepare, then the base pass's prelude and the final
    plan) is checkpointed and reused on resume."""
    def cfg(out, executor):
        # M_c 1000: eq. 1 asks for a dozen subspaces at this size
        raw = raw_config(out, executor=executor, sampler={"type": "kdpar", "M_c": 1000.0},
                         name="edge")
        raw["image"], raw["samples"] = {"width": 24, "height": 24}, {"spp": 8}
        return validate_config(raw)

    ref_buf, ref_exr, ref_stats = render_to(cfg(tmp_path / "s", None), tmp_path / "s")
    n = ref_stats["tasks"]
    assert n >= 8
    out = tmp_path / "p"

    def stop(done, total, tasks_done, tasks):
        # past the base pass (a quarter of the samples here) and three subspaces done
        if tasks_done >= 3 and done > 0.3 * total:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        render_to(cfg(out, {"type": "serial"}), out, checkpoint=out / "ck", progress=stop)
    buf, exr, stats = render_to(cfg(out, {"type": "process", "workers": 2}), out,
                                checkpoint=out / "ck", resume=True)
    assert stats["resumed_tasks"] >= 3 and stats["tasks"] == n
    assert stats["samples"] == ref_stats["samples"] == 24 * 24 * 8
    assert stats["oracle_evaluations"] == ref_stats["oracle_evaluations"]
    assert_bit_identical(buf, ref_buf)
    assert_bit_identical(exr, ref_exr)


def test_workers_are_single_threaded_and_build_their_oracle_once(tmp_path):
    from kdpar.executors.process import ProcessExecutor
    from kdpar.samplers.base import Task
    from tests.support.probe import probe

    cfg = make_config(tmp_path)
    ex = ProcessExecutor(workers=2)
    try:
        ex.start(cfg)
        tasks = [Task(id=i, samples=10 + i) for i in range(8)]
        got = [r.stats | {"id": r.id} for r in ex.map(probe, cfg, tasks)]
    finally:
        ex.close()
    assert sorted(g["id"] for g in got) == list(range(8))
    assert all(g["env"] == "1" and g["numba_threads"] == 1 for g in got)
    by_pid: dict = {}
    for g in got:
        by_pid.setdefault(g["pid"], set()).add(g["oracle"])
    assert len(by_pid) == 2  # both workers took tasks
    assert all(len(oracles) == 1 for oracles in by_pid.values())  # one oracle per process
    assert set(ex.worker_peak_rss_mb) == set(by_pid)
    # the workers are not this process's children: they report their CPU themselves
    assert set(ex.worker_cpu_s) == set(by_pid) and min(ex.worker_cpu_s.values()) > 0


def test_workers_take_the_parents_environment_as_it_is_when_they_start(tmp_path,
                                                                       monkeypatch):
    from kdpar.executors.process import ProcessExecutor
    from kdpar.samplers.base import Task
    from tests.support.probe import probe

    cfg = make_config(tmp_path)
    for value in ("first", "second"):    # the fork server started before the second
        monkeypatch.setenv("KDPAR_TEST_PROBE", value)
        ex = ProcessExecutor(workers=1)
        try:
            ex.start(cfg)
            got = [r.stats for r in ex.map(probe, cfg, [Task(id=0, samples=1)])]
        finally:
            ex.close()
        assert got[0]["probe_env"] == value and got[0]["env"] == "1"


class _MapOnly(Executor):
    """An executor that writes only ``map``: the interface's defaults must do the rest."""

    def map(self, fn, config, tasks):
        for task in reversed(list(tasks)):
            yield fn(config, task)


class _MapOnlyParams(PluginParams):
    type: Literal["map_only"] = "map_only"


def test_an_executor_needs_only_map(tmp_path):
    plugin = Plugin("map_only", _MapOnlyParams, lambda config: _MapOnly())
    ref = render(make_config(tmp_path))
    with registry.registered("executor", plugin):
        got = render(make_config(tmp_path, executor={"type": "map_only"}))
    assert_bit_identical(got.film.channels["rgb"], ref.film.channels["rgb"])
    assert got.stats["retried_tasks"] == 0 and got.stats["executor"] == "map_only"


@pytest.mark.parametrize("sampler", ["sobol", "kdpar"])
def test_the_pool_starts_no_more_workers_than_tasks(tmp_path, sampler):
    """quickstart-like 16x16: one row band for sobol; kdpar predicts an upper bound of its
    subspaces from eq. 1 before the plan. 8 workers asked for, no more than that started."""
    cfg = validate_config({**raw_config(tmp_path, sampler=sampler,
                                        executor={"type": "process", "workers": 8}),
                           "image": {"width": 16, "height": 16}, "samples": {"spp": 4}})
    from kdpar import worker

    predicted = worker.build_sampler(cfg).predict_tasks(cfg, ("x", "y"))
    stats = render(cfg).stats
    assert stats["tasks"] <= predicted
    if sampler == "sobol":
        assert predicted == stats["tasks"] == 1
    assert stats["worker_processes"] == min(8, predicted)
