"""The kd-tree of a (sub)space as flat numpy arrays, grown by doubling between batches.

Nodes (capacity ``n_cap``, ``n = cnt[C_NODES]`` in use; node 0 is the root):

* ``lo, hi (n_cap, D)``: the node's box in the unit cube, ``lo <= x < hi``;
* ``nin (n_cap, 8)`` int64: split dimension (-1 for a leaf), first child (the second is
  ``left + 1``), parent (-1 for the root), band flag (1: the node lies in a subspace's
  border band, §5.4), number of samples (leaves only), version (heap entries with another
  version are stale), "new" flag (its anisotropic vector is not set yet), depth;
* ``nfl (n_cap, 5)`` float64: split value, error (eq. 5), mean luminance, ideal value
  (eq. 6), F_x (eq. 7-8);
* ``aniso (n_cap, D)``: the anisotropic vector of §5.3, in metric units;
* ``slots (n_cap, U + 1)`` int64: the sample indices of a leaf (its first ``nsamp`` slots).

Samples (capacity ``s_cap``, ``cnt[C_SAMPLES]`` in use): ``pts (s_cap, D)``, ``rgb
(s_cap, 3)``, ``lum (s_cap,)`` Rec. 709 luminance, ``kind`` (0 real, 1 thrown but not yet
evaluated, 2 location only: a fake sample or another subspace's initial sample in the band),
``aux (s_cap, 4)`` depth and velocity (NaN when not gathered), ``fallback`` (1: a dart that
failed every Poisson try and took the best candidate).

The heap ``hkey, hvol, hnode, hver`` is a binary max-heap of (error, unit volume) with lazy
invalidation: an entry is live only while its node is a leaf with the same version.

Invariants (checked by :meth:`Tree.check`, and by the property tests):

1. the leaves tile the root box: their volumes sum to the root's volume, children split
   their parent's box at ``split value`` along ``split dimension``;
2. every sample lies in exactly one leaf, inside that leaf's box;
3. no leaf holds more than U samples (U + 1 only transiently inside a kernel), unless its
   samples coincide along every dimension;
4. band nodes have band descendants only and are never on the heap as live entries.
"""

from __future__ import annotations

import math

import numpy as np

from kdpar.samplers.kdpar import _kernels as K


class Tree:
    """A kd-tree over the box ``lo..hi`` with leaf capacity ``capacity``."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, capacity: int, scale: np.ndarray,
                 prm: np.ndarray, n_samples: int = 64, n_nodes: int = 64):
        d = len(lo)
        self.d = d
        self.capacity = int(capacity)
        self.scale = np.asarray(scale, np.float64)
        self.prm = prm
        self.cnt = np.zeros(K.NC, np.int64)
        n_nodes = max(int(n_nodes), 16)
        n_samples = max(int(n_samples), 16)
        self.lo = np.zeros((n_nodes, d))
        self.hi = np.zeros((n_nodes, d))
        self.aniso = np.zeros((n_nodes, d))
        self.nin = np.zeros((n_nodes, K.NI), np.int64)
        self.nfl = np.zeros((n_nodes, K.NF))
        self.slots = np.full((n_nodes, self.capacity + 1), -1, np.int64)
        self.pts = np.zeros((n_samples, d))
        self.rgb = np.zeros((n_samples, 3))
        self.lum = np.zeros(n_samples)
        self.kind = np.zeros(n_samples, np.int8)
        self.aux = np.full((n_samples, 4), np.nan)
        self.fallback = np.zeros(n_samples, np.int8)
        self.hkey = np.zeros(n_nodes)
        self.hvol = np.zeros(n_nodes)
        self.hnode = np.zeros(n_nodes, np.int64)
        self.hver = np.zeros(n_nodes, np.int64)
        self.dirty = np.zeros(64, np.int64)
        self.lo[0] = lo
        self.hi[0] = hi
        self.nin[0] = (-1, -1, -1, 0, 0, 0, 1, 0)
        self.nfl[0] = (0.0, 0.0, 0.0, math.nan, 1.0)
        self.cnt[K.C_NODES] = 1

    # -- capacity (doubling) ---------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return int(self.cnt[K.C_NODES])

    @property
    def n_samples(self) -> int:
        return int(self.cnt[K.C_SAMPLES])

    def reserve(self, more_samples: int, more_nodes: int) -> None:
        """Grow the arrays (doubling) so that ``more_samples`` samples, ``more_nodes`` nodes
        and as many heap entries fit."""
        need_s = self.n_samples + more_samples
        if need_s > len(self.pts):
            cap = max(need_s, 2 * len(self.pts))
            for name, fill in (("pts", 0.0), ("rgb", 0.0), ("lum", 0.0), ("kind", 0),
                               ("aux", np.nan), ("fallback", 0)):
                old = getattr(self, name)
                new = np.full((cap,) + old.shape[1:], fill, old.dtype)
                new[:len(old)] = old
                setattr(self, name, new)
        need_n = self.n_nodes + more_nodes
        if need_n > len(self.lo):
            cap = max(need_n, 2 * len(self.lo))
            for name, fill in (("lo", 0.0), ("hi", 0.0), ("aniso", 0.0), ("nin", 0),
                               ("nfl", 0.0), ("slots", -1)):
                old = getattr(self, name)
                new = np.full((cap,) + old.shape[1:], fill, old.dtype)
                new[:len(old)] = old
                setattr(self, name, new)
        need_h = int(self.cnt[K.C_HEAP]) + more_nodes
        if need_h > len(self.hkey):
            cap = max(need_h, 2 * len(self.hkey))
            for name in ("hkey", "hvol", "hnode", "hver"):
                old = getattr(self, name)
                new = np.zeros(cap, old.dtype)
                new[:len(old)] = old
                setattr(self, name, new)
        if len(self.dirty) < 2 * more_samples + 4:
            self.dirty = np.zeros(2 * more_samples + 4, np.int64)

    # -- operations ------------------------------------------------------------------------
    def add_samples(self, pts: np.ndarray, kind: int, rgb: np.ndarray | None = None,
                    aux: np.ndarray | None = None) -> np.ndarray:
        """Store samples and insert them into their leaves; returns their indices."""
        n = len(pts)
        self.reserve(n, 2 * n + 2)
        s0 = self.n_samples
        idx = np.arange(s0, s0 + n)
        self.pts[idx] = pts
        self.kind[idx] = kind
        if rgb is not None:
            from kdpar.samplers.kdpar.error import luminance
            self.rgb[idx] = rgb
            self.lum[idx] = luminance(rgb)
        if aux is not None:
            self.aux[idx] = aux
        self.cnt[K.C_SAMPLES] = s0 + n
        K.insert_points(self.lo, self.hi, self.aniso, self.nin, self.nfl, self.slots, self.pts,
                        self.cnt, self.scale, self.capacity, s0, n, self.dirty)
        return idx

    def split_at(self, node: int, dim: int, value: float) -> int:
        self.reserve(0, 2)
        return int(K.split_at(self.lo, self.hi, self.aniso, self.nin, self.nfl, self.slots,
                              self.pts, self.cnt, node, dim, value))

    def leaves(self, band: bool | None = False) -> np.ndarray:
        """Indices of the leaves (``band``: False inner only, True band only, None all)."""
        n = self.n_nodes
        leaf = self.nin[:n, K.SPLIT] < 0
        if band is not None:
            leaf &= (self.nin[:n, K.BAND] != 0) == band
        return np.nonzero(leaf)[0]

    def refresh(self, leaves: np.ndarray | None = None) -> None:
        """Recompute eq. 5-8 of ``leaves`` (all inner leaves by default) and push them."""
        leaves = self.leaves() if leaves is None else np.asarray(leaves, np.int64)
        self.reserve(0, len(leaves))
        empty = np.zeros(0, np.int64)
        K.update_leaves(self.lo, self.hi, self.aniso, self.nin, self.nfl, self.slots, self.lum,
                        self.kind, self.aux, self.cnt, self.hkey, self.hvol, self.hnode,
                        self.hver, self.scale, self.prm, empty, np.zeros(0),
                        np.zeros((0, 4)), leaves)

    def throw(self, nb: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """Throw up to ``nb`` darts (one per highest-error leaf); returns (indices, pts)."""
        self.reserve(nb, 2 * nb + 2)
        out = np.empty(nb, np.int64)
        rec = np.zeros((nb, 3 + self.d))
        k = K.throw_darts(self.lo, self.hi, self.aniso, self.nin, self.nfl, self.slots,
                          self.pts, self.kind, self.cnt, self.hkey, self.hvol, self.hnode,
                          self.hver, self.scale, self.prm, nb, np.uint64(seed), out, rec,
                          self.dirty)
        idx = out[:k]
        self.fallback[idx] = rec[:k, 0].astype(np.int8)
        self.last_darts = rec[:k]
        return idx, self.pts[idx].copy()

    def store(self, idx: np.ndarray, rgb: np.ndarray, aux: np.ndarray | None) -> None:
        """Write the values of thrown darts and update the touched leaves."""
        from kdpar.samplers.kdpar.error import luminance
        self.rgb[idx] = rgb
        lum = luminance(rgb)
        a = aux if aux is not None else np.full((len(idx), 4), np.nan)
        touched = self.dirty[:int(self.cnt[K.C_DIRTY])].copy()
        self.reserve(0, len(touched))
        K.update_leaves(self.lo, self.hi, self.aniso, self.nin, self.nfl, self.slots, self.lum,
                        self.kind, self.aux, self.cnt, self.hkey, self.hvol, self.hnode,
                        self.hver, self.scale, self.prm, idx, lum, a, touched)

    # -- invariants ------------------------------------------------------------------------
    def leaf_of_samples(self) -> np.ndarray:
        """The leaf of every stored sample (-1 if none: an invariant violation)."""
        out = np.full(self.n_samples, -1, np.int64)
        for node in self.leaves(band=None):
            m = self.nin[node, K.NSAMP]
            out[self.slots[node, :m]] = node
        return out

    def check(self, tol: float = 1e-12) -> None:
        """Assert the invariants of the module docstring."""
        leaves = self.leaves(band=None)
        vol = np.prod(self.hi[leaves] - self.lo[leaves], axis=1).sum()
        root = np.prod(self.hi[0] - self.lo[0])
        assert abs(vol - root) <= tol * max(1.0, root), (vol, root)
        owner = self.leaf_of_samples()
        assert (owner >= 0).all(), "a sample is in no leaf"
        counts = np.bincount(owner, minlength=self.n_nodes)
        assert counts.sum() == self.n_samples, "a sample is in two leaves"
        p = self.pts[:self.n_samples]
        assert (p >= self.lo[owner]).all() and (p < self.hi[owner]).all(), "sample off leaf"
        assert (self.nin[leaves, K.NSAMP] <= self.capacity).all(), "leaf above capacity"
        inner = self.nin[:self.n_nodes, K.SPLIT] >= 0
        kids = self.nin[:self.n_nodes, K.LEFT][inner]
        band = self.nin[:self.n_nodes, K.BAND]
        assert (band[kids] >= band[inner]).all() and (band[kids + 1] >= band[inner]).all()
