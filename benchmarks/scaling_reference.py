"""Issue 13's scaling target against what this machine gives two processes -> docs/.

The target is the whole command's wall time of one render on 2 workers against 1. On this
2-vCPU virtual machine two busy processes do not always get two cores' worth of work done:
two CPU-bound Python loops side by side took 2.24-3.43 s of CPU each, one alone 2.15-2.73 s
(six alternations, 2026-12-25 06:37), and ``machine_probe`` of benchmarks/parallel.py reads
1.7-2.0x from hour to hour. So each round this script runs, in turn,

- ``two``: the render on 2 workers (the target's numerator);
- ``one``: the same render on 1 worker (its denominator);
- ``pair``: two copies of the 1-worker render at the same time, into two folders.

``one / two`` is the speed-up the target asks for. ``2 one / pair`` is the machine's
*reference* rate: how much faster it did this same work with both cores busy than with
one, serial parts included (each copy's start, plan and write overlap the other copy's).
It is not a strict bound (the pair holds two copies of everything in memory and runs four
processes and two fork servers; a 2-worker render can do a little better), but a
speed-up near it says the rest of the gap to 2x is the machine's, not the pool's. Every
image of a run is checked identical (the render is a pure function of config and seed,
for any worker count).

    .venv/bin/python benchmarks/scaling_reference.py [--config configs/billiards.yaml]
        [--size 1024] [--spp 8] [--rounds 3]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from parallel import machine_probe  # noqa: E402


def _command(config: str, size: int, spp: int, workers: int, out: Path) -> list[str]:
    return [sys.executable, "-m", "kdpar", "render", config, "--quiet", "--force",
            "--set", f"image.width={size}", "--set", f"image.height={size}",
            "--set", f"samples.spp={spp}", "--set", "sampler.type=kdpar",
            "--set", "executor.type=process", "--set", f"executor.workers={workers}",
            "-o", str(out)]


def _digest(out: Path) -> str:
    """The hash of the linear image's pixels (the EXR's RGB, float32)."""
    from kdpar.io.exr import read_exr

    rgb, _, _ = read_exr(out / "image.exr")
    return hashlib.sha256(np.ascontiguousarray(rgb).tobytes()).hexdigest()[:16]


def _task_cpu(out: Path) -> float:
    """The seconds of the render's tasks, summed over its workers (``stages_s.task_cpu``)."""
    return float(json.loads((out / "stats.json").read_text())["stages_s"]["task_cpu"])


def _run(commands: list[list[str]]) -> float:
    """Wall seconds until every command (started together) has ended."""
    t0 = time.perf_counter()
    procs = [subprocess.Popen(c, cwd=ROOT) for c in commands]
    codes = [p.wait() for p in procs]
    wall = time.perf_counter() - t0
    if any(codes):
        raise SystemExit(f"a render failed (exit codes {codes}): {commands[0]}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/billiards.yaml")
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--spp", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="kdpar-scaling-"))
    outs = {k: tmp / k for k in ("two", "one", "pair_a", "pair_b")}
    walls: dict[str, list[float]] = {"two": [], "one": [], "pair": []}
    cpu: dict[str, list[float]] = {"two": [], "one": [], "pair": []}
    digests = set()
    load0, probe0 = os.getloadavg()[0], machine_probe()
    start = time.strftime("%H:%M", time.gmtime())
    for _ in range(a.rounds):
        walls["two"].append(_run([_command(a.config, a.size, a.spp, 2, outs["two"])]))
        walls["one"].append(_run([_command(a.config, a.size, a.spp, 1, outs["one"])]))
        walls["pair"].append(_run([_command(a.config, a.size, a.spp, 1, outs["pair_a"]),
                                   _command(a.config, a.size, a.spp, 1, outs["pair_b"])]))
        digests |= {_digest(o) for o in outs.values()}
        cpu["two"].append(_task_cpu(outs["two"]))
        cpu["one"].append(_task_cpu(outs["one"]))
        cpu["pair"] += [_task_cpu(outs["pair_a"]), _task_cpu(outs["pair_b"])]
    end = time.strftime("%H:%M", time.gmtime())
    load1, probe1 = os.getloadavg()[0], machine_probe()
    med = {k: float(np.median(v)) for k, v in walls.items()}
    speedup = med["one"] / med["two"]
    reference = 2.0 * med["one"] / med["pair"]
    print(f"command: benchmarks/scaling_reference.py --config {a.config} --size {a.size} "
          f"--spp {a.spp} --rounds {a.rounds}")
    print(f"{start}-{end} UTC, load {load0:.2f} -> {load1:.2f}, probe (two Python loops "
          f"against one) {probe0:.2f}x -> {probe1:.2f}x")
    for k, v in walls.items():
        print(f"{k:5s} wall s: median {med[k]:6.2f}  (" + ", ".join(f"{x:.2f}" for x in v)
              + ")")
    print("task s summed over the workers (stats.json stages_s.task_cpu): " + "; ".join(
        f"{k} median {np.median(v):.2f} (" + ", ".join(f"{x:.2f}" for x in v) + ")"
        for k, v in cpu.items()))
    per = [o / t for o, t in zip(walls["one"], walls["two"], strict=True)]
    ref = [2 * o / p for o, p in zip(walls["one"], walls["pair"], strict=True)]
    print(f"speed-up one / two   {speedup:.2f}x  (per round "
          + ", ".join(f"{x:.2f}" for x in per) + ")")
    print(f"reference 2 one / pair {reference:.2f}x  (per round "
          + ", ".join(f"{x:.2f}" for x in ref) + ")")
    print(f"speed-up / reference  {speedup / reference:.2f}")
    print("images identical: " + ("yes" if len(digests) == 1 else f"NO ({len(digests)})"))
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
