"""§4's and §5's rounds of darts: the Python side of :mod:`._rounds`.

Each round is one call of :func:`._rounds.refine_rounds` (store the batch just evaluated,
throw the next) and one oracle call through :func:`.evaluate.evaluate` (sanitising
included). The random seed of every round comes from the caller's stream, one draw a
round in order, so the darts are those of the loop of ``Tree.throw`` / ``Tree.store`` this
replaced, bit for bit (tests/test_kdpar_rounds.py).
"""

from __future__ import annotations

import numpy as np

from kdpar.oracle import Oracle
from kdpar.samplers.kdpar import _rounds as R
from kdpar.samplers.kdpar.evaluate import evaluate
from kdpar.samplers.kdpar.tree import Tree


def rounds(tree: Tree, budget: int, batch: int, rng: np.random.Generator, oracle: Oracle,
           want_aux: bool, strict: bool, counts: dict[str, int], task_id: int = -1,
           stop_when_empty: bool = False) -> int:
    """§4's and §5's rounds: ``budget`` darts in batches of ``batch`` into the highest-error
    leaves, each batch one oracle call; returns the evaluations. Each round is one call of
    :func:`._rounds.refine_rounds` (store the last batch, throw the next) and one of the
    oracle; Python does nothing else but grow the arrays, widen ``slots`` or raise. An
    empty heap ends the rounds with ``stop_when_empty`` (the prepare tree), else it is an
    error of subspace ``task_id``."""

    def draw(n: int) -> np.ndarray:     # one seed a round, drawn in order from the stream
        return np.array([int(rng.integers(0, 2**63)) for _ in range(n)], np.uint64)

    seeds = draw(-(-budget // batch) + 1)
    state = np.zeros(1, np.uint64)
    idx = np.empty(batch, np.int64)
    rec = np.zeros((batch, 4 + tree.d))
    rgb, aux = np.zeros((0, 3)), np.zeros((0, 4))
    acc = R.new_acc()
    left, r, pending, evaluated, evaluations = budget, 0, 0, 0, 0
    while True:
        status, left, r, pending = R.refine_rounds(tree.a, tree.prm, left, batch, seeds, r,
                                                   pending, evaluated, state, idx, rec, rgb,
                                                   aux, acc)
        evaluated = 0
        if status == R.EVAL:
            pts = tree.a.pts[idx[:pending]]
            rgb, aux = evaluate(oracle, pts, want_aux, strict, counts)
            # C-contiguous float64 whatever the oracle returned: one compiled kernel
            rgb = np.ascontiguousarray(rgb, np.float64)
            aux = np.full((pending, 4), np.nan) if aux is None else \
                np.ascontiguousarray(aux, np.float64)
            evaluated, pending = pending, 0
            evaluations += evaluated
        elif status == R.DONE:
            break
        elif status == R.GROW:
            n = min(batch, left)
            tree.reserve(n, 2 * n + 2)
        elif status == R.WIDEN:
            tree.widen_slots()
        elif status == R.SEEDS:
            seeds = np.concatenate([seeds, draw(len(seeds))])
        elif stop_when_empty:
            break
        else:
            raise RuntimeError(f"subspace {task_id}: no leaf to sample (empty heap)")
    tree.darts += int(acc[R.DARTS])
    tree.min_distance_ratio = min(tree.min_distance_ratio, float(acc[R.MIN_RATIO]))
    return evaluations
