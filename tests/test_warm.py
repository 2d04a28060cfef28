"""A worker's sampler warm-up (kdpar.warm): it never calls the real oracle and changes no
render."""

from __future__ import annotations

import numpy as np
import pytest

from kdpar import worker
from kdpar.config import load_config
from kdpar.render import render
from kdpar.warm import warm_sampler


class Counting:
    """The oracle, counting the points it is asked for."""

    def __init__(self, oracle):
        self.inner = oracle
        self.points = 0
        self.dimensions = oracle.dimensions
        self.provides_aux = oracle.provides_aux

    def evaluate(self, points, want_aux=False):
        self.points += len(points)
        return self.inner.evaluate(points, want_aux)


@pytest.mark.parametrize("sets", [[("sampler.type", "kdpar")],
                                  [("sampler.type", "kdpar"), ("sampler.preset", "paper")],
                                  [("sampler.type", "pixel_adaptive")],
                                  [("sampler.type", "mdas")]])
def test_warm_up_calls_no_oracle_and_changes_no_image(root, sets):
    c = load_config(root / "configs/functions/moving_edge.yaml",
                    [*sets, ("image.width", 24), ("image.height", 16), ("samples.spp", 8),
                     ("executor.type", "serial")])
    before = render(c).image
    oracle, sampler = worker.worker_objects(c)
    counting = Counting(oracle)
    warm_sampler(c, sampler, counting)
    assert counting.points == 0
    assert np.array_equal(render(c).image, before)
