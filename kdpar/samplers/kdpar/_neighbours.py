"""§6.1's neighbour groups found in the sampler's own kd-tree.

Noise removal groups every candidate leader with its k nearest samples in the sampling
metric. On the default path the samples already sit in the refine tree, whose leaves hold
up to ``refine_capacity`` of them, so the search walks that tree (:func:`nearest_rows`)
instead of building a second one (``scipy.spatial.cKDTree``, and its 0.15-0.27 s import
in every worker); see :func:`.reconstruct.find_outliers` for where it pays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from kdpar.samplers._nearest import insert_nearest


@njit(cache=True)
def nearest_rows(t, row, pm, leaders, k, out):
    """For each row ``leaders[i]`` of ``pm`` (the points in the sampling metric, one row per
    sample that counts), the ``k`` nearest rows by squared Euclidean distance in ``pm``,
    ascending (the leader itself first, at distance 0), into ``out[i, :]``. ``row[s]`` is
    tree sample ``s``'s row, or -1 for a sample that does not count (a fake sample, or one
    that coincides with its leaf's first). Nearer children are searched first and boxes
    farther than the k-th distance so far are skipped. Returns the fewest rows found for
    a leader (``k`` unless fewer rows exist)."""
    d = pm.shape[1]
    scale = t.scale
    # a descent pushes two and pops one a level (the splits keep the tree's deepest level)
    stack = np.empty(t.cnt[0].max_depth + 2, np.int64)
    dist = np.empty(k)
    idx = np.empty(k, np.int64)
    x = np.empty(d)
    fewest = k
    for i in range(leaders.shape[0]):
        q = leaders[i]
        for j in range(d):
            x[j] = pm[q, j]
        m = 0
        worst = math.inf
        stack[0] = 0
        top = 1
        while top > 0:
            top -= 1
            node = stack[top]
            if m == k:
                # the box's distance: scaling is monotonic, so a point inside the box is
                # never nearer than its scaled faces
                gap = 0.0
                for j in range(d):
                    g = t.lo[node, j] * scale[j] - x[j]
                    if g <= 0.0:
                        g = x[j] - t.hi[node, j] * scale[j]
                    if g > 0.0:
                        gap += g * g
                if gap > worst:
                    continue
            s = t.split_dim[node]
            if s >= 0:
                c = t.left[node]
                if x[s] < t.split_val[node] * scale[s]:    # the near child is popped first
                    stack[top] = c + 1
                    stack[top + 1] = c
                else:
                    stack[top] = c
                    stack[top + 1] = c + 1
                top += 2
                continue
            for slot in range(t.nsamp[node]):
                r = row[t.slots[node, slot]]
                if r < 0:
                    continue
                d2 = 0.0
                for j in range(d):
                    e = pm[r, j] - x[j]
                    d2 += e * e
                if d2 < worst:
                    m = insert_nearest(dist, idx, m, k, d2, r)
                    if m == k:
                        worst = dist[k - 1]
        for j in range(m):
            out[i, j] = idx[j]
        fewest = min(fewest, m)
    return fewest
