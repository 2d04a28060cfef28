"""The kd-tree of a (sub)space as flat numpy arrays, grown by doubling between batches.

The arrays are the fields of one :class:`~.layout.TreeArrays` (``Tree.a``), the named tuple
every kernel takes. Nodes (``count("nodes")`` in use; node 0 is the root): the box
``lo, hi`` in the unit cube (``lo <= x < hi``), ``split_dim`` (-1 for a leaf) and
``split_val``, ``left`` (the first child; the second is ``left + 1``), ``parent`` (-1 for
the root), ``band`` (1: the node lies in a subspace's border band, §5.4), ``nsamp`` (the
number of samples of a leaf), ``version`` (heap entries with another version are stale),
``fresh`` (its anisotropic vector is not set yet), ``depth``, ``err`` (eq. 5), ``mean``
(mean luminance), ``ideal`` (eq. 6), ``fx`` (eq. 7-8), ``aniso`` (the anisotropic vector of
§5.3, metric units) and ``slots`` (a leaf's sample indices, its first ``nsamp`` slots).

Samples (``count("samples")`` in use): ``pts``, ``rgb``, ``lum`` (Rec. 709 luminance),
``kind`` (:data:`~.layout.REAL`, ``PENDING``: thrown but not yet evaluated, ``LOCATION``: a
fake sample or another subspace's initial sample in the band), ``aux`` (depth and velocity,
NaN when not gathered), ``fallback`` (1: a dart that failed every Poisson try and took the
best candidate).

The heap ``heap_key, heap_vol, heap_node, heap_ver`` is a binary max-heap of (error, unit
volume) with lazy invalidation: an entry is live only while its node is a leaf with the
same version.

Invariants (checked by :meth:`Tree.check`, and by the property tests):

1. the leaves tile the root box: their volumes sum to the root's volume, children split
   their parent's box at ``split_val`` along ``split_dim``;
2. every sample lies in exactly one leaf, inside that leaf's box;
3. no leaf holds more than U samples (U + 1 only transiently inside a kernel), unless no
   plane separates them: they coincide along every dimension, or along every free one
   while sharing a grid cell (``snap``) along the snapped ones. Such a leaf may hold any
   number (``slots`` is widened, doubling, when its row fills);
4. band nodes have band descendants only and are never on the heap as live entries.
"""

from __future__ import annotations

import math

import numpy as np

from kdpar.samplers.kdpar import _kernels as K
from kdpar.samplers.kdpar.error import luminance
from kdpar.samplers.kdpar.layout import (
    HEAP_FIELDS,
    NODE_FIELDS,
    SAMPLE_FIELDS,
    KernelParams,
    TreeArrays,
    empty_tree,
    grown,
)


class Tree:
    """A kd-tree over the box ``lo..hi`` with leaf capacity ``capacity``."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, capacity: int, scale: np.ndarray,
                 prm: KernelParams, n_samples: int = 64, n_nodes: int = 64, stages: int = 0):
        self.d = len(lo)
        self.capacity = int(capacity)
        self.prm = prm
        a = empty_tree(self.d, self.capacity, max(int(n_nodes), 16), max(int(n_samples), 16),
                       scale, stages)
        a.lo[0] = lo
        a.hi[0] = hi
        a.fresh[0] = 1
        a.ideal[0] = math.nan
        a.fx[0] = 1.0
        a.cnt["nodes"] = 1
        self.a: TreeArrays = a
        self.last_darts = np.zeros((0, 4 + self.d))
        self.darts = 0                        # darts thrown (Poisson statistics)
        self.min_distance_ratio = math.inf    # min over darts: nearest-sample distance / r

    # -- capacity (doubling) ---------------------------------------------------------------
    @property
    def scale(self) -> np.ndarray:
        return self.a.scale

    def count(self, name: str) -> int:
        """The counter ``name`` of :data:`~.layout.COUNTERS`."""
        return int(self.a.cnt[name][0])

    @property
    def n_nodes(self) -> int:
        return self.count("nodes")

    @property
    def n_samples(self) -> int:
        return self.count("samples")

    def reserve(self, more_samples: int, more_nodes: int, more_heap: int | None = None
                ) -> None:
        """Grow the arrays (doubling) so that ``more_samples`` samples, ``more_nodes`` nodes
        and ``more_heap`` heap entries (default: as many as nodes) fit."""
        a = self.a
        changes: dict[str, np.ndarray] = {}
        need_s = self.n_samples + more_samples
        if need_s > len(a.pts):
            changes.update(grown(a, SAMPLE_FIELDS, max(need_s, 2 * len(a.pts))))
        need_n = self.n_nodes + more_nodes
        if need_n > len(a.lo):
            changes.update(grown(a, NODE_FIELDS, max(need_n, 2 * len(a.lo))))
        need_h = self.count("heap") + (more_nodes if more_heap is None else more_heap)
        if need_h > len(a.heap_key):
            changes.update(grown(a, HEAP_FIELDS, max(need_h, 2 * len(a.heap_key))))
        if len(a.dirty) < 2 * more_samples + 4:
            changes["dirty"] = np.zeros(2 * more_samples + 4, np.int64)
        if changes:
            self.a = a._replace(**changes)

    # -- operations ------------------------------------------------------------------------
    def add_samples(self, pts: np.ndarray, kind: int, rgb: np.ndarray | None = None,
                    aux: np.ndarray | None = None, order: np.ndarray | None = None,
                    hint: np.ndarray | None = None) -> np.ndarray:
        """Store samples and insert them into their leaves; returns their indices. They
        are stored in the order given and inserted in ``order`` (a permutation of
        ``range(len(pts))``; default: as given), which decides the splits."""
        n = len(pts)
        # a split takes a leaf over U and leaves each child >= U / 2 samples: n inserts
        # make at most 2 n / (U / 2) + 2 nodes
        self.reserve(n, min(2 * n, 4 * n // max(self.capacity, 1)) + 4)
        a = self.a
        s0 = self.n_samples
        idx = np.arange(s0, s0 + n)
        a.pts[s0:s0 + n] = pts
        a.kind[s0:s0 + n] = kind
        if rgb is not None:
            a.rgb[s0:s0 + n] = rgb
            a.lum[s0:s0 + n] = luminance(rgb)
        if aux is not None:
            a.aux[s0:s0 + n] = aux
        a.cnt["samples"] = s0 + n
        order = np.arange(n) if order is None else np.asarray(order, np.int64)
        hint = np.zeros(0, np.int64) if hint is None else np.asarray(hint, np.int64)
        i = 0
        while i < n:
            i = int(K.insert_points(self.a, self.capacity, s0, order, i, hint))
            if i < n:
                self.widen_slots()
        return idx

    def widen_slots(self) -> None:
        """Double the width of ``slots``: a leaf of samples no plane separates (duplicate
        coordinates) has filled its row (invariant 3's exception)."""
        old = self.a.slots
        new = np.full((old.shape[0], 2 * old.shape[1]), -1, old.dtype)
        new[:, :old.shape[1]] = old
        self.a = self.a._replace(slots=new)

    def split_at(self, node: int, dim: int, value: float) -> int:
        self.reserve(0, 2)
        return int(K.split_at(self.a, node, dim, value))

    def nbytes(self) -> int:
        """Bytes of the tree's arrays (their allocated capacity)."""
        return int(sum(v.nbytes for v in self.a if isinstance(v, np.ndarray)))

    def leaves(self, band: bool | None = False) -> np.ndarray:
        """Indices of the leaves (``band``: False inner only, True band only, None all)."""
        n = self.n_nodes
        leaf = self.a.split_dim[:n] < 0
        if band is not None:
            leaf &= (self.a.band[:n] != 0) == band
        return np.nonzero(leaf)[0]

    def refresh(self, leaves: np.ndarray | None = None, push: bool = True) -> None:
        """Recompute eq. 5-8 of ``leaves`` (all inner leaves by default) and, with ``push``,
        push them on the heap (the darts pop it; the stratified stages never do)."""
        leaves = self.leaves() if leaves is None else np.asarray(leaves, np.int64)
        self.reserve(0, 0, len(leaves) if push else 0)
        K.update_leaves(self.a, self.prm, np.zeros(0, np.int64), np.zeros(0),
                        np.zeros((0, 4)), leaves, push)

    def throw(self, nb: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """Throw up to ``nb`` darts (one per highest-error leaf); returns (indices, pts)."""
        self.reserve(nb, 2 * nb + 2)
        out = np.empty(nb, np.int64)
        rec = np.zeros((nb, 4 + self.d))
        state = np.array([seed], np.uint64)
        self.a.cnt["dirty"] = 0
        k = 0
        while True:
            k += int(K.throw_darts(self.a, self.prm, nb - k, state, out[k:], rec[k:]))
            if k == nb or self.count("heap") == 0:
                break
            self.widen_slots()                 # the next leaf's row is full
        idx = out[:k]
        self.a.fallback[idx] = rec[:k, 0].astype(np.int8)
        self.last_darts = rec[:k]
        if k:
            self.darts += k
            self.min_distance_ratio = min(self.min_distance_ratio,
                                          float((rec[:k, 3] / rec[:k, 1]).min()))
        return idx, self.a.pts[idx].copy()

    def fill_band(self, boxes_lo: np.ndarray, boxes_hi: np.ndarray, n_fake: int, r: float,
                  seed: int) -> None:
        """§5.4: ``n_fake`` fake (location-only) Poisson samples of radius ``r`` in the band
        boxes, chosen by volume."""
        self.reserve(n_fake, 2 * n_fake + 2)
        cum_vol = np.cumsum(np.prod(boxes_hi - boxes_lo, axis=1))
        state = np.array([seed], np.uint64)
        left = n_fake
        while left > 0:
            left -= int(K.fill_band(self.a, self.prm, boxes_lo, boxes_hi, cum_vol, left, r,
                                    state))
            if left > 0:
                self.widen_slots()             # a dart's leaf row is full

    def store(self, idx: np.ndarray, rgb: np.ndarray, aux: np.ndarray | None) -> None:
        """Write the values of thrown darts and update the touched leaves."""
        self.a.rgb[idx] = rgb
        lum = luminance(rgb)
        aux = aux if aux is not None else np.full((len(idx), 4), np.nan)
        touched = self.a.dirty[:self.count("dirty")].copy()
        self.reserve(0, 0, len(touched))
        K.update_leaves(self.a, self.prm, idx, lum, aux, touched, True)

    def _separable(self, leaf: int) -> bool:
        """Whether some plane separates the samples of ``leaf`` (invariant 3)."""
        a = self.a
        p = a.pts[a.slots[leaf, :a.nsamp[leaf]]]
        lo, hi = p.min(axis=0), p.max(axis=0)
        for j in range(self.d):
            g = a.snap[j]
            if g <= 0.0 and hi[j] > lo[j]:
                return True
            if g > 0.0 and math.floor(hi[j] * g) / g > lo[j]:
                return True
        return False

    # -- invariants ------------------------------------------------------------------------
    def leaf_of_samples(self) -> np.ndarray:
        """The leaf of every stored sample (-1 if none: an invariant violation)."""
        from kdpar.samplers.kdpar._staged import leaf_of_samples

        out = np.empty(self.n_samples, np.int64)
        leaf_of_samples(self.a, out)
        return out

    def check(self, tol: float = 1e-12) -> None:
        """Assert the invariants of the module docstring."""
        a = self.a
        leaves = self.leaves(band=None)
        vol = np.prod(a.hi[leaves] - a.lo[leaves], axis=1).sum()
        root = np.prod(a.hi[0] - a.lo[0])
        assert abs(vol - root) <= tol * max(1.0, root), (vol, root)
        owner = self.leaf_of_samples()
        assert (owner >= 0).all(), "a sample is in no leaf"
        counts = np.bincount(owner, minlength=self.n_nodes)
        assert counts.sum() == self.n_samples, "a sample is in two leaves"
        p = a.pts[:self.n_samples]
        assert (p >= a.lo[owner]).all() and (p < a.hi[owner]).all(), "sample off leaf"
        for leaf in leaves[a.nsamp[leaves] > self.capacity]:
            assert not self._separable(leaf), "leaf above capacity"
        inner = a.split_dim[:self.n_nodes] >= 0
        kids = a.left[:self.n_nodes][inner]
        band = a.band[:self.n_nodes]
        assert (band[kids] >= band[inner]).all() and (band[kids + 1] >= band[inner]).all()
