"""Measure the run-to-run (seed) and sampler-to-sampler spread of every regression check.

For each config with a ``regression`` block, the reduced render is repeated with seeds
0..S-1 for the configured sampler and for every other baseline at the same spp, and the
block's metric is computed against the stored reference. The suggested bound is
``MARGIN`` x the worst seed of the configured sampler (for psnr: the worst seed minus
``PSNR_MARGIN_DB``), rounded outwards to two significant digits. Two deliberate
regressions are measured beside it: half the spp (a budget bug) and the x axis mirrored;
for a kdpar config also three of kdpar's own: eq. 9's budgets handed to the wrong
subspaces (the errors reversed), the stages' pixel funding ignored (uniform darts), and a
reconstruction that leaks samples into the neighbouring pixel (rounded, not floored).

    .venv/bin/python benchmarks/regression_bounds.py [--seeds 16] [CONFIG ...]

writes ``docs/regression_bounds.md`` (the table that docs/regression.md explains).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from kdpar import registry, sanitize
from kdpar.check import load_target, read_reference
from kdpar.metrics import all_metrics
from kdpar.render import render
from kdpar.worker import build_oracle

ROOT = Path(__file__).resolve().parents[1]
MARGIN = 1.5
PSNR_MARGIN_DB = 1.0
SAMPLERS = ("random", "stratified", "sobol", "kdpar")


def round_out(v: float, up: bool) -> float:
    """``v`` rounded to two significant digits, away from the measured values."""
    if v == 0 or not math.isfinite(v):
        return v
    e = math.floor(math.log10(abs(v))) - 1
    f = (math.ceil if up else math.floor)(v / 10 ** e)
    return float(f * 10 ** e) if e < 0 else float(f * 10 ** e)


def metric_of(cfg, ref: np.ndarray, metric: str) -> float:
    return all_metrics(render(cfg).image, ref)[metric]


def broken(cfg, ref, metric, change) -> float:
    """The metric when ``change(points)`` edits every batch before the oracle sees it."""
    original = sanitize.evaluate

    def wrapped(oracle, points, **kw):
        points = np.array(points, copy=True)
        change(points)
        return original(oracle, points, **kw)

    sanitize.evaluate = wrapped
    try:
        return metric_of(cfg, ref, metric)
    finally:
        sanitize.evaluate = original


def patched(module, name: str, replacement, cfg, ref, metric) -> float:
    """The metric with ``module.name`` replaced for one render."""
    original = getattr(module, name)
    setattr(module, name, replacement(original))
    try:
        return metric_of(cfg, ref, metric)
    finally:
        setattr(module, name, original)


def reversed_budgets(original):
    """eq. 9 with the subspaces' errors in reverse order: budgets go to the wrong ones."""
    def f(eps, *args, **kw):
        return original(np.asarray(eps)[::-1].copy(), *args, **kw)
    return f


def uniform_funding(original):
    """The stages share their budget evenly over the pixels (the error is ignored): the
    first argument of ``proportional_counts`` (counts: any) or of ``_pow2_stage_counts``
    (power_of_two) is the pixels' funding or priority."""
    def f(fund, *args, **kw):
        return original(np.ones_like(np.asarray(fund, np.float64)), *args, **kw)
    return f


def leaking_pixels(original):
    """A sample counts for the pixel nearest to it after rounding (half leak to x + 1)."""
    def f(pts, w, h, window):
        moved = np.array(pts, copy=True)
        moved[:, 0] = np.minimum(moved[:, 0] + 0.5 / w, 1.0 - 1e-12)
        return original(moved, w, h, window)
    return f


def kdpar_breakages(cfg, ref, metric) -> dict[str, float]:
    """kdpar's own deliberate regressions (seed 0)."""
    from kdpar.samplers.kdpar import base_pass, staged

    return {"wrong budgets": patched(base_pass, "subspace_budgets", reversed_budgets, cfg,
                                     ref, metric),
            "uniform funding": patched(staged, "proportional_counts"
                                       if cfg.sampler.counts == "any" else
                                       "_pow2_stage_counts", uniform_funding, cfg, ref,
                                       metric),
            "leaking recon": patched(staged, "window_pixels", leaking_pixels, cfg, ref,
                                     metric)}


def mirror_x(points: np.ndarray) -> None:
    points[:, 0] = 1.0 - points[:, 0]


def lose_dimensions(points: np.ndarray) -> None:
    points[:, 2:] = 0.5


def measure(path: Path, seeds: int, other_seeds: int) -> dict:
    target = load_target(path)
    reg, cfg = target.regression, target.config
    ref, _ = read_reference(reg.reference)
    ref = np.asarray(ref, np.float64)
    metric = reg.metric
    row: dict = {"config": path.relative_to(ROOT) if path.is_relative_to(ROOT) else path,
                 "metric": metric, "sampler": cfg.sampler.type, "spp": cfg.samples.spp,
                 "size": f"{cfg.image.width}x{cfg.image.height}",
                 "bound": reg.max if reg.max is not None else reg.min}
    t0 = time.perf_counter()
    per_sampler = {}
    for name in SAMPLERS:
        if name not in registry.names("sampler"):
            continue
        if name == cfg.sampler.type:
            base = cfg
        else:
            try:
                params = registry.get("sampler", name).params(type=name)
            except (KeyError, ImportError, AttributeError) as exc:  # not (yet) usable
                print(f"  skipping sampler {name}: {exc}", file=sys.stderr)
                continue
            base = cfg.replace(sampler=params)
        n = seeds if name == cfg.sampler.type else other_seeds
        if n == 0:
            continue
        vals = [metric_of(base.replace(seed=s), ref, metric) for s in range(n)]
        per_sampler[name] = vals
    own = per_sampler[cfg.sampler.type]
    row["seconds_per_render"] = (time.perf_counter() - t0) / sum(map(len, per_sampler.values()))
    row["own"] = own
    row["others"] = {k: v for k, v in per_sampler.items() if k != cfg.sampler.type}
    higher_is_better = metric == "psnr"
    if higher_is_better:
        row["suggested"] = round_out(min(own) - PSNR_MARGIN_DB, up=False)
    else:
        row["suggested"] = round_out(MARGIN * max(own), up=True)
    half = max(1, cfg.samples.spp // 2)
    row["half_spp"] = metric_of(cfg.replace(samples=cfg.samples.model_copy(
        update={"spp": half})), ref, metric) if half != cfg.samples.spp else float("nan")
    row["mirrored"] = broken(cfg, ref, metric, mirror_x)
    dims = len(build_oracle(cfg).dimensions)
    row["lost_dims"] = broken(cfg, ref, metric, lose_dimensions) if dims > 2 else float("nan")
    row["kdpar"] = kdpar_breakages(cfg, ref, metric) if cfg.sampler.type == "kdpar" else {}
    return row


def fmt(v: float) -> str:
    return f"{v:.3g}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="*", type=Path)
    ap.add_argument("--seeds", type=int, default=16, help="seeds of the configured sampler")
    ap.add_argument("--other-seeds", type=int, default=4, help="seeds of each other sampler")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "regression_bounds.md")
    args = ap.parse_args(argv)
    import yaml

    paths = args.configs or sorted(p for p in (ROOT / "configs").rglob("*.yaml")
                                   if isinstance(d := yaml.safe_load(p.read_text()), dict)
                                   and "regression" in d)
    rows = []
    load0 = os.getloadavg()[0]
    for p in paths:
        row = measure(p.resolve(), args.seeds, args.other_seeds)
        rows.append(row)
        print(f"{row['config']}: own max {fmt(max(row['own']))} suggested "
              f"{fmt(row['suggested'])} bound {row['bound']} half-spp {fmt(row['half_spp'])} "
              f"mirrored {fmt(row['mirrored'])} lost-dims {fmt(row['lost_dims'])} "
              + " ".join(f"{k}: {fmt(v)}" for k, v in row["kdpar"].items()), flush=True)
    lines = [
        "# Regression bounds: measured spread",
        "",
        f"Written by `benchmarks/regression_bounds.py --seeds {args.seeds} --other-seeds "
        f"{args.other_seeds}` (one run, {os.cpu_count()} cores, load average "
        f"{load0:.2f} before and {os.getloadavg()[0]:.2f} after; the metric values come from "
        "seeded renders and do not depend on load, *s/render* does). Each value is the "
        "config's regression metric of the reduced "
        "render against its stored reference. *own*: the configured sampler over seeds "
        f"0..{args.seeds - 1} (min / median / max); the other samplers: median / max over "
        f"seeds 0..{args.other_seeds - 1} at the same spp; "
        f"*suggested*: {MARGIN} x the worst seed (psnr: "
        f"worst seed - {PSNR_MARGIN_DB} dB), two significant digits; *bound*: the one in the "
        "config; *half spp*, *mirrored x* and *lost dims* (every non-image dimension fixed at "
        "0.5): deliberate regressions (seed 0); *kdpar breakages*: eq. 9's budgets to the "
        "wrong subspaces (errors reversed) / the stages' pixel funding ignored / samples "
        "leaking into the next pixel (seed 0; kdpar configs only).",
        "",
        "| config | size, spp | sampler | metric | own min / med / max | other samplers "
        "(med / max) | suggested | bound | half spp | mirrored x | lost dims | kdpar breakages "
        "| s/render |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        own = r["own"]
        others = "; ".join(f"{k} {fmt(float(np.median(v)))} / {fmt(max(v))}"
                           for k, v in r["others"].items())
        lines.append(
            f"| `{r['config']}` | {r['size']}, {r['spp']} | {r['sampler']} | {r['metric']} | "
            f"{fmt(min(own))} / {fmt(float(np.median(own)))} / {fmt(max(own))} | {others} | "
            f"{fmt(r['suggested'])} | {r['bound']} | {fmt(r['half_spp'])} | "
            f"{fmt(r['mirrored'])} | {fmt(r['lost_dims'])} | "
            f"{' / '.join(fmt(v) for v in r['kdpar'].values()) or '-'} | "
            f"{r['seconds_per_render']:.2f} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
