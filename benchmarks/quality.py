"""kdpar against Sobol and per-pixel adaptive sampling at equal samples, over seeds.

For every case (a bundled config at ``--size`` x ``--size``) and spp, each sampler renders
seeds ``seed0 .. seed0 + seeds - 1``; the table gives the mean relMSE of each and the ratio
of the means kdpar / other with the per-seed range [min, max] of kdpar_k / other_k. The
references are the exact per-pixel integrals for the closed-form integrands and a
1024-spp Sobol render from the reference stream (``kdpar.reference``) for the tracer scenes,
cached in ``out/quality_refs``. For the rows kdpar loses to pixel_adaptive, a per-pixel
breakdown says where the extra error sits (edge / dark / flat pixels of the reference).

    .venv/bin/python benchmarks/quality.py                  # the whole table (three runs)
    .venv/bin/python benchmarks/quality.py --quick          # 6 cases, 64 px, 4 and 16 spp, 8 seeds
    .venv/bin/python benchmarks/quality.py [--cases all] [--spps 1,4,16,64] [--seeds 8]
        [--seed0 0] [--size 64] [--samplers sobol,pixel_adaptive,kdpar,kdpar_paper]
        [--set sampler.stages=4] [--jobs 2] [--out docs/quality.md | --print]

Renders run serially, ``--jobs`` at a time: the times (us per sample) are measured under
that load and are only indicative (time is measured by the timing benchmarks).
"""

from __future__ import annotations

import argparse
import datetime
import logging
import os
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REFS = ROOT / "out" / "quality_refs"
REF_SPP = 1024
CASES = {
    "edge": "configs/functions/edge.yaml",
    "moving_edge": "configs/functions/moving_edge.yaml",
    "defocused_edge": "configs/functions/defocused_edge.yaml",
    "soft_shadow": "configs/functions/soft_shadow.yaml",
    "disc": "configs/functions/disc.yaml",
    "spike": "configs/functions/spike.yaml",
    "gaussian": "configs/functions/gaussian.yaml",
    "quickstart": "configs/quickstart.yaml",
    "three_balls": "configs/three_balls.yaml",
    "billiards": "configs/billiards.yaml",
    "street": "configs/street.yaml",
    "dragon_dof": "configs/dragon_dof.yaml",
    "mesh_checker": "configs/mesh_checker.yaml",
    "soft_light": "configs/soft_light.yaml",
    "seven_d": "configs/seven_d.yaml",
    "held_out_gallery": "configs/held_out_gallery.yaml",
    "held_out_traffic": "configs/held_out_traffic.yaml",
}
HELD_OUT = {"held_out_gallery", "held_out_traffic"}
QUICK = ["edge", "moving_edge", "soft_shadow", "three_balls", "billiards", "street"]
SAMPLERS = {"sobol": [("sampler.type", "sobol")],
            "pixel_adaptive": [("sampler.type", "pixel_adaptive")],
            "kdpar": [("sampler.type", "kdpar")],
            "kdpar_paper": [("sampler.type", "kdpar"), ("sampler.preset", "paper")]}
CLASSES = ("edge", "next to edge", "dark", "flat")


def _config(name: str, size: int, extra: list, seed: int = 0):
    from kdpar.config import load_config

    return load_config(ROOT / CASES[name], [("image.width", size), ("image.height", size),
                                            ("executor.type", "serial"), *extra], seed=seed)


def reference(name: str, size: int) -> np.ndarray:
    """The exact image, or a REF_SPP Sobol render from the reference stream (cached)."""
    from kdpar.reference import exact_image_of, reference_config
    from kdpar.render import render

    f = REFS / f"{name}_{size}.npy"
    if f.exists():
        return np.load(f)
    c = _config(name, size, [])
    img = exact_image_of(c)
    if img is None:
        img = render(reference_config(c, REF_SPP, "sobol")).image
    REFS.mkdir(parents=True, exist_ok=True)
    np.save(f, img)
    return img


def pixel_classes(ref: np.ndarray) -> np.ndarray:
    """Per pixel: 0 edge (top 10 % relative luminance gradient of the reference), 1 next to
    an edge (its 3 x 3 neighbours), 2 dark (lowest 10 % luminance), 3 flat (the rest)."""
    from scipy.ndimage import maximum_filter

    lum = ref @ np.array([0.2126, 0.7152, 0.0722])
    gy, gx = np.gradient(lum)
    grad = np.hypot(gx, gy) / (np.abs(lum) + 1e-2)
    edge = grad >= np.quantile(grad, 0.9)
    cls = np.full(lum.shape, 3, np.int64)
    cls[lum <= np.quantile(lum, 0.1)] = 2
    cls[maximum_filter(edge, size=3) & ~edge] = 1
    cls[edge] = 0
    return cls


def job(args: tuple) -> tuple[float, list[float], float, int, float, float]:
    """(relMSE, per-class relMSE sums / pixel count, seconds, samples, MSE, FLIP) of one
    render."""
    name, size, spp, sets, seed = args
    logging.disable(logging.WARNING)
    from kdpar.metrics import RELMSE_EPS, flip, mse
    from kdpar.render import render

    ref = reference(name, size)
    c = _config(name, size, [("samples.spp", spp), *sets], seed)
    t0 = time.perf_counter()
    r = render(c)
    dt = time.perf_counter() - t0
    img = np.asarray(r.image, np.float64)
    per = np.mean((img - ref) ** 2 / (ref ** 2 + RELMSE_EPS), -1)
    cls = pixel_classes(ref)
    parts = [float(per[cls == k].sum() / per.size) for k in range(len(CLASSES))]
    return (float(per.mean()), parts, dt, int(r.stats["samples"]), mse(img, ref),
            flip(img, ref))


def ratio_cell(mine: np.ndarray, other: np.ndarray) -> str:
    r = mine / np.maximum(other, 1e-300)
    return f"{mine.mean() / other.mean():.2f} [{r.min():.2f}, {r.max():.2f}]"


# what `make bench` (no arguments) runs: the whole table of docs/quality.md (75 min here)
FULL = [
    ["--cases", "all", "--spps", "1,4,8,16,64", "--seeds", "16",
     "--title", "Every case at 64 x 64 px, spp 1-64, seeds 0..15"],
    ["--cases", "all", "--spps", "4,16", "--seeds", "8", "--size", "128", "--append",
     "--title", "Every case at 128 x 128 px, spp 4 and 16, seeds 0..7"],
    ["--cases", "three_balls", "--spps", "8", "--seeds", "8", "--size", "400", "--append",
     "--title", "A paper scene at full size: three_balls 400 x 400 px, 8 spp, seeds 0..7"],
]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:
        for run in FULL:
            one(run)
        return 0
    return one(argv)


def one(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="6 cases, 64 px, spp 4 and 16, 8 seeds")
    ap.add_argument("--cases", default="all", help="'all', 'quick' or names, comma-separated")
    ap.add_argument("--spps", default="1,4,16,64")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--samplers", default="sobol,pixel_adaptive,kdpar,kdpar_paper")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="an override for the kdpar samplers (repeatable)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "quality.md")
    ap.add_argument("--print", action="store_true", help="print only, leave docs/ alone")
    ap.add_argument("--append", action="store_true",
                    help="append this run's section to --out instead of replacing the file")
    ap.add_argument("--title", default=None, help="the section's heading")
    args = ap.parse_args(argv)
    import yaml

    if args.quick:
        args.cases, args.spps, args.seeds, args.size = "quick", "4,16", 8, 64
    names = QUICK if args.cases == "quick" else list(CASES) if args.cases == "all" \
        else args.cases.split(",")
    unknown = [n for n in names if n not in CASES]
    if unknown:
        ap.error(f"unknown cases {unknown}; known: {', '.join(CASES)}")
    spps = [int(s) for s in args.spps.split(",")]
    samplers = args.samplers.split(",")
    overrides = [(k, yaml.safe_load(v)) for k, v in (s.split("=", 1) for s in args.set)]
    seeds = list(range(args.seed0, args.seed0 + args.seeds))
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    with Pool(args.jobs) as pool:
        pool.starmap(reference, [(n, args.size) for n in names], chunksize=1)
        todo = [(n, args.size, spp, SAMPLERS[s] + (overrides if s.startswith("kdpar") else []),
                 k, s) for n in names for spp in spps for s in samplers for k in seeds]
        res = pool.map(job, [t[:5] for t in todo], chunksize=1)
    took = time.perf_counter() - t0
    got: dict = {}
    for t, r in zip(todo, res, strict=True):
        got.setdefault((t[0], t[2], t[5]), []).append(r)

    def col(n, spp, s, i, part=slice(None)):
        return np.array([r[i] for r in got[(n, spp, s)]])[part]

    # the ratios on the first and on the second half of the seeds (a result must hold on
    # both), each with its per-seed range
    half = len(seeds) // 2 if len(seeds) >= 16 else len(seeds)
    parts = [slice(0, half)] + ([slice(half, None)] if half < len(seeds) else [])
    tags = [f"s{seeds[p][0]}-{seeds[p][-1]}" for p in parts]
    others = [s for s in samplers if not s.startswith("kdpar")]
    mine = [s for s in samplers if s.startswith("kdpar")]
    pairs = [(m, o) for m in mine for o in others]
    head = ("| case | D | spp | " + " | ".join(f"{s} relMSE" for s in samplers) + " | "
            + " | ".join(f"{m} / {o} {t}" for m, o in pairs
                         for t in (tags if m == "kdpar" else tags[:1]))
            + (" | kdpar / sobol MSE, FLIP" if {"kdpar", "sobol"} <= set(samplers) else "")
            + " | us/sample " + " / ".join(samplers) + " |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    losing = []
    summary: dict = {}
    for n in names:
        d = len(_dims(n))
        tag = f"{n} (held out)" if n in HELD_OUT else n
        for spp in spps:
            cells = [f"{col(n, spp, s, 0).mean():.3g}" for s in samplers]
            ratios = []
            for m, o in pairs:
                for p, t in zip(parts if m == "kdpar" else parts[:1], tags, strict=False):
                    km, om = col(n, spp, m, 0, p), col(n, spp, o, 0, p)
                    ratios.append(ratio_cell(km, om))
                    summary.setdefault((m, o, t), []).append(km.mean() / om.mean())
                km, om = col(n, spp, m, 0), col(n, spp, o, 0)
                if m == "kdpar" and o == "pixel_adaptive" and km.mean() > 1.05 * om.mean():
                    losing.append((n, spp))
            if {"kdpar", "sobol"} <= set(samplers):
                ratios.append(
                    f"{col(n, spp, 'kdpar', 4).mean() / col(n, spp, 'sobol', 4).mean():.2f}, "
                    f"{col(n, spp, 'kdpar', 5).mean() / col(n, spp, 'sobol', 5).mean():.2f}")
            us = [np.median([r[2] / r[3] for r in got[(n, spp, s)]]) * 1e6 for s in samplers]
            lines.append(f"| {tag} | {d} | {spp} | " + " | ".join(cells) + " | "
                         + " | ".join(ratios) + " | " + " / ".join(f"{u:.1f}" for u in us)
                         + " |")
            print(lines[-1], flush=True)
    geo = ["", "Geometric mean of the relMSE ratios over all rows (the worst row in "
           "brackets): " + "; ".join(f"{m} / {o} ({t}) {np.exp(np.mean(np.log(v))):.2f} "
                                     f"[{max(v):.2f}]" for (m, o, t), v in summary.items())
           + "."]
    print(geo[-1])
    brk = []
    if losing and "pixel_adaptive" in samplers and "kdpar" in samplers:
        brk = ["", "### Where kdpar's extra error sits (rows kdpar loses to pixel_adaptive by "
               "more than 5 %)", "",
               "Each pixel's relMSE summed over a class of the reference's pixels, as a share "
               "of the image's mean relMSE (all seeds): *edge* (top 10 % relative luminance "
               "gradient), *next to edge* (their 3 x 3 neighbours), *dark* (lowest 10 % "
               "luminance) and *flat* (the rest); kdpar / pixel_adaptive per class.", "",
               "| case | spp | " + " | ".join(CLASSES) + " |",
               "|---|---|" + "---|" * len(CLASSES)]
        for n, spp in losing:
            k = np.mean([r[1] for r in got[(n, spp, "kdpar")]], 0)
            p = np.mean([r[1] for r in got[(n, spp, "pixel_adaptive")]], 0)
            brk.append(f"| {n} | {spp} | " + " | ".join(
                f"{k[c]:.3g} / {p[c]:.3g} = {k[c] / max(p[c], 1e-300):.2f}"
                for c in range(len(CLASSES))) + " |")
    load1 = os.getloadavg()
    cmd = "benchmarks/quality.py " + " ".join(argv)
    title = args.title or f"{args.size} x {args.size} px, spp {args.spps}, seeds " \
        f"{seeds[0]}..{seeds[-1]}"
    doc = [
        f"## {title}",
        "",
        f"Written by `.venv/bin/python {cmd.strip()}` on {datetime.date.today()} "
        f"({os.cpu_count()} cores, {args.jobs} renders at a time; load average "
        f"{load0[0]:.2f} before and {load1[0]:.2f} after; {took / 60:.1f} min). "
        f"{args.size} x {args.size} px, seeds {seeds[0]}..{seeds[-1]}; relMSE against the "
        f"exact image (closed-form integrands) or a {REF_SPP}-spp Sobol reference from the "
        "reference stream (tracer scenes). A ratio cell is the ratio of the mean relMSEs "
        "over the seeds its column names (s0-7: seeds 0..7), with the per-seed range "
        "[min, max]; below 1 kdpar wins. *MSE, FLIP*: the ratios of kdpar's mean MSE and "
        "mean LDR-FLIP to Sobol's (all seeds). *D* is the scene's "
        "dimension count; *held out* scenes were added after the defaults were frozen and "
        "never tuned on. us/sample: median wall time per sample of one serial render under "
        "this run's load (indicative only; compile time of the first render included).",
        "",
        *lines, *geo, *brk, ""]
    if overrides:
        doc.insert(3, f"kdpar overrides: {overrides}.")
    if not args.print:
        text = "\n".join(doc)
        if args.append and args.out.exists():
            text = args.out.read_text(encoding="utf-8").rstrip("\n") + "\n\n" + text
        else:       # a new table; the hand-written summary above it (if any) stays
            head = "# Image quality at equal samples\n\n"
            if args.out.exists():
                old = args.out.read_text(encoding="utf-8")
                runs = [i for i in range(len(old)) if old.startswith("\n## ", i)
                        and not old.startswith("\n## Summary", i)]
                head = old[:runs[0] + 1] if runs else head
            text = head + text
        args.out.write_text(text, encoding="utf-8")
        print(f"-> {args.out}")
    return 0


def _dims(name: str) -> tuple[str, ...]:
    from kdpar.worker import build_oracle

    return tuple(build_oracle(_config(name, 8, [])).dimensions)


if __name__ == "__main__":
    sys.exit(main())
