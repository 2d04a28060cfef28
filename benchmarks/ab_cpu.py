"""A/B of two whole commands: wall time and the machine's busy CPU per run, alternating.

    .venv/bin/python benchmarks/ab_cpu.py N "COMMAND A" "COMMAND B"

Runs one warm-up of each, then N pairs A B A B ... (each command through the shell, its
output discarded), and prints each pair and the medians with the range of the pairs'
ratios. CPU is the system-wide busy time from ``/proc/stat`` (user, nice, system, irq,
softirq) over the run, so it counts the process pool's workers, which are the fork
server's children and so missing from the command's own accounting (``farm-bench``'s
``cpu``). Meaningful only with nothing else running (docs/sampler_overhead.md, round 13).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

TICKS = 100.0    # USER_HZ: /proc/stat's unit


def busy_s() -> float:
    """Seconds of busy CPU, all cores, since boot."""
    with open("/proc/stat") as f:
        fields = [int(v) for v in f.readline().split()[1:]]
    return (fields[0] + fields[1] + fields[2] + fields[5] + fields[6]) / TICKS


def run(command: str) -> tuple[float, float]:
    """(wall s, busy CPU s) of one run of ``command``."""
    c0, t0 = busy_s(), time.perf_counter()
    subprocess.run(command, shell=True, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    wall, cpu = time.perf_counter() - t0, busy_s() - c0
    time.sleep(0.5)
    return wall, cpu


def main() -> None:
    n, a, b = int(sys.argv[1]), sys.argv[2], sys.argv[3]
    run(a)
    run(b)
    runs_a: list[tuple[float, float]] = []
    runs_b: list[tuple[float, float]] = []
    for i in range(n):
        runs_a.append(run(a))
        runs_b.append(run(b))
        print(f"pair {i}: A wall {runs_a[-1][0]:.2f} cpu {runs_a[-1][1]:.2f} | "
              f"B wall {runs_b[-1][0]:.2f} cpu {runs_b[-1][1]:.2f}", flush=True)
    for name, k in (("wall", 0), ("cpu", 1)):
        xa = [r[k] for r in runs_a]
        xb = [r[k] for r in runs_b]
        q = [x / y if y > 0 else float("nan") for x, y in zip(xa, xb, strict=True)]
        print(f"{name}: A median {statistics.median(xa):.2f} [{min(xa):.2f}, {max(xa):.2f}]  "
              f"B median {statistics.median(xb):.2f} [{min(xb):.2f}, {max(xb):.2f}]  "
              f"A/B median {statistics.median(q):.3f} [{min(q):.3f}, {max(q):.3f}]")


if __name__ == "__main__":
    main()
