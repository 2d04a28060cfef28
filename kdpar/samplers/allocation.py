"""Shared machinery of the per-pixel adaptive baselines (``pixel_adaptive``, ``mitchell``).

* :func:`proportional_counts`: integer sample counts in proportion to weights, each under a
  cap, summing exactly to a total (largest remainder, ties by index);
* :class:`PixelSums`: per-pixel accumulators of a window of rows (sums, sums of squares and
  the half buffers of Cycles' error estimate), filled by :meth:`PixelSums.evaluate`;
* :func:`band_slices`: the row bands of a render whose budgets a plan decides.

Everything here is a pure function of its arguments, so a plan that uses it stays a pure
function of the config.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from kdpar import sanitize
from kdpar.config import Config
from kdpar.oracle import Oracle
from kdpar.sampleset import SampleLog


def pow2_floor(n: int) -> int:
    """The largest power of two at most ``n`` (1 for n < 2): ``counts: power_of_two``."""
    return 1 << (max(1, int(n)).bit_length() - 1)


def doubling_cap(cap: int, n0: int, spp: int) -> int:
    """Where a pixel's doublings from ``n0`` stop: the largest n0 x 2^j at most ``cap``,
    but at least ``spp`` (``counts: power_of_two``)."""
    return max(spp, n0 << max(0, (cap // n0).bit_length() - 1))


def proportional_counts(weights: np.ndarray, total: int,
                        caps: np.ndarray | None = None) -> np.ndarray:
    """Non-negative integers ``n`` with ``sum(n) == total``, ``n <= caps`` and ``n``
    proportional to ``weights`` as closely as integers allow.

    Shares beyond a cap are clipped and the excess goes to the others (water filling);
    where every weight left is 0 the rest is shared evenly. Fractions are rounded by largest
    remainder, ties broken by index, so the result is deterministic.
    """
    w = np.asarray(weights, dtype=np.float64).ravel()
    n = len(w)
    caps = np.full(n, total, dtype=np.int64) if caps is None else \
        np.asarray(caps, dtype=np.int64).ravel()
    if total < 0 or caps.sum() < total:
        raise ValueError(f"cannot place {total} samples under caps summing to {caps.sum()}")
    w = np.where(np.isfinite(w) & (w > 0), w, 0.0)
    out = np.zeros(n, dtype=np.int64)
    left = int(total)
    while left > 0:
        room = caps - out
        active = room > 0
        wa = np.where(active, w, 0.0)
        if wa.sum() <= 0:
            wa = active.astype(np.float64)
        share = left * wa / wa.sum()
        over = active & (share >= room)
        if over.any():
            out[over] = caps[over]
            left = int(total - out.sum())
            continue
        whole = np.floor(share).astype(np.int64)
        out += whole
        rem = left - int(whole.sum())
        if rem > 0:
            frac = np.where(wa > 0, share - whole, -1.0)
            order = np.argsort(-frac, kind="stable")
            out[order[:rem]] += 1
        left = 0
    return out


SPLITS = 6  # half buffers kept per pixel: split k holds the samples whose index has bit k set


@njit(cache=True)
def _batch_sums(flat, idx, rgb, depth, has_depth, n, s, s2, n_half, s_half, dsum, dn):
    """One pass over a batch of samples into zeroed accumulators, in sample order (the sums
    ``np.bincount`` forms: the 37 bincounts it replaced give the same values)."""
    splits = n_half.shape[1]
    for i in range(flat.shape[0]):
        p = flat[i]
        n[p] += 1
        for c in range(3):
            v = rgb[i, c]
            s[p, c] += v
            s2[p, c] += v * v
        for k in range(splits):
            if (idx[i] >> k) & 1:
                n_half[p, k] += 1
                for c in range(3):
                    s_half[p, k, c] += rgb[i, c]
        if has_depth and math.isfinite(depth[i]):
            dsum[p] += depth[i]
            dn[p] += 1


@dataclass
class PixelSums:
    """Accumulators of the pixels of rows ``y0..y1`` (flattened row-major, ``h * w``).

    ``n``, ``s`` and ``s2`` count, sum and sum the squares of every sample; ``n_half[:, k]``
    and ``s_half[:, k]`` count and sum the samples whose index in their pixel's sequence has
    bit ``k`` set (half buffer ``k``; ``k = 0`` is Cycles' buffer of every other sample);
    ``depth``/``depth_n`` sum the finite depths when the oracle returns them.
    """

    y0: int
    y1: int
    width: int
    n: np.ndarray
    s: np.ndarray
    s2: np.ndarray
    n_half: np.ndarray
    s_half: np.ndarray
    depth: np.ndarray | None = None
    depth_n: np.ndarray | None = None

    @classmethod
    def empty(cls, y0: int, y1: int, width: int, splits: int = SPLITS) -> PixelSums:
        """Zeroed accumulators keeping ``splits`` half buffers (0: none)."""
        m = (y1 - y0) * width
        return cls(y0, y1, width, np.zeros(m, np.int64), np.zeros((m, 3)), np.zeros((m, 3)),
                   np.zeros((m, splits), np.int64), np.zeros((m, splits, 3)))

    @property
    def size(self) -> int:
        return (self.y1 - self.y0) * self.width

    def mean(self) -> np.ndarray:
        """Per-pixel mean radiance ``(m, 3)`` (0 where no sample)."""
        return np.divide(self.s, self.n[:, None], out=np.zeros_like(self.s),
                         where=self.n[:, None] > 0)

    def add(self, flat: np.ndarray, idx: np.ndarray, rgb: np.ndarray,
            depth: np.ndarray | None) -> None:
        """Add samples of pixels ``flat`` (window indices) with sequence indices ``idx``:
        this batch's sums are formed first (sample order), then added in."""
        m = self.size
        flat = np.asarray(flat, np.int64)
        if len(flat) and (flat.min() < 0 or flat.max() >= m):
            raise ValueError(f"pixel index outside the window of {m} pixels")
        has_depth = depth is not None
        part = PixelSums.empty(self.y0, self.y1, self.width, self.n_half.shape[1])
        part.depth, part.depth_n = np.zeros(m if has_depth else 0), \
            np.zeros(m if has_depth else 0, np.int64)
        _batch_sums(flat, np.asarray(idx, np.int64),
                    np.asarray(rgb, np.float64),
                    np.asarray(depth, np.float64) if has_depth else np.zeros(0), has_depth,
                    part.n, part.s, part.s2, part.n_half, part.s_half, part.depth,
                    part.depth_n)
        self.n += part.n
        self.s += part.s
        self.s2 += part.s2
        self.n_half += part.n_half
        self.s_half += part.s_half
        if has_depth:
            if self.depth is None:
                self.depth, self.depth_n = np.zeros(m), np.zeros(m, np.int64)
            self.depth += part.depth
            self.depth_n += part.depth_n

    def evaluate(self, config: Config, oracle: Oracle, flat: np.ndarray, idx: np.ndarray,
                 points: np.ndarray, counts: dict[str, int], log: SampleLog | None = None
                 ) -> int:
        """Evaluate ``points`` (sample ``idx`` of window pixel ``flat``) in batches of
        ``config.sampler.batch_size`` and add them (and to ``log``, the sample set, when
        given); returns the number evaluated."""
        batch = config.sampler.batch_size
        for a in range(0, len(points), batch):
            b = min(len(points), a + batch)
            res, c = sanitize.evaluate(oracle, points[a:b], want_aux=oracle.provides_aux,
                                       strict=config.samples.strict)
            sanitize.add_counts(counts, c)
            self.add(flat[a:b], idx[a:b], res.rgb, res.depth)
            if log is not None:
                log.add(points[a:b], res)
        return len(points)

    def channels(self) -> dict[str, np.ndarray]:
        """The film channels of the window (see :class:`kdpar.samplers.base.TaskResult`)."""
        h, w = self.y1 - self.y0, self.width
        count = self.n.astype(np.float64).reshape(h, w)
        ch = {"rgb": self.s.reshape(h, w, 3).copy(), "weight": count, "spp": count.copy()}
        if self.depth is not None:
            ch["depth"] = self.depth.reshape(h, w).copy()
            ch["depth_weight"] = self.depth_n.astype(np.float64).reshape(h, w)
        return ch

    def to_data(self) -> dict:
        """Plain arrays (and ints) for a task payload."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    @classmethod
    def from_data(cls, data: dict) -> PixelSums:
        return cls(**{k: (v.copy() if isinstance(v, np.ndarray) else v)
                      for k, v in data.items()})


def band_slices(config: Config) -> list[tuple[int, int]]:
    """``(y0, y1)`` of the row bands (about ``bands.SAMPLES_PER_BAND`` samples each)."""
    from kdpar.samplers.bands import band_rows

    h = config.image.height
    rows = band_rows(config)
    return [(y0, min(h, y0 + rows)) for y0 in range(0, h, rows)]
