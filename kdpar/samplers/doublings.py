"""Doublings of power-of-two pixel counts (``counts: power_of_two`` of ``pixel_adaptive``
and ``kdpar``): which pixels double, and how often, in one round.

A pixel at n samples (a power of two, the 2^m prefix of its scrambled Sobol sequence: a
net) may double to 2n, 4n, ... while it stays under the cap. Its j-th doubling in a round
(j = 0, 1, ...) costs n 2^j samples and is predicted at ``priority`` x 2^(-rate j), / 2^j
more with ``per_sample``; the round takes the candidates by decreasing prediction, ties by
pixel, then j. The order is built without sorting every candidate: the pixels are sorted
once by priority, candidate j of every pixel keeps that order (the prediction is the
priority times one factor per j, and rounding is monotone), and the runs are merged as
the round reads them.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def doubling_counts(priority: np.ndarray, n: np.ndarray, share: int, cap: int,
                    positive: bool = True, skip: bool = False, rate: float = 1.0,
                    per_sample: bool = True) -> np.ndarray:
    """One round: the extra samples of each pixel, n (2^j - 1) for j doublings. The
    candidate doublings (pixel i's j-th, while n 2^(j+1) <= ``cap``) are taken by
    decreasing prediction (the module docstring; ``rate`` 1 is Monte Carlo's, slower than a
    net's) while they fit in what is left of ``share``: the round stops at the first that
    does not fit, or, with ``skip``, passes over it to cheaper ones. With ``positive``,
    only pixels of priority > 0. The sum is at most ``share``."""
    prio = np.where(np.isfinite(priority), priority, 0.0)
    n = np.asarray(n, np.int64)
    step = 2.0 ** -(rate + (1.0 if per_sample else 0.0))
    extra = np.zeros(len(n), np.int64)
    _take_doublings(prio, n, max(int(cap), 1), positive, step, int(share), skip, extra)
    return extra


@njit(cache=True)
def _levels(prio, n, cap, positive):
    """Each pixel's doublings under the cap (0 without samples, or with ``positive`` and
    a priority <= 0): the largest L with n 2^L <= cap."""
    levels = np.zeros(n.shape[0], np.int64)
    for i in range(n.shape[0]):
        if n[i] > 0 and not (positive and prio[i] <= 0):
            lv = 0
            while (n[i] << (lv + 1)) <= cap:
                lv += 1
            levels[i] = lv
    return levels


@njit(cache=True)
def descending_order(x):
    """The indices of the float64 array ``x`` (no NaN) by decreasing value, ties by index:
    ``np.argsort(-x, kind="stable")`` (-0.0 equals 0.0). A least-significant-digit radix
    sort of the bits of -x, 11 bits a pass (a pass whose digit is the same everywhere is
    skipped)."""
    m = x.shape[0]
    neg = np.empty(m)
    for i in range(m):
        neg[i] = -x[i] + 0.0                # -0.0 -> 0.0
    bits = neg.view(np.uint64)
    sign = np.uint64(1) << np.uint64(63)
    keys = np.empty(m, np.uint64)
    for i in range(m):                      # unsigned order = the floats' order
        keys[i] = bits[i] ^ sign if (bits[i] & sign) == 0 else ~bits[i]
    order = np.arange(m)
    tmp = np.empty(m, np.int64)
    count = np.zeros(2049, np.int64)
    mask = np.uint64(2047)
    for shift in range(0, 64, 11):
        sh = np.uint64(shift)
        count[:] = 0
        for i in range(m):
            count[((keys[i] >> sh) & mask) + np.uint64(1)] += 1
        if m == 0 or count[((keys[0] >> sh) & mask) + np.uint64(1)] == m:
            continue
        for d in range(2048):
            count[d + 1] += count[d]
        for i in range(m):
            d = (keys[order[i]] >> sh) & mask
            tmp[count[d]] = order[i]
            count[d] += 1
        order, tmp = tmp, order
    return order


@njit(cache=True)
def _next_group(j, prio, levels, ords, factor, pos, grp, gsize, gi, head_key):
    """Run j (the pixels with more than j doublings, in the priorities' order ``ords``, at
    prediction prio x ``factor[j]``): load its next group of equal predictions from
    ``pos[j]`` on into ``grp[j]``, by pixel (rounding can make two priorities' predictions
    equal); ``gsize[j]`` 0 when the run is spent."""
    p = pos[j]
    m = ords.shape[0]
    while p < m and levels[ords[p]] <= j:
        p += 1
    gsize[j] = 0
    gi[j] = 0
    if p == m:
        pos[j] = p
        return
    k0 = prio[ords[p]] * factor[j]
    head_key[j] = k0
    while p < m:
        i = ords[p]
        if levels[i] > j:
            if prio[i] * factor[j] != k0:
                break
            g = gsize[j]            # insertion by pixel (a group is almost always one)
            while g > 0 and grp[j, g - 1] > i:
                grp[j, g] = grp[j, g - 1]
                g -= 1
            grp[j, g] = i
            gsize[j] += 1
        p += 1
    pos[j] = p


@njit(cache=True)
def _take_doublings(prio, n, cap, positive, step, share, skip, extra):
    """Take the candidate doublings in order while they fit (see :func:`doubling_counts`):
    one run per j, merged lazily, so that a round that stops early reads only the head of
    each run; ``extra`` receives n (2^j - 1) per pixel."""
    if share <= 0:
        return
    levels = _levels(prio, n, cap, positive)
    lmax = 0
    m = 0
    for i in range(levels.shape[0]):
        lmax = max(lmax, levels[i])
        m += levels[i] > 0
    if lmax == 0:
        return
    ords = np.empty(m, np.int64)
    k = 0
    for i in descending_order(prio):
        if levels[i] > 0:
            ords[k] = i
            k += 1
    factor = np.empty(lmax)
    for j in range(lmax):
        factor[j] = step ** np.float64(j)
    pos = np.zeros(lmax, np.int64)
    grp = np.empty((lmax, m), np.int64)
    gsize = np.zeros(lmax, np.int64)
    gi = np.zeros(lmax, np.int64)
    head_key = np.zeros(lmax)
    for j in range(lmax):
        _next_group(j, prio, levels, ords, factor, pos, grp, gsize, gi, head_key)
    done = np.zeros(n.shape[0], np.int64)
    left = share
    while True:
        best = -1
        for j in range(lmax):
            if gsize[j] > 0:
                if best < 0:
                    best = j
                else:
                    kb, kj = head_key[best], head_key[j]
                    if kj > kb or (kj == kb and grp[j, gi[j]] < grp[best, gi[best]]):
                        best = j
        if best < 0:
            return
        i = grp[best, gi[best]]
        gi[best] += 1
        if gi[best] == gsize[best]:
            _next_group(best, prio, levels, ords, factor, pos, grp, gsize, gi, head_key)
        if done[i] != best:
            continue                  # an earlier doubling of this pixel was passed over
        c = n[i] << best
        if c <= left:
            done[i] += 1
            extra[i] += c
            left -= c
            if left == 0:
                return
        elif not skip:
            return


def fitting_doublings(priority: np.ndarray, n: np.ndarray, share: int, rest: int, cap: int,
                      **kw) -> np.ndarray:
    """The first of these that spends anything (:func:`doubling_counts`, ``kw`` passed
    on): the doublings in order while they fit ``share``; those that fit ``rest``, passing
    over the ones that do not; the same over pixels without an error too."""
    extra = doubling_counts(priority, n, share, cap, **kw)
    if extra.sum() == 0:
        extra = doubling_counts(priority, n, rest, cap, skip=True, **kw)
    if extra.sum() == 0:
        extra = doubling_counts(priority, n, rest, cap, positive=False, skip=True, **kw)
    return extra


def partial_counts(priority: np.ndarray, n: np.ndarray, left: int, cap: int) -> np.ndarray:
    """What no doubling can spend: the highest-priority pixels under ``cap`` take the next
    points of their sequence, at most n - 1 each (less than a doubling), until ``left``
    is spent; the remainder, if any, fills the room under the cap in index order."""
    extra = np.zeros(len(n), np.int64)
    order = np.argsort(-np.where(np.isfinite(priority), priority, 0.0), kind="stable")
    for i in order:
        if left <= 0:
            break
        k = min(left, max(0, int(n[i]) - 1), cap - int(n[i]))
        extra[i] = k
        left -= k
    for i in range(len(n)):
        if left <= 0:
            break
        k = min(left, cap - int(n[i]) - int(extra[i]))
        extra[i] += k
        left -= k
    return extra
