"""The named layouts the kdpar kernels work on, each defined once.

* :class:`TreeArrays`: a kd-tree and its samples as flat numpy arrays (structure of arrays,
  like scipy's ``ckdtreenode`` buffer or pynndescent's ``FlatTree``), handed to the jitted
  kernels as one named tuple: a kernel reads ``t.split_dim[node]``, never ``nin[node, 0]``,
  so two arrays cannot be swapped at a call site. Its invariants are in :mod:`.tree`.
* :data:`COUNTERS`: the tree's running counts as one numpy record (``t.cnt[0].nodes``).
* :class:`KernelParams`: the scalar parameters of the kernels, each with its own type (the
  time dimension is an ``int``, the switches are ``bool``).

Sample kinds: :data:`REAL` (evaluated), :data:`PENDING` (thrown, not yet evaluated),
:data:`LOCATION` (a fake sample of a border band, or another subspace's initial sample in
the band: position only, §5.4).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

REAL, PENDING, LOCATION = 0, 1, 2

COUNTERS = np.dtype([
    ("nodes", np.int64),        # nodes in use (node 0 is the root)
    ("samples", np.int64),      # samples stored
    ("heap", np.int64),         # heap entries (live or stale)
    ("rejected", np.int64),     # Poisson candidates rejected (Fig. 9b)
    ("fallback", np.int64),     # darts that failed every try and took the best candidate
    ("dirty", np.int64),        # leaves touched by the last kernel call (``dirty[:n]``)
    ("max_depth", np.int64),    # deepest node
])


class TreeArrays(NamedTuple):
    """A kd-tree over ``n_cap`` node slots and ``s_cap`` sample slots (see :mod:`.tree`)."""

    # nodes
    lo: np.ndarray          # (n_cap, D) float64: box, lo <= x < hi
    hi: np.ndarray          # (n_cap, D) float64
    aniso: np.ndarray       # (n_cap, D) float64: anisotropic vector of §5.3 (metric units)
    split_dim: np.ndarray   # (n_cap,) int64: -1 for a leaf
    split_val: np.ndarray   # (n_cap,) float64
    left: np.ndarray        # (n_cap,) int64: first child; the second is left + 1
    parent: np.ndarray      # (n_cap,) int64: -1 for the root
    band: np.ndarray        # (n_cap,) int64: 1 in a subspace's border band (§5.4)
    nsamp: np.ndarray       # (n_cap,) int64: samples of a leaf
    version: np.ndarray     # (n_cap,) int64: heap entries of another version are stale
    fresh: np.ndarray       # (n_cap,) int64: 1 while the anisotropic vector is not set
    depth: np.ndarray       # (n_cap,) int64
    err: np.ndarray         # (n_cap,) float64: eq. 5
    mean: np.ndarray        # (n_cap,) float64: mean luminance of the real samples
    ideal: np.ndarray       # (n_cap,) float64: eq. 6
    fx: np.ndarray          # (n_cap,) float64: F_x of eq. 7-8
    stage_q: np.ndarray     # (n_cap, stages) float64: a stage's sampling density on its leaves
    slots: np.ndarray       # (n_cap, U + 1) int64: a leaf's samples (first nsamp slots)
    # samples
    pts: np.ndarray         # (s_cap, D) float64
    rgb: np.ndarray         # (s_cap, 3) float64
    lum: np.ndarray         # (s_cap,) float64: Rec. 709 luminance
    kind: np.ndarray        # (s_cap,) int8: REAL, PENDING or LOCATION
    aux: np.ndarray         # (s_cap, 4) float64: depth and velocity (NaN: not gathered)
    fallback: np.ndarray    # (s_cap,) int8: 1 for a dart that took the fallback
    seq: np.ndarray         # (s_cap,) int64: index in its pixel's Sobol sequence (-1: none)
    # heap of (error, unit volume, node, version), a binary max-heap with lazy invalidation
    heap_key: np.ndarray    # (h_cap,) float64
    heap_vol: np.ndarray    # (h_cap,) float64
    heap_node: np.ndarray   # (h_cap,) int64
    heap_ver: np.ndarray    # (h_cap,) int64
    # the rest
    dirty: np.ndarray       # (k,) int64: leaves touched by the last kernel call
    scale: np.ndarray       # (D,) float64: unit cube -> sampling metric (pixel units)
    snap: np.ndarray        # (D,) float64: split planes snap to multiples of 1 / snap (0: free)
    split_rule: np.ndarray  # (1,) int64: 0 longest dimension (metric), 1 largest variation
    cnt: np.ndarray         # (1,) COUNTERS


NODE_FIELDS = ("lo", "hi", "aniso", "split_dim", "split_val", "left", "parent", "band",
               "nsamp", "version", "fresh", "depth", "err", "mean", "ideal", "fx", "stage_q",
               "slots")
SAMPLE_FIELDS = ("pts", "rgb", "lum", "kind", "aux", "fallback", "seq")
HEAP_FIELDS = ("heap_key", "heap_vol", "heap_node", "heap_ver")
# the value a new slot of each array starts with
FILL = {"split_dim": -1, "left": -1, "parent": -1, "slots": -1, "aux": np.nan, "seq": -1}


def empty_tree(d: int, capacity: int, n_nodes: int, n_samples: int,
               scale: np.ndarray, stages: int = 0) -> TreeArrays:
    """Arrays for ``n_nodes`` nodes and heap entries, ``n_samples`` samples, all unused."""
    f8, i8 = np.float64, np.int64

    def col(n, dtype, name, *shape):
        fill = FILL.get(name, 0)
        # zeros come from calloc: pages the tree never reaches are never touched
        # (a subspace's tree is sized for its final budget; measured 0.1 us a sample)
        return np.zeros((n, *shape), dtype) if fill == 0 else np.full((n, *shape), fill, dtype)

    nodes = {
        "lo": col(n_nodes, f8, "lo", d), "hi": col(n_nodes, f8, "hi", d),
        "aniso": col(n_nodes, f8, "aniso", d), "slots": col(n_nodes, i8, "slots", capacity + 1),
        "stage_q": col(n_nodes, f8, "stage_q", stages),
        **{k: col(n_nodes, f8, k) for k in ("split_val", "err", "mean", "ideal", "fx")},
        **{k: col(n_nodes, i8, k) for k in ("split_dim", "left", "parent", "band", "nsamp",
                                            "version", "fresh", "depth")},
    }
    samples = {
        "pts": col(n_samples, f8, "pts", d), "rgb": col(n_samples, f8, "rgb", 3),
        "lum": col(n_samples, f8, "lum"), "kind": col(n_samples, np.int8, "kind"),
        "aux": col(n_samples, f8, "aux", 4), "fallback": col(n_samples, np.int8, "fallback"),
        "seq": col(n_samples, i8, "seq"),
    }
    heap = {"heap_key": np.zeros(n_nodes), "heap_vol": np.zeros(n_nodes),
            "heap_node": np.zeros(n_nodes, i8), "heap_ver": np.zeros(n_nodes, i8)}
    return TreeArrays(**nodes, **samples, **heap, dirty=np.zeros(64, i8),
                      scale=np.asarray(scale, f8).copy(), snap=np.zeros(d),
                      split_rule=np.zeros(1, i8),
                      cnt=np.zeros(1, COUNTERS))


def grown(t: TreeArrays, field_names: tuple[str, ...], cap: int) -> dict[str, np.ndarray]:
    """Copies of ``field_names`` of ``t`` with ``cap`` rows (new rows at their fill value)."""
    out = {}
    for name in field_names:
        old = getattr(t, name)
        new = np.full((cap,) + old.shape[1:], FILL.get(name, 0), old.dtype)
        new[:len(old)] = old
        out[name] = new
    return out


def bytes_per_node(d: int, capacity: int) -> int:
    """Bytes one node slot (with its heap entry) takes in :class:`TreeArrays`."""
    return (3 * d + 5) * 8 + 8 * 8 + (capacity + 1) * 8 + 4 * 8


def bytes_per_sample(d: int) -> int:
    """Bytes one sample slot takes in :class:`TreeArrays`."""
    return (d + 3 + 1 + 4) * 8 + 2


class KernelParams(NamedTuple):
    """The scalar parameters of the kernels (built by :func:`.params.kernel_params`)."""

    rho: float              # eq. 4
    capacity: int           # U_Omega of this tree
    eps0: float             # eq. 5 guard
    feature_size: float     # eq. 6, in pixel columns
    delta: float            # eq. 6 width (pixel columns, or ln units in log mode)
    log_mode: bool          # eq. 6 Gaussian of ln vol
    blend: bool             # eq. 6 blend with the parent's ideal value
    anisotropy: float       # §5.3 strength (0: isotropic)
    max_stretch: float      # §5.3 cap of the stretch
    tries: int              # Poisson candidates per dart
    best_candidate: bool    # darts: the farthest of ``tries`` (no rejection loop)
    f_strength: float       # lambda of F_x
    c1: float               # eq. 7: focal length in pixels
    focus: float            # eq. 7: focus distance
    lens_radius: float      # eq. 7
    coc_min: float          # eq. 7 clamp, pixels
    use_f_dep: bool         # eq. 7 on
    use_f_mot: bool         # eq. 8 on
    tdim: int               # index of t (-1: none)
    log_pixels: float       # ln(W H): unit-cube volume -> pixel columns


class Leaves(NamedTuple):
    """The final leaves of a subspace for eq. 10, one row each (:func:`._kernels.accumulate`)."""

    lo: np.ndarray          # (n, D) box
    hi: np.ndarray          # (n, D)
    value: np.ndarray       # (n, 3) RGB of the leaf
    err: np.ndarray         # (n,) error per unit volume (AOV)
    vel: np.ndarray         # (n, 2) image velocity of the leaf's sample, pixels per unit t
    t_sample: np.ndarray    # (n,) the sample's t
    lens_k: np.ndarray      # (n, 2) circle-of-confusion coefficients, pixels
    lens_s: np.ndarray      # (n, 2) the sample's own lens disk point


class Shear(NamedTuple):
    """What the sheared reconstruction of §6.2 spreads along (0 / -1: not at all)."""

    tdim: int               # index of t, -1: none
    steps: int              # time slices of a leaf at most (0: no time shear)
    ldim: int               # index of lens_u (lens_v follows), -1: no lens shear
    lens_steps: int         # lens cells per axis at most (0: no lens shear)


class SubImage(NamedTuple):
    """The accumulation buffers of a subspace's pixel window (eq. 10)."""

    rgb: np.ndarray         # (h, w, 3) sum of value x weight
    weight: np.ndarray      # (h, w) sum of weights (covered fraction of the pixel column)
    err: np.ndarray         # (h, w) sum of error x volume
    y0: int                 # the window's first row and column in the image
    x0: int
    width: int              # the image's size
    height: int


class Sequences(NamedTuple):
    """Which Owen-scrambled Sobol sequence each window pixel's darts come from."""

    owned: np.ndarray       # (pixels,) bool: the pixel's whole column lies in the subspace
    used: np.ndarray        # (pixels,) int64: darts drawn from its sequence so far
    base: int               # b: an owned pixel's darts start after its base points
    base_keys: np.ndarray   # (D,) uint32: the base layer's scramble keys (the sobol sampler's)
    own_keys: np.ndarray    # (D,) uint32: the subspace's own keys, for shared pixels


class PixelStats(NamedTuple):
    """Running sums of a subspace's samples per window pixel, for the funding error:
    counts and RGB sums of all of them and of the half buffers (the samples whose index in
    their pixel's sequence has bit k set, k < ``nh.shape[1]``)."""

    n: np.ndarray           # (pixels,) int64
    s: np.ndarray           # (pixels, 3) float64
    nh: np.ndarray          # (pixels, K) int64
    sh: np.ndarray          # (pixels, K, 3) float64
