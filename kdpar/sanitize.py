"""Sanitising oracle output: NaN, Inf and negative radiance are counted and set to 0.

With ``samples.strict`` they are an error instead. Counts go into stats.json under
``sanitized`` and the CLI warns when any is non-zero.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from kdpar.errors import SampleSanityError
from kdpar.oracle import Oracle, OracleResult

KINDS = ("nan", "inf", "negative")


def empty_counts() -> dict[str, int]:
    return dict.fromkeys(KINDS, 0)


def add_counts(total: dict[str, int], more: dict[str, int]) -> dict[str, int]:
    for k in KINDS:
        total[k] = total.get(k, 0) + int(more.get(k, 0))
    return total


@njit(cache=True)
def _count_bad(rgb):
    """(samples with a NaN, with an Inf, with a negative channel and neither) of ``(n, c)``
    radiance, in one pass (the NumPy version made 13 passes: 7 % of the tasks' time with
    a closed-form oracle, soft_shadow 512 x 512, 16 spp)."""
    nan = 0
    inf = 0
    neg = 0
    for i in range(rgb.shape[0]):
        has_nan = False
        has_inf = False
        has_neg = False
        for c in range(rgb.shape[1]):
            v = rgb[i, c]
            if math.isnan(v):
                has_nan = True
            elif math.isinf(v):
                has_inf = True
            elif v < 0.0:
                has_neg = True
        nan += has_nan
        inf += has_inf
        neg += has_neg and not has_nan and not has_inf
    return nan, inf, neg


def sanitize_rgb(rgb: np.ndarray, strict: bool = False) -> tuple[np.ndarray, dict[str, int]]:
    """Replace NaN, +-Inf and negative channel values by 0; count the samples affected."""
    rgb = np.asarray(rgb, dtype=np.float64)
    if rgb.ndim == 2:
        nan, inf, neg = _count_bad(rgb)
        counts = {"nan": int(nan), "inf": int(inf), "negative": int(neg)}
    else:
        isnan = np.isnan(rgb).any(axis=-1)
        isinf = np.isinf(rgb).any(axis=-1)
        isneg = (rgb < 0).any(axis=-1) & ~isnan & ~isinf
        counts = {"nan": int(isnan.sum()), "inf": int(isinf.sum()),
                  "negative": int(isneg.sum())}
    if counts["nan"] or counts["inf"] or counts["negative"]:
        if strict:
            raise SampleSanityError(
                f"oracle returned {counts['nan']} NaN, {counts['inf']} Inf and "
                f"{counts['negative']} negative samples (samples.strict is on)",
                None, "samples.strict")
        rgb = np.where(np.isfinite(rgb) & (rgb >= 0), rgb, 0.0)
    return rgb, counts


def evaluate(oracle: Oracle, points: np.ndarray, *, want_aux: bool = False,
             strict: bool = False) -> tuple[OracleResult, dict[str, int]]:
    """Evaluate ``points`` and sanitise the radiance; returns the result and the counts."""
    res = oracle.evaluate(points, want_aux=want_aux)
    rgb = np.asarray(res.rgb)
    if rgb.shape != (len(points), 3):
        raise ValueError(f"oracle returned rgb of shape {rgb.shape}, expected ({len(points)}, 3)")
    rgb, counts = sanitize_rgb(rgb, strict)
    return OracleResult(rgb, res.depth, res.velocity), counts
