"""Section 5 with stratified darts (``dart_mode: sobol``): a subspace refined in stages.

The sub kd-tree is built on the subspace box from its initial samples (the prepare
stage's, which are base points) and the rest of its base layer (:mod:`.base_layer`). Then
``stages`` rounds spend the adaptive budget (its ``stage_split`` shares): at each, eq. 5-6
give every leaf its error, eq. 9's rule inside the subspace (error share, mixed with
``budget_volume_share`` of volume share) its allocation ``a_L``, and each pixel its integer
number of darts; the darts are points of the pixel's own Owen-scrambled Sobol sequence for
that stage, warped through the tree so that they follow the density ``a_L / vol(L)``
(:mod:`._staged`). The batch is evaluated in one oracle call, inserted (leaves split at
``refine_capacity``, median along the longest dimension of the metric) and the errors are
recomputed. Why not Poisson darts: measured, 75 % Poisson darts + 25 % Sobol base points
at *uniform* allocation are 2.4-4.2x Sobol's relMSE at 16 spp (64 tries; uniform random
darts 3.3-6.3x) — random darts throw away the stratification Owen-scrambled Sobol has
inside a pixel; warped Sobol points keep it.

Everything is drawn from keyed streams (base points by pixel, stage sequences by
(seed, subspace, stage, pixel)), so the result depends on (config, task) only.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from kdpar import sanitize, seeding
from kdpar.config import Config
from kdpar.dims import metric_scale
from kdpar.metrics import RELMSE_EPS
from kdpar.oracle import Oracle
from kdpar.samplers.allocation import doubling_cap, proportional_counts
from kdpar.samplers.base import Task
from kdpar.samplers.doublings import doubling_counts, fitting_doublings, partial_counts
from kdpar.samplers.kdpar import _staged as S
from kdpar.samplers.kdpar.base_layer import ids_in_pixels, points_of
from kdpar.samplers.kdpar.budgets import largest_remainder
from kdpar.samplers.kdpar.camera import camera_of
from kdpar.samplers.kdpar.evaluate import evaluate
from kdpar.samplers.kdpar.layout import REAL, PixelStats, Sequences
from kdpar.samplers.kdpar.params import KdparParams, kernel_params
from kdpar.samplers.kdpar.reconstruct import find_outliers
from kdpar.samplers.kdpar.tree import Tree
from kdpar.samplers.sobol import sobol_uint32
from kdpar.samplers.window_max import window_max

STAGED = 0x73746731          # "stg1": the purpose key of the stage sequences
BATCH = 1 << 16


@dataclass
class Staged:
    tree: Tree
    window: tuple[int, int, int, int]    # (y0, y1, x0, x1) pixels of the subspace box
    ratio: np.ndarray                    # (pixels, stages): realised / planned darts
    uniform: np.ndarray                  # (pixels, stages): the planned density if uniform
    evaluations: int
    seconds: float
    sanitized: dict[str, int] = field(default_factory=dict)
    partial: int = 0                     # counts: power_of_two: samples of partial doublings


def _pixel_span(lo: float, hi: float, n: int) -> tuple[int, int]:
    """The pixels ``[i0, i1)`` of ``n`` whose extent ``[i / n, (i + 1) / n)`` overlaps
    ``[lo, hi)`` by more than nothing, in the floating-point arithmetic the pixel volumes
    use: a box edge snapped to ``k / n`` can floor to ``k - 1`` (``203 / 400 * 400`` is
    ``202.99999999999997``), and that column's overlap is exactly 0."""
    i0, i1 = int(math.floor(lo * n)), min(n, int(math.ceil(hi * n)))
    if i0 + 1 < i1 and (i0 + 1) / n <= lo:
        i0 += 1
    if i1 - 1 > i0 and (i1 - 1) / n >= hi:
        i1 -= 1
    return i0, max(i1, i0 + 1)


def pixel_window(lo: np.ndarray, hi: np.ndarray, w: int, h: int) -> tuple[int, int, int, int]:
    """``(y0, y1, x0, x1)``: the pixels the box's (x, y) extent overlaps."""
    x0, x1 = _pixel_span(float(lo[0]), float(hi[0]), w)
    y0, y1 = _pixel_span(float(lo[1]), float(hi[1]), h)
    return y0, y1, x0, x1


def stage_budgets(total: int, stages: int) -> list[int]:
    """The adaptive budget split into ``stages`` equal shares (exact total)."""
    return [int(v) for v in largest_remainder(np.ones(max(stages, 1)), total)]


def spread_order(n: int) -> np.ndarray:
    """A permutation of ``range(n)`` in van der Corput order (bit-reversed index): any
    prefix is spread over the whole sequence."""
    from kdpar.samplers.sobol import reverse_bits

    return np.argsort(reverse_bits(np.arange(n, dtype=np.uint32)), kind="stable")


def own_base_points(task: Task, w: int, h: int, d: int, seed: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The base points inside the subspace box that the prepare stage did not evaluate, and
    their indices in their pixels' sequences."""
    b = int(task.data["base"])
    lo, hi = np.asarray(task.data["lo"]), np.asarray(task.data["hi"])
    y0, y1, x0, x1 = pixel_window(lo, hi, w, h)
    ids = ids_in_pixels(x0, x1, y0, y1, b, w)
    pts = points_of(ids, b, seed, w, h, d)
    mine = np.empty(len(ids), np.bool_)
    S.inside_box(pts, lo.astype(np.float64), hi.astype(np.float64), mine)
    prep = np.sort(np.asarray(task.data["prepare_ids"], np.int64))
    if len(prep):                              # membership by binary search (ids unique)
        at = np.minimum(np.searchsorted(prep, ids), len(prep) - 1)
        mine &= prep[at] != ids
    return pts[mine], ids[mine] % b


def base_points(task: Task, w: int, h: int, d: int, seed: int) -> np.ndarray:
    """The points of a final task's base layer, in the order of
    :func:`base_values`: the prepare stage's, then those its prelude task
    evaluated (made again, bit for bit: the prelude does not send them back)."""
    own, _ = own_base_points(task, w, h, d, seed)
    return np.concatenate([np.asarray(task.data["points"]).reshape(-1, d), own])


def base_values(data: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The values, sequence indices and aux data (None without) of a final task's base
    layer, in the order of :func:`base_points`: the prepare stage's, then its prelude
    task's (:func:`.base_pass.replan` hands both on as they came: the main process copies
    none of them)."""
    prep_seq = np.asarray(data["prepare_seq"], np.int64)
    rgb = np.concatenate([np.asarray(data["rgb"]).reshape(-1, 3), data["prelude_rgb"]])
    seq = np.concatenate([prep_seq, data["prelude_seq"]])
    aux = None
    if data.get("prelude_aux") is not None:
        aux_p = data.get("aux")
        aux = np.concatenate([aux_p if aux_p is not None else
                              np.full((len(prep_seq), 4), np.nan), data["prelude_aux"]])
    return rgb, seq, aux


HALF_BUFFERS = 6      # Cycles' half buffer and 5 more (bits 0-5 of the sequence index)
HALO = 2              # pixels of first-pass errors around a subspace's window
FIRST_DILATION = 5    # the first stage's dilation window (later ones: 3 x 3)


def dilated(err: np.ndarray, n: np.ndarray, n0: int, size: int,
            halo: np.ndarray | None = None, decay: float = 0.5) -> np.ndarray:
    """Cycles' dilation of unconverged pixels, as ``pixel_adaptive`` funds them: a pixel
    gets the larger of its own error and the largest error in its ``size x size``
    neighbourhood x (n0 / n)^decay (a pixel funded only through a neighbour is less likely
    to hold a feature the more of its samples agree). ``halo`` holds the first-pass errors
    of a ring of :data:`HALO` pixels around the window (the image's neighbours of the
    subspace), so that the dilation sees across the subspace's edges."""
    h, w = err.shape
    full = np.zeros((h + 2 * HALO, w + 2 * HALO)) if halo is None else np.array(halo, float)
    full[HALO:HALO + h, HALO:HALO + w] = err
    near = window_max(full, size)[HALO:HALO + h, HALO:HALO + w]
    return np.maximum(err, near * (n0 / np.maximum(n, 1).astype(np.float64)) ** decay)


def warp_mix(p: KdparParams, spp: int, d: int) -> float:
    """The uniform share of a pixel's darts: ``1 - warp x min(1, 4 / spp)``, and 1 (no
    warping) in a 2-D space. Warping darts towards a pixel's high-variance leaves pays where
    the pixel's column has non-image dimensions to adapt in and spp is low (measured,
    64 x 64, 4 seeds, relMSE / pixel_adaptive at warp 0 -> 0.25: soft_shadow 1.00 -> 0.84
    at 4 spp, moving_edge 1.00 -> 0.89 at 16 spp), and costs in the image plane alone
    (spike at 4 spp: 1.03 -> 1.39) and at high spp, where Owen-scrambled Sobol's
    stratification over the whole pixel matters more."""
    if d <= 2:
        return 1.0
    return 1.0 - p.warp * min(1.0, 4.0 / max(spp, 1))


def sequences(lo: np.ndarray, hi: np.ndarray, window: tuple[int, int, int, int], w: int,
              h: int, d: int, base: int, seed: int, task_id: int) -> Sequences:
    """The dart sequences of the window's pixels (see :func:`._staged.stage_points`)."""
    y0, y1, x0, x1 = window
    cols = np.arange(x0, x1)
    rows = np.arange(y0, y1)
    full_x = (cols / w >= lo[0]) & ((cols + 1) / w <= hi[0])
    full_y = (rows / h >= lo[1]) & ((rows + 1) / h <= hi[1])
    whole = bool(np.all(lo[2:] <= 0.0) and np.all(hi[2:] >= 1.0))
    owned = (full_y[:, None] & full_x[None, :]).ravel() & whole
    base_keys = np.array([seeding.key32(seed, seeding.RENDER, j) for j in range(d)], np.uint32)
    own_keys = np.array([seeding.key32(seed, STAGED, task_id, j) for j in range(d)], np.uint32)
    return Sequences(owned, np.zeros(len(owned), np.int64), int(base), base_keys, own_keys)


class _StatsView:
    """:class:`PixelStats` as the ``pixel_adaptive`` net-half helpers read a
    :class:`~kdpar.samplers.allocation.PixelSums` (n, n_half, s_half, mean())."""

    def __init__(self, stats: PixelStats):
        self.n, self.n_half, self.s_half, self._s = stats.n, stats.nh, stats.sh, stats.s

    def mean(self) -> np.ndarray:
        return np.divide(self._s, self.n[:, None], out=np.zeros_like(self._s),
                         where=self.n[:, None] > 0)


def _net_params():
    from kdpar.samplers.pixel_adaptive import PixelAdaptiveParams

    return PixelAdaptiveParams(type="pixel_adaptive", counts="power_of_two",
                               error="net_half")


def _add_in_octaves(stats: PixelStats, pts: np.ndarray, rgb: np.ndarray, seq: np.ndarray,
                    win: tuple, hist, pa) -> None:
    """``counts: power_of_two``: add samples to the pixel stats octave by octave, each
    pixel's net-half error recorded at every power of two it passes (the same sums as one
    :func:`._staged.add_pixel_stats`, in another order; :func:`._staged.add_in_octaves`)."""
    S.add_in_octaves(stats, pts, rgb, np.asarray(seq, np.int64), win,
                     pa.weighting == "relmse", RELMSE_EPS, float(pa.history_rate),
                     hist.acc, hist.cnt)


def _pow2_stage_counts(prio: np.ndarray, n: np.ndarray, left: int, s: int, stages: int,
                       b: int, cap: int, power: float = 1.0) -> tuple[np.ndarray, int]:
    """``counts: power_of_two``: a stage's darts per pixel, doublings (``pixel_adaptive``'s
    :func:`~kdpar.samplers.doublings.doubling_counts`) for an equal share of what is
    left over the stages left; the last stage spends all of it: doublings in order, then
    those that fit, then pixels without an error, then partial doublings. ``prio`` is
    error^power / n; a pixel's j-th doubling is predicted at 2^-(1 + power) j of it (an
    error e falls to e / 2^j at n 2^j samples, and e^power with it; ``funding_power``).
    That 1 / n is Monte Carlo's rate, the prediction's since before the option; the
    net-half error itself is extrapolated between levels at 4^-level
    (``history_rate``). Returns (darts, of which partial)."""
    last = s == stages - 1
    share = left if last else -(-left // (stages - s))
    share = min(left, -(-share // max(b, 1)) * max(b, 1))
    extra = fitting_doublings(prio, n, share, share, cap, rate=power)
    partial = 0
    if last:
        for positive in (True, False):
            rem = left - int(extra.sum())
            if rem <= 0:
                break
            n2 = n + extra
            extra = extra + doubling_counts(prio * (n / np.maximum(n2, 1)) ** (1.0 + power),
                                            n2, rem, cap, positive=positive, skip=True,
                                            rate=power)
        rem = left - int(extra.sum())
        if rem > 0:
            more = partial_counts(prio, n + extra, rem, cap)
            partial = int(more.sum())
            extra = extra + more
    return extra, partial


def refine_staged(config: Config, task: Task, oracle: Oracle) -> Staged:
    """Run the stratified section 5 on one subspace (see the module docstring)."""
    t0 = time.perf_counter()
    p: KdparParams = config.sampler
    dims = tuple(oracle.dimensions)
    d = len(dims)
    w, h = config.image.width, config.image.height
    data = task.data
    want_aux = p.wants_aux and oracle.provides_aux
    tdim = dims.index("t") if "t" in dims else -1
    prm = kernel_params(p, p.refine_capacity, w, h, camera_of(oracle), tdim, want_aux,
                        config.samples.spp)
    scale = metric_scale(dims, w, h, p.nonimage_extent)
    lo, hi = np.asarray(data["lo"]), np.asarray(data["hi"])
    final = int(data["final"])
    # a split leaves each child at least U / 2 samples: 4 final / U nodes are enough
    # (add_samples grows the arrays otherwise)
    tree = Tree(lo, hi, p.refine_capacity, scale, prm, n_samples=final + 64,
                n_nodes=4 * final // max(p.refine_capacity, 1) + 64, stages=p.stages)
    tree.a.ideal[0] = float(data["ideal"])            # the global leaf's ideal value (eq. 6)
    tree.a.split_rule[0] = 1 if p.split_rule == "variation" else 0
    counts = sanitize.empty_counts()
    evaluations = 0
    if "prelude_rgb" in data:                 # the base pass evaluated the base layer
        # in 2-D inserted in van der Corput order, not pixel by pixel (stored pixel by
        # pixel, as the sums over a pixel's samples run): a leaf splits at the median of
        # samples spread over it, so the tree stays about log2(N / U) deep (row-major
        # inserts made chains: depth 202 for 260 k samples, 0.38 us per insert; refine
        # 0.96 -> 0.71 us a sample at 512 x 512, 16 spp). Not above 2-D: there the
        # balanced tree splits the non-image dimensions early, every pixel column meets
        # more nodes, and the darts' warp costs more than the inserts save (soft_shadow
        # 512 x 512: refine 0.98 -> 1.24 us a sample, in process, same run)
        base = base_points(task, w, h, d, config.seed)
        rgb, seq, aux = base_values(data)
        idx = tree.add_samples(base, REAL, rgb, aux,
                               order=spread_order(len(base)) if d == 2 else None)
        tree.a.seq[idx] = seq
        own, own_seq = np.zeros((0, d)), np.zeros(0, np.int64)
    else:                                     # the prepare samples; the task does the rest
        idx = tree.add_samples(np.asarray(data["points"]), REAL, np.asarray(data["rgb"]),
                               data.get("aux"))
        tree.a.seq[idx] = np.asarray(data["prepare_seq"])
        own, own_seq = own_base_points(task, w, h, d, config.seed)
    for k in range(0, len(own), BATCH):
        pts = own[k:k + BATCH]
        rgb, aux = evaluate(oracle, pts, want_aux, config.samples.strict, counts)
        idx = tree.add_samples(pts, REAL, rgb, aux)
        tree.a.seq[idx] = own_seq[k:k + BATCH]
        evaluations += len(pts)
    y0, y1, x0, x1 = window = pixel_window(lo, hi, w, h)
    win = (x0, y0, x1 - x0, y1 - y0, w, h)
    npx = (x1 - x0) * (y1 - y0)
    pow2 = p.counts == "power_of_two"
    cap_total = int(p.max_factor * config.samples.spp)
    k_half = max(HALF_BUFFERS, cap_total.bit_length()) if pow2 else HALF_BUFFERS
    stats = PixelStats(np.zeros(npx, np.int64), np.zeros((npx, 3)),
                       np.zeros((npx, k_half), np.int64),
                       np.zeros((npx, k_half, 3)))
    n_base = tree.n_samples
    partial_total = 0
    if pow2:
        from kdpar.samplers.pixel_adaptive import NetHistory

        pa = _net_params()
        hist = NetHistory.empty(npx)
        b0 = max(int(data["base"]), 1)
        cap_total = doubling_cap(cap_total, b0, config.samples.spp)
        _add_in_octaves(stats, tree.a.pts[:n_base], tree.a.rgb[:n_base],
                        tree.a.seq[:n_base], win, hist, pa)
        left = sum(stage_budgets(int(data["budget"]), p.stages))   # = the budget
    else:
        S.add_pixel_stats(stats, tree.a.pts[:n_base], tree.a.rgb[:n_base],
                          tree.a.seq[:n_base], win)
    err = np.zeros(npx)
    ratio = np.zeros((npx, p.stages))
    uniform = np.zeros((npx, p.stages))
    cols = np.arange(x0, x1)
    rows = np.arange(y0, y1)
    px_vol = (np.minimum((rows[:, None] + 1) / h, hi[1]) - np.maximum(rows[:, None] / h, lo[1])) \
        * (np.minimum((cols[None, :] + 1) / w, hi[0]) - np.maximum(cols[None, :] / w, lo[0]))
    px_vol = px_vol.ravel() * float(np.prod(hi[2:] - lo[2:]))
    alloc = np.zeros(npx)
    seq = sequences(lo, hi, window, w, h, d, int(data["base"]), config.seed, task.id)
    mix = warp_mix(p, config.samples.spp, d)
    for s, budget in enumerate(stage_budgets(int(data["budget"]), p.stages)):
        if budget <= 0 and not pow2:
            continue
        if pow2 and left <= 0:
            break
        leaves = tree.leaves()
        # inside a pixel, darts follow the leaves' spread (Neyman: density ~ sigma)
        sig2 = np.zeros(tree.n_nodes)
        S.node_variance(tree.a, p.variance_prior, sig2)
        q = np.zeros(tree.n_nodes)
        q[leaves] = np.sqrt(sig2[leaves])
        q[leaves] += 1e-3 * q[leaves].max() + 1e-12
        rest = np.empty(tree.n_nodes)
        S.leaf_extents(tree.a, rest)
        S.pixel_allocation(tree.a, q, rest, win, alloc)
        # across pixels, by each pixel's funding error (the base pass's at the first stage):
        # Cycles' half-buffer estimate (unweighted: the warped share is small), dilated
        n_now = stats.n
        if pow2:        # the net-half error of every level passed (pixel_adaptive's option)
            err = hist.error(_StatsView(stats), pa)
        else:
            S.pixel_errors(stats, RELMSE_EPS, err)
        if s == 0:
            first_err = max(float(err.mean()), 1e-300)
        if s == 0 and "funding" in data and not pow2:
            fund = np.asarray(data["funding"]).ravel()
        else:
            # the ring around the window holds the neighbours' first-pass errors; they have
            # been sampled meanwhile too: scale them as this subspace's own errors fell
            halo = data.get("halo")
            if halo is not None:
                halo = np.asarray(halo) * min(1.0, float(err.mean()) / first_err)
            fund = dilated(err.reshape(y1 - y0, x1 - x0), n_now.reshape(y1 - y0, x1 - x0),
                           max(int(data["base"]), 1), FIRST_DILATION if s == 0 else 3,
                           halo).ravel()
        if pow2:        # ranked by error^power per sample (power 1: relMSE's own order)
            n_pix, part = _pow2_stage_counts(fund ** p.funding_power / np.maximum(n_now, 1),
                                             n_now.copy(), left, s, p.stages,
                                             int(data["base"]), cap_total, p.funding_power)
            budget = int(n_pix.sum())
            left -= budget
            partial_total += part
            if budget == 0:
                continue
        else:
            cap = np.maximum(int(p.max_factor * config.samples.spp) - n_now, 0)
            n_pix = proportional_counts(fund, budget, cap) if cap.sum() >= budget \
                else proportional_counts(fund, budget)
        # a pixel's darts follow (1 - mix) q_L + mix a_P / vol (both integrate to a_P over
        # the pixel): the stage's realised density there is n_P / a_P times that
        ratio[:, s] = np.divide(n_pix, alloc, out=np.zeros(npx), where=alloc > 0)
        uniform[:, s] = alloc / px_vol
        top = int((seq.used + n_pix + np.where(seq.owned, seq.base, 0)).max())
        table = sobol_uint32(1 << max(0, math.ceil(math.log2(max(top, 1)))), d)
        pts = np.empty((budget, d))
        pix = np.empty(budget, np.int64)
        pseq = np.empty(budget, np.int64)
        leaf = np.empty(budget, np.int64)
        m = S.stage_points(tree.a, q, rest, n_pix, win, lo, hi, table, seq, mix,
                           uniform[:, s].copy(), pts, pix, pseq, leaf)
        assert m == budget
        tree.a.stage_q[leaves, s] = q[leaves]
        for k in range(0, budget, BATCH):
            rgb, aux = evaluate(oracle, pts[k:k + BATCH], want_aux, config.samples.strict,
                                counts)
            idx = tree.add_samples(pts[k:k + BATCH], REAL, rgb, aux, hint=leaf[k:k + BATCH])
            tree.a.seq[idx] = pseq[k:k + BATCH]
            if pow2:
                _add_in_octaves(stats, pts[k:k + BATCH], rgb, pseq[k:k + BATCH], win, hist, pa)
            else:
                S.add_pixel_stats(stats, pts[k:k + BATCH], rgb, pseq[k:k + BATCH], win)
        evaluations += budget
    tree.refresh(push=False)            # eq. 5 of the final leaves, for the error AOV
    return Staged(tree, window, ratio, uniform, evaluations, time.perf_counter() - t0, counts,
                  partial_total)


def window_pixels(pts: np.ndarray, w: int, h: int, window: tuple[int, int, int, int]
                  ) -> np.ndarray:
    """Flat (row-major) index of each point's pixel inside ``window`` = (y0, y1, x0, x1)."""
    y0, y1, x0, x1 = window
    out = np.empty(len(pts), np.int64)
    S.window_pixels(pts, (x0, y0, x1 - x0, y1 - y0, w, h), out)
    return out


def reconstruct_staged(config: Config, ref: Staged, base: int
                       ) -> tuple[tuple[int, int, int, int], dict[str, np.ndarray], dict]:
    """Each pixel is the balance-heuristic mean of its own samples: a sample's weight is
    1 / (the density that produced it, summed over the base layer and every stage), so no
    value leaves its pixel, and with no darts a pixel is the plain mean of its Sobol points
    (exactly the ``sobol`` sampler's estimate)."""
    w, h = config.image.width, config.image.height
    tree = ref.tree
    a = tree.a
    y0, y1, x0, x1 = ref.window
    n = tree.n_samples
    leaf_of = tree.leaf_of_samples()
    real = np.nonzero(a.kind[:n] == REAL)[0]
    if len(real) == n:          # no fake samples (the usual case): views, not copies
        pts, value, leaf_real, lum = a.pts[:n], a.rgb[:n], leaf_of, a.lum[:n]
    else:
        pts, value, leaf_real, lum = a.pts[real], a.rgb[real], leaf_of[real], a.lum[real]
    flat = window_pixels(pts, w, h, ref.window)
    rho = np.empty(len(real))
    S.sample_density(a, a.stage_q, ref.ratio, ref.uniform,
                     warp_mix(config.sampler, config.samples.spp, tree.d),
                     leaf_real, flat, float(base) * w * h, rho)
    wgt = float(w) * float(h) / rho
    npx = (y1 - y0) * (x1 - x0)
    shape = (y1 - y0, x1 - x0)
    removed = 0
    if config.sampler.noise_removal:            # §6.1 on the samples, in the metric
        p = config.sampler
        out, nb = find_outliers(pts * tree.scale, lum, p.outlier_k, p.outlier_tau,
                                p.outlier_floor, p.eps0, tree, real)
        removed = int(out.sum())
        if removed:
            orig = value
            value = value.copy()
            for q in np.nonzero(out)[0]:        # an outlier takes its neighbours' mean
                keep = nb[q][~out[nb[q]]]
                value[q] = orig[keep if len(keep) else nb[q]].mean(axis=0)
    rgb = np.zeros((npx, 3))
    weight = np.zeros(npx)
    spp = np.zeros(npx)
    error = np.zeros(npx)
    depth = np.zeros(npx)
    depth_n = np.zeros(npx)
    S.pixel_sums(a, real, leaf_of, flat, value, wgt, float(w * h), rgb, weight, spp, error,
                 depth, depth_n)
    channels = {"rgb": rgb.reshape(shape + (3,)), "weight": weight.reshape(shape),
                "spp": spp.reshape(shape), "error": error.reshape(shape)}
    if depth_n.any():
        channels["depth"] = depth.reshape(shape)
        channels["depth_weight"] = depth_n.reshape(shape)
    stats = {"leaves": int(len(tree.leaves())), "outliers_removed": removed,
             "max_depth": tree.count("max_depth"),
             "outlier_samples": real[out] if removed else real[:0]}   # for record.py
    return ref.window, channels, stats
