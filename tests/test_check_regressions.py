"""Real regressions fail the bundled bounds; the unbroken copy passes.

Each test copies a bundled config (and its stored reference) into a temporary folder,
breaks one thing on purpose (the scene, the sampler, a dimension, the sample budget, the
image orientation) and runs the check exactly as ``kdpar check`` does.
"""

from __future__ import annotations

import numpy as np
import pytest

from kdpar import sanitize, worker
from kdpar.check import load_target, run_check
from kdpar.samplers.kdpar import staged
from tests.check_util import copy_config


def check(path, tmp_path):
    return run_check(load_target(path), tmp_path / "chk")


@pytest.mark.parametrize("name", ["functions/edge.yaml", "functions/defocused_edge.yaml",
                                  "functions/spike.yaml"])
def test_unbroken_copy_passes(tmp_path, name):
    res = check(copy_config(name, tmp_path), tmp_path)
    assert res.passed, res.line()
    assert 0 < res.value <= res.bound


def test_moved_edge_fails(tmp_path):
    # the scene changed: the edge moved by one pixel (1/64) to the right
    res = check(copy_config("functions/edge.yaml", tmp_path, oracle__offset=0.5 + 1 / 64),
                tmp_path)
    assert not res.passed
    assert res.value > 2 * res.bound
    assert "relmse" in res.line() and "> max" in res.line()
    assert res.rendered.is_file() and res.reference.is_file()


def test_moved_spike_by_a_quarter_pixel_fails(tmp_path):
    # a thin bright feature, moved by a quarter of its own width's pixel
    res = check(copy_config("functions/spike.yaml", tmp_path, oracle__offset=0.5 + 0.25 / 64),
                tmp_path)
    assert not res.passed and res.value > res.bound


def _wrap_evaluate(monkeypatch, change):
    original = sanitize.evaluate

    def broken(oracle, points, **kw):
        points = np.array(points, copy=True)
        change(points)
        return original(oracle, points, **kw)

    monkeypatch.setattr(sanitize, "evaluate", broken)


def test_mirrored_camera_fails(tmp_path, monkeypatch):
    cfg = copy_config("functions/soft_shadow.yaml", tmp_path)
    _wrap_evaluate(monkeypatch, lambda p: p.__setitem__((slice(None), 0), 1.0 - p[:, 0]))
    res = check(cfg, tmp_path)
    assert not res.passed and res.value > 100 * res.bound


@pytest.mark.parametrize("name", ["functions/defocused_edge.yaml",
                                  "functions/moving_edge.yaml", "functions/soft_shadow.yaml"])
def test_lost_dimension_fails(tmp_path, monkeypatch, name):
    # the sampler stops covering the non-image dimensions: lens / shutter / light fixed
    cfg = copy_config(name, tmp_path)
    _wrap_evaluate(monkeypatch, lambda p: p.__setitem__((slice(None), slice(2, None)), 0.5))
    res = check(cfg, tmp_path)
    assert not res.passed and res.value > 2 * res.bound


def _halve_the_stages(monkeypatch) -> None:
    """A budget bug in kdpar: the adaptive stages get half of the subspace's budget (both
    count modes take the stages' budgets from ``stage_budgets``)."""
    original = staged.stage_budgets
    monkeypatch.setattr(staged, "stage_budgets",
                        lambda total, stages: [b // 2 for b in original(total, stages)])


def _ignore_the_error(monkeypatch, counts: str) -> None:
    """The stages share their budget evenly over the pixels: adaptivity is lost."""
    if counts == "any":
        original = staged.proportional_counts
        monkeypatch.setattr(staged, "proportional_counts",
                            lambda fund, *a, **kw: original(np.ones(len(fund)), *a, **kw))
    else:
        original = staged._pow2_stage_counts
        monkeypatch.setattr(staged, "_pow2_stage_counts",
                            lambda prio, *a: original(np.ones(len(prio)), *a))


@pytest.mark.parametrize("name,counts", [
    *((n, "power_of_two") for n in ("functions/moving_edge.yaml", "functions/gaussian.yaml",
                                    "functions/disc.yaml", "three_balls.yaml",
                                    "quickstart.yaml")),
    *((n, "any") for n in ("functions/moving_edge.yaml", "functions/soft_shadow.yaml",
                           "functions/gaussian.yaml"))])
def test_halved_stage_budget_fails_for_kdpar(tmp_path, monkeypatch, name, counts):
    # the base layer is intact, so about 60-75 % of N_T is drawn; both count modes (the
    # default's doublings and counts: any). Not caught with the default's doublings on
    # edge, spike, defocused_edge and soft_shadow (0.5-1.16x the bound: their extra
    # samples land where the error is already small; docs/regression.md)
    _halve_the_stages(monkeypatch)
    res = check(copy_config(name, tmp_path, sampler__counts=counts), tmp_path)
    assert not res.passed, res.line()
    assert res.value > 1.2 * res.bound


@pytest.mark.parametrize("name,counts", [
    *((n, "power_of_two") for n in ("functions/edge.yaml", "functions/soft_shadow.yaml",
                                    "functions/moving_edge.yaml", "three_balls.yaml")),
    *((n, "any") for n in ("functions/edge.yaml", "functions/soft_shadow.yaml",
                           "functions/moving_edge.yaml"))])
def test_kdpar_ignoring_its_error_estimate_fails(tmp_path, monkeypatch, name, counts):
    # with the default's doublings caught on every kdpar config (3-270x the bound,
    # docs/regression.md); with counts: any not on the tracer scenes at the check size
    _ignore_the_error(monkeypatch, counts)
    res = check(copy_config(name, tmp_path, sampler__counts=counts), tmp_path)
    assert not res.passed and res.value > 1.2 * res.bound, res.line()


@pytest.mark.parametrize("name", ["functions/edge.yaml", "functions/soft_shadow.yaml",
                                  "billiards.yaml"])
def test_kdpar_reconstruction_leaking_into_the_next_pixel_fails(tmp_path, monkeypatch, name):
    # a pixel-index bug: samples in the right half of a pixel count for its neighbour
    original = staged.window_pixels

    def leaking(pts, w, h, window):
        moved = np.array(pts, copy=True)
        moved[:, 0] = np.minimum(moved[:, 0] + 0.5 / w, 1.0 - 1e-12)
        return original(moved, w, h, window)

    monkeypatch.setattr(staged, "window_pixels", leaking)
    res = check(copy_config(name, tmp_path), tmp_path)
    assert not res.passed and res.value > 2 * res.bound, res.line()


def test_random_sampler_in_place_of_the_configured_one_fails(tmp_path):
    # a sampler regression: the stratification is lost
    for name in ("functions/edge.yaml", "functions/disc.yaml", "functions/moving_edge.yaml"):
        cfg = copy_config(name, tmp_path / name, sampler={"type": "random"})
        res = check(cfg, tmp_path / name)
        assert not res.passed and res.value > 1.5 * res.bound


@pytest.mark.parametrize("seed", [3, 11])
def test_another_seed_passes(tmp_path, seed):
    # harmless changes (here: other samples of the same sampler) stay within the bound
    for name in ("functions/edge.yaml", "functions/soft_shadow.yaml"):
        cfg = copy_config(name, tmp_path / name, seed=seed)
        res = check(cfg, tmp_path / name)
        assert res.passed, res.line()


# -- the analytic tracer's scenes -------------------------------------------------------

def _move_green_ball(scene: dict) -> None:
    ball = next(o for o in scene["objects"] if o.get("material") == "green")
    ball["center"] = [ball["center"][0] + 0.05, *ball["center"][1:]]


def _stop_blue_ball(scene: dict) -> None:
    ball = next(o for o in scene["objects"] if o.get("material") == "blue")
    ball["velocity"] = [0.0, 0.0, 0.0]


def test_three_balls_unbroken_copy_passes(tmp_path):
    res = check(copy_config("three_balls.yaml", tmp_path), tmp_path)
    assert res.passed, res.line()


@pytest.mark.parametrize("edit", [_move_green_ball, _stop_blue_ball])
def test_three_balls_scene_change_fails(tmp_path, edit):
    res = check(copy_config("three_balls.yaml", tmp_path, scene_edit=edit), tmp_path)
    assert not res.passed and res.value > 2 * res.bound, res.line()
    assert "the reference was made for another scene" in res.message


def test_three_balls_lost_shutter_and_mirrored_camera_fail(tmp_path, monkeypatch):
    cfg = copy_config("three_balls.yaml", tmp_path)
    with monkeypatch.context() as m:
        _wrap_evaluate(m, lambda p: p.__setitem__((slice(None), 2), 0.5))
        lost = check(cfg, tmp_path / "lost")
    _wrap_evaluate(monkeypatch, lambda p: p.__setitem__((slice(None), 0), 1.0 - p[:, 0]))
    mirrored = check(cfg, tmp_path / "mirrored")
    for res in (lost, mirrored):
        assert not res.passed and res.value > 10 * res.bound, res.line()


@pytest.mark.slow
def test_dragon_broken_bvh_fails(tmp_path, monkeypatch):
    # a classic BVH bug: the leaves index the triangles in build order, but the triangles
    # were never reordered (the permutation is lost)
    from oracles.analytic import bvh

    cfg = copy_config("dragon_dof.yaml", tmp_path)
    assert check(cfg, tmp_path / "ok").passed
    original = bvh.build

    def unpermuted(tri):
        perm, nodes = original(tri)
        return np.arange(len(perm)), nodes

    monkeypatch.setattr(bvh, "build", unpermuted)
    # a cache of its own: the broken records get a key of their own (meshrecords hashes
    # the replaced function), and the 37 MB they would leave stay out of the user's cache
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    worker.close_all()  # the serial executor's process keeps the oracle of the last render
    res = check(cfg, tmp_path / "broken")
    assert not res.passed and res.value > 2 * res.bound, res.line()
