"""Image error metrics against a reference.

* MSE and relMSE ``(img - ref)^2 / (ref^2 + 0.01)``, each the mean over pixels and RGB
  channels (the relMSE protocol of MDAS comparisons);
* PSNR with peak 1.0 on linear values, ``10 log10(1 / MSE)`` (``inf`` for equal images);
* FLIP (NVIDIA's ``flip-evaluator``) in LDR mode on the sRGB encodings of both images.
"""

from __future__ import annotations

import math

import numpy as np

RELMSE_EPS = 0.01


def _check(img: np.ndarray, ref: np.ndarray) -> None:
    if img.shape != ref.shape:
        raise ValueError(f"image shape {img.shape} differs from reference shape {ref.shape}")


def mse(img: np.ndarray, ref: np.ndarray) -> float:
    _check(img, ref)
    return float(np.mean((np.asarray(img, np.float64) - ref) ** 2))


def relmse(img: np.ndarray, ref: np.ndarray) -> float:
    _check(img, ref)
    ref = np.asarray(ref, np.float64)
    return float(np.mean((np.asarray(img, np.float64) - ref) ** 2 / (ref ** 2 + RELMSE_EPS)))


def psnr(img: np.ndarray, ref: np.ndarray) -> float:
    m = mse(img, ref)
    return math.inf if m == 0 else 10.0 * math.log10(1.0 / m)


def flip_map(img: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, float]:
    """LDR-FLIP of the sRGB encodings: the per-pixel error map ``(h, w)`` and its mean
    (zeros and 0 for identical encodings)."""
    import flip_evaluator

    from kdpar.io.images import srgb_encode

    _check(img, ref)
    a = np.ascontiguousarray(srgb_encode(ref), dtype=np.float32)
    b = np.ascontiguousarray(srgb_encode(img), dtype=np.float32)
    if np.array_equal(a, b):
        return np.zeros(a.shape[:2]), 0.0
    err, mean, _ = flip_evaluator.evaluate(a, b, "LDR", inputsRGB=True, applyMagma=False)
    return np.asarray(err).reshape(a.shape[:2]), float(mean)


def flip(img: np.ndarray, ref: np.ndarray) -> float:
    """Mean LDR-FLIP error of the sRGB encodings (0 = identical)."""
    return flip_map(img, ref)[1]


def all_metrics(img: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    """``{"mse", "relmse", "psnr", "flip"}`` of ``img`` against ``ref``."""
    return {"mse": mse(img, ref), "relmse": relmse(img, ref), "psnr": psnr(img, ref),
            "flip": flip(img, ref)}
