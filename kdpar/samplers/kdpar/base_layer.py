"""The stratified base layer: the first ``b`` Owen-scrambled Sobol points of every pixel.

Adaptive sampling pays off only where the error is; everywhere else a few well-stratified
samples are best. So before any dart is thrown, every pixel gets the first ``b`` points of
its own Owen-scrambled Sobol sequence (the points the ``sobol`` sampler would give it at
``b`` spp, same seed and scramble: at ``b = spp`` kdpar's samples *are* Sobol's), and the
adaptive darts spend the rest of the budget. A base point is identified by
``id = pixel * b + k`` (``pixel = row * W + col``, ``k < b`` its index in the pixel's
sequence); every point is a pure function of (seed, id), so plan and tasks regenerate the
same floats independently.

The prepare stage (§4) takes its initial samples from the base layer (``prepare_ids``):
first point 0 of pixels in a keyed random order, then point 1, and so on, so they are as
evenly spread as the base layer allows and are not evaluated twice.
"""

from __future__ import annotations

import math

import numpy as np

from kdpar import seeding
from kdpar.samplers.allocation import pow2_floor
from kdpar.samplers.sobol import scrambled_points, sobol_uint32


def base_spp(spp: int, fraction: float, least: int = 1, power_of_two: bool = False) -> int:
    """``b``: base points per pixel for ``fraction`` of the budget, at least ``least`` (0:
    no base layer); with ``power_of_two`` rounded down to a power of two."""
    if fraction <= 0.0:
        return 0
    b = int(min(spp, max(least, math.floor(fraction * spp + 0.5))))
    return pow2_floor(b) if power_of_two else b


def points_of(ids: np.ndarray, b: int, seed: int, width: int, height: int,
              d: int) -> np.ndarray:
    """The ``(n, D)`` base points with identifiers ``ids``."""
    ids = np.asarray(ids, np.int64)
    pixel = ids // b
    k = ids - pixel * b
    base = sobol_uint32(1 << max(0, math.ceil(math.log2(max(b, 1)))), d)
    return scrambled_points(seed, seeding.RENDER, width, height, pixel % width,
                            pixel // width, k, d, base=base)


def ids_in_pixels(x0: int, x1: int, y0: int, y1: int, b: int, width: int) -> np.ndarray:
    """Identifiers of every base point of the pixels ``[x0, x1) x [y0, y1)``, in id order."""
    cols = np.arange(x0, x1, dtype=np.int64)
    rows = np.arange(y0, y1, dtype=np.int64)
    pixel = (rows[:, None] * width + cols[None, :]).ravel()
    return (pixel[:, None] * b + np.arange(b, dtype=np.int64)[None, :]).ravel()


def prepare_ids(n_initial: int, b: int, seed: int, width: int, height: int) -> np.ndarray:
    """The ``n_initial`` base points the prepare stage evaluates (sorted ids)."""
    n_pix = width * height
    n = min(int(n_initial), n_pix * b)
    if n <= 0:
        return np.zeros(0, np.int64)
    order = seeding.stream(seed, seeding.PREPARE, 1).permutation(n_pix)
    rounds = -(-n // n_pix)
    ids = np.concatenate([order[:min(n_pix, n - r * n_pix)] * b + r for r in range(rounds)])
    return np.sort(ids.astype(np.int64))


def rows_in_chunks(height: int, width: int, b: int, per_chunk: int = 1 << 20):
    """``(y0, y1)`` row ranges of about ``per_chunk`` base points each."""
    step = max(1, per_chunk // max(1, width * b))
    for y0 in range(0, height, step):
        yield y0, min(height, y0 + step)
