"""The render pipeline's bookkeeping: wall_s covers the write stage, the config hash is
computed once and the scene parsed once per render."""

from __future__ import annotations

import json
import time

import kdpar.config.hashing as hashing
import kdpar.render as render_module
import oracles.analytic.oracle as analytic
from tests.cli_util import run_cli


def _counting(monkeypatch, module, name: str) -> list[int]:
    calls = [0]
    original = getattr(module, name)

    def counted(*args, **kwargs):
        calls[0] += 1
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


def test_wall_s_is_the_whole_render_including_the_write(root, tmp_path, monkeypatch):
    png = render_module.write_png

    def slow_png(*args, **kwargs):
        time.sleep(1.0)
        return png(*args, **kwargs)

    args = ("render", str(root / "configs/functions/edge.yaml"), "-o", str(tmp_path),
            "--set", "image.width=8", "--set", "image.height=8", "--quiet", "--force")
    # a first render imports the modules loading the config needs (1 s in a fresh
    # process, outside wall_s by design): the timed one measures the render, not them
    assert run_cli(*args)[0] == 0
    monkeypatch.setattr(render_module, "write_png", slow_png)
    t0 = time.perf_counter()
    code, _, err = run_cli(*args)
    whole = time.perf_counter() - t0
    assert code == 0, err
    s = json.loads((tmp_path / "stats.json").read_text())
    st = s["stages_s"]
    assert st["write"] >= 1.0
    assert s["wall_s"] >= st["plan"] + st["tasks"] + st["combine"] + st["write"]
    # all of the command but loading the config: without the write it would be 1 s short
    assert whole - 0.5 <= s["wall_s"] <= whole


def test_hash_once_and_scene_parsed_once_per_render(root, tmp_path, monkeypatch):
    hashes = _counting(monkeypatch, hashing, "canonical_fields")
    parses = _counting(monkeypatch, analytic, "read_scene")
    code, _, err = run_cli("render", str(root / "configs/quickstart.yaml"), "-o",
                           str(tmp_path), "--set", "image.width=8", "--set", "image.height=6",
                           "--set", "samples.spp=1", "--quiet")
    assert code == 0, err
    assert hashes[0] == 1 and parses[0] == 1


def _ready_after(monkeypatch, calls: int) -> None:
    """The serial executor's ready() answers False ``calls`` times, then True."""
    from kdpar.executors.serial import SerialExecutor

    left = [calls]

    def ready(self) -> bool:
        left[0] -= 1
        return left[0] < 0

    monkeypatch.setattr(SerialExecutor, "ready", ready)


def test_prelude_tasks_run_here_while_no_worker_is_ready_change_no_pixel(monkeypatch):
    import numpy as np

    from kdpar.render import render
    from tests.helpers import function_config

    cfg = function_config("soft_shadow", 96, 96, 32, sampler="kdpar")
    plain = render(cfg)
    tasks = plain.stats["tasks"]
    assert tasks >= 3 and plain.stats["prelude_tasks_in_main"] == 0
    from kdpar.executors.serial import SerialExecutor

    maps: list[int] = []
    real_map = SerialExecutor.map

    def counted_map(self, fn, config, todo):
        maps.append(len(todo))
        return real_map(self, fn, config, todo)

    monkeypatch.setattr(SerialExecutor, "map", counted_map)
    for calls, here in ((1, 1), (10 ** 6, tasks)):   # some here and the rest in "workers"
        _ready_after(monkeypatch, calls)
        maps.clear()
        r = render(cfg)
        assert r.stats["prelude_tasks_in_main"] == here
        np.testing.assert_array_equal(r.image, plain.image)
        assert r.stats["samples"] == plain.stats["samples"] == cfg.total_samples
        # with every prelude task done here, no map of nothing (it would wait for the
        # pool's start, which replan overlaps instead): only the final tasks' map
        assert maps == ([tasks - 1, tasks] if here < tasks else [tasks])


def test_kdpar_turns_numpys_huge_pages_off_unless_told_otherwise():
    import os
    import subprocess
    import sys

    code = "import kdpar, os, numpy; print(os.environ['NUMPY_MADVISE_HUGEPAGE'])"
    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    for given, want in ((None, "0"), ("1", "1")):
        run_env = env if given is None else {**env, "NUMPY_MADVISE_HUGEPAGE": given}
        out = subprocess.run([sys.executable, "-c", code], env=run_env, capture_output=True,
                             text=True, check=True)
        assert out.stdout.strip() == want
