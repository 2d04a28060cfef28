"""The largest value in every pixel's ``size x size`` window (the dilation of unconverged
pixels in ``pixel_adaptive`` and kdpar's stages), in numpy.

It equals ``scipy.ndimage.maximum_filter(a, size, mode="constant", cval=0.0)`` bit for bit
(a maximum is exact in any order; tested), without importing scipy.ndimage: that import
took 0.22 s of the fork server's start and of the main process's replan (issue 13).
"""

from __future__ import annotations

import numpy as np


def window_max(a: np.ndarray, size: int) -> np.ndarray:
    """The maximum over each element's ``size x size`` window of the 2-D array ``a`` (odd
    ``size``), the outside counting as 0, as a new float64 array."""
    if size < 1 or size % 2 == 0:
        raise ValueError(f"the window size must be odd, not {size}")
    a = np.asarray(a, np.float64)
    h, w = a.shape
    r = size // 2
    pad = np.zeros((h + 2 * r, w + 2 * r))
    pad[r:r + h, r:r + w] = a
    rows = pad[:, :w].copy()                     # along x: max of the size columns
    for k in range(1, size):
        np.maximum(rows, pad[:, k:k + w], out=rows)
    out = rows[:h].copy()                        # then along y (a separable maximum)
    for k in range(1, size):
        np.maximum(out, rows[k:k + h], out=out)
    return out
