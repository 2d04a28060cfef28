"""The bit-identity corpus: hashes of the image and AOV buffers of a fixed set of renders.

A change that must not move a bit (a refactor, a faster kernel) is checked by writing the
corpus before it and checking it after::

    .venv/bin/python benchmarks/bit_corpus.py make /tmp/before.json      # at the old revision
    .venv/bin/python benchmarks/bit_corpus.py check /tmp/before.json     # at the new one
    .venv/bin/python benchmarks/bit_corpus.py big /tmp/big.json          # writes, or checks

``make`` / ``check``: the bundled scenes and the closed-form integrands at 32 x 32, 4 spp
and 48 x 48, 16 spp, serial, every sampler on a few of them (the paper preset too) and the
first four elsewhere (168 renders; 3 minutes on the 2-core machine of docs/ when numba
compiles, under a minute warm).
``big``: six multi-subspace renders on a process pool of 2 workers (the prelude, the
replan and the final tasks all run), 12 s; it writes the file if it does not exist and
compares with it if it does. Exit status 1 when a hash differs.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import config  # noqa: E402  (also puts the repository on sys.path)

from kdpar.config.load import load_config  # noqa: E402
from kdpar.render import render  # noqa: E402

SCENES = ["three_balls", "billiards", "dragon_dof", "street", "quickstart", "seven_d",
          "soft_light", "mesh_checker"]
FUNCTIONS = ["disc", "gaussian", "edge", "moving_edge", "defocused_edge", "soft_shadow",
             "spike", "moving_defocused_edge", "blurred_shadow"]
SAMPLERS: list[dict[str, Any]] = [
    {"type": "kdpar"}, {"type": "sobol"}, {"type": "pixel_adaptive"}, {"type": "random"},
    {"type": "kdpar", "preset": "paper"}, {"type": "mitchell"}, {"type": "mdas"},
    {"type": "stratified"}]
EVERY_SAMPLER = {"three_balls", "edge", "seven_d", "soft_shadow"}
SIZES = [(32, 4), (48, 16)]
BIG = [("billiards", 160, 8), ("billiards", 512, 4), ("three_balls", 128, 8),
       ("three_balls", 400, 8), ("spike", 96, 16), ("dragon_dof", 96, 8)]


def _digest(name: str, size: int, spp: int, sampler: dict[str, Any],
            executor: list[tuple[str, Any]]) -> str:
    sets = [("image.width", size), ("image.height", size), ("samples.spp", spp),
            ("sampler", sampler), ("output.dir", "/tmp/kdpar-bit-corpus"), *executor]
    cfg = load_config(config(name), sets)
    res = render(cfg)
    h = hashlib.sha256(np.ascontiguousarray(res.image).tobytes())
    for key in sorted(res.aovs):
        h.update(key.encode())
        h.update(np.ascontiguousarray(res.aovs[key]).tobytes())
    return h.hexdigest()


def _cases(mode: str) -> list[tuple[str, str, int, int, dict[str, Any], list]]:
    if mode == "big":
        pool = [("executor", {"type": "process", "workers": 2})]
        return [(f"{n}/{s}/{p}/kdpar/2w", n, s, p, {"type": "kdpar"}, pool) for n, s, p in BIG]
    serial = [("executor", {"type": "serial"})]
    cases = []
    for name in SCENES + FUNCTIONS:
        samplers = SAMPLERS if name in EVERY_SAMPLER else SAMPLERS[:4]
        for size, spp in SIZES:
            for smp in samplers:
                tag = smp["type"] + ("/" + smp["preset"] if "preset" in smp else "")
                cases.append((f"{name}/{size}/{spp}/{tag}", name, size, spp, smp, serial))
    return cases


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("make", "check", "big"):
        sys.stderr.write(__doc__ or "")
        return 2
    mode, path = argv[0], Path(argv[1])
    old = json.loads(path.read_text()) if mode != "make" and path.exists() else None
    new, bad = {}, 0
    for key, name, size, spp, smp, ex in _cases(mode):
        new[key] = _digest(name, size, spp, smp, ex)
        if old is not None and old.get(key) != new[key]:
            bad += 1
            sys.stdout.write(f"DIFFERS {key}\n")
    if old is None:
        path.write_text(json.dumps(new, indent=1, sort_keys=True))
        sys.stdout.write(f"wrote {len(new)} hashes to {path}\n")
    else:
        sys.stdout.write(f"{len(new)} renders, {bad} differ from {path}\n")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
