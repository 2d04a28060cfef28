"""A rough memory estimate for ``kdpar info``: film buffers plus the sampler's own needs."""

from __future__ import annotations

from kdpar import registry
from kdpar.config import Config


def estimate_memory_bytes(config: Config, d: int) -> int:
    """Bytes the render will hold at its peak, roughly (not counting the interpreter)."""
    pixels = config.image.width * config.image.height
    film = pixels * (3 + 4) * 8 * 2          # accumulation buffers and the final image
    sampler = registry.get("sampler", config.sampler.type)
    per_sampler = getattr(sampler.params, "memory_estimate", None)
    if per_sampler is not None:
        return film + int(per_sampler(config, d))
    batch = getattr(config.sampler, "batch_size", 65536)
    return film + batch * (d + 3 + 4) * 8 * 4   # a batch of points, values, temporaries
