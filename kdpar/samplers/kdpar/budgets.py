"""How many samples each stage gets: eq. 1 (initial samples) and eq. 9 (subspace budgets).

eq. 1: ``N_I = (omega N_T D / M_c + 1) U_Omega``. ``M_c`` ("samples that fit in memory") is a
config value, never read from the machine. The result is clamped to
``[initial_fraction_min, initial_fraction_max] * N_T`` (the paper: 1-5 %), then raised to
``min_subspaces * U_Omega`` so that there are enough subspaces to balance the workers; when
``min_subspaces * U_Omega`` does not fit in ``initial_fraction_max * N_T``, U_Omega itself is
lowered (never below 8) and the value used is reported in stats.json.

eq. 9: ``B_i = eps_i / E_total (N_T + N_Delta U_Omega) - U_Omega``. Read as the number of *new*
samples of subspace i, it sums to N_T, but the initial samples are already spent, so the
``N_T - N_I`` new samples are shared in proportion to ``max(B_i, 0)`` (no subspace ends below
its initial count), rounded by largest remainder (ties to the lower index), so the final
real-sample count of the image is N_T exactly. ``volume_share`` (beta, not in the paper)
mixes in budgets by volume, ``(1 - beta) error share + beta volume share``, so that a subspace
whose prepare samples all agree (eps_i = 0, which eq. 9 gives no new samples) still gets some
and does not miss a feature that its few initial samples did not see. A flat scene
(``E_total = 0``, or every ``B_i <= 0``) shares them by unit-cube volume.
"""

from __future__ import annotations

import math

import numpy as np

MIN_PREPARE_CAPACITY = 8


def initial_samples(n_t: int, d: int, omega: float, m_c: float, capacity: int,
                    frac_min: float, frac_max: float, min_subspaces: int) -> tuple[int, int]:
    """``(N_I, U_Omega used)`` by eq. 1 and the clamps of the module docstring."""
    if n_t <= 0:
        raise ValueError("N_T must be positive")
    cap = int(capacity)
    hi = max(1, int(math.floor(frac_max * n_t)))
    if min_subspaces * cap > hi:
        cap = max(MIN_PREPARE_CAPACITY, hi // max(min_subspaces, 1))
    n_i = (omega * n_t * d / m_c + 1.0) * cap                       # eq. 1
    n_i = min(max(n_i, frac_min * n_t), hi)
    n_i = max(n_i, min_subspaces * cap)
    n_i = int(min(round(n_i), n_t))
    return max(n_i, min(cap, n_t)), cap


def largest_remainder(shares: np.ndarray, total: int) -> np.ndarray:
    """Integers ``>= 0`` proportional to ``shares`` that sum to ``total`` exactly."""
    shares = np.asarray(shares, np.float64)
    s = shares.sum()
    if total <= 0 or len(shares) == 0:
        return np.zeros(len(shares), np.int64)
    if not (s > 0) or not math.isfinite(s):
        shares = np.ones(len(shares))
        s = float(len(shares))
    exact = shares / s * total
    base = np.floor(exact).astype(np.int64)
    left = int(total - base.sum())
    if left > 0:
        order = np.lexsort((np.arange(len(exact)), -(exact - base)))
        base[order[:left]] += 1
    return base


def subspace_budgets(errors: np.ndarray, volumes: np.ndarray, initial: np.ndarray,
                     n_t: int, capacity: int, volume_share: float = 0.0
                     ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Final real-sample counts of the subspaces by eq. 9.

    Returns ``(final, raw_b, flat)``: ``final[i] >= initial[i]`` with ``final.sum() == n_t``
    (when ``initial.sum() <= n_t``), the raw eq. 9 values, and whether volume shares were
    used.
    """
    errors = np.asarray(errors, np.float64)
    initial = np.asarray(initial, np.int64)
    n_delta = len(errors)
    e_total = float(errors.sum())
    new_total = int(n_t - initial.sum())
    if new_total < 0:
        raise ValueError("the initial samples exceed N_T")
    flat = not (e_total > 0.0) or not math.isfinite(e_total)
    if flat:
        raw = np.full(n_delta, -float(capacity))
    else:
        raw = errors / e_total * (n_t + n_delta * capacity) - capacity   # eq. 9
    share = np.maximum(raw, 0.0)
    vshare = np.asarray(volumes, np.float64) / float(np.sum(volumes))
    if flat or not share.sum() > 0:
        flat = True
        share = vshare
    elif volume_share > 0.0:
        share = (1.0 - volume_share) * share / share.sum() + volume_share * vshare
    return initial + largest_remainder(share, new_total), raw, flat
