"""The film: order-independent sums, the "no subspace" marker, and non-finite values
counted instead of silently zeroed."""

from __future__ import annotations

import numpy as np

from kdpar.film import combine
from kdpar.samplers.base import TaskResult


def _result(task_id, window, **channels):
    return TaskResult(id=task_id, window=window, channels=channels, samples=1,
                      evaluations=1, max_channels=("subspace",))


def test_uncovered_pixels_are_marked_minus_one_and_non_finite_values_counted():
    h, w = 2, 3
    a = _result(0, (0, 1, 0, 3), rgb=np.ones((1, 3, 3)), weight=np.ones((1, 3)),
                spp=np.ones((1, 3)), error=np.array([[0.5, np.nan, np.inf]]),
                subspace=np.array([[0.0, 0.0, -np.inf]]),
                depth=np.array([[2.0, np.nan, 0.0]]), depth_weight=np.array([[1.0, 1.0, 0.0]]))
    b = _result(1, (1, 2, 0, 2), rgb=np.full((1, 2, 3), 2.0), weight=np.ones((1, 2)),
                spp=np.ones((1, 2)), error=np.zeros((1, 2)), subspace=np.ones((1, 2)))
    film = combine(w, h, [b, a])
    aovs = film.aovs()
    image = film.image()
    assert aovs["subspace"].tolist() == [[0.0, 0.0, -1.0], [1.0, 1.0, -1.0]]
    assert aovs["error"].tolist() == [[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]]
    # Z: a depth, a NaN (counted, written as inf), no depth sample (inf, not counted)
    assert aovs["Z"][0].tolist() == [2.0, np.inf, np.inf]
    assert film.nonfinite == {"error": 2, "Z": 1}
    assert np.isfinite(image).all() and image[1, 2].tolist() == [0.0, 0.0, 0.0]
    assert all(np.isfinite(v).all() for k, v in aovs.items() if k != "Z")


def test_radiance_that_overflows_is_counted():
    # a sum of finite samples that overflowed to inf
    r = _result(0, (0, 1, 0, 2), rgb=np.array([[[np.inf, 1.0, 1.0], [1.0, 1.0, 1.0]]]),
                weight=np.array([[1.0, 1.0]]), spp=np.ones((1, 2)))
    film = combine(2, 1, [r])
    image = film.image()
    assert film.nonfinite == {"rgb": 1} and image[0, 0].tolist() == [0.0, 1.0, 1.0]


def test_buffers_reserved_as_results_arrive_give_the_same_film():
    from kdpar.film import Film

    h, w = 2, 3
    a = _result(0, (0, 2, 0, 2), rgb=np.full((2, 2, 3), 0.1), weight=np.ones((2, 2)),
                subspace=np.zeros((2, 2)))
    b = _result(1, (0, 1, 1, 3), rgb=np.full((1, 2, 3), 0.2), weight=np.ones((1, 2)),
                subspace=np.ones((1, 2)))
    plain = combine(w, h, [b, a])
    film = Film(w, h)
    film.reserve(b)                          # the order results arrive in, not the ids'
    film.reserve(a)
    assert film.channels["subspace"].min() == -np.inf    # a max channel starts at -inf
    reserved = combine(w, h, [b, a], film)
    assert reserved is film and set(film.channels) == set(plain.channels)
    for name in plain.channels:
        np.testing.assert_array_equal(film.channels[name], plain.channels[name])
    assert film.aovs()["subspace"].tolist() == [[0.0, 1.0, 1.0], [0.0, 0.0, -1.0]]
