"""FLIP by pixel class: where kdpar's and pixel_adaptive's LDR-FLIP exceeds Sobol's.

docs/quality.md's breakdown splits relMSE over four pixel classes (edge, next to edge,
dark, flat: ``pixel_classes`` of benchmarks/quality.py); this splits the mean LDR-FLIP
the same way, so that a row whose FLIP is above Sobol's shows where. A class's share is
the sum of the FLIP error map over its pixels divided by all pixels (the shares add up to
the mean FLIP). Every value is a mean over seeds 0..N-1 of the render at that seed, with
the same references and configs as benchmarks/quality.py.

    .venv/bin/python benchmarks/flip_classes.py CASE SPPS [--size 64] [--seeds 8]
    (e.g. street 4,8,16)
"""

from __future__ import annotations

import argparse
import logging
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import quality as Q  # noqa: E402

SAMPLERS = ("sobol", "pixel_adaptive", "kdpar")


def one(args: tuple) -> tuple[str, int, float, list[float]]:
    """(sampler, spp, mean FLIP, per-class FLIP shares) of one render."""
    from kdpar.metrics import flip_map
    from kdpar.render import render

    name, size, spp, sampler, seed = args
    logging.disable(logging.WARNING)
    ref = Q.reference(name, size)
    img = np.asarray(render(Q._config(name, size, [("samples.spp", spp),
                                                   *Q.SAMPLERS[sampler]], seed)).image)
    err, mean = flip_map(img, ref)
    cls = Q.pixel_classes(ref)
    return sampler, spp, float(mean), [float(err[cls == k].sum() / err.size)
                                       for k in range(len(Q.CLASSES))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case")
    ap.add_argument("spps")
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--seeds", type=int, default=8)
    a = ap.parse_args()
    spps = [int(x) for x in a.spps.split(",")]
    todo = [(a.case, a.size, spp, s, seed) for spp in spps for s in SAMPLERS
            for seed in range(a.seeds)]
    with ProcessPoolExecutor(2) as ex:
        res = list(ex.map(one, todo))
    print(f"benchmarks/flip_classes.py {a.case} {a.spps} --size {a.size} --seeds {a.seeds}")
    print("| spp | sampler | FLIP | / sobol | " + " | ".join(Q.CLASSES) + " |")
    print("|---|---|---|---|" + "---|" * len(Q.CLASSES))
    for spp in spps:
        rows = {s: [r for r in res if r[0] == s and r[1] == spp] for s in SAMPLERS}
        mean = {s: float(np.mean([r[2] for r in v])) for s, v in rows.items()}
        part = {s: np.mean([r[3] for r in v], axis=0) for s, v in rows.items()}
        for s in SAMPLERS:
            cells = [f"{part[s][k]:.3g} ({part[s][k] / max(part['sobol'][k], 1e-300):.2f}x)"
                     for k in range(len(Q.CLASSES))]
            print(f"| {spp} | {s} | {mean[s]:.4g} | {mean[s] / mean['sobol']:.3f} | "
                  + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
