"""Section 5, refine: one subspace -> its samples and sub kd-tree.

The sub-tree's root is the subspace box extended by the border d (eq. 4 with the budget,
§5.4), clipped to the unit cube. It is first split on the box's faces, so no leaf straddles
the border; the band leaves are filled up front with location-only fake samples at the
subspace's expected final density (Poisson darts of radius d), plus the initial samples of
other subspaces that fall there. Then rounds of B darts go into the highest-error inner
leaves (one oracle call per round) until the budget is used. Everything is drawn from the
subspace's own stream ``stream(seed, RENDER, id)``: the result depends on (config, task)
only.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from kdpar import sanitize, seeding
from kdpar.config import Config
from kdpar.dims import metric_scale
from kdpar.oracle import Oracle
from kdpar.samplers.base import Task
from kdpar.samplers.kdpar.base_layer import ids_in_pixels, points_of
from kdpar.samplers.kdpar.borders import band_boxes, extended_box, split_faces
from kdpar.samplers.kdpar.camera import camera_of
from kdpar.samplers.kdpar.evaluate import evaluate
from kdpar.samplers.kdpar.layout import LOCATION, REAL
from kdpar.samplers.kdpar.params import KdparParams, kernel_params
from kdpar.samplers.kdpar.rounds import rounds
from kdpar.samplers.kdpar.tree import Tree

BASE_BATCH = 65536


def base_points(task: Task, ext_lo: np.ndarray, ext_hi: np.ndarray, w: int, h: int, d: int,
                seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The base points of the subspace still to evaluate (its own, but for those the prepare
    stage evaluated) and its neighbours' inside the border band (location only)."""
    b = int(task.data["base"])
    lo, hi = np.asarray(task.data["lo"]), np.asarray(task.data["hi"])
    x0, x1 = int(math.floor(ext_lo[0] * w)), int(math.ceil(ext_hi[0] * w))
    y0, y1 = int(math.floor(ext_lo[1] * h)), int(math.ceil(ext_hi[1] * h))
    ids = ids_in_pixels(x0, min(x1, w), y0, min(y1, h), b, w)
    pts = points_of(ids, b, seed, w, h, d)
    inside = np.all((pts >= lo) & (pts < hi), axis=1)
    near = np.all((pts >= ext_lo) & (pts < ext_hi), axis=1) & ~inside
    mine = inside & ~np.isin(ids, task.data["prepare_ids"], assume_unique=True)
    return pts[mine], pts[near]


@dataclass
class Refined:
    tree: Tree
    inner_root: int
    evaluations: int
    fake: int
    seconds: float
    sanitized: dict[str, int] = field(default_factory=dict)


def refine(config: Config, task: Task, oracle: Oracle) -> Refined:
    """Run section 5 on one subspace (see the module docstring)."""
    t0 = time.perf_counter()
    p: KdparParams = config.sampler
    dims = tuple(oracle.dimensions)
    w, h = config.image.width, config.image.height
    data = task.data
    want_aux = p.wants_aux and oracle.provides_aux
    tdim = dims.index("t") if "t" in dims else -1
    prm = kernel_params(p, p.refine_capacity, w, h, camera_of(oracle), tdim, want_aux,
                        config.samples.spp)
    scale = metric_scale(dims, w, h, p.nonimage_extent)
    rng = seeding.stream(config.seed, seeding.RENDER, task.id)
    lo, hi = np.asarray(data["lo"]), np.asarray(data["hi"])
    ext_lo, ext_hi = extended_box(task, scale)
    budget = int(data["budget"])
    est = int(data["final"]) + len(data["band_points"]) + 64
    tree = Tree(ext_lo, ext_hi, p.refine_capacity, scale, prm, n_samples=est, n_nodes=est // 2)
    tree.a.ideal[0] = float(data["ideal"])            # the global leaf's ideal value (eq. 6)
    inner = split_faces(tree, lo, hi)
    tree.add_samples(np.asarray(data["points"]), REAL, np.asarray(data["rgb"]),
                     data.get("aux"))
    fake = 0
    counts = sanitize.empty_counts()
    evaluations = 0
    if data.get("base", 0):
        own, band = base_points(task, ext_lo, ext_hi, w, h, len(dims), config.seed)
        for k in range(0, len(own), BASE_BATCH):
            pts = own[k:k + BASE_BATCH]
            rgb, aux = evaluate(oracle, pts, want_aux, config.samples.strict, counts)
            tree.add_samples(pts, REAL, rgb, aux)
            evaluations += len(pts)
        if len(band):
            tree.add_samples(band, LOCATION)
        n_band = len(band)
    else:
        n_band = len(data["band_points"])
    if len(data["band_points"]):
        tree.add_samples(np.asarray(data["band_points"]), LOCATION)
    blo, bhi = band_boxes(lo, hi, ext_lo, ext_hi)
    if len(blo):
        bvol = np.prod(bhi - blo, axis=1)
        density = int(data["final"]) / float(np.prod(hi - lo))
        fake = max(0, int(round(density * bvol.sum())) - n_band)
        if fake:
            tree.fill_band(blo, bhi, fake, float(data["border"]),
                           int(rng.integers(0, 2**63)))
    tree.refresh()
    evaluations += rounds(tree, budget, p.batch_size, rng, oracle, want_aux,
                          config.samples.strict, counts, task.id)
    return Refined(tree, inner, evaluations, fake, time.perf_counter() - t0, counts)
