"""The oracle protocol: what computes the radiance of a batch of sample points.

An oracle declares its dimensions (ordered names from :data:`kdpar.dims.ALL_DIMENSIONS`,
only those the scene really has) and evaluates a batch: points ``(n, D)`` float64 in
``[0, 1]^D`` in, :class:`OracleResult` out. It is built from its config inside each worker
(it crosses process boundaries as config, never as a live object) and closed when done.

Like pbrt-v4's sampler interface, the protocol is deliberately small.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class OracleResult:
    """What an oracle returns for a batch of ``n`` points.

    ``rgb`` is ``(n, 3)`` float64 linear radiance. ``depth`` ``(n,)`` is the distance to the
    first hit (``inf`` for a miss) and ``velocity`` ``(n, 3)`` holds dx/dt and dy/dt in pixels
    per unit shutter time and d(depth)/dt; both are ``None`` unless asked for and available.
    """

    rgb: np.ndarray
    depth: np.ndarray | None = None
    velocity: np.ndarray | None = None


@runtime_checkable
class Oracle(Protocol):
    """Evaluates radiance at points of the sample space."""

    @property
    def dimensions(self) -> tuple[str, ...]:
        """Ordered names of the active dimensions."""
        ...

    @property
    def provides_aux(self) -> bool:
        """Whether :meth:`evaluate` can return depth and velocity."""
        ...

    def evaluate(self, points: np.ndarray, want_aux: bool = False) -> OracleResult:
        """Radiance (and, when ``want_aux``, depth and velocity) at ``points`` ``(n, D)``."""
        ...

    def referenced_files(self) -> list[Path]:
        """Files other than the scene whose bytes determine the image (meshes, textures)."""
        ...

    def close(self) -> None:
        """Release external resources (processes, temporary folders)."""
        ...


@runtime_checkable
class ExactOracle(Oracle, Protocol):
    """An oracle whose exact per-pixel image is known in closed form."""

    def exact_image(self, width: int, height: int) -> np.ndarray:
        """The exact ``(height, width, 3)`` pixel integrals (means over each pixel's column)."""
        ...
