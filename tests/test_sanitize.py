"""The one-pass sanitiser against its NumPy definition (NaN, Inf, negative counted per
sample; a sample with both a NaN and an Inf counts in both; negative only without either)."""

import numpy as np
import pytest

from kdpar.errors import SampleSanityError
from kdpar.sanitize import sanitize_rgb


def _reference(rgb: np.ndarray) -> tuple[np.ndarray, dict[str, int]]:
    nan = np.isnan(rgb).any(axis=-1)
    inf = np.isinf(rgb).any(axis=-1)
    neg = (rgb < 0).any(axis=-1) & ~nan & ~inf
    out = np.where(np.isfinite(rgb) & (rgb >= 0), rgb, 0.0)
    return out, {"nan": int(nan.sum()), "inf": int(inf.sum()), "negative": int(neg.sum())}


def _bad_values(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rgb = rng.random((n, 3))
    pick = rng.random((n, 3))
    rgb[pick < 0.05] = np.nan
    rgb[(pick >= 0.05) & (pick < 0.10)] = np.inf
    rgb[(pick >= 0.10) & (pick < 0.13)] = -np.inf
    rgb[(pick >= 0.13) & (pick < 0.20)] *= -1.0
    rgb[(pick >= 0.20) & (pick < 0.22)] = -0.0           # not negative: kept as it is
    return rgb


@pytest.mark.parametrize("seed", range(4))
def test_counts_and_values_match_the_numpy_definition(seed):
    rgb = _bad_values(5000, seed)
    want, want_counts = _reference(rgb)
    got, counts = sanitize_rgb(rgb.copy())
    assert counts == want_counts
    assert min(counts.values()) > 0
    np.testing.assert_array_equal(got, want)
    assert np.array_equal(np.signbit(got), np.signbit(want))   # -0.0 stays -0.0


def test_mixed_rows_count_in_each_kind():
    rgb = np.array([[np.nan, np.inf, 1.0],      # NaN and Inf: both
                    [-1.0, np.nan, 0.0],        # NaN (the negative is not counted)
                    [-np.inf, -2.0, 0.0],       # Inf only
                    [-1e-300, 0.0, 0.0],        # negative
                    [-0.0, 0.0, 1.0]])          # clean
    got, counts = sanitize_rgb(rgb)
    assert counts == {"nan": 2, "inf": 2, "negative": 1}
    # channel by channel: only the bad channels become 0
    np.testing.assert_array_equal(got, [[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                                        [0.0, 0.0, 0.0], [-0.0, 0.0, 1.0]])


def test_strided_float32_and_one_dimensional_inputs():
    rgb = _bad_values(999, 7)
    want, want_counts = _reference(rgb[::3, ::2])
    got, counts = sanitize_rgb(rgb[::3, ::2])              # a strided view: (333, 2)
    assert counts == want_counts
    np.testing.assert_array_equal(got, want)
    f32 = rgb.astype(np.float32)
    assert sanitize_rgb(f32)[1] == _reference(f32.astype(np.float64))[1]
    assert sanitize_rgb(np.array([1.0, -2.0, 3.0]))[1] == {"nan": 0, "inf": 0,
                                                           "negative": 1}


def test_clean_input_is_returned_unchanged():
    rgb = np.random.default_rng(3).random((100, 3))
    got, counts = sanitize_rgb(rgb)
    assert counts == {"nan": 0, "inf": 0, "negative": 0}
    assert got is rgb


def test_strict_raises_with_the_counts():
    with pytest.raises(SampleSanityError, match="1 NaN, 0 Inf and 0 negative"):
        sanitize_rgb(np.array([[np.nan, 0.0, 0.0]]), strict=True)
