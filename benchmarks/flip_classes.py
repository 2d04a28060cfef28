"""FLIP by pixel class: where kdpar's and pixel_adaptive's LDR-FLIP exceeds Sobol's.

docs/quality.md's breakdown splits relMSE over four pixel classes (edge, next to edge,
dark, flat: ``pixel_classes`` of benchmarks/quality.py); this splits the mean LDR-FLIP
the same way, so that a row whose FLIP is above Sobol's shows where. A class's share is
the sum of the FLIP error map over its pixels divided by all pixels (the shares add up to
the mean FLIP). Every value is a mean over seeds 0..N-1 of the render at that seed, with
the same references and configs as benchmarks/quality.py. With ``--by-count``, a second
table groups kdpar's pixels by their own sample count (its ``spp`` AOV) and sums, over
those pixels, kdpar's FLIP map and Sobol's (same seed): where the sampler's allocation
leaves a pixel below Sobol's count, and what that costs in FLIP.

    .venv/bin/python benchmarks/flip_classes.py CASE SPPS [--size 64] [--seeds 8]
        [--by-count] [--set KEY=VALUE]   (e.g. street 4,8,16; --set applies to kdpar)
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


def one(args: tuple) -> tuple:
    """(sampler, spp, mean FLIP, per-class FLIP shares, seed, FLIP map, spp AOV) of one
    render."""
    from kdpar.metrics import flip_map
    from kdpar.render import render

    name, size, spp, sampler, seed, sets = args
    logging.disable(logging.WARNING)
    ref = Q.reference(name, size)
    extra = [*Q.SAMPLERS[sampler], *(sets if sampler == "kdpar" else ())]
    r = render(Q._config(name, size, [("samples.spp", spp), *extra], seed))
    err, mean = flip_map(np.asarray(r.image), ref)
    cls = Q.pixel_classes(ref)
    return (sampler, spp, float(mean), [float(err[cls == k].sum() / err.size)
                                        for k in range(len(Q.CLASSES))],
            seed, err, np.rint(r.aovs["spp"]).astype(np.int64))


def by_count(res: list, spp: int, seeds: int) -> None:
    """The ``--by-count`` table of one spp (see the module docstring)."""
    maps = {(r[0], r[4]): r for r in res if r[1] == spp}
    acc: dict[int, list[float]] = {}
    for seed in range(seeds):
        kd, so = maps[("kdpar", seed)], maps[("sobol", seed)]
        for c in np.unique(kd[6]):
            m = kd[6] == c
            a = acc.setdefault(int(c), [0.0, 0.0, 0.0])
            a[0] += m.sum() / seeds
            a[1] += so[5][m].sum() / seeds
            a[2] += kd[5][m].sum() / seeds
    total = sum(a[1] for a in acc.values())
    for c, (n, fs, fk) in sorted(acc.items()):
        print(f"| {spp} | {c} | {n:.1f} | {fs:.2f} | {fk:.2f} | {fk / max(fs, 1e-300):.2f} | "
              f"{(fk - fs) / total:+.4f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case")
    ap.add_argument("spps")
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--by-count", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a sampler override of kdpar (repeatable)")
    a = ap.parse_args()
    import yaml

    sets = tuple((f"sampler.{k}", yaml.safe_load(v))
                 for k, v in (kv.split("=", 1) for kv in a.set))
    spps = [int(x) for x in a.spps.split(",")]
    todo = [(a.case, a.size, spp, s, seed, sets) for spp in spps for s in SAMPLERS
            for seed in range(a.seeds)]
    with ProcessPoolExecutor(2) as ex:
        res = list(ex.map(one, todo))
    print(f"benchmarks/flip_classes.py {a.case} {a.spps} --size {a.size} --seeds {a.seeds}"
          + "".join(f" --set {kv}" for kv in a.set))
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
    if a.by_count:
        print()
        print("| spp | kdpar's count | pixels (mean) | Sobol's FLIP sum there | kdpar's | "
              "ratio | excess / Sobol's mean FLIP sum |")
        print("|---|---|---|---|---|---|---|")
        for spp in spps:
            by_count(res, spp, a.seeds)


if __name__ == "__main__":
    main()
