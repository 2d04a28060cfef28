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
                                  ``variance``: the sample variance of the pixel mean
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

import time
from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field
from scipy.ndimage import maximum_filter

from kdpar import sampleset, sanitize
from kdpar.config import Config
from kdpar.metrics import RELMSE_EPS
from kdpar.oracle import Oracle
from kdpar.registry import Plugin
from kdpar.samplers import bands
from kdpar.samplers.allocation import SPLITS, PixelSums, band_slices, proportional_counts
from kdpar.samplers.base import Plan, Task, TaskResult
from kdpar.samplers.sobol import scrambled_points, sobol_uint32


class PixelAdaptiveParams(bands.BandParams):
    type: Literal["pixel_adaptive"] = "pixel_adaptive"
    min_spp: int | None = Field(default=None, ge=1, description="first-pass samples per pixel")
    rounds: int = Field(default=8, ge=1, le=1024, description="rounds sharing the rest")
    error: Literal["half_buffer", "variance"] = "half_buffer"
    splits: int = Field(default=SPLITS, ge=1, le=SPLITS, description="half buffers averaged")
    weighting: Literal["relmse", "mse"] = "relmse"
    threshold: float = Field(default=0.0, ge=0.0, description="x mean error: unconverged")
    dilation: bool = True
    first_dilation: Literal[3, 5] = 5
    dilation_decay: float = Field(default=0.5, ge=0.0, le=4.0)
    max_factor: float = Field(default=16.0, ge=1.0, description="cap: max_factor x spp")


def first_spp(config: Config) -> int:
    """Samples every pixel gets in the first pass."""
    p: PixelAdaptiveParams = config.sampler
    spp = config.samples.spp
    n0 = p.min_spp if p.min_spp is not None else max(2, spp // 4)
    return min(spp, n0)


def pixel_cap(config: Config) -> int:
    """The most samples one pixel may get."""
    return max(config.samples.spp, int(config.sampler.max_factor * config.samples.spp))


def pixel_error(sums: PixelSums, p: PixelAdaptiveParams) -> np.ndarray:
    """Each pixel's estimated squared error of its mean, summed over RGB (see step 2)."""
    mean = sums.mean()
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


@njit(cache=True)
def _half_buffer_error(n, mean, n_half, s_half, splits, relmse, eps, out):
    """Step 2 with half buffers, pixel by pixel: the mean over the ``splits`` half buffers
    of (mean - half mean)^2 (E = Var(I)), per channel, optionally over mean^2 + eps, summed
    over RGB; 0 where no half buffer is partial. (The same operations, in the same order,
    as the array form it replaced: 0.4-0.8 s of whole-image passes at 1 M pixels.)"""
    for i in range(n.shape[0]):
        acc = np.zeros(3)
        k = 0.0
        for b in range(splits):
            nb = n_half[i, b]
            if nb > 0 and nb < n[i]:
                for c in range(3):
                    e = mean[i, c] - s_half[i, b, c] / nb
                    acc[c] += e * e
                k += 1.0
        if k > 0.0:
            total = 0.0
            for c in range(3):
                d2 = acc[c] / k
                if relmse:
                    d2 = d2 / (mean[i, c] * mean[i, c] + eps)   # relMSE's weight of a pixel
                total += d2
            out[i] = total
        else:
            out[i] = 0.0


def funding_error(error: np.ndarray, n: np.ndarray, n0: int, width: int,
                  p: PixelAdaptiveParams, size: int, halo_top: np.ndarray | None = None,
                  halo_bottom: np.ndarray | None = None) -> np.ndarray:
    """The error each pixel is funded by (step 3): its own if unconverged, else the largest
    error of an unconverged pixel in its ``size x size`` window x (n0 / n)^decay; 0 when
    nothing near is unconverged. ``halo_*``: errors of the rows just above and below
    (``None`` at the image border)."""
    h = len(error) // width
    grid = error.reshape(h, width)
    pad = np.zeros((size // 2, width))
    top = pad if halo_top is None else np.vstack([pad[1:], halo_top[None, :]])
    bottom = pad if halo_bottom is None else np.vstack([halo_bottom[None, :], pad[1:]])
    full = np.concatenate([top, grid, bottom])
    level = p.threshold * float(grid.mean()) if grid.size else 0.0
    unconverged = np.where(full > level, full, 0.0)[size // 2:size // 2 + h]
    if not p.dilation:
        return unconverged.ravel()
    near = maximum_filter(np.where(full > level, full, 0.0), size=size, mode="constant",
                          cval=0.0)[size // 2:size // 2 + h]
    decay = (n0 / np.maximum(n, 1).astype(np.float64)) ** p.dilation_decay
    return np.maximum(unconverged, near * decay.reshape(h, width)).ravel()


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
        for y0, y1 in slices:
            sums = PixelSums.empty(y0, y1, w)
            logs.append(sampleset.sample_log(config))
            draw(config, oracle, sums, np.full(sums.size, n0, np.int64), base, counts,
                 logs[-1])
            firsts.append(sums)
            errors.append(pixel_error(sums, p))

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
        budgets = proportional_counts(np.array(weights), config.total_samples - n0 * npix,
                                      caps)
        tasks = [Task(id=i, samples=int(s.n.sum() + budgets[i]),
                      data={"sums": s.to_data(), "budget": int(budgets[i]),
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
        cap, n0 = pixel_cap(config), first_spp(config)
        counts = sanitize.empty_counts()
        evaluations = 0
        log = sampleset.task_log(config, task)      # the first pass, from the plan
        for r, share in enumerate(proportional_counts(np.ones(p.rounds), task.data["budget"])):
            if share == 0:
                continue
            weight = funding_error(pixel_error(sums, p), sums.n, n0, sums.width, p,
                                   p.first_dilation if r == 0 else 3,
                                   task.data["halo_top"], task.data["halo_bottom"])
            extra = proportional_counts(weight, int(share), cap - sums.n)
            evaluations += draw(config, oracle, sums, extra, base, counts, log)
        stats = {"max_pixel_spp": int(sums.n.max()) if sums.size else 0,
                 "adapted_pixels": int(np.count_nonzero(sums.n > n0))}
        return TaskResult(id=task.id, window=(sums.y0, sums.y1, 0, sums.width),
                          channels=sums.channels(), samples=int(sums.n.sum()),
                          evaluations=evaluations, seconds=time.perf_counter() - t0,
                          stats=stats, sanitized=counts,
                          sample_record=None if log is None else
                          log.record(len(oracle.dimensions)))

    def combine_stats(self, results: list[TaskResult], plan: Plan) -> dict:
        s = dict(plan.stats)
        s["max_pixel_spp"] = max((r.stats["max_pixel_spp"] for r in results), default=0)
        s["adapted_pixels"] = int(sum(r.stats["adapted_pixels"] for r in results))
        return s


PLUGIN = Plugin("pixel_adaptive", PixelAdaptiveParams, lambda config: PixelAdaptiveSampler())
