"""The one jitted pass of :mod:`kdpar.sanitize`, in a module of its own so that importing
the sanitiser does not import numba."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def count_bad(rgb):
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
