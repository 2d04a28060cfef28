"""The radius-varying Poisson-disk radius of eq. 2-4, in log space.

``r_max(vol) = 2 (vol Gamma(D/2 + 1) / (pi^{D/2} U))^{1/D}`` (eq. 2, with eq. 3's Gamma
taken as ``lgamma``) is the diameter of ``U`` equal D-balls whose volumes add up to ``vol``;
``r = rho r_max`` (eq. 4). ``vol`` is measured in the sampling metric (pixels for x and y,
``nonimage_extent`` for every other dimension), so ``r`` is in pixel units. Everything is
computed from ``log vol``: leaf volumes in the unit cube underflow long before the tree is
deep (a 7-D leaf of a 1024^2 x 16 spp render has unit volume ~1e-8, its deep descendants far
less).
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def log_ball_volume(d: int) -> float:
    """log of the volume of the unit D-ball, ``pi^{D/2} / Gamma(D/2 + 1)`` (eq. 3)."""
    return 0.5 * d * math.log(math.pi) - math.lgamma(0.5 * d + 1.0)


@njit(cache=True)
def log_poisson_radius(log_vol: float, d: int, u: float, rho: float) -> float:
    """``log r`` of eq. 2 and 4 for a node of metric log-volume ``log_vol`` holding ``u``."""
    if u <= 0.0 or rho <= 0.0:
        return -math.inf
    return (math.log(rho) + math.log(2.0)                      # eq. 4: r = rho r_max
            + (log_vol - log_ball_volume(d) - math.log(u)) / d)  # eq. 2


def poisson_radius(vol: float, d: int, u: float, rho: float = 1.0) -> float:
    """``r`` of eq. 2-4 (a convenience for tests and docs; kernels use the log form)."""
    if vol <= 0.0:
        return 0.0
    return math.exp(log_poisson_radius(math.log(vol), d, float(u), float(rho)))
