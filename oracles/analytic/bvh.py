"""Bounding volume hierarchies over triangles, as flat arrays.

Each mesh object gets its own binned-SAH BVH (:func:`_kernels.build_bvh`, leaves of at
most ``LEAF_SIZE`` triangles) so that it can move with its own velocity; the meshes' nodes
and triangles are concatenated. Invariants (checked by the tests): every node's box holds
its children's boxes and its triangles; the leaves of a mesh cover each of its triangles
exactly once; children follow their parent (``left > parent``); no node lies deeper than
``MAX_DEPTH`` (the traversal stack), because the builder switches from SAH to median
splits where an SAH split could go deeper.

The BVH of a mesh of at least ``CACHE_MIN_TRIANGLES`` triangles is cached on disk under
``$XDG_CACHE_HOME/kdpar/bvh`` (:mod:`.diskcache`), keyed by the sha256 of the triangles'
bytes, the build parameters and the builder's source code: a worker that renders the
same mesh again loads it instead of building it (dragon_dof: see docs/tracer.md,
"Start-up of a worker"). A cached BVH is the very arrays a build returns, so images do
not depend on the cache. The records a mesh's BVH yields (:func:`mesh_records`) have a
cache of their own, keyed without the triangles (:mod:`.meshrecords`): on a hit neither
this cache nor the mesh is read.
"""

from __future__ import annotations

import functools
import hashlib

import numpy as np

from kdpar.log import logger
from oracles.analytic import _kernels
from oracles.analytic.diskcache import atomic_write, cache_dir, code_digest
from oracles.analytic.layout import NODE, TRIANGLE

LEAF_SIZE = 4
N_BINS = 16
# the traversal stack holds at most `depth` nodes (one pending sibling per level and two
# children); a margin of two
MAX_DEPTH = _kernels.STACK_SIZE - 2
CACHE_MIN_TRIANGLES = 20_000


def triangle_rows(tri: np.ndarray, material: np.ndarray) -> np.ndarray:
    """TRIANGLE records (v0, e1, e2, unit normal, material) of triangles ``(n, 3, 3)``."""
    v0 = tri[:, 0]
    e1 = tri[:, 1] - v0
    e2 = tri[:, 2] - v0
    n = np.cross(e1, e2)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    rows = np.zeros(len(tri), TRIANGLE)
    rows["v0"], rows["e1"], rows["e2"], rows["normal"] = v0, e1, e2, n
    rows["material"] = material
    return rows


def build(tri: np.ndarray, cache: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """BVH over triangles ``(n, 3, 3)``: (perm, NODE records (m,)); from the disk cache
    when ``cache`` and the mesh has at least ``CACHE_MIN_TRIANGLES`` triangles."""
    tri = np.ascontiguousarray(tri, dtype=np.float64)
    entry = cache_file(tri) if cache and len(tri) >= CACHE_MIN_TRIANGLES else None
    arrays = load_entry(entry, len(tri)) if entry is not None else None
    if arrays is None:
        lo = np.ascontiguousarray(tri.min(axis=1))
        hi = np.ascontiguousarray(tri.max(axis=1))
        arrays = _kernels.build_bvh(lo, hi, LEAF_SIZE, N_BINS, MAX_DEPTH)
        if entry is not None:
            save_entry(entry, arrays)
    perm, bounds, links = arrays
    nodes = np.zeros(len(bounds), NODE)
    nodes["lo"], nodes["hi"] = bounds[:, :3], bounds[:, 3:]
    nodes["first"], nodes["count"] = links[:, 0], links[:, 1]
    return perm, nodes


@functools.cache
def builder_digest() -> str:
    """sha256 of the builder's code (the kernels and this function's caller)."""
    return code_digest(_kernels.build_bvh, _kernels.sah_split, _kernels.median_split,
                       _kernels.halving_levels, build)


def cache_file(tri: np.ndarray):
    h = hashlib.sha256(f"{LEAF_SIZE} {N_BINS} {MAX_DEPTH} {builder_digest()} {tri.shape}"
                       .encode())
    h.update(tri.data)
    return cache_dir("bvh") / f"{h.hexdigest()[:32]}.npz"


def load_entry(path, n: int):
    """(perm, bounds, links) of a cache entry, or None if missing or not a BVH of n."""
    try:
        with np.load(path) as z:
            perm, bounds, links = z["perm"], z["bounds"], z["links"]
    except (OSError, ValueError, KeyError):
        return None
    m = len(bounds)
    if (perm.shape != (n,) or bounds.shape != (m, 6) or links.shape != (m, 2) or m < 1
            or perm.min() < 0 or perm.max() >= n):
        return None
    return perm, bounds, links


def save_entry(path, arrays) -> None:
    perm, bounds, links = arrays
    try:
        atomic_write(path, lambda f: np.savez(f, perm=perm, bounds=bounds, links=links))
    except OSError as exc:  # a read-only or full cache only costs the next build
        logger.debug("BVH cache not written (%s): %s", path, exc)


def mesh_records(tri: np.ndarray, material: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TRIANGLE rows (in BVH order) and NODE records of one mesh's triangles ``(n, 3, 3)``
    with per-triangle ``material``; node links index this mesh's own rows and nodes."""
    perm, nodes = build(tri)
    return triangle_rows(tri[perm], material[perm]), nodes


def build_scene_bvh(meshes: list[tuple[np.ndarray, np.ndarray]]):
    """Concatenated triangle rows and BVH nodes of the ``meshes`` (each its
    :func:`mesh_records`; their node links are moved in place), and each mesh's (root
    node, first triangle, triangle count)."""
    tris, all_nodes, spans = [], [], []
    n_tri = 0
    n_node = 0
    for rows, nodes in meshes:
        inner = nodes["count"] == 0
        nodes["first"] += np.where(inner, n_node, n_tri)
        tris.append(rows)
        all_nodes.append(nodes)
        spans.append((n_node, n_tri, len(rows)))
        n_tri += len(rows)
        n_node += len(nodes)
    if not tris:
        return np.zeros(0, TRIANGLE), np.zeros(1, NODE), spans
    return np.concatenate(tris), np.concatenate(all_nodes), spans
