"""The film: sub-images (task results) combined in a fixed order into the final image.

Channels are added in task-id order, so floating-point sums are the same whatever order
tasks finished in. The final radiance of a pixel is ``rgb / weight`` (0 where no sample
landed), and depth likewise ``depth / depth_weight`` (``inf`` where none).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kdpar.samplers.base import TaskResult


@dataclass
class Film:
    """The combined accumulation buffers of a render, ``(height, width[, 3])``."""

    width: int
    height: int
    channels: dict[str, np.ndarray] = field(default_factory=dict)

    def add(self, result: TaskResult) -> None:
        y0, y1, x0, x1 = result.window
        for name, value in result.channels.items():
            buf = self.channels.get(name)
            if buf is None:
                shape = (self.height, self.width) + value.shape[2:]
                fill = -np.inf if name in result.max_channels else 0.0
                buf = self.channels[name] = np.full(shape, fill, dtype=np.float64)
            if name in result.max_channels:
                np.maximum(buf[y0:y1, x0:x1], value, out=buf[y0:y1, x0:x1])
            else:
                buf[y0:y1, x0:x1] += value

    def image(self) -> np.ndarray:
        """Linear RGB ``(height, width, 3)`` float64."""
        rgb = self.channels.get("rgb")
        if rgb is None:
            return np.zeros((self.height, self.width, 3))
        w = self.channels["weight"][..., None]
        return np.divide(rgb, w, out=np.zeros_like(rgb), where=w > 0)

    def aovs(self) -> dict[str, np.ndarray]:
        """Per-pixel AOVs: ``spp``, ``Z`` (when depth was gathered) and sampler AOVs."""
        out: dict[str, np.ndarray] = {}
        for name, buf in self.channels.items():
            if name in ("rgb", "weight", "depth", "depth_weight"):
                continue
            out[name] = np.where(np.isfinite(buf), buf, 0.0)
        if "depth" in self.channels:
            w = self.channels["depth_weight"]
            out["Z"] = np.divide(self.channels["depth"], w, out=np.full_like(w, np.inf),
                                 where=w > 0)
        return out


def combine(width: int, height: int, results: list[TaskResult]) -> Film:
    """Add ``results`` into a film in task-id order."""
    film = Film(width, height)
    for res in sorted(results, key=lambda r: r.id):
        film.add(res)
    return film
