"""Numba kernels of the MDAS baseline: arrays and scalars in, arrays out.

The tree layout is described in :mod:`kdpar.samplers.mdas.tree`. Kernels:

* :func:`insert_samples`  insert evaluated samples into their leaves, median-splitting a leaf
  that exceeds the capacity along its longest dimension; the changed leaves are recorded;
* :func:`update_leaves`   recompute the contrast error of the recorded leaves and push them on
  the heap;
* :func:`throw_darts`     pop the B highest-error leaves and throw one best-candidate dart
  near each;
* :func:`rebuild_heap`    push every leaf again (when the heap's stale entries fill it);
* :func:`final_leaves`    split every leaf to one sample per leaf (geometry only);
* :func:`knn_gradients`   each sample's k nearest neighbours and its least-squares luminance
  gradient;
* :func:`accumulate`      integrate the one-sample leaves over the pixels, valued by their own
  sample (``mdas_iso``) or by the structure-tensor nearest sample (``mdas``).

The random generator is splitmix64 on a state seeded from the keyed Philox stream, and the
heap a binary max-heap with lazy invalidation; both are small generic helpers that also
exist, in another layout, in :mod:`kdpar.samplers.kdpar._kernels` (candidates for one shared
module once the kdpar kernels are rewritten).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from kdpar.samplers._nearest import insert_nearest
from kdpar.samplers.splitmix import rand as _rand

# counters (cnt)
C_NODES, C_SAMPLES, C_HEAP, C_DIRTY, C_MAXDEPTH, C_DROPPED = 0, 1, 2, 3, 4, 5
NC = 6
STACK = 256
LUM = (0.2126, 0.7152, 0.0722)  # Rec. 709


@njit(cache=True)
def _gauss(state):
    u1 = max(_rand(state), 1e-300)
    u2 = _rand(state)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


# -- heap ---------------------------------------------------------------------------------

@njit(cache=True)
def _heap_push(hkey, hnode, hver, cnt, key, node, ver):
    i = cnt[C_HEAP]
    cnt[C_HEAP] = i + 1
    while i > 0:
        p = (i - 1) // 2
        if key > hkey[p] or (key == hkey[p] and node < hnode[p]):
            hkey[i] = hkey[p]
            hnode[i] = hnode[p]
            hver[i] = hver[p]
            i = p
        else:
            break
    hkey[i] = key
    hnode[i] = node
    hver[i] = ver


@njit(cache=True)
def _heap_pop(hkey, hnode, hver, cnt):
    node, ver = hnode[0], hver[0]
    n = cnt[C_HEAP] - 1
    cnt[C_HEAP] = n
    if n > 0:
        key, nd, vr = hkey[n], hnode[n], hver[n]
        i = 0
        while True:
            c = 2 * i + 1
            if c >= n:
                break
            if c + 1 < n and (hkey[c + 1] > hkey[c] or
                              (hkey[c + 1] == hkey[c] and hnode[c + 1] < hnode[c])):
                c += 1
            if hkey[c] > key or (hkey[c] == key and hnode[c] < nd):
                hkey[i] = hkey[c]
                hnode[i] = hnode[c]
                hver[i] = hver[c]
                i = c
            else:
                break
        hkey[i] = key
        hnode[i] = nd
        hver[i] = vr
    return node, ver


# -- tree ---------------------------------------------------------------------------------

@njit(cache=True)
def _leaf_of(split, sval, left, p):
    node = 0
    while split[node] >= 0:
        node = left[node] + (1 if p[split[node]] >= sval[node] else 0)
    return node


@njit(cache=True)
def _mark(dirty, flag, cnt, node):
    if flag[node] == 0:
        flag[node] = 1
        dirty[cnt[C_DIRTY]] = node
        cnt[C_DIRTY] += 1


@njit(cache=True)
def _longest(lo, hi, scale, node, skip):
    """The dimension of the node's longest side in the metric (``skip``: a bitmask of
    dimensions already found degenerate)."""
    best, dim = -1.0, 0
    for k in range(lo.shape[1]):
        if (skip >> k) & 1:
            continue
        ext = (hi[node, k] - lo[node, k]) * scale[k]
        if ext > best:
            best, dim = ext, k
    return dim


@njit(cache=True)
def _split(lo, hi, split, sval, left, nsamp, slots, depth, pts, cnt, scale, node):
    """Median split of an over-full leaf along its longest metric dimension. Returns False
    when its samples coincide in every dimension (it then stays over-full)."""
    n = nsamp[node]
    skip = 0
    while True:
        dim = _longest(lo, hi, scale, node, skip)
        # insertion sort of the slots along dim (n is small)
        for i in range(1, n):
            s = slots[node, i]
            v = pts[s, dim]
            j = i - 1
            while j >= 0 and pts[slots[node, j], dim] > v:
                slots[node, j + 1] = slots[node, j]
                j -= 1
            slots[node, j + 1] = s
        m = n // 2
        a, b = pts[slots[node, m - 1], dim], pts[slots[node, m], dim]
        if b > a:
            break
        skip |= 1 << dim
        if skip == (1 << lo.shape[1]) - 1:
            return False
    v = 0.5 * (a + b)
    if not (v > a):
        v = b
    c = cnt[C_NODES]
    cnt[C_NODES] = c + 2
    for k in range(lo.shape[1]):
        lo[c, k] = lo[node, k]
        hi[c, k] = hi[node, k]
        lo[c + 1, k] = lo[node, k]
        hi[c + 1, k] = hi[node, k]
    hi[c, dim] = v
    lo[c + 1, dim] = v
    nl, nr = 0, 0
    for i in range(n):
        s = slots[node, i]
        if pts[s, dim] >= v:
            slots[c + 1, nr] = s
            nr += 1
        else:
            slots[c, nl] = s
            nl += 1
    nsamp[c], nsamp[c + 1] = nl, nr
    for ch in (c, c + 1):
        split[ch] = -1
        depth[ch] = depth[node] + 1
    if depth[c] > cnt[C_MAXDEPTH]:
        cnt[C_MAXDEPTH] = depth[c]
    split[node] = dim
    sval[node] = v
    left[node] = c
    nsamp[node] = 0
    return True


@njit(cache=True)
def insert_samples(lo, hi, split, sval, left, nsamp, slots, depth, ver, pts, cnt, scale, cap,
                   first, count, dirty, flag):
    """Insert samples ``first .. first + count`` and record the leaves that changed."""
    for s in range(first, first + count):
        node = _leaf_of(split, sval, left, pts[s])
        if nsamp[node] >= slots.shape[1]:
            cnt[C_DROPPED] += 1  # a full leaf of coincident samples (never seen)
            continue
        slots[node, nsamp[node]] = s
        nsamp[node] += 1
        ver[node] += 1
        _mark(dirty, flag, cnt, node)
        # split until no leaf on the sample's path is over-full
        while nsamp[node] > cap:
            if not _split(lo, hi, split, sval, left, nsamp, slots, depth, pts, cnt, scale,
                          node):
                break
            c = left[node]
            ver[c] += 1
            ver[c + 1] += 1
            _mark(dirty, flag, cnt, c)
            _mark(dirty, flag, cnt, c + 1)
            node = c if nsamp[c] > cap else c + 1
    cnt[C_SAMPLES] = first + count


@njit(cache=True)
def _leaf_error(lo, hi, nsamp, slots, rgb, node, eps):
    """Contrast error: the mean over the leaf's samples of the relative deviation of each
    sample from the leave-one-out mean of the others, summed over RGB, plus ``eps``, times
    the leaf's volume."""
    n = nsamp[node]
    vol = 1.0
    for k in range(lo.shape[1]):
        vol *= hi[node, k] - lo[node, k]
    if n < 2:
        return (1.0 + eps) * vol  # nothing known yet: as contrasty as an edge
    e = 0.0
    for c in range(3):
        tot = 0.0
        for i in range(n):
            tot += abs(rgb[slots[node, i], c])
        mean = tot / n
        for i in range(n):
            f = rgb[slots[node, i], c]
            loo = (tot - abs(f)) / (n - 1)  # leave-one-out mean
            e += abs(loo - f) / (mean + 1e-10)
    return (e / n + eps) * vol


@njit(cache=True)
def update_leaves(lo, hi, split, nsamp, slots, ver, err, rgb, cnt, hkey, hnode, hver, eps,
                  dirty, flag, extra, n_extra):
    """Recompute the error of the recorded leaves (and of ``extra[:n_extra]``, the popped
    leaves) and push the leaves on the heap; clears the record."""
    for i in range(cnt[C_DIRTY] + n_extra):
        node = dirty[i] if i < cnt[C_DIRTY] else extra[i - cnt[C_DIRTY]]
        flag[node] = 0
        if split[node] >= 0:
            continue
        if i >= cnt[C_DIRTY]:
            ver[node] += 1  # a popped leaf: its old entry is gone, push it again
        err[node] = _leaf_error(lo, hi, nsamp, slots, rgb, node, eps)
        _heap_push(hkey, hnode, hver, cnt, err[node], node, ver[node])
    cnt[C_DIRTY] = 0


@njit(cache=True)
def rebuild_heap(split, ver, err, cnt, hkey, hnode, hver):
    """Drop every entry and push each leaf once (lazy invalidation leaves stale entries)."""
    cnt[C_HEAP] = 0
    for node in range(cnt[C_NODES]):
        if split[node] < 0:
            _heap_push(hkey, hnode, hver, cnt, err[node], node, ver[node])


@njit(cache=True)
def _nearest(split, sval, left, nsamp, slots, pts, scale, q, stop, n_real, stack, bound, offs):
    """Squared metric distance from ``q`` to its nearest sample (indices < ``n_real``);
    returns early with a value < ``stop`` as soon as one sample is closer than ``stop``.

    Depth-first, the near child first; a stack entry carries the offsets of ``q`` from its
    cell along every axis, so its bound is the squared distance to the cell itself."""
    d = pts.shape[1]
    best = np.inf
    stack[0] = 0
    bound[0] = 0.0
    for k in range(d):
        offs[0, k] = 0.0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        cur = bound[top]
        if cur >= best:
            continue
        if split[node] < 0:
            for i in range(nsamp[node]):
                s = slots[node, i]
                if s >= n_real:
                    continue
                dist = 0.0
                for k in range(d):
                    t = (pts[s, k] - q[k]) * scale[k]
                    dist += t * t
                if dist < best:
                    best = dist
                    if best < stop:
                        return best
            continue
        k = split[node]
        diff = (q[k] - sval[node]) * scale[k]
        if top + 2 > stack.shape[0]:
            continue
        far_bound = cur - offs[top, k] * offs[top, k] + diff * diff
        for j in range(d):
            offs[top + 1, j] = offs[top, j]
        stack[top] = left[node] + (0 if diff >= 0 else 1)  # the far child
        bound[top] = far_bound
        offs[top, k] = diff
        stack[top + 1] = left[node] + (1 if diff >= 0 else 0)  # the near child, first
        bound[top + 1] = cur
        top += 2
    return best


@njit(cache=True)
def throw_darts(lo, hi, split, sval, left, nsamp, slots, ver, pts, cnt, scale, hkey, hnode,
                hver, state, batch, candidates, out, popped):
    """Pop up to ``batch`` live leaves (highest error first) and throw one best-candidate
    dart near each: ``candidates`` points uniform in the ball of radius 0.55 x the leaf's
    metric diagonal around its centre (inside the unit cube), keeping the one farthest from
    every existing sample. Darts go to ``out`` (also kept in ``pts`` from ``cnt[C_SAMPLES]``
    on, not yet inserted); returns how many were thrown."""
    d = lo.shape[1]
    n_real = cnt[C_SAMPLES]
    stack = np.empty(STACK, np.int64)
    bound = np.empty(STACK)
    offs = np.empty((STACK, d))
    cand = np.empty(d)
    centre = np.empty(d)
    thrown = 0
    while thrown < batch and cnt[C_HEAP] > 0:
        node, v = _heap_pop(hkey, hnode, hver, cnt)
        if split[node] >= 0 or ver[node] != v:
            continue  # stale entry
        popped[thrown] = node
        diag = 0.0
        for k in range(d):
            centre[k] = 0.5 * (lo[node, k] + hi[node, k])
            t = (hi[node, k] - lo[node, k]) * scale[k]
            diag += t * t
        radius = 0.55 * math.sqrt(diag)
        best = -1.0
        for _ in range(candidates):
            for _try in range(64):
                norm = 0.0
                for k in range(d):
                    cand[k] = _gauss(state)
                    norm += cand[k] * cand[k]
                r = radius * _rand(state) ** (1.0 / d) / math.sqrt(max(norm, 1e-300))
                inside = True
                for k in range(d):
                    cand[k] = centre[k] + cand[k] * r / scale[k]
                    if cand[k] < 0.0 or cand[k] >= 1.0:
                        inside = False
                if inside:
                    break
            for k in range(d):
                cand[k] = min(max(cand[k], 0.0), np.nextafter(1.0, 0.0))
            dist = _nearest(split, sval, left, nsamp, slots, pts, scale, cand, best, n_real,
                            stack, bound, offs)
            if dist > best:
                best = dist
                for k in range(d):
                    out[thrown, k] = cand[k]
        for k in range(d):
            pts[n_real + thrown, k] = out[thrown, k]
        thrown += 1
    return thrown


# -- reconstruction -------------------------------------------------------------------------

@njit(cache=True)
def final_leaves(lo, hi, split, nsamp, slots, pts, cnt, scale, flo, fhi, fs):
    """Split every leaf (geometry only) until each holds one sample: median splits along
    the longest metric dimension. Writes the one-sample boxes to ``flo, fhi`` and their
    sample to ``fs``; returns how many."""
    d = lo.shape[1]
    out = 0
    idx = np.empty(slots.shape[1], np.int64)
    blo = np.empty((64, d))
    bhi = np.empty((64, d))
    first = np.empty(64, np.int64)
    last = np.empty(64, np.int64)
    for node in range(cnt[C_NODES]):
        if split[node] >= 0 or nsamp[node] == 0:
            continue
        for i in range(nsamp[node]):
            idx[i] = slots[node, i]
        for k in range(d):
            blo[0, k] = lo[node, k]
            bhi[0, k] = hi[node, k]
        first[0], last[0] = 0, nsamp[node]
        top = 1
        while top > 0:
            top -= 1
            a, b = first[top], last[top]
            if b - a == 1 or top + 2 >= 64:
                for k in range(d):
                    flo[out, k] = blo[top, k]
                    fhi[out, k] = bhi[top, k]
                fs[out] = idx[a]
                out += 1
                continue
            best, dim = -1.0, 0
            for k in range(d):
                ext = (bhi[top, k] - blo[top, k]) * scale[k]
                if ext > best:
                    best, dim = ext, k
            for i in range(a + 1, b):  # insertion sort of idx[a:b] along dim
                s = idx[i]
                v = pts[s, dim]
                j = i - 1
                while j >= a and pts[idx[j], dim] > v:
                    idx[j + 1] = idx[j]
                    j -= 1
                idx[j + 1] = s
            m = a + (b - a) // 2
            v = 0.5 * (pts[idx[m - 1], dim] + pts[idx[m], dim])
            if not (v > pts[idx[m - 1], dim]):
                v = pts[idx[m], dim]
            # the right half replaces the parent on the stack, the left half goes above it
            for k in range(d):
                blo[top + 1, k] = blo[top, k]
                bhi[top + 1, k] = bhi[top, k]
            blo[top, dim] = v
            first[top], last[top] = m, b
            bhi[top + 1, dim] = v
            first[top + 1], last[top + 1] = a, m
            top += 2
    return out


@njit(cache=True)
def _knn(split, sval, left, nsamp, slots, pts, scale, s, k, out_i, out_d, stack, bound, offs):
    """The ``k`` nearest samples of sample ``s`` (excluding itself), nearest first (the
    traversal of :func:`_nearest`)."""
    d = pts.shape[1]
    found = 0
    worst = np.inf
    stack[0] = 0
    bound[0] = 0.0
    for j in range(d):
        offs[0, j] = 0.0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        cur = bound[top]
        if cur >= worst:
            continue
        if split[node] < 0:
            for i in range(nsamp[node]):
                t = slots[node, i]
                if t == s:
                    continue
                dist = 0.0
                for j in range(d):
                    u = (pts[t, j] - pts[s, j]) * scale[j]
                    dist += u * u
                if dist < worst:
                    found = insert_nearest(out_d, out_i, found, k, dist, t)
                    if found == k:
                        worst = out_d[k - 1]
            continue
        j = split[node]
        diff = (pts[s, j] - sval[node]) * scale[j]
        if top + 2 > stack.shape[0]:
            continue
        far_bound = cur - offs[top, j] * offs[top, j] + diff * diff
        for m in range(d):
            offs[top + 1, m] = offs[top, m]
        stack[top] = left[node] + (0 if diff >= 0 else 1)
        bound[top] = far_bound
        offs[top, j] = diff
        stack[top + 1] = left[node] + (1 if diff >= 0 else 0)
        bound[top + 1] = cur
        top += 2
    for i in range(found, k):
        out_i[i] = s
    return found


@njit(cache=True)
def _solve(a, b, d):
    """Solve ``a x = b`` in place (Gaussian elimination, partial pivoting); ``b`` becomes
    ``x``; a singular column gives 0."""
    for c in range(d):
        piv, best = c, abs(a[c, c])
        for r in range(c + 1, d):
            if abs(a[r, c]) > best:
                piv, best = r, abs(a[r, c])
        if best < 1e-300:
            continue
        if piv != c:
            for j in range(d):
                a[c, j], a[piv, j] = a[piv, j], a[c, j]
            b[c], b[piv] = b[piv], b[c]
        for r in range(c + 1, d):
            f = a[r, c] / a[c, c]
            for j in range(c, d):
                a[r, j] -= f * a[c, j]
            b[r] -= f * b[c]
    for c in range(d - 1, -1, -1):
        if abs(a[c, c]) < 1e-300:
            b[c] = 0.0
            continue
        t = b[c]
        for j in range(c + 1, d):
            t -= a[c, j] * b[j]
        b[c] = t / a[c, c]


@njit(cache=True)
def knn_gradients(split, sval, left, nsamp, slots, pts, rgb, n, scale, k, max_gradient,
                  knn, grad):
    """Each sample's ``k`` nearest neighbours (``knn``) and the least-squares gradient of
    its Rec. 709 luminance over them, in metric units, its length capped (``grad``)."""
    d = pts.shape[1]
    stack = np.empty(STACK, np.int64)
    bound = np.empty(STACK)
    offs = np.empty((STACK, d))
    dist = np.empty(k)
    a = np.empty((d, d))
    b = np.empty(d)
    for s in range(n):
        found = _knn(split, sval, left, nsamp, slots, pts, scale, s, k, knn[s], dist, stack,
                     bound, offs)
        ys = LUM[0] * rgb[s, 0] + LUM[1] * rgb[s, 1] + LUM[2] * rgb[s, 2]
        a[:, :] = 0.0
        b[:] = 0.0
        for m in range(found):
            t = knn[s, m]
            dy = LUM[0] * rgb[t, 0] + LUM[1] * rgb[t, 1] + LUM[2] * rgb[t, 2] - ys
            for i in range(d):
                di = (pts[t, i] - pts[s, i]) * scale[i]
                b[i] += di * dy
                for j in range(d):
                    a[i, j] += di * (pts[t, j] - pts[s, j]) * scale[j]
        tr = 0.0
        for i in range(d):
            tr += a[i, i]
        for i in range(d):
            a[i, i] += 1e-9 * tr + 1e-300  # keeps a degenerate neighbourhood solvable
        _solve(a, b, d)  # least squares: (sum dx dx^T) g = sum dx dy
        length = 0.0
        for i in range(d):
            length += b[i] * b[i]
        length = math.sqrt(length)
        f = max_gradient / length if length > max_gradient else 1.0
        for i in range(d):
            grad[s, i] = b[i] * f


@njit(cache=True)
def accumulate(flo, fhi, fs, nf, pts, rgb, depth, knn, grad, scale, width, height,
               anisotropic, out_rgb, out_w, out_z, out_zw):
    """Integrate the one-sample leaves over the pixels: each leaf's piece of a pixel column
    (its x-y overlap with the pixel times its non-image volume, in unit-cube measure) takes
    the value of its own sample, or (``anisotropic``) of the sample nearest to the piece's
    centre among the leaf's sample and its kNN, in the metric of the structure tensor
    ``T = sum g g^T`` of their gradients (plus a small multiple of the identity)."""
    d = pts.shape[1]
    kk = knn.shape[1]
    tens = np.empty((d, d))
    q = np.empty(d)
    for f in range(nf):
        s0 = fs[f]
        vol = 1.0
        for k in range(2, d):
            vol *= fhi[f, k] - flo[f, k]
        x0, x1 = flo[f, 0] * width, fhi[f, 0] * width
        y0, y1 = flo[f, 1] * height, fhi[f, 1] * height
        if anisotropic:
            tens[:, :] = 0.0
            for m in range(-1, kk):
                t = s0 if m < 0 else knn[s0, m]
                for i in range(d):
                    for j in range(d):
                        tens[i, j] += grad[t, i] * grad[t, j]
            tr = 0.0
            for i in range(d):
                tr += tens[i, i]
            for i in range(d):
                tens[i, i] += 1e-3 * tr / d + 1e-12  # ties go to the Euclidean nearest
            for k in range(2, d):
                q[k] = 0.5 * (flo[f, k] + fhi[f, k])
        for py in range(int(y0), min(int(math.ceil(y1)), height)):
            oy = min(y1, py + 1.0) - max(y0, py)
            if oy <= 0:
                continue
            for px in range(int(x0), min(int(math.ceil(x1)), width)):
                ox = min(x1, px + 1.0) - max(x0, px)
                if ox <= 0:
                    continue
                w = ox * oy * vol
                s = s0
                if anisotropic:
                    q[0] = 0.5 * (max(x0, px) + min(x1, px + 1.0)) / width
                    q[1] = 0.5 * (max(y0, py) + min(y1, py + 1.0)) / height
                    best = np.inf
                    for m in range(-1, kk):
                        t = s0 if m < 0 else knn[s0, m]
                        dist = 0.0
                        for i in range(d):
                            di = (pts[t, i] - q[i]) * scale[i]
                            for j in range(d):
                                dist += di * tens[i, j] * (pts[t, j] - q[j]) * scale[j]
                        if dist < best:
                            best = dist
                            s = t
                for c in range(3):
                    out_rgb[py, px, c] += w * rgb[s, c]
                out_w[py, px] += w
                if np.isfinite(depth[s]):
                    out_z[py, px] += w * depth[s]
                    out_zw[py, px] += w
