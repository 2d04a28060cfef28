"""The refine round loop in one jitted call (``_rounds.refine_rounds``): the same render as
the Python loop, bit for bit, for the closed-form functions and the tracer, with both dart
modes, and the same sanitising (counts, and the error of ``samples.strict``)."""

from __future__ import annotations

import importlib
from typing import Literal

import numpy as np
import pytest
from numba import njit

from kdpar import registry, worker
from kdpar.config import PluginParams, load_config
from kdpar.errors import SampleSanityError
from kdpar.oracle import OracleResult
from kdpar.registry import Plugin
from kdpar.render import render

refine_module = importlib.import_module("kdpar.samplers.kdpar.refine")
R = importlib.import_module("kdpar.samplers.kdpar._rounds")


def both_loops(cfg, monkeypatch):
    """The render with the jitted loop, and with the Python loop (no kernel handed out)."""
    jitted = render(cfg)
    with monkeypatch.context() as m:
        m.setattr(refine_module, "jitted_evaluator", lambda oracle: None)
        python = render(cfg)
    return jitted, python


def assert_same(a, b):
    np.testing.assert_array_equal(a.image, b.image)
    assert sorted(a.aovs) == sorted(b.aovs)
    for k in a.aovs:
        np.testing.assert_array_equal(a.aovs[k], b.aovs[k])
    for k in ("darts", "rejected_candidates", "fallback_darts", "min_distance_ratio",
              "real_samples", "leaves"):
        assert a.stats["sampler_stats"][k] == b.stats["sampler_stats"][k], k
    assert a.stats["sanitized"] == b.stats["sanitized"]
    assert a.stats["oracle_evaluations"] == b.stats["oracle_evaluations"]


@pytest.mark.parametrize("path, size, spp, mode", [
    ("configs/functions/edge.yaml", 32, 4, "poisson"),       # more rounds than B divides
    ("configs/functions/gaussian.yaml", 24, 4, "best_candidate"),
    ("configs/functions/blurred_shadow.yaml", 24, 4, "poisson"),            # 7-D
    ("configs/three_balls.yaml", 24, 4, "poisson"),          # the tracer, with aux (eq. 7-8)
    ("configs/dragon_dof.yaml", 20, 4, "best_candidate"),    # a mesh, the lens
])
def test_jitted_rounds_render_what_the_python_loop_renders(root, monkeypatch, path, size, spp,
                                                           mode):
    cfg = load_config(root / path, [("image.width", size), ("image.height", size),
                                    ("samples.spp", spp), ("executor.type", "serial"),
                                    ("sampler.type", "kdpar"), ("sampler.preset", "paper"),
                                    ("sampler.dart_mode", mode)])
    jitted, python = both_loops(cfg, monkeypatch)
    assert jitted.stats["sampler_stats"]["darts"] > 0
    assert_same(jitted, python)


# -- an oracle with a jitted kernel that misbehaves ----------------------------------------

AFTER = 12        # batches before the first bad one: the prepare stage's are clean


@njit(cache=True)
def _bad_batch(points, calls, want_aux):
    """0.3 everywhere; from batch AFTER on (``calls`` counts them) NaN / +Inf / a negative
    channel on three slivers of x."""
    calls[0] += 1
    n = points.shape[0]
    rgb = np.full((n, 3), 0.3)
    for i in range(n):
        x = points[i, 0]
        if calls[0] <= AFTER:
            continue
        if 0.1 < x < 0.2:
            rgb[i, 1] = np.nan
        elif 0.3 < x < 0.4:
            rgb[i, 0] = np.inf
        elif 0.5 < x < 0.6:
            rgb[i, 2] = -1.0
    return rgb, np.full(n, np.inf), np.zeros((n, 3))


class _BadParams(PluginParams):
    type: Literal["bad_jitted"] = "bad_jitted"


class _BadOracle:
    dimensions = ("x", "y", "t")
    provides_aux = False

    def __init__(self):
        self.calls = np.zeros(1, np.int64)

    def evaluate(self, points, want_aux=False):
        return OracleResult(_bad_batch(np.ascontiguousarray(points), self.calls, False)[0])

    def jitted_evaluator(self):
        return _bad_batch, (self.calls,)

    def referenced_files(self):
        return []

    def close(self):
        pass


@pytest.fixture
def bad_oracle(monkeypatch):
    """The oracle, and the statuses refine_rounds returns."""
    statuses: list[int] = []
    original = R.refine_rounds

    def spy(*args):
        out = original(*args)
        statuses.append(int(out[0]))
        return out

    monkeypatch.setattr(R, "refine_rounds", spy)
    with registry.registered("oracle", Plugin("bad_jitted", _BadParams,
                                              lambda config: _BadOracle())):
        yield statuses
    worker.close_all()


def _bad_render(strict: bool):
    from kdpar.config.load import validate_config

    worker.close_all()              # a new oracle: its batch count starts at 0
    return render(validate_config({
        "oracle": {"type": "bad_jitted"}, "image": {"width": 24, "height": 16},
        "samples": {"spp": 4, "strict": strict},
        "sampler": {"type": "kdpar", "preset": "paper"}, "executor": {"type": "serial"},
        "output": {"dir": "unused"}}))


def _python_loop(monkeypatch, strict: bool):
    with monkeypatch.context() as m:
        m.setattr(refine_module, "jitted_evaluator", lambda oracle: None)
        return _bad_render(strict)


def test_jitted_rounds_sanitise_and_count_as_the_python_loop(bad_oracle, monkeypatch):
    jitted = _bad_render(False)
    assert R.DONE in bad_oracle
    python = _python_loop(monkeypatch, False)
    assert_same(jitted, python)
    counts = jitted.stats["sanitized"]
    assert counts["nan"] > 0 and counts["inf"] > 0 and counts["negative"] > 0
    assert np.isfinite(jitted.image).all() and (jitted.image >= 0).all()


def test_strict_error_is_the_python_loops(bad_oracle, monkeypatch):
    with pytest.raises(SampleSanityError) as jitted:
        _bad_render(True)
    assert bad_oracle[-1] == R.INSANE           # raised inside the jitted rounds
    with pytest.raises(SampleSanityError) as python:
        _python_loop(monkeypatch, True)
    assert str(jitted.value) == str(python.value)
    assert "samples.strict" in str(jitted.value)
