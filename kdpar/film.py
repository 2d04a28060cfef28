"""The film: sub-images (task results) combined in a fixed order into the final image.

Channels are added in task-id order, so floating-point sums are the same whatever order
tasks finished in. The final radiance of a pixel is ``rgb / weight`` (0 where no sample
landed), and depth likewise ``depth / depth_weight`` (``inf`` where none: the primary
ray missed everything, or no sample carried depth).

Nothing non-finite reaches the files unseen: a NaN or infinite value in the radiance or
an AOV (or NaN in ``Z``) is written as 0 (``Z``: ``inf``) and counted per channel in
:attr:`Film.nonfinite` (stats.json ``nonfinite_aovs``; the CLI warns). A channel combined
by maximum (``max_channels``, e.g. the kdpar sampler's ``subspace``) starts at ``-inf``;
a pixel no task covered gets the marker ``-1`` there, which no valid id equals.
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
    max_channels: set[str] = field(default_factory=set)
    nonfinite: dict[str, int] = field(default_factory=dict)

    def reserve(self, result: TaskResult) -> None:
        """Make (and so touch) the buffers of ``result``'s channels now, before any is added:
        the render calls it as results arrive, while this process waits for the workers
        (1 M pixels, 7 channels: 0.45-0.6 s of first page touches on this VM, which
        ``combine`` paid after the last task)."""
        for name, value in result.channels.items():
            if name not in self.channels:
                shape = (self.height, self.width) + value.shape[2:]
                fill = -np.inf if name in result.max_channels else 0.0
                self.channels[name] = np.full(shape, fill, dtype=np.float64)

    def add(self, result: TaskResult) -> None:
        y0, y1, x0, x1 = result.window
        self.max_channels.update(result.max_channels)
        self.reserve(result)
        for name, value in result.channels.items():
            buf = self.channels[name]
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
        with np.errstate(invalid="ignore", over="ignore"):
            image = np.divide(rgb, w, out=np.zeros_like(rgb), where=w > 0)
        return self._finite("rgb", image, 0.0)

    def aovs(self) -> dict[str, np.ndarray]:
        """Per-pixel AOVs: ``spp``, ``Z`` (when depth was gathered) and sampler AOVs."""
        out: dict[str, np.ndarray] = {}
        for name, buf in self.channels.items():
            if name in ("rgb", "weight", "depth", "depth_weight"):
                continue
            if name in self.max_channels:
                uncovered = buf == -np.inf
                buf = np.where(uncovered, -1.0, buf)         # "no task covered it"
            out[name] = self._finite(name, buf, 0.0)
        if "depth" in self.channels:
            w = self.channels["depth_weight"]
            with np.errstate(invalid="ignore", over="ignore"):
                z = np.divide(self.channels["depth"], w, out=np.full_like(w, np.inf),
                              where=w > 0)
            bad = np.isnan(z)
            if bad.any():
                self.nonfinite["Z"] = int(bad.sum())
                z = np.where(bad, np.inf, z)
            out["Z"] = z
        return out

    def _finite(self, name: str, buf: np.ndarray, fill: float) -> np.ndarray:
        """``buf`` with its non-finite values replaced by ``fill`` and counted."""
        bad = ~np.isfinite(buf)
        if not bad.any():
            return buf
        self.nonfinite[name] = int(bad.any(axis=-1).sum()) if name == "rgb" else int(bad.sum())
        return np.where(bad, fill, buf)


def combine(width: int, height: int, results: list[TaskResult], film: Film | None = None
            ) -> Film:
    """Add ``results`` into a film in task-id order (into ``film``, an empty one whose
    buffers :meth:`Film.reserve` may have made, when given)."""
    film = Film(width, height) if film is None else film
    for res in sorted(results, key=lambda r: r.id):
        film.add(res)
    return film
