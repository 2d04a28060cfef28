"""Section 4, the prepare stage: the whole space -> subspaces with budgets.

U_Omega uniform random samples in the root (drawn from the ``PREPARE`` stream), then
batches of darts (the Poisson/anisotropic machinery of section 5) into the highest-error
leaves of the global kd-tree, median-split above U_Omega, until the N_I initial samples of
eq. 1 are used. The leaves are the subspaces; eq. 9 gives their budgets and eq. 4 (with the
budget in place of U_Omega) the width d of their border bands.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from kdpar import sanitize, seeding
from kdpar.config import Config
from kdpar.dims import metric_scale
from kdpar.log import logger
from kdpar.oracle import Oracle
from kdpar.samplers.kdpar import _kernels as K
from kdpar.samplers.kdpar.base_layer import (
    base_spp,
    ids_in_pixels,
    points_of,
    prepare_ids,
    rows_in_chunks,
)
from kdpar.samplers.kdpar.budgets import initial_samples, subspace_budgets
from kdpar.samplers.kdpar.camera import camera_of
from kdpar.samplers.kdpar.evaluate import evaluate
from kdpar.samplers.kdpar.layout import REAL
from kdpar.samplers.kdpar.params import KdparParams, kernel_params
from kdpar.samplers.kdpar.poisson import log_poisson_radius
from kdpar.samplers.kdpar.rounds import rounds
from kdpar.samplers.kdpar.tree import Tree


@dataclass
class Prepared:
    """The result of the prepare stage: the global tree and the subspaces."""

    tree: Tree
    leaves: np.ndarray               # tree node of each subspace, in subspace-id order
    n_initial: int                   # N_I
    capacity: int                    # U_Omega used
    final: np.ndarray                # final real-sample count of each subspace
    raw_budgets: np.ndarray          # eq. 9 before clamping
    flat: bool
    border: np.ndarray               # d of each subspace (metric units)
    seconds: float
    sanitized: dict[str, int] = field(default_factory=dict)
    base: int = 0                    # b, base points per pixel (0: no base layer)
    base_counts: np.ndarray | None = None   # base points inside each subspace (budgets:
    #                                         base_pass: estimated by volume)
    prepare_ids: np.ndarray | None = None   # base id of each prepare sample (sample order)
    evaluations: int = 0                    # oracle evaluations of the prepare stage


def prepare(config: Config, oracle: Oracle) -> Prepared:
    """Run section 4 (see the module docstring)."""
    t0 = time.perf_counter()
    p: KdparParams = config.sampler
    dims = tuple(oracle.dimensions)
    d = len(dims)
    n_t = config.total_samples
    w, h = config.image.width, config.image.height
    ini = initial_samples(n_t, d, p.omega, p.M_c, p.prepare_capacity,
                          p.initial_fraction_min, p.initial_fraction_max)
    n_i, cap = ini.n_initial, ini.capacity
    if ini.shrunk:
        logger.warning("N_T = %d is too small for the %d subspaces of eq. 1 within the "
                       "%.0f %% cap of N_I: %d subspace%s (stats.json N_Delta, N_I_over_N_T)",
                       n_t, ini.n_delta_eq1, 100 * p.initial_fraction_max, ini.n_delta,
                       "" if ini.n_delta == 1 else "s")
    want_aux = p.wants_aux and oracle.provides_aux
    tdim = dims.index("t") if "t" in dims else -1
    prm = kernel_params(p, cap, w, h, camera_of(oracle), tdim, want_aux,
                        config.samples.spp)
    if not p.alpha_blend_prepare:
        prm = prm._replace(blend=False)           # eq. 6 with alpha = 1 in the global tree
    scale = metric_scale(dims, w, h, p.nonimage_extent)
    tree = Tree(np.zeros(d), np.ones(d), cap, scale, prm, n_samples=n_i + 16,
                n_nodes=4 * (n_i // max(cap // 2, 1)) + 16)
    counts = sanitize.empty_counts()
    b = base_spp(config.samples.spp, p.base_fraction, p.base_min, p.counts == "power_of_two")
    ids = None
    if b > 0:
        tree.a.snap[:2] = (w, h)        # subspaces of whole pixels, where the splits allow
        ids = prepare_ids(n_i, b, config.seed, w, h)
        pts = points_of(ids, b, config.seed, w, h, d)
        rgb, aux = evaluate(oracle, pts, want_aux, config.samples.strict, counts)
        tree.add_samples(pts, REAL, rgb, aux)
        tree.refresh()
    else:
        _initial_darts(tree, oracle, config, n_i, want_aux, counts)
    leaves = tree.leaves()
    vols = np.prod(tree.a.hi[leaves] - tree.a.lo[leaves], axis=1)
    if b > 0 and p.budgets == "base_pass":
        # the prelude evaluates every subspace's base points and replan takes eq. 9 from
        # them: here an estimate by volume serves (the prelude tasks' sizes, for the
        # schedule); counting them exactly meant generating all W H b base points in
        # this process (1.1 s of serial work at 1024 x 1024, 8 spp)
        initial = np.rint(vols * (b * w * h)).astype(np.int64)
    elif b > 0:
        initial = _base_counts(tree, leaves, b, config.seed, w, h, d)
    else:
        initial = tree.a.nsamp[leaves].astype(np.int64)
    # eq. 9 from eq. 5's errors (with budgets: base_pass the base pass replaces them)
    final, raw, flat = subspace_budgets(tree.a.err[leaves], vols, initial, n_t, cap,
                                         p.budget_volume_share)
    budget = final - initial
    border = np.zeros(len(leaves))
    logscale = float(np.log(scale).sum())
    for i, _leaf in enumerate(leaves):
        if budget[i] > 0 and p.border_extension:
            # eq. 4 with B_Delta in place of U_Omega
            border[i] = math.exp(log_poisson_radius(math.log(vols[i]) + logscale, d,
                                                    float(budget[i]), p.rho))
    return Prepared(tree, leaves, tree.n_samples, cap, final, raw, flat, border,
                    time.perf_counter() - t0, counts, b, initial if b > 0 else None, ids,
                    tree.n_samples)


def _initial_darts(tree: Tree, oracle: Oracle, config: Config, n_i: int, want_aux: bool,
                   counts: dict[str, int]) -> None:
    """The paper's §4: U_Omega uniform random samples, then darts into the worst leaves."""
    p: KdparParams = config.sampler
    rng = seeding.stream(config.seed, seeding.PREPARE)
    first = rng.random((min(tree.capacity, n_i), tree.d))
    rgb, aux = evaluate(oracle, first, want_aux, config.samples.strict, counts)
    tree.add_samples(first, REAL, rgb, aux)
    tree.refresh()
    rounds(tree, n_i - len(first), p.batch_size, rng, oracle, want_aux, config.samples.strict,
           counts, stop_when_empty=True)


def _base_counts(tree: Tree, leaves: np.ndarray, b: int, seed: int, w: int, h: int,
                 d: int) -> np.ndarray:
    """How many base points fall into each subspace (generated in row chunks)."""
    slot = np.full(tree.n_nodes, -1, np.int64)
    slot[leaves] = np.arange(len(leaves))
    out = np.zeros(len(leaves), np.int64)
    for y0, y1 in rows_in_chunks(h, w, b):
        pts = points_of(ids_in_pixels(0, w, y0, y1, b, w), b, seed, w, h, d)
        node = np.empty(len(pts), np.int64)
        K.locate(tree.a, pts, node)
        out += np.bincount(slot[node], minlength=len(leaves))
    return out

