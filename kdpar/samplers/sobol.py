"""``sampler: {type: sobol}``: Owen-scrambled Sobol points, spp per pixel.

==============  =======  ====================================================
parameter       default  meaning
==============  =======  ====================================================
``batch_size``  65536    points per oracle call
``stream``      render   ``reference`` draws from the stream of ``kdpar reference``,
                         independent of every render's
==============  =======  ====================================================

Every pixel takes the first spp points of the D-dimensional Sobol sequence (Joe-Kuo
direction numbers, the table of ``scipy.stats.qmc``), the first two coordinates placing the
sample inside the pixel and the others covering the non-image dimensions. Each pixel and each
dimension is Owen-scrambled independently with the hash-based nested uniform scramble of
Burley (2020), "Practical Hash-based Owen Scrambling", keyed by (seed, pixel, dimension),
so pixels are decorrelated and the stratification of every power-of-two prefix is kept.
A reference render uses another purpose key and so another scrambling.
"""

from __future__ import annotations

import math
import warnings
from functools import lru_cache
from typing import Literal

import numpy as np

from kdpar import seeding
from kdpar.config import Config
from kdpar.oracle import Oracle
from kdpar.registry import Plugin
from kdpar.samplers import _owen, bands
from kdpar.samplers.base import Plan, Task, TaskResult


class SobolParams(bands.BandParams):
    type: Literal["sobol"] = "sobol"


# Joe and Kuo's direction numbers (new-joe-kuo-6.21201, the table scipy.stats.qmc.Sobol
# ships) for dimensions 2-16: the primitive polynomial (with its leading and constant
# terms as bits) and the initial m_1 .. m_s. Dimension 1 is van der Corput's (m_k = 1).
JOE_KUO = ((3, (1,)), (7, (1, 3)), (11, (1, 3, 1)), (13, (1, 1, 1)), (19, (1, 1, 3, 3)),
           (25, (1, 3, 5, 13)), (37, (1, 1, 5, 5, 17)), (41, (1, 1, 5, 5, 5)),
           (47, (1, 1, 7, 11, 19)), (55, (1, 1, 5, 1, 1)), (59, (1, 1, 1, 3, 11)),
           (61, (1, 3, 5, 5, 31)), (67, (1, 3, 3, 9, 7, 49)), (91, (1, 1, 1, 15, 21, 21)),
           (97, (1, 3, 1, 13, 27, 49)))


def direction_numbers(d: int) -> np.ndarray:
    """(d, 32) uint32 direction numbers V_k = m_k 2^(31 - k) (Bratley and Fox 1988, for
    the first ``len(JOE_KUO) + 1`` dimensions)."""
    v = np.zeros((d, 32), np.uint64)
    v[0] = 1
    for j, (poly, m_init) in enumerate(JOE_KUO[:d - 1], start=1):
        s = poly.bit_length() - 1
        m = list(m_init)
        for k in range(s, 32):
            # m_k = m_{k-s} xor 2^s m_{k-s} xor sum_i a_i 2^i m_{k-i} (a_i: bit s - i of poly)
            new = m[k - s] ^ (m[k - s] << s)
            for i in range(1, s):
                if (poly >> (s - i)) & 1:
                    new ^= m[k - i] << i
            m.append(new)
        v[j] = m
    return (v << (31 - np.arange(32, dtype=np.uint64))).astype(np.uint32)


@lru_cache(maxsize=16)
def sobol_uint32(n: int, d: int) -> np.ndarray:
    """The first ``n`` unscrambled ``d``-dimensional Sobol points as 32-bit integers, in
    Gray-code order (point i is the xor of the V_k over the set bits of i xor i >> 1): the
    points of ``scipy.stats.qmc.Sobol(d, scramble=False, bits=32)``, bit for bit
    (tested), without importing scipy.stats (0.6-1 s per process)."""
    if d > len(JOE_KUO) + 1:
        return _scipy_sobol_uint32(n, d)
    v = direction_numbers(d)
    gray = np.arange(n, dtype=np.uint64)
    gray ^= gray >> np.uint64(1)
    out = np.zeros((n, d), np.uint32)
    for k in range(max(1, int(n).bit_length())):
        on = ((gray >> np.uint64(k)) & np.uint64(1)).astype(bool)
        out[on] ^= v[:, k]
    out.setflags(write=False)
    return out


def _scipy_sobol_uint32(n: int, d: int) -> np.ndarray:
    from scipy.stats import qmc

    m = max(0, math.ceil(math.log2(max(n, 1))))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pts = qmc.Sobol(d, scramble=False, bits=32).random_base2(m)[:n]
    out = (pts * 4294967296.0).astype(np.uint64).astype(np.uint32)
    out.setflags(write=False)
    return out


def reverse_bits(x: np.ndarray) -> np.ndarray:
    """Reverse the 32 bits of each element of a uint32 array."""
    x = x.astype(np.uint32, copy=True)
    x = ((x >> 1) & 0x55555555) | ((x & 0x55555555) << 1)
    x = ((x >> 2) & 0x33333333) | ((x & 0x33333333) << 2)
    x = ((x >> 4) & 0x0F0F0F0F) | ((x & 0x0F0F0F0F) << 4)
    x = ((x >> 8) & 0x00FF00FF) | ((x & 0x00FF00FF) << 8)
    return ((x >> 16) | (x << 16)).astype(np.uint32)


def hash32(x: np.ndarray) -> np.ndarray:
    """A 32-bit integer finaliser (lowbias32), elementwise."""
    x = x.astype(np.uint32, copy=True)
    x ^= x >> 16
    x *= np.uint32(0x7FEB352D)
    x ^= x >> 15
    x *= np.uint32(0x846CA68B)
    x ^= x >> 16
    return x


def owen_scramble(x: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Burley's hash-based nested uniform (Owen) scramble of 32-bit fixed-point values."""
    v = reverse_bits(x)
    v += seed
    v ^= v * np.uint32(0x6C50B47C)
    v ^= v * np.uint32(0xB82F1E52)
    v ^= v * np.uint32(0xC7AFE638)
    v ^= v * np.uint32(0x8D22F6E6)
    return reverse_bits(v)


def scrambled_points(seed: int, purpose: int, width: int, height: int, cols: np.ndarray,
                     rows: np.ndarray, idx: np.ndarray, d: int,
                     base: np.ndarray | None = None) -> np.ndarray:
    """Point ``idx[i]`` of the Owen-scrambled Sobol sequence of pixel ``(cols[i], rows[i])``.

    A pixel's sequence is a pure function of (seed, purpose, pixel): its k-th point is the
    same whichever other points are drawn, so a pixel's extra samples are simply the next
    points of its sequence. ``base`` (unscrambled points, at least ``idx.max() + 1``) may be
    passed to avoid a lookup.
    """
    n = len(cols)
    if base is None:
        top = int(idx.max()) + 1 if n else 1
        base = sobol_uint32(1 << max(0, math.ceil(math.log2(top))), d)
    keys = np.array([seeding.key32(seed, purpose, k) for k in range(d)], np.uint32)
    pts = np.empty((n, d))
    _owen.scrambled_points(base, np.asarray(idx, np.int64), np.asarray(cols, np.int64),
                           np.asarray(rows, np.int64), keys, int(width), int(height), pts)
    return pts


def scrambled_points_numpy(seed: int, purpose: int, width: int, height: int,
                           cols: np.ndarray, rows: np.ndarray, idx: np.ndarray, d: int,
                           base: np.ndarray) -> np.ndarray:
    """:func:`scrambled_points` in numpy array operations (the reference its kernel is
    tested against)."""
    pixel = (rows.astype(np.uint64) * np.uint64(width) + cols.astype(np.uint64))
    pixel32 = (pixel ^ (pixel >> np.uint64(32))).astype(np.uint32)
    pts = np.empty((len(cols), d))
    with np.errstate(over="ignore"):
        for k in range(d):
            key = np.uint32(seeding.key32(seed, purpose, k))
            s = hash32(pixel32 ^ key)
            u = owen_scramble(base[idx, k], s).astype(np.float64) * (1.0 / 4294967296.0)
            if k == 0:
                pts[:, 0] = (cols + u) / width
            elif k == 1:
                pts[:, 1] = (rows + u) / height
            else:
                pts[:, k] = u
    return pts


def sobol_points(seed: int, purpose: int, width: int, height: int, r0: int, r1: int,
                 spp: int, d: int) -> np.ndarray:
    """Scrambled Sobol points of rows ``r0..r1``: spp per pixel, pixel-major."""
    cols, rows = bands.pixel_grid(width, r0, r1, spp)
    idx = np.tile(np.arange(spp), len(cols) // spp)
    return scrambled_points(seed, purpose, width, height, cols, rows, idx, d,
                            base=sobol_uint32(spp, d))


class SobolSampler(bands.BandTasks):
    def plan(self, config: Config, oracle: Oracle) -> Plan:
        return bands.plan_bands(config)

    def run_task(self, config: Config, task: Task, oracle: Oracle) -> TaskResult:
        w, h, spp = config.image.width, config.image.height, config.samples.spp
        d = len(oracle.dimensions)
        y0, y1 = task.data["y0"], task.data["y1"]
        batches = (sobol_points(config.seed, config.sampler.purpose, w, h, a, b, spp, d)
                   for a, b in bands.row_batches(y0, y1, w * spp, config.sampler.batch_size))
        return bands.run_band(config, task, oracle, batches)

    def combine_stats(self, results: list[TaskResult], plan: Plan) -> dict:
        return {}


PLUGIN = Plugin("sobol", SobolParams, lambda config: SobolSampler())
