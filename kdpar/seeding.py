"""Keyed random streams: every stream is a pure function of (seed, purpose, key).

A render draws from ``stream(seed, RENDER, task_id)``; a reference from the independent
purpose ``REFERENCE``; so a reference never shares a render's randomness (nor a Sobol
render's scrambling). Streams are Philox counter-based generators seeded through
``SeedSequence``, so the order in which tasks run does not matter.
"""

from __future__ import annotations

import numpy as np

RENDER = 0x6B647231          # "kdr1"
REFERENCE = 0x72656631       # "ref1"
PREPARE = 0x70726570         # "prep"


def stream(seed: int, purpose: int, *key: int) -> np.random.Generator:
    """The generator for ``key`` under ``purpose`` of the render seeded with ``seed``."""
    ss = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(seed) >> 32, purpose, *map(int, key)])
    return np.random.Generator(np.random.Philox(ss))


def key32(seed: int, purpose: int, *key: int) -> int:
    """A 32-bit hash of (seed, purpose, key), for hash-based scrambling."""
    ss = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(seed) >> 32, purpose, *map(int, key)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])
