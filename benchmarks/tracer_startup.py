"""Where a worker's start-up goes with the analytic oracle: imports, scene parse, mesh
load, BVH build (with the triangle records), the mesh records' disk cache (its key and
its load or write), the rest of the flatten, and the first evaluation (numba loading the
tracer's compiled kernels from its on-disk cache). "numba start" is the first cached
kernel numba loads (a tiny one): its runtime's own start-up, paid once per process. A
mesh that comes from the records cache (:mod:`oracles.analytic.meshrecords`) is neither
loaded nor built: its mesh and BVH columns are 0.

    .venv/bin/python benchmarks/tracer_startup.py [--runs 5]

Each run is a fresh Python process (as a worker is), with numba's cache and the
generated-mesh cache already warm (a first run fills them and is not counted); the
figures are the median over the runs of wall seconds per stage. The results replace the
section between the ``startup`` markers of ``docs/tracer.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENES = {"quickstart": (256, 192), "three_balls": (400, 400), "billiards": (1024, 1024),
          "street": (1024, 1024), "dragon_dof": (300, 300)}
STAGES = ["import", "numba", "scene", "mesh", "bvh", "records", "flatten_rest", "first_eval"]
# the caches a run uses: none, the BVH's only, the BVH's and the mesh records'
CACHES = {"none": "0", "bvh": "1", "all": "2"}

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
from oracles.analytic import _kernels, bvh, meshrecords, oracle, scene
t_import = time.perf_counter() - t0
t = time.perf_counter()
_kernels.max3(1.0, 2.0, 3.0)  # numba's own start: the first cached kernel it loads
t_numba = time.perf_counter() - t
spent = {"mesh": 0.0, "bvh": 0.0, "cached_records": 0.0}

def timed(name, fn):
    def wrapper(*a, **k):
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            spent[name] += time.perf_counter() - t
    return wrapper

oracle.mesh_triangles = timed("mesh", oracle.mesh_triangles)
bvh.mesh_records = timed("bvh", bvh.mesh_records)
oracle.cached_records = timed("cached_records", oracle.cached_records)
path, w, h, caches = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
if caches == "0":
    bvh.CACHE_MIN_TRIANGLES = 1 << 62
if caches in ("0", "1"):
    meshrecords.load = lambda key: None
    meshrecords.save = lambda key, rows, nodes: None
t = time.perf_counter()
scene.read_scene(path)
t_scene = time.perf_counter() - t
t = time.perf_counter()
orc = oracle.AnalyticOracle(path, w, h, oracle.AnalyticParams())
t_build = time.perf_counter() - t
t = time.perf_counter()
orc.evaluate(np.full((1, len(orc.dimensions)), 0.5))
t_eval = time.perf_counter() - t
# the oracle parses the scene once more itself: count that in "scene", not in flatten
print(json.dumps({"import": t_import, "numba": t_numba, "scene": t_scene, "mesh": spent["mesh"],
                  "bvh": spent["bvh"],
                  "records": spent["cached_records"] - spent["mesh"] - spent["bvh"],
                  "flatten_rest": t_build - t_scene - spent["cached_records"],
                  "first_eval": t_eval, "total": time.perf_counter() - t0}))
"""


def run_once(name: str, w: int, h: int, caches: str = "all") -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(ROOT / "scenes" / f"{name}.yaml"),
                          str(w), str(h), CACHES[caches]], capture_output=True,
                         text=True, check=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def report(rows: dict[str, list[dict]], runs: int) -> str:
    load = os.getloadavg()
    lines = [f"Measured by `.venv/bin/python benchmarks/tracer_startup.py --runs {runs}`: "
             f"a fresh process per run, numba and mesh caches warm, median of {runs} runs, "
             f"wall seconds, load average {load[0]:.1f} / {load[1]:.1f} (1 / 5 min) on "
             f"{os.cpu_count()} CPUs.", "",
             "| scene | import | numba start | scene parse | mesh load | BVH build | "
             "records cache | rest of flatten | first evaluate | total |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, samples in rows.items():
        med = {k: max(0.0, statistics.median(s[k] for s in samples))
               for k in [*STAGES, "total"]}  # "rest of flatten" is a difference: >= 0
        lines.append(f"| {name} | " + " | ".join(f"{med[k]:.3f}" for k in STAGES)
                     + f" | {med['total']:.3f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    rows: dict[str, list[dict]] = {}
    for name, (w, h) in SCENES.items():
        run_once(name, w, h)  # fills the caches
        rows[name] = [run_once(name, w, h) for _ in range(args.runs)]
    # the meshes' disk caches off, the BVH's only, both: alternating (all in this run)
    runs: dict[str, list[dict]] = {k: [] for k in CACHES}
    for _ in range(args.runs):
        for caches in CACHES:
            runs[caches].append(run_once("dragon_dof", *SCENES["dragon_dof"], caches))
    rows["dragon_dof, BVH built (no cache)"] = runs["none"]
    rows["dragon_dof, BVH from its disk cache, records built"] = runs["bvh"]
    rows["dragon_dof, records from their disk cache"] = runs["all"]
    text = report(rows, args.runs)
    print(text)
    if not args.no_write:
        from tracer import replace_doc_block  # benchmarks/tracer.py, beside this script

        replace_doc_block("startup", text)


if __name__ == "__main__":
    main()
