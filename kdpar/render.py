"""The render pipeline: config -> oracle -> sampler plan -> executor.map -> film -> files.

    open      RenderJob(config)                     workers started, then the oracle built
                                                    (the scene parsed once), config hash
                                                    from its referenced files
    plan      sampler.plan(config, oracle)          (main process; kdpar's prepare stage)
    tasks     executor.map(worker.run_task, ...)    (anywhere; results in any order)
    combine   film.combine(...)                     (task-id order: bit-identical sums)
    write     image.exr, image.png, stats.json      (atomic; :func:`write_outputs`)
              (+ samples.npz with output.save_samples: :mod:`kdpar.sampleset`)

Each stage is a function of its own below; :meth:`RenderJob.run` calls them in order and
:func:`render` is the one-call form. Stages don't know about processes; executors don't
know about trees. ``stats.json`` ``wall_s`` runs from the job's start (oracle build) to the
end of the write stage; ``stages_s`` holds each stage's own time.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kdpar import __version__, registry, sampleset, sanitize, worker
from kdpar.checkpoint import Checkpoint
from kdpar.config import Config, config_hash
from kdpar.dims import ALL_DIMENSIONS
from kdpar.errors import UserError
from kdpar.estimate import check_fits
from kdpar.executors.base import Executor
from kdpar.film import Film, combine
from kdpar.io.atomic import atomic_group
from kdpar.io.exr import write_exr
from kdpar.io.images import preload, read_image, write_png
from kdpar.memory import children_peak_rss_mb, self_peak_rss_mb
from kdpar.metrics import all_metrics
from kdpar.oracle import ExactOracle, Oracle
from kdpar.preferred_batch import with_preferred_batch
from kdpar.samplers.base import PRELUDE_ID, Plan, Task, TaskResult

ProgressFn = Callable[[int, int, int, int], None]  # samples done, N_T, tasks done, tasks


@dataclass
class RenderResult:
    """The image, its AOVs and stats. ``t_start`` (``perf_counter``) is when the job began
    and ``worker_rss`` the workers' peak RSS, so that :func:`write_outputs` can extend
    ``wall_s`` and the peak RSS figures over the write stage. ``samples`` holds the arrays
    of ``samples.npz`` when the config asks for them (:func:`kdpar.sampleset.assemble`)."""

    image: np.ndarray
    aovs: dict[str, np.ndarray]
    stats: dict[str, Any]
    film: Film
    t_start: float = 0.0
    worker_rss: dict[Any, float] = field(default_factory=dict)
    samples: dict[str, np.ndarray] | None = None


@dataclass
class _Tasks:
    """What the task stage returns."""

    results: list[TaskResult]
    resumed: int
    seconds: float
    here: int = 0       # tasks run in this process while no worker was ready


class RenderJob:
    """One render in the main process: its oracle (built once) and its config hash.

    ``with RenderJob(config) as job:`` builds the oracle, so the scene is parsed once and
    the hash covers the files the live oracle references; ``job.run(...)`` renders, and
    leaving the block closes the oracle. The oracle is this process's worker oracle
    (:func:`kdpar.worker.worker_objects`), so tasks run here (the serial executor) reuse it
    instead of parsing the scene again.
    """

    def __init__(self, config: Config):
        self.t_start = time.perf_counter()
        if config.executor.type == "process":
            # the pool's fork server imports kdpar while this process builds the oracle
            # (the CLI has usually started it already, told no sampler to warm: a
            # second start does nothing)
            from kdpar.executors import fork_server

            fork_server.start(fork_server.sampler_spec(config.sampler))
        self.config = config
        self.prelude_here = 0     # prelude tasks run in this process (plan_stage)
        self.oracle: Oracle
        # the workers start now and build their oracles while this process builds its own
        # (docs/sampler_overhead.md, round 13); run() takes them over
        self._executor: Executor | None = start_executor(
            config, most_tasks(worker.build_sampler(config), config))
        try:
            self.oracle, self.sampler = worker.worker_objects(config)
            # the oracle's preferred batch size, when the config sets no sampler.batch_size
            self.config = with_preferred_batch(config, self.oracle)
            if self.config is not config:
                worker.rekey(config, self.config)
                self._executor.rekey(config, self.config)
                self.oracle, self.sampler = worker.worker_objects(self.config)
        except BaseException:
            self._close_executor(abort=True)
            raise
        config = self.config
        try:
            self.dimensions = tuple(self.oracle.dimensions)
            check_fits(config, len(self.dimensions))     # refuse what cannot fit, up front
            self.config_hash = config_hash(config, self.oracle.referenced_files())
        except BaseException:
            self._close_executor(abort=True)
            self.close()
            raise

    def __enter__(self) -> RenderJob:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._close_executor()
        worker.release(self.config)

    def _close_executor(self, abort: bool = False) -> None:
        """Close the workers started in ``__init__`` if ``run`` did not take them (with
        ``abort``, without waiting for their start: the render failed)."""
        executor, self._executor = self._executor, None
        if executor is not None:
            if abort:
                executor.abort()
            else:
                executor.close()

    def _take_executor(self) -> Executor:
        """The workers started in ``__init__`` (a second run starts its own)."""
        executor, self._executor = self._executor, None
        if executor is None:
            executor = start_executor(self.config,
                                      self.sampler.predict_tasks(self.config, self.dimensions))
        return executor

    def run(self, *, progress: ProgressFn | None = None, reference: np.ndarray | None = None,
            reference_name: str | None = None, checkpoint: Path | None = None,
            resume: bool = False) -> RenderResult:
        """Render and return the image, AOVs and stats (see :func:`render`)."""
        config = self.config
        ckpt = Checkpoint(checkpoint, self.config_hash) if checkpoint is not None else None
        if ckpt is not None:
            ckpt.start(resume)
        try:
            result = self._run(config, ckpt, resume, progress, reference, reference_name)
        except BaseException:
            if ckpt is not None:   # the records handed over reach the disk; the error wins
                with contextlib.suppress(Exception):
                    ckpt.close()
            raise
        if ckpt is not None:
            ckpt.close()
        return result

    def _run(self, config: Config, ckpt: Checkpoint | None, resume: bool,
             progress: ProgressFn | None, reference: np.ndarray | None,
             reference_name: str | None) -> RenderResult:
        executor = self._take_executor()
        try:
            plan, plan_times = plan_stage(self, ckpt, resume, executor, progress)
            if reference is None and isinstance(self.oracle, ExactOracle):
                reference, reference_name = exact_reference(self), "exact"
            film = Film(config.image.width, config.image.height)
            tasks = task_stage(executor, config, plan, ckpt, resume, progress,
                               on_result=film.reserve)
        finally:
            executor.close()
        t0 = time.perf_counter()
        film = combine(config.image.width, config.image.height, tasks.results, film)
        image, aovs = film.image(), film.aovs()
        t_combine = time.perf_counter() - t0
        stats = render_stats(self, plan, tasks, executor, film, image, reference,
                             reference_name,
                             {**plan_times, "tasks": tasks.seconds, "combine": t_combine})
        samples = sampleset.assemble(tasks.results, plan, {
            **{k: stats[k] for k in ("dimensions", "width", "height", "spp", "seed",
                                     "sampler", "config_hash")},
            "kdpar_version": __version__}) if config.output.save_samples else None
        return RenderResult(image, aovs, stats, film, self.t_start,
                            dict(executor.worker_peak_rss_mb), samples)


def start_executor(config: Config, tasks: int | None = None) -> Executor:
    """The config's executor, its workers (no more than the ``tasks`` predicted) starting
    now: they start up while the plan runs."""
    executor: Executor = registry.get("executor", config.executor.type).factory(config)
    try:
        executor.start(config, tasks)
    except BaseException:
        executor.close()
        raise
    return executor


def most_tasks(sampler, config: Config) -> int:
    """The most tasks ``sampler`` predicts for ``config`` before its oracle says what
    dimensions it has: the largest prediction over every dimension count (only kdpar's
    depends on it, through eq. 1)."""
    return max(sampler.predict_tasks(config, ALL_DIMENSIONS[:d])
               for d in range(2, len(ALL_DIMENSIONS) + 1))


def plan_stage(job: RenderJob, ckpt: Checkpoint | None, resume: bool,
               executor: Executor | None = None, progress: ProgressFn | None = None
               ) -> tuple[Plan, dict[str, float]]:
    """The sampler's plan and its wall times (``plan`` in all; with a prelude also its
    parts ``prepare``, ``prelude`` and ``replan``), from the checkpoint when resuming. A
    plan with a prelude runs it through the executor (checkpointed like any task) and is
    replaced by ``sampler.replan``'s final plan. That plan is not saved: it carries every
    base sample again (235 MB at 1024 x 1024, 8 spp, 6-D), and a resume gets it back
    by running replan (deterministic) on the checkpointed prelude results."""
    saved = ckpt.load_plan() if ckpt is not None and resume else None
    if saved is not None:
        plan, seconds = saved
    else:
        t0 = time.perf_counter()
        plan = job.sampler.plan(job.config, job.oracle)
        seconds = time.perf_counter() - t0
        if ckpt is not None:
            ckpt.save_plan(plan, seconds)
    stages = {"plan": seconds}
    if plan.prelude:
        if executor is None:
            raise ValueError("a plan with a prelude needs an executor")
        t0 = time.perf_counter()
        pre = task_stage(executor, job.config, Plan(tasks=plan.prelude), ckpt, resume,
                         progress, local=lambda t: job.sampler.run_task(job.config, t,
                                                                        job.oracle))
        t1 = time.perf_counter()
        job.prelude_here = pre.here
        plan = job.sampler.replan(job.config, job.oracle, plan, pre.results)
        t2 = time.perf_counter()
        stages = {"plan": seconds + t2 - t0, "prepare": seconds, "prelude": t1 - t0,
                  "replan": t2 - t1}
    return plan, stages


def exact_reference(job: RenderJob) -> np.ndarray:
    """The exact image of a closed-form oracle, at the render's size."""
    return job.oracle.exact_image(job.config.image.width, job.config.image.height)


def task_stage(executor: Executor, config: Config, plan: Plan, ckpt: Checkpoint | None,
               resume: bool, progress: ProgressFn | None,
               local: Callable[[Task], TaskResult] | None = None,
               on_result: Callable[[TaskResult], None] | None = None) -> _Tasks:
    """Run the plan's unfinished tasks through ``executor.map``, checkpointing each result
    as it arrives, and report progress (samples done, N_T, tasks done, tasks).

    With ``local`` (the prelude's: the job's own sampler and oracle), this process runs the
    smallest tasks itself while no worker is ready yet (:meth:`Executor.ready`): it would
    otherwise wait for the workers to start. A task is a pure function of the config, so
    where it runs changes no pixel; one that raises here goes to the executor (its retries
    and its message). ``on_result`` sees every result (resumed ones too) as it comes."""
    results = list(ckpt.load_results({t.id for t in plan.tasks}).values()) \
        if ckpt is not None and resume else []
    if config.output.save_samples:   # a task checkpointed without its samples runs again
        # (prelude tasks, PRELUDE_ID and up, hand a payload to replan, not samples)
        results = [r for r in results if r.sample_record is not None or r.id >= PRELUDE_ID]
    resumed = len(results)
    if on_result is not None:
        for res in results:
            on_result(res)
    finished = {r.id for r in results}
    todo = [t for t in plan.tasks if t.id not in finished]
    # a task's samples a prelude already evaluated count as done from the start
    before = {t.id: t.done_before for t in todo}
    done = sum(r.samples for r in results) + sum(before.values())
    running: dict[int, int] = {}  # task id -> points evaluated so far (executor reports)
    sizes = {t.id: t.samples - t.done_before for t in todo}

    def show() -> None:
        if progress is not None:
            partial = sum(min(n, sizes[i]) for i, n in running.items())
            progress(done + partial, config.total_samples, len(results), len(plan.tasks))

    def on_progress(task_id: int, points: int) -> None:
        running[task_id] = points
        show()

    def take(res: TaskResult) -> None:
        nonlocal done
        if on_result is not None:
            on_result(res)
        if ckpt is not None:
            ckpt.save_result(res)
        results.append(res)
        running.pop(res.id, None)
        done += res.samples - before.get(res.id, 0)
        show()

    executor.on_progress = on_progress
    show()
    t0 = time.perf_counter()
    here: set[int] = set()
    if local is not None:
        for task in sorted(todo, key=lambda t: (t.samples, t.id)):
            if executor.ready():
                break
            try:
                res = local(task)
            except Exception:   # the executor meets it again, with its retries
                break
            here.add(task.id)
            take(res)
        todo = [t for t in todo if t.id not in here]
    preload()   # the write stage's imports, while this process waits for the tasks
    # nothing left (every prelude task ran here): no map, which would wait for the pool's
    # start; what comes next (replan) overlaps it instead
    for res in executor.map(worker.run_task, config, todo) if todo else ():
        take(res)
    return _Tasks(results, resumed, time.perf_counter() - t0, len(here))


def render_stats(job: RenderJob, plan: Plan, tasks: _Tasks, executor: Executor, film: Film,
                 image: np.ndarray, reference: np.ndarray | None, reference_name: str | None,
                 stages: dict[str, float]) -> dict[str, Any]:
    """The stats.json of a render (``wall_s`` so far; the write stage extends it)."""
    config, results = job.config, tasks.results
    sanitized = sanitize.empty_counts()
    sanitize.add_counts(sanitized, plan.sanitized)
    for r in results:
        sanitize.add_counts(sanitized, r.sanitized)
    metrics = all_metrics(image, reference) if reference is not None else None
    return {
        "kdpar_version": __version__,
        "config_hash": job.config_hash,
        "config": str(config.source) if config.source else None,
        "sampler": config.sampler.type,
        "oracle": config.oracle.type,
        "oracle_cost_us": float(getattr(config.oracle, "cost_us", 0.0)),
        "executor": config.executor.type,
        "seed": config.seed,
        "width": config.image.width,
        "height": config.image.height,
        "spp": config.samples.spp,
        "dimensions": list(job.dimensions),
        "N_T": config.total_samples,
        "samples": sum(r.samples for r in results),
        "oracle_evaluations": plan.evaluations + sum(r.evaluations for r in results),
        "tasks": len(plan.tasks),
        "sanitized": sanitized,
        "nonfinite_aovs": dict(film.nonfinite),
        "wall_s": time.perf_counter() - job.t_start,
        "stages_s": {**stages, "task_cpu": sum(r.seconds for r in results)},
        **_memory_stats(dict(executor.worker_peak_rss_mb)),
        "worker_processes": len(executor.worker_peak_rss_mb),
        "worker_cpu_s": sum(executor.worker_cpu_s.values())
        if executor.worker_cpu_s else None,
        "resumed_tasks": tasks.resumed,
        "prelude_tasks_in_main": job.prelude_here,
        "retried_tasks": executor.retried,
        "reference": reference_name,
        "metrics": _finite(metrics),
        "sampler_stats": job.sampler.combine_stats(results, plan),
    }


def render(config: Config, *, progress: ProgressFn | None = None,
           reference: np.ndarray | None = None, reference_name: str | None = None,
           checkpoint: Path | None = None, resume: bool = False) -> RenderResult:
    """Render ``config`` and return the image, AOVs and stats.

    Writes nothing unless ``checkpoint`` names a folder: then the plan and every finished
    task are saved there as they complete (:mod:`kdpar.checkpoint`), and with ``resume``
    the saved ones are reused, so only unfinished tasks run (same image, bit for bit).
    """
    with RenderJob(config) as job:
        return job.run(progress=progress, reference=reference, reference_name=reference_name,
                       checkpoint=checkpoint, resume=resume)


def _memory_stats(worker_rss: dict[Any, float]) -> dict[str, float]:
    """Peak RSS of the process tree (this process plus each worker's own peak) and of the
    largest worker; a serial render is its own worker."""
    own = self_peak_rss_mb()
    if not worker_rss:
        children = children_peak_rss_mb()
        return {"peak_rss_mb": own + children, "peak_rss_worker_mb": max(own, children)}
    return {"peak_rss_mb": own + sum(worker_rss.values()),
            "peak_rss_worker_mb": max(worker_rss.values())}


def _finite(metrics: dict[str, float] | None) -> dict[str, float | None] | None:
    if metrics is None:
        return None
    return {k: (v if math.isfinite(v) else None) for k, v in metrics.items()}


def write_outputs(result: RenderResult, out: Path, exposure: float = 0.0) -> dict[str, Path]:
    """Write image.exr, image.png (samples.npz when ``result.samples`` holds the sample set)
    and stats.json into ``out`` together (:func:`~kdpar.io.atomic.atomic_group`: an
    interrupted write leaves the old files or the new ones, never a mix; stats.json, the
    record that the render finished, is renamed last). A samples.npz of an earlier render
    is removed when this one has none. ``wall_s`` and the peak RSS figures grow to cover
    the write stage."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    s = result.stats
    meta = {"kdpar:config_hash": s["config_hash"], "kdpar:seed": str(s["seed"]),
            "kdpar:sampler": s["sampler"], "kdpar:oracle": s["oracle"],
            "kdpar:version": s["kdpar_version"], "kdpar:dimensions": ",".join(s["dimensions"])}
    paths = {"exr": out / "image.exr", "png": out / "image.png"}
    if result.samples is not None:
        paths["samples"] = out / sampleset.FILENAME
    paths["stats"] = out / "stats.json"
    with atomic_group(list(paths.values())) as (exr, png, *extra, stats):
        write_exr(exr, result.image, result.aovs, meta)
        write_png(png, result.image, exposure, meta)
        if result.samples is not None:
            sampleset.save(extra[0], result.samples)
        now = time.perf_counter()
        s["stages_s"]["write"] = now - t0
        if result.t_start:
            s["wall_s"] = now - result.t_start
        s.update(_memory_stats(result.worker_rss))
        stats.write_text(json.dumps(s, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    if result.samples is None:
        (out / sampleset.FILENAME).unlink(missing_ok=True)   # an earlier render's
    return paths


def load_reference(path: Path, config: Config) -> np.ndarray:
    """A reference image for ``config``, checked for size."""
    ref = read_image(path)
    want = (config.image.height, config.image.width)
    if ref.shape[:2] != want:
        raise UserError(f"reference is {ref.shape[1]}x{ref.shape[0]}, the render is "
                        f"{want[1]}x{want[0]}", path)
    return ref
