"""pixel_adaptive with ``counts: power_of_two`` against Sobol and today's pixel_adaptive.

Each variant renders seeds ``seed0 .. seed0 + seeds - 1`` of every case and spp (the cases,
references and relMSE of ``benchmarks/quality.py``: exact images for the closed-form
integrands, cached 1024-spp Sobol references for the tracer scenes); a ratio cell is
mean relMSE / mean relMSE of the other sampler, with the per-seed range [min, max] of the
per-seed ratios; with ``--flip``, also the ratio of the mean LDR-FLIPs. ``VARIANT+NAME``
is VARIANT under another name (for ``--set``). ``--jobs`` renders at a time (1).

    .venv/bin/python benchmarks/pow2_counts.py [--cases gaussian,edge] [--spps 4,16,64]
        [--seeds 8] [--variants sobol,pixel_adaptive,pow2_half,pow2_net]
        [--against sobol,pixel_adaptive] [--set VARIANT:KEY=VALUE] [--flip] [--jobs 2]
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import quality  # noqa: E402

PA = [("sampler.type", "pixel_adaptive")]
VARIANTS = {
    "sobol": [("sampler.type", "sobol")],
    "pixel_adaptive": PA,
    "pow2_half": PA + [("sampler.counts", "power_of_two")],
    "pow2_net": PA + [("sampler.counts", "power_of_two"), ("sampler.error", "net_half")],
    "pow2_net_1level": PA + [("sampler.counts", "power_of_two"), ("sampler.error", "net_half"),
                             ("sampler.net_history", False)],
    "pow2_net_err": PA + [("sampler.counts", "power_of_two"), ("sampler.error", "net_half"),
                          ("sampler.priority", "error")],
    "kdpar": [("sampler.type", "kdpar")],
    "kdpar_pow2": [("sampler.type", "kdpar"), ("sampler.counts", "power_of_two")],
}
DEFAULT_CASES = ("gaussian,edge,moving_edge,defocused_edge,soft_shadow,disc,spike,"
                 "three_balls,billiards")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=DEFAULT_CASES)
    ap.add_argument("--spps", default="4,16,64")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--variants", default="sobol,pixel_adaptive,pow2_half,pow2_net")
    ap.add_argument("--against", default="sobol,pixel_adaptive",
                    help="the variants every other one is divided by")
    ap.add_argument("--set", action="append", default=[], metavar="VARIANT:KEY=VALUE",
                    help="an extra override of one variant (repeatable)")
    ap.add_argument("--flip", action="store_true", help="FLIP ratios too")
    ap.add_argument("--jobs", type=int, default=1, help="renders at a time")
    args = ap.parse_args(argv)
    import yaml

    names = args.cases.split(",")
    spps = [int(s) for s in args.spps.split(",")]
    variants = args.variants.split(",")
    sets = {v: list(VARIANTS[v.split("+")[0]]) for v in variants}
    for s in args.set:
        v, kv = s.split(":", 1)
        k, val = kv.split("=", 1)
        sets[v].append((k, yaml.safe_load(val)))
    seeds = list(range(args.seed0, args.seed0 + args.seeds))
    t0 = time.perf_counter()
    got: dict = {}
    base = [v for v in args.against.split(",") if v in variants]
    mine = [v for v in variants if v not in base]
    head = ("| case | spp | " + " | ".join(f"{v} relMSE" for v in variants) + " | "
            + " | ".join(f"{m} / {o}" for m in mine for o in base)
            + "".join(f" | {m} / {o} FLIP" for m in mine for o in base if args.flip) + " |")
    print(head)
    print("|" + "---|" * (head.count("|") - 1), flush=True)
    summary: dict = {}
    flips: dict = {}
    pool = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None
    for n in names:
        quality.reference(n, args.size)
        for spp in spps:
            todo = [(n, args.size, spp, sets[v], k) for v in variants for k in seeds]
            res = list(pool.map(quality.job, todo) if pool else map(quality.job, todo))
            for i, v in enumerate(variants):
                part = res[i * len(seeds):(i + 1) * len(seeds)]
                got[(n, spp, v)] = np.array([r[0] for r in part])
                flips[(n, spp, v)] = np.array([r[5] for r in part])
            cells = [f"{got[(n, spp, v)].mean():.3g}" for v in variants]
            ratios = []
            for m in mine:
                for o in base:
                    a, b = got[(n, spp, m)], got[(n, spp, o)]
                    ratios.append(quality.ratio_cell(a, b))
                    summary.setdefault((m, o), []).append(a.mean() / b.mean())
            for m in mine:
                for o in base:
                    if args.flip:
                        r = flips[(n, spp, m)].mean() / flips[(n, spp, o)].mean()
                        ratios.append(f"{r:.3f}")
                        summary.setdefault((m, o, "FLIP"), []).append(r)
            print(f"| {n} | {spp} | " + " | ".join(cells) + " | " + " | ".join(ratios)
                  + " |", flush=True)
    if pool:
        pool.shutdown()
    print()
    print("Geometric mean of the ratios over all rows [worst row]: " + "; ".join(
        f"{' / '.join(k)} {np.exp(np.mean(np.log(r))):.2f} [{max(r):.2f}]"
        for k, r in summary.items()))
    print(f"seeds {seeds[0]}..{seeds[-1]}, {args.size} px, "
          f"{(time.perf_counter() - t0) / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
