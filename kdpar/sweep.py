"""``kdpar sweep``: render a grid of configs over seeds and measure the speed/accuracy trade.

    kdpar sweep CONFIG --vary KEY=V1,V2,... [--vary ...] [--seeds N] [--reference REF.exr] -o DIR

Each ``--vary`` is a dotted config key and its values (YAML scalars, split at commas; one
value just sets the key). The grid is their product, times the seeds ``config.seed ..
config.seed + N - 1``. Every combination is validated before anything renders.

Outputs in DIR:

* ``runs/<id>/``: each run's image.exr, image.png, stats.json and ``run.json`` (what the
  sweep recorded). ``<id>`` hashes the config hash, the executor and ``oracle.cost_us``, so
  a rerun reuses every finished run (resumable) and only renders what is missing; when the
  reference changed, the metrics of a reused run are recomputed from its image. The config
  hash does not cover kdpar's own code: after changing kdpar, sweep into a new folder (and
  a new ``--cache``: a cached reference is keyed by the scene, not the renderer).
* ``results.csv``: one row per run, rewritten after every run: a column per varied key
  (named as given, holding the value as given), then ``seed, samples, wall_s, peak_rss_mb,
  mse, relmse, psnr, flip``.
* ``error_vs_spp.png``, ``error_vs_time.png``, ``crops.png`` and ``summary.md``
  (:mod:`kdpar.sweep_report`).

References: ``--reference`` serves every run (sizes must match). Without it, each run's
reference is the exact image of a closed-form oracle, or a ``reference_spp`` Sobol render
from the reference stream (independent of every render's) of the run's config with seed 0,
no ``cost_us`` and the default Sobol sampler, cached as ``<cache>/<scene key>-<spp>.exr``:
the scene key is :func:`kdpar.check.scene_key` (the config hash with sampler, spp and seed
fixed), so one reference serves every sampler, spp and seed of a scene.

Timing and memory: runs render one after another in this process. Before the first timed
run each distinct configuration renders once at 16 x 16, 2 spp (untimed), so that numba's
compile or cache load is not charged to it. Before each run the process's peak-RSS mark is
reset (``/proc/self/clear_refs``); ``peak_rss_mb`` is this process's peak during the run,
plus each worker's for pool executors (as stats.json reports it).
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kdpar.config import Config, config_hash, load_config, parse_overrides
from kdpar.errors import UserError
from kdpar.log import logger

METRICS = ("mse", "relmse", "psnr", "flip")
COLUMNS = ("seed", "samples", "wall_s", "peak_rss_mb", *METRICS)
SPP_KEY = "samples.spp"


@dataclass(frozen=True)
class Axis:
    """One ``--vary``: a dotted key, its values as given and as parsed."""

    key: str
    raw: tuple[str, ...]
    values: tuple[Any, ...]


@dataclass
class Run:
    """One point of the grid: the varied values (as given), the seed, the config."""

    index: int
    values: dict[str, str]
    seed: int
    config: Config
    run_id: str
    line_keys: tuple[str, ...] = ()

    @property
    def line(self) -> tuple[tuple[str, str], ...]:
        """The values of the keys varied over several values, except spp: runs with the
        same line form one curve."""
        return tuple((k, self.values[k]) for k in self.line_keys)

    @property
    def spp(self) -> int:
        return self.config.samples.spp

    def label(self) -> str:
        parts = [f"{k}={v}" for k, v in self.values.items()]
        return " ".join([*parts, f"seed={self.seed}"])


@dataclass
class RunResult:
    """What a run measured (``reused``: loaded from an earlier sweep)."""

    run: Run
    samples: int
    wall_s: float
    peak_rss_mb: float
    metrics: dict[str, float | None]
    folder: Path
    reused: bool = False
    stats: dict[str, Any] = field(default_factory=dict)

    def row(self) -> dict[str, Any]:
        out: dict[str, Any] = dict(self.run.values)
        out.update(seed=self.run.seed, samples=self.samples, wall_s=f"{self.wall_s:.6g}",
                   peak_rss_mb=f"{self.peak_rss_mb:.6g}")
        for m in METRICS:
            v = self.metrics.get(m)
            out[m] = "" if v is None else f"{v:.8g}"
        return out


@dataclass
class Failure:
    run: Run
    message: str


ProgressFn = Callable[[int, int, Run, "RunResult | Failure"], None]


def progress_line(done: int, total: int, run: Run, res: RunResult | Failure,
                  metric: str = "relmse") -> str:
    """One line of sweep progress: ``[done/total] values seed=...: metric, wall time``."""
    head = f"[{done}/{total}] {run.label()}"
    if isinstance(res, Failure):
        return f"{head}: FAILED: {res.message}"
    value = res.metrics.get(metric)
    shown = "-" if value is None else f"{value:.4g}"
    return f"{head}: {metric} {shown}, {res.wall_s:.3g} s" + (" (reused)" if res.reused else "")


def parse_vary(items: Sequence[str]) -> list[Axis]:
    """``KEY=V1,V2,...`` strings to axes (values parsed as YAML scalars)."""
    axes: list[Axis] = []
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        raw = tuple(v.strip() for v in values.split(","))
        if not sep or not key or not values.strip() or any(not v for v in raw):
            raise UserError(f"expected KEY=V1,V2,... with a dotted KEY, got '{item}'", None,
                            "--vary")
        if key == "seed":
            raise UserError("vary seeds with --seeds N, not --vary seed=...", None, "--vary")
        if any(a.key == key for a in axes):
            raise UserError(f"'{key}' is varied twice", None, "--vary")
        parsed = tuple(v for _, v in parse_overrides([f"{key}={v}" for v in raw]))
        axes.append(Axis(key, raw, parsed))
    return axes


def run_id(config: Config) -> str:
    """What identifies a finished run: the image (config hash) and what times it."""
    h = hashlib.sha256(config_hash(config).encode())
    h.update(config.executor.model_dump_json().encode())
    h.update(repr(float(getattr(config.oracle, "cost_us", 0.0))).encode())
    return h.hexdigest()[:16]


def build_grid(config_path: str | Path, axes: Sequence[Axis], seeds: int,
               sets: Sequence[tuple[str, Any]] = ()) -> list[Run]:
    """Every combination of the axes' values and the seeds, validated (a bad value stops
    the sweep before anything renders)."""
    if seeds < 1:
        raise UserError("--seeds must be at least 1", None, "--seeds")
    base = load_config(config_path, list(sets))
    line_keys = tuple(a.key for a in axes if len(a.values) > 1 and a.key != SPP_KEY)
    runs: list[Run] = []
    for combo in itertools.product(*[range(len(a.values)) for a in axes]):
        overrides = [(a.key, a.values[i]) for a, i in zip(axes, combo, strict=True)]
        values = {a.key: a.raw[i] for a, i in zip(axes, combo, strict=True)}
        for k in range(seeds):
            seed = base.seed + k
            try:
                cfg = load_config(config_path, [*sets, *overrides], seed=seed)
            except UserError as exc:
                given = ", ".join(f"{a}={b}" for a, b in values.items())
                raise UserError(f"{exc} (sweep point {given})") from None
            runs.append(Run(len(runs), values, seed, cfg, run_id(cfg), line_keys))
    return runs


# -- references ---------------------------------------------------------------------------

def default_cache() -> Path:
    """``$KDPAR_CACHE_DIR``, else ``$XDG_CACHE_HOME/kdpar``, else ``~/.cache/kdpar``;
    references go in its ``references`` folder."""
    env = os.environ.get("KDPAR_CACHE_DIR")
    if env:
        return Path(env) / "references"
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "kdpar" / "references"


class References:
    """The reference image of each run: a given file, an exact image, or a cached render."""

    def __init__(self, given: Path | None, spp: int, cache: Path,
                 on_render: Callable[[str], None] | None = None):
        self.given = given
        self.spp = spp
        self.cache = cache
        self.on_render = on_render
        self._images: dict[str, tuple[np.ndarray, str]] = {}

    def digest_of(self, config: Config) -> str:
        """What names the reference of ``config`` (its file digest or its source)."""
        return self.get(config)[1]

    def get(self, config: Config) -> tuple[np.ndarray, str]:
        from kdpar.check import scene_key

        if self.given is not None:
            key = "given"
        else:
            key = scene_key(config)
        if key not in self._images:
            self._images[key] = self._make(config, key)
        image, name = self._images[key]
        if image.shape[:2] != (config.image.height, config.image.width):
            raise UserError(f"reference is {image.shape[1]}x{image.shape[0]}, the sweep renders "
                            f"{config.image.width}x{config.image.height}", self.given,
                            "--reference")
        return image, name

    def _make(self, config: Config, key: str) -> tuple[np.ndarray, str]:
        from kdpar.io.exr import read_exr, write_exr
        from kdpar.io.images import read_image
        from kdpar.reference import exact_image_of, reference_config
        from kdpar.render import render

        if self.given is not None:
            digest = hashlib.sha256(self.given.read_bytes()).hexdigest()[:16]
            return read_image(self.given), f"{self.given} ({digest})"
        exact = exact_image_of(config)
        if exact is not None:
            return exact, f"exact ({key[:16]})"
        path = self.cache / f"{key}-{self.spp}.exr"
        if path.is_file():
            rgb, _, _ = read_exr(path)
            return np.asarray(rgb, np.float64), f"{path.name}"
        if self.on_render is not None:
            self.on_render(str(path))
        base = config.replace(seed=0)
        if hasattr(base.oracle, "cost_us"):
            base = base.replace(oracle=base.oracle.model_copy(update={"cost_us": 0.0}))
        image = render(reference_config(base, self.spp, "sobol")).image
        write_exr(path, image, metadata={"kdpar:scene_key": key, "kdpar:reference":
                                         f"sobol {self.spp} spp (reference stream)"})
        return image, f"{path.name}"


# -- running --------------------------------------------------------------------------------

def reset_peak_rss() -> None:
    """Reset this process's peak-RSS mark (Linux ``clear_refs``; elsewhere a no-op)."""
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as f:
            f.write("5")
    except OSError:
        pass


def _warm_up(runs: Sequence[Run]) -> None:
    """Render each distinct line once at 16 x 16, 2 spp, serially (untimed). First start
    the pool's fork server, when a run uses it, with every sampler of those runs for it to
    load (:func:`kdpar.executors.fork_server.start`; a render would tell it its own only,
    and the first render may be a Sobol reference): its start overlaps these renders."""
    from kdpar.executors import fork_server
    from kdpar.render import render

    specs = {fork_server.sampler_spec(r.config.sampler) for r in runs
             if r.config.executor.type == "process"}
    if specs:
        fork_server.start(",".join(sorted(specs)))
    seen: set[str] = set()
    for r in runs:
        cfg = r.config
        raw = cfg.model_dump(mode="json", include={"oracle", "sampler"})
        key = json.dumps(raw, sort_keys=True)
        if key in seen:
            continue
        seen.add(key)
        small = load_config_like(cfg, [("image.width", 16), ("image.height", 16),
                                       ("samples.spp", 2), ("executor.type", "serial")])
        try:
            render(small)
        except Exception as exc:  # the real run reports its own errors
            logger.debug("sweep warm-up of %s failed: %s", cfg.sampler.type, exc)


def load_config_like(config: Config, overrides: Sequence[tuple[str, Any]]) -> Config:
    """``config`` (from its source file, as resolved) with more overrides."""
    from kdpar.config.load import apply_overrides, validate_config

    raw = config.model_dump(mode="json", exclude_none=True)
    raw.pop("regression", None)
    raw = apply_overrides(raw, overrides)
    if hasattr(config.oracle, "cost_us"):
        raw["oracle"]["cost_us"] = 0.0
    return validate_config(raw, config.source)


def _load_run(run: Run, folder: Path, refs: References) -> RunResult | None:
    info_path, image_path = folder / "run.json", folder / "image.exr"
    if not (info_path.is_file() and image_path.is_file()):
        return None
    try:
        info = json.loads(info_path.read_text())
    except (OSError, ValueError):
        return None
    if info.get("run_id") != run.run_id:
        return None
    ref, name = refs.get(run.config)
    metrics = info.get("metrics") or {}
    if info.get("reference") != name:
        from kdpar.io.exr import read_exr
        from kdpar.metrics import all_metrics

        rgb, _, _ = read_exr(image_path)
        metrics = _finite(all_metrics(np.asarray(rgb, np.float64), ref))
        info.update(reference=name, metrics=metrics)
        _write_json(info_path, info)
    return RunResult(run, int(info["samples"]), float(info["wall_s"]),
                     float(info["peak_rss_mb"]), metrics, folder, reused=True)


def _finite(m: dict[str, float]) -> dict[str, float | None]:
    return {k: (float(v) if math.isfinite(v) else None) for k, v in m.items()}


def _write_json(path: Path, data: dict) -> None:
    from kdpar.io.atomic import write_text

    write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def _render_run(run: Run, folder: Path, refs: References) -> RunResult:
    from kdpar.memory import self_peak_rss_mb
    from kdpar.metrics import all_metrics
    from kdpar.render import render, write_outputs

    ref, name = refs.get(run.config)
    reset_peak_rss()
    result = render(run.config, reference=ref, reference_name=name)
    stats = result.stats
    pooled = stats.get("executor") != "serial"
    rss = float(stats["peak_rss_mb"]) if pooled else self_peak_rss_mb()
    write_outputs(result, folder, run.config.output.exposure)
    metrics = stats.get("metrics") or _finite(all_metrics(result.image, ref))
    info = {"run_id": run.run_id, "values": run.values, "seed": run.seed,
            "samples": int(stats["samples"]), "wall_s": float(stats["wall_s"]),
            "peak_rss_mb": rss, "metrics": metrics, "reference": name,
            "config_hash": stats["config_hash"]}
    _write_json(folder / "run.json", info)
    return RunResult(run, info["samples"], info["wall_s"], rss, metrics, folder, stats=stats)


def write_csv(path: Path, axes: Sequence[Axis], results: Sequence[RunResult]) -> None:
    """``results.csv``: a column per varied key as given, then :data:`COLUMNS`."""
    from kdpar.io.atomic import write_text

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=[a.key for a in axes] + list(COLUMNS),
                            lineterminator="\n")
    writer.writeheader()
    for r in sorted(results, key=lambda r: r.run.index):
        writer.writerow(r.row())
    write_text(path, buf.getvalue())


def read_csv(path: Path) -> list[dict[str, str]]:
    """The rows of a ``results.csv``."""
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


@dataclass
class Sweep:
    """A finished (or partly failed) sweep."""

    axes: list[Axis]
    runs: list[Run]
    results: list[RunResult]
    failures: list[Failure]
    out: Path
    seconds: float


def run_sweep(config_path: str | Path, vary: Sequence[str], out: Path, *, seeds: int = 1,
              reference: Path | None = None, reference_spp: int = 1024,
              cache: Path | None = None, sets: Sequence[tuple[str, Any]] = (),
              metric: str = "relmse", command: str | None = None,
              progress: ProgressFn | None = None,
              on_reference: Callable[[str], None] | None = None) -> Sweep:
    """Render the grid (reusing finished runs), then write results.csv, plots, summary.md."""
    from kdpar.sweep_report import write_report

    if metric not in METRICS:
        raise UserError(f"unknown metric '{metric}'; one of {', '.join(METRICS)}", None,
                        "--metric")
    t0 = time.perf_counter()
    axes = parse_vary(vary)
    runs = build_grid(config_path, axes, seeds, sets)
    refs = References(reference, reference_spp, cache or default_cache(), on_reference)
    out.mkdir(parents=True, exist_ok=True)
    results: list[RunResult] = []
    failures: list[Failure] = []
    todo: list[Run] = []
    for run in runs:
        loaded = _load_run(run, out / "runs" / run.run_id, refs)
        if loaded is not None:
            results.append(loaded)
            if progress is not None:
                progress(len(results) + len(failures), len(runs), run, loaded)
        else:
            todo.append(run)
    if todo:
        _warm_up(todo)
    for run in todo:
        try:
            res: RunResult | Failure = _render_run(run, out / "runs" / run.run_id, refs)
            results.append(res)
        except UserError as exc:
            res = Failure(run, str(exc))
            failures.append(res)
        write_csv(out / "results.csv", axes, results)
        if progress is not None:
            progress(len(results) + len(failures), len(runs), run, res)
    write_csv(out / "results.csv", axes, results)
    sweep = Sweep(axes, runs, results, failures, out, time.perf_counter() - t0)
    write_report(sweep, metric, refs, command)
    return sweep
