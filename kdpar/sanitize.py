"""Sanitising oracle output: NaN, Inf and negative radiance are counted and set to 0.

With ``samples.strict`` they are an error instead. Counts go into stats.json under
``sanitized`` and the CLI warns when any is non-zero.
"""

from __future__ import annotations

import numpy as np

from kdpar.errors import SampleSanityError
from kdpar.oracle import Oracle, OracleResult

KINDS = ("nan", "inf", "negative")


def empty_counts() -> dict[str, int]:
    return dict.fromkeys(KINDS, 0)


def add_counts(total: dict[str, int], more: dict[str, int]) -> dict[str, int]:
    for k in KINDS:
        total[k] = total.get(k, 0) + int(more.get(k, 0))
    return total


def sanitize_rgb(rgb: np.ndarray, strict: bool = False) -> tuple[np.ndarray, dict[str, int]]:
    """Replace NaN, +-Inf and negative channel values by 0; count the samples affected."""
    # the jitted pass lives apart: importing this module (the CLI does, before it reads a
    # config) must not import numba (0.5 s before a malformed config's error)
    from kdpar._sanitize import count_bad

    rgb = np.asarray(rgb, dtype=np.float64)
    nan, inf, neg = count_bad(rgb.reshape(-1, rgb.shape[-1]))     # a sample per last axis
    counts = {"nan": int(nan), "inf": int(inf), "negative": int(neg)}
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
