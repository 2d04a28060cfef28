"""The error measure of eq. 5-8: feature-focus error with optional depth and motion factors.

* eq. 5: ``eps_j = vol_j / N_j * sum_s |f(s) - f~_j| / (f~_j + eps0) * F_x`` over the real
  samples of leaf j; ``f`` is Rec. 709 luminance, ``vol_j`` the unit-cube volume, and
  ``eps0`` keeps black regions from dividing by zero (and, being absolute, keeps their
  relative noise from dominating).
* eq. 6: ``f~_j = alpha_f mean_j + (1 - alpha_f) f~_parent`` with
  ``alpha_f = exp(-|vol - feature_size|^2 / delta^2)`` (the paper's Gaussian of volume; ``vol``
  here is the metric volume divided by ``nonimage_extent^(D-2)``, i.e. in pixel columns;
  feature_size and delta are configured in mean refine-leaf volumes, see ``params``), or
  with ``log`` mode ``exp(-(ln vol - ln feature_size)^2 / delta^2)``. A root has no parent and
  uses ``alpha_f = 1``.
* eq. 7: ``F_dep = 1 / (|C1/focaldis - C1/dis| * lensradius)``, the inverse of the circle of
  confusion in pixels (C1 = focal length in pixels). The CoC is clamped below at
  ``coc_min`` pixels so F_dep <= 1 / coc_min, and F_dep is used normalised,
  ``F_dep * coc_min`` in (0, 1].
* eq. 8: ``F_mot = |v_x| t + |v_y| t + |F_dep(dis) - F_dep(dis + v_z t)|``, the node's image
  displacement over its time extent ``t`` (pixels) plus the change of the normalised F_dep;
  used as ``F_mot / (1 + F_mot)`` in [0, 1).
* The factors enter eq. 5 as the bounded multiplier
  ``F_x = (1 + lambda F_dep_n) (1 + lambda F_mot_n)`` in [1, (1 + lambda)^2]: never 0, never
  infinite, 1 for a node with no depth/velocity information.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

REC709 = np.array([0.2126, 0.7152, 0.0722])


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of ``(n, 3)`` linear RGB: ``(r w_r + g w_g) + b w_b``, the
    expression :func:`luminance_of` evaluates in numba, bit for bit (``rgb @ REC709`` goes
    through BLAS, whose rounding depends on the batch size)."""
    rgb = np.asarray(rgb, np.float64)
    return rgb[:, 0] * REC709[0] + rgb[:, 1] * REC709[1] + rgb[:, 2] * REC709[2]


@njit(cache=True, inline="always")
def luminance_of(r: float, g: float, b: float) -> float:
    """:func:`luminance` of one sample, in numba."""
    return r * REC709[0] + g * REC709[1] + b * REC709[2]


@njit(cache=True)
def alpha_f(vol_px: float, feature_size: float, delta: float, log_mode: bool) -> float:
    """The blend weight of eq. 6 for a node of ``vol_px`` pixel columns."""
    if log_mode:
        if vol_px <= 0.0:
            return 0.0
        z = (math.log(vol_px) - math.log(feature_size)) / delta
    else:
        z = (vol_px - feature_size) / delta
    return math.exp(-z * z)


@njit(cache=True)
def ideal_value(mean: float, parent_ideal: float, alpha: float) -> float:
    """eq. 6: the ideal value blended with the parent's (NaN parent: no parent)."""
    if math.isnan(parent_ideal):
        return mean
    return alpha * mean + (1.0 - alpha) * parent_ideal


@njit(cache=True)
def f_dep(dis: float, focaldis: float, c1: float, lens_radius: float, coc_min: float) -> float:
    """eq. 7, normalised to (0, 1]: ``coc_min / max(CoC, coc_min)``; 1 without a lens."""
    if lens_radius <= 0.0 or not (dis > 0.0) or not math.isfinite(dis):
        return 1.0 if lens_radius <= 0.0 else coc_min / max(c1 * lens_radius / focaldis,
                                                            coc_min)
    coc = abs(c1 / focaldis - c1 / dis) * lens_radius
    return coc_min / max(coc, coc_min)


@njit(cache=True)
def f_mot(vx: float, vy: float, vz: float, t_len: float, dis: float, focaldis: float,
          c1: float, lens_radius: float, coc_min: float) -> float:
    """eq. 8, normalised to [0, 1): ``m / (1 + m)``."""
    m = abs(vx) * t_len + abs(vy) * t_len
    if lens_radius > 0.0 and math.isfinite(dis):
        m += abs(f_dep(dis, focaldis, c1, lens_radius, coc_min)
                 - f_dep(dis + vz * t_len, focaldis, c1, lens_radius, coc_min))
    return m / (1.0 + m)


@njit(cache=True)
def f_x(fdep_n: float, fmot_n: float, strength: float) -> float:
    """The bounded multiplier that eq. 7-8 enter eq. 5 with."""
    return (1.0 + strength * fdep_n) * (1.0 + strength * fmot_n)


@njit(cache=True)
def leaf_error(vol: float, lum: np.ndarray, ideal: float, eps0: float, fx: float) -> float:
    """eq. 5 for one leaf from the luminances of its real samples."""
    n = lum.shape[0]
    if n == 0:
        return 0.0
    s = 0.0
    for i in range(n):
        s += abs(lum[i] - ideal) / (abs(ideal) + eps0)
    return vol / n * s * fx
