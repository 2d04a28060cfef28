"""Numba kernels of the kdpar sampler: named tuples of arrays and scalars in, arrays out.

The tree they work on is a :class:`~.layout.TreeArrays` (invariants in :mod:`.tree`), their
parameters a :class:`~.layout.KernelParams`. Kernels (each compiled once, ``cache=True``):

* :func:`insert_points`  insert stored samples into their leaves, median-splitting leaves
  that exceed the capacity U (prepare's U_Omega random samples, a subspace's initial and
  band samples);
* :func:`split_at`       split a leaf at a given plane (the faces of a subspace box, §5.4);
* :func:`throw_darts`    one batch of §5: pop the B highest-error leaves from the heap, throw
  an (anisotropic) Poisson dart into each (eq. 2-4, §5.3), insert it, split;
* :func:`update_leaves`  write a batch's values, recompute eq. 5-8 of the touched leaves, set
  the anisotropic vectors of new leaves, push them on the heap (optional);
* :func:`fill_band`      location-only fake samples in the border band (§5.4);
* :func:`final_split`    split every inner leaf to one sample (§6);
* :func:`accumulate`     eq. 10 (optionally sheared along motion and lens, §6.2).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from kdpar.lens import concentric_disk
from kdpar.samplers.kdpar.error import alpha_f, f_dep, f_mot, f_x, ideal_value
from kdpar.samplers.kdpar.layout import LOCATION, PENDING, REAL
from kdpar.samplers.kdpar.poisson import log_poisson_radius
from kdpar.samplers.splitmix import rand as _rand

STACK = 512
NO_MEDIAN = -2      # _split_median_into found no median plane: try _split_nearest_gap
NEIGHBOURS = 4096   # samples a best-candidate dart gathers at most (else: a tree search)


@njit(cache=True)
def _greater(k1, v1, k2, v2):
    return k1 > k2 or (k1 == k2 and v1 > v2)


@njit(cache=True)
def _heap_set(t, i, key, vol, node, ver):
    t.heap_key[i] = key
    t.heap_vol[i] = vol
    t.heap_node[i] = node
    t.heap_ver[i] = ver


@njit(cache=True)
def _heap_push(t, key, vol, node, ver):
    i = t.cnt[0].heap
    t.cnt[0].heap = i + 1
    while i > 0:
        p = (i - 1) // 2
        if _greater(key, vol, t.heap_key[p], t.heap_vol[p]):
            _heap_set(t, i, t.heap_key[p], t.heap_vol[p], t.heap_node[p], t.heap_ver[p])
            i = p
        else:
            break
    _heap_set(t, i, key, vol, node, ver)


@njit(cache=True)
def _heap_pop(t):
    node = t.heap_node[0]
    ver = t.heap_ver[0]
    n = t.cnt[0].heap - 1
    t.cnt[0].heap = n
    if n > 0:
        key, vol, nd, vr = t.heap_key[n], t.heap_vol[n], t.heap_node[n], t.heap_ver[n]
        i = 0
        while True:
            c = 2 * i + 1
            if c >= n:
                break
            if c + 1 < n and _greater(t.heap_key[c + 1], t.heap_vol[c + 1], t.heap_key[c],
                                      t.heap_vol[c]):
                c += 1
            if _greater(t.heap_key[c], t.heap_vol[c], key, vol):
                _heap_set(t, i, t.heap_key[c], t.heap_vol[c], t.heap_node[c], t.heap_ver[c])
                i = c
            else:
                break
        _heap_set(t, i, key, vol, nd, vr)
    return node, ver


@njit(cache=True)
def _descend(t, x, node):
    while t.split_dim[node] >= 0:
        node = t.left[node] + (1 if x[t.split_dim[node]] >= t.split_val[node] else 0)
    return node


@njit(cache=True, inline="always")
def _holds_sample(t, node, s):
    """Whether ``lo <= x < hi`` in the box of ``node`` for stored sample ``s`` at ``x``
    (the half-open box the descent's ``x >= split_val`` goes right on)."""
    for j in range(t.pts.shape[1]):
        if not (t.lo[node, j] <= t.pts[s, j] < t.hi[node, j]):
            return False
    return True


@njit(cache=True)
def locate(t, pts, out):
    """``out[i]``: the leaf that point ``pts[i]`` falls into."""
    for i in range(pts.shape[0]):
        out[i] = _descend(t, pts[i], 0)


@njit(cache=True, inline="always")
def _do_split(t, node, dim, v):
    """Split leaf ``node`` at ``x[dim] = v``; children inherit values (geometry-only split)."""
    c = t.cnt[0].nodes
    t.cnt[0].nodes = c + 2
    for k in range(2):
        ch = c + k
        # element by element: a row slice is a view (an atomic reference count each), and
        # views or calls in the inlined split kept more of the tree tuple's increfs and
        # decrefs at every split (perf, soft_shadow 512 x 512, 16 spp: 4.2-4.7 -> 3.5 % of
        # the render in atomics called from insert_points)
        for j in range(t.lo.shape[1]):
            t.lo[ch, j] = t.lo[node, j]
            t.hi[ch, j] = t.hi[node, j]
            t.aniso[ch, j] = t.aniso[node, j]
        t.split_val[ch] = t.split_val[node]
        t.err[ch] = t.err[node]
        t.mean[ch] = t.mean[node]
        t.ideal[ch] = t.ideal[node]
        t.fx[ch] = t.fx[node]
        for j in range(t.stage_q.shape[1]):
            t.stage_q[ch, j] = 0.0
        t.split_dim[ch] = -1
        t.left[ch] = -1
        t.parent[ch] = node
        t.band[ch] = t.band[node]
        t.nsamp[ch] = 0
        t.version[ch] = 0
        t.fresh[ch] = 1
        t.depth[ch] = t.depth[node] + 1
    t.hi[c, dim] = v
    t.lo[c + 1, dim] = v
    if t.depth[node] + 1 > t.cnt[0].max_depth:
        t.cnt[0].max_depth = t.depth[node] + 1
    for q in range(t.nsamp[node]):
        s = t.slots[node, q]
        ch = c + (1 if t.pts[s, dim] >= v else 0)
        t.slots[ch, t.nsamp[ch]] = s
        t.nsamp[ch] += 1
    t.split_dim[node] = dim
    t.left[node] = c
    t.nsamp[node] = 0
    t.split_val[node] = v
    return c


@njit(cache=True, inline="always")
def _sort_along(t, node, dim, vals):
    """``vals[:nsamp]``: the coordinates ``dim`` of leaf ``node``'s samples, sorted
    (insertion sort: a leaf holds U + 1, a few dozen)."""
    for q in range(t.nsamp[node]):
        x = t.pts[t.slots[node, q], dim]
        i = q
        while i > 0 and vals[i - 1] > x:
            vals[i] = vals[i - 1]
            i -= 1
        vals[i] = x


@njit(cache=True, inline="always")
def _split_median_into(t, scale, node, vals, work):
    """:func:`_split_median` with the caller's scratch (``vals``: the width of ``slots``;
    ``work``: (5, D), row 0 the metric lengths, rows 1-4 :func:`_variation_lengths`'):
    no allocation per split where a loop splits. Returns :data:`NO_MEDIAN` where the
    median coincides along every dimension: the caller then calls
    :func:`_split_nearest_gap`. The body makes no call and no view: numba binds the tree's
    tuple to the (inlined) parameter, and fewer of those increfs and decrefs survive the
    refcount pruning in a body without them (perf, soft_shadow 512 x 512, 16 spp: the
    split's atomics 4.2-4.7 % of the render before, 3.5 % inlined without them, 3.0 % not
    inlined, within the profile's noise)."""
    d = t.lo.shape[1]
    n = t.nsamp[node]
    for j in range(d):
        work[0, j] = (t.hi[node, j] - t.lo[node, j]) * scale[j]
    if t.split_rule[0] == 1:
        _variation_lengths(t, node, work)
    for _ in range(d):
        dim = 0
        for j in range(1, d):
            if work[0, j] > work[0, dim]:
                dim = j
        if work[0, dim] < 0.0:
            break
        _sort_along(t, node, dim, vals)
        k = n // 2
        a = vals[k - 1]
        b = vals[k]
        v = 0.5 * (a + b)
        g = t.snap[dim]
        if g > 0.0:
            # the nearest grid plane (a pixel boundary) that still separates the samples
            v = math.floor(v * g + 0.5) / g
            if v <= vals[0]:
                v = math.floor(vals[0] * g + 1.0) / g
            if v > vals[n - 1]:
                v = math.floor(vals[n - 1] * g) / g
            if vals[0] < v <= vals[n - 1] and t.lo[node, dim] < v < t.hi[node, dim]:
                return _do_split(t, node, dim, v)
        elif a < v < b:
            return _do_split(t, node, dim, v)
        work[0, dim] = -1.0
    return NO_MEDIAN


@njit(cache=True)
def _split_median(t, scale, node):
    """Median split along the longest dimension in the metric ``scale``; the next longest if
    the samples coincide there. Returns the first child, or -1 if no plane separates them."""
    vals = np.empty(t.nsamp[node])
    c = _split_median_into(t, scale, node, vals, np.empty((5, t.lo.shape[1])))
    if c == NO_MEDIAN:
        c = _split_nearest_gap(t, scale, node, vals)
    return c


@njit(cache=True)
def _split_nearest_gap(t, scale, node, vals):
    """The median coincides along every dimension (duplicate coordinates): split the longest
    free (unsnapped) dimension at the gap between distinct values nearest the median, so
    that coincident samples leave the rest; -1 if the samples coincide along every free
    dimension (and share a grid cell along the snapped ones: no plane separates them)."""
    d = t.lo.shape[1]
    n = t.nsamp[node]
    lens = (t.hi[node] - t.lo[node]) * scale
    for _ in range(d):
        dim = 0
        for j in range(1, d):
            if lens[j] > lens[dim]:
                dim = j
        if lens[dim] < 0.0:
            break
        lens[dim] = -1.0
        if t.snap[dim] > 0.0:
            continue                             # _split_median tried every grid plane
        _sort_along(t, node, dim, vals)
        k = n // 2
        best = -1
        for i in range(1, n):
            if vals[i - 1] < vals[i] and (best < 0 or abs(i - k) < abs(best - k)):
                best = i
        if best < 0:
            continue
        a = vals[best - 1]
        b = vals[best]
        v = 0.5 * (a + b)
        if not a < v < b:
            v = b                                # adjacent floats: a goes left, b right
        return _do_split(t, node, dim, v)
    return -1


@njit(cache=True, inline="always")
def _variation_lengths(t, node, work):
    """Replace row 0 of ``work`` (the metric lengths) by how much luminance changes across
    the node along each dimension (the least-squares slope of its real samples x the
    node's extent), when the samples vary at all: the split then cuts across the gradient.
    Dimensions along which nothing changes keep a tiny share of their metric length, so
    ties still split the longest. Rows 1-4 of ``work`` (D wide) are scratch.

    Every dimension's sums run over the samples in one pass (each sum in slot order, as
    one pass per dimension made them: the same bits), not 2 D + 1 passes: the leaf's
    samples are gathered through ``slots``, and these loops held about 15 % of the
    samples of ``insert_points`` (perf, three_balls 256 x 256, 32 spp)."""
    d = t.lo.shape[1]
    m = 0
    fm = 0.0
    for j in range(d):
        work[1, j] = 0.0
        work[2, j] = 0.0
        work[3, j] = 0.0
        work[4, j] = 0.0
    for q in range(t.nsamp[node]):
        s = t.slots[node, q]
        if t.kind[s] == REAL:
            m += 1
            fm += t.lum[s]
            for j in range(d):
                work[1, j] += t.pts[s, j]
    if m < 3:
        return
    fm /= m
    for j in range(d):
        work[1, j] /= m
    for q in range(t.nsamp[node]):
        s = t.slots[node, q]
        if t.kind[s] == REAL:
            for j in range(d):
                dx = t.pts[s, j] - work[1, j]
                work[2, j] += dx * (t.lum[s] - fm)
                work[3, j] += dx * dx
    total = 0.0
    for j in range(d):
        if work[3, j] > 0.0:
            work[4, j] = abs(work[2, j] / work[3, j]) * (t.hi[node, j] - t.lo[node, j])
        total += work[4, j]
    if total <= 0.0:
        return
    big = 0.0
    for j in range(d):
        big = max(big, work[0, j])
    for j in range(d):
        work[0, j] = work[4, j] / total + 1e-3 * work[0, j] / big


@njit(cache=True)
def _add_sample(t, node, s, cap):
    """Append sample ``s`` to leaf ``node``; split above ``cap``; record touched leaves."""
    t.slots[node, t.nsamp[node]] = s
    t.nsamp[node] += 1
    nd = t.cnt[0].dirty
    if t.nsamp[node] > cap:
        c = _split_median(t, t.scale, node)
        if c >= 0:
            t.dirty[nd] = c
            t.dirty[nd + 1] = c + 1
            t.cnt[0].dirty = nd + 2
            return
    t.dirty[nd] = node
    t.cnt[0].dirty = nd + 1


@njit(cache=True)
def insert_points(t, cap, first, order, start, hint):
    """Insert stored samples ``first + order[start:]`` into their leaves, in that order
    (median-splitting leaves above ``cap``; the order decides the splits). ``hint[k]``,
    if ``hint`` is not empty, is a node whose box holds sample ``first + k`` (its leaf
    when it was made, :func:`._staged.stage_points`): the descent starts there, not at
    the root, and ends in the same leaf (a point's path from the root passes through
    every node whose box holds it).

    Returns the position in ``order`` reached: ``len(order)``, or earlier when a leaf whose
    samples no plane separates has filled its row of ``slots`` (the caller widens it and
    resumes there)."""
    width = t.slots.shape[1]
    hinted = hint.shape[0] > 0
    vals = np.empty(width)
    work = np.empty((5, t.lo.shape[1]))
    node = 0
    for i in range(start, order.shape[0]):
        s = first + order[i]
        if hinted:
            node = hint[order[i]]
        else:
            # from the last sample's leaf, up to the first node whose box holds this one
            while node > 0 and not _holds_sample(t, node, s):
                node = t.parent[node]
        # the sample by its index, not a row view: a view per sample is an atomic
        # increment and decrement of the points' reference count
        while t.split_dim[node] >= 0:
            node = t.left[node] + (1 if t.pts[s, t.split_dim[node]] >= t.split_val[node]
                                   else 0)
        if t.nsamp[node] >= width:
            t.cnt[0].dirty = 0
            return i
        # _add_sample written out, without its touched-leaf record (callers recompute every
        # leaf after a bulk insert): a call per sample passes the whole tree tuple by value
        # (measured 0.35 us a sample)
        t.slots[node, t.nsamp[node]] = s
        t.nsamp[node] += 1
        if t.nsamp[node] > cap:
            if _split_median_into(t, t.scale, node, vals, work) == NO_MEDIAN:
                _split_nearest_gap(t, t.scale, node, vals[:t.nsamp[node]])
    t.cnt[0].dirty = 0
    return order.shape[0]


@njit(cache=True)
def split_at(t, node, dim, v):
    """Split leaf ``node`` at the plane ``x[dim] = v`` (a subspace face)."""
    return _do_split(t, node, dim, v)


@njit(cache=True, inline="always")
def _metric_d2(t, s, cand, u, c_aniso):
    """Squared (anisotropic) metric distance from ``cand`` to sample ``s``:
    ``|e|^2 - c_aniso (e . u)^2`` with ``e`` in metric units (§5.3: closer along the
    anisotropic vector)."""
    d2 = 0.0
    proj = 0.0
    for j in range(cand.shape[0]):
        e = (t.pts[s, j] - cand[j]) * t.scale[j]
        d2 += e * e
        proj += e * u[j]
    if c_aniso > 0.0:
        d2 -= c_aniso * proj * proj
    return d2


@njit(cache=True)
def _min_dist(t, cand, r, u, c_aniso, stop, stack):
    """Smallest (anisotropic) metric distance from ``cand`` to a stored sample, searched only
    within ``r`` (``r`` if none is closer) and, once one is found, within the best so far;
    returns early below ``stop``."""
    d = t.pts.shape[1]
    scale = t.scale
    best = r
    # the stretched metric shortens distances along u by up to 1 / s = sqrt(1 - c_aniso):
    # boxes are pruned with the Euclidean radius r * s
    r2 = r * r / (1.0 - c_aniso) if c_aniso < 1.0 else math.inf
    top = 0
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        gap = 0.0
        for j in range(d):
            if cand[j] < t.lo[node, j]:
                g = (t.lo[node, j] - cand[j]) * scale[j]
                gap += g * g
            elif cand[j] > t.hi[node, j]:
                g = (cand[j] - t.hi[node, j]) * scale[j]
                gap += g * g
        if gap >= r2:
            continue
        if t.split_dim[node] >= 0:
            if top + 2 > stack.shape[0]:
                continue
            stack[top] = t.left[node]
            stack[top + 1] = t.left[node] + 1
            top += 2
            continue
        for q in range(t.nsamp[node]):
            d2 = _metric_d2(t, t.slots[node, q], cand, u, c_aniso)
            if d2 < best * best:
                best = math.sqrt(max(d2, 0.0))
                if best < stop:
                    return best
                # prune with the best distance so far, not r: nothing farther can win
                r2 = best * best / (1.0 - c_aniso) if c_aniso < 1.0 else math.inf
    return best


@njit(cache=True)
def _dart(t, p, blo, bhi, r, aniso_vec, state, cand, best, u, stack, nbr):
    """Throw one dart into the box ``blo..bhi`` with radius ``r`` (eq. 2-4). ``poisson``:
    candidates until one is at least ``r`` from every sample, the best of ``tries`` when
    all fail; ``best_candidate``: the farthest of ``tries`` candidates (:func:`_best_of`).
    Returns (passed, c_aniso, distance): ``u`` holds the unit anisotropic direction (the
    metric is ``|e|^2 - c_aniso (e . u)^2``), distance is the dart's distance to its
    nearest sample (``r`` for a passing Poisson dart: searched within ``r`` only)."""
    d = t.pts.shape[1]
    anorm = 0.0
    for j in range(d):
        anorm += aniso_vec[j] * aniso_vec[j]
    anorm = math.sqrt(anorm)
    c_aniso = 0.0
    if p.anisotropy > 0.0 and anorm > 0.0:
        s = min(1.0 + p.anisotropy * anorm, p.max_stretch)
        c_aniso = 1.0 - 1.0 / (s * s)
        for j in range(d):
            u[j] = aniso_vec[j] / anorm
    else:
        for j in range(d):
            u[j] = 0.0
    if p.best_candidate:
        return _best_of(t, p, blo, bhi, r, u, c_aniso, state, cand, best, stack, nbr)
    bestd = -1.0
    for _ in range(max(p.tries, 1)):
        _candidate(blo, bhi, state, cand)
        dm = _min_dist(t, cand, r, u, c_aniso, max(bestd, 0.0), stack)
        if dm >= r:
            return True, c_aniso, r
        t.cnt[0].rejected += 1
        if dm > bestd:
            bestd = dm
            best[:] = cand[:]
    cand[:] = best[:]
    t.cnt[0].fallback += 1
    return False, c_aniso, bestd


@njit(cache=True, inline="always")
def _candidate(blo, bhi, state, cand):
    """A uniform point of the box ``blo..bhi``."""
    for j in range(cand.shape[0]):
        x = blo[j] + _rand(state) * (bhi[j] - blo[j])
        if x >= bhi[j]:                          # rounding: stay inside [lo, hi)
            x = blo[j] + 0.5 * (bhi[j] - blo[j])
        cand[j] = x


@njit(cache=True)
def _gather(t, blo, bhi, reach2, stack, nbr):
    """The samples of the leaves within Euclidean (metric-scaled) ``sqrt(reach2)`` of the
    box ``blo..bhi``, into ``nbr``; returns their number, or -1 when they do not fit."""
    d = t.pts.shape[1]
    scale = t.scale
    m = 0
    top = 1
    stack[0] = 0
    while top > 0:
        top -= 1
        node = stack[top]
        gap = 0.0
        for j in range(d):
            if t.hi[node, j] < blo[j]:
                g = (blo[j] - t.hi[node, j]) * scale[j]
                gap += g * g
            elif t.lo[node, j] > bhi[j]:
                g = (t.lo[node, j] - bhi[j]) * scale[j]
                gap += g * g
        if gap >= reach2:
            continue
        if t.split_dim[node] >= 0:
            if top + 2 > stack.shape[0]:
                return -1
            stack[top] = t.left[node]
            stack[top + 1] = t.left[node] + 1
            top += 2
            continue
        if m + t.nsamp[node] > nbr.shape[0]:
            return -1
        for q in range(t.nsamp[node]):
            nbr[m] = t.slots[node, q]
            m += 1
    return m


@njit(cache=True)
def _nearest_of(t, nbr, m, cand, r, u, c_aniso, stop):
    """:func:`_min_dist` over the gathered samples ``nbr[:m]`` instead of the tree."""
    best = r
    for i in range(m):
        d2 = _metric_d2(t, nbr[i], cand, u, c_aniso)
        if d2 < best * best:
            best = math.sqrt(max(d2, 0.0))
            if best < stop:
                return best
    return best


@njit(cache=True)
def _best_of(t, p, blo, bhi, r, u, c_aniso, state, cand, best, stack, nbr):
    """Best-candidate dart (Mitchell 1991, as MDAS throws them): the samples within
    ``2 r`` (metric) of the box are gathered once, then ``tries`` candidates are scored
    against that small array and the farthest (distances capped at ``2 r``, the first of
    equals) is kept; no rejection loop. ``rejected`` counts candidates closer than ``r``,
    ``fallback`` darts whose best is. A neighbourhood too large for ``nbr`` is searched in
    the tree per candidate instead. (Gathering for the Poisson darts too was measured 4.5x
    slower on billiards at 128 x 128: a passing candidate often comes first, and the
    box-to-box gather prunes less than a point search.)"""
    cap = 2.0 * r
    m = _gather(t, blo, bhi, cap * cap / (1.0 - c_aniso) if c_aniso < 1.0 else math.inf,
                stack, nbr)
    bestd = -1.0
    for _ in range(max(p.tries, 1)):
        _candidate(blo, bhi, state, cand)
        # a candidate below both r and the best so far is rejected and cannot win
        stop = min(r, bestd)
        if m < 0:
            dm = _min_dist(t, cand, cap, u, c_aniso, stop, stack)
        else:
            dm = _nearest_of(t, nbr, m, cand, cap, u, c_aniso, stop)
        if dm < r:
            t.cnt[0].rejected += 1
        if dm > bestd:
            bestd = dm
            best[:] = cand[:]
    cand[:] = best[:]
    if bestd < r:
        t.cnt[0].fallback += 1
    return bestd >= r, c_aniso, bestd


@njit(cache=True)
def _log_metric_volume(t, node):
    v = 0.0
    for j in range(t.lo.shape[1]):
        v += math.log((t.hi[node, j] - t.lo[node, j]) * t.scale[j])
    return v


@njit(cache=True)
def throw_darts(t, p, nb, state, out_idx, rec):
    """One round of §5 with batch size ``nb``: returns the number of darts thrown; their
    sample indices are ``out_idx[:k]``, the touched leaves are appended to
    ``t.dirty[:t.cnt[0].dirty]``, and ``rec[k] = (fallback, r, c_aniso, distance, u...)``
    records each dart's Poisson test (:func:`_dart`). ``state`` (1,) uint64 is the random
    stream, advanced.

    Stops early, with the leaf left on the heap, when the next leaf's row of ``slots`` is
    full (samples no plane separates): the caller widens ``slots`` and calls again."""
    d = t.pts.shape[1]
    width = t.slots.shape[1]
    cand = np.empty(d)
    best = np.empty(d)
    u = np.empty(d)
    stack = np.empty(STACK, np.int64)
    nbr = np.empty(NEIGHBOURS, np.int64)
    k = 0
    while k < nb and t.cnt[0].heap > 0:
        top = t.heap_node[0]
        if t.nsamp[top] >= width and t.split_dim[top] < 0 and t.version[top] == t.heap_ver[0]:
            break
        node, ver = _heap_pop(t)
        if t.split_dim[node] >= 0 or t.version[node] != ver or t.band[node] != 0:
            continue                                     # lazy invalidation
        logvol = _log_metric_volume(t, node)
        r = math.exp(log_poisson_radius(logvol, d, float(p.capacity), p.rho))   # eq. 2-4
        ok, c_aniso, dm = _dart(t, p, t.lo[node], t.hi[node], r, t.aniso[node], state,
                                cand, best, u, stack, nbr)
        s = t.cnt[0].samples
        t.cnt[0].samples = s + 1
        t.pts[s, :] = cand[:]
        t.kind[s] = PENDING
        rec[k, 0] = 0.0 if ok else 1.0
        rec[k, 1] = r
        rec[k, 2] = c_aniso
        rec[k, 3] = dm
        rec[k, 4:] = u[:]
        out_idx[k] = s
        _add_sample(t, node, s, p.capacity)
        k += 1
    return k


@njit(cache=True)
def fill_band(t, p, boxes_lo, boxes_hi, cum_vol, n_fake, r, state):
    """§5.4: ``n_fake`` location-only samples in the band boxes (chosen by volume), each a
    Poisson dart of radius ``r`` (the subspace's expected final spacing). ``state`` (1,)
    uint64 is the random stream, advanced. Returns the number placed: fewer than
    ``n_fake`` when a dart's leaf has filled its row of ``slots`` (samples no plane
    separates; that dart is dropped): the caller widens ``slots`` and places the rest."""
    d = t.pts.shape[1]
    width = t.slots.shape[1]
    cand = np.empty(d)
    best = np.empty(d)
    u = np.empty(d)
    zero = np.zeros(d)
    stack = np.empty(STACK, np.int64)
    nbr = np.empty(NEIGHBOURS, np.int64)
    total = cum_vol[-1]
    for i in range(n_fake):
        x = _rand(state) * total
        b = 0
        while b < cum_vol.shape[0] - 1 and cum_vol[b] <= x:
            b += 1
        _dart(t, p, boxes_lo[b], boxes_hi[b], r, zero, state, cand, best, u, stack, nbr)
        node = _descend(t, cand, 0)
        if t.nsamp[node] >= width:
            t.cnt[0].dirty = 0
            return i
        s = t.cnt[0].samples
        t.cnt[0].samples = s + 1
        t.pts[s, :] = cand[:]
        t.kind[s] = LOCATION
        t.cnt[0].dirty = 0
        _add_sample(t, node, s, p.capacity)
    t.cnt[0].dirty = 0
    return n_fake


@njit(cache=True)
def _update_leaf(t, p, node):
    """eq. 5-8 of one leaf from its real samples; anisotropic vector of a new leaf (§5.3)."""
    d = t.lo.shape[1]
    nr = 0
    tot = 0.0
    ndep = 0
    dsum = 0.0
    vx = 0.0
    vy = 0.0
    vz = 0.0
    for q in range(t.nsamp[node]):
        s = t.slots[node, q]
        if t.kind[s] != REAL:
            continue
        nr += 1
        tot += t.lum[s]
        if math.isfinite(t.aux[s, 0]):
            ndep += 1
            dsum += t.aux[s, 0]
            vx += abs(t.aux[s, 1])
            vy += abs(t.aux[s, 2])
            vz += t.aux[s, 3]
    logvol = 0.0
    for j in range(d):
        logvol += math.log(t.hi[node, j] - t.lo[node, j])
    vol = math.exp(logvol)
    par = t.parent[node]
    parent_ideal = t.ideal[par] if par >= 0 else math.nan
    if nr == 0:
        t.err[node] = 0.0
        t.mean[node] = 0.0
        t.ideal[node] = parent_ideal
        t.fx[node] = 1.0
        t.fresh[node] = 0
        return 0.0, vol
    mean = tot / nr
    alpha = 1.0
    if p.blend:
        alpha = alpha_f(math.exp(logvol + p.log_pixels), p.feature_size, p.delta, p.log_mode)
    ideal = ideal_value(mean, parent_ideal, alpha)                           # eq. 6
    fx = 1.0
    if ndep > 0 and (p.use_f_dep or p.use_f_mot):
        dis = dsum / ndep
        fdn = 0.0
        fmn = 0.0
        if p.use_f_dep:
            fdn = f_dep(dis, p.focus, p.c1, p.lens_radius, p.coc_min)              # eq. 7
        if p.use_f_mot:
            t_len = t.hi[node, p.tdim] - t.lo[node, p.tdim] if p.tdim >= 0 else 0.0
            fmn = f_mot(vx / ndep, vy / ndep, vz / ndep, t_len, dis, p.focus, p.c1,
                        p.lens_radius, p.coc_min)                                   # eq. 8
        fx = f_x(fdn, fmn, p.f_strength)
    dev = 0.0
    for q in range(t.nsamp[node]):
        s = t.slots[node, q]
        if t.kind[s] == REAL:
            dev += abs(t.lum[s] - ideal) / (abs(ideal) + p.eps0)
    err = vol / nr * dev * fx                                                # eq. 5
    if t.fresh[node] != 0 and par >= 0 and p.anisotropy > 0.0:
        ep = t.err[par]
        length = min(abs(err - ep) / ep, 1.0) if ep > 0.0 else 0.0
        sign = 1.0 if err > ep else -1.0
        norm = 0.0
        for j in range(d):
            e = 0.5 * ((t.lo[node, j] + t.hi[node, j]) - (t.lo[par, j] + t.hi[par, j])) \
                * t.scale[j]
            norm += e * e
        norm = math.sqrt(norm)
        a2 = 0.0
        for j in range(d):
            e = 0.5 * ((t.lo[node, j] + t.hi[node, j]) - (t.lo[par, j] + t.hi[par, j])) \
                * t.scale[j]
            t.aniso[node, j] = t.aniso[par, j] + (sign * length * e / norm if norm > 0.0
                                                  else 0.0)
            a2 += t.aniso[node, j] * t.aniso[node, j]
        a_cap = p.max_stretch
        if a2 > a_cap * a_cap:
            f = a_cap / math.sqrt(a2)
            for j in range(d):
                t.aniso[node, j] *= f
    t.fresh[node] = 0
    t.mean[node] = mean
    t.ideal[node] = ideal
    t.err[node] = err
    t.fx[node] = fx
    return err, vol


@njit(cache=True)
def update_leaves(t, p, new_idx, new_lum, new_aux, leaves, push):
    """Store a batch's values, then recompute every leaf in ``leaves`` and, with ``push``,
    re-push it on the heap."""
    for i in range(new_idx.shape[0]):
        s = new_idx[i]
        t.lum[s] = new_lum[i]
        t.aux[s, :] = new_aux[i, :]
        t.kind[s] = REAL
    for q in range(leaves.shape[0]):
        node = leaves[q]
        if t.split_dim[node] >= 0 or t.band[node] != 0:
            continue
        err, vol = _update_leaf(t, p, node)
        t.version[node] += 1
        if push:
            _heap_push(t, err, vol, node, t.version[node])


@njit(cache=True)
def final_split(t, scale):
    """§6: split every inner leaf until it holds one sample (values copied to children),
    along the longest dimension of the metric ``scale``."""
    stack = np.empty(t.cnt[0].nodes + t.pts.shape[0] + 64, np.int64)   # >= the leaf count
    vals = np.empty(t.slots.shape[1])
    work = np.empty((5, t.lo.shape[1]))
    top = 0
    for node in range(t.cnt[0].nodes):
        if t.split_dim[node] < 0 and t.band[node] == 0 and t.nsamp[node] > 1:
            stack[top] = node
            top += 1
    while top > 0:
        top -= 1
        node = stack[top]
        c = _split_median_into(t, scale, node, vals, work)
        if c == NO_MEDIAN:
            c = _split_nearest_gap(t, scale, node, vals[:t.nsamp[node]])
        if c < 0:
            continue
        for ch in (c, c + 1):
            t.fresh[ch] = 0
            if t.nsamp[ch] > 1:
                stack[top] = ch
                top += 1


@njit(cache=True)
def accumulate(leaves, box_lo, box_hi, shear, out):
    """eq. 10: every leaf adds value x (its unit-cube volume inside each pixel column) x W H.

    ``leaves`` is a :class:`~.layout.Leaves`, ``shear`` a :class:`~.layout.Shear`, ``out``
    a :class:`~.layout.SubImage`. §6.2 (after Lehtinen et al. 2011), both optional: with
    ``shear.steps > 0`` and a time dimension, a leaf is cut into slices along t and each
    slice is moved by ``vel * (t - t_sample)`` pixels (its motion path); with
    ``shear.lens_steps > 0`` and lens dimensions ``ldim, ldim + 1``, it is cut into cells
    along (lens_u, lens_v) and each cell is moved by ``lens_k * (disk(u', v') - lens_s)``
    pixels, ``disk`` the concentric map, ``u', v'`` the cell centre, ``lens_s`` the sample's
    own disk point and ``lens_k`` the leaf's circle-of-confusion coefficients (x, y) in
    pixels. The pieces' volumes sum to the leaf's: the leaf keeps its total weight.
    """
    d = leaves.lo.shape[1]
    width = out.width
    height = out.height
    tdim = shear.tdim
    ldim = shear.ldim
    wh = float(width) * float(height)
    for q in range(leaves.lo.shape[0]):
        lo = leaves.lo[q]
        hi = leaves.hi[q]
        rest = 1.0
        for j in range(2, d):
            a = max(lo[j], box_lo[j])
            b = min(hi[j], box_hi[j])
            rest *= max(b - a, 0.0)
        ax = max(lo[0], box_lo[0])
        bx = min(hi[0], box_hi[0])
        ay = max(lo[1], box_lo[1])
        by = min(hi[1], box_hi[1])
        if rest <= 0.0 or bx <= ax or by <= ay:
            continue
        nsl = 1
        sx = 0.0
        sy = 0.0
        t0 = 0.0
        t1 = 0.0
        if shear.steps > 0 and tdim >= 0:
            t0 = max(lo[tdim], box_lo[tdim])
            t1 = min(hi[tdim], box_hi[tdim])
            sx = leaves.vel[q, 0] / width
            sy = leaves.vel[q, 1] / height
            moved = (abs(leaves.vel[q, 0]) + abs(leaves.vel[q, 1])) * (t1 - t0)
            nsl = min(shear.steps, 1 + int(2.0 * moved))
        nlu = 1
        nlv = 1
        u0 = 0.0
        u1 = 0.0
        v0 = 0.0
        v1 = 0.0
        if shear.lens_steps > 0 and ldim >= 0:
            u0 = max(lo[ldim], box_lo[ldim])
            u1 = min(hi[ldim], box_hi[ldim])
            v0 = max(lo[ldim + 1], box_lo[ldim + 1])
            v1 = min(hi[ldim + 1], box_hi[ldim + 1])
            # the concentric map moves a disk point by at most ~pi per unit of u or v
            kk = abs(leaves.lens_k[q, 0]) + abs(leaves.lens_k[q, 1])
            nlu = min(shear.lens_steps, 1 + int(2.0 * math.pi * kk * (u1 - u0)))
            nlv = min(shear.lens_steps, 1 + int(2.0 * math.pi * kk * (v1 - v0)))
        frac = rest / (nsl * nlu * nlv)
        for k in range(nsl):
            tx = 0.0
            ty = 0.0
            if shear.steps > 0 and tdim >= 0:
                tm = t0 + (k + 0.5) * (t1 - t0) / nsl
                tx = sx * (tm - leaves.t_sample[q])
                ty = sy * (tm - leaves.t_sample[q])
            for ku in range(nlu):
                for kv in range(nlv):
                    dx = tx
                    dy = ty
                    if shear.lens_steps > 0 and ldim >= 0:
                        du, dv = concentric_disk(u0 + (ku + 0.5) * (u1 - u0) / nlu,
                                                 v0 + (kv + 0.5) * (v1 - v0) / nlv)
                        dx += leaves.lens_k[q, 0] * (du - leaves.lens_s[q, 0]) / width
                        dy += leaves.lens_k[q, 1] * (dv - leaves.lens_s[q, 1]) / height
                    _add_box(ax + dx, bx + dx, ay + dy, by + dy, leaves.value[q],
                             leaves.err[q], frac, wh, out)


@njit(cache=True)
def _add_box(cx0, cx1, cy0, cy1, val, err, frac, wh, out):
    """Add one (moved) piece of a leaf, of non-image volume ``frac``, to the pixels it
    overlaps (eq. 10)."""
    width = out.width
    height = out.height
    h, w = out.weight.shape
    y0 = out.y0
    x0 = out.x0
    i0 = max(int(math.floor(cx0 * width)), x0)
    i1 = min(int(math.ceil(cx1 * width)), x0 + w)
    j0 = max(int(math.floor(cy0 * height)), y0)
    j1 = min(int(math.ceil(cy1 * height)), y0 + h)
    for jj in range(j0, j1):
        oy = min(cy1, (jj + 1) / height) - max(cy0, jj / height)
        if oy <= 0.0:
            continue
        for ii in range(i0, i1):
            ox = min(cx1, (ii + 1) / width) - max(cx0, ii / width)
            if ox <= 0.0:
                continue
            wgt = ox * oy * frac * wh
            out.weight[jj - y0, ii - x0] += wgt
            for c in range(3):
                out.rgb[jj - y0, ii - x0, c] += val[c] * wgt
            out.err[jj - y0, ii - x0] += err * ox * oy * frac   # err: per volume

