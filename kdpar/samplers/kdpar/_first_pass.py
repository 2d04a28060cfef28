"""The base pass's whole-image error in one kernel, pixel by pixel (:func:`.base_pass.first_pass`).

The subspaces' base layers share the pixels their windows cut. A pixel's sums are each
layer's sums over its samples (from zero, in sample order), added in layer order: the
additions :class:`kdpar.samplers.allocation.PixelSums` makes when every layer is summed
over its own window and then added in, so the errors are the same to the bit. Here the
samples are put in pixel order first (a stable counting sort), so that each pixel's sums
live in a few registers instead of 248 bytes a pixel of whole-image arrays, whose pages
this virtual machine faults in slowly (1 M pixels: 0.8-3.6 s of replan, 0.45 s warm).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from kdpar.samplers.pixel_adaptive import half_buffer_error_of


@njit(cache=True)
def count_pixels(pix, n):
    """``n[p] +=`` the samples of flat pixel ``p`` in ``pix``."""
    for i in range(pix.shape[0]):
        n[pix[i]] += 1


@njit(cache=True)
def place_samples(pix, rgb, seq, lay, fill, out_rgb, out_seq, out_layer):
    """Counting sort, one part of layer ``lay`` at a time (layers in order, each in sample
    order): sample ``i`` goes to ``fill[pix[i]]``, the next free place of its pixel, with
    its value, sequence index and layer."""
    for i in range(pix.shape[0]):
        j = fill[pix[i]]
        for c in range(3):
            out_rgb[j, c] = rgb[i, c]
        out_seq[j] = seq[i] & 255        # the half buffers' bits (at most 8)
        out_layer[j] = lay
        fill[pix[i]] += 1


@njit(cache=True)
def pixel_errors(first, rgb, seq, layer, splits, relmse, eps, err):
    """``err[p]``, pixel ``p``'s half-buffer error (``pixel_adaptive``'s step 2), from its
    samples ``first[p]:first[p + 1]`` of the sorted ``rgb``, ``seq`` and ``layer``."""
    s = np.zeros(3)
    nh = np.zeros(splits, np.int64)
    sh = np.zeros((splits, 3))
    ps = np.zeros(3)
    pnh = np.zeros(splits, np.int64)
    psh = np.zeros((splits, 3))
    mean = np.zeros(3)
    for p in range(first.shape[0] - 1):
        s[:] = 0.0
        nh[:] = 0
        sh[:] = 0.0
        j = first[p]
        while j < first[p + 1]:
            # one layer's sums over this pixel, from zero in sample order ...
            lay = layer[j]
            ps[:] = 0.0
            pnh[:] = 0
            psh[:] = 0.0
            while j < first[p + 1] and layer[j] == lay:
                for c in range(3):
                    ps[c] += rgb[j, c]
                for k in range(splits):
                    if (seq[j] >> k) & 1:
                        pnh[k] += 1
                        for c in range(3):
                            psh[k, c] += rgb[j, c]
                j += 1
            # ... added to the pixel's in layer order
            for c in range(3):
                s[c] += ps[c]
            for k in range(splits):
                nh[k] += pnh[k]
                for c in range(3):
                    sh[k, c] += psh[k, c]
        n = first[p + 1] - first[p]
        for c in range(3):
            mean[c] = s[c] / n if n > 0 else 0.0
        err[p] = half_buffer_error_of(n, mean, nh, sh, splits, relmse, eps)


def first_pass_errors(parts: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]],
                      npix: int, splits: int, relmse: bool, eps: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Every pixel's sample count and half-buffer error from ``parts``, ``(layer, pix,
    rgb, seq)`` in layer order and each layer's samples in order (a layer may come in
    several parts): count, counting sort (:func:`place_samples`), :func:`pixel_errors`."""
    assert splits <= 8        # a sample's half buffers: the low byte of its sequence index
    n = np.zeros(npix, np.int64)
    for _, pix, _, _ in parts:
        count_pixels(pix, n)
    first = np.concatenate([[0], np.cumsum(n)]).astype(np.int64)
    fill = first[:-1].copy()
    total = int(first[-1])
    rgb, seq, layer = np.empty((total, 3)), np.empty(total, np.uint8), np.empty(total, np.int32)
    for lay, pix, values, index in parts:
        place_samples(pix, values, index, lay, fill, rgb, seq, layer)
    err = np.empty(npix)
    pixel_errors(first, rgb, seq, layer, splits, relmse, eps, err)
    return n, err
