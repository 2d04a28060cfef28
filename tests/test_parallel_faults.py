"""Faults: a worker SIGKILLed mid-task, an oracle that raises, the whole render killed."""

from __future__ import annotations

import contextlib
import json

import numpy as np
import pytest

from kdpar.config.load import validate_config
from kdpar.executors import faults
from kdpar.oracle import OracleResult
from kdpar.samplers.base import Task
from tests.cli_util import run_cli
from tests.support.faulty_oracle import fault_env
from tests.support.procs import KDPAR, kill_tree, started, wait_for
from tests.support.render_util import (
    HEIGHT,
    assert_bit_identical,
    make_config,
    raw_config,
    render_to,
)

# row 20 lies in task 1 (rows 16-31); with 65536-point batches of 4 rows it is in batch 2


@pytest.fixture
def clean(tmp_path, faulty_oracle):
    """The image of the faulty oracle when nothing goes wrong (serial)."""
    buf, exr, _ = render_to(make_config(tmp_path / "clean", oracle="faulty"), tmp_path / "clean")
    return buf, exr


def _faults(monkeypatch, *faults, **fault):
    for k, v in fault_env(*faults, **fault).items():
        monkeypatch.setenv(k, v)


def test_killed_worker_and_raising_oracle_are_retried_bit_identical(tmp_path, monkeypatch,
                                                                    clean):
    # task 1's worker is SIGKILLed once, task 2's oracle raises once
    _faults(monkeypatch, {"mode": "kill", "row": 20, "once": str(tmp_path / "killed")},
            {"mode": "raise", "row": 40, "once": str(tmp_path / "raised")})
    out = tmp_path / "run"
    cfg = make_config(out, oracle="faulty", executor={"type": "process", "workers": 2})
    buf, exr, stats = render_to(cfg, out, checkpoint=out / "checkpoint")
    assert (tmp_path / "killed").exists() and (tmp_path / "raised").exists()
    assert stats["retried_tasks"] == 2
    assert_bit_identical(buf, clean[0])
    assert_bit_identical(exr, clean[1])


def test_oracle_always_raising_fails_naming_task_and_batch(tmp_path, monkeypatch,
                                                          faulty_oracle):
    _faults(monkeypatch, mode="raise", row=20, message="lamp exploded")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(json.dumps(raw_config(tmp_path / "run", oracle="faulty", executor={
        "type": "process", "workers": 1, "retries": 1})))
    code, _, err = run_cli("render", str(cfg), "--quiet")
    assert code == 2
    lines = [ln for ln in err.splitlines() if "giving up" in ln]
    assert len(lines) == 1, err
    line = lines[0]
    assert "ValueError: lamp exploded" in line and "task 1 " in line and "batch 2" in line
    assert "2 times" in line
    # the finished tasks stay in the checkpoint, the failed one is not there
    kept = {p.name for p in (tmp_path / "run" / "checkpoint").glob("task_*.json")}
    assert "task_000000.json" in kept and "task_000001.json" not in kept


@pytest.mark.slow
@pytest.mark.parametrize("after_tasks", [1, 2, 3])
@pytest.mark.parametrize("resume_executor", ["serial", "process"])
def test_kill_9_whole_render_then_resume_bit_identical(tmp_path, clean, after_tasks,
                                                       resume_executor):
    out = tmp_path / "run"
    cfg = tmp_path / "c.yaml"
    cfg.write_text(json.dumps(raw_config(out, oracle="faulty",
                                         executor={"type": "process", "workers": 2})))
    ck = out / "checkpoint"
    # every batch sleeps 0.1 s, and the batch holding the last row 30 s: the band with it
    # is still running when the others are checkpointed, so the render cannot finish (and
    # clear its checkpoint) between the last record the test waits for and the kill (the
    # last two bands finish together on 2 workers: a CI run missed that window once)
    env = fault_env({"mode": "sleep", "seconds": 0.1},
                    {"mode": "sleep", "seconds": 30.0, "row": HEIGHT - 1})
    with started([*KDPAR, "render", str(cfg), "--quiet"], env) as proc:
        wait_for(lambda: len(list(ck.glob("task_*.json"))) >= after_tasks, 60, "tasks")
        kill_tree(proc)
    saved = len(list(ck.glob("task_*.json")))
    assert saved >= after_tasks
    code, _, err = run_cli("render", str(cfg), "--quiet", "--resume", "--set",
                           f"executor.type={resume_executor}")
    assert code == 0, err
    stats = json.loads((out / "stats.json").read_text())
    assert stats["resumed_tasks"] == saved
    from kdpar.io.exr import read_exr
    assert_bit_identical(read_exr(out / "image.exr")[0], clean[1])


class _Lamp:
    """An oracle whose third batch raises."""

    dimensions = ("x", "y")

    def __init__(self):
        self.calls = 0

    def evaluate(self, points, want_aux=False):
        self.calls += 1
        if self.calls == 3:
            raise ValueError("lamp exploded")
        return OracleResult(np.zeros((len(points), 3)))


def test_fault_layer_names_the_batch_that_raised_through_the_hook():
    def task_fn(config, task, wrap_oracle=None):
        oracle = wrap_oracle(_Lamp())
        for _ in range(5):
            oracle.evaluate(np.zeros((7, 2)))

    out = faults.run_guarded(task_fn, None, Task(id=4, samples=35))
    assert isinstance(out, faults.Failure)
    assert (out.task_id, out.batch, out.batch_points) == (4, 3, 7)
    assert out.describe() == "ValueError: lamp exploded in oracle batch 3 (7 points)"

    def survives_then_fails(config, task, wrap_oracle=None):
        oracle = wrap_oracle(_Lamp())
        for _ in range(4):
            with contextlib.suppress(ValueError):
                oracle.evaluate(np.zeros((7, 2)))
        raise RuntimeError("sampler bug")

    out = faults.run_guarded(survives_then_fails, None, Task(id=4, samples=35))
    # the oracle error was survived; the failure is the sampler's and names no batch
    assert out.batch is None and out.describe() == "RuntimeError: sampler bug"


def _one_task(out, **executor):
    """16x16 at 4 spp: a single row band, so no other task can time out under load."""
    raw = raw_config(out, oracle="faulty", executor=executor or None)
    raw.update(image={"width": 16, "height": 16}, samples={"spp": 4})
    return raw


def test_a_hung_task_is_stopped_and_retried_within_the_budget(tmp_path, monkeypatch,
                                                              faulty_oracle):
    clean, _, _ = render_to(validate_config(_one_task(tmp_path / "clean")), tmp_path / "clean")
    # the oracle hangs (60 s) once; the 4 s timeout stops it and the retry finishes
    _faults(monkeypatch, mode="sleep", seconds=60, row=5, once=str(tmp_path / "hung"))
    out = tmp_path / "run"
    cfg = validate_config(_one_task(out, type="process", workers=1, task_timeout_s=4))
    buf, _, stats = render_to(cfg, out)
    assert (tmp_path / "hung").exists() and stats["retried_tasks"] == 1
    assert_bit_identical(buf, clean)


def test_a_task_that_always_hangs_is_reported(tmp_path, monkeypatch, faulty_oracle):
    _faults(monkeypatch, mode="sleep", seconds=60, row=5)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(json.dumps(_one_task(tmp_path / "run", type="process", workers=1,
                                        retries=1, task_timeout_s=2)))
    code, _, err = run_cli("render", str(cfg), "--quiet")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "task 0 failed 2 times, giving up: it ran longer than executor.task_timeout_s = " \
           "2 s" in err
