"""kdpar's kd-tree: invariants after prepare and after every refine round (property-based),
the Poisson property of accepted darts, and the final split to one sample per leaf."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kdpar.samplers.kdpar import _kernels as K
from kdpar.samplers.kdpar.layout import REAL
from kdpar.samplers.kdpar.params import KdparParams, kernel_params
from kdpar.samplers.kdpar.tree import Tree


def integrand(pts: np.ndarray) -> np.ndarray:
    """An edge plus a ramp, as RGB."""
    v = np.where(pts[:, 0] < 0.4 + 0.2 * pts[:, 1], 1.0, 0.05) + 0.1 * pts[:, -1]
    return np.repeat(v[:, None], 3, axis=1)


def make_tree(d: int, cap: int, params: KdparParams, n0: int, seed: int,
              w: int = 32, h: int = 32) -> tuple[Tree, np.random.Generator]:
    prm = kernel_params(params, cap, w, h, None, -1, False)
    scale = np.full(d, params.nonimage_extent)
    scale[:2] = (w, h)
    tree = Tree(np.zeros(d), np.ones(d), cap, scale, prm)
    rng = np.random.default_rng(seed)
    pts = rng.random((n0, d))
    tree.add_samples(pts, REAL, integrand(pts))
    tree.refresh()
    return tree, rng


def poisson_violations(tree: Tree, idx: np.ndarray, rec: np.ndarray) -> int:
    """Accepted darts closer than their radius (in their metric) to an earlier sample."""
    bad = 0
    for k, s in enumerate(idx):
        if rec[k, 0] != 0:
            continue
        r, c, u = rec[k, 1], rec[k, 2], rec[k, 4:]
        e = (tree.a.pts[:s] - tree.a.pts[s]) * tree.scale
        d2 = (e * e).sum(axis=1) - c * (e @ u) ** 2
        if len(d2) and d2.min() < r * r * (1 - 1e-9):
            bad += 1
    return bad


@settings(max_examples=12, deadline=None)
@given(d=st.integers(2, 7), cap=st.integers(2, 12), batch=st.integers(1, 40),
       seed=st.integers(0, 2**31), aniso=st.sampled_from([0.0, 0.5, 2.0]))
def test_invariants_every_round_and_poisson(d, cap, batch, seed, aniso):
    params = KdparParams(anisotropy=aniso, batch_size=batch)
    tree, rng = make_tree(d, cap, params, 3 * cap + 1, seed)
    tree.check()
    thrown = 0
    for _ in range(12):
        idx, pts = tree.throw(batch, int(rng.integers(0, 2**63)))
        assert len(idx) == batch or tree.count("heap") == 0
        assert poisson_violations(tree, idx, tree.last_darts) == 0
        # darts land inside the leaf they were thrown into, which is inside the root
        assert ((pts >= 0) & (pts < 1)).all()
        tree.store(idx, integrand(pts), None)
        tree.check()
        thrown += len(idx)
    assert tree.n_samples == 3 * cap + 1 + thrown
    assert (tree.a.kind[:tree.n_samples] == REAL).all()
    fb = int(tree.a.fallback[:tree.n_samples].sum())
    assert fb == tree.count("fallback")
    # the final split leaves exactly one sample per leaf, still tiling the root
    tree.reserve(0, 2 * tree.n_samples)
    K.final_split(tree.a, tree.scale)
    tree.check()
    leaves = tree.leaves(band=None)
    assert (tree.a.nsamp[leaves] == 1).all()
    assert len(leaves) == tree.n_samples


def nearest(tree: Tree, s: int, c: float, u: np.ndarray) -> float:
    """Brute force: the metric distance from sample ``s`` to its nearest earlier sample."""
    e = (tree.a.pts[:s] - tree.a.pts[s]) * tree.scale
    d2 = (e * e).sum(axis=1) - c * (e @ u) ** 2
    return float(np.sqrt(max(d2.min(), 0.0))) if len(d2) else np.inf


@settings(max_examples=10, deadline=None)
@given(d=st.integers(2, 7), seed=st.integers(0, 2**31), aniso=st.sampled_from([0.0, 2.0]),
       mode=st.sampled_from(["poisson", "best_candidate"]))
def test_dart_distances_and_poisson_statistics_are_exact(d, seed, aniso, mode):
    """Every dart records its true distance to the nearest earlier sample (brute force):
    a passing Poisson dart records r (it searched within r only) and is at least r away;
    a fallback dart and a best-candidate dart record their distance (a best candidate
    capped at 2 r). ``fallback`` counts the darts below r, ``rejected`` the candidates
    below r (each dart at least one for a fallback), and the tree's min_distance_ratio is
    the least distance / r."""
    params = KdparParams(anisotropy=aniso, dart_mode=mode, dart_tries=4, batch_size=16)
    tree, rng = make_tree(d, 6, params, 40, seed)
    ratios, below, thrown = [], 0, 0
    for _ in range(6):
        idx, _ = tree.throw(16, int(rng.integers(0, 2**63)))
        rec = tree.last_darts
        for k, s in enumerate(idx):
            r, c, dist, u = rec[k, 1], rec[k, 2], rec[k, 3], rec[k, 4:]
            true = nearest(tree, s, c, u)
            if mode == "poisson" and rec[k, 0] == 0:
                assert dist == r and true >= r * (1 - 1e-9)
            else:
                assert np.isclose(dist, min(true, 2 * r if mode == "best_candidate" else r),
                                  rtol=1e-9, atol=1e-12)
            assert (rec[k, 0] == 1) == (dist < r)
            ratios.append(dist / r)
            below += dist < r
        thrown += len(idx)
        tree.store(idx, integrand(tree.a.pts[idx]), None)
    assert tree.darts == thrown and tree.count("fallback") == below
    assert tree.count("rejected") >= below
    assert tree.min_distance_ratio == min(ratios)


def test_bulk_insert_splits_at_capacity_and_heap_orders_errors():
    params = KdparParams()
    tree, _ = make_tree(3, 8, params, 500, 3)
    tree.check()
    leaves = tree.leaves()
    assert (tree.a.nsamp[leaves] <= 8).all() and len(leaves) >= 500 // 8
    # the heap pops the highest error first (among live entries)
    errs = tree.a.err[leaves]
    idx, _ = tree.throw(1, 1)
    owner = tree.leaf_of_samples()[idx[0]]
    parent = tree.a.parent[owner]
    hit = owner if tree.a.fresh[owner] == 0 and owner in leaves else parent
    assert tree.a.err[hit] == errs.max()


def _tree_arrays(tree: Tree) -> tuple:
    n = tree.n_nodes
    a = tree.a
    return (n, a.split_dim[:n].tolist(), a.split_val[:n].tolist(), a.nsamp[:n].tolist(),
            [a.slots[k, :a.nsamp[k]].tolist() for k in range(n)])


@settings(max_examples=8, deadline=None)
@given(d=st.integers(2, 5), cap=st.integers(2, 12), seed=st.integers(0, 2**31))
def test_finger_and_hinted_inserts_build_the_root_descents_tree(d, cap, seed):
    """A bulk insert starts each descent from the last sample's leaf (up to a node holding
    the next one), a hinted insert from the given node: both build exactly the tree of a
    descent from the root for every sample (one insert per call)."""
    rng = np.random.default_rng(seed)
    pts = rng.random((60 * cap, d))
    # grid-snapped coordinates too (ties with split planes), and pixel-ordered runs
    pts[: 20 * cap, :2] = np.floor(pts[: 20 * cap, :2] * 8) / 8
    pts[20 * cap:40 * cap] = pts[20 * cap:40 * cap][np.lexsort(pts[20 * cap:40 * cap, :2].T)]
    params = KdparParams()
    prm = kernel_params(params, cap, 8, 8, None, -1, False)
    scale = np.full(d, params.nonimage_extent)
    scale[:2] = (8, 8)
    one, bulk, hinted = (Tree(np.zeros(d), np.ones(d), cap, scale, prm) for _ in range(3))
    for p in pts:
        one.add_samples(p[None], REAL, integrand(p[None]))
    bulk.add_samples(pts, REAL, integrand(pts))
    half = len(pts) // 2
    hinted.add_samples(pts[:half], REAL, integrand(pts[:half]))
    hint = np.empty(len(pts) - half, np.int64)
    K.locate(hinted.a, pts[half:], hint)          # the leaves before the inserts split them
    hinted.add_samples(pts[half:], REAL, integrand(pts[half:]), hint=hint)
    assert _tree_arrays(bulk) == _tree_arrays(one)
    assert _tree_arrays(hinted) == _tree_arrays(one)
    bulk.check()


def test_anisotropic_vector_construction_rule():
    # §5.3 as DESIGN.md reads it: child = parent + sign * min(|e_c - e_p| / e_p, 1) * unit
    # vector from the parent's centre to the child's (sign + when the child's error is larger)
    params = KdparParams(anisotropy=1.0)
    tree, rng = make_tree(2, 4, params, 4, 2)
    root_err = tree.a.err[0]
    tree.add_samples(np.array([[0.9, 0.5]]), REAL, integrand(np.array([[0.9, 0.5]])))
    c = tree.a.left[0]
    assert c > 0
    tree.refresh()
    for ch in (c, c + 1):
        a = tree.a
        e = 0.5 * ((a.lo[ch] + a.hi[ch]) - (a.lo[0] + a.hi[0])) * tree.scale
        sign = 1.0 if a.err[ch] > root_err else -1.0
        length = min(abs(a.err[ch] - root_err) / root_err, 1.0)
        assert np.allclose(a.aniso[ch], sign * length * e / np.linalg.norm(e))
    # after many rounds the vectors stay finite and capped
    for _ in range(20):
        idx, pts = tree.throw(16, int(rng.integers(0, 2**63)))
        tree.store(idx, integrand(pts), None)
    a = tree.a.aniso[tree.leaves()]
    assert np.isfinite(a).all()
    assert (np.linalg.norm(a, axis=1) <= params.max_stretch + 1e-12).all()
    # strength 0 gives the isotropic sampler (no stretch recorded)
    iso = KdparParams(anisotropic=False)
    tree, rng = make_tree(2, 4, iso, 64, 5)
    idx, pts = tree.throw(16, 7)
    assert (tree.last_darts[:, 2] == 0).all()
