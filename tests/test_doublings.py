"""The doublings of power-of-two counts (kdpar.samplers.doublings) against the candidate
order written out by a full sort, and the octave-by-octave pixel stats of
``counts: power_of_two`` against the numpy reference of ``pixel_adaptive``."""

import numpy as np
import pytest

from kdpar.metrics import RELMSE_EPS
from kdpar.samplers.doublings import descending_order, doubling_counts
from kdpar.samplers.kdpar import _staged as S
from kdpar.samplers.kdpar.layout import PixelStats
from kdpar.samplers.kdpar.staged import _StatsView
from kdpar.samplers.pixel_adaptive import NetHistory, PixelAdaptiveParams


def _reference_counts(priority, n, share, cap, positive=True, skip=False, rate=1.0,
                      per_sample=True):
    """Every candidate (pixel i's j-th doubling while n 2^(j+1) <= cap) sorted by
    decreasing prediction, then pixel, then j; taken while it fits."""
    prio = np.where(np.isfinite(priority), priority, 0.0)
    step = 2.0 ** -(rate + (1.0 if per_sample else 0.0))
    cand = [(-(prio[i] * step ** float(j)), i, j) for i in range(len(n)) if n[i] > 0
            and not (positive and prio[i] <= 0)
            for j in range(64) if n[i] << (j + 1) <= max(cap, 1)]
    extra, done, left = np.zeros(len(n), np.int64), np.zeros(len(n), np.int64), share
    for _, i, j in sorted(cand):
        if left <= 0:
            break
        if done[i] != j:
            continue
        c = int(n[i]) << j
        if c <= left:
            done[i] += 1
            extra[i] += c
            left -= c
        elif not skip:
            break
    return extra


@pytest.mark.parametrize("seed", range(4))
def test_doubling_counts_equal_the_sorted_candidates(seed):
    rng = np.random.default_rng(seed)
    for trial in range(150):
        m = int(rng.integers(0, 60))
        n = (2 ** rng.integers(0, 6, m)) * (rng.random(m) > 0.05)
        prio = np.round(rng.random(m), int(rng.integers(1, 4))) * 3.0 ** rng.integers(-2, 2, m)
        if m:
            prio[rng.random(m) < 0.15] = rng.choice([np.inf, np.nan, -1.0, -0.0, 1e-320])
        kw = dict(positive=bool(rng.random() < .5), skip=bool(rng.random() < .5),
                  rate=float(rng.choice([0.0, 0.7, 1.0, 2.0])),
                  per_sample=bool(rng.random() < .7))
        share, cap = int(rng.integers(0, 3 * m + 2)), int(rng.integers(1, 130))
        assert doubling_counts(prio, n, share, cap, **kw).tolist() == \
            _reference_counts(prio, n, share, cap, **kw).tolist(), (trial, kw)


def test_descending_order_is_a_stable_argsort():
    rng = np.random.default_rng(5)
    for k in (0, 1, 2, 17, 3000):
        x = rng.random(k) * rng.choice([1.0, -1.0, 1e-300, 1e300], k)
        x[::3] = np.round(x[::3], 1)
        x[rng.random(k) < 0.1] = rng.choice([0.0, -0.0, np.inf, -np.inf, 5e-324])
        assert descending_order(x).tolist() == np.argsort(-x, kind="stable").tolist()
    # ties (0.0 and -0.0 equal) stay in index order; a sort by value alone would fail
    assert descending_order(np.array([0.0, 2.0, -0.0, 2.0])).tolist() == [1, 3, 0, 2]


def _reference_octaves(stats, pts, rgb, seq, win, hist, p):
    """Octave by octave: the pixel sums, then pixel_adaptive's NetHistory.record."""
    x0, y0, w, h, width, height = win
    octave = np.array([int(s).bit_length() for s in seq])
    for j in range(int(octave.max()) + 1):
        m = octave == j
        if not m.any():
            continue
        S.add_pixel_stats(stats, pts[m], rgb[m], seq[m], win)
        col = np.clip((pts[m, 0] * width).astype(np.int64), x0, x0 + w - 1) - x0
        row = np.clip((pts[m, 1] * height).astype(np.int64), y0, y0 + h - 1) - y0
        touched = np.zeros(len(stats.n), bool)
        touched[row * w + col] = True
        hist.record(_StatsView(stats), p, touched)


def test_add_in_octaves_equals_the_record_of_every_level():
    rng = np.random.default_rng(2)
    w, h, width, height = 6, 5, 8, 8
    win = (1, 2, w, h, width, height)
    npx = w * h
    pts = np.column_stack([(1 + rng.random(900) * w) / width, (2 + rng.random(900) * h) / height])
    rgb = rng.random((900, 3)) ** 3
    seq = rng.integers(0, 70, 900)
    p = PixelAdaptiveParams(type="pixel_adaptive", counts="power_of_two", error="net_half")
    out = []
    for fn in ("kernel", "reference"):
        st = PixelStats(np.zeros(npx, np.int64), np.zeros((npx, 3)), np.zeros((npx, 8), np.int64),
                        np.zeros((npx, 8, 3)))
        hist = NetHistory.empty(npx)
        for a in range(0, 900, 300):          # in three batches, as the stages come
            sl = slice(a, a + 300)
            if fn == "kernel":
                S.add_in_octaves(st, pts[sl], rgb[sl], seq[sl], win, True, RELMSE_EPS,
                                 p.history_rate, hist.acc, hist.cnt)
            else:
                _reference_octaves(st, pts[sl], rgb[sl], seq[sl], win, hist, p)
        out.append((st, hist))
    (a, ha), (b, hb) = out
    assert ha.cnt.sum() > npx and (ha.acc > 0).any()
    for x, y in zip((*a, ha.acc, ha.cnt), (*b, hb.acc, hb.cnt), strict=True):
        np.testing.assert_array_equal(x, y)


def test_a_tie_the_rounding_makes_goes_by_pixel():
    # two priorities one ulp apart whose second doublings round to the same prediction:
    # pixel 1 doubles first, then the tie at j = 1 goes to pixel 0 (by pixel, as a full
    # sort of the candidates has it), which spends the share
    step = 2.0 ** -1.7
    lo = next(x for x in np.linspace(1.0, 2.0, 4001)
              if x * step == np.nextafter(x, 3.0) * step)
    prio, n = np.array([lo, np.nextafter(lo, 3.0)]), np.array([2, 2])
    assert _reference_counts(prio, n, 8, 8, rate=0.7).tolist() == [6, 2]
    assert doubling_counts(prio, n, 8, 8, rate=0.7).tolist() == [6, 2]
