"""window_max: scipy.ndimage.maximum_filter (constant 0 outside), bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import maximum_filter

from kdpar.samplers.window_max import window_max


@pytest.mark.parametrize("size", [1, 3, 5, 7])
@pytest.mark.parametrize("shape", [(1, 1), (2, 9), (17, 4), (40, 33)])
def test_equals_scipy_maximum_filter_bit_for_bit(size, shape):
    rng = np.random.default_rng(size * 100 + shape[0])
    # errors as the dilation sees them: >= 0, many exact zeros, ties, a few huge values
    a = rng.exponential(1.0, shape) * (rng.random(shape) < 0.6)
    a[rng.random(shape) < 0.05] = 1e300
    a[rng.random(shape) < 0.1] = 0.5
    want = maximum_filter(a, size=size, mode="constant", cval=0.0)
    got = window_max(a, size)
    assert got.dtype == np.float64 and got.tobytes() == want.tobytes()


def test_negative_values_meet_the_zero_outside():
    a = -np.ones((3, 3))
    got = window_max(a, 3)
    assert got[1, 1] == -1.0 and got[0, 0] == 0.0 and got[0, 1] == 0.0


def test_an_even_window_is_refused():
    with pytest.raises(ValueError, match="odd"):
        window_max(np.zeros((3, 3)), 4)
