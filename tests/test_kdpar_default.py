"""kdpar's default preset end to end: the base layer, the base pass (a plan prelude), the
stratified darts and the balance-heuristic reconstruction.

Exact sample counts at every size (1 x 1 at 1 spp included), Sobol's image exactly where
the base layer takes the whole budget, constants exactly, bit-identical results whatever
the task order, the executor or the worker count, depth wherever a pixel was seen, eq. 1
alive, and the error against Sobol over 8 seeds.
"""

from __future__ import annotations

import numpy as np
import pytest

from kdpar import worker
from kdpar.config import load_config
from kdpar.film import combine
from kdpar.render import render
from tests.support.fireflies import inject_fireflies

FUNCS = "configs/functions"


def cfg(root, path, *sets, seed=0):
    return load_config(root / path, [("sampler.type", "kdpar"), ("executor.type", "serial"),
                                     *sets], seed=seed)


def size(w, h, spp):
    return ("image.width", w), ("image.height", h), ("samples.spp", spp)


@pytest.mark.parametrize("path,w,h,spp", [
    (f"{FUNCS}/edge.yaml", 1, 1, 1), (f"{FUNCS}/moving_edge.yaml", 3, 5, 2),
    (f"{FUNCS}/soft_shadow.yaml", 40, 24, 7), (f"{FUNCS}/defocused_edge.yaml", 17, 1, 33),
    ("configs/billiards.yaml", 12, 10, 5)])
def test_exact_sample_count(root, path, w, h, spp):
    c = cfg(root, path, *size(w, h, spp))
    r = render(c)
    s = r.stats
    assert s["samples"] == s["oracle_evaluations"] == c.total_samples == w * h * spp
    assert r.aovs["spp"].sum() == c.total_samples
    assert (r.aovs["spp"] >= min(spp, 2)).all()            # the base layer: every pixel
    assert s["sampler_stats"]["real_samples"] == c.total_samples
    # stratified Sobol darts: no Poisson figures (null, not a made-up 1)
    assert s["sampler_stats"]["darts"] == 0
    assert s["sampler_stats"]["min_distance_ratio"] is None
    assert s["sampler_stats"]["fallback_share"] is None
    # the sub kd-trees' bytes: at least their sample arrays (D + 3 doubles a sample)
    ss = s["sampler_stats"]
    assert ss["tree_bytes_per_sample"] >= 8 * (len(s["dimensions"]) + 3)
    assert 0 < ss["tree_bytes_max"] <= ss["tree_bytes_per_sample"] * c.total_samples + 1
    assert np.isfinite(r.image).all()


@pytest.mark.parametrize("name", ["edge", "soft_shadow"])
def test_one_spp_and_a_whole_base_layer_are_sobol(root, name):
    for spp, sets in ((1, ()), (8, (("sampler.base_fraction", 1.0),))):
        c = cfg(root, f"{FUNCS}/{name}.yaml", *size(24, 20, spp), *sets)
        sobol = render(c.replace(sampler=load_config(
            root / FUNCS / f"{name}.yaml", [("sampler.type", "sobol")]).sampler)).image
        assert np.array_equal(render(c).image, sobol)


@pytest.mark.parametrize("name,spp", [("edge", 4), ("spike", 16)])
def test_one_subspace_in_2d_is_pixel_adaptive(root, name, spp):
    # with counts: any, no non-image dimension to warp in and one subspace: the stages are
    # pixel_adaptive's rounds (docs/sampler.md). The default's doublings are not
    # pixel_adaptive's counts: power_of_two rounds (kdpar's stages and dilation differ)
    c = cfg(root, f"{FUNCS}/{name}.yaml", *size(32, 24, spp), ("sampler.counts", "any"),
            seed=3)
    r = render(c)
    assert r.stats["sampler_stats"]["N_Delta"] == 1
    pa = render(c.replace(sampler=load_config(
        root / FUNCS / f"{name}.yaml", [("sampler.type", "pixel_adaptive")]).sampler))
    assert np.array_equal(r.aovs["spp"], pa.aovs["spp"])
    np.testing.assert_allclose(r.image, pa.image, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", ["edge", "moving_edge", "defocused_edge"])
def test_constant_integrated_exactly(root, name):
    c = cfg(root, f"{FUNCS}/{name}.yaml", *size(24, 20, 8),
            ("oracle.inside", [0.3, 0.6, 0.9]), ("oracle.outside", [0.3, 0.6, 0.9]))
    r = render(c)
    # every pixel is covered by its own samples alone, and the balance heuristic's weights
    # (1 / the density that drew each sample) estimate its column's volume: about 1
    wt = r.film.channels["weight"]
    assert wt.min() > 0 and abs(wt.mean() - 1.0) < 0.05
    assert np.abs(r.image - np.array([0.3, 0.6, 0.9])).max() < 1e-12


def test_bit_identical_order_and_executors(root):
    c = cfg(root, f"{FUNCS}/defocused_edge.yaml", *size(32, 32, 8), ("sampler.M_c", 3000.0))
    a = render(c)
    assert a.stats["sampler_stats"]["N_Delta"] >= 8
    assert np.array_equal(render(c).image, a.image)
    oracle, sampler = worker.build_oracle(c), worker.build_sampler(c)
    plan = sampler.plan(c, oracle)
    assert plan.prelude and not plan.tasks               # eq. 9 waits for the base pass
    pre = [sampler.run_task(c, t, oracle) for t in reversed(plan.prelude)]
    final = sampler.replan(c, oracle, plan, pre)
    backwards = [sampler.run_task(c, t, oracle) for t in reversed(final.tasks)]
    assert np.array_equal(combine(32, 32, backwards).image(), a.image)
    two = render(c.replace(executor=load_config(
        root / FUNCS / "defocused_edge.yaml", [("executor.type", "process"),
                                               ("executor.workers", 2)]).executor))
    assert np.array_equal(two.image, a.image)
    other = render(cfg(root, f"{FUNCS}/defocused_edge.yaml", *size(32, 32, 8), seed=1))
    assert not np.array_equal(other.image, a.image)


def test_depth_wherever_a_pixel_was_seen(root):
    # the 7-D billiards at 1 spp and a 4096 x 1 strip at 2 spp: every pixel has base
    # samples, so Z is finite wherever the scene was hit (the table encloses the view)
    for w, h, spp in ((32, 32, 1), (4096, 1, 2)):
        r = render(cfg(root, "configs/billiards.yaml", *size(w, h, spp)))
        assert (r.aovs["spp"] >= 1).all()
        assert np.isfinite(r.aovs["Z"]).all()


def test_omega_changes_the_subspaces(root):
    n = [render(cfg(root, f"{FUNCS}/soft_shadow.yaml", *size(64, 64, 8), ("sampler.M_c",
                                                                          2000.0),
                    ("sampler.omega", om))).stats["sampler_stats"]["N_Delta"]
         for om in (0.0, 0.2, 1.0)]
    assert n[0] == 1 and n[0] < n[1] < n[2]


@pytest.mark.parametrize("name", ["edge", "moving_edge", "defocused_edge", "soft_shadow",
                                  "gaussian"])
def test_error_below_sobol_over_eight_seeds(root, name):
    # gaussian: a smooth integrand, where counts that are not powers of two lost to Sobol
    # (1.5x at 4 spp with counts: any; docs/power_of_two.md)
    def err(sampler, seed):
        c = load_config(root / FUNCS / f"{name}.yaml",
                        [("sampler.type", sampler), ("executor.type", "serial"),
                         *size(32, 32, 4)], seed=seed)
        return render(c).stats["metrics"]["relmse"]

    k = np.array([err("kdpar", s) for s in range(8)])
    sob = np.array([err("sobol", s) for s in range(8)])
    assert k.mean() < 0.6 * sob.mean()


def test_noise_removal_on_the_default_preset_removes_injected_fireflies(root, monkeypatch):
    """§6.1 on the staged path: isolated fireflies are replaced by their neighbours' mean;
    off (the default) leaves them and counts none."""
    inject_fireflies(monkeypatch)
    base = size(48, 48, 8)
    on = render(cfg(root, f"{FUNCS}/edge.yaml", *base, ("sampler.noise_removal", True)))
    off = render(cfg(root, f"{FUNCS}/edge.yaml", *base))
    assert on.stats["sampler_stats"]["outliers_removed"] >= 1
    assert off.stats["sampler_stats"]["outliers_removed"] == 0
    assert on.image.max() < 1.5 < off.image.max()


def test_pixel_window_leaves_out_columns_a_snapped_edge_does_not_overlap():
    # a subspace edge snapped to k / n can floor to k - 1 (203 / 400 * 400 is
    # 202.99999999999997): that column overlaps the box by exactly 0, its pixel volume is
    # 0 and its densities were 0 / 0 (three_balls 400 x 400, 8 spp, seeds 5-7: black pixels)
    from kdpar.samplers.kdpar.staged import pixel_window

    for n in (64, 400, 1000):
        for k in range(1, n):
            y0, y1, x0, x1 = pixel_window(np.array([k / n, 0.0]), np.array([1.0, k / n]), n, n)
            assert (x0, x1, y0, y1) == (k, n, 0, k)
            cols, rows = np.arange(x0, x1), np.arange(y0, y1)
            assert (np.minimum((cols + 1) / n, 1.0) - np.maximum(cols / n, k / n) > 0).all()
            assert (np.minimum((rows + 1) / n, k / n) - np.maximum(rows / n, 0.0) > 0).all()


@pytest.mark.slow
def test_three_balls_full_size_seed_5_has_no_non_finite_pixel(root):
    c = load_config(root / "configs/three_balls.yaml", [("executor.type", "serial")], seed=5)
    r = render(c)
    assert r.stats["nonfinite_aovs"] == {} and np.isfinite(r.image).all()
    sobol = render(c.replace(sampler=load_config(
        root / "configs/three_balls.yaml", [("sampler.type", "sobol")]).sampler)).image
    # before the fix: dozens of black pixels along x = 202 where Sobol sees the lit wall
    assert not ((r.image.sum(-1) == 0) & (sobol.sum(-1) > 0.1)).any()



def test_power_of_two_counts_option():
    """``counts: power_of_two`` (a prototype, default off): exact N_T, every pixel's count a
    power of two where the budget allows (one subspace in 2-D at 16 spp: all), and on the
    smooth gaussian a relMSE below Sobol's (the default is 7x Sobol's there)."""
    from tests.helpers import function_config

    cfg = function_config("gaussian", 64, 64, 16, sampler={"type": "kdpar",
                                                           "counts": "power_of_two"})
    res = render(cfg)
    n = res.aovs["spp"].astype(np.int64)
    assert res.stats["samples"] == n.sum() == 64 * 64 * 16
    assert np.all((n > 0) & ((n & (n - 1)) == 0))
    sob = render(function_config("gaussian", 64, 64, 16, sampler="sobol"))
    assert res.stats["metrics"]["relmse"] < 0.5 * sob.stats["metrics"]["relmse"]
    assert res.stats["metrics"]["relmse"] < 2.0e-8


def test_counts_stay_powers_of_two_but_the_partial_doublings(root):
    # three subspaces whose eq. 9 budgets are not whole doublings: what no doubling can
    # spend goes to partial doublings, counted in stats.json (n - 2^floor(log2 n) a pixel)
    c = cfg(root, f"{FUNCS}/soft_shadow.yaml", *size(700, 24, 16), seed=1)
    r = render(c)
    st = r.stats["sampler_stats"]
    n = r.aovs["spp"].astype(np.int64)
    below = 2 ** np.floor(np.log2(np.maximum(n, 1))).astype(np.int64)
    assert st["N_Delta"] >= 2 and n.sum() == 700 * 24 * 16
    assert st["partial_samples"] == int((n - below).sum()) > 0


def test_funding_power_flattens_the_doublings():
    """``funding_power`` < 1 ranks a pixel's doublings by error^power per sample: exact
    N_T, counts still powers of two, a narrower spread of counts than relMSE's order
    (power 1, the default: that the default's images did not change with the option is
    benchmarks/bit_corpus.py's check), and on the smooth gaussian a relMSE still below
    half of Sobol's."""
    from tests.helpers import function_config

    def run(**kw):
        return render(function_config("gaussian", 48, 40, 16,
                                      sampler={"type": "kdpar", **kw}))

    default, one, flat = run(), run(funding_power=1.0), run(funding_power=0.5)
    assert np.array_equal(default.image, one.image)
    counts = []
    for r in (one, flat):
        n = r.aovs["spp"].astype(np.int64)
        assert r.stats["samples"] == n.sum() == 48 * 40 * 16
        assert np.all((n > 0) & ((n & (n - 1)) == 0))
        counts.append(n)
    # (measured: 682 / 546 pixels at the base count 4, at most 64 / 32 samples; log2
    # spread 1.29 / 1.19)
    assert (counts[1] == 4).sum() < 0.9 * (counts[0] == 4).sum()
    assert counts[1].max() < counts[0].max()
    assert np.std(np.log2(counts[1])) < 0.95 * np.std(np.log2(counts[0]))
    sob = render(function_config("gaussian", 48, 40, 16, sampler="sobol"))
    assert flat.stats["metrics"]["relmse"] < 0.5 * sob.stats["metrics"]["relmse"]


@pytest.mark.parametrize("ratio,power,want", [
    (6.0, 1.0, (16, 4)), (6.0, 0.5, (8, 8)),       # the power decides the order ...
    (12.0, 0.5, (16, 4))])                          # ... and its step 2^-(1 + p) a doubling
def test_pow2_stage_counts_rank_by_error_to_the_power(ratio, power, want):
    """Two pixels at 4 samples, errors ratio : 1, a stage share of 12: A's first doubling
    (4 samples) goes first; then A's second (8, predicted at ratio^p x 2^-(1+p)) against
    B's first (4, at 1). p = 1, ratio 6: 1.5 > 1, A doubles twice (16, 4); p = 0.5: 6^0.5
    x 2^-1.5 = 0.87 < 1, B goes next and A's second no longer fits (8, 8); ratio 12 at p =
    0.5: 1.22 > 1 (16, 4), where a step of 2^-2 (the power ignored) would give 0.87."""
    from kdpar.samplers.kdpar.staged import _pow2_stage_counts

    n = np.array([4, 4], np.int64)
    fund = np.array([ratio, 1.0])
    extra, partial = _pow2_stage_counts(fund ** power / n, n.copy(), 24, 0, 2, 4, 1024,
                                        power)
    assert tuple(int(k) for k in n + extra) == want and partial == 0
