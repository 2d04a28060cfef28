"""The render pipeline: config -> oracle -> sampler plan -> executor.map -> film -> files.

    plan      sampler.plan(config, oracle)          (main process; kdpar's prepare stage)
    tasks     executor.map(worker.run_task, ...)    (anywhere; results in any order)
    combine   film.combine(...)                     (task-id order: bit-identical sums)
    write     image.exr, image.png, stats.json      (atomic)

Stages don't know about processes; executors don't know about trees.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kdpar import __version__, registry, sanitize, worker
from kdpar.config import Config, config_hash
from kdpar.errors import UserError
from kdpar.film import Film, combine
from kdpar.io.atomic import write_text
from kdpar.io.exr import write_exr
from kdpar.io.images import read_image, write_png
from kdpar.memory import children_peak_rss_mb, self_peak_rss_mb
from kdpar.metrics import all_metrics
from kdpar.oracle import ExactOracle

ProgressFn = Callable[[int, int, int, int], None]  # samples done, N_T, tasks done, tasks


@dataclass
class RenderResult:
    image: np.ndarray
    aovs: dict[str, np.ndarray]
    stats: dict[str, Any]
    film: Film


def check_output_dir(out: Path, chash: str, force: bool) -> None:
    """Refuse to overwrite the outputs of a different render unless ``force``."""
    stats = out / "stats.json"
    if force or not stats.exists():
        return
    try:
        previous = json.loads(stats.read_text()).get("config_hash")
    except (OSError, ValueError):
        previous = None
    if previous != chash:
        raise UserError("holds the output of another render (different config hash); "
                        "use --force to overwrite or -o to choose another folder", out,
                        "output.dir")


def render(config: Config, *, progress: ProgressFn | None = None,
           reference: np.ndarray | None = None, reference_name: str | None = None) -> RenderResult:
    """Render ``config`` and return the image, AOVs and stats (writes nothing)."""
    t_start = time.perf_counter()
    chash = config_hash(config)
    oracle = worker.build_oracle(config)
    try:
        dims = tuple(oracle.dimensions)
        sampler = worker.build_sampler(config)
        t0 = time.perf_counter()
        plan = sampler.plan(config, oracle)
        t_plan = time.perf_counter() - t0
        exact = oracle.exact_image(config.image.width, config.image.height) \
            if reference is None and isinstance(oracle, ExactOracle) else None
    finally:
        oracle.close()
    n_tasks = len(plan.tasks)
    executor = registry.get("executor", config.executor.type).factory(config)
    results = []
    done = 0
    t0 = time.perf_counter()
    try:
        for res in executor.map(worker.run_task, config, plan.tasks):
            results.append(res)
            done += res.samples
            if progress is not None:
                progress(done, config.total_samples, len(results), n_tasks)
    finally:
        executor.close()
    t_tasks = time.perf_counter() - t0
    t0 = time.perf_counter()
    film = combine(config.image.width, config.image.height, results)
    image = film.image()
    aovs = film.aovs()
    t_combine = time.perf_counter() - t0

    sanitized = sanitize.empty_counts()
    sanitize.add_counts(sanitized, plan.sanitized)
    for r in results:
        sanitize.add_counts(sanitized, r.sanitized)
    samples = sum(r.samples for r in results)
    if exact is not None:
        reference, reference_name = exact, "exact"
    metrics = all_metrics(image, reference) if reference is not None else None
    stats: dict[str, Any] = {
        "kdpar_version": __version__,
        "config_hash": chash,
        "config": str(config.source) if config.source else None,
        "sampler": config.sampler.type,
        "oracle": config.oracle.type,
        "executor": config.executor.type,
        "seed": config.seed,
        "width": config.image.width,
        "height": config.image.height,
        "spp": config.samples.spp,
        "dimensions": list(dims),
        "N_T": config.total_samples,
        "samples": samples,
        "oracle_evaluations": plan.evaluations + sum(r.evaluations for r in results),
        "tasks": n_tasks,
        "sanitized": sanitized,
        "wall_s": time.perf_counter() - t_start,
        "stages_s": {"plan": t_plan, "tasks": t_tasks, "combine": t_combine,
                     "task_cpu": sum(r.seconds for r in results)},
        "peak_rss_mb": self_peak_rss_mb() + children_peak_rss_mb(),
        "reference": reference_name,
        "metrics": _finite(metrics),
        "sampler_stats": sampler.combine_stats(results, plan),
    }
    return RenderResult(image, aovs, stats, film)


def _finite(metrics: dict[str, float] | None) -> dict[str, float | None] | None:
    if metrics is None:
        return None
    return {k: (v if math.isfinite(v) else None) for k, v in metrics.items()}


def write_outputs(result: RenderResult, out: Path, exposure: float = 0.0) -> dict[str, Path]:
    """Write image.exr, image.png and stats.json into ``out`` (each atomically)."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    s = result.stats
    meta = {"kdpar:config_hash": s["config_hash"], "kdpar:seed": str(s["seed"]),
            "kdpar:sampler": s["sampler"], "kdpar:oracle": s["oracle"],
            "kdpar:version": s["kdpar_version"], "kdpar:dimensions": ",".join(s["dimensions"])}
    paths = {"exr": out / "image.exr", "png": out / "image.png", "stats": out / "stats.json"}
    write_exr(paths["exr"], result.image, result.aovs, meta)
    write_png(paths["png"], result.image, exposure, meta)
    s["stages_s"]["write"] = time.perf_counter() - t0
    write_text(paths["stats"], json.dumps(s, indent=2, sort_keys=True) + "\n")
    return paths


def load_reference(path: Path, config: Config) -> np.ndarray:
    """A reference image for ``config``, checked for size."""
    ref = read_image(path)
    want = (config.image.height, config.image.width)
    if ref.shape[:2] != want:
        raise UserError(f"reference is {ref.shape[1]}x{ref.shape[0]}, the render is "
                        f"{want[1]}x{want[0]}", path)
    return ref
