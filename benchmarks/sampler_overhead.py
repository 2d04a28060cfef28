"""kdpar's sampler overhead per sample (issue 13): default preset, closed-form oracles, serial.

Two measures, both against ``sobol`` on the same config (both sides in the same run):

* **whole command** (the issue's definition): ``(kdpar wall - sobol wall) / N_T`` of
  ``kdpar render`` run as a subprocess, the two samplers alternating, median of ``--runs``
  walls each (start-up, numba cache loading, exact reference, metrics and writing included
  on both sides: only the difference counts);
* **stages, in process** (after a warm-up render, so no compilation): prepare, base pass
  (the prelude tasks), replan, refine and reconstruct of every subspace, each minus the
  oracle's own time (measured around every ``evaluate`` call), in µs per sample of N_T;
  ``sobol``'s plan + tasks minus its oracle time is the yardstick the total is compared to.

The closed-form integrands (``oracles/functions.py``) cover every D of the issue: 2-D
(``edge``), 3-D (``moving_edge``), 4-D (``soft_shadow``, ``defocused_edge``), 5-D
(``moving_defocused_edge``: t and the lens) and 7-D (``blurred_shadow``: t, lens, light).

    .venv/bin/python benchmarks/sampler_overhead.py [--runs 3] [--out FILE] [--only NAME:SIZE:SPP]
    .venv/bin/python benchmarks/sampler_overhead.py --kernels     # where the refine time goes
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = [("edge", 256, 16), ("moving_edge", 256, 16), ("soft_shadow", 256, 16),
         ("moving_defocused_edge", 256, 16), ("blurred_shadow", 256, 16),
         ("soft_shadow", 512, 16)]


def overrides(sampler: str, size: int, spp: int) -> list[tuple[str, object]]:
    return [("sampler.type", sampler), ("samples.spp", spp), ("image.width", size),
            ("image.height", size), ("executor.type", "serial")]


def command_walls(name: str, size: int, spp: int, runs: int) -> dict[str, list[float]]:
    """Wall seconds of ``kdpar render`` for kdpar and sobol, alternating, ``runs`` each."""
    walls: dict[str, list[float]] = {"kdpar": [], "sobol": []}
    with tempfile.TemporaryDirectory() as tmp:
        def wall(sampler: str, sz: int) -> float:
            cmd = [sys.executable, "-m", "kdpar", "render",
                   str(ROOT / f"configs/functions/{name}.yaml"), "--quiet", "--force",
                   "-o", f"{tmp}/out-{sampler}"]   # not tmp/kdpar: -m kdpar would import it
            for k, v in overrides(sampler, sz, spp):
                cmd += ["--set", f"{k}={v}"]
            t0 = time.perf_counter()
            # cwd: not the checkout, so that PYTHONPATH (not '' on sys.path) picks kdpar
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=os.environ,
                           cwd=tmp)
            return time.perf_counter() - t0

        for sampler in walls:                # warm-up: numba's cache is written once
            wall(sampler, 16)
        for _ in range(runs):
            for sampler in walls:
                walls[sampler].append(wall(sampler, size))
    return walls


class Timed:
    """The oracle with the seconds spent in its ``evaluate`` counted."""

    def __init__(self, oracle):
        self.oracle = oracle
        self.seconds = 0.0
        self._evaluate = oracle.evaluate
        oracle.evaluate = self.evaluate

    def evaluate(self, points, want_aux=False):
        t0 = time.perf_counter()
        res = self._evaluate(points, want_aux=want_aux)
        self.seconds += time.perf_counter() - t0
        return res

    def lap(self) -> float:
        s, self.seconds = self.seconds, 0.0
        return s


def stages(name: str, size: int, spp: int, sampler_type: str = "kdpar") -> dict[str, float]:
    """Seconds of each stage of one in-process render, the oracle's time taken out."""
    from kdpar import worker
    from kdpar.config import load_config

    def config(sz):
        return load_config(ROOT / f"configs/functions/{name}.yaml",
                           overrides(sampler_type, sz, spp), seed=0)

    def run(cfg, out):
        oracle, sampler = worker.worker_objects(cfg)
        timed = Timed(oracle)
        t = time.perf_counter()
        plan = sampler.plan(cfg, oracle)
        out["prepare"] = time.perf_counter() - t - timed.lap()
        if plan.prelude:
            t = time.perf_counter()
            pre = [sampler.run_task(cfg, task, oracle) for task in plan.prelude]
            out["base_pass"] = time.perf_counter() - t - timed.lap()
            t = time.perf_counter()
            plan = sampler.replan(cfg, oracle, plan, pre)
            out["replan"] = time.perf_counter() - t
        t = time.perf_counter()
        refine = reconstruct = 0.0
        for task in plan.tasks:
            res = sampler.run_task(cfg, task, oracle)
            refine += res.stats.get("refine_s", 0.0)
            reconstruct += res.stats.get("reconstruct_s", 0.0)
        tasks = time.perf_counter() - t
        o = timed.lap()
        if sampler_type == "kdpar":
            out["refine"] = refine - o
            out["reconstruct"] = reconstruct
        out["tasks"] = tasks - o
        out["oracle"] = o
        worker.release(cfg)
        oracle.evaluate = timed._evaluate

    run(config(32), {})                      # warm-up: numba's cache, the oracle's set-up
    out: dict[str, float] = {}
    run(config(size), out)
    return out


KERNELS = {
    "kdpar.samplers.kdpar._kernels": ("insert_points", "update_leaves"),
    "kdpar.samplers.kdpar._staged": ("stage_points", "node_variance", "leaf_extents",
                                     "pixel_allocation", "pixel_errors", "add_pixel_stats",
                                     "sample_density", "pixel_sums", "leaf_of_samples"),
    "kdpar.samplers.kdpar.staged": ("dilated", "proportional_counts", "own_base_points",
                                    "sobol_uint32", "find_outliers"),
}


def kernels(name: str, size: int, spp: int) -> dict[str, float]:
    """µs per sample of N_T spent in each kernel (and Python step) the default path calls
    from Python, over one in-process render (after a warm-up): each is wrapped in a timer
    where it is looked up (the module attribute)."""
    import importlib

    acc: dict[str, float] = {}
    saved = []
    for mod_name, fns in KERNELS.items():
        mod = importlib.import_module(mod_name)
        for fn in fns:
            f = getattr(mod, fn)
            saved.append((mod, fn, f))

            def timed(*a, _f=f, _k=fn, **kw):
                t0 = time.perf_counter()
                try:
                    return _f(*a, **kw)
                finally:
                    acc[_k] = acc.get(_k, 0.0) + time.perf_counter() - t0
            setattr(mod, fn, timed)
    try:
        stages(name, 32, spp)
        acc.clear()
        st = stages(name, size, spp)
    finally:
        for mod, fn, f in saved:
            setattr(mod, fn, f)
    n_t = size * size * spp
    out = {k: v / n_t * 1e6 for k, v in sorted(acc.items(), key=lambda kv: -kv[1])}
    out["refine (all)"] = st["refine"] / n_t * 1e6
    out["reconstruct (all)"] = st["reconstruct"] / n_t * 1e6
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--out", default=None, help="JSON file for the raw figures")
    ap.add_argument("--only", default=None, help="one case: name:size:spp")
    ap.add_argument("--kernels", action="store_true",
                    help="only the per-kernel breakdown of each case (one render)")
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    cases = CASES
    if args.only:
        n, s, p = args.only.split(":")
        cases = [(n, int(s), int(p))]
    rows = []
    for name, size, spp in cases:
        n_t = size * size * spp
        if args.kernels:
            row = {"case": f"{name} {size}x{size} {spp} spp",
                   "kernels_us": kernels(name, size, spp), "load": os.getloadavg()}
            rows.append(row)
            print(json.dumps(row), flush=True)
            continue
        walls = command_walls(name, size, spp, args.runs)
        st = [stages(name, size, spp) for _ in range(args.runs)]
        sb = [stages(name, size, spp, "sobol") for _ in range(args.runs)]
        med = {k: statistics.median(s[k] for s in st) for k in st[0]}
        sob = statistics.median(s["tasks"] + s["prepare"] for s in sb)
        kd_in = statistics.median(sum(v for k, v in s.items() if k not in ("tasks", "oracle"))
                                  for s in st)
        row = {"case": f"{name} {size}x{size} {spp} spp", "N_T": n_t,
               "kdpar_wall": statistics.median(walls["kdpar"]),
               "sobol_wall": statistics.median(walls["sobol"]), "walls": walls,
               "stages_us": {k: v / n_t * 1e6 for k, v in med.items()},
               "inprocess_us": (kd_in - sob) / n_t * 1e6, "load": os.getloadavg()}
        row["overhead_us"] = (row["kdpar_wall"] - row["sobol_wall"]) / n_t * 1e6
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
