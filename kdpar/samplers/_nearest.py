"""The sorted list of the k nearest samples found so far, shared by the kNN searches of
the kdpar (:mod:`.kdpar._neighbours`) and MDAS (:mod:`.mdas._kernels`) trees."""

from __future__ import annotations

from numba import njit


@njit(cache=True, inline="always")
def insert_nearest(dist, idx, found, k, d2, i):
    """Insert sample ``i`` at squared distance ``d2`` into ``dist[:found]`` / ``idx[:found]``
    (ascending; at most ``k``, the farthest dropped when full; a tie keeps the one found
    first in front). The caller inserts only what is nearer than the k-th. Returns the
    number held after."""
    p = found if found < k else k - 1
    while p > 0 and dist[p - 1] > d2:
        dist[p] = dist[p - 1]
        idx[p] = idx[p - 1]
        p -= 1
    dist[p] = d2
    idx[p] = i
    return found + 1 if found < k else k
