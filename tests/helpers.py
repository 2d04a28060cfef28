"""Building configs for tests without YAML files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from kdpar.config.load import validate_config


def function_config(name: str, width: int = 16, height: int = 16, spp: int = 4,
                    sampler: str | dict = "sobol", seed: int = 0,
                    out: Path | str = "/tmp/kdpar-test", **oracle: Any):
    """A validated config rendering the closed-form integrand ``name``."""
    sampler_block = {"type": sampler} if isinstance(sampler, str) else dict(sampler)
    raw = {
        "oracle": {"type": "function", "name": name, **oracle},
        "image": {"width": width, "height": height},
        "samples": {"spp": spp},
        "sampler": sampler_block,
        "executor": {"type": "serial"},
        "output": {"dir": str(out)},
        "seed": seed,
    }
    return validate_config(raw)
