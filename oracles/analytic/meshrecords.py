"""A mesh object's records, cached on disk: its TRIANGLE rows in BVH order and its NODE
records, as :func:`oracles.analytic.bvh.mesh_records` computes them.

Building them is most of an analytic oracle's set-up on a large mesh, and every process
of a render builds its own oracle (the main process and each worker): on dragon_dof
(262 144 triangles) 0.25-0.30 s of the 0.32 s a build took went to reading the generated
mesh, placing it in world space, hashing its triangles for the BVH cache, gathering them
in BVH order and writing their records. A mesh of at least
:data:`~oracles.analytic.bvh.CACHE_MIN_TRIANGLES` triangles therefore keeps its records
under ``$XDG_CACHE_HOME/kdpar/mesh_records`` (:mod:`.diskcache`), keyed by what decides
them without computing them: the mesh object's fields (file or generator, placement,
material index), the bytes of its mesh file (a regular file only; not ``.gltf``, whose
geometry may sit in other files), the source files of the modules that compute them, the
code of the functions that do as it is at the call (a test that replaces one gets an
entry of its own), and the numpy (and, for a file, trimesh) version. A hit loads two
``.npy`` files (about 20 ms) and views them with the exact record types, so the tracer's
kernels see the same types and images do not depend on the cache
(tests/test_analytic_meshrecords.py).
A missing, broken or mismatched entry is recomputed (its errors, a bad mesh's, are raised
then) and rewritten.
"""

from __future__ import annotations

import functools
import hashlib
import json
import types
from pathlib import Path

import numpy as np

from kdpar.errors import UserError
from kdpar.log import logger
from oracles.analytic import bvh, layout
from oracles.analytic.diskcache import atomic_write, cache_dir
from oracles.analytic.meshes import mesh_path

# the modules whose code decides a mesh's records (placement, checks, BVH, record layout)
_MODULES = ("oracles.analytic.meshes", "oracles.analytic.meshgen", "oracles.analytic.bvh",
            "oracles.analytic._kernels", "oracles.analytic.layout", "oracles.analytic.scene",
            __name__)


@functools.cache
def code_version() -> str:
    """sha256 of the source files of :data:`_MODULES` and numpy's version."""
    import importlib

    h = hashlib.sha256(np.__version__.encode())
    for name in _MODULES:
        h.update(Path(importlib.import_module(name).__file__).read_bytes())
    return h.hexdigest()


# mesh files whose geometry is all in the file itself (a .gltf may keep it in .bin files)
SELF_CONTAINED = {".ply", ".stl", ".off", ".obj", ".glb"}


def live_code() -> str:
    """sha256 of the code of the functions that compute the records, as they are now
    (their code objects: :func:`.diskcache.code_digest`'s ``inspect.getsource`` took about
    45-75 ms a process for the BVH and mesh caches, most of what a hit saves)."""
    from oracles.analytic import _kernels, meshgen
    from oracles.analytic import oracle as analytic_oracle

    h = hashlib.sha256()
    for fn in (bvh.mesh_records, bvh.build, bvh.triangle_rows, _kernels.build_bvh,
               analytic_oracle.mesh_triangles, meshgen.cached_knot, meshgen.knot):
        _add_code(h, getattr(fn, "py_func", fn).__code__)
    return h.hexdigest()


def _add_code(h, code: types.CodeType) -> None:
    """Feed ``code`` to ``h``: its bytecode, names and constants, nested code too
    (``marshal.dumps`` is not stable: its output follows reference counts)."""
    h.update(code.co_code)
    h.update(repr((code.co_names, code.co_varnames, code.co_freevars)).encode())
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            _add_code(h, const)
        else:
            h.update(repr(const).encode())


def entry_key(obj, index: int, material: int, scene_path: Path) -> str | None:
    """The cache key of mesh object ``obj`` (the scene's ``objects[index]``) with material
    index ``material``, or None when it is not to be cached (a file that is not a
    regular, readable, self-contained mesh file: the build then reports what is wrong)."""
    inputs = {"object": obj.model_dump(mode="json"), "material": material,
              "code": code_version(), "functions": live_code(),
              "bvh": [bvh.LEAF_SIZE, bvh.N_BINS, bvh.MAX_DEPTH]}
    if obj.generator is None:
        from importlib.metadata import version

        try:
            path = mesh_path(obj, index, scene_path)    # a pipe or a device: UserError
            if path.suffix.lower() not in SELF_CONTAINED:
                return None
            with open(path, "rb") as f:
                inputs["file"] = hashlib.file_digest(f, "sha256").hexdigest()
            inputs["suffix"] = path.suffix.lower()
            inputs["trimesh"] = version("trimesh")
        except (UserError, OSError, ValueError):
            return None
    text = json.dumps(inputs, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _paths(key: str) -> tuple[Path, Path]:
    folder = cache_dir("mesh_records")
    return folder / f"{key}.tris.npy", folder / f"{key}.nodes.npy"


def _as_records(arr: np.ndarray, dtype: np.dtype) -> np.ndarray | None:
    if arr.ndim != 1 or arr.dtype.descr != dtype.descr:
        return None
    return np.ascontiguousarray(arr).view(dtype)


def load(key: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The (rows, nodes) of entry ``key``, or None if missing or not a mesh's records."""
    tris_path, nodes_path = _paths(key)
    try:
        rows = _as_records(np.load(tris_path, allow_pickle=False), layout.TRIANGLE)
        nodes = _as_records(np.load(nodes_path, allow_pickle=False), layout.NODE)
    except (OSError, ValueError, EOFError):
        return None
    if rows is None or nodes is None or len(rows) == 0 or len(nodes) == 0:
        return None
    first, count = nodes["first"], nodes["count"]
    leaf = count > 0
    inner = ~leaf
    # a leaf's triangles lie in the rows; an inner node's children (first, first + 1)
    # follow it (so no cycle) and lie in the nodes; every row is in one leaf
    if ((count < 0).any() or (first < 0).any() or (first[leaf] + count[leaf] > len(rows)).any()
            or (first[inner] <= np.flatnonzero(inner)).any()
            or (first[inner] + 1 >= len(nodes)).any() or count.sum() != len(rows)):
        return None
    return rows, nodes


def save(key: str, rows: np.ndarray, nodes: np.ndarray) -> None:
    """Write entry ``key`` (nodes first: a reader needs both)."""
    tris_path, nodes_path = _paths(key)
    try:
        atomic_write(nodes_path, lambda f: np.save(f, nodes, allow_pickle=False))
        atomic_write(tris_path, lambda f: np.save(f, rows, allow_pickle=False))
    except OSError as exc:  # a read-only or full cache only costs the next build
        logger.debug("mesh records not cached (%s): %s", tris_path, exc)


def cached_records(obj, index: int, material: int, scene_path: Path, triangles
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The (rows, nodes) of mesh object ``obj`` (``objects[index]``): from the cache, or from
    ``triangles()`` (its world-space triangles (n, 3, 3)) through
    :func:`~oracles.analytic.bvh.mesh_records`, then cached when the mesh is large. New
    arrays each call (the scene's flatten moves their node links in place)."""
    key = entry_key(obj, index, material, scene_path)
    found = load(key) if key is not None else None
    if found is not None:
        return found
    tri = triangles()
    rows, nodes = bvh.mesh_records(tri, np.full(len(tri), material, dtype=np.int64))
    if key is not None and len(tri) >= bvh.CACHE_MIN_TRIANGLES:
        save(key, rows, nodes)
    return rows, nodes
