"""Owen-scrambled Sobol points in numba kernels (the scalar twin of ``samplers.sobol``).

The same hash-based nested uniform scramble as :mod:`kdpar.samplers.sobol` (Burley 2020,
"Practical Hash-based Owen Scrambling"): ``owen(reverse(x) + seed ...)``, with the per-pixel
seed ``hash32(pixel32 ^ key[dim])``. A test keeps the two equal
(``tests/test_baselines.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_INV32 = 1.0 / 4294967296.0


@njit(cache=True)
def reverse32(x: np.uint32) -> np.uint32:
    x = np.uint32(((x >> np.uint32(1)) & np.uint32(0x55555555))
                  | ((x & np.uint32(0x55555555)) << np.uint32(1)))
    x = np.uint32(((x >> np.uint32(2)) & np.uint32(0x33333333))
                  | ((x & np.uint32(0x33333333)) << np.uint32(2)))
    x = np.uint32(((x >> np.uint32(4)) & np.uint32(0x0F0F0F0F))
                  | ((x & np.uint32(0x0F0F0F0F)) << np.uint32(4)))
    x = np.uint32(((x >> np.uint32(8)) & np.uint32(0x00FF00FF))
                  | ((x & np.uint32(0x00FF00FF)) << np.uint32(8)))
    return np.uint32((x >> np.uint32(16)) | (x << np.uint32(16)))


@njit(cache=True)
def hash32(x: np.uint32) -> np.uint32:
    """lowbias32, as ``samplers.sobol.hash32``."""
    x = np.uint32(x ^ (x >> np.uint32(16)))
    x = np.uint32(x * np.uint32(0x7FEB352D))
    x = np.uint32(x ^ (x >> np.uint32(15)))
    x = np.uint32(x * np.uint32(0x846CA68B))
    return np.uint32(x ^ (x >> np.uint32(16)))


@njit(cache=True)
def owen32(x: np.uint32, seed: np.uint32) -> np.uint32:
    """Burley's hash-based Owen scramble of a 32-bit fixed-point value."""
    v = reverse32(x)
    v = np.uint32(v + seed)
    v = np.uint32(v ^ np.uint32(v * np.uint32(0x6C50B47C)))
    v = np.uint32(v ^ np.uint32(v * np.uint32(0xB82F1E52)))
    v = np.uint32(v ^ np.uint32(v * np.uint32(0xC7AFE638)))
    v = np.uint32(v ^ np.uint32(v * np.uint32(0x8D22F6E6)))
    return reverse32(v)


@njit(cache=True)
def pixel32(col: int, row: int, width: int) -> np.uint32:
    p = np.uint64(row) * np.uint64(width) + np.uint64(col)
    return np.uint32((p ^ (p >> np.uint64(32))) & np.uint64(0xFFFFFFFF))


@njit(cache=True)
def pixel_seeds(keys: np.ndarray, pix: np.uint32, out: np.ndarray) -> None:
    """``out[j] = hash32(pix ^ keys[j])``: a pixel's scramble seed of every dimension."""
    for j in range(out.shape[0]):
        out[j] = hash32(np.uint32(pix ^ keys[j]))


@njit(cache=True)
def seeded_point(table: np.ndarray, k: int, seeds: np.ndarray, out: np.ndarray) -> None:
    """``out[j]`` in [0, 1): point ``k`` of the sequence scrambled by ``seeds[j]``
    (:func:`pixel_seeds`, once per pixel instead of once per point)."""
    for j in range(out.shape[0]):
        out[j] = float(owen32(table[k, j], seeds[j])) * _INV32


@njit(cache=True)
def scrambled_points(table: np.ndarray, idx: np.ndarray, cols: np.ndarray, rows: np.ndarray,
                     keys: np.ndarray, width: int, height: int, out: np.ndarray) -> None:
    """``out[i]``: point ``idx[i]`` of pixel ``(cols[i], rows[i])``'s scrambled sequence, x
    and y placed inside the pixel (``samplers.sobol.scrambled_points``, one pass)."""
    d = out.shape[1]
    seeds = np.empty(d, np.uint32)
    last = -1
    for i in range(out.shape[0]):
        col = cols[i]
        row = rows[i]
        pix = row * width + col
        if pix != last:                        # points come pixel by pixel: seeds once
            pixel_seeds(keys, pixel32(col, row, width), seeds)
            last = pix
        k = idx[i]
        for j in range(d):
            u = float(owen32(table[k, j], seeds[j])) * _INV32
            if j == 0:
                out[i, 0] = (col + u) / width
            elif j == 1:
                out[i, 1] = (row + u) / height
            else:
                out[i, j] = u
