"""Box-filter reconstruction: each sample adds to the pixel its (x, y) falls in."""

from __future__ import annotations

import numpy as np

from kdpar.oracle import OracleResult


def pixel_index(points: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Column and row of each point's pixel (x right, y down; x = 1 maps to the last pixel)."""
    col = np.minimum((points[:, 0] * width).astype(np.int64), width - 1)
    row = np.minimum((points[:, 1] * height).astype(np.int64), height - 1)
    return col, row


def accumulate(points: np.ndarray, result: OracleResult, width: int, height: int,
               window: tuple[int, int, int, int]) -> dict[str, np.ndarray]:
    """Box-filter sums over ``window = (y0, y1, x0, x1)`` of a ``width x height`` image.

    Returns the film channels ``rgb`` (sum of radiance), ``weight`` and ``spp`` (sample
    counts), and ``depth``/``depth_weight`` (sum of finite depths and their count) when the
    result has depth. ``np.bincount`` adds in input order, so the sums are deterministic.
    """
    y0, y1, x0, x1 = window
    h, w = y1 - y0, x1 - x0
    col, row = pixel_index(points, width, height)
    # a point generated inside the window can round onto its far edge: keep it inside
    col = np.clip(col, x0, x1 - 1)
    row = np.clip(row, y0, y1 - 1)
    flat = (row - y0) * w + (col - x0)
    n = h * w
    count = np.bincount(flat, minlength=n).astype(np.float64).reshape(h, w)
    rgb = np.stack([np.bincount(flat, weights=result.rgb[:, c], minlength=n) for c in range(3)],
                   axis=-1)
    ch = {"rgb": rgb.reshape(h, w, 3), "weight": count, "spp": count.copy()}
    if result.depth is not None:
        finite = np.isfinite(result.depth)
        ch["depth"] = np.bincount(flat[finite], weights=result.depth[finite],
                                  minlength=n).reshape(h, w)
        ch["depth_weight"] = np.bincount(flat[finite], minlength=n).astype(
            np.float64).reshape(h, w)
    return ch
