"""kdpar's ``preset: paper`` (sections 4-6 as published) end to end on the closed-form oracle:
exact sample counts, determinism, exact integration of constants and linear functions,
grooves, outliers, and the prepare tree's eq. 6 blend."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from kdpar import worker
from kdpar.config import load_config
from kdpar.film import combine
from kdpar.render import render
from kdpar.samplers.kdpar import _kernels as K
from kdpar.samplers.kdpar.layout import REAL, Leaves, Shear, SubImage
from kdpar.samplers.kdpar.params import KdparParams, kernel_params
from kdpar.samplers.kdpar.reconstruct import find_outliers, rows_of
from kdpar.samplers.kdpar.refine import refine
from kdpar.samplers.kdpar.tree import Tree
from tests.support.fireflies import inject_fireflies

ROOT = "configs/functions"


def cfg(root, name, *sets, seed=0):
    # M_c 3000: eq. 1 asks for about a dozen subspaces at these sizes, so that borders,
    # bands and budgets are exercised
    over = [("sampler.type", "kdpar"), ("sampler.preset", "paper"), ("sampler.M_c", 3000.0),
            *sets]
    return load_config(root / ROOT / f"{name}.yaml", over, seed=seed)


def test_total_samples_exact_and_stats(root):
    # a small M_c asks eq. 1 for many subspaces: borders and budgets are exercised
    c = cfg(root, "moving_edge", ("image.width", 40), ("image.height", 24), ("samples.spp", 3),
            ("sampler.M_c", 300.0))
    r = render(c)
    s = r.stats
    assert s["samples"] == c.total_samples == 40 * 24 * 3
    assert s["oracle_evaluations"] == c.total_samples
    assert r.aovs["spp"].sum() == c.total_samples
    ss = s["sampler_stats"]
    assert ss["N_Delta"] >= 8 and ss["real_samples"] == c.total_samples
    assert 0.01 <= ss["N_I_over_N_T"] <= 0.05
    assert ss["budgets"]["min"] <= ss["budgets"]["median"] <= ss["budgets"]["max"]
    assert ss["leaves"] == c.total_samples          # one sample per leaf after the split
    assert ss["fake_samples"] > 0 and ss["max_depth"] > 0
    for key in ("prepare", "refine", "reconstruct"):
        assert ss["stages_s"][key] >= 0
    assert {"error", "subspace"} <= set(r.aovs)
    assert r.aovs["subspace"].max() == ss["N_Delta"] - 1


@pytest.mark.parametrize("mode", ["poisson", "best_candidate"])
def test_dart_statistics_count_every_dart(root, mode):
    """stats.json's Poisson figures: every sample but the prepare stage's first U_Omega
    uniform ones is a dart; the fallback share is fallback / darts; the least distance
    ratio lies in (0, 1] for poisson (a pass counts as 1) and (0, 2] for best_candidate."""
    c = cfg(root, "soft_shadow", ("image.width", 24), ("image.height", 24),
            ("samples.spp", 4), ("sampler.dart_mode", mode))
    r = render(c)
    ss = r.stats["sampler_stats"]
    assert r.stats["samples"] == c.total_samples
    first = min(ss["prepare_capacity_used"], ss["N_I"])
    assert ss["darts"] == c.total_samples - first
    assert ss["fallback_share"] == pytest.approx(ss["fallback_darts"] / ss["darts"])
    assert 0.0 < ss["min_distance_ratio"] <= (1.0 if mode == "poisson" else 2.0)
    assert ss["rejected_candidates"] >= ss["fallback_darts"] > 0
    assert (ss["min_distance_ratio"] < 1.0) == (ss["fallback_darts"] > 0)
    assert np.array_equal(r.image, render(c).image)


def test_bit_identical_and_order_independent(root):
    c = cfg(root, "defocused_edge", ("image.width", 32), ("image.height", 32))
    a = render(c).image
    b = render(c).image
    assert np.array_equal(a, b)
    oracle, sampler = worker.build_oracle(c), worker.build_sampler(c)
    plan = sampler.plan(c, oracle)
    backwards = [sampler.run_task(c, t, oracle) for t in reversed(plan.tasks)]
    img = combine(32, 32, backwards).image()
    assert np.array_equal(img, a)
    other = render(cfg(root, "defocused_edge", ("image.width", 32), ("image.height", 32),
                       seed=1)).image
    assert not np.array_equal(other, a)


@pytest.mark.parametrize("name", ["edge", "moving_edge", "defocused_edge"])
def test_constant_integrated_exactly(root, name):
    c = cfg(root, name, ("image.width", 24), ("image.height", 20), ("samples.spp", 4),
            ("oracle.inside", [0.3, 0.6, 0.9]), ("oracle.outside", [0.3, 0.6, 0.9]))
    r = render(c)
    # each pixel's weights sum to 1 over all subspaces: no double counting, no holes
    assert np.abs(r.film.channels["weight"] - 1.0).max() < 1e-12
    assert np.abs(r.image - np.array([0.3, 0.6, 0.9])).max() < 1e-12
    assert r.stats["sampler_stats"]["outliers_removed"] == 0


def test_linear_integrated_exactly_when_leaves_lie_in_pixels():
    # eq. 10 with leaves inside pixels whose value is the function at the leaf centroid
    w, h, d, n = 5, 4, 3, 3
    f = lambda p: 0.2 + 0.7 * p[..., 0] - 0.3 * p[..., 1] + 0.5 * p[..., 2]  # noqa: E731
    g = (np.arange(w * n) / (w * n), np.arange(h * n) / (h * n), np.arange(2) / 2)
    lo = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, d)
    hi = lo + np.array([1 / (w * n), 1 / (h * n), 0.5])
    val = f(0.5 * (lo + hi))
    value = np.repeat(val[:, None], 3, axis=1)
    rgb = np.zeros((h, w, 3))
    wt = np.zeros((h, w))
    er = np.zeros((h, w))
    n_leaves = len(lo)
    K.accumulate(Leaves(lo, hi, value, np.zeros(n_leaves), np.zeros((n_leaves, 2)),
                        np.zeros(n_leaves), np.zeros((n_leaves, 2)), np.zeros((n_leaves, 2))),
                 np.zeros(d), np.ones(d), Shear(-1, 0, -1, 0), SubImage(rgb, wt, er, 0, 0, w, h))
    cx = (np.arange(w) + 0.5) / w
    cy = (np.arange(h) + 0.5) / h
    exact = 0.2 + 0.7 * cx[None, :] - 0.3 * cy[:, None] + 0.5 * 0.5
    assert np.abs(wt - 1).max() < 1e-12
    assert np.abs(rgb[..., 0] / wt - exact).max() < 1e-12


def _tree_of(pts: np.ndarray, size: float, cap: int = 8) -> Tree:
    """The sampler's tree over ``pts`` in [0, size)^2 (metric: pixel units)."""
    params = KdparParams(type="kdpar")
    tree = Tree(np.zeros(2), np.ones(2), cap, np.full(2, size),
                kernel_params(params, cap, int(size), int(size), None, -1, False))
    tree.add_samples(pts / size, REAL, np.zeros((len(pts), 3)))
    return tree


def test_outliers_fireflies_removed_smooth_left_alone():
    rng = np.random.default_rng(0)
    pts = rng.random((4000, 2)) * 64
    tree = _tree_of(pts, 64.0)
    pm = tree.a.pts[:len(pts)] * tree.scale
    smooth = 0.2 + 0.8 * np.exp(-((pm - 32) ** 2).sum(axis=1) / (2 * 10.0 ** 2))
    out, _ = find_outliers(pm, smooth, 8, 3.0, 20.0, 0.02, tree)
    assert out.sum() == 0
    fire = smooth.copy()
    inj = rng.choice(len(pts), 12, replace=False)
    fire[inj] *= 1e4
    out, _ = find_outliers(pm, fire, 8, 3.0, 20.0, 0.02, tree)
    assert set(np.nonzero(out)[0]) == set(inj)
    without_tree, _ = find_outliers(pm, fire, 8, 3.0, 20.0, 0.02)     # the cKDTree path
    assert np.array_equal(without_tree, out)


@pytest.mark.parametrize("cap", [1, 8, 32])
def test_neighbours_from_the_tree_are_the_nearest(cap):
    """nearest_rows walks the sampler's tree: the same k nearest, in the same order, as a
    brute-force search (and cKDTree), with samples that do not count left out."""
    from kdpar.samplers.kdpar._neighbours import nearest_rows

    rng = np.random.default_rng(cap)
    pts = rng.random((1500, 2)) * 48
    tree = _tree_of(pts, 48.0, cap)
    keep = np.nonzero(rng.random(len(pts)) < 0.8)[0]        # the others: row -1
    pm = np.ascontiguousarray(tree.a.pts[keep] * tree.scale)
    leaders = np.arange(0, len(keep), 7)
    got = np.empty((len(leaders), 9), np.int64)
    assert nearest_rows(tree.a, rows_of(keep, len(pts)), pm, leaders, 9, got) == 9
    d2 = ((pm[leaders, None, :] - pm[None, :, :]) ** 2).sum(axis=-1)
    want = np.argsort(d2, axis=1, kind="stable")[:, :9]
    assert np.array_equal(got, want)
    assert np.array_equal(got, cKDTree(pm).query(pm[leaders], k=9)[1])


def test_outlier_removal_end_to_end_removes_injected_firefly(root, monkeypatch):
    inject_fireflies(monkeypatch)
    base = ("image.width", 48), ("image.height", 48), ("samples.spp", 8)
    on = render(cfg(root, "edge", *base))
    off = render(cfg(root, "edge", *base, ("sampler.noise_removal", False)))
    assert on.stats["sampler_stats"]["outliers_removed"] >= 1
    assert off.stats["sampler_stats"]["outliers_removed"] == 0
    assert on.image.max() < 1.5 < off.image.max()


def _border_spacing(root, border: bool) -> tuple[float, float]:
    """Mean nearest-neighbour distance (pixels) of real samples within d of an inner
    subspace face, and of the others, on a flat integrand."""
    c = cfg(root, "edge", ("image.width", 48), ("image.height", 48), ("samples.spp", 8),
            ("oracle.inside", [0.5, 0.5, 0.5]), ("oracle.outside", [0.5, 0.5, 0.5]),
            ("sampler.border_extension", border), ("sampler.M_c", 1000.0))
    oracle, sampler = worker.build_oracle(c), worker.build_sampler(c)
    plan = sampler.plan(c, oracle)
    pts, near = [], []
    for t in plan.tasks:
        tree = refine(c, t, oracle).tree
        p = tree.a.pts[:tree.n_samples][tree.a.kind[:tree.n_samples] == REAL]
        lo, hi = t.data["lo"], t.data["hi"]
        p = p[np.all((p >= lo) & (p < hi), axis=1)]
        px = p * 48
        d = 1.0                                             # one pixel from an inner face
        gap = np.minimum(np.where(lo > 0, px - lo * 48, np.inf),
                         np.where(hi < 1, hi * 48 - px, np.inf)).min(axis=1)
        pts.append(px)
        near.append(gap < d)
    pts = np.concatenate(pts)
    near = np.concatenate(near)
    nn = cKDTree(pts).query(pts, k=2)[0][:, 1]
    return nn[near].mean(), nn[~near].mean()


def test_grooves_border_extension(root):
    near_on, inner_on = _border_spacing(root, True)
    near_off, inner_off = _border_spacing(root, False)
    # with the bands, spacing at the borders matches the interior within 5 %
    assert abs(near_on / inner_on - 1) < 0.05
    # without them, darts ignore the other side: pairs across a border come too close
    assert near_off / inner_off < near_on / inner_on - 0.03


def test_no_alpha_blend_in_prepare_lowers_blur_error(root):
    # eq. 6 in the global tree: its leaves are far above feature_size, so alpha_f ~ 0 and
    # the ideal value stays the root's; without the blend eq. 9 follows the leaves' own
    # variation (measured 6 seeds at 4 spp: moving_edge 15.1e-3 -> 5.4e-3, docs/sampler.md)
    def err(*sets):
        return np.mean([render(cfg(root, "moving_edge", *sets, seed=s)).stats["metrics"][
            "relmse"] for s in (0, 1)])

    assert err(("sampler.alpha_blend_prepare", False)) < 0.6 * err()
