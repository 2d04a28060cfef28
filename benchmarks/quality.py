"""kdpar's image quality against random and Sobol sampling at equal spp, with ablations.

* closed-form integrands (``oracle: function``) at 64 x 64: relMSE against the exact image,
  averaged over ``--seeds`` seeds, for spp 1, 2, 4, 8, 16; ablations of kdpar at 4 and 16 spp;
  the cost of noise removal on the thin bright ``spike``;
* the paper scenes (analytic tracer) at a reduced size: relMSE against a Sobol reference at
  ``--ref-mult`` x the scene's spp drawn from the reference stream.

Writes the tables between the ``results`` markers of ``docs/sampler.md``.

    .venv/bin/python benchmarks/quality.py [--seeds 2] [--no-scenes] [--scene-size 96]
    .venv/bin/python benchmarks/quality.py --integrands edge --spps 1,4 \
        [--set sampler.extent_cap=2]        # a few rows, printed only (docs untouched)
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

import numpy as np

from kdpar.config import load_config
from kdpar.metrics import relmse
from kdpar.reference import reference_config
from kdpar.render import render

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "sampler.md"
INTEGRANDS = ["edge", "moving_edge", "defocused_edge", "soft_shadow", "disc", "spike"]
SPPS = [1, 2, 4, 8, 16]
ABLATIONS = {
    "no border extension": [("sampler.border_extension", False)],
    "isotropic": [("sampler.anisotropic", False)],
    "no noise removal": [("sampler.noise_removal", False)],
    "no alpha_f blend": [("sampler.alpha_blend", False)],
    "B = 1": [("sampler.batch_size", 1)],
}
SCENES = {"three_balls": 8, "billiards": 4, "street": 16, "dragon_dof": 4}
SCENE_ABLATIONS = {
    "kdpar no F": [("sampler.f_dep", False), ("sampler.f_mot", False)],
    "kdpar sheared": [("sampler.sheared", True)],
}


def run(path: Path, sets: list, seed: int) -> tuple[float, dict]:
    c = load_config(path, sets, seed=seed)
    r = render(c)
    return r.stats["metrics"]["relmse"], r.stats


def functions(seeds: int, integrands: list[str] = INTEGRANDS, spps: list[int] = SPPS,
              kdpar_sets: list | None = None) -> tuple[list[str], dict]:
    lines = ["### Closed-form integrands (64 x 64, relMSE x 1e3 against the exact image, "
             f"mean of {seeds} seeds; ratio = kdpar / Sobol)", "",
             "| integrand | spp | random | sobol | kdpar | kdpar/sobol |",
             "|---|---|---|---|---|---|"]
    summary = {}
    for name in integrands:
        path = ROOT / "configs" / "functions" / f"{name}.yaml"
        for spp in spps:
            vals = {}
            for s in ("random", "sobol", "kdpar"):
                extra = list(kdpar_sets or []) if s == "kdpar" else []
                vals[s] = float(np.mean([run(path, [("sampler.type", s),
                                                    ("samples.spp", spp), *extra], k)[0]
                                         for k in range(seeds)]))
            ratio = vals["kdpar"] / vals["sobol"]
            summary[(name, spp)] = ratio
            lines.append(f"| {name} | {spp} | {vals['random'] * 1e3:.3f} | "
                         f"{vals['sobol'] * 1e3:.3f} | {vals['kdpar'] * 1e3:.3f} | "
                         f"{ratio:.2f} |")
            print(lines[-1], flush=True)
    return lines, summary


def ablations(seeds: int) -> list[str]:
    names = ["edge", "moving_edge", "defocused_edge", "soft_shadow"]
    lines = ["", "### Ablations (relMSE of the variant / relMSE of default kdpar; "
             f"mean of {seeds} seeds)", "",
             "| variant | spp | " + " | ".join(names) + " |",
             "|---|---|" + "---|" * len(names)]
    for spp in (4, 16):
        base = {}
        for n in names:
            path = ROOT / "configs" / "functions" / f"{n}.yaml"
            base[n] = np.mean([run(path, [("sampler.type", "kdpar"), ("samples.spp", spp)],
                                   k)[0] for k in range(seeds)])
        for label, sets in ABLATIONS.items():
            cells = []
            for n in names:
                path = ROOT / "configs" / "functions" / f"{n}.yaml"
                v = np.mean([run(path, [("sampler.type", "kdpar"), ("samples.spp", spp),
                                        *sets], k)[0] for k in range(seeds)])
                cells.append(f"{v / base[n]:.2f}")
            lines.append(f"| {label} | {spp} | " + " | ".join(cells) + " |")
            print(lines[-1], flush=True)
    return lines


def spike_cost(seeds: int) -> list[str]:
    path = ROOT / "configs" / "functions" / "spike.yaml"
    rows = []
    for nr in (True, False):
        rel, rem = [], []
        for k in range(seeds):
            v, st = run(path, [("sampler.type", "kdpar"), ("samples.spp", 8),
                               ("sampler.noise_removal", nr)], k)
            rel.append(v)
            rem.append(st["sampler_stats"]["outliers_removed"])
        rows.append((nr, float(np.mean(rel)), float(np.mean(rem))))
    (_, on, rem_on), (_, off, _) = rows
    return ["", "### Cost of noise removal on a legitimate thin bright feature", "",
            f"`spike` (a line 0.25 px wide, 21 x its background), 64 x 64, 8 spp: relMSE "
            f"{on * 1e3:.3f}e-3 with noise removal ({rem_on:.1f} samples removed per "
            f"render), {off * 1e3:.3f}e-3 without (ratio {on / off:.2f})."]


def scenes(size: int, ref_mult: int) -> list[str]:
    lines = ["", f"### Paper scenes at {size} x {size} (relMSE x 1e3 against a Sobol "
             f"reference at {ref_mult} x the scene's spp, reference stream)", "",
             "| scene | dims | spp | random | sobol | kdpar | kdpar/sobol | "
             + " | ".join(SCENE_ABLATIONS) + " | kdpar s | N_Delta | N_I/N_T |",
             "|---|---|---|---|---|---|---|" + "---|" * len(SCENE_ABLATIONS) + "---|---|---|"]
    for scene, spp in SCENES.items():
        path = ROOT / "configs" / f"{scene}.yaml"
        if not path.exists():
            continue
        size_sets = [("image.width", size), ("image.height", size), ("samples.spp", spp)]
        base = load_config(path, size_sets)
        t0 = time.perf_counter()
        ref = render(reference_config(base, spp * ref_mult, "sobol")).image
        print(f"{scene}: reference in {time.perf_counter() - t0:.1f} s", flush=True)
        vals = {}
        for s in ("random", "sobol", "kdpar"):
            r = render(load_config(path, size_sets + [("sampler.type", s)]))
            vals[s] = relmse(r.image, ref)
            if s == "kdpar":
                st = r.stats
        abl = []
        for sets in SCENE_ABLATIONS.values():
            r = render(load_config(path, size_sets + [("sampler.type", "kdpar"), *sets]))
            abl.append(f"{relmse(r.image, ref) * 1e3:.3f}")
        ss = st["sampler_stats"]
        lines.append(f"| {scene} | {'/'.join(st['dimensions'])} | {spp} | "
                     f"{vals['random'] * 1e3:.3f} | {vals['sobol'] * 1e3:.3f} | "
                     f"{vals['kdpar'] * 1e3:.3f} | {vals['kdpar'] / vals['sobol']:.2f} | "
                     + " | ".join(abl) + f" | {st['wall_s']:.1f} | {ss['N_Delta']} | "
                     f"{ss['N_I_over_N_T']:.3f} |")
        print(lines[-1], flush=True)
    return lines


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--no-scenes", action="store_true")
    ap.add_argument("--no-functions", action="store_true")
    ap.add_argument("--scene-size", type=int, default=96)
    ap.add_argument("--ref-mult", type=int, default=32)
    ap.add_argument("--integrands", help="comma-separated subset of the closed-form "
                    "integrands: only their main table rows, printed, docs not written")
    ap.add_argument("--spps", help="comma-separated spp (with --integrands)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override for kdpar only (with --integrands), e.g. "
                    "sampler.extent_cap=2")
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    t0 = time.perf_counter()
    lines: list[str] = []
    if args.integrands:
        import yaml

        sets = [(k, yaml.safe_load(v)) for k, v in (a.split("=", 1) for a in args.set)]
        spps = [int(v) for v in args.spps.split(",")] if args.spps else SPPS
        functions(args.seeds, args.integrands.split(","), spps, sets)
        print(f"({time.perf_counter() - t0:.0f} s)")
        return
    if not args.no_functions:
        f_lines, _ = functions(args.seeds)
        lines += f_lines + ablations(args.seeds) + spike_cost(args.seeds)
    if not args.no_scenes:
        lines += scenes(args.scene_size, args.ref_mult)
    cmd = "`.venv/bin/python benchmarks/quality.py " + " ".join(
        f"--{k.replace('_', '-')} {v}" if not isinstance(v, bool) else f"--{k}"
        for k, v in vars(args).items() if v not in (False, None)) + "`"
    lines += ["", f"Command: {cmd} ({time.perf_counter() - t0:.0f} s on this machine)."]
    text = DOC.read_text() if DOC.exists() else "<!-- results -->\n<!-- /results -->\n"
    head, _, rest = text.partition("<!-- results -->")
    _, _, tail = rest.partition("<!-- /results -->")
    DOC.write_text(head + "<!-- results -->\n" + "\n".join(lines) + "\n<!-- /results -->"
                   + tail)


if __name__ == "__main__":
    main()
