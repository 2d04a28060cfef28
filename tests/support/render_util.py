"""Small renders for the parallel and checkpoint tests, and their pixel buffers."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from kdpar.config.load import validate_config
from kdpar.io.exr import read_exr
from kdpar.render import render, write_outputs

# 64 x 64 at 256 spp: four sobol row bands of 2^18 samples (kdpar.samplers.bands)
WIDTH, HEIGHT, SPP = 64, 64, 256


def raw_config(out: Path, executor: dict | None = None, sampler: str | dict = "sobol",
               oracle: str = "function", name: str = "disc", **extra: Any) -> dict:
    return {
        "oracle": {"type": oracle, "name": name},
        "image": {"width": WIDTH, "height": HEIGHT},
        "samples": {"spp": SPP},
        "sampler": {"type": sampler} if isinstance(sampler, str) else dict(sampler),
        "executor": executor or {"type": "serial"},
        "output": {"dir": str(out)},
        "seed": 3,
        **extra,
    }


def make_config(out: Path, **kw: Any):
    return validate_config(raw_config(out, **kw))


def render_to(cfg, out: Path, **kw: Any) -> tuple[np.ndarray, np.ndarray, dict]:
    """Render ``cfg`` into ``out``: the float64 radiance buffer, the EXR's RGB, stats."""
    result = render(cfg, **kw)
    write_outputs(result, out)
    rgb, _, _ = read_exr(out / "image.exr")
    return result.film.channels["rgb"].copy(), rgb, result.stats


def assert_bit_identical(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes()


def serial_and_pool_agree(cfg, tmp: Path) -> tuple[dict, dict]:
    """Render ``cfg`` on its executor and on a process pool of 2: the radiance buffers and
    the EXRs must be bit-identical. Returns both renders' stats."""
    from kdpar.executors.process import ProcessParams

    buf, exr, stats = render_to(cfg, tmp / "s")
    buf2, exr2, stats2 = render_to(cfg.replace(executor=ProcessParams(type="process",
                                                                      workers=2)), tmp / "p")
    assert_bit_identical(buf, buf2)
    assert_bit_identical(exr, exr2)
    return stats, stats2
