"""§5's round loop in one jitted call: darts, the oracle's jitted batch kernel, the store.

The darts of ``dart_mode: poisson`` / ``best_candidate`` go into the tree in rounds of B
(one oracle batch each). :func:`refine_rounds` runs every round of a subspace inside numba
when the oracle hands out its batch kernel (``jitted_evaluator``: the embedded tracer and
the closed-form functions): per round it pops the B highest-error leaves and throws a dart
into each (:func:`._kernels.throw_darts`), evaluates the batch with the kernel, sanitises
it (NaN, Inf, negative -> 0, counted, as :func:`kdpar.sanitize.sanitize_rgb`) and stores
it (:func:`._kernels.update_leaves`), exactly what the Python loop of :mod:`.refine` does
with ``Tree.throw`` / ``evaluate`` / ``Tree.store``, bit for bit.

It returns to Python only to grow the arrays (when the next round may not fit: doubling,
so O(log N) times), to widen ``slots`` in the middle of a round (a leaf whose samples no
plane separates has filled its row: the round resumes where it stopped), when the heap is
empty, when ``samples.strict`` finds a bad sample, or for more round seeds: the caller
draws them in advance, as the Python loop draws one a round (a round can throw fewer than
B darts when the heap runs dry before the batch's leaves are pushed back, so their number
is not known in advance).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from kdpar.samplers.kdpar._kernels import throw_darts, update_leaves
from kdpar.samplers.kdpar.error import luminance_of

# statuses
DONE, GROW, WIDEN, EMPTY, INSANE, SEEDS = 0, 1, 2, 3, 4, 5
# the fields of ``acc``: the running totals (evaluations, sanitised samples by kind, darts,
# the smallest nearest-sample distance / r) and the bad batch's counts (INSANE)
EVALUATIONS, NAN, INF, NEGATIVE, DARTS, MIN_RATIO, BAD_NAN, BAD_INF, BAD_NEGATIVE = range(9)
ACC = 9


def new_acc() -> np.ndarray:
    acc = np.zeros(ACC)
    acc[MIN_RATIO] = math.inf
    return acc


@njit(cache=True)
def _fits(t, n):
    """Whether a round of ``n`` darts fits the arrays (``Tree.throw``'s reserve)."""
    c = t.cnt[0]
    return (c.samples + n <= t.pts.shape[0] and c.nodes + 2 * n + 2 <= t.lo.shape[0]
            and c.heap + 2 * n + 2 <= t.heap_key.shape[0] and t.dirty.shape[0] >= 2 * n + 4)


@njit(cache=True)
def _sanitise(rgb, strict, acc):
    """:func:`kdpar.sanitize.sanitize_rgb` in place: a sample with a NaN / an Inf channel
    counts as nan / inf (both if both), one with a negative finite channel and neither as
    negative; those channels become 0 (unless ``strict``). Returns whether ``strict``
    failed (its counts in ``acc[BAD_*]``)."""
    nan = 0
    inf = 0
    neg = 0
    for i in range(rgb.shape[0]):
        is_nan = False
        is_inf = False
        is_neg = False
        for c in range(3):
            v = rgb[i, c]
            if math.isnan(v):
                is_nan = True
            elif math.isinf(v):
                is_inf = True
            elif v < 0.0:
                is_neg = True
        if is_nan:
            nan += 1
        if is_inf:
            inf += 1
        if is_neg and not is_nan and not is_inf:
            neg += 1
    if nan + inf + neg == 0:
        return False
    if strict:
        acc[BAD_NAN] = nan
        acc[BAD_INF] = inf
        acc[BAD_NEGATIVE] = neg
        return True
    acc[NAN] += nan
    acc[INF] += inf
    acc[NEGATIVE] += neg
    for i in range(rgb.shape[0]):
        for c in range(3):
            v = rgb[i, c]
            if not (math.isfinite(v) and v >= 0.0):
                rgb[i, c] = 0.0
    return False


@njit(cache=True)
def refine_rounds(t, p, left, nb, seeds, r, pending, state, idx, rec, kernel, args, want_aux,
                  strict, acc):
    """Rounds of at most ``nb`` darts until ``left`` samples are spent (see the module
    docstring). ``seeds[r]`` seeds the next round's stream ``state`` (1,) uint64; a round
    interrupted by WIDEN has ``pending`` darts in ``idx`` / ``rec`` (the caller passes them
    back with the same ``state``). ``kernel(points, *args, want_aux)`` is the oracle's batch
    kernel. Returns ``(status, left, r, pending)``."""
    d = t.pts.shape[1]
    k = pending
    while left > 0:
        n = min(nb, left)
        if k == 0:
            if not _fits(t, n):
                return GROW, left, r, 0
            if r >= seeds.shape[0]:
                return SEEDS, left, r, 0
            state[0] = seeds[r]
            r += 1
            t.cnt[0].dirty = 0
        k += throw_darts(t, p, n - k, state, idx[k:], rec[k:])
        if k < n and t.cnt[0].heap > 0:
            return WIDEN, left, r, k              # the next leaf's row of slots is full
        if k == 0:
            return EMPTY, left, r, 0
        pts = np.empty((k, d))
        for i in range(k):
            s = idx[i]
            pts[i, :] = t.pts[s, :]
            t.fallback[s] = np.int8(rec[i, 0])
            acc[MIN_RATIO] = min(acc[MIN_RATIO], rec[i, 3] / rec[i, 1])
        acc[DARTS] += k
        rgb, depth, vel = kernel(pts, *args, want_aux)
        if _sanitise(rgb, strict, acc):
            return INSANE, left, r, 0
        lum = np.empty(k)
        for i in range(k):
            t.rgb[idx[i], :] = rgb[i, :]
            lum[i] = luminance_of(rgb[i, 0], rgb[i, 1], rgb[i, 2])
        aux = np.full((k, 4), np.nan)
        if want_aux:
            for i in range(k):
                aux[i, 0] = depth[i]
                aux[i, 1] = vel[i, 0]
                aux[i, 2] = vel[i, 1]
                aux[i, 3] = vel[i, 2]
        touched = t.dirty[:t.cnt[0].dirty].copy()
        update_leaves(t, p, idx[:k], lum, aux, touched, True)
        left -= k
        acc[EVALUATIONS] += k
        k = 0
    return DONE, left, r, 0
