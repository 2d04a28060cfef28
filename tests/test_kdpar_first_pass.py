"""The base pass's whole-image error (``_first_pass``) against the sums it replaced: every
layer summed over its own pixel window with ``PixelSums``, added in layer order, then
``pixel_adaptive``'s step 2."""

from __future__ import annotations

import numpy as np
import pytest

from kdpar.metrics import RELMSE_EPS
from kdpar.samplers.allocation import PixelSums
from kdpar.samplers.kdpar._first_pass import first_pass_errors
from kdpar.samplers.pixel_adaptive import PixelAdaptiveParams, pixel_error


def _windowed(layers, w, h):
    """The old first pass: each layer's sums over the window it touches, added in."""
    sums = PixelSums.empty(0, h, w)
    for pix, seq, rgb in layers:
        row, col = np.divmod(pix, w)
        r0, r1, c0, c1 = row.min(), row.max() + 1, col.min(), col.max() + 1
        band = PixelSums.empty(0, r1 - r0, c1 - c0)
        band.add((row - r0) * (c1 - c0) + (col - c0), seq, rgb, None)
        for name in ("n", "s", "s2", "n_half", "s_half"):
            whole, part = getattr(sums, name), getattr(band, name)
            whole.reshape(h, w, *whole.shape[1:])[r0:r1, c0:c1] += part.reshape(
                r1 - r0, c1 - c0, *part.shape[1:])
    return sums.n, pixel_error(sums, PixelAdaptiveParams(type="pixel_adaptive"))


def _sorted(layers, w, h):
    """The new one, each layer in two parts as replan hands them over."""
    pa = PixelAdaptiveParams(type="pixel_adaptive")
    parts = []
    for lay, (pix, s, r) in enumerate(layers):
        half = len(pix) // 2
        parts += [(lay, pix[:half], r[:half], s[:half]), (lay, pix[half:], r[half:], s[half:])]
    return first_pass_errors(parts, w * h, pa.splits, pa.weighting == "relmse", RELMSE_EPS)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pixel_order_sums_equal_the_windowed_sums_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    w, h = 23, 17
    layers = []
    for _ in range(7):    # overlapping windows: many pixels get samples of several layers
        x0, y0 = rng.integers(0, w - 4), rng.integers(0, h - 4)
        x1, y1 = rng.integers(x0 + 1, w + 1), rng.integers(y0 + 1, h + 1)
        m = int(rng.integers(200, 600))
        pix = rng.integers(y0, y1, m) * w + rng.integers(x0, x1, m)
        rgb = rng.random((m, 3)) * rng.choice([1e-3, 1.0, 50.0], (m, 1))
        layers.append((pix.astype(np.int64), rng.integers(0, 5000, m).astype(np.int64), rgb))
    n_old, err_old = _windowed(layers, w, h)
    n_new, err_new = _sorted(layers, w, h)
    np.testing.assert_array_equal(n_new, n_old)
    assert (err_old > 0).sum() > w * h // 4            # the case is not trivial
    # the same additions in the same order: equal to the bit, not merely close
    np.testing.assert_array_equal(err_new.view(np.int64), err_old.view(np.int64))


@pytest.mark.parametrize("seed", [0, 1])
def test_funding_kernel_is_the_whole_image_filter_to_the_bit(seed):
    from kdpar.samplers.pixel_adaptive import _funding_arrays, funding_error

    rng = np.random.default_rng(seed)
    w, h = 37, 23
    err = rng.random(w * h) ** 4 * rng.choice([0.0, 1e-6, 1.0, 30.0], w * h)
    n = rng.integers(0, 9, w * h)
    pa = PixelAdaptiveParams(type="pixel_adaptive")
    for threshold in (0.0, 1.0):
        for size in (3, 5):
            pa_t = pa.model_copy(update={"threshold": threshold})
            level = threshold * float(err.reshape(h, w).mean())
            want = _funding_arrays(err, n, 2, w, pa_t, size, level, None, None)
            got = funding_error(err, n, 2, w, pa_t, size)       # the kernel's case
            assert (want > err).sum() > w * h // 10          # the dilation is exercised
            np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))
