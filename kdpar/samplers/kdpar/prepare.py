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
from dataclasses import asdict, dataclass, field, is_dataclass

import numpy as np

from kdpar import sanitize, seeding
from kdpar.config import Config
from kdpar.dims import metric_scale
from kdpar.oracle import Oracle
from kdpar.samplers.kdpar import _kernels as K
from kdpar.samplers.kdpar.budgets import initial_samples, subspace_budgets
from kdpar.samplers.kdpar.params import KdparParams, kernel_params
from kdpar.samplers.kdpar.poisson import log_poisson_radius
from kdpar.samplers.kdpar.tree import Tree

LENS_MAPPINGS = ("concentric",)


def camera_of(oracle: Oracle) -> dict | None:
    """The oracle's thin lens (the optional ``camera_info`` extension of :mod:`kdpar.oracle`).

    ``camera_info`` may be a :class:`~kdpar.oracle.CameraInfo` or a dict with its fields
    (``focal_length_px``, ``focus_distance``, ``lens_radius``, ``lens_mapping``). Returns a
    dict, or ``None`` when the oracle has none (then F_dep is 1 and there is no lens shear).
    """
    info = getattr(oracle, "camera_info", None)
    if info is None:
        return None
    if is_dataclass(info):
        info = asdict(info)
    info = dict(info)
    missing = {"focal_length_px", "focus_distance"} - set(info)
    if missing:
        raise ValueError(f"camera_info lacks {sorted(missing)}")
    info.setdefault("lens_radius", 0.0)
    info.setdefault("lens_mapping", "concentric")
    return info


def evaluate(oracle: Oracle, pts: np.ndarray, want_aux: bool, strict: bool,
             counts: dict[str, int]) -> tuple[np.ndarray, np.ndarray | None]:
    """RGB and, with ``want_aux``, the ``(n, 4)`` depth+velocity of ``pts`` (sanitised)."""
    res, c = sanitize.evaluate(oracle, pts, want_aux=want_aux, strict=strict)
    sanitize.add_counts(counts, c)
    aux = None
    if want_aux and res.depth is not None:
        aux = np.full((len(pts), 4), np.nan)
        aux[:, 0] = res.depth
        if res.velocity is not None:
            aux[:, 1:] = res.velocity
    return np.asarray(res.rgb, np.float64), aux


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


def prepare(config: Config, oracle: Oracle) -> Prepared:
    """Run section 4 (see the module docstring)."""
    t0 = time.perf_counter()
    p: KdparParams = config.sampler
    dims = tuple(oracle.dimensions)
    d = len(dims)
    n_t = config.total_samples
    w, h = config.image.width, config.image.height
    n_i, cap = initial_samples(n_t, d, p.omega, p.M_c, p.prepare_capacity,
                               p.initial_fraction_min, p.initial_fraction_max,
                               p.min_subspaces)
    want_aux = p.wants_aux and oracle.provides_aux
    tdim = dims.index("t") if "t" in dims else -1
    prm = kernel_params(p, cap, w, h, camera_of(oracle), tdim, want_aux,
                        config.samples.spp)
    if not p.alpha_blend_prepare:
        prm[K.P_BLEND] = 0.0                      # eq. 6 with alpha = 1 in the global tree
    scale = metric_scale(dims, w, h, p.nonimage_extent)
    rng = seeding.stream(config.seed, seeding.PREPARE)
    tree = Tree(np.zeros(d), np.ones(d), cap, scale, prm, n_samples=n_i + 16,
                n_nodes=4 * (n_i // max(cap // 2, 1)) + 16)
    counts = sanitize.empty_counts()
    first = rng.random((min(cap, n_i), d))
    rgb, aux = evaluate(oracle, first, want_aux, config.samples.strict, counts)
    tree.add_samples(first, K.REAL, rgb, aux)
    tree.refresh()
    left = n_i - len(first)
    while left > 0:
        nb = min(p.batch_size, left)
        idx, pts = tree.throw(nb, int(rng.integers(0, 2**63)))
        if len(idx) == 0:
            break
        rgb, aux = evaluate(oracle, pts, want_aux, config.samples.strict, counts)
        tree.store(idx, rgb, aux)
        left -= len(idx)
    leaves = tree.leaves()
    vols = np.prod(tree.hi[leaves] - tree.lo[leaves], axis=1)
    initial = tree.nin[leaves, K.NSAMP].astype(np.int64)
    final, raw, flat = subspace_budgets(tree.nfl[leaves, K.ERR], vols, initial, n_t, cap,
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
                    time.perf_counter() - t0, counts)


def band_boxes(lo: np.ndarray, hi: np.ndarray, ext_lo: np.ndarray,
               ext_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Disjoint boxes whose union is the band ``ext box - box``, in face-split order.

    Dimension k contributes ``{x_k < lo_k}`` and ``{x_k >= hi_k}`` with dimensions before k
    inside the box and after k over the extended box: exactly the band leaves that the
    face splits of :func:`kdpar.samplers.kdpar.refine.split_faces` create.
    """
    d = len(lo)
    blo, bhi = [], []
    cur_lo, cur_hi = ext_lo.copy(), ext_hi.copy()
    for k in range(d):
        if ext_lo[k] < lo[k]:
            a, b = cur_lo.copy(), cur_hi.copy()
            b[k] = lo[k]
            blo.append(a)
            bhi.append(b)
            cur_lo[k] = lo[k]
        if ext_hi[k] > hi[k]:
            a, b = cur_lo.copy(), cur_hi.copy()
            a[k] = hi[k]
            blo.append(a)
            bhi.append(b)
            cur_hi[k] = hi[k]
    return np.array(blo).reshape(-1, d), np.array(bhi).reshape(-1, d)
