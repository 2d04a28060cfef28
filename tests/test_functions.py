"""The closed-form integrands: exact pixel images checked against independent estimates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oracles.functions import (
    DIMENSIONS,
    FunctionOracle,
    FunctionParams,
    clip_box_integral,
    disc_cdf,
)


def test_disc_cdf_limits_and_quadrants():
    r = 0.7
    assert disc_cdf(5, 5, r) == pytest.approx(math.pi * r * r, rel=1e-14)
    assert disc_cdf(0, 5, r) == pytest.approx(math.pi * r * r / 2, rel=1e-14)
    assert disc_cdf(0, 0, r) == pytest.approx(math.pi * r * r / 4, rel=1e-14)
    assert disc_cdf(-r, 3, r) == 0.0 and disc_cdf(3, -r, r) == 0.0
    # a chord: the segment beyond x = a has area r^2 acos(a/r) - a sqrt(r^2 - a^2)
    a = 0.3
    seg = r * r * math.acos(a / r) - a * math.sqrt(r * r - a * a)
    assert disc_cdf(5, 5, r) - disc_cdf(a, 5, r) == pytest.approx(seg, rel=1e-13)
    assert disc_cdf(5, 5, r) - disc_cdf(5, a, r) == pytest.approx(seg, rel=1e-13)


def test_clip_box_integral_against_quadrature():
    rng = np.random.default_rng(3)
    g = (np.arange(400) + 0.5) / 400  # midpoint rule, 400^2 points, smooth enough
    for _ in range(5):
        c, a1, a2, h = rng.uniform(-0.3, 0.6), rng.uniform(-1, 1), rng.uniform(-1, 1), 0.2
        w1, w2 = np.meshgrid(g, g)
        numeric = np.clip(c + a1 * w1 + a2 * w2, 0, h).mean()
        exact = clip_box_integral(np.array([c]), [a1, a2], [np.zeros(1)] * 2,
                                  [np.ones(1)] * 2, np.array([h]))[0]
        assert exact == pytest.approx(numeric, abs=2e-5)
    # a zero coefficient integrates as its range
    v = clip_box_integral(np.array([0.1]), [0.0], [np.zeros(1)], [np.full(1, 2.0)],
                          np.array([1.0]))
    assert v[0] == pytest.approx(0.2)


def test_clip_box_integral_in_six_variables_against_exact_rationals():
    """The 7-D edge's 64-corner sum of u^7 / 7! terms, against the same formula in exact
    rational arithmetic: the cancellation costs less than 1e-9 of the pixel's value."""
    from fractions import Fraction
    from itertools import product
    rng = np.random.default_rng(5)
    coeffs = [0.15, 0.08, 0.05, 0.04, 0.05, 0.03]
    h = 1.0 / 512
    for _ in range(20):
        c = float(rng.uniform(-0.25, 0.25))
        y0 = float(rng.integers(0, 512)) / 512
        lo = [y0] + [0.0] * 5
        hi = [y0 + 1.0 / 512] + [1.0] * 5
        got = clip_box_integral(np.array([c]), coeffs, [np.array([v]) for v in lo],
                                [np.array([v]) for v in hi], np.array([h]))[0]

        def ramp(u):
            return max(u, Fraction(0)) ** 7 / math.factorial(7)
        total = Fraction(0)
        for corner in product((0, 1), repeat=6):
            u = Fraction(c)
            sign = 1
            for bit, a, lo_i, hi_i in zip(corner, coeffs, lo, hi, strict=True):
                u += Fraction(a) * Fraction(hi_i if bit else lo_i)
                sign = sign if bit else -sign
            total += sign * (ramp(u) - ramp(u - Fraction(h)))
        exact = float(total / math.prod(Fraction(a) for a in coeffs))
        assert abs(got - exact) <= 1e-9 * h / 512, (c, y0, got, exact)   # seen: 1.6e-11


@pytest.mark.parametrize("name", sorted(DIMENSIONS))
def test_exact_image_matches_monte_carlo(name):
    w, h = 12, 10
    o = FunctionOracle(FunctionParams(name=name), w, h)
    assert o.dimensions == DIMENSIONS[name]
    ex = o.exact_scalar(w, h)
    rng = np.random.default_rng(11)
    n = 1_200_000
    pts = rng.random((n, len(o.dimensions)))
    g = o.scalar(pts)
    idx = (pts[:, 1] * h).astype(int) * w + (pts[:, 0] * w).astype(int)
    cnt = np.bincount(idx, minlength=w * h).reshape(h, w)
    mc = (np.bincount(idx, weights=g, minlength=w * h).reshape(h, w)) / cnt
    var = np.bincount(idx, weights=g * g, minlength=w * h).reshape(h, w) / cnt - mc ** 2
    # g is in [0, 1], so Var g <= E g (1 - E g): a bound that holds even where MC saw no hit
    se = np.sqrt(np.maximum(np.maximum(var, ex * (1 - ex)), 0) / cnt) + 1e-12
    z = np.abs(mc - ex) / se
    assert z.max() < 5.0, (name, z.max())
    assert ex.min() >= 0.0 and ex.max() <= 1.0 + 1e-12


def test_rgb_mixes_inside_and_outside():
    o = FunctionOracle(FunctionParams(name="edge", inside=(2, 1, 0), outside=(0, 0, 1)), 4, 4)
    rgb = o.evaluate(np.array([[0.0, 0.5], [0.99, 0.5]])).rgb
    np.testing.assert_array_equal(rgb, [[2, 1, 0], [0, 0, 1]])
    img = o.exact_image(4, 4)
    assert img.shape == (4, 4, 3)
    np.testing.assert_allclose(img[:, 0], [[2, 1, 0]] * 4, atol=1e-12)


def numpy_scalar(o: FunctionOracle, points: np.ndarray) -> np.ndarray:
    """The integrands of the module docstring written with numpy, apart from the kernel."""
    p = o.params
    x, y = points[:, 0], points[:, 1]
    if p.name == "disc":
        return ((x - p.center[0]) ** 2 + (y - p.center[1]) ** 2 < p.radius ** 2).astype(float)
    if p.name == "gaussian":
        r2 = (x - p.center[0]) ** 2 + (y - p.center[1]) ** 2
        return np.exp(-r2 / (2 * p.sigma ** 2))
    e = np.full(len(points), p.offset)
    for dim, a in p.slopes().items():
        e += a * (points[:, o.dimensions.index(dim)] - 0.5)
    if p.name == "spike":
        half = 0.5 * p.line_width_px / o.width
        return ((x >= e - half) & (x < e + half)).astype(float)
    return (x < e).astype(float)


@pytest.mark.parametrize("name", sorted(DIMENSIONS))
def test_jitted_kernel_is_evaluate_and_the_scalar_formula(name):
    """evaluate runs the jitted kernel that jitted_evaluator hands out; it mixes inside
    and outside by the numpy formula of the integrand (exactly; gaussian's exp is libm's
    in the kernel, numpy's here: within an ulp or two)."""
    from numba import njit

    from tests.support.faulty_oracle import FaultyOracle, FaultyParams

    o = FunctionOracle(FunctionParams(name=name, inside=(2.0, 1.0, 0.5),
                                      outside=(0.0, 0.25, 1.0)), 16, 12)
    kernel, args = o.jitted_evaluator()

    @njit
    def inside_numba(points, args):
        return kernel(points, *args, True)

    pts = np.random.default_rng(5).random((20000, len(o.dimensions)))
    rgb, depth, vel = inside_numba(pts, args)
    np.testing.assert_array_equal(rgb, o.evaluate(pts).rgb)
    assert np.isinf(depth).all() and not vel.any()
    g = numpy_scalar(o, pts)[:, None]
    if name == "gaussian":
        np.testing.assert_allclose(o.scalar(pts), g[:, 0], rtol=1e-15, atol=0)
    else:
        np.testing.assert_array_equal(o.scalar(pts), g[:, 0])
    mix = o.inside * g if name in ("gaussian", "spike") else (o.inside - o.outside) * g
    if name == "gaussian":
        np.testing.assert_allclose(rgb, o.outside + mix, rtol=1e-15, atol=0)
    else:
        np.testing.assert_array_equal(rgb, o.outside + mix)
    # a subclass with an evaluate of its own must be called: no kernel to skip it with
    assert FaultyOracle(FaultyParams(name=name), 16, 12).jitted_evaluator() is None


def test_bad_parameters():
    with pytest.raises(ValueError, match="slope names"):
        FunctionParams(name="edge", slope={"t": 1.0})
    with pytest.raises(ValueError, match="takes no slope"):
        FunctionParams(name="disc", slope={"y": 1.0})
    with pytest.raises(ValueError, match="non-negative"):
        FunctionParams(name="disc", inside=(-1, 0, 0))
    o = FunctionOracle(FunctionParams(name="edge"), 4, 4)
    with pytest.raises(ValueError, match="shape"):
        o.evaluate(np.zeros((3, 3)))
