"""The ``pixel_adaptive`` baseline: exact counts, a pixel's samples are its Sobol sequence,
bit-identity across executors and bands, quality against random and Sobol on an edge, and
(slow) faithfulness to the prototype of issue 11."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kdpar import sanitize
from kdpar.render import render
from kdpar.samplers import bands
from kdpar.samplers.allocation import PixelSums, proportional_counts
from kdpar.samplers.doublings import doubling_counts
from kdpar.samplers.pixel_adaptive import draw, first_spp
from kdpar.samplers.sobol import sobol_points, sobol_uint32
from kdpar.worker import build_oracle
from tests.helpers import function_config
from tests.support.render_util import assert_bit_identical, serial_and_pool_agree
from tests.support.scene_refs import scene_config_and_reference


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0, 10), min_size=1, max_size=30), st.integers(0, 500),
       st.integers(0, 40))
def test_proportional_counts_exact_capped_and_proportional(w, total, cap):
    caps = np.full(len(w), cap)
    if caps.sum() < total:
        with pytest.raises(ValueError):
            proportional_counts(np.array(w), total, caps)
        return
    n = proportional_counts(np.array(w), total, caps)
    assert n.sum() == total and np.all(n >= 0) and np.all(n <= caps)
    w = np.array(w)
    if w.sum() > 0 and n.sum() == total and caps.min() >= total:
        # uncapped: within one sample of the exact proportional share
        assert np.all(np.abs(n - total * w / w.sum()) < 1.0 + 1e-9)


def test_proportional_counts_even_when_all_weights_zero():
    n = proportional_counts(np.zeros(5), 12, np.full(5, 10))
    assert n.tolist() == [3, 3, 2, 2, 2]


@pytest.mark.parametrize(("w", "h", "spp", "fn"), [
    (1, 1, 1, "edge"), (1, 1, 7, "moving_edge"), (7, 3, 3, "defocused_edge"),
    (5, 11, 2, "soft_shadow"), (33, 17, 5, "disc"), (16, 16, 64, "edge"),
])
def test_exact_sample_count(w, h, spp, fn):
    res = render(function_config(fn, w, h, spp, sampler="pixel_adaptive"))
    n_t = w * h * spp
    assert res.stats["samples"] == res.stats["oracle_evaluations"] == n_t
    assert res.aovs["spp"].sum() == n_t
    n0 = min(spp, max(2, spp // 4))
    assert res.aovs["spp"].min() >= n0
    assert res.stats["sampler_stats"]["first_pass_samples"] == n0 * w * h


def test_one_spp_is_the_sobol_render():
    a = render(function_config("soft_shadow", 24, 16, 1, sampler="pixel_adaptive", seed=4))
    b = render(function_config("soft_shadow", 24, 16, 1, sampler="sobol", seed=4))
    assert_bit_identical(a.image, b.image)


def test_a_pixels_samples_are_its_sobol_sequence():
    """Drawing 3 then 5 more samples of every pixel evaluates exactly the points the sobol
    sampler draws at 8 spp."""
    cfg = function_config("defocused_edge", 6, 4, 8, sampler="pixel_adaptive", seed=2)
    seen = []

    class Recorder:
        dimensions = ("x", "y", "lens_u", "lens_v")
        provides_aux = False

        def evaluate(self, points, want_aux=False):
            seen.append(points.copy())
            return build_oracle(cfg).evaluate(points)

    sums = PixelSums.empty(0, 4, 6)
    base = sobol_uint32(8, 4)
    counts = sanitize.empty_counts()
    draw(cfg, Recorder(), sums, np.full(24, 3), base, counts)
    draw(cfg, Recorder(), sums, np.full(24, 5), base, counts)
    got = np.concatenate(seen)
    want = sobol_points(2, cfg.sampler.purpose, 6, 4, 0, 4, 8, 4)
    key = np.lexsort(got.T[::-1])
    assert np.array_equal(got[key], want[np.lexsort(want.T[::-1])])
    assert np.all(sums.n == 8)


def _edge_relmse(sampler, spp, seeds=range(8)):
    return np.array([render(function_config("edge", 32, 32, spp, sampler=sampler, seed=s))
                     .stats["metrics"]["relmse"] for s in seeds])


def test_beats_random_and_sobol_on_an_edge():
    pa = _edge_relmse("pixel_adaptive", 8)
    rnd = _edge_relmse("random", 8)
    sob = _edge_relmse("sobol", 8)
    assert pa.mean() < 0.2 * rnd.mean()
    assert pa.mean() < 0.5 * sob.mean()
    assert np.all(pa < sob)


def test_adaptive_samples_go_to_the_edge():
    res = render(function_config("edge", 32, 32, 8, sampler="pixel_adaptive"))
    exact = build_oracle(function_config("edge", 32, 32, 8)).exact_image(32, 32)[..., 0]
    edge = (exact > 0.06) & (exact < 0.99)
    spp = res.aovs["spp"]
    assert spp[edge].mean() > 4 * spp[~edge].mean()
    assert spp[~edge].min() == first_spp(function_config("edge", 32, 32, 8,
                                                         sampler="pixel_adaptive"))


def test_bands_and_executors_are_bit_identical(tmp_path, monkeypatch):
    """Eight bands (halo dilation across their edges, budgets set by the plan): the serial
    executor and a pool of 2 give the same pixels."""
    monkeypatch.setattr(bands, "SAMPLES_PER_BAND", 32 * 8 * 4)
    cfg = function_config("moving_edge", 32, 32, 8, sampler="pixel_adaptive", seed=3)
    stats, stats2 = serial_and_pool_agree(cfg, tmp_path)
    assert stats["tasks"] == 8
    assert stats["samples"] == 32 * 32 * 8
    assert stats2["executor"] == "process"
    # the budget really moved between bands: edge rows hold more than flat ones would
    assert stats["sampler_stats"]["max_pixel_spp"] > 8


# issue 11: the prototype's relMSE / Sobol relMSE (64x64, seeds 0-3); faithful at <= 1.15x
PROTOTYPE = [("three_balls", 8, 0.52), ("three_balls", 64, 0.64), ("street", 8, 0.79),
             ("street", 64, 0.62), ("billiards", 8, 0.11), ("billiards", 64, 0.08),
             ("edge", 4, 0.03), ("edge", 16, 0.02), ("soft_shadow", 4, 0.16),
             ("soft_shadow", 16, 0.16)]


@pytest.mark.slow
@pytest.mark.parametrize(("scene", "spp", "prototype"), PROTOTYPE)
def test_faithful_to_the_prototype(scene, spp, prototype):
    """Mean relMSE over seeds 0-7 relative to Sobol's is at most 1.15x the prototype's."""
    err = {}
    for sampler in ("sobol", "pixel_adaptive"):
        vals = []
        for seed in range(8):
            cfg, ref = scene_config_and_reference(scene, spp, sampler, seed)
            vals.append(render(cfg, reference=ref, reference_name="ref")
                        .stats["metrics"]["relmse"])
        err[sampler] = np.mean(vals)
    ratio = err["pixel_adaptive"] / err["sobol"]
    assert ratio <= 1.15 * prototype, (scene, spp, ratio)


def test_scene_reference_matches_its_scene_key():
    cfg, ref = scene_config_and_reference("three_balls", 8, "pixel_adaptive", 0)
    assert ref.shape == (64, 64, 3) and cfg.image.width == 64
    assert 0.01 < ref.mean() < 10


def _pixel_error_arrays(sums, p):
    """Step 2 in whole-array operations (the reference of the per-pixel kernel)."""
    from kdpar.metrics import RELMSE_EPS

    mean = sums.mean()
    acc = np.zeros_like(mean)
    k = np.zeros(len(mean))
    for b in range(p.splits):
        nb = sums.n_half[:, b]
        ok = (nb > 0) & (nb < sums.n)
        half = np.divide(sums.s_half[:, b], nb[:, None], out=np.zeros_like(mean),
                         where=ok[:, None])
        acc += np.where(ok[:, None], (mean - half) ** 2, 0.0)
        k += ok
    d2 = np.divide(acc, k[:, None], out=np.zeros_like(acc), where=k[:, None] > 0)
    if p.weighting == "relmse":
        d2 = d2 / (mean ** 2 + RELMSE_EPS)
    return np.where(k > 0, d2.sum(axis=1), 0.0)


@pytest.mark.parametrize("per_pixel", [0.5, 3, 60])
def test_pixel_error_kernel_matches_the_array_form(per_pixel):
    """The per-pixel half-buffer error kernel gives the whole-array formula's errors bit for
    bit, with empty, single-sample and full pixels, every weighting and split count."""
    from kdpar.samplers.pixel_adaptive import PixelAdaptiveParams, pixel_error

    rng = np.random.default_rng(int(per_pixel * 10))
    w, h = 40, 30
    n = int(per_pixel * w * h)
    sums = PixelSums.empty(0, h, w)
    sums.add(rng.integers(0, w * h, n), rng.integers(0, 64, n),
             rng.random((n, 3)) ** rng.uniform(1, 8), None)
    for weighting in ("relmse", "mse"):
        for splits in (1, 3, 6):
            p = PixelAdaptiveParams(type="pixel_adaptive", weighting=weighting,
                                    splits=splits)
            assert np.array_equal(pixel_error(sums, p), _pixel_error_arrays(sums, p))


def _add_with_bincounts(sums, flat, idx, rgb, depth):
    """PixelSums.add in bincounts (the reference of its one-pass kernel)."""
    m = sums.size
    sums.n += np.bincount(flat, minlength=m)
    for c in range(3):
        sums.s[:, c] += np.bincount(flat, weights=rgb[:, c], minlength=m)
        sums.s2[:, c] += np.bincount(flat, weights=rgb[:, c] ** 2, minlength=m)
    for k in range(sums.n_half.shape[1]):
        sel = ((idx >> k) & 1).astype(bool)
        sums.n_half[:, k] += np.bincount(flat[sel], minlength=m)
        for c in range(3):
            sums.s_half[:, k, c] += np.bincount(flat[sel], weights=rgb[sel, c], minlength=m)
    if depth is not None:
        if sums.depth is None:
            sums.depth, sums.depth_n = np.zeros(m), np.zeros(m, np.int64)
        fin = np.isfinite(depth)
        sums.depth += np.bincount(flat[fin], weights=depth[fin], minlength=m)
        sums.depth_n += np.bincount(flat[fin], minlength=m)


@pytest.mark.parametrize("with_depth", [False, True])
def test_pixel_sums_kernel_matches_bincounts(with_depth):
    """PixelSums.add's one-pass kernel gives the bincount sums bit for bit, batch after
    batch (each batch summed first, then added in), with infinite depths left out."""
    rng = np.random.default_rng(3)
    a, b = PixelSums.empty(2, 7, 11), PixelSums.empty(2, 7, 11)
    for _ in range(4):
        n = int(rng.integers(1, 300))
        flat = rng.integers(0, a.size, n)
        idx = rng.integers(0, 64, n)
        rgb = rng.random((n, 3)) ** 3 * 10
        depth = np.where(rng.random(n) < 0.2, np.inf, rng.random(n)) if with_depth else None
        a.add(flat, idx, rgb, depth)
        _add_with_bincounts(b, flat, idx, rgb, depth)
    for name in ("n", "s", "s2", "n_half", "s_half", "depth", "depth_n"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None and y is None) or np.array_equal(x, y), name
    with pytest.raises(ValueError, match="outside the window"):
        a.add(np.array([a.size]), np.array([0]), np.ones((1, 3)), None)


# ``counts: power_of_two``: every pixel's count a power of two of its own sequence

POW2 = {"type": "pixel_adaptive", "counts": "power_of_two", "error": "net_half"}


def _is_pow2(n: np.ndarray) -> np.ndarray:
    n = n.astype(np.int64)
    return (n > 0) & ((n & (n - 1)) == 0)


@pytest.mark.parametrize("error", ["net_half", "half_buffer"])
@pytest.mark.parametrize(("w", "h", "spp", "fn"), [
    (1, 1, 1, "edge"), (7, 3, 4, "defocused_edge"), (16, 16, 16, "gaussian"),
    (33, 17, 8, "disc"), (16, 16, 64, "edge"), (9, 5, 2, "spike"),
])
def test_power_of_two_exact_count_and_counts(w, h, spp, fn, error):
    res = render(function_config(fn, w, h, spp, sampler={**POW2, "error": error}))
    n_t = w * h * spp
    assert res.stats["samples"] == res.stats["oracle_evaluations"] == n_t
    assert res.aovs["spp"].sum() == n_t
    assert np.all(_is_pow2(res.aovs["spp"]))
    assert res.stats["sampler_stats"]["partial_samples"] == 0
    assert res.aovs["spp"].max() <= res.stats["sampler_stats"]["max_spp_cap"]


def test_power_of_two_partial_doublings_keep_the_exact_count():
    """spp 5 on 91 pixels: first pass 2, an odd rest (273) no doubling can spend exactly:
    the last sample is a partial doubling; N_T exactly, the partial samples reported."""
    w, h, spp = 13, 7, 5
    res = render(function_config("edge", w, h, spp, sampler=POW2))
    assert res.aovs["spp"].sum() == res.stats["samples"] == w * h * spp
    partial = res.stats["sampler_stats"]["partial_samples"]
    n = res.aovs["spp"]
    assert partial == 1 and np.count_nonzero(~_is_pow2(n)) == 1
    # with spp 6 (a multiple of the first pass) no partial doubling is needed
    res = render(function_config("edge", w, h, 6, sampler=POW2))
    assert res.stats["sampler_stats"]["partial_samples"] == 0
    assert np.all(_is_pow2(res.aovs["spp"])) and res.aovs["spp"].sum() == w * h * 6


def test_doubling_counts_order_fit_and_skip():
    prio, n = np.array([4.0, 1.0, 0.0, 2.0]), np.array([2, 2, 2, 4])
    # per sample, rate 1: a pixel's next doubling at 1/4 of its priority; the first pixel
    # twice (2 + 4), the last once (4): exactly the share
    assert doubling_counts(prio, n, 10, 16).tolist() == [6, 0, 0, 4]
    # no predicted fall: pixel 0 doubles while it fits, then its third doubling (8) does
    # not and the round stops
    assert doubling_counts(prio, n, 10, 16, rate=0.0, per_sample=False).tolist() == \
        [6, 0, 0, 0]
    # the cap: 2n <= cap
    assert doubling_counts(prio, n, 100, 8).tolist() == [6, 6, 0, 4]
    assert doubling_counts(prio, n, 100, 8, positive=False).tolist() == [6, 6, 6, 4]
    # the first doubling (8) does not fit a share of 6: stop, or pass over it
    assert doubling_counts(np.array([1.0, 8.0]), np.array([2, 8]), 6, 64).tolist() == [0, 0]
    assert doubling_counts(np.array([1.0, 8.0]), np.array([2, 8]), 6, 64,
                           skip=True).tolist() == [6, 0]


def test_power_of_two_bands_are_bit_identical_and_exact(tmp_path, monkeypatch):
    monkeypatch.setattr(bands, "SAMPLES_PER_BAND", 32 * 8 * 4)
    cfg = function_config("moving_edge", 32, 32, 8, sampler=POW2, seed=3)
    stats, _ = serial_and_pool_agree(cfg, tmp_path)
    assert stats["tasks"] == 8 and stats["samples"] == 32 * 32 * 8


def test_power_of_two_pixels_are_sobol_nets():
    """A pixel at 2^k samples holds exactly the first 2^k points of its sequence: its mean
    equals the sobol sampler's at spp 2^k, bit for bit up to summation order."""
    res = render(function_config("gaussian", 16, 16, 16, sampler=POW2, seed=1))
    n = res.aovs["spp"]
    img = np.asarray(res.image)
    for k in np.unique(n).astype(int):
        sob = np.asarray(render(function_config("gaussian", 16, 16, int(k), sampler="sobol",
                                                seed=1)).image)
        sel = n == k
        np.testing.assert_allclose(img[sel], sob[sel], rtol=1e-12, atol=1e-15)


def test_power_of_two_beats_sobol_on_the_gaussian():
    """The smooth integrand Sobol wins against the default (docs/quality.md): with
    power-of-two counts and the net error the relMSE against the exact integrals is below
    Sobol's at equal samples on every seed (measured 0.20-0.36x at 4-64 spp, 64 px)."""
    for spp, bound in ((4, 2.5e-6), (16, 2.0e-8)):
        pa, sob = [], []
        for seed in range(3):
            pa.append(render(function_config("gaussian", 64, 64, spp, sampler=POW2, seed=seed))
                      .stats["metrics"]["relmse"])
            sob.append(render(function_config("gaussian", 64, 64, spp, sampler="sobol",
                                              seed=seed)).stats["metrics"]["relmse"])
        assert max(pa) < bound, (spp, pa)
        assert np.all(np.array(pa) < 0.6 * np.array(sob)), (spp, pa, sob)
