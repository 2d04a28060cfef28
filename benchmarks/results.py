"""Reproduce the paper's comparisons (issue 11) and write docs/RESULTS.md.

* Fig. 6: dragon_dof at 300 x 300 (4 spp) and 512 x 512 (16 spp, 4 M samples): whole-process
  wall time and whole-tree peak RSS of kdpar (process pool of 2 workers) against mdas (one
  process), runs paired A B A B ... (the ratio taken pair by pair, median reported), and
  relMSE over seeds;
* Fig. 8: three_balls (8 spp), billiards (4), street (16) at 64 x 64: relMSE of random,
  sobol, mitchell, mdas, pixel_adaptive and kdpar at the paper's spp, and the spp each needs
  to reach kdpar's error (log-log along its curve up to 16 x);
* Fig. 9: dragon_dof at 128 x 128, 4 spp: omega against whole-tree peak RSS and the number of
  subspaces; rho against rejected darts and relMSE;
* equal time: the Fig. 8 scenes with ``oracle.cost_us: 20`` on 2 workers, kdpar against
  sobol at equal wall time; ``equal_time_tracer``: the same with the tracer alone, at
  256 x 256.

Quality renders go through :func:`kdpar.sweep.run_sweep` (references rendered once from the
reference stream and cached by scene key; finished runs reused when rerun), timing renders
through ``kdpar render`` subprocesses. Everything lands in ``out/bench/`` and the tables and
plots in docs/RESULTS.md and docs/images/results/.

    .venv/bin/python benchmarks/results.py [--quick]
        [--only fig6,fig8,fig9,equal_time,equal_time_tracer] [--seeds 8] [--out out/bench]
        [--doc docs/RESULTS.md]

``--quick`` checks the whole pipeline in minutes at toy sizes and 2 seeds: its numbers are not
results.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kdpar.sweep import run_sweep  # noqa: E402
from kdpar.sweep_report import interpolate, plot_curves, points  # noqa: E402

DOC = ROOT / "docs" / "RESULTS.md"
IMAGES = ROOT / "docs" / "images" / "results"
KDPAR = [str(ROOT / ".venv" / "bin" / "kdpar")]
POOL = [("executor.type", "process"), ("executor.workers", 2)]
SCENES8 = {"three_balls": 8, "billiards": 4, "street": 16}
FIG9_MC = 16384
MOTION_DEFOCUS = {"three_balls", "billiards", "street"}  # every Fig. 8 scene has one


def config(name: str) -> Path:
    p = ROOT / "configs" / f"{name}.yaml"
    return p if p.exists() else ROOT / "configs" / "functions" / f"{name}.yaml"


def load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def sets_args(sets: list[tuple[str, object]]) -> list[str]:
    return [a for k, v in sets for a in ("--set", f"{k}={v}")]


def render_process(name: str, sets: list[tuple[str, object]]) -> tuple[float, dict]:
    """One ``kdpar render`` subprocess: its whole-process wall seconds and its stats."""
    with tempfile.TemporaryDirectory(prefix="kdpar-bench-") as tmp:
        cmd = [*KDPAR, "render", str(config(name)), *sets_args(sets), "-o", tmp, "--force",
               "--quiet"]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True)
        wall = time.perf_counter() - t0
        stats = json.loads((Path(tmp) / "stats.json").read_text())
    return wall, stats


def paired(name: str, sets_a: list, sets_b: list, runs: int) -> dict:
    """A B A B ...: each side's wall and peak RSS, and the A/B ratios taken pair by pair."""
    out: dict[str, list] = {"wall_a": [], "wall_b": [], "rss_a": [], "rss_b": [],
                            "stats_a": [], "stats_b": []}
    for _ in range(runs):
        for side, sets in (("a", sets_a), ("b", sets_b)):
            wall, stats = render_process(name, sets)
            out[f"wall_{side}"].append(wall)
            out[f"rss_{side}"].append(stats["peak_rss_mb"])
            out[f"stats_{side}"].append(stats)
    out["time_ratio"] = [a / b for a, b in zip(out["wall_a"], out["wall_b"], strict=True)]
    out["rss_ratio"] = [a / b for a, b in zip(out["rss_a"], out["rss_b"], strict=True)]
    return out


def sweep(tag: str, name: str, vary: list[str], seeds: int, sets: list, args,
          images: tuple[str, ...] = ()) -> list:
    """A quality sweep into out/bench/TAG (``images``: its plots copied to the docs);
    returns its run results."""
    res = run_sweep(config(name), vary, args.out / tag, seeds=seeds, sets=sets,
                    reference_spp=args.reference_spp, cache=args.out / "references",
                    command=f"benchmarks/results.py ({tag})")
    if res.failures:
        raise SystemExit(f"{tag}: {len(res.failures)} runs failed: {res.failures[0].message}")
    for png in images:
        if (args.out / tag / png).is_file():
            IMAGES.mkdir(parents=True, exist_ok=True)
            shutil.copy(args.out / tag / png, IMAGES / f"{tag}_{png}")
    return res.results


def stat(values: list[float]) -> str:
    v = np.asarray(values, float)
    return f"{np.mean(v):.4g} [{v.min():.4g}-{v.max():.4g}]"


def med(values: list[float]) -> str:
    v = np.asarray(values, float)
    return f"{np.median(v):.3g} [{v.min():.3g}-{v.max():.3g}]"


def by(results: list, **match) -> list:
    return [r for r in results if all(r.run.values.get(k) == str(v) for k, v in match.items())]


# -- Fig. 6 -------------------------------------------------------------------------------

def fig6(args) -> list[str]:
    rows = [("dragon_dof", 96, 4)] if args.quick else [("dragon_dof", 300, 4),
                                                        ("dragon_dof", 512, 16)]
    runs = 1 if args.quick else 3
    lines = ["## Fig. 6: time and memory, kdpar (2 workers) vs mdas (one process)", "",
             f"Wall time of the whole `kdpar render` process and peak RSS of its process tree "
             f"(stats.json `peak_rss_mb`), {runs} runs of each side paired A B A B ...; a "
             "ratio is kdpar / mdas taken pair by pair, median [min-max]. relMSE: mean over "
             f"seeds 0-{args.seeds - 1} [min-max of the per-seed kdpar / mdas ratio]. "
             "Targets: time <= 1/3, memory <= 1/3, relMSE <= 1.0x (the paper: 6.0x faster, "
             "3.1x less memory).", "",
             "| scene | size | spp | N_T | kdpar wall s | mdas wall s | time ratio | "
             "kdpar peak MB | mdas peak MB | memory ratio | relMSE ratio | mdas B/sample | "
             "kdpar B/sample | mdas refine us/sample | kdpar refine us/sample (1 worker) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, size, spp in rows:
        base = [("image.width", size), ("image.height", size), ("samples.spp", spp)]
        kd = [*base, ("sampler.type", "kdpar"), *POOL]
        md = [*base, ("sampler.type", "mdas"), ("executor.type", "serial")]
        p = paired(name, kd, md, runs)
        q = sweep(f"fig6_{name}_{size}", name, ["sampler.type=kdpar,mdas",
                                               f"samples.spp={spp}"], args.seeds,
                  [("image.width", size), ("image.height", size),
                   ("executor.type", "serial")], args)
        kd_err = {r.run.seed: r.metrics["relmse"] for r in by(q, **{"sampler.type": "kdpar"})}
        md_err = {r.run.seed: r.metrics["relmse"] for r in by(q, **{"sampler.type": "mdas"})}
        per_seed = [kd_err[s] / md_err[s] for s in sorted(kd_err)]
        ratio = np.mean(list(kd_err.values())) / np.mean(list(md_err.values()))
        # per-sample refine times from the sweep's renders (in one warm process: the
        # subprocesses' stats include numba's cache load)
        ms = json.loads((by(q, **{"sampler.type": "mdas"})[0].folder / "stats.json")
                        .read_text())["sampler_stats"]
        kd_serial = json.loads((by(q, **{"sampler.type": "kdpar"})[0].folder / "stats.json")
                               .read_text())["sampler_stats"]
        n_t = size * size * spp
        kd_refine = 1e6 * kd_serial["stages_s"]["refine"] / max(1, n_t - kd_serial["N_I"])
        md_refine = 1e6 * ms["refine_s"] / max(1, n_t - ms["initial_samples"])
        lines.append(
            f"| {name} | {size} | {spp} | {n_t} | {med(p['wall_a'])} | {med(p['wall_b'])} | "
            f"{med(p['time_ratio'])} | {med(p['rss_a'])} | {med(p['rss_b'])} | "
            f"{med(p['rss_ratio'])} | {ratio:.3f} [{min(per_seed):.3f}-{max(per_seed):.3f}] | "
            f"{ms['bytes_per_sample']:.0f} ({ms['tree_bytes_per_sample']:.0f} tree) | "
            f"{kd_serial['tree_bytes_per_sample']:.0f} tree, "
            f"{kd_serial['tree_bytes_max'] / 2**20:.0f} MiB the largest | "
            f"{md_refine:.1f} ({ms['refine_us_per_sample']:.1f} "
            f"without the oracle) | {kd_refine:.1f} |")
        print(lines[-1], flush=True)
    lines += ["", "Refine time per sample includes the oracle (mdas without it in brackets), "
              "from the serial renders of the relMSE sweep (one warm process); kdpar's is "
              "`stages_s.refine` over N_T - N_I. Bytes per sample: mdas's tree and "
              "reconstruction arrays (its tree alone in brackets) over N_T; kdpar's sub "
              "kd-trees' arrays over N_T as if all were held at once (stats.json "
              "`tree_bytes_per_sample`; a worker holds one subspace at a time, the largest "
              "`tree_bytes_max`).", ""]
    return lines


# -- Fig. 8 -------------------------------------------------------------------------------

FIG8_SAMPLERS = ["random", "sobol", "mitchell", "mdas", "pixel_adaptive"]


def spp_to_match(curve: list[tuple[int, float]], target: float) -> str:
    """The spp at which a baseline's mean error reaches ``target`` (log-log along it)."""
    curve = sorted(curve)
    if curve[0][1] <= target:
        return f"<= {curve[0][0]} (already lower)"
    for (s0, e0), (s1, e1) in zip(curve, curve[1:], strict=False):
        if e1 <= target:
            t = (math.log(target) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return f"{math.exp(math.log(s0) + t * (math.log(s1) - math.log(s0))):.0f}"
    return f"> {curve[-1][0]}"


def fig8(args) -> list[str]:
    size = 32 if args.quick else 64
    mults = [1, 2] if args.quick else [1, 2, 4, 8, 16]
    lines = ["## Fig. 8: relMSE at the paper's spp, and the spp to reach kdpar's error", "",
             f"{size} x {size}; relMSE mean [min-max] over seeds 0-{args.seeds - 1}; references "
             f"{args.reference_spp} spp Sobol from the reference stream. 'x kdpar' is the "
             "sampler's mean / kdpar's mean. 'spp to match' follows the sampler's mean error "
             f"log-log over {', '.join(f'{m}x' for m in mults)} the paper's spp.", ""]
    targets, lines_img = [], []
    for scene, spp in SCENES8.items():
        ladder = ",".join(str(spp * m) for m in mults)
        base = [("image.width", size), ("image.height", size), ("executor.type", "serial")]
        res = sweep(f"fig8_{scene}", scene, [f"sampler.type={','.join(FIG8_SAMPLERS)}",
                                             f"samples.spp={ladder}"], args.seeds, base, args,
                    images=("error_vs_spp.png",))
        res += sweep(f"fig8_{scene}_kdpar", scene, ["sampler.type=kdpar",
                                                    f"samples.spp={spp}"],
                     args.seeds, base, args)
        lines_img.append(f"![{scene}](images/results/fig8_{scene}_error_vs_spp.png)")
        kd = [r.metrics["relmse"] for r in res if r.run.config.sampler.type == "kdpar"]
        kd_mean = float(np.mean(kd))
        lines += [f"**{scene}** ({spp} spp)", "", "| sampler | relMSE | x kdpar | spp to match "
                  "kdpar |", "|---|---|---|---|", f"| kdpar | {stat(kd)} | 1 | - |"]
        means = {}
        for s in FIG8_SAMPLERS:
            mine = [r for r in res if r.run.config.sampler.type == s]
            at = [r.metrics["relmse"] for r in mine if r.run.spp == spp]
            curve = [(n, float(np.mean([r.metrics["relmse"] for r in mine if r.run.spp == n])))
                     for n in sorted({r.run.spp for r in mine})]
            means[s] = float(np.mean(at))
            lines.append(f"| {s} | {stat(at)} | {means[s] / kd_mean:.2f} | "
                         f"{spp_to_match(curve, kd_mean)} |")
        lines.append("")
        targets.append((scene, spp, kd_mean, means))
        print(f"fig8 {scene}: kdpar {kd_mean:.4g} " +
              " ".join(f"{s}={v:.4g}" for s, v in means.items()), flush=True)
    lines += ["Targets (issue 12's table, reported here; issue 11: kdpar <= 0.5x mitchell):", "",
              "| scene | kdpar / sobol (<= 1.0; <= 0.5 with motion, defocus or soft shadows) "
              "| kdpar / pixel_adaptive (<= 0.7 there) | kdpar / mitchell (<= 0.5) |",
              "|---|---|---|---|"]
    for scene, _, kd_mean, means in targets:
        lim = 0.5 if scene in MOTION_DEFOCUS else 1.0
        cells = [(kd_mean / means["sobol"], lim), (kd_mean / means["pixel_adaptive"], 0.7),
                 (kd_mean / means["mitchell"], 0.5)]
        lines.append(f"| {scene} | " + " | ".join(
            f"{v:.2f} ({'reached' if v <= t else 'not reached'})" for v, t in cells) + " |")
    return lines + ["", *lines_img, ""]


# -- Fig. 9 -------------------------------------------------------------------------------

def fig9(args) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    size = 64 if args.quick else 128
    # the paper's algorithm (Fig. 9 measures its eq. 1 and its Poisson darts: the default
    # preset's Sobol darts reject nothing), with M_c lowered so that eq. 1 asks for several
    # subspaces at this size, as the paper's renders did against its M_c
    base = [("image.width", size), ("image.height", size), ("samples.spp", 4),
            ("sampler.preset", "paper"), ("sampler.M_c", FIG9_MC)]
    omegas = [0.25, 1.0] if args.quick else [0.1, 0.25, 0.5, 0.75, 1.0]
    rhos = [0.5, 0.75] if args.quick else [0.5, 0.55, 0.6, 0.65, 0.7, 0.75]
    runs = 1 if args.quick else 3
    lines = ["## Fig. 9: omega and rho (dragon_dof)", "",
             f"dragon_dof at {size} x {size}, 4 spp, kdpar `preset: paper` with `M_c` "
             f"{FIG9_MC} (eq. 1's capacity lowered so that it asks for several subspaces "
             f"at this size). omega: kdpar on 2 workers, whole-tree "
             f"peak RSS median [min-max] of {runs} `kdpar render` processes, and N_Delta. rho: "
             f"rejected darts (stats `rejected_candidates`, mean over seeds) and relMSE mean "
             f"[min-max] over seeds 0-{args.seeds - 1}.", "",
             "| omega | N_Delta | peak RSS MB | N_I / N_T |", "|---|---|---|---|"]
    om = []
    for w in omegas:
        rss, stats = [], None
        for _ in range(runs):
            _, stats = render_process("dragon_dof", [*base, ("sampler.type", "kdpar"),
                                                     ("sampler.omega", w), *POOL])
            rss.append(stats["peak_rss_mb"])
        s = stats["sampler_stats"]
        om.append((w, s["N_Delta"], float(np.median(rss))))
        lines.append(f"| {w} | {s['N_Delta']} | {med(rss)} | {s['N_I_over_N_T']:.4f} |")
        print(lines[-1], flush=True)
    res = sweep("fig9_rho", "dragon_dof", ["sampler.type=kdpar",
                                           f"sampler.rho={','.join(map(str, rhos))}"],
                args.seeds, [*base, ("executor.type", "serial")], args)
    lines += ["", "| rho | rejected darts | relMSE |", "|---|---|---|"]
    rh = []
    for r in rhos:
        mine = by(res, **{"sampler.rho": r})
        rej = [json.loads((x.folder / "stats.json").read_text())["sampler_stats"]
               ["rejected_candidates"] for x in mine]
        err = [x.metrics["relmse"] for x in mine]
        rh.append((r, float(np.mean(rej)), float(np.mean(err))))
        lines.append(f"| {r} | {np.mean(rej):.0f} | {stat(err)} |")
    IMAGES.mkdir(parents=True, exist_ok=True)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6), dpi=110)
    a1.plot([o[0] for o in om], [o[2] for o in om], "o-", label="peak RSS (MB)")
    a1.set_xlabel("omega")
    a1.set_ylabel("peak RSS of the process tree (MB)")
    b1 = a1.twinx()
    b1.plot([o[0] for o in om], [o[1] for o in om], "s--", color="C1", label="N_Delta")
    b1.set_ylabel("subspaces N_Delta")
    a2.plot([x[0] for x in rh], [x[1] for x in rh], "o-", label="rejected darts")
    a2.set_xlabel("rho")
    a2.set_ylabel("rejected darts")
    b2 = a2.twinx()
    b2.plot([x[0] for x in rh], [x[2] for x in rh], "s--", color="C1")
    b2.set_ylabel("relMSE")
    fig.tight_layout()
    fig.savefig(IMAGES / "fig9.png")
    plt.close(fig)
    return lines + ["", "![Fig. 9](images/results/fig9.png)", ""]


# -- equal time ---------------------------------------------------------------------------

def equal_time(args) -> list[str]:
    """The trade issue's row: every sample costs 20 us on top of the tracer (128 x 128)."""
    return equal_time_at(args, 20, 32 if args.quick else 128, "Target <= 0.5.")


# kdpar with the former default's counts (in proportion to the half-buffer error), beside
# the default's power-of-two counts (docs/power_of_two.md)
ANY = ("kdpar counts=any", ["sampler.type=kdpar", "sampler.counts=any"])


def equal_time_tracer(args) -> list[str]:
    """Issue 13's row: the embedded tracer alone (256 x 256, where start-up is a smaller
    part of each render than at 128), with kdpar's power-of-two counts beside it."""
    # Sobol's ladder goes on to 128 spp: with the tracer alone kdpar's renders take longer
    # than Sobol's at 32 spp, and a comparison needs Sobol's curve at those times too
    return equal_time_at(args, 0, 32 if args.quick else 256, "Target <= 1.0 (issue 13).",
                         [ANY], sobol_more=[] if args.quick else [64, 128])


def equal_time_paper(args) -> list[str]:
    """Issue 13's row again at two paper scenes' own resolutions (three_balls 400 x 400,
    dragon_dof 300 x 300; billiards and street are 1024 x 1024, past this run's budget):
    there a render's fixed start-up is a smaller part of it than at 256 x 256."""
    if args.quick:
        return []
    return equal_time_at(args, 0, None, "Target <= 1.0 (issue 13).",
                         sizes={"three_balls": 400, "dragon_dof": 300},
                         # to 128 / 64 spp: the curves met at about kdpar's 32 spp
                         # (4.5 s on three_balls) in the run that stopped at 64 / 32
                         ladders=([4, 8, 16, 32, 64, 128], [2, 4, 8, 16, 32, 64]),
                         tag="equal_time_paper")


def _at_time(curve: list, t: float) -> tuple[float | None, str]:
    """A line's relMSE at wall time ``t`` read off its own curve (``<=`` its best when all
    of it finished sooner; None when its fastest render took longer)."""
    at = interpolate(curve, t)
    if at is None and curve and t > max(q.wall_mean for q in curve):
        return min(q.err_mean for q in curve), "<= "
    return at, ""


def equal_time_at(args, cost_us: float, size: int | None, target: str,
                  extra: list[tuple[str, list[str]]] = (),
                  sobol_more: list[int] = (), sizes: dict[str, int] | None = None,
                  ladders: tuple[list[int], list[int]] | None = None,
                  tag: str | None = None) -> list[str]:
    """kdpar's relMSE at Sobol's wall times on SCENES8 at ``size`` (or on the scenes of
    ``sizes``, each at its own size), with ``ladders`` = (Sobol's spp, kdpar's) if given."""
    ladder = [2, 4] if args.quick else [2, 4, 8, 16, 32]
    kd_ladder = [1, *ladder]  # kdpar costs more per sample: its curve starts lower
    if ladders is not None:
        ladder, kd_ladder = ladders
    sizes = sizes or {scene: size for scene in SCENES8}
    lines_img: list[str] = []
    tag = tag or ("equal_time" if cost_us == 20 else f"equal_time_cost{cost_us:g}")
    cost = (f"each sample costing {cost_us:g} us of CPU on top of the tracer" if cost_us
            else "the embedded tracer alone (no added cost)")
    kd_lines = [("kdpar", ["sampler.type=kdpar"]), *extra]
    head = "".join(f" {name} relMSE at that time | ratio |" for name, _ in kd_lines)
    one = set(sizes.values())
    at = f"{min(one)} x {min(one)}" if len(one) == 1 else \
        ", ".join(f"{name} {px} x {px}" for name, px in sizes.items())
    lines = [f"## Equal time: kdpar vs sobol with `oracle.cost_us: {cost_us:g}` (2 workers, "
             f"{at})", "",
             f"{at}, seeds 0-{args.seeds - 1}; every render on a process pool of 2 "
             f"workers, {cost}; wall time is "
             "the render's own (stats.json `wall_s`, pool start-up included). At each Sobol "
             "point (its mean wall time over seeds), kdpar's relMSE is read off its own "
             "curve (log-log along its Pareto front of mean wall time vs mean relMSE); the "
             f"ratio is kdpar / sobol there. {target}", "",
             f"| scene | sobol spp | wall s | sobol relMSE |{head}",
             "|---|---|---|---|" + "---|---|" * len(kd_lines)]
    for scene, px in sizes.items():
        common = [("image.width", px), ("image.height", px), *POOL]
        res = sweep(f"{tag}_{scene}", scene, [
            "sampler.type=sobol", f"samples.spp={','.join(map(str, [*ladder, *sobol_more]))}",
            f"oracle.cost_us={cost_us:g}"], args.seeds, common, args)
        pts = points(res, "relmse")
        curves = {}
        for k, (name, vary) in enumerate(kd_lines):
            got = sweep(f"{tag}_{scene}_kdpar" + (f"_{k}" if k else ""), scene, [
                *vary, f"samples.spp={','.join(map(str, kd_ladder))}",
                f"oracle.cost_us={cost_us:g}"], args.seeds, common, args)
            # one value per axis is no line of its own in a sweep: named here
            curves[name] = [dataclasses.replace(q, line=name) for q in points(got, "relmse")]
            pts += curves[name]
        for p in (p for p in pts if p.line == "sobol"):
            row = f"| {scene} | {p.spp} | {p.wall_mean:.3g} | {p.err_mean:.4g} |"
            for name in curves:
                at, bound = _at_time(curves[name], p.wall_mean)
                row += (" - | fastest render took longer |" if at is None else
                        f" {bound}{at:.4g} | {bound}{at / p.err_mean:.2f} |")
            lines.append(row)
        IMAGES.mkdir(parents=True, exist_ok=True)
        plot_curves(pts, "relmse", "wall", IMAGES / f"{tag}_{scene}.png")
        lines_img.append(f"![{scene}](images/results/{tag}_{scene}.png)")
        print(f"{tag} {scene} done", flush=True)
    return lines + ["", *lines_img, ""]


SECTIONS = {"fig6": fig6, "fig8": fig8, "fig9": fig9, "equal_time": equal_time,
            "equal_time_tracer": equal_time_tracer, "equal_time_paper": equal_time_paper}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="toy sizes, 2 seeds: a smoke run")
    ap.add_argument("--only", default=",".join(SECTIONS))
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--reference-spp", type=int, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench")
    ap.add_argument("--doc", type=Path, default=DOC, help="the Markdown file written")
    args = ap.parse_args()
    args.seeds = args.seeds or (2 if args.quick else 8)
    args.reference_spp = args.reference_spp or (256 if args.quick else 1024)
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                         capture_output=True, text=True).stdout.strip()
    # a sweep reuses runs by config hash, which a code change does not alter: one folder
    # (references included) per revision
    args.out = args.out / (rev or "unversioned") / ("quick" if args.quick else "full")
    logging.getLogger("kdpar").setLevel(logging.ERROR)
    t0 = time.perf_counter()
    load0 = load()
    body: list[str] = []
    for name in args.only.split(","):
        body += SECTIONS[name](args)
        write_doc(args, rev, load0, t0, body)  # after each section: a long run keeps them


def write_doc(args, rev: str, load0: str, t0: float, body: list[str]) -> None:
    minutes = (time.perf_counter() - t0) / 60
    only = f" --only {args.only}" if args.only != ",".join(SECTIONS) else ""
    head = ["# Results: the paper's comparisons", "",
            "kdpar is the sampler's default preset at the revision below; the baselines are "
            "random, sobol, mitchell, mdas and pixel_adaptive. The full comparison with "
            "Sobol and pixel_adaptive over every case and seed range is docs/quality.md.", "",
            f"Command: `.venv/bin/python benchmarks/results.py{' --quick' if args.quick else ''}"
            f"{only}` (part of `make bench`) at {rev}; {minutes:.0f} min so far; load average "
            f"{load0} at the start, {load()} at the last section, on this 2-core machine "
            "shared with other work: the times are under that load, the relMSE figures do not "
            "depend on it.", ""]
    if args.quick:
        head += ["**QUICK RUN: toy sizes and 2 seeds, a smoke test of the pipeline, not "
                 "results.**", ""]
    args.doc.write_text("\n".join(head + body))
    print(f"wrote {args.doc} in {(time.perf_counter() - t0) / 60:.1f} min", flush=True)


if __name__ == "__main__":
    main()
