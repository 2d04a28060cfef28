"""kdpar's sampler overhead per sample with a (nearly) zero-cost oracle, on one core.

Runs prepare + refine + reconstruct of every subspace in this process with an oracle that
returns a precomputed-cost-free edge (its own time is measured and subtracted), and writes
the time per sample of each stage to ``docs/sampler_overhead.md``.

    .venv/bin/python benchmarks/sampler_overhead.py [--spp 4] [--size 256]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from kdpar.config.load import validate_config
from kdpar.oracle import OracleResult
from kdpar.samplers.kdpar import PLUGIN

DOCS = Path(__file__).resolve().parents[1] / "docs"


class CheapOracle:
    """An edge moving with t (or static): the cheapest integrand that still adapts."""

    def __init__(self, dims):
        self._dims = dims
        self.seconds = 0.0

    @property
    def dimensions(self):
        return self._dims

    @property
    def provides_aux(self):
        return False

    def referenced_files(self):
        return []

    def close(self):
        pass

    def evaluate(self, points, want_aux=False):
        t0 = time.perf_counter()
        e = 0.5 + 0.2 * (points[:, 1] - 0.5)
        if points.shape[1] > 2:
            e = e + 0.2 * (points[:, 2] - 0.5)
        v = np.where(points[:, 0] < e, 1.0, 0.05)
        rgb = np.repeat(v[:, None], 3, axis=1)
        self.seconds += time.perf_counter() - t0
        return OracleResult(rgb)


def measure(size: int, spp: int, dims: tuple[str, ...], batch: int) -> dict:
    raw = {"oracle": {"type": "function", "name": "edge"}, "image": {"width": size,
           "height": size}, "samples": {"spp": spp}, "sampler": {"type": "kdpar",
           "batch_size": batch}, "output": {"dir": "/tmp/kdpar-overhead"}}
    config = validate_config(raw)
    oracle = CheapOracle(dims)
    sampler = PLUGIN.factory(config)
    small = validate_config({**raw, "image": {"width": 16, "height": 16}})
    sampler.run_task(small, sampler.plan(small, oracle).tasks[0], oracle)   # warm-up (jit)
    oracle.seconds = 0.0
    t0 = time.perf_counter()
    plan = sampler.plan(config, oracle)
    t_plan = time.perf_counter() - t0
    o_plan = oracle.seconds
    refine = reconstruct = 0.0
    oracle.seconds = 0.0
    for task in plan.tasks:
        res = sampler.run_task(config, task, oracle)
        refine += res.stats["refine_s"]
        reconstruct += res.stats["reconstruct_s"]
    n = config.total_samples
    over = (t_plan - o_plan + refine + reconstruct - oracle.seconds) / n
    return {"dims": "/".join(dims), "N_T": n, "B": batch, "tasks": len(plan.tasks),
            "prepare_us": (t_plan - o_plan) / n * 1e6,
            "refine_us": (refine - oracle.seconds) / n * 1e6,
            "reconstruct_us": reconstruct / n * 1e6, "total_us": over * 1e6,
            "oracle_us": (oracle.seconds + o_plan) / n * 1e6}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--spp", type=int, default=4)
    args = ap.parse_args()
    rows = []
    for dims in (("x", "y"), ("x", "y", "t")):
        for batch in (1, 64, 1024):
            r = measure(args.size, args.spp, dims, batch)
            rows.append(r)
            print(r, flush=True)
    lines = ["# kdpar sampler overhead", "",
             "Time per sample spent in the sampler (prepare, refine, reconstruct), with an "
             "oracle whose own time is measured and subtracted, on one core of this machine.",
             f"`{args.size}x{args.spp}` spp per pixel, default parameters except B.",
             "Command: `.venv/bin/python benchmarks/sampler_overhead.py`", "",
             "| dims | N_T | B | subspaces | prepare us | refine us | reconstruct us | "
             "total us/sample | oracle us |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['dims']} | {r['N_T']} | {r['B']} | {r['tasks']} | "
                     f"{r['prepare_us']:.2f} | {r['refine_us']:.2f} | "
                     f"{r['reconstruct_us']:.2f} | **{r['total_us']:.2f}** | "
                     f"{r['oracle_us']:.2f} |")
    DOCS.mkdir(exist_ok=True)
    (DOCS / "sampler_overhead.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
