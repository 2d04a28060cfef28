"""``sampler: {type: pixel_adaptive}``: per-pixel adaptive sampling as production renderers ship
it, after Blender Cycles (``intern/cycles/kernel/film/adaptive_sampling.h``), with exactly N_T
samples.

===================  ===========  ===========================================================
parameter            default      meaning
===================  ===========  ===========================================================
``min_spp``          auto         samples every pixel gets first (auto: ``max(2, spp // 4)``,
                                  at most spp; with spp = 1 the sampler is Sobol)
``rounds``           8            rounds that share the rest of the budget
``error``            half_buffer  ``half_buffer``: from the differences to the half buffers;
                                  ``variance``: the sample variance of the pixel mean;
                                  ``net_half``: from the difference to the second half
                                  of the pixel's 2^m prefix (a net; power_of_two)
``splits``           6            half buffers averaged (1: Cycles' single buffer of every
                                  other sample)
``weighting``        relmse       ``relmse``: a channel's squared error / (I^2 + 0.01), as
                                  relMSE weights a pixel; ``mse``: unweighted
``threshold``        0.0          unconverged: error > threshold x the band's mean error
``dilation``         true         unconverged pixels are dilated to their neighbours
``first_dilation``   5            window of the first round's dilation (later rounds: 3x3)
``dilation_decay``   0.5          a pixel funded only by a neighbour gets that error x
                                  (min_spp / its samples)^decay
``max_factor``       16           a pixel gets at most ``max_factor x spp`` samples
``counts``           any          ``power_of_two``: every pixel's count stays a power of
                                  two of its own sequence (doublings; see below)
``priority``         per_sample   with ``power_of_two``: the order of the doublings,
                                  ``per_sample`` funding error / n (gain per sample
                                  spent), ``error`` the funding error alone
``batch_size``       65536        points per oracle call
``stream``           render       ``reference``: the stream of ``kdpar reference``
===================  ===========  ===========================================================

The scheme:

1. Every pixel takes the first ``min_spp`` points of its own Owen-scrambled Sobol sequence
   (:func:`kdpar.samplers.sobol.scrambled_points`, the ``sobol`` sampler's scramble); a
   pixel's later samples are the next points of its sequence.
2. The error of a pixel comes from the difference of its mean ``I`` to its half buffer
   ``A``, the mean of every other sample, as in Cycles: for two independent halves
   E[(I - A)^2] = Var(I). One split is a one-degree-of-freedom estimate, too noisy to share
   a budget by, so ``splits`` half buffers are averaged: buffer k holds the samples whose
   index has bit k set (k = 0 is Cycles' every other sample), each valid once both of its
   halves hold samples. ``e = sum_c mean_k (I_c - A_kc)^2 / (I_c^2 + 0.01)``.
3. Pixels whose error exceeds the threshold are unconverged; each pixel is funded by the
   largest error of the unconverged pixels of its neighbourhood (Cycles' two box-filter
   passes mark the neighbours of an unconverged pixel unconverged; here they take its error,
   so that a pixel whose few samples agree on a feature it straddles is still funded). The
   first round dilates over 5x5: its errors come from ``min_spp`` samples (2 at 4 spp) and
   miss whole runs of an edge. A pixel funded only through a neighbour gets the neighbour's
   error x (min_spp / n)^decay: each extra sample that agrees with the others makes a hidden
   feature less likely.
4. The rest of the budget, N_T - min_spp x pixels, is shared in ``rounds`` equal rounds in
   proportion to the funding error, every pixel under its cap, the fractions rounded by
   largest remainder: exactly N_T samples in all. Errors are re-estimated after each round.

``counts: power_of_two`` (an option, off by default). A scrambled Sobol prefix of 2^k
points is a net and, on a smooth integrand, its error falls much faster than 1/N; a count
that is not a power of two (or points that are not the pixel's own continuation) loses
that. With this option ``min_spp`` and the cap are rounded down to powers of two, and a
round does not share its budget in proportion but *doubles* pixels (n more points, the
continuation of the pixel's sequence), possibly several times: the candidate doublings are
ordered by ``priority`` (``per_sample``: funding error / n, the error removed per sample if
every pixel converges at the same rate; ``error``: the funding error), a pixel's j-th
doubling of the round predicted at 2^(-predicted_rate x j) of its error (and 2^j its cost),
and taken in turn while they fit the round's share and the cap, the round ending at the
first that does not fit. Errors are re-estimated after each round. At the end of the budget
what is left goes to the doublings that fit, by priority, pixels of funding error 0 last;
rounds continue past ``rounds`` while a doubling still fits. Band budgets are whole
multiples of the first-pass count, so with an spp that is a multiple of ``min_spp`` (every
power-of-two spp) the budget is spent exactly by doublings. What cannot be (a remainder
smaller than every doubling left, e.g. an spp that is not a multiple of ``min_spp``, or
every pixel at its cap) is spent as *partial* doublings: the highest-priority pixels under
the cap get the next points of their sequence, fewer than a doubling
(``sampler_stats.partial_samples`` counts them, 0 at every power-of-two spp); the estimate
stays the plain mean. Exactly N_T samples in all either way.

Tasks and determinism: ``plan`` (main process) evaluates the first pass and gives each band
of rows (:func:`kdpar.samplers.allocation.band_slices`) a budget in proportion to its summed
funding error. Each band task runs the rounds on its own pixels, dilating across its edges
with the first-pass errors of the rows just outside it (a static halo shipped by the plan).
Every task is a pure function of the config, so the image is bit-identical for any executor
and worker count. The first pass is ``min_spp / spp`` of the work and runs serially in the
plan (``sampler_stats.first_pass_samples``).

Measured against the prototype of issue 11 (64x64, 8 seeds): ``docs/baselines.md``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field

from kdpar import sampleset, sanitize
from kdpar.config import Config
from kdpar.metrics import RELMSE_EPS
from kdpar.oracle import Oracle
from kdpar.registry import Plugin
from kdpar.samplers import bands
from kdpar.samplers.allocation import (
    SPLITS,
    PixelSums,
    band_slices,
    doubling_cap,
    pow2_floor,
    proportional_counts,
)
from kdpar.samplers.base import Plan, Task, TaskResult
from kdpar.samplers.doublings import fitting_doublings, partial_counts
from kdpar.samplers.sobol import scrambled_points, sobol_uint32
from kdpar.samplers.window_max import window_max


class PixelAdaptiveParams(bands.BandParams):
    type: Literal["pixel_adaptive"] = "pixel_adaptive"
    min_spp: int | None = Field(default=None, ge=1, description="first-pass samples per pixel")
    rounds: int = Field(default=8, ge=1, le=1024, description="rounds sharing the rest")
    error: Literal["half_buffer", "variance", "net_half"] = "half_buffer"
    splits: int = Field(default=SPLITS, ge=1, le=SPLITS, description="half buffers averaged")
    weighting: Literal["relmse", "mse"] = "relmse"
    threshold: float = Field(default=0.0, ge=0.0, description="x mean error: unconverged")
    dilation: bool = True
    first_dilation: Literal[3, 5] = 5
    dilation_decay: float = Field(default=0.5, ge=0.0, le=4.0)
    max_factor: float = Field(default=16.0, ge=1.0, description="cap: max_factor x spp")
    counts: Literal["any", "power_of_two"] = Field(
        default="any", description="'power_of_two': counts stay powers of two (doublings)")
    priority: Literal["per_sample", "error"] = Field(
        default="per_sample", description="power_of_two: the order of the doublings")
    predicted_rate: float = Field(default=1.0, ge=0.0, le=4.0,
                                  description="power_of_two: error ~ n^-rate in a round")
    net_history: bool = Field(default=True, description="net_half: average every level")
    history_rate: float = Field(default=2.0, ge=0.0, le=4.0,
                                description="net_half: a level's error x 2^-rate a level")


def first_spp(config: Config) -> int:
    """Samples every pixel gets in the first pass."""
    p: PixelAdaptiveParams = config.sampler
    spp = config.samples.spp
    n0 = min(spp, p.min_spp if p.min_spp is not None else max(2, spp // 4))
    return pow2_floor(n0) if p.counts == "power_of_two" else n0


def pixel_cap(config: Config) -> int:
    """The most samples one pixel may get (a power of two with ``counts: power_of_two``:
    the largest doubling of the first pass under ``max_factor x spp``, at least spp)."""
    cap = max(config.samples.spp, int(config.sampler.max_factor * config.samples.spp))
    if config.sampler.counts == "power_of_two":
        return doubling_cap(cap, first_spp(config), config.samples.spp)
    return cap


def pixel_error(sums: PixelSums, p: PixelAdaptiveParams) -> np.ndarray:
    """Each pixel's estimated squared error of its mean, summed over RGB (see step 2)."""
    mean = sums.mean()
    if p.error == "net_half":
        return _net_half_error(sums, mean, p)
    if p.error == "variance":
        n = np.maximum(sums.n, 2)[:, None]
        d2 = np.maximum(sums.s2 / n - mean ** 2, 0.0) / (n - 1)  # s^2 / n
        valid = sums.n >= 2
    else:
        out = np.empty(len(mean))
        _half_buffer_error(sums.n, mean, sums.n_half, sums.s_half, p.splits,
                           p.weighting == "relmse", RELMSE_EPS, out)
        return out
    if p.weighting == "relmse":
        d2 = d2 / (mean ** 2 + RELMSE_EPS)  # relMSE's weight of a pixel
    return np.where(valid, d2.sum(axis=1), 0.0)


def sums_splits(config: Config) -> int:
    """Half buffers a pixel keeps: ``SPLITS``, or with ``error: net_half`` enough for the
    top bit of the largest count (the second half of every 2^m prefix up to the cap)."""
    if config.sampler.error != "net_half":
        return SPLITS
    return max(SPLITS, int(pixel_cap(config)).bit_length())


def _net_half_error(sums: PixelSums, mean: np.ndarray, p: PixelAdaptiveParams) -> np.ndarray:
    """``error: net_half``: with n = 2^m (+ a partial doubling), the squared difference of
    the mean to the mean of the samples m-1 .. of index bit m - 1 set: for n = 2^m exactly
    the second half of the prefix, itself a (scrambled, shifted) net like the first half,
    so the estimate follows the error of a net (the other half buffers split the pixel
    into regions, e.g. bit 0 of van der Corput is its left or right half, and measure its
    gradient instead, which does not fall with n). Per channel, optionally over
    mean^2 + eps, summed over RGB; 0 where n < 2. One degree of freedom per channel."""
    n = sums.n
    top = np.maximum(n, 1).astype(np.int64)
    m = np.floor(np.log2(top)).astype(np.int64)
    b = np.clip(m - 1, 0, sums.n_half.shape[1] - 1)
    rows = np.arange(len(n))
    nb = sums.n_half[rows, b]
    half = np.divide(sums.s_half[rows, b], nb[:, None], out=np.zeros_like(mean),
                     where=nb[:, None] > 0)
    d2 = (mean - half) ** 2
    if p.weighting == "relmse":
        d2 = d2 / (mean ** 2 + RELMSE_EPS)
    return np.where((n >= 2) & (nb > 0) & (nb < n), d2.sum(axis=1), 0.0)


@dataclass
class NetHistory:
    """``error: net_half`` with ``net_history``: per pixel, the sum over the levels it has
    passed (counts 2^j, j >= 1) of that level's net-half error x 2^(history_rate j), and
    the number of levels. A pixel's estimate at 2^m is their mean x 2^(-history_rate m):
    every level's error extrapolated to today's count. One level's estimate is one degree
    of freedom and often exactly 0 on a binary integrand (both halves of a stratified net
    hold the same count of points inside an edge); the levels before it are not."""

    acc: np.ndarray
    cnt: np.ndarray

    @classmethod
    def empty(cls, m: int) -> NetHistory:
        return cls(np.zeros(m), np.zeros(m, np.int64))

    def record(self, sums: PixelSums, p: PixelAdaptiveParams, which: np.ndarray) -> None:
        """Record the current level of pixels ``which`` (those at a power of two >= 2)."""
        n = sums.n
        at = which & (n >= 2) & ((n & (n - 1)) == 0)
        if not at.any():
            return
        e = _net_half_error(sums, sums.mean(), p)
        m = np.log2(np.maximum(n, 1).astype(np.float64))
        self.acc[at] += e[at] * 2.0 ** (p.history_rate * m[at])
        self.cnt[at] += 1

    def error(self, sums: PixelSums, p: PixelAdaptiveParams) -> np.ndarray:
        m = np.floor(np.log2(np.maximum(sums.n, 1).astype(np.float64)))
        return np.where(self.cnt > 0, self.acc / np.maximum(self.cnt, 1)
                        * 2.0 ** (-p.history_rate * m), 0.0)

    def to_data(self) -> dict:
        return {"acc": self.acc, "cnt": self.cnt}

    @classmethod
    def from_data(cls, data: dict) -> NetHistory:
        return cls(data["acc"].copy(), data["cnt"].copy())


def _error(sums: PixelSums, hist: NetHistory | None, p: PixelAdaptiveParams) -> np.ndarray:
    return pixel_error(sums, p) if hist is None else hist.error(sums, p)


def draw_doublings(config: Config, oracle: Oracle, sums: PixelSums, extra: np.ndarray,
                   base: np.ndarray, counts: dict[str, int], log, hist: NetHistory | None
                   ) -> int:
    """:func:`draw` of ``extra`` (n (2^j - 1) each; partial doublings: any), one doubling
    at a time when ``hist`` is kept, each level recorded (the same points either way)."""
    if hist is None:
        return draw(config, oracle, sums, extra, base, counts, log)
    target = sums.n + extra
    total = 0
    while True:
        step = np.minimum(sums.n, target - sums.n)
        if step.sum() == 0:
            return total
        total += draw(config, oracle, sums, step, base, counts, log)
        hist.record(sums, config.sampler, step > 0)


@njit(cache=True)
def _half_buffer_error(n, mean, n_half, s_half, splits, relmse, eps, out):
    """Step 2 with half buffers, pixel by pixel (:func:`half_buffer_error_of`). (The same
    operations, in the same order, as the array form it replaced: 0.4-0.8 s of whole-image
    passes at 1 M pixels.)"""
    for i in range(n.shape[0]):
        out[i] = half_buffer_error_of(n[i], mean[i], n_half[i], s_half[i], splits, relmse,
                                      eps)


@njit(cache=True)
def half_buffer_error_of(n, mean, n_half, s_half, splits, relmse, eps):
    """One pixel's step 2 with half buffers: the mean over the ``splits`` half buffers of
    (mean - half mean)^2 (E = Var(I)), per channel, optionally over mean^2 + eps, summed
    over RGB; 0 where no half buffer is partial. ``n``: its samples, ``mean`` (3,),
    ``n_half`` (splits,) and ``s_half`` (splits, 3): its half buffers' counts and sums."""
    acc = np.zeros(3)
    k = 0.0
    for b in range(splits):
        nb = n_half[b]
        if nb > 0 and nb < n:
            for c in range(3):
                e = mean[c] - s_half[b, c] / nb
                acc[c] += e * e
            k += 1.0
    if k == 0.0:
        return 0.0
    total = 0.0
    for c in range(3):
        d2 = acc[c] / k
        if relmse:
            d2 = d2 / (mean[c] * mean[c] + eps)   # relMSE's weight of a pixel
        total += d2
    return total


def funding_error(error: np.ndarray, n: np.ndarray, n0: int, width: int,
                  p: PixelAdaptiveParams, size: int, halo_top: np.ndarray | None = None,
                  halo_bottom: np.ndarray | None = None) -> np.ndarray:
    """The error each pixel is funded by (step 3): its own if unconverged, else the largest
    error of an unconverged pixel in its ``size x size`` window x (n0 / n)^decay; 0 when
    nothing near is unconverged. ``halo_*``: errors of the rows just above and below
    (``None`` at the image border). Without halos, with the dilation and its default decay
    1/2, one kernel does it in place (:func:`_dilated_funding`, equal to the whole-image
    filter to the bit: 0.5 s of eight whole-image temporaries at 1 M pixels)."""
    h = len(error) // width
    level = p.threshold * float(error.reshape(h, width).mean()) if len(error) else 0.0
    if halo_top is None and halo_bottom is None and p.dilation and p.dilation_decay == 0.5 \
            and size % 2 == 1:
        out = np.empty(len(error))
        _dilated_funding(np.asarray(error, np.float64), n, n0, width, level, size, out)
        return out
    return _funding_arrays(error, n, n0, width, p, size, level, halo_top, halo_bottom)


def _funding_arrays(error: np.ndarray, n: np.ndarray, n0: int, width: int,
                    p: PixelAdaptiveParams, size: int, level: float,
                    halo_top: np.ndarray | None, halo_bottom: np.ndarray | None) -> np.ndarray:
    """:func:`funding_error` in whole-image arrays (any halo, dilation and decay)."""
    h = len(error) // width
    grid = error.reshape(h, width)
    pad = np.zeros((size // 2, width))
    top = pad if halo_top is None else np.vstack([pad[1:], halo_top[None, :]])
    bottom = pad if halo_bottom is None else np.vstack([halo_bottom[None, :], pad[1:]])
    full = np.concatenate([top, grid, bottom])
    unconverged = np.where(full > level, full, 0.0)[size // 2:size // 2 + h]
    if not p.dilation:
        return unconverged.ravel()
    near = window_max(np.where(full > level, full, 0.0), size)[size // 2:size // 2 + h]
    decay = (n0 / np.maximum(n, 1).astype(np.float64)) ** p.dilation_decay
    return np.maximum(unconverged, near * decay.reshape(h, width)).ravel()


@njit(cache=True)
def _dilated_funding(err, n, n0, width, level, size, out):
    """:func:`funding_error` without halos, with the dilation and decay 1/2, pixel by pixel:
    a pixel's own error if above ``level``, else (and at most) the largest such error in its
    ``size x size`` window x (n0 / n)^(1/2). A window's maximum is exact in any order, and
    the errors kept are >= 0, so the image border's zeros change nothing."""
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
            i = y * width + x
            own = err[i] if err[i] > level else 0.0
            decay = math.sqrt(n0 / max(n[i], 1))        # (n0 / n)^(1/2), as numpy's ** 0.5
            out[i] = max(own, near * decay)


def draw(config: Config, oracle: Oracle, sums: PixelSums, extra: np.ndarray,
         base: np.ndarray, counts: dict[str, int],
         log: sampleset.SampleLog | None = None) -> int:
    """Evaluate ``extra[i]`` more samples of window pixel ``i``: the next points of its
    sequence (kept in ``log`` too, when given). Returns the number evaluated."""
    total = int(extra.sum())
    if total == 0:
        return 0
    d = len(oracle.dimensions)
    flat = np.repeat(np.arange(sums.size), extra)
    starts = np.repeat(np.cumsum(extra) - extra, extra)
    idx = np.repeat(sums.n, extra) + (np.arange(total) - starts)
    cols = flat % sums.width
    rows = flat // sums.width + sums.y0
    w, h = config.image.width, config.image.height
    batch = config.sampler.batch_size
    for a in range(0, total, batch):
        b = min(total, a + batch)
        pts = scrambled_points(config.seed, config.sampler.purpose, w, h, cols[a:b], rows[a:b],
                               idx[a:b], d, base=base)
        sums.evaluate(config, oracle, flat[a:b], idx[a:b], pts, counts, log)
    return total


def _priority(weight: np.ndarray, n: np.ndarray, p: PixelAdaptiveParams) -> np.ndarray:
    return weight / np.maximum(n, 1) if p.priority == "per_sample" else weight


def _history(config: Config, size: int) -> NetHistory | None:
    p: PixelAdaptiveParams = config.sampler
    if p.counts == "power_of_two" and p.error == "net_half" and p.net_history:
        return NetHistory.empty(size)
    return None


def _base(config: Config, d: int) -> np.ndarray:
    """Unscrambled Sobol points enough for the most samples a pixel can get."""
    return sobol_uint32(1 << max(0, int(np.ceil(np.log2(pixel_cap(config))))), d)


class PixelAdaptiveSampler(bands.BandTasks):
    def plan(self, config: Config, oracle: Oracle) -> Plan:
        t0 = time.perf_counter()
        p: PixelAdaptiveParams = config.sampler
        w = config.image.width
        n0 = first_spp(config)
        base = _base(config, len(oracle.dimensions))
        counts = sanitize.empty_counts()
        slices = band_slices(config)
        firsts, errors, logs = [], [], []
        hists: list[NetHistory | None] = []
        for y0, y1 in slices:
            sums = PixelSums.empty(y0, y1, w, sums_splits(config))
            logs.append(sampleset.sample_log(config))
            hist = _history(config, sums.size)
            if hist is None:
                draw(config, oracle, sums, np.full(sums.size, n0, np.int64), base, counts,
                     logs[-1])
            else:       # 1, then doubling to n0: the same points, every level recorded
                draw(config, oracle, sums, np.ones(sums.size, np.int64), base, counts,
                     logs[-1])
                draw_doublings(config, oracle, sums, np.full(sums.size, n0 - 1, np.int64),
                               base, counts, logs[-1], hist)
            firsts.append(sums)
            hists.append(hist)
            errors.append(_error(sums, hist, p))

        def halo(i: int, top: bool) -> np.ndarray | None:
            j = i - 1 if top else i + 1
            if not 0 <= j < len(slices):
                return None
            return (errors[j][-w:] if top else errors[j][:w]).copy()

        weights = [funding_error(e, s.n, n0, w, p, p.first_dilation, halo(i, True),
                                 halo(i, False)).sum()
                   for i, (e, s) in enumerate(zip(errors, firsts, strict=True))]
        npix = config.image.width * config.image.height
        caps = np.array([s.size * (pixel_cap(config) - n0) for s in firsts], np.int64)
        rest = config.total_samples - n0 * npix
        if p.counts == "power_of_two":
            # whole multiples of n0 per band (doublings cost multiples of n0); the remainder
            # (0 when n0 divides spp) goes to the bands in order, under their caps
            budgets = proportional_counts(np.array(weights), rest // n0, caps // n0) * n0
            budgets += proportional_counts(np.zeros(len(caps)), rest - int(budgets.sum()),
                                           caps - budgets) if rest > budgets.sum() else 0
        else:
            budgets = proportional_counts(np.array(weights), rest, caps)
        tasks = [Task(id=i, samples=int(s.n.sum() + budgets[i]),
                      data={"sums": s.to_data(), "budget": int(budgets[i]),
                            **({} if hists[i] is None else {"hist": hists[i].to_data()}),
                            "halo_top": halo(i, True), "halo_bottom": halo(i, False),
                            **({} if logs[i] is None else
                               {sampleset.FIRST_PASS: logs[i].record(len(oracle.dimensions))})})
                 for i, s in enumerate(firsts)]
        stats = {"min_spp": n0, "first_pass_samples": n0 * npix, "rounds": p.rounds,
                 "max_spp_cap": pixel_cap(config), "first_pass_s": time.perf_counter() - t0}
        return Plan(tasks=tasks, evaluations=n0 * npix, stats=stats, sanitized=counts)

    def run_task(self, config: Config, task: Task, oracle: Oracle) -> TaskResult:
        t0 = time.perf_counter()
        p: PixelAdaptiveParams = config.sampler
        sums = PixelSums.from_data(task.data["sums"])
        base = _base(config, len(oracle.dimensions))
        n0 = first_spp(config)
        counts = sanitize.empty_counts()
        log = sampleset.task_log(config, task)      # the first pass, from the plan
        if p.counts == "power_of_two":
            evaluations, partial = self._doublings(config, task, oracle, sums, base, counts,
                                                   log)
        else:
            evaluations, partial = self._rounds(config, task, oracle, sums, base, counts,
                                                log), 0
        stats = {"max_pixel_spp": int(sums.n.max()) if sums.size else 0,
                 "adapted_pixels": int(np.count_nonzero(sums.n > n0)),
                 "partial_samples": int(partial)}
        return TaskResult(id=task.id, window=(sums.y0, sums.y1, 0, sums.width),
                          channels=sums.channels(), samples=int(sums.n.sum()),
                          evaluations=evaluations, seconds=time.perf_counter() - t0,
                          stats=stats, sanitized=counts,
                          sample_record=None if log is None else
                          log.record(len(oracle.dimensions)))

    def _rounds(self, config, task, oracle, sums, base, counts, log) -> int:
        """The default: ``rounds`` equal shares, in proportion to the funding error."""
        p: PixelAdaptiveParams = config.sampler
        cap, n0 = pixel_cap(config), first_spp(config)
        evaluations = 0
        for r, share in enumerate(proportional_counts(np.ones(p.rounds), task.data["budget"])):
            if share == 0:
                continue
            weight = funding_error(pixel_error(sums, p), sums.n, n0, sums.width, p,
                                   p.first_dilation if r == 0 else 3,
                                   task.data["halo_top"], task.data["halo_bottom"])
            extra = proportional_counts(weight, int(share), cap - sums.n)
            evaluations += draw(config, oracle, sums, extra, base, counts, log)
        return evaluations

    def _doublings(self, config, task, oracle, sums, base, counts, log) -> tuple[int, int]:
        """``counts: power_of_two``: rounds of doublings (see the module docstring); returns
        (samples evaluated, of which partial doublings)."""
        p: PixelAdaptiveParams = config.sampler
        cap, n0 = pixel_cap(config), first_spp(config)
        left = int(task.data["budget"])
        evaluations, r = 0, 0
        hist = NetHistory.from_data(task.data["hist"]) if "hist" in task.data else None

        def priority(r: int) -> np.ndarray:
            weight = funding_error(_error(sums, hist, p), sums.n, n0, sums.width, p,
                                   p.first_dilation if r == 0 else 3,
                                   task.data["halo_top"], task.data["halo_bottom"])
            return _priority(weight, sums.n, p)

        while left > 0:
            # an equal share of what is left over the rounds left (all of it after them)
            share = left if r >= p.rounds - 1 else -(-left // (p.rounds - r))
            share = -(-share // n0) * n0
            prio = priority(r)
            kw = {"rate": p.predicted_rate, "per_sample": p.priority == "per_sample"}
            # by predicted priority while the doublings fit the share; then (the end of
            # the budget) over those that do not fit, then over pixels without an error
            extra = fitting_doublings(prio, sums.n, min(share, left), left, cap, **kw)
            if extra.sum() == 0:
                break
            evaluations += draw_doublings(config, oracle, sums, extra, base, counts, log,
                                          hist)
            left -= int(extra.sum())
            r += 1
        partial = 0
        if left > 0:
            extra = partial_counts(priority(r), sums.n, left, cap)
            partial = draw(config, oracle, sums, extra, base, counts, log)
            evaluations += partial
        return evaluations, partial

    def combine_stats(self, results: list[TaskResult], plan: Plan) -> dict:
        s = dict(plan.stats)
        s["max_pixel_spp"] = max((r.stats["max_pixel_spp"] for r in results), default=0)
        s["adapted_pixels"] = int(sum(r.stats["adapted_pixels"] for r in results))
        s["partial_samples"] = int(sum(r.stats.get("partial_samples", 0) for r in results))
        return s


PLUGIN = Plugin("pixel_adaptive", PixelAdaptiveParams, lambda config: PixelAdaptiveSampler())
