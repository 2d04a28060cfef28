"""The baseline samplers against the closed-form integrands: exact sample counts, error
falling with spp, Sobol beating random, unbiasedness over seeds, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from kdpar.render import render
from kdpar.samplers.sobol import owen_scramble, reverse_bits, sobol_uint32
from kdpar.samplers.stratified import grid_shape
from kdpar.worker import build_oracle
from tests.helpers import function_config

SAMPLERS = ["random", "stratified", "sobol"]


def exact(cfg) -> np.ndarray:
    return build_oracle(cfg).exact_image(cfg.image.width, cfg.image.height)


@pytest.mark.parametrize("sampler", SAMPLERS)
@pytest.mark.parametrize(("w", "h", "spp", "fn"), [
    (1, 1, 1, "edge"), (1, 1, 7, "moving_edge"), (7, 3, 3, "defocused_edge"),
    (5, 11, 2, "soft_shadow"), (64, 48, 5, "disc"),
])
def test_exact_sample_count(sampler, w, h, spp, fn):
    cfg = function_config(fn, w, h, spp, sampler=sampler)
    res = render(cfg)
    n_t = w * h * spp
    assert res.stats["samples"] == n_t
    assert res.stats["oracle_evaluations"] == n_t
    assert res.aovs["spp"].sum() == n_t
    if sampler != "random":  # per-pixel samplers put exactly spp in every pixel
        assert np.all(res.aovs["spp"] == spp)


def test_small_batches_keep_counts_and_pixels():
    a = render(function_config("disc", 9, 7, 3, sampler={"type": "sobol", "batch_size": 5}))
    b = render(function_config("disc", 9, 7, 3, sampler={"type": "sobol"}))
    assert a.stats["samples"] == 9 * 7 * 3
    np.testing.assert_array_equal(a.image, b.image)


@pytest.mark.parametrize("sampler", SAMPLERS)
@pytest.mark.parametrize("fn", ["disc", "moving_edge", "defocused_edge"])
def test_error_falls_with_spp(sampler, fn):
    errs = []
    for spp in (1, 4, 16, 64):
        cfg = function_config(fn, 24, 24, spp, sampler=sampler)
        errs.append(np.mean((render(cfg).image - exact(cfg)) ** 2))
    assert errs[-1] < errs[1] < errs[0]
    assert errs[-1] < 0.25 * errs[0]


def test_sobol_beats_random_on_smooth_integrand():
    ratios = []
    for spp in (4, 16):
        e = {}
        for s in ("random", "sobol"):
            cfg = function_config("gaussian", 32, 32, spp, sampler=s)
            e[s] = np.mean((render(cfg).image - exact(cfg)) ** 2)
        ratios.append(e["sobol"] / e["random"])
    assert max(ratios) < 0.5, ratios


@pytest.mark.parametrize("sampler", ["stratified", "sobol"])
def test_unbiased_over_seeds(sampler):
    """The mean of per-pixel estimates over many seeds converges to the exact image: the
    error of the mean is consistent with 1/sqrt(seeds) of a single render's error."""
    seeds = 24
    cfg0 = function_config("defocused_edge", 12, 12, 2, sampler=sampler)
    ex = exact(cfg0)
    imgs = np.stack([render(function_config("defocused_edge", 12, 12, 2, sampler=sampler,
                                            seed=s)).image for s in range(seeds)])
    mean = imgs[..., 0].mean(axis=0)
    sd = imgs[..., 0].std(axis=0, ddof=1) / np.sqrt(seeds)
    varying = sd > 1e-9  # pixels the edge crosses; elsewhere every estimate is exact
    assert varying.sum() > 20
    z = (mean - ex[..., 0])[varying] / sd[varying]
    assert np.abs(z).max() < 5.0
    assert abs(z.mean()) < 4.0 / np.sqrt(z.size) + 0.15


def test_random_is_uniform_over_the_cube():
    cfg = function_config("defocused_edge", 4, 4, 2000, sampler="random")
    res = render(cfg)
    counts = res.aovs["spp"].ravel()
    # multinomial counts per pixel: chi-square with 15 degrees of freedom
    expected = cfg.total_samples / 16
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < 40.0
    assert np.abs(res.image - exact(cfg)).max() < 0.06


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_same_config_and_seed_is_bit_identical(sampler):
    a = render(function_config("moving_edge", 20, 10, 3, sampler=sampler, seed=5))
    b = render(function_config("moving_edge", 20, 10, 3, sampler=sampler, seed=5))
    c = render(function_config("moving_edge", 20, 10, 3, sampler=sampler, seed=6))
    assert np.array_equal(a.image, b.image)
    assert not np.array_equal(a.image, c.image)


def test_sobol_scramble_is_a_per_pixel_owen_scramble():
    base = sobol_uint32(16, 3)
    assert len(set(base[:, 0].tolist())) == 16
    seeds = np.full(16, 12345, dtype=np.uint32)
    for k in range(3):
        u = owen_scramble(base[:, k], seeds) >> np.uint32(28)
        # nested uniform scrambling keeps the (0, 4, 1) stratification of 16 points
        assert sorted(u.tolist()) == list(range(16))
    x = np.array([1, 2, 0x80000000], dtype=np.uint32)
    assert reverse_bits(x).tolist() == [0x80000000, 0x40000000, 1]


@pytest.mark.parametrize("d", [1, 2, 3, 5, 7, 16])
def test_sobol_points_are_scipys_bit_for_bit(d):
    """kdpar's own Sobol generator (no scipy.stats import) gives scipy's unscrambled
    points, in the same order, for every prefix length (not only powers of two)."""
    from scipy.stats import qmc

    for n in (1, 2, 3, 7, 64, 1000, 4096):
        m = max(0, (n - 1).bit_length())
        ref = qmc.Sobol(d, scramble=False, bits=32).random_base2(m)[:n]
        ref = (ref * 4294967296.0).astype(np.uint64).astype(np.uint32)
        assert np.array_equal(sobol_uint32(n, d), ref), (n, d)


def test_scrambled_points_kernel_matches_the_numpy_reference():
    """The one-pass numba kernel of ``scrambled_points`` gives the array-operation
    reference's points bit for bit (any pixel order, pixel ids past 2^32, every d)."""
    from kdpar.samplers.sobol import scrambled_points, scrambled_points_numpy

    rng = np.random.default_rng(4)
    for w, h, d in ((7, 5, 2), (64, 64, 5), (65536, 65536, 7)):
        n = 3000
        cols = rng.integers(0, w, n)
        rows = rng.integers(0, h, n)
        order = np.lexsort((cols, rows))
        cols, rows = cols[order], rows[order]
        idx = rng.integers(0, 64, n)
        base = sobol_uint32(64, d)
        a = scrambled_points(9, 3, w, h, cols, rows, idx, d, base=base)
        b = scrambled_points_numpy(9, 3, w, h, cols, rows, idx, d, base)
        assert np.array_equal(a, b)
        shuffled = rng.permutation(n)           # not pixel by pixel
        a = scrambled_points(9, 3, w, h, cols[shuffled], rows[shuffled], idx[shuffled], d,
                             base=base)
        assert np.array_equal(a, b[shuffled])


def test_grid_shape():
    assert grid_shape(16) == (4, 4)
    assert grid_shape(8) == (2, 4)
    assert grid_shape(7) == (1, 7)
