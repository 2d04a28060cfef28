"""Numba kernels of the stratified refine stages (``dart_mode: sobol``).

A stage spends its budget where the sub kd-tree's error is: leaf L gets the allocation
``a_L`` (eq. 9's rule inside the subspace) and the stage's sampling density is
``q_L = a_L / vol(L)`` on it. Each pixel P gets ``n_P`` darts (the integer share of
``sum_L a_L vol(L cap P) / vol(L)``), and they are the first ``n_P`` points of P's own
Owen-scrambled Sobol sequence for that stage, warped through the tree restricted to P's
column (hierarchical sample warping: at every split the point goes left with probability
``mass(left) / mass(node)`` and its coordinate is rescaled into the child), so they follow
the density and keep the sequence's stratification.

* :func:`leaf_extents`      every leaf's volume beyond x and y, once a stage;
* :func:`pixel_allocation`  ``sum_L q_L vol(L cap P)`` for every pixel of the window;
* :func:`warp_pixel`        the warped points of one pixel;
* :func:`stage_points`      every pixel's warped points of one stage;
* :func:`sample_density`    the density that produced each sample (all stages), for the
  balance-heuristic weights of the reconstruction;
* :func:`pixel_sums`        the reconstruction's per-pixel sums (RGB, weight, spp, error,
  depth).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from kdpar.samplers._owen import pixel32, pixel_seeds, seeded_point
from kdpar.samplers.kdpar.layout import REAL


@njit(cache=True)
def _overlap(a0, a1, b0, b1):
    return max(0.0, min(a1, b1) - max(a0, b0))


@njit(cache=True)
def leaf_extents(t, out):
    """``out[L]``: leaf L's volume beyond x and y (the product of its extents along the
    dimensions 2..; 1 for inner nodes). A pixel's column spans the whole subspace box
    there, so this is the leaf's volume inside any column it meets, per unit of its
    (x, y) overlap (:func:`pixel_allocation`, :func:`_masses`)."""
    d = t.lo.shape[1]
    for node in range(t.cnt[0].nodes):
        out[node] = 1.0
        if t.split_dim[node] < 0:
            for j in range(2, d):
                out[node] *= t.hi[node, j] - t.lo[node, j]


@njit(cache=True)
def pixel_allocation(t, q, rest, win, out):
    """``out[k] = sum_L q[L] vol(L cap column(P_k))`` over the leaves with ``q > 0``;
    ``rest`` is :func:`leaf_extents`, ``win = (x0, y0, w, h, W, H)`` the pixel window,
    ``out`` is ``(h w,)``."""
    x0, y0, w, h, width, height = win
    out[:] = 0.0
    for node in range(t.cnt[0].nodes):
        if t.split_dim[node] >= 0 or t.band[node] != 0 or q[node] <= 0.0:
            continue
        i0 = max(int(math.floor(t.lo[node, 0] * width)), x0)
        i1 = min(int(math.ceil(t.hi[node, 0] * width)), x0 + w)
        j0 = max(int(math.floor(t.lo[node, 1] * height)), y0)
        j1 = min(int(math.ceil(t.hi[node, 1] * height)), y0 + h)
        for jj in range(j0, j1):
            oy = _overlap(t.lo[node, 1], t.hi[node, 1], jj / height, (jj + 1) / height)
            if oy <= 0.0:
                continue
            for ii in range(i0, i1):
                ox = _overlap(t.lo[node, 0], t.hi[node, 0], ii / width, (ii + 1) / width)
                if ox > 0.0:
                    out[(jj - y0) * w + (ii - x0)] += q[node] * ox * oy * rest[node]


@njit(cache=True)
def _column_root(split_dim, split_val, left, c_lo, c_hi, node=0):
    """The deepest node whose box holds all of the box C that the tree meets: above it
    every split leaves C on one side, so neither :func:`_masses` nor :func:`warp_pixel`
    does anything there (a node's mass is its own subtree's: nothing above it counts).
    The descent starts at ``node``, which must hold C (the root, or a node found by
    :func:`_holder`): the nodes that hold C are the first ones of the root's descent."""
    while split_dim[node] >= 0:
        k = split_dim[node]
        s = split_val[node]
        if s <= c_lo[k]:
            node = left[node] + 1
        elif s >= c_hi[k]:
            node = left[node]
        else:
            break
    return node


@njit(cache=True, inline="always")
def _holder(t_lo, t_hi, parent, node, c_lo, c_hi):
    """The first of ``node`` and its ancestors whose box holds the box C (the root if
    none does)."""
    while node > 0:
        inside = True
        for j in range(c_lo.shape[0]):
            if not (t_lo[node, j] <= c_lo[j] and c_hi[j] <= t_hi[node, j]):
                inside = False
                break
        if inside:
            return node
        node = parent[node]
    return 0


@njit(cache=True, inline="always")
def _masses(t_lo, t_hi, split_dim, split_val, left, q, c_lo, c_hi, mass, order, mix, uniform,
            start, rest, skip, p_left):
    """Mass ``sum ((1 - mix) q + mix uniform) vol(cap C)`` of every node under ``start``
    (:func:`_column_root`) meeting the box C (written into ``mass``); returns the number of
    nodes visited (their ids in ``order``, parents first). C is a pixel's column: beyond x
    and y it spans the whole subspace box, so a leaf's volume there is its own extent,
    ``rest[node]`` (:func:`leaf_extents`, made once a stage: one multiply in place of
    D - 2, measured 0.51 -> 0.40 us a sample in 7-D). The tree comes as its arrays,
    not the tuple: a call with the tuple copies all of it (measured 0.35 us a call).

    Also what :func:`warp_pixel` needs of every visited node, once for the pixel's darts:
    ``skip[node]``, the first node of its subtree whose split plane crosses C (or a leaf):
    the planes above it leave C on one side, and a warp passes them without arithmetic;
    and, at a node whose plane crosses C, ``p_left[node]``, the probability
    of its left child. Both are the pixel's own: a node's box cut by C along its split
    dimension is ``[max(c_lo, lo), min(c_hi, hi)]`` whatever path reached it (a split value
    lies strictly inside its node's box), so the probability is the one the warp computed
    at that node for each dart, to the bit. In the largest subspace of three_balls at
    256 x 256, 32 spp, a dart passed 20 nodes below its column root, of which 5 cross C."""
    n = 0
    order[0] = start
    top = 1
    cur = 0
    while cur < top:        # pre-order: nodes are appended behind the cursor
        node = order[cur]
        cur += 1
        n += 1
        k = split_dim[node]
        if k >= 0:
            # a child's box is its parent's (which meets C) but along k, where it ends at
            # the split value: it meets C iff that value lies on C's side
            c = left[node]
            v = split_val[node]
            if v > c_lo[k]:
                order[top] = c
                top += 1
            else:
                mass[c] = 0.0
            if v < c_hi[k]:
                order[top] = c + 1
                top += 1
            else:
                mass[c + 1] = 0.0
    for i in range(n - 1, -1, -1):            # children after parents: reverse order
        node = order[i]
        k = split_dim[node]
        if k >= 0:
            c = left[node]
            ml = mass[c]
            mr = mass[c + 1]
            mass[node] = ml + mr
            s = split_val[node]
            if s <= c_lo[k]:                  # C lies right of the plane
                skip[node] = skip[c + 1]
            elif s >= c_hi[k]:                # left of it
                skip[node] = skip[c]
            else:
                skip[node] = node
                lo = max(c_lo[k], t_lo[node, k])
                hi = min(c_hi[k], t_hi[node, k])
                p_left[node] = ml / (ml + mr) if ml + mr > 0.0 else (s - lo) / (hi - lo)
        else:
            v = (1.0 - mix) * q[node] + mix * uniform
            v *= _overlap(t_lo[node, 0], t_hi[node, 0], c_lo[0], c_hi[0])
            v *= _overlap(t_lo[node, 1], t_hi[node, 1], c_lo[1], c_hi[1])
            mass[node] = v * rest[node]
            skip[node] = node
    return n


@njit(cache=True, inline="always")
def warp_pixel(split_dim, split_val, left, skip, p_left, c_lo, c_hi, u, x, lo, hi, start):
    """Warp ``u`` in [0, 1)^D through the tree (its ``split_dim``, ``split_val``, ``left``)
    restricted to the box ``c_lo..c_hi`` (with ``skip`` and ``p_left`` from :func:`_masses`)
    into ``x``: distributed by the density the masses were made of (at every node whose
    plane crosses C the point goes left with probability mass(left) / mass(node), its
    coordinate rescaled into the child). The descent starts at ``start``
    (:func:`_column_root`); ``lo`` and ``hi`` are scratch. Returns the leaf ``x`` lies in."""
    d = x.shape[0]
    for j in range(d):              # element by element: a slice is a view, and each view
        lo[j] = c_lo[j]             # increfs and decrefs its array (per dart)
        hi[j] = c_hi[j]
    node = skip[start]
    while split_dim[node] >= 0:
        k = split_dim[node]
        s = split_val[node]
        c = left[node]
        pl = p_left[node]
        if u[k] < pl:
            u[k] = u[k] / pl
            hi[k] = s
            node = skip[c]
        else:
            u[k] = (u[k] - pl) / (1.0 - pl)
            lo[k] = s
            node = skip[c + 1]
    for j in range(d):
        v = lo[j] + u[j] * (hi[j] - lo[j])
        if v >= hi[j]:                       # rounding: stay inside [lo, hi)
            v = lo[j] + 0.5 * (hi[j] - lo[j])
        x[j] = v
    return node


@njit(cache=True)
def inside_box(pts, lo, hi, out):
    """``out[i]``: whether ``lo <= pts[i] < hi`` in every dimension (one pass)."""
    for i in range(pts.shape[0]):
        ok = True
        for j in range(pts.shape[1]):
            if not (pts[i, j] >= lo[j] and pts[i, j] < hi[j]):
                ok = False
                break
        out[i] = ok


@njit(cache=True)
def stage_points(t, q, rest, counts, win, box_lo, box_hi, table, seq, mix, uniform, out_pts,
                 out_pix, out_seq, out_leaf):
    """The warped points of one stage: pixel ``k`` of the window gets ``counts[k]`` points,
    the next ones of its sequence (``seq``, a :class:`~.layout.Sequences`: a pixel whose
    whole column lies in the subspace continues its base-layer sequence, after its ``b``
    base points; a pixel shared with other subspaces uses the subspace's own sequence);
    ``rest`` is :func:`leaf_extents`. Returns the number written into ``out_pts`` /
    ``out_pix`` (the window pixel of each) / ``out_leaf`` (the leaf of each, a descent's
    start for ``insert_points``); ``seq.used`` is advanced."""
    x0, y0, w, h, width, height = win
    d = t.lo.shape[1]
    mass = np.zeros(t.lo.shape[0])
    skip = np.empty(t.lo.shape[0], np.int64)
    p_left = np.empty(t.lo.shape[0])
    order = np.empty(t.cnt[0].nodes, np.int64)
    c_lo = box_lo.copy()
    c_hi = box_hi.copy()
    u = np.empty(d)
    x = np.empty(d)
    lo = np.empty(d)
    hi = np.empty(d)
    seeds = np.empty(d, np.uint32)
    m = 0
    start = 0
    for k in range(w * h):
        n = counts[k]
        if n <= 0:
            continue
        col = x0 + k % w
        row = y0 + k // w
        c_lo[0] = max(box_lo[0], col / width)
        c_hi[0] = min(box_hi[0], (col + 1) / width)
        c_lo[1] = max(box_lo[1], row / height)
        c_hi[1] = min(box_hi[1], (row + 1) / height)
        # from the last pixel's column root (a neighbour's), not from the root
        start = _column_root(t.split_dim, t.split_val, t.left, c_lo, c_hi,
                             _holder(t.lo, t.hi, t.parent, start, c_lo, c_hi))
        _masses(t.lo, t.hi, t.split_dim, t.split_val, t.left, q, c_lo, c_hi, mass, order,
                mix, uniform[k], start, rest, skip, p_left)
        pix = pixel32(col, row, width)
        if seq.owned[k]:
            first = seq.base + seq.used[k]
            keys = seq.base_keys
        else:
            first = seq.used[k]
            keys = seq.own_keys
        seq.used[k] += n
        pixel_seeds(keys, pix, seeds)
        for i in range(n):
            seeded_point(table, first + i, seeds, u)
            out_leaf[m] = warp_pixel(t.split_dim, t.split_val, t.left, skip, p_left, c_lo,
                                     c_hi, u, x, lo, hi, start)
            for j in range(d):
                out_pts[m, j] = x[j]
            out_pix[m] = k
            out_seq[m] = first + i
            m += 1
    return m


@njit(cache=True)
def sample_density(t, stage_q, ratio, uniform, mix, leaf_of, pix_of, base_density, out):
    """``out[i]``: the density (samples per unit volume) that produced sample ``i`` — the
    base layer's plus, for every stage s, ``ratio[pix, s] * q_s`` of the leaf it lay in at
    stage s (the ancestor of its leaf that was a leaf then: ``stage_q[:, s]`` is set on the
    stage-s leaves only, so the path sum picks it)."""
    n_stages = stage_q.shape[1]
    n_nodes = t.cnt[0].nodes
    # every node's path terms once, in the order the walk from a leaf up meets them (the
    # node's own stages, then its parent's path): the same sums per sample, without the walk
    path_n = np.zeros(n_nodes, np.int64)
    path_s = np.empty((n_nodes, n_stages), np.int64)
    path_q = np.empty((n_nodes, n_stages))
    for node in range(n_nodes):               # parents before children
        m = 0
        for s in range(n_stages):
            if stage_q[node, s] > 0.0:
                path_s[node, m] = s
                path_q[node, m] = stage_q[node, s]
                m += 1
        p = t.parent[node]
        if p >= 0:
            for e in range(path_n[p]):
                path_s[node, m] = path_s[p, e]
                path_q[node, m] = path_q[p, e]
                m += 1
        path_n[node] = m
    for i in range(leaf_of.shape[0]):
        rho = base_density
        node = leaf_of[i]
        k = pix_of[i]
        for s in range(n_stages):
            rho += ratio[k, s] * mix * uniform[k, s]
        if node >= 0:
            for e in range(path_n[node]):
                rho += ratio[k, path_s[node, e]] * (1.0 - mix) * path_q[node, e]
        out[i] = rho


@njit(cache=True)
def node_variance(t, prior, out):
    """``out[node]``: the luminance variance of the real samples under every node, each
    shrunk towards its parent's (``(n var + prior var_parent) / (n + prior)``, root
    unshrunk): a leaf whose few samples agree keeps part of its parent's variance, so an
    edge its samples missed is still seen through the brother's (eq. 6's local/global blend
    in variance form)."""
    n_nodes = t.cnt[0].nodes
    cnt = np.zeros(n_nodes)
    s1 = np.zeros(n_nodes)
    s2 = np.zeros(n_nodes)
    for node in range(n_nodes):
        if t.split_dim[node] >= 0:
            continue
        for q in range(t.nsamp[node]):
            s = t.slots[node, q]
            if t.kind[s] == REAL:
                cnt[node] += 1.0
                s1[node] += t.lum[s]
                s2[node] += t.lum[s] * t.lum[s]
    for node in range(n_nodes - 1, 0, -1):       # children after parents
        p = t.parent[node]
        cnt[p] += cnt[node]
        s1[p] += s1[node]
        s2[p] += s2[node]
    for node in range(n_nodes):
        n = cnt[node]
        var = 0.0
        if n > 1.0:
            m = s1[node] / n
            var = max(s2[node] / n - m * m, 0.0) * n / (n - 1.0)
        p = t.parent[node]
        if p >= 0:
            out[node] = (n * var + prior * out[p]) / (n + prior)
        else:
            out[node] = var


@njit(cache=True, inline="always")
def _window_pixel(pts, i, win):
    """The flat (row-major) index of point ``i``'s pixel inside the window ``win = (x0, y0,
    w, h, W, H)`` (clamped to it)."""
    x0, y0, w, h, width, height = win
    col = min(max(int(pts[i, 0] * width), x0), x0 + w - 1) - x0
    row = min(max(int(pts[i, 1] * height), y0), y0 + h - 1) - y0
    return row * w + col


@njit(cache=True)
def window_pixels(pts, win, out):
    """``out[i]``: :func:`_window_pixel` of every point."""
    for i in range(pts.shape[0]):
        out[i] = _window_pixel(pts, i, win)


@njit(cache=True, inline="always")
def _add_sample(stats, pts, rgb, seq, i, win):
    """Add sample ``i`` to its window pixel's sums; returns the pixel."""
    k = _window_pixel(pts, i, win)
    stats.n[k] += 1
    for c in range(3):
        stats.s[k, c] += rgb[i, c]
    for b in range(stats.nh.shape[1]):
        if (seq[i] >> b) & 1:
            stats.nh[k, b] += 1
            for c in range(3):
                stats.sh[k, b, c] += rgb[i, c]
    return k


@njit(cache=True)
def add_pixel_stats(stats, pts, rgb, seq, win):
    """Add samples (positions, RGB, sequence indices) to the window's pixel sums."""
    for i in range(pts.shape[0]):
        _add_sample(stats, pts, rgb, seq, i, win)


@njit(cache=True)
def add_in_octaves(stats, pts, rgb, seq, win, relmse, eps, history_rate, acc, cnt):
    """``counts: power_of_two``: :func:`add_pixel_stats` octave by octave of the sequence
    index (0, 1, 2-3, 4-7, ...); after each octave every pixel it reached that now holds
    2^m >= 2 samples records its net-half error e (``pixel_adaptive._net_half_error``:
    the relMSE-weighted squared difference of the mean to the mean of the samples of
    index bit m - 1 set, summed over RGB) into its history: acc += e 2^(history_rate m),
    cnt += 1 (``pixel_adaptive.NetHistory``)."""
    k_half = stats.nh.shape[1]
    m = pts.shape[0]
    octave = np.zeros(m, np.int64)
    top = -1
    for i in range(m):
        o = 0
        v = seq[i]
        while v > 0:
            o += 1
            v >>= 1
        octave[i] = o
        top = max(top, o)
    mark = np.full(stats.n.shape[0], -1, np.int64)
    touched = np.empty(m, np.int64)
    for j in range(top + 1):
        nt = 0
        for i in range(m):
            if octave[i] != j:
                continue
            k = _add_sample(stats, pts, rgb, seq, i, win)
            if mark[k] != j:
                mark[k] = j
                touched[nt] = k
                nt += 1
        for t in range(nt):
            k = touched[t]
            n = stats.n[k]
            if n < 2 or (n & (n - 1)) != 0:
                continue
            lv = 0
            while (1 << (lv + 1)) <= n:
                lv += 1
            b = min(max(lv - 1, 0), k_half - 1)
            nb = stats.nh[k, b]
            e = 0.0
            if nb > 0 and nb < n:
                for c in range(3):
                    mean = stats.s[k, c] / n
                    d = mean - stats.sh[k, b, c] / nb
                    d2 = d * d
                    if relmse:
                        d2 = d2 / (mean * mean + eps)
                    e += d2
            acc[k] += e * 2.0 ** (history_rate * np.float64(lv))
            cnt[k] += 1


@njit(cache=True)
def pixel_errors(stats, eps, out):
    """Each pixel's relMSE-weighted squared difference of its mean to its half buffers,
    averaged over the valid ones (Cycles' estimate of the variance of a pixel's mean, as
    ``samplers.pixel_adaptive.pixel_error``)."""
    k_half = stats.nh.shape[1]
    for k in range(stats.n.shape[0]):
        n = stats.n[k]
        out[k] = 0.0
        if n < 2:
            continue
        tot = 0.0
        valid = 0
        acc0 = 0.0
        acc1 = 0.0
        acc2 = 0.0
        for b in range(k_half):
            nb = stats.nh[k, b]
            if nb <= 0 or nb >= n:
                continue
            valid += 1
            d0 = stats.s[k, 0] / n - stats.sh[k, b, 0] / nb
            d1 = stats.s[k, 1] / n - stats.sh[k, b, 1] / nb
            d2 = stats.s[k, 2] / n - stats.sh[k, b, 2] / nb
            acc0 += d0 * d0
            acc1 += d1 * d1
            acc2 += d2 * d2
        if valid == 0:
            continue
        m0 = stats.s[k, 0] / n
        m1 = stats.s[k, 1] / n
        m2 = stats.s[k, 2] / n
        tot = (acc0 / (m0 * m0 + eps) + acc1 / (m1 * m1 + eps) + acc2 / (m2 * m2 + eps)) / valid
        out[k] = tot


@njit(cache=True)
def pixel_sums(t, real, leaf_of, flat, value, wgt, norm, rgb, weight, spp, error, depth,
               depth_n):
    """The window's per-pixel sums of the reconstruction in one pass, sample by sample in
    the order ``np.bincount`` adds them (so the sums are the same to the bit): the weighted
    RGB, the weights, the sample count, the error AOV's ``err_L / vol(L) x wgt / norm`` of
    each sample's leaf, and the depth sum and count of the samples with a finite depth.
    ``real[i]`` is the tree index of window sample ``i``, ``flat[i]`` its pixel."""
    d = t.lo.shape[1]
    for i in range(real.shape[0]):
        k = flat[i]
        s = real[i]
        w = wgt[i]
        for c in range(3):
            rgb[k, c] += value[i, c] * w
        weight[k] += w
        spp[k] += 1.0
        leaf = leaf_of[s]
        vol = t.hi[leaf, 0] - t.lo[leaf, 0]
        for j in range(1, d):
            vol *= t.hi[leaf, j] - t.lo[leaf, j]
        error[k] += t.err[leaf] / vol * w / norm
        dep = t.aux[s, 0]
        if np.isfinite(dep):
            depth[k] += dep
            depth_n[k] += 1.0


@njit(cache=True)
def leaf_of_samples(t, out):
    """``out[s]``: the leaf holding sample ``s`` (-1 if none)."""
    out[:] = -1
    for node in range(t.cnt[0].nodes):
        if t.split_dim[node] >= 0:
            continue
        for q in range(t.nsamp[node]):
            out[t.slots[node, q]] = node
