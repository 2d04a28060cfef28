"""§5's round loop with one jitted call a round: store the last batch, throw the next.

The darts of ``dart_mode: poisson`` / ``best_candidate`` go into the tree in rounds of B
(one oracle batch each). :func:`refine_rounds` does a round's work on both sides of the
oracle call in one call: it stores the values of the batch just evaluated (luminance,
:func:`._kernels.update_leaves`), then pops the next B highest-error leaves and throws a
dart into each (:func:`._kernels.throw_darts`), and returns so that the caller evaluates
them. That is what ``Tree.store`` / ``Tree.throw`` did, bit for bit, without their Python
(array checks and regrowth, the dart records, luminance) between the kernels.

The oracle stays a Python call (:func:`.evaluate.evaluate`, sanitising included): every
wrapper sees every batch (``oracle.cost_us``, the fault layer's batch count and progress),
and external oracles work the same way. Caching a numba function that takes the oracle's
jitted kernel as an argument does not work (numba keys the cache on the dispatcher object,
so every process compiled it again, 8-12 s, and saving the index could fail).

Statuses: ``EVAL`` (``pending`` darts in ``idx`` to evaluate), ``DONE``, and, for the
caller to act on and call again, ``GROW`` (the next round may not fit the arrays),
``WIDEN`` (a leaf whose samples no plane separates has filled its row of ``slots`` in the
middle of a round: the round resumes where it stopped), ``SEEDS`` (more round seeds: the
caller draws them in advance, as the Python loop drew one a round; a round can throw
fewer than B darts when the heap runs dry before the batch's leaves are pushed back, so
their number is not known in advance) and ``EMPTY`` (no leaf to sample).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from kdpar.samplers.kdpar._kernels import throw_darts, update_leaves
from kdpar.samplers.kdpar.error import luminance_of

EVAL, DONE, GROW, WIDEN, SEEDS, EMPTY = 0, 1, 2, 3, 4, 5
# the fields of ``acc``: darts thrown, the smallest nearest-sample distance / r
DARTS, MIN_RATIO = 0, 1


def new_acc() -> np.ndarray:
    return np.array([0.0, math.inf])


@njit(cache=True)
def _fits(t, n):
    """Whether a round of ``n`` darts fits the arrays (``Tree.throw``'s reserve)."""
    c = t.cnt[0]
    return (c.samples + n <= t.pts.shape[0] and c.nodes + 2 * n + 2 <= t.lo.shape[0]
            and c.heap + 2 * n + 2 <= t.heap_key.shape[0] and t.dirty.shape[0] >= 2 * n + 4)


@njit(cache=True)
def refine_rounds(t, p, left, nb, seeds, r, pending, evaluated, state, idx, rec, rgb, aux,
                  acc):
    """Store the ``evaluated`` darts of ``idx`` (their sanitised ``rgb`` and ``aux`` rows),
    then throw the next round of at most ``nb`` of the ``left`` samples: ``seeds[r]`` seeds
    its stream ``state`` (1,) uint64; a round interrupted by WIDEN has ``pending`` darts
    in ``idx`` / ``rec`` already (the caller passes them back with the same ``state``).
    Returns ``(status, left, r, pending)`` (see the module docstring)."""
    if evaluated > 0:
        lum = np.empty(evaluated)
        for i in range(evaluated):
            s = idx[i]
            t.rgb[s, :] = rgb[i, :]
            lum[i] = luminance_of(rgb[i, 0], rgb[i, 1], rgb[i, 2])
        touched = t.dirty[:t.cnt[0].dirty].copy()
        update_leaves(t, p, idx[:evaluated], lum, aux[:evaluated], touched, True)
        left -= evaluated
    if left <= 0:
        return DONE, left, r, 0
    n = min(nb, left)
    k = pending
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
        return WIDEN, left, r, k                  # the next leaf's row of slots is full
    if k == 0:
        return EMPTY, left, r, 0
    for i in range(k):
        t.fallback[idx[i]] = np.int8(rec[i, 0])
        acc[MIN_RATIO] = min(acc[MIN_RATIO], rec[i, 3] / rec[i, 1])
    acc[DARTS] += k
    return EVAL, left, r, k
