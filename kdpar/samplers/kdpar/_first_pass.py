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

import math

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


@njit(cache=True)
def first_funding(err, n, n0, width, level, size, out):
    """``out``: ``pixel_adaptive.funding_error(err, n, n0, width, p, size)`` for the first
    pass's parameters (no halo, dilation on, decay 1/2): a pixel's own error if above
    ``level``, else (and at most) the largest such error in its ``size x size`` window
    x (n0 / n)^(1/2). The window's maximum is exact in any order, so this equals the
    whole-image filter to the bit, without its eight whole-image temporaries."""
    height = err.shape[0] // width
    r = size // 2
    for y in range(height):
        for x in range(width):
            near = 0.0
            for yy in range(max(0, y - r), min(height, y + r + 1)):
                for xx in range(max(0, x - r), min(width, x + r + 1)):
                    e = err[yy * width + xx]
                    if e > level and e > near:
                        near = e
            p = y * width + x
            own = err[p] if err[p] > level else 0.0
            decay = math.sqrt(n0 / max(n[p], 1))        # (n0 / n)^(1/2), as numpy's ** 0.5
            out[p] = max(own, near * decay)
