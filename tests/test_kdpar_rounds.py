"""The refine round loop (``refine.rounds``: one jitted call a round, ``_rounds``): the same
render as the Python loop of ``Tree.throw`` / ``evaluate`` / ``Tree.store`` it replaced,
bit for bit, for the closed-form functions and the tracer, with both dart modes, with an
oracle returning NaN / Inf / negative values, and when more round seeds must be drawn."""

from __future__ import annotations

import importlib
from typing import Literal

import numpy as np
import pytest

from kdpar import registry
from kdpar.config import PluginParams, load_config
from kdpar.config.load import validate_config
from kdpar.oracle import OracleResult
from kdpar.registry import Plugin
from kdpar.render import render
from kdpar.samplers.kdpar.evaluate import evaluate

refine_module = importlib.import_module("kdpar.samplers.kdpar.refine")
R = importlib.import_module("kdpar.samplers.kdpar._rounds")


def python_rounds(tree, budget, batch, rng, oracle, want_aux, strict, counts, task_id):
    """The loop ``rounds`` replaced."""
    left = budget
    while left > 0:
        idx, pts = tree.throw(min(batch, left), int(rng.integers(0, 2**63)))
        if len(idx) == 0:
            raise RuntimeError(f"subspace {task_id}: no leaf to sample (empty heap)")
        rgb, aux = evaluate(oracle, pts, want_aux, strict, counts)
        tree.store(idx, rgb, aux)
        left -= len(idx)
    return budget


def spy_statuses(monkeypatch) -> list[int]:
    """Record the status of every ``refine_rounds`` call from now on (while ``monkeypatch``
    holds)."""
    statuses: list[int] = []
    original = R.refine_rounds

    def spy(*args):
        out = original(*args)
        statuses.append(int(out[0]))
        return out

    monkeypatch.setattr(R, "refine_rounds", spy)
    return statuses


def both_loops(cfg, monkeypatch):
    """The render with ``rounds`` and with the Python loop in refine (the prepare tree's
    rounds are ``rounds`` in both); the statuses rounds saw."""
    with monkeypatch.context() as m:
        statuses = spy_statuses(m)
        new = render(cfg)
    with monkeypatch.context() as m:
        m.setattr(refine_module, "rounds", python_rounds)
        old = render(cfg)
    return new, old, statuses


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
def test_rounds_render_what_the_python_loop_renders(root, monkeypatch, path, size, spp, mode):
    cfg = load_config(root / path, [("image.width", size), ("image.height", size),
                                    ("samples.spp", spp), ("executor.type", "serial"),
                                    ("sampler.type", "kdpar"), ("sampler.preset", "paper"),
                                    ("sampler.dart_mode", mode)])
    new, old, statuses = both_loops(cfg, monkeypatch)
    assert new.stats["sampler_stats"]["darts"] > 0
    assert statuses.count(R.EVAL) > 1
    assert_same(new, old)


@pytest.mark.parametrize("d, cap, batch", [(2, 8, 64), (3, 4, 7), (5, 8, 33)])
def test_rounds_grow_the_arrays_and_build_the_python_loops_tree(d, cap, batch, monkeypatch):
    """A tree built with the smallest arrays: the rounds grow them (GROW) and end with the
    Python loop's tree, sample for sample."""
    from kdpar.samplers.kdpar.layout import REAL
    from kdpar.samplers.kdpar.params import KdparParams, kernel_params
    from kdpar.samplers.kdpar.tree import Tree
    from oracles.functions import FunctionOracle, FunctionParams

    name = {2: "edge", 3: "moving_edge", 5: "moving_defocused_edge"}[d]
    oracle = FunctionOracle(FunctionParams(name=name), 16, 16)
    params = KdparParams(preset="paper")
    prm = kernel_params(params, cap, 16, 16, None, -1, False)
    scale = np.full(d, params.nonimage_extent)
    scale[:2] = (16, 16)

    def grown(loop):
        tree = Tree(np.zeros(d), np.ones(d), cap, scale, prm)
        pts = np.random.default_rng(1).random((3 * cap, d))
        tree.add_samples(pts, REAL, oracle.evaluate(pts).rgb)
        tree.refresh()
        counts = {"nan": 0, "inf": 0, "negative": 0}
        assert loop(tree, 700, batch, np.random.default_rng(2), oracle, False, False, counts,
                    0) == 700
        return tree

    statuses = spy_statuses(monkeypatch)
    new = grown(refine_module.rounds)
    old = grown(python_rounds)
    assert R.GROW in statuses
    n = new.n_samples
    assert n == old.n_samples == 3 * cap + 700 and new.n_nodes == old.n_nodes
    for f in ("pts", "rgb", "lum", "kind", "fallback"):
        np.testing.assert_array_equal(getattr(new.a, f)[:n], getattr(old.a, f)[:n])
    for f in ("split_dim", "split_val", "err", "nsamp"):
        np.testing.assert_array_equal(getattr(new.a, f)[:new.n_nodes],
                                      getattr(old.a, f)[:new.n_nodes])
    assert new.darts == old.darts and new.min_distance_ratio == old.min_distance_ratio
    new.check()


def test_more_round_seeds_are_drawn_in_order(root, monkeypatch):
    # edge 32 x 32 at 4 spp: some rounds throw fewer than B darts (the heap runs dry before
    # the batch's leaves are pushed back), so the first draw of seeds does not last
    cfg = load_config(root / "configs/functions/edge.yaml", [
        ("image.width", 32), ("image.height", 32), ("samples.spp", 4),
        ("executor.type", "serial"), ("sampler.type", "kdpar"), ("sampler.preset", "paper")])
    new, old, statuses = both_loops(cfg, monkeypatch)
    assert R.SEEDS in statuses
    assert_same(new, old)


# -- an oracle that misbehaves -------------------------------------------------------------

class _BadParams(PluginParams):
    type: Literal["bad_rounds"] = "bad_rounds"


class _BadOracle:
    """0.3 everywhere, NaN / +Inf / a negative channel on three slivers of x."""

    dimensions = ("x", "y", "t")
    provides_aux = False

    def evaluate(self, points, want_aux=False):
        rgb = np.full((len(points), 3), 0.3)
        x = points[:, 0]
        rgb[(x > 0.1) & (x < 0.2), 1] = np.nan
        rgb[(x > 0.3) & (x < 0.4), 0] = np.inf
        rgb[(x > 0.5) & (x < 0.6), 2] = -1.0
        return OracleResult(rgb)

    def referenced_files(self):
        return []

    def close(self):
        pass


def test_rounds_sanitise_and_count_as_the_python_loop(monkeypatch):
    with registry.registered("oracle", Plugin("bad_rounds", _BadParams,
                                              lambda config: _BadOracle())):
        cfg = validate_config({
            "oracle": {"type": "bad_rounds"}, "image": {"width": 24, "height": 16},
            "samples": {"spp": 4}, "sampler": {"type": "kdpar", "preset": "paper"},
            "executor": {"type": "serial"}, "output": {"dir": "unused"}})
        new, old, _ = both_loops(cfg, monkeypatch)
    assert_same(new, old)
    counts = new.stats["sanitized"]
    assert counts["nan"] > 0 and counts["inf"] > 0 and counts["negative"] > 0
    assert np.isfinite(new.image).all() and (new.image >= 0).all()
