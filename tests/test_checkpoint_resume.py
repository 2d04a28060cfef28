"""Checkpoint and resume: exact records, bit-identical resumed images, refused mismatches,
Ctrl-C leaving a usable checkpoint."""

from __future__ import annotations

import json
import signal
import time

import numpy as np
import pytest

from kdpar.checkpoint import Checkpoint, decode, encode
from kdpar.errors import UserError
from kdpar.io.exr import read_exr
from tests.cli_util import run_cli
from tests.support.faulty_oracle import fault_env
from tests.support.procs import KDPAR, alive, descendants, started, wait_for
from tests.support.render_util import (
    HEIGHT,
    assert_bit_identical,
    make_config,
    raw_config,
    render_to,
)


def test_encode_decode_round_trip_is_exact():
    value = {"a": np.arange(5, dtype=np.int32), "b": (1, 2.5, None), "c": [np.float64(0.1)],
             "d": {3: "x", (1, 2): np.ones((2, 2), np.float32)}, "e": 1 / 3, "f": True,
             "__g": float("inf")}
    arrays: dict = {}
    back = decode(json.loads(json.dumps(encode(value, arrays))), arrays)
    assert back["a"].dtype == np.int32 and back["a"].tolist() == [0, 1, 2, 3, 4]
    assert back["b"] == (1, 2.5, None)
    assert isinstance(back["c"][0], np.float64) and back["c"][0] == 0.1
    assert back["d"][3] == "x" and back["d"][(1, 2)].dtype == np.float32
    assert back["e"] == 1 / 3 and back["f"] is True and back["__g"] == float("inf")


def _interrupt_after(n: int):
    def progress(done, total, tasks_done, tasks):
        if tasks_done >= n:
            raise KeyboardInterrupt
    return progress


def test_resume_after_interrupt_is_bit_identical(tmp_path):
    ref_buf, ref_exr, _ = render_to(make_config(tmp_path / "ref"), tmp_path / "ref")
    out = tmp_path / "run"
    ck = out / "checkpoint"
    with pytest.raises(KeyboardInterrupt):
        render_to(make_config(out), out, checkpoint=ck, progress=_interrupt_after(2))
    assert sorted(p.name for p in ck.glob("task_*.json")) == ["task_000000.json",
                                                              "task_000001.json"]
    assert (ck / "plan.json").exists()
    # resume with another executor and worker count
    cfg = make_config(out, executor={"type": "process", "workers": 2})
    buf, exr, stats = render_to(cfg, out, checkpoint=ck, resume=True)
    assert stats["resumed_tasks"] == 2 and stats["tasks"] == 4
    assert stats["samples"] == 64 * 64 * 256
    assert_bit_identical(buf, ref_buf)
    assert_bit_identical(exr, ref_exr)


def test_every_record_handed_over_is_on_disk_when_the_render_returns(tmp_path,
                                                                    monkeypatch):
    # the writer thread lags (each record 50 ms): the render still returns, and raises,
    # only once the records it handed over are written
    slow = Checkpoint._commit

    def lagging(self, stem, blob, extra):
        time.sleep(0.05)
        slow(self, stem, blob, extra)

    monkeypatch.setattr(Checkpoint, "_commit", lagging)
    out, ck = tmp_path / "run", tmp_path / "run" / "checkpoint"
    render_to(make_config(out), out, checkpoint=ck)
    assert sorted(p.name for p in ck.glob("task_*.json")) == [
        f"task_{i:06d}.json" for i in range(4)]
    with pytest.raises(KeyboardInterrupt):
        render_to(make_config(out), out, checkpoint=ck, progress=_interrupt_after(3))
    assert len(list(ck.glob("task_*.json"))) == 3 and (ck / "plan.json").exists()


def test_a_failed_checkpoint_write_fails_the_render(tmp_path, monkeypatch):
    def full(self, stem, blob, extra):
        if stem == "task_000001":
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(Checkpoint, "_commit", full)
    out = tmp_path / "run"
    with pytest.raises(OSError, match="No space left"):
        render_to(make_config(out), out, checkpoint=out / "checkpoint")


def test_corrupt_record_is_rerun_not_trusted(tmp_path):
    ref_buf, _, _ = render_to(make_config(tmp_path / "ref"), tmp_path / "ref")
    out, ck = tmp_path / "run", tmp_path / "run" / "checkpoint"
    with pytest.raises(KeyboardInterrupt):
        render_to(make_config(out), out, checkpoint=ck, progress=_interrupt_after(2))
    (ck / "task_000001.npz").write_bytes(b"garbage")
    (ck / "task_000000.npz").unlink()
    buf, _, stats = render_to(make_config(out), out, checkpoint=ck, resume=True)
    assert stats["resumed_tasks"] == 0
    assert_bit_identical(buf, ref_buf)


def test_checkpoint_of_another_config_is_refused(tmp_path):
    out, ck = tmp_path / "run", tmp_path / "run" / "checkpoint"
    with pytest.raises(KeyboardInterrupt):
        render_to(make_config(out), out, checkpoint=ck, progress=_interrupt_after(1))
    other = make_config(out, name="edge")
    with pytest.raises(UserError, match="another render"):
        render_to(other, out, checkpoint=ck, resume=True)
    assert len(list(ck.glob("task_*.json"))) == 1  # left alone
    cfg = tmp_path / "c.yaml"
    cfg.write_text(json.dumps(raw_config(out, name="edge")))
    code, _, err = run_cli("render", str(cfg), "--resume", "--quiet")
    assert code == 2
    assert "checkpoint" in err and "config hash" in err and len(err.strip().splitlines()) == 1
    # without --resume the stale checkpoint is replaced, and removed after success
    code, _, err = run_cli("render", str(cfg), "--quiet")
    assert code == 0, err
    assert not ck.exists()


def test_checkpoint_start_without_resume_clears(tmp_path):
    ck = Checkpoint(tmp_path / "ck", "h1")
    ck.start(resume=False)
    (tmp_path / "ck" / "task_000003.json").write_text("{}")
    Checkpoint(tmp_path / "ck", "h2").start(resume=False)
    assert not (tmp_path / "ck" / "task_000003.json").exists()
    assert json.loads((tmp_path / "ck" / "manifest.json").read_text())["config_hash"] == "h2"


def test_ctrl_c_stops_workers_keeps_checkpoint_and_resumes(tmp_path, faulty_oracle):
    out = tmp_path / "run"
    cfg = tmp_path / "c.yaml"
    cfg.write_text(json.dumps(raw_config(out, oracle="faulty",
                                         executor={"type": "process", "workers": 2})))
    # every batch sleeps 0.15 s, and the batch holding the last row 30 s: the render is
    # still running whenever the SIGINT lands, so a signal that does not reach it fails as
    # a timeout, not as a finished render (exit 0: what a suite run in the background saw
    # before `started` gave the child SIGINT's default action)
    env = fault_env({"mode": "sleep", "seconds": 0.15},
                    {"mode": "sleep", "seconds": 30.0, "row": HEIGHT - 1})
    ck = out / "checkpoint"
    with started([*KDPAR, "render", str(cfg), "--quiet"], env) as proc:
        wait_for(lambda: len(list(ck.glob("task_*.json"))) >= 1, 60, "a checkpointed task")
        workers = descendants(proc.pid)
        assert len(workers) >= 2
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 130
        err = proc.stderr.read()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--resume" in lines[0] and "interrupted" in lines[0], err
    wait_for(lambda: not alive(workers), 10, "the workers to stop")
    saved = len(list(ck.glob("task_*.json")))
    assert 1 <= saved < 4
    assert not (out / "image.exr").exists()
    code, _, err = run_cli("render", str(cfg), "--quiet", "--resume", "--set",
                           "executor.type=serial")
    assert code == 0, err
    clean = tmp_path / "clean"
    render_to(make_config(clean, oracle="faulty"), clean)
    stats = json.loads((out / "stats.json").read_text())
    assert stats["resumed_tasks"] == saved
    assert_bit_identical(read_exr(out / "image.exr")[0], read_exr(clean / "image.exr")[0])
    assert not ck.exists()
