"""``oracle: {type: function}``: closed-form integrands with exact per-pixel images.

They test samplers against truth rather than against a noisy reference. Coordinates are
the unit cube of :mod:`kdpar.dims` (x right, y down). Every pixel value of the exact image
is the mean of the integrand over the pixel's column (its (x, y) box times the unit cube of
the other dimensions), in closed form.

=========================  ====================  ==========================================
``name``                   dimensions            integrand
=========================  ====================  ==========================================
``disc``                   x, y                  ``inside`` in a disc of ``radius`` at
                                                 ``center``
``gaussian``               x, y                  ``outside + inside * exp(-|p-c|^2 / 2
                                                 sigma^2)``
``edge``                   x, y                  ``inside`` where ``x < e``, the tilted edge
``moving_edge``            x, y, t               an edge moving with t (motion blur)
``defocused_edge``         x, y, lens_u, lens_v  an edge shifted by the lens (depth of field)
``soft_shadow``            x, y, light_u,        an edge shifted by the light (penumbra)
                           light_v
``moving_defocused_edge``  x, y, t, lens_u,      an edge moving with t and shifted by the
                           lens_v                lens (motion blur and depth of field, 5-D)
``blurred_shadow``         x, y, t, lens_u,      the same edge also shifted by the light
                           lens_v, light_u,      (every non-image dimension, 7-D)
                           light_v
``spike``                  x, y                  ``outside + inside`` on a line
                                                 ``line_width_px`` wide (a thin bright
                                                 feature)
=========================  ====================  ==========================================

The edges are ``e = offset + sum_d slope[d] * (z_d - 1/2)`` over the dimensions named in
``slope``; their defaults per name are in :data:`DEFAULT_SLOPES`.

Parameters (all optional but ``name``): ``inside`` [1, 1, 1], ``outside`` [0.05, 0.05,
0.05], ``center`` [0.5, 0.5], ``radius`` 0.3, ``sigma`` 0.12, ``offset`` 0.5, ``slope``
(per name), ``line_width_px`` 0.25.

Exactness: an edge's pixel coverage is ``1/|box| * integral of clip(u, 0, h)`` over the box
of the other variables, with ``u`` linear in them; its n-fold primitive is
``R_{n+1}(u) - R_{n+1}(u - h)`` with ``R_k(u) = max(u, 0)^k / k!``, summed with signs over
the box's corners. The disc's pixel area uses the primitive of the circle's half-chord.
The Gaussian is a product of normal CDF differences.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field, model_validator

from kdpar.config import Config, OracleParams
from kdpar.oracle import OracleResult
from kdpar.registry import Plugin

RGB = tuple[float, float, float]

DIMENSIONS: dict[str, tuple[str, ...]] = {
    "disc": ("x", "y"),
    "gaussian": ("x", "y"),
    "edge": ("x", "y"),
    "spike": ("x", "y"),
    "moving_edge": ("x", "y", "t"),
    "defocused_edge": ("x", "y", "lens_u", "lens_v"),
    "soft_shadow": ("x", "y", "light_u", "light_v"),
    "moving_defocused_edge": ("x", "y", "t", "lens_u", "lens_v"),
    "blurred_shadow": ("x", "y", "t", "lens_u", "lens_v", "light_u", "light_v"),
}

DEFAULT_SLOPES: dict[str, dict[str, float]] = {
    "edge": {"y": 0.3},
    "spike": {"y": 0.1},
    "moving_edge": {"y": 0.2, "t": 0.25},
    "defocused_edge": {"y": 0.2, "lens_u": 0.15, "lens_v": 0.1},
    "soft_shadow": {"y": -0.25, "light_u": 0.12, "light_v": 0.08},
    "moving_defocused_edge": {"y": 0.2, "t": 0.2, "lens_u": 0.1, "lens_v": 0.07},
    "blurred_shadow": {"y": 0.15, "t": 0.08, "lens_u": 0.05, "lens_v": 0.04, "light_u": 0.05,
                       "light_v": 0.03},
}


class FunctionParams(OracleParams):
    type: Literal["function"] = "function"
    name: Literal["disc", "gaussian", "edge", "moving_edge", "defocused_edge", "soft_shadow",
                  "spike", "moving_defocused_edge", "blurred_shadow"] = Field(
        description="the integrand (table above)")
    inside: RGB = Field(default=(1.0, 1.0, 1.0), description="RGB inside the feature")
    outside: RGB = Field(default=(0.05, 0.05, 0.05), description="RGB outside it")
    center: tuple[float, float] = Field(default=(0.5, 0.5),
                                        description="disc / gaussian centre (x, y)")
    radius: float = Field(default=0.3, gt=0, description="disc radius (unit square)")
    sigma: float = Field(default=0.12, gt=0, description="gaussian sigma (unit square)")
    offset: float = Field(default=0.5, description="edge position e at the centre")
    slope: dict[str, float] | None = Field(
        default=None, description="edge slope per dimension (default per name)")
    line_width_px: float = Field(default=0.25, gt=0, description="spike width in pixels")

    @model_validator(mode="after")
    def _check(self) -> FunctionParams:
        if any(c < 0 or not math.isfinite(c) for c in (*self.inside, *self.outside)):
            raise ValueError("inside and outside must be finite and non-negative")
        if self.slope is not None:
            if self.name not in DEFAULT_SLOPES:
                raise ValueError(f"'{self.name}' takes no slope")
            allowed = set(DIMENSIONS[self.name]) - {"x"}
            bad = sorted(set(self.slope) - allowed)
            if bad:
                raise ValueError(f"slope names {bad}; '{self.name}' has {sorted(allowed)}")
        return self

    def slopes(self) -> dict[str, float]:
        return dict(self.slope) if self.slope is not None else dict(DEFAULT_SLOPES.get(
            self.name, {}))


def _ramp(u: np.ndarray, k: int) -> np.ndarray:
    """R_k(u) = max(u, 0)^k / k!."""
    return np.maximum(u, 0.0) ** k / math.factorial(k)


def clip_box_integral(c: np.ndarray, coeffs: list[float], lo: list[np.ndarray],
                      hi: list[np.ndarray], h: np.ndarray) -> np.ndarray:
    """Integral of ``clip(c + sum_i a_i w_i, 0, h)`` over the box ``lo_i <= w_i <= hi_i``.

    Exact: the n-fold primitive of ``clip(u, 0, h)`` is ``R_{n+1}(u) - R_{n+1}(u - h)``.
    Variables with ``a_i = 0`` contribute their range as a factor.
    """
    active = [i for i, a in enumerate(coeffs) if a != 0.0]
    factor = np.ones_like(c)
    for i, _a in enumerate(coeffs):
        if i not in active:
            factor = factor * (hi[i] - lo[i])
    n = len(active)
    if n == 0:
        return factor * np.clip(c, 0.0, h)
    total = np.zeros_like(c)
    for corner in itertools.product((0, 1), repeat=n):
        u = c.copy()
        sign = 1.0
        for bit, i in zip(corner, active, strict=True):
            u = u + coeffs[i] * (hi[i] if bit else lo[i])
            sign = sign if bit else -sign
        total += sign * (_ramp(u, n + 1) - _ramp(u - h, n + 1))
    total = total / math.prod(coeffs[i] for i in active)
    # where the box lies wholly on one side the integral is 0 or h |box|; the corner sum
    # would cancel there to only ~1e-6 in 6 variables (terms of size u^7 / 7!)
    low = c + sum(np.minimum(coeffs[i] * lo[i], coeffs[i] * hi[i]) for i in active)
    high = c + sum(np.maximum(coeffs[i] * lo[i], coeffs[i] * hi[i]) for i in active)
    vol = math.prod(hi[i] - lo[i] for i in active)
    total = np.where(high <= 0.0, 0.0, np.where(low >= h, h * vol, total))
    return factor * total


def _half_chord_primitive(x: np.ndarray, r: float) -> np.ndarray:
    """P(x) = integral of sqrt(r^2 - X^2) dX = (x s + r^2 asin(x / r)) / 2, x in [-r, r]."""
    s = np.sqrt(np.maximum(r * r - x * x, 0.0))
    return 0.5 * (x * s + r * r * np.arcsin(np.clip(x / r, -1.0, 1.0)))


def disc_cdf(x: np.ndarray, y: np.ndarray, r: float) -> np.ndarray:
    """Area of ``{X <= x, Y <= y}`` inside the disc of radius ``r`` at the origin."""
    x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
    xc = np.clip(x, -r, r)
    yc = np.clip(y, -r, r)
    p = lambda t: _half_chord_primitive(t, r)  # noqa: E731
    a = np.sqrt(np.maximum(r * r - yc * yc, 0.0))
    full = p(xc) - p(-r)                                    # integral of s over [-r, xc]
    inner = np.maximum(0.0, np.minimum(xc, a) + a)          # |[-r, xc] & [-a, a]|
    outer = np.maximum(p(np.minimum(xc, -a)) - p(-r), 0.0) + np.maximum(p(xc) - p(a), 0.0)
    area = full + yc * inner + np.sign(yc) * outer
    return np.where(y <= -r, 0.0, area)


# the integrand kinds of function_batch
_DISC, _GAUSSIAN, _SPIKE, _EDGE = 0, 1, 2, 3


@njit(cache=True)
def function_batch(points, kind, offset, slope_dims, slopes, shape, inside, outside,
                   want_aux):
    """:meth:`FunctionOracle.evaluate` as a jitted batch kernel (``jitted_evaluator``).

    ``kind`` is one of ``_DISC``, ``_GAUSSIAN``, ``_SPIKE``, ``_EDGE`` (every edge); the
    edge is ``offset + sum_k slopes[k] (points[:, slope_dims[k]] - 1/2)``, summed in that
    order; ``shape`` is (centre x, centre y, radius, sigma, spike half width). Returns
    ``(rgb, depth, velocity)`` as the analytic tracer's kernel does (no depth: ``inf``)."""
    n = points.shape[0]
    rgb = np.empty((n, 3))
    depth = np.full(n, np.inf)
    vel = np.zeros((n, 3))
    cx, cy, radius, sigma, half = shape[0], shape[1], shape[2], shape[3], shape[4]
    for i in range(n):
        x = points[i, 0]
        y = points[i, 1]
        if kind == _DISC:
            g = 1.0 if (x - cx) ** 2 + (y - cy) ** 2 < radius ** 2 else 0.0
        elif kind == _GAUSSIAN:
            g = math.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma ** 2))
        else:
            e = offset
            for k in range(slope_dims.shape[0]):
                e += slopes[k] * (points[i, slope_dims[k]] - 0.5)
            if kind == _SPIKE:
                g = 1.0 if x >= e - half and x < e + half else 0.0
            else:
                g = 1.0 if x < e else 0.0
        for c in range(3):
            if kind == _GAUSSIAN or kind == _SPIKE:
                rgb[i, c] = outside[c] + inside[c] * g
            else:
                rgb[i, c] = outside[c] + (inside[c] - outside[c]) * g
    return rgb, depth, vel


class FunctionOracle:
    """A closed-form integrand (see the module docstring)."""

    def __init__(self, params: FunctionParams, width: int, height: int):
        self.params = params
        self.width = width
        self.height = height
        self._dims = DIMENSIONS[params.name]
        self._slopes = params.slopes()
        self.inside = np.asarray(params.inside, float)
        self.outside = np.asarray(params.outside, float)
        self._args = self._kernel_args()

    @property
    def dimensions(self) -> tuple[str, ...]:
        return self._dims

    @property
    def provides_aux(self) -> bool:
        return False

    def referenced_files(self) -> list[Path]:
        return []

    def close(self) -> None:
        pass

    # -- point evaluation ---------------------------------------------------------------
    def scalar(self, points: np.ndarray) -> np.ndarray:
        """The integrand's weight in [0, 1] (or the Gaussian/spike profile) at ``points``:
        :func:`function_batch` with inside 1 and outside 0."""
        weight = self._args[:-2] + (np.ones(3), np.zeros(3))
        return function_batch(np.ascontiguousarray(points, np.float64), *weight, False)[0][:, 0]

    def evaluate(self, points: np.ndarray, want_aux: bool = False) -> OracleResult:
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != len(self._dims):
            raise ValueError(f"expected points of shape (n, {len(self._dims)}), "
                             f"got {points.shape}")
        return OracleResult(function_batch(np.ascontiguousarray(points), *self._args, False)[0])

    def jitted_evaluator(self) -> tuple[Callable, tuple] | None:
        """The jitted batch kernel and its arguments, for callers that stay inside numba:
        ``kernel(points, *args, want_aux)`` returns ``(rgb, depth, velocity)`` as
        :meth:`oracles.analytic.oracle.AnalyticOracle.jitted_evaluator` documents; it is
        what :meth:`evaluate` runs. None when ``evaluate`` is not this class's own (a
        subclass's, or one patched in): a caller would skip it."""
        if type(self).evaluate is not _EVALUATE:
            return None
        return function_batch, self._args

    def _kernel_args(self) -> tuple:
        """The arguments of :func:`function_batch` between ``points`` and ``want_aux``."""
        p = self.params
        kind = {"disc": _DISC, "gaussian": _GAUSSIAN, "spike": _SPIKE}.get(p.name, _EDGE)
        dims = np.array([self._dims.index(n) for n in self._slopes], np.int64)
        slopes = np.array(list(self._slopes.values()), np.float64)
        shape = np.array([p.center[0], p.center[1], p.radius, p.sigma,
                          0.5 * p.line_width_px / self.width], np.float64)
        return (kind, float(p.offset), dims, slopes, shape, self.inside, self.outside)

    # -- exact image --------------------------------------------------------------------
    def _edge_coverage(self, x0, x1, y0, y1, offset: float) -> np.ndarray:
        """Fraction of each pixel column where ``x < e`` (exact)."""
        names = ["y", *[d for d in self._dims[2:]]]
        coeffs = [self._slopes.get(n, 0.0) for n in names]
        c = offset - x0 - sum(a * 0.5 for a in coeffs)
        lo = [y0] + [np.zeros_like(x0)] * (len(names) - 1)
        hi = [y1] + [np.ones_like(x0)] * (len(names) - 1)
        integral = clip_box_integral(c, coeffs, lo, hi, x1 - x0)
        # the corner sum cancels to within ~1e-13; clip that rounding, not real coverage
        return np.clip(integral / ((x1 - x0) * (y1 - y0)), 0.0, 1.0)

    def exact_scalar(self, width: int, height: int) -> np.ndarray:
        """Per-pixel mean of :meth:`scalar` over each pixel's column, ``(height, width)``."""
        p = self.params
        xs = np.arange(width + 1) / width
        ys = np.arange(height + 1) / height
        x0, y0 = np.meshgrid(xs[:-1], ys[:-1])
        x1, y1 = np.meshgrid(xs[1:], ys[1:])
        area = (x1 - x0) * (y1 - y0)
        if p.name == "disc":
            cx, cy, r = p.center[0], p.center[1], p.radius
            a = (disc_cdf(x1 - cx, y1 - cy, r) - disc_cdf(x0 - cx, y1 - cy, r)
                 - disc_cdf(x1 - cx, y0 - cy, r) + disc_cdf(x0 - cx, y0 - cy, r))
            return np.clip(a / area, 0.0, 1.0)
        if p.name == "gaussian":
            # imported here: scipy.special took 0.14 s of every render's start (this module
            # is imported with the oracles), and only the exact Gaussian image needs it
            from scipy.special import ndtr

            s = p.sigma
            gx = ndtr((x1 - p.center[0]) / s) - ndtr((x0 - p.center[0]) / s)
            gy = ndtr((y1 - p.center[1]) / s) - ndtr((y0 - p.center[1]) / s)
            return 2.0 * math.pi * s * s * gx * gy / area
        if p.name == "spike":
            half = 0.5 * p.line_width_px / self.width
            return np.maximum(self._edge_coverage(x0, x1, y0, y1, p.offset + half)
                              - self._edge_coverage(x0, x1, y0, y1, p.offset - half), 0.0)
        return self._edge_coverage(x0, x1, y0, y1, p.offset)

    def exact_image(self, width: int, height: int) -> np.ndarray:
        g = self.exact_scalar(width, height)[..., None]
        if self.params.name in ("gaussian", "spike"):
            return self.outside + self.inside * g
        return self.outside + (self.inside - self.outside) * g


_EVALUATE = FunctionOracle.evaluate      # what function_batch computes (jitted_evaluator)


def _build(config: Config) -> FunctionOracle:
    return FunctionOracle(config.oracle, config.image.width, config.image.height)


PLUGIN = Plugin("function", FunctionParams, _build)
