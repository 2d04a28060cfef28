"""The oracle protocol: what computes the radiance of a batch of sample points.

An oracle declares its dimensions (ordered names from :data:`kdpar.dims.ALL_DIMENSIONS`,
only those the scene really has) and evaluates a batch: points ``(n, D)`` float64 in
``[0, 1]^D`` in, :class:`OracleResult` out. It is built from its config inside each worker
(it crosses process boundaries as config, never as a live object) and closed when done.

Like pbrt-v4's sampler interface, the protocol is deliberately small.

Optional extension (not part of :class:`Oracle`; samplers must work without it): an oracle
with a thin-lens camera may expose a ``camera_info`` property returning a
:class:`CameraInfo`. The kdpar sampler reads it for eq. 7 (F_dep) and for the lens part of
the sheared reconstruction (§6.2); without it F_dep is 1 and only the time shear is done.

Three more optional extensions, read with ``getattr`` and a default:

* ``preferred_batch_size`` (int): the number of points per :meth:`Oracle.evaluate` call
  the oracle evaluates most efficiently (an external program with a fixed cost per call,
  such as POV-Ray, wants few large batches). When the config sets no
  ``sampler.batch_size``, the render gives it to a sampler that has that parameter
  (:mod:`kdpar.preferred_batch`);
* ``notes`` (list of str): what the oracle models and how (which dimensions and why, what
  it leaves out); ``kdpar info`` prints them;
* ``jitted_evaluator()``: ``(kernel, args)`` or None, for callers that stay inside numba.
  ``kernel(points, *args, want_aux)`` is a numba-compiled batch kernel returning ``(rgb,
  depth, velocity)`` arrays, exactly what :meth:`Oracle.evaluate` computes (depth ``inf``
  and velocity 0 without ``want_aux``). The embedded tracer and the closed-form functions
  expose one; a wrapper that must see every batch hides it (``oracle.cost_us``), and a
  subclass that overrides ``evaluate`` returns None. kdpar's samplers do not call it: a
  cached numba function cannot take a kernel as an argument (numba keys its cache on the
  dispatcher object, so every process compiled it again), so their loops call
  :meth:`Oracle.evaluate` once a batch (:mod:`kdpar.samplers.kdpar._rounds`).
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


@dataclass(frozen=True)
class CameraInfo:
    """The thin-lens camera behind an oracle (optional extension, see the module docstring).

    ``focal_length_px`` is C1 = H / (2 tan(fov/2)), the pinhole focal length in pixels (square
    pixels, image centre at (W/2, H/2)); ``focus_distance`` is the distance of the in-focus
    plane along the view direction; ``lens_radius`` is the aperture radius (0: pinhole), in
    the units of depth. ``lens_mapping`` names how ``(lens_u, lens_v)`` map to the unit
    disk: ``"concentric"`` is Shirley & Chiu (1997), ``a, b = 2u - 1, 2v - 1``, and the disk
    point ``(du, dv)`` is the lens offset ``lens_radius (du right + dv up)`` (x right, y up
    in camera space, while image y runs down). ``depth`` of :class:`OracleResult` is then the
    ray distance from that lens point to the first hit.
    """

    focal_length_px: float
    focus_distance: float
    lens_radius: float = 0.0
    lens_mapping: str = "concentric"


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
