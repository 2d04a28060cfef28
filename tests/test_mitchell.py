"""The ``mitchell`` baseline: exact counts, the contrast test, supersampling where it fires,
quality against random on an edge, bit-identity across bands and executors."""

from __future__ import annotations

import numpy as np
import pytest

from kdpar.render import render
from kdpar.samplers import bands
from kdpar.samplers.mitchell import contrast_flags, jittered_points
from kdpar.worker import build_oracle
from tests.helpers import function_config
from tests.support.render_util import serial_and_pool_agree


@pytest.mark.parametrize(("w", "h", "spp", "fn"), [
    (1, 1, 1, "edge"), (1, 1, 7, "moving_edge"), (7, 3, 3, "defocused_edge"),
    (5, 11, 2, "soft_shadow"), (33, 17, 5, "disc"), (16, 16, 64, "edge"),
])
def test_exact_sample_count(w, h, spp, fn):
    res = render(function_config(fn, w, h, spp, sampler="mitchell"))
    n_t = w * h * spp
    assert res.stats["samples"] == res.stats["oracle_evaluations"] == n_t
    assert res.aovs["spp"].sum() == n_t
    assert res.aovs["spp"].min() >= max(1, spp // 4)
    assert res.aovs["spp"].max() <= 4 * spp


def test_contrast_uses_mitchells_per_channel_thresholds():
    # 3 x 3 pixels, the corner one darker: the windows that hold it see R and G in
    # [0.3, 0.6], contrast 1/3: under R's 0.4, over G's 0.3, so green decides
    lo = np.array([[0.3, 0.3, 0.5]] + [[0.6, 0.6, 0.5]] * 8)
    hi = lo.copy()
    flags = contrast_flags(lo, hi, 3, 3, (0.4, 0.3, 0.6))
    assert flags.reshape(3, 3).tolist() == [[True, True, False], [True, True, False],
                                            [False, False, False]]
    assert not contrast_flags(lo, hi, 3, 3, (0.4, 0.34, 0.6)).any()


def test_jittered_points_stay_in_their_pixel_and_stratify():
    rng = np.random.default_rng(1)
    pts = jittered_points(rng, 4, 2, np.array([1, 3]), np.array([0, 1]), np.array([4, 1]), 3)
    assert pts.shape == (5, 3)
    assert np.all((pts[:4, 0] * 4 >= 1) & (pts[:4, 0] * 4 < 2) & (pts[:4, 1] * 2 < 1))
    assert sorted(((pts[:4, 0] * 4 - 1) // 0.5 * 2 + (pts[:4, 1] * 2) // 0.5).tolist()) == \
        [0, 1, 2, 3]  # one sample in each quarter of the pixel
    assert 3 <= pts[4, 0] * 4 < 4 and 1 <= pts[4, 1] * 2 < 2


def test_supersamples_only_near_the_edge():
    cfg = function_config("edge", 32, 32, 4, sampler="mitchell")
    res = render(cfg)
    exact = build_oracle(cfg).exact_image(32, 32)[..., 0]
    edge = (exact > 0.06) & (exact < 0.99)
    spp = res.aovs["spp"]
    assert np.all(spp[edge] == 16)  # every edge pixel is supersampled to 4 x spp
    far = np.ones_like(edge)
    for dy in (-2, -1, 0, 1, 2):
        for dx in (-2, -1, 0, 1, 2):
            far &= ~np.roll(np.roll(edge, dy, 0), dx, 1)
    assert spp[far].max() < 16 and res.stats["sampler_stats"]["supersampled_pixels"] > 32


def test_beats_random_on_an_edge():
    err = {s: np.array([render(function_config("edge", 32, 32, 8, sampler=s, seed=k))
                        .stats["metrics"]["relmse"] for k in range(8)])
           for s in ("mitchell", "random")}
    assert err["mitchell"].mean() < 0.2 * err["random"].mean()
    assert np.all(err["mitchell"] < err["random"])


def test_bands_and_executors_are_bit_identical(tmp_path, monkeypatch):
    monkeypatch.setattr(bands, "SAMPLES_PER_BAND", 32 * 8 * 4)
    cfg = function_config("soft_shadow", 32, 32, 8, sampler="mitchell", seed=3)
    stats, _ = serial_and_pool_agree(cfg, tmp_path)
    assert stats["tasks"] == 8 and stats["samples"] == 32 * 32 * 8
