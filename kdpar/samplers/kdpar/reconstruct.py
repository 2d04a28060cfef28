"""Section 6, reconstruct: one refined subspace -> its sub-image.

1. Every inner leaf is split until it holds one sample (geometry only; children keep the
   error and anisotropic vector of their parent), along the longest dimension of a metric
   in which non-image dimensions span ``final_split_extent`` pixels (eq. 10 integrates them
   out, so a split along x or y localises a value in the image, one along t does not).
   Band leaves are clipped away.
2. Noise removal (§6.1, after DeCoro et al.): each real sample leads a group with its k
   nearest neighbours (sampling metric). The group's variance is the mean absolute
   difference of its members from the group mean; the leader is an outlier when its own
   difference exceeds ``tau`` times that variance *and* ``floor * (m + eps0)``, ``m`` the
   mean of the other members (the relative floor leaves flat and merely bright regions
   alone: with the leader in its own group the ratio test alone is bounded by (k + 1) / 2,
   so it cannot tell a firefly from a lone sample on an edge). An outlier's region takes the
   value of the adjacent leaf of its sibling subtree (the leaf merges with its brother), or
   the mean of its neighbours when that leaf is an outlier too.
3. eq. 10: each leaf adds value x (unit-cube volume inside each pixel's column) x W H; the
   weight channel gets the same coverage, so each pixel's weights sum to 1 over all
   subspaces. Optionally (``sheared``, §6.2 after Lehtinen et al.) a leaf is spread along
   its motion path over its time extent (with velocity) and over the pixels where its
   scene point appears for the lens positions it spans, its circle of confusion (with
   depth and the oracle's ``camera_info``, ``shear_lens``).
"""

from __future__ import annotations

import math

import numpy as np

from kdpar.config import Config
from kdpar.lens import concentric_disk_array
from kdpar.samplers.kdpar import _kernels as K
from kdpar.samplers.kdpar.camera import LENS_MAPPINGS
from kdpar.samplers.kdpar.layout import Leaves, Shear, SubImage
from kdpar.samplers.kdpar.params import KdparParams
from kdpar.samplers.kdpar.tree import Tree


def find_outliers(pts_metric: np.ndarray, lum: np.ndarray, k: int, tau: float, floor: float,
                  eps0: float, tree: Tree | None = None, samples: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """§6.1: boolean outlier mask and, per sample, its neighbours' indices ``(n, k)``.

    ``pts_metric`` and ``lum`` have a row per sample that counts. With ``tree`` (the
    samples' own kd-tree; ``samples``: the tree's index of each row, by default row ``i``
    is sample ``i``), the neighbours come from walking that tree
    (:func:`._neighbours.nearest_rows`); without, from a ``cKDTree`` built over the rows.
    Both give the same neighbours in the same order (tested). Which is faster depends on
    the tree: measured, the default path's refine tree (leaves of up to 32 samples) is
    walked 1.3-4.9x faster than a cKDTree is built and queried where few samples lead a
    group (three_balls, billiards at 128 x 128, 16 spp) and 8 % slower where 41 % do
    (soft_shadow); the paper path's final tree (one sample a leaf, so many more levels)
    2.5x slower, so that path builds the cKDTree."""
    n = len(lum)
    out = np.zeros(n, bool)
    neighbours = np.zeros((n, k), np.int64)
    if n < k + 1:
        return out, neighbours[:, :0]
    # with m_o >= 0 the floor test needs lum > floor eps0 (k + 1) / k: only such leaders
    # are queried (the test is unchanged, the kNN search is skipped for the others)
    cand = np.nonzero(lum > floor * eps0 * (k + 1) / k)[0]
    if len(cand) == 0:
        return out, neighbours
    if tree is not None:
        from kdpar.samplers.kdpar._neighbours import nearest_rows

        rows = rows_of(np.arange(n) if samples is None else samples, tree.n_samples)
        nb = np.empty((len(cand), k + 1), np.int64)
        found = nearest_rows(tree.a, rows, np.ascontiguousarray(pts_metric), cand, k + 1, nb)
        assert found == k + 1, "every row must lie in the tree"
    else:
        # imported here: scipy.spatial costs 0.15-0.27 s to import, and noise removal is
        # off in the default preset (a render that does not use it must not wait for it)
        from scipy.spatial import cKDTree

        _, nb = cKDTree(pts_metric).query(pts_metric[cand], k=k + 1)
    group = lum[nb]                           # the leader is nb[:, 0] (itself)
    m = group.mean(axis=1)
    var = np.abs(group - m[:, None]).mean(axis=1)
    diff = np.abs(lum[cand] - m)
    others = group[:, 1:].mean(axis=1)
    out[cand] = (diff > tau * var) & (diff > floor * (others + eps0))
    neighbours[cand] = nb[:, 1:]
    return out, neighbours


def rows_of(samples: np.ndarray, n: int) -> np.ndarray:
    """``row[s]`` for the ``n`` samples of a tree: the position of sample ``s`` in
    ``samples`` (-1 if absent), as :func:`._neighbours.nearest_rows` takes it."""
    row = np.full(n, -1, np.int64)
    row[samples] = np.arange(len(samples))
    return row


def sibling_leaf(tree: Tree, leaf: int) -> int:
    """The leaf of the sibling subtree adjacent to ``leaf`` (-1 if the sibling is band)."""
    a = tree.a
    par = a.parent[leaf]
    if par < 0:
        return -1
    left = a.left[par]
    node = left + (1 if leaf == left else 0)
    if a.band[node]:
        return -1
    c = 0.5 * (a.lo[leaf] + a.hi[leaf])
    while a.split_dim[node] >= 0:
        dim = a.split_dim[node]
        node = a.left[node] + (1 if c[dim] >= a.split_val[node] else 0)
    return int(node)


def pixel_window(lo: np.ndarray, hi: np.ndarray, width: int, height: int,
                 pad: tuple[int, int] = (0, 0)) -> tuple[int, int, int, int]:
    """``(y0, y1, x0, x1)``: the pixels a box's (x, y) extent touches, grown by ``pad``."""
    x0 = max(0, int(math.floor(lo[0] * width)) - pad[0])
    x1 = min(width, int(math.ceil(hi[0] * width)) + pad[0])
    y0 = max(0, int(math.floor(lo[1] * height)) - pad[1])
    y1 = min(height, int(math.ceil(hi[1] * height)) + pad[1])
    return y0, max(y1, y0 + 1), x0, max(x1, x0 + 1)


def coc_shear(pts: np.ndarray, depth: np.ndarray, ldim: int, camera: dict, width: int,
              height: int) -> tuple[np.ndarray, np.ndarray]:
    """§6.2 lens shear of each sample: ``(k (n, 2), disk (n, 2))``.

    The scene point a sample hit at lens disk point ``disk`` appears, for lens disk point
    ``disk'``, moved by ``k * (disk' - disk)`` pixels, with (thin lens, pinhole projection
    through the in-focus point) ``k = C1 R (1/focus - 1/Z) * (1, -1)`` (image y runs down,
    lens v up), Z the hit's distance along the view direction. ``depth`` is the ray
    distance from the lens point (:class:`kdpar.oracle.CameraInfo`), so
    ``Z = depth * focus / |P_focus - L|``. A miss (``inf``) has 1/Z = 0; NaN depth: k = 0.
    """
    c1 = float(camera["focal_length_px"])
    f = float(camera["focus_distance"])
    r = float(camera["lens_radius"])
    du, dv = concentric_disk_array(pts[:, ldim], pts[:, ldim + 1])
    sx = (2.0 * pts[:, 0] - 1.0) * width / (2.0 * c1)      # pinhole image plane, z = 1
    sy = (1.0 - 2.0 * pts[:, 1]) * height / (2.0 * c1)
    ray = np.sqrt((f * sx - r * du) ** 2 + (f * sy - r * dv) ** 2 + f * f)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = np.where(np.isinf(depth), 0.0, ray / (f * depth))
    k = c1 * r * (1.0 / f - inv_z)
    k = np.where(np.isfinite(k), k, 0.0)
    return np.stack([k, -k], axis=1), np.stack([du, dv], axis=1)


def reconstruct(config: Config, tree: Tree, lo: np.ndarray, hi: np.ndarray,
                tdim: int, ldim: int = -1, camera: dict | None = None
                ) -> tuple[tuple[int, int, int, int], dict[str, np.ndarray], dict]:
    """Run section 6 on a refined subspace; returns the window, channels and stats.

    ``tdim`` / ``ldim`` are the indices of ``t`` / ``lens_u`` (-1: absent), ``camera`` the
    oracle's ``camera_info`` as a dict (:func:`.prepare.camera_of`) or ``None``."""
    p: KdparParams = config.sampler
    w, h = config.image.width, config.image.height
    inner = tree.leaves(band=False)
    a = tree.a
    vol = np.prod(a.hi[inner] - a.lo[inner], axis=1)
    a.err[inner] = a.err[inner] / vol                         # error per unit volume (AOV)
    n_real = int(a.nsamp[inner].sum())
    tree.reserve(0, 2 * n_real + 2)
    a = tree.a
    split_scale = tree.scale.copy()
    split_scale[2:] *= p.final_split_extent / p.nonimage_extent
    K.final_split(a, split_scale)
    leaves = tree.leaves(band=False)
    ns = a.nsamp[leaves]
    leaves = leaves[ns > 0]
    ns = ns[ns > 0]
    rep = a.slots[leaves, 0]                     # the leaf's sample
    value = a.rgb[rep].copy()
    for q in np.nonzero(ns > 1)[0]:              # samples that coincide: their mean
        value[q] = a.rgb[a.slots[leaves[q], :ns[q]]].mean(axis=0)
    removed = 0
    if p.noise_removal:
        pm = a.pts[rep] * tree.scale
        out, nb = find_outliers(pm, a.lum[rep], p.outlier_k, p.outlier_tau,
                                p.outlier_floor, p.eps0)
        removed = int(out.sum())
        if removed:
            row_of = {int(leaf): q for q, leaf in enumerate(leaves)}
            orig = value.copy()
            for q in np.nonzero(out)[0]:
                sib = sibling_leaf(tree, int(leaves[q]))
                r = row_of.get(sib, -1)
                if r >= 0 and not out[r]:
                    value[q] = orig[r]
                else:
                    value[q] = orig[nb[q][~out[nb[q]]]].mean(axis=0) if (~out[nb[q]]).any() \
                        else orig[nb[q]].mean(axis=0)
    shear = p.sheared and tdim >= 0 and np.isfinite(a.aux[rep, 1]).all()
    vel = a.aux[rep, 1:3].copy() if shear else np.zeros((len(rep), 2))
    ts = a.pts[rep, tdim].copy() if shear else np.zeros(len(rep))
    lens_shear = (p.sheared and p.shear_lens and ldim >= 0 and camera is not None
                  and camera.get("lens_mapping") in LENS_MAPPINGS
                  and float(camera.get("lens_radius", 0.0)) > 0.0
                  and not np.isnan(a.aux[rep, 0]).all())
    if lens_shear:
        lens_k, lens_s = coc_shear(a.pts[rep], a.aux[rep, 0], ldim, camera, w, h)
    else:
        lens_k, lens_s = np.zeros((len(rep), 2)), np.zeros((len(rep), 2))
    reach = np.zeros((len(rep), 2))
    if shear:
        reach += np.abs(vel) * (a.hi[leaves, tdim] - a.lo[leaves, tdim])[:, None]
    if lens_shear:
        reach += 2.0 * np.abs(lens_k)                # |disk(u', v') - disk(u, v)| <= 2
    pad = (0, 0)
    if shear or lens_shear:
        pad = (int(math.ceil(float(np.max(reach[:, 0], initial=0.0)))) + 1,
               int(math.ceil(float(np.max(reach[:, 1], initial=0.0)))) + 1)
    y0, y1, x0, x1 = pixel_window(lo, hi, w, h, pad)
    rgb = np.zeros((y1 - y0, x1 - x0, 3))
    weight = np.zeros((y1 - y0, x1 - x0))
    err = np.zeros((y1 - y0, x1 - x0))
    sp = a.pts[rep]
    col = np.clip((sp[:, 0] * w).astype(np.int64), x0, x1 - 1) - x0
    row = np.clip((sp[:, 1] * h).astype(np.int64), y0, y1 - 1) - y0
    box = Leaves(a.lo[leaves], a.hi[leaves], value, a.err[leaves], vel, ts, lens_k, lens_s)
    sub = SubImage(rgb, weight, err, y0, x0, w, h)
    K.accumulate(box, lo, hi,
                 Shear(tdim, p.shear_steps if shear else 0, ldim if lens_shear else -1,
                       p.lens_shear_steps if lens_shear else 0), sub)
    spp = np.bincount(row * (x1 - x0) + col, minlength=(y1 - y0) * (x1 - x0)).astype(
        np.float64).reshape(y1 - y0, x1 - x0)
    channels = {"rgb": rgb, "weight": weight, "spp": spp, "error": err}
    stats = {"leaves": int(len(leaves)), "outliers_removed": removed,
             "max_depth": tree.count("max_depth"),
             "outlier_samples": np.concatenate([a.slots[q, :a.nsamp[q]] for q in leaves[out]])
             if removed else leaves[:0]}                     # for record.py
    if np.isfinite(a.aux[rep, 0]).any():
        dep = a.aux[rep, 0]
        fin = np.isfinite(dep)
        flat = (row * (x1 - x0) + col)[fin]
        n = (y1 - y0) * (x1 - x0)
        channels["depth"] = np.bincount(flat, weights=dep[fin], minlength=n).reshape(
            y1 - y0, x1 - x0)
        channels["depth_weight"] = np.bincount(flat, minlength=n).astype(np.float64).reshape(
            y1 - y0, x1 - x0)
    return (y0, y1, x0, x1), channels, stats

