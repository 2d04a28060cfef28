"""The thin lens's square-to-disk map, shared by the tracer and the sampler's lens shear.

``lens_u, lens_v`` in [0, 1]^2 map onto the unit disk by the concentric map of Shirley and
Chiu (1997), "A low distortion map between disk and square" (the ``"concentric"`` lens
mapping of :class:`kdpar.oracle.CameraInfo`). One jitted scalar form for numba kernels and
one vectorised numpy form; a test keeps them equal.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def concentric_disk(u: float, v: float) -> tuple[float, float]:
    """The point of the unit disk that ``(u, v)`` in the unit square maps to."""
    a = 2.0 * u - 1.0
    b = 2.0 * v - 1.0
    if a == 0.0 and b == 0.0:
        return 0.0, 0.0
    if abs(a) > abs(b):
        r = a
        phi = 0.25 * math.pi * (b / a)
    else:
        r = b
        phi = 0.5 * math.pi - 0.25 * math.pi * (a / b)
    return r * math.cos(phi), r * math.sin(phi)


def concentric_disk_array(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`concentric_disk` over arrays."""
    a = 2.0 * np.asarray(u, np.float64) - 1.0
    b = 2.0 * np.asarray(v, np.float64) - 1.0
    horiz = np.abs(a) > np.abs(b)
    r = np.where(horiz, a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(horiz, 0.25 * np.pi * (b / a), 0.5 * np.pi - 0.25 * np.pi * (a / b))
    zero = (a == 0.0) & (b == 0.0)
    phi = np.where(zero, 0.0, phi)
    r = np.where(zero, 0.0, r)
    return r * np.cos(phi), r * np.sin(phi)
