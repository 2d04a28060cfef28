"""Parallel rendering benchmarks -> docs/parallel.md.

1. Speed-up of the process pool with 2 workers over 1 on a paper scene at reduced size
   (kdpar sampler, analytic tracer), wall time of the task stage and of the whole render.
2. Overhead of a Dask LocalCluster (2 workers) against the process pool (2 workers).
3. Peak memory vs omega (eq. 1: more subspaces, smaller ones), against a single-subspace
   render of the same N_T: whole-process-tree and largest-worker peak RSS from stats.json,
   and the data memory of the largest subspace, *computed* (not measured): its sample and
   leaf counts times the per-sample and per-node sizes of ``KdparParams.memory_estimate``.

Every image of a section is checked bit-identical to the first (same config hash).

    .venv/bin/python benchmarks/parallel.py [--config configs/three_balls.yaml]
        [--size 200] [--spp 8] [--repeats 2] [--out docs/parallel.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kdpar.checkpoint import Checkpoint  # noqa: E402
from kdpar.config import config_hash, load_config, parse_overrides  # noqa: E402
from kdpar.render import render  # noqa: E402
from kdpar.samplers.kdpar.layout import bytes_per_node, bytes_per_sample  # noqa: E402


def _config(path: str, size: int, spp: int, executor: list[str], extra: list[str] = ()):
    sets = [f"image.width={size}", f"image.height={size}", f"samples.spp={spp}",
            "sampler.type=kdpar", *executor, *extra]
    return load_config(path, parse_overrides(sets)), sets


def _run(cfg, repeats: int):
    """The fastest of ``repeats`` renders (wall), with its stats and pixel buffer."""
    best = None
    for _ in range(repeats):
        c0 = _cpu()
        t0 = time.perf_counter()
        r = render(cfg)
        wall = time.perf_counter() - t0
        # the pool's workers are the fork server's children: they report their own CPU
        cpu = _cpu() - c0 + (r.stats.get("worker_cpu_s") or 0.0)
        if best is None or wall < best[0]:
            best = (wall, r.stats, r.film.channels["rgb"].copy(), cpu)
    return best


def _cpu() -> float:
    """CPU seconds (user + system) of this process and of its finished children (a Dask
    LocalCluster's workers; not the process pool's, see :func:`_run`)."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _data_mb(results_stats: list[dict], d: int, capacity: int) -> float:
    """Bytes of the largest subspace's samples and tree, from its counts, with the per-sample
    and per-node sizes of KdparParams.memory_estimate (coordinates, RGB, error terms, leaf
    index; node bounds, floats, ints, sample slots)."""
    per_sample = bytes_per_sample(d) + 8
    per_node = bytes_per_node(d, capacity)
    worst = max((s.get("real_samples", 0) + s.get("fake_samples", 0)) * per_sample
                + 2 * s.get("leaves", 0) * per_node for s in results_stats)
    return worst / 2**20


PROBE = "sum(range(6 * 10**7))"


def machine_probe() -> float:
    """Throughput ratio of two concurrent CPU-bound Python processes over one: the speed-up
    this machine offers right now (1.0 on one free core, 2.0 on two idle ones)."""
    def run(n: int) -> float:
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", PROBE]) for _ in range(n)]
        for p in procs:
            p.wait()
        return time.perf_counter() - t0

    one = min(run(1) for _ in range(2))
    two = min(run(2) for _ in range(2))
    return 2 * one / two


def _schedstat(pid: int) -> tuple[float, float]:
    """Seconds on a CPU and seconds runnable but waiting for one (``/proc/PID/schedstat``)."""
    with open(f"/proc/{pid}/schedstat") as f:
        on, wait, _ = f.read().split()
    return int(on) / 1e9, int(wait) / 1e9


def task_stage(cfg, workers: int) -> tuple[float, float, float]:
    """The task stage alone on a started, warmed pool: wall, and the workers' summed
    on-CPU and run-queue-wait seconds (waiting = other programs held the cores)."""
    from kdpar import worker
    from kdpar.executors.process import ProcessExecutor

    oracle = worker.build_oracle(cfg)
    plan = worker.build_sampler(cfg).plan(cfg, oracle)
    oracle.close()
    ex = ProcessExecutor(workers)
    try:
        ex.start(cfg)
        list(ex.map(worker.run_task, cfg, plan.tasks[:workers]))  # warm: kernels loaded
        pids = [w.proc.pid for w in ex._pool]
        s0 = [_schedstat(p) for p in pids]
        t0 = time.perf_counter()
        list(ex.map(worker.run_task, cfg, plan.tasks))
        wall = time.perf_counter() - t0
        s1 = [_schedstat(p) for p in pids]
    finally:
        ex.close()
    return (wall, sum(b[0] - a[0] for a, b in zip(s0, s1, strict=True)),
            sum(b[1] - a[1] for a, b in zip(s0, s1, strict=True)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/three_balls.yaml")
    ap.add_argument("--size", type=int, default=200)
    ap.add_argument("--spp", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--omegas", default="0,0.25,0.5,1")
    ap.add_argument("--out", default=str(ROOT / "docs" / "parallel.md"))
    args = ap.parse_args()
    os.chdir(ROOT)
    lines = [f"    .venv/bin/python benchmarks/parallel.py --config {args.config} "
             f"--size {args.size} --spp {args.spp} --repeats {args.repeats} "
             f"--omegas {args.omegas}", ""]
    load0 = os.getloadavg()
    probe0 = machine_probe()

    # warm-up: numba kernels loaded (or compiled into the cache) before anything is timed
    render(_config(args.config, 16, 2, ["executor.type=serial"])[0])

    # 1 + 2: speed-up and dask overhead
    runs = {}
    ref = None
    for label, ex in [("process, 1 worker", ["executor.type=process", "executor.workers=1"]),
                      ("process, 2 workers", ["executor.type=process", "executor.workers=2"]),
                      ("dask LocalCluster, 2 workers", ["executor.type=dask",
                                                        "executor.workers=2"])]:
        cfg, _ = _config(args.config, args.size, args.spp, ex)
        wall, stats, buf, cpu = _run(cfg, args.repeats)
        if ref is None:
            ref = (config_hash(cfg), buf)
        identical = config_hash(cfg) == ref[0] and np.array_equal(buf, ref[1]) \
            and buf.tobytes() == ref[1].tobytes()
        runs[label] = (wall, stats, identical, cpu)
        print(f"{label}: {wall:.2f} s", flush=True)
    s1 = runs["process, 1 worker"]
    s2 = runs["process, 2 workers"]
    sd = runs["dask LocalCluster, 2 workers"]
    st = s1[1]
    lines += [f"Scene `{args.config}` at {args.size}x{args.size}, {args.spp} spp "
              f"(N_T = {st['N_T']}), kdpar sampler, {st['tasks']} subspaces "
              f"(N_Delta), oracle `{st['oracle']}`, dimensions {'/'.join(st['dimensions'])}; "
              f"best of {args.repeats}; seed {st['seed']} (the config's); {os.cpu_count()} cores"
              f"{', ' + platform.processor() if platform.processor() else ''}; "
              f"load average before: {load0[0]:.2f} (measured, `os.getloadavg`).", "",
              "| executor | wall s | task stage s | sum of task walls s | CPU s (all "
              "processes) | cores obtained | speed-up (wall) | speed-up (tasks) | "
              "peak RSS tree MiB | peak RSS worker MiB | bit-identical |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, (wall, stats, same, cpu) in runs.items():
        lines.append(f"| {label} | {wall:.2f} | {stats['stages_s']['tasks']:.2f} | "
                     f"{stats['stages_s']['task_cpu']:.2f} | {cpu:.2f} | {cpu / wall:.2f} | "
                     f"{s1[0] / wall:.2f}x | "
                     f"{s1[1]['stages_s']['tasks'] / stats['stages_s']['tasks']:.2f}x | "
                     f"{stats['peak_rss_mb']:.0f} | {stats['peak_rss_worker_mb']:.0f} | "
                     f"{'yes' if same else 'NO'} |")
    stage = {}
    for n in (1, 2):
        cfg, _ = _config(args.config, args.size, args.spp, ["executor.type=process"])
        stage[n] = task_stage(cfg, n)
        print(f"task stage, {n} worker(s): {stage[n][0]:.2f} s", flush=True)
    lines += ["", "The task stage alone (all tasks on a started, warmed pool; per-worker "
              "times from /proc/PID/schedstat; 'waiting' is time a worker was runnable but "
              "the cores were held by other programs):", "",
              "| workers | wall s | on-CPU s (sum) | waiting s (sum) | speed-up |",
              "|---|---|---|---|---|"]
    for n, (wall, on, wait) in stage.items():
        lines.append(f"| {n} | {wall:.2f} | {on:.2f} | {wait:.2f} | "
                     f"{stage[1][0] / wall:.2f}x |")
    probe1 = machine_probe()
    lines += ["", f"Machine probe (two CPU-bound Python processes against one, the speed-up "
              f"the machine offered): {probe0:.2f}x before, {probe1:.2f}x after; load average "
              f"after: {os.getloadavg()[0]:.2f}.",
              "", f"Speed-up of 2 workers over 1: **{s1[0] / s2[0]:.2f}x** wall, "
              f"{s1[1]['stages_s']['tasks'] / s2[1]['stages_s']['tasks']:.2f}x on the task "
              f"stage. Dask LocalCluster vs the process pool (2 workers each): "
              f"**{sd[0] / s2[0]:.2f}x** the wall time ({sd[0] - s2[0]:+.2f} s, cluster start "
              "and shutdown included).", ""]

    # 3: memory vs omega
    lines += ["Peak memory vs omega (process pool, 2 workers; `sampler.M_c` = N_T / 16 so "
              "that eq. 1 spreads N_Delta over the range, `sampler.min_subspaces=1`; the "
              "N_I >= 1 % N_T clamp keeps N_Delta >= N_T / 100 / U_Omega at small omega; "
              "the last row is one subspace (omega = 0 and `sampler.initial_fraction_min=0`"
              ": N_I = U_Omega), the single-tree render of the same N_T):", "",
              "Peak RSS is measured (VmHWM, stats.json); the data memory is computed from "
              "the largest subspace's counts (real + fake samples, 2 x leaves nodes) at the "
              "per-sample and per-node sizes of `KdparParams.memory_estimate`, not measured.",
              "", "| omega | N_Delta | peak RSS tree MiB (measured) | peak RSS worker MiB "
              "(measured) | data memory of the largest subspace MiB (computed) |",
              "|---|---|---|---|---|"]
    n_t = args.size * args.size * args.spp
    rows = [(float(w), []) for w in args.omegas.split(",")]
    rows.append((0.0, ["sampler.initial_fraction_min=0"]))
    for omega, more in rows:
        cfg, _ = _config(args.config, args.size, args.spp,
                         ["executor.type=process", "executor.workers=2"],
                         [f"sampler.omega={omega}", f"sampler.M_c={n_t / 16}",
                          "sampler.min_subspaces=1", *more])
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            r = render(cfg, checkpoint=Path(tmp))  # the checkpoint keeps per-task stats
            wall = time.perf_counter() - t0
            done = Checkpoint(Path(tmp), config_hash(cfg)).load_results(set(range(10**6)))
        per_task = [res.stats for res in done.values()]
        data = _data_mb(per_task, len(r.stats["dimensions"]), cfg.sampler.refine_capacity)
        label = f"{omega:g} (single subspace)" if more else f"{omega:g}"
        lines.append(f"| {label} | {r.stats['tasks']} | {r.stats['peak_rss_mb']:.0f} | "
                     f"{r.stats['peak_rss_worker_mb']:.0f} | {data:.2f} |")
        print(f"omega {omega}: {r.stats['tasks']} subspaces, {wall:.1f} s", flush=True)
    out = Path(args.out)
    out.write_text(_doc(out.read_text() if out.exists() else "", lines))
    print(f"wrote {out}")


START, END = "<!-- benchmark:start -->", "<!-- benchmark:end -->"


def _doc(text: str, lines: list[str]) -> str:
    """``text`` with its measured section (between the markers) replaced by ``lines``."""
    block = "\n".join([START, *lines, END])
    if START in text and END in text:
        return re.sub(re.escape(START) + ".*?" + re.escape(END), lambda _: block, text,
                      flags=re.S)
    return text + ("\n" if text else "") + block + "\n"


if __name__ == "__main__":
    main()
