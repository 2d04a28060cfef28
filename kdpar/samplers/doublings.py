"""Doublings of power-of-two pixel counts (``counts: power_of_two`` of ``pixel_adaptive``
and ``kdpar``): which pixels double, and how often, in one round.

A pixel at n samples (a power of two, the 2^m prefix of its scrambled Sobol sequence: a
net) may double to 2n, 4n, ... while it stays under the cap. Its j-th doubling in a round
(j = 0, 1, ...) costs n 2^j samples and is predicted at ``priority`` x 2^(-rate j), / 2^j
more with ``per_sample``; the round takes the candidates by decreasing prediction, ties by
pixel, then j. The order is built without sorting every candidate: the pixels are sorted
once by priority, candidate j of every pixel keeps that order (the prediction is the
priority times one factor per j, and rounding is monotone), and the runs are merged.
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
def _candidate_runs(prio, levels, step):
    """Run j: the pixels with more than j doublings, by decreasing prediction prio 2^..j
    (``step`` ** j), ties by pixel. Returns (pixels, predictions, run starts)."""
    lmax = 0
    for i in range(levels.shape[0]):
        lmax = max(lmax, levels[i])
    start = np.zeros(lmax + 1, np.int64)
    for i in range(levels.shape[0]):
        for j in range(levels[i]):
            start[j + 1] += 1
    for j in range(lmax):
        start[j + 1] += start[j]
    factor = np.empty(lmax)
    for j in range(lmax):
        factor[j] = step ** np.float64(j)
    pix = np.empty(start[lmax], np.int64)
    key = np.empty(start[lmax])
    fill = start[:lmax].copy()
    for i in descending_order(prio):
        for j in range(levels[i]):
            pix[fill[j]] = i
            key[fill[j]] = prio[i] * factor[j]
            fill[j] += 1
    for j in range(1, lmax):      # ties the rounding of the factor makes: by pixel again
        a = start[j]
        while a < start[j + 1]:
            e = a + 1
            while e < start[j + 1] and key[e] == key[a]:
                e += 1
            if e - a > 1:
                pix[a:e] = np.sort(pix[a:e])
            a = e
    return pix, key, start


@njit(cache=True)
def _take_doublings(prio, n, cap, positive, step, share, skip, extra):
    """Merge the runs of :func:`_candidate_runs` and take the doublings in order while
    they fit (see :func:`doubling_counts`); ``extra`` receives n (2^j - 1) per pixel."""
    if share <= 0:
        return
    pix, key, start = _candidate_runs(prio, _levels(prio, n, cap, positive), step)
    runs = start.shape[0] - 1
    head = start[:runs].copy()
    done = np.zeros(n.shape[0], np.int64)
    left = share
    while True:
        best = -1
        for j in range(runs):
            if head[j] < start[j + 1]:
                if best < 0:
                    best = j
                else:
                    kb, kj = key[head[best]], key[head[j]]
                    if kj > kb or (kj == kb and pix[head[j]] < pix[head[best]]):
                        best = j
        if best < 0:
            return
        i = pix[head[best]]
        head[best] += 1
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
