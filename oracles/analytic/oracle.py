"""``oracle: {type: analytic}``: the embedded numba ray tracer (needs ``scene:``).

=============  =======  ================================================================
parameter      default  meaning
=============  =======  ================================================================
``max_depth``  4        mirror bounces followed; a ray still on a mirror after them is
                        black
=============  =======  ================================================================

Sample mapping (dimensions in the order of :mod:`kdpar.dims`, each present only when the
scene needs it):

* ``x, y`` -> the image plane: x right, y down, vertical field of view ``fov``, square
  pixels; the ray of ``(x, y)`` has direction ``forward + (2x-1) tan(fov/2) aspect right
  + (1-2y) tan(fov/2) up``.
* ``t`` (only if something moves and the shutter is open) -> scene time
  ``open + t (close - open)``; objects move linearly, ``rest + velocity * time``, and
  their checker textures move with them.
* ``lens_u, lens_v`` (only if ``aperture > 0``) -> the Shirley-Chiu concentric disk of
  radius ``aperture`` in the lens plane; the ray passes through the pinhole ray's point
  on the focal plane (distance ``focus_distance`` along ``forward``).
* ``light_u, light_v`` (only with area lights) -> ``corner + u edge_u + v edge_v`` on every
  area light; each contributes one shadow-tested sample and the contributions add.

Radiometric conventions (what a sample returns: radiance along the camera ray):

* point light, intensity ``I`` (W/sr): irradiance ``E = I cos(theta) / r^2``;
* area light, radiance ``L`` emitted one-sided towards ``edge_u x edge_v``: the estimate
  ``L f cos(theta) cos(theta_l) A / r^2`` with the uniform area sample (pdf 1/A), whose
  mean over ``(light_u, light_v)`` is the exact irradiance integral;
* diffuse: ``f = color / pi``; glossy: ``f = diffuse / pi + color (e+8)/(8 pi)
  cos^e(theta_h)`` (normalised Blinn-Phong, half vector of the view and light
  directions); mirror: radiance of the reflected ray times ``color``; emissive: its
  ``radiance``, no reflection;
* lighting is direct only: point and area lights with shadow rays (emissive surfaces and
  the background are seen, directly or in mirrors, but light nothing); area lights are
  not geometry (invisible to camera rays, not occluders: put an emissive quad just
  behind one to show the lamp); surfaces are two-sided (shaded on the side facing the
  ray).

Auxiliary outputs (only when asked): depth = distance from the camera ray's origin (the
lens point) to the first hit, ``inf`` for a miss; velocity = (dx/dt, dy/dt) of the first
hit's pinhole projection in pixels and d(depth)/dt, per unit of the ``t`` dimension (the
whole shutter), zero for static hits or when ``t`` is not a dimension.

Camera (``camera_info``, the optional extension of :mod:`kdpar.oracle`): a
:class:`~kdpar.oracle.CameraInfo` with C1 = H / (2 tan(fov/2)), ``focus_distance``, the
aperture radius and ``"concentric"``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from kdpar.config import Config, OracleParams
from kdpar.errors import UserError
from kdpar.oracle import CameraInfo, OracleResult
from oracles.analytic import _kernels, layout
from oracles.analytic.meshes import mesh_triangles, referenced_paths
from oracles.analytic.meshrecords import cached_records
from oracles.analytic.scene import FlatScene, flatten, read_scene


class AnalyticParams(OracleParams):
    type: Literal["analytic"] = "analytic"
    max_depth: int = Field(default=4, ge=0, le=64, description="mirror bounces followed")


class AnalyticOracle:
    """The analytic ray tracer over a scene file (see the module docstring)."""

    def __init__(self, scene_path: Path, width: int, height: int, params: AnalyticParams):
        self.scene_path = Path(scene_path)
        self.params = params
        self.scene = read_scene(self.scene_path)
        self.flat: FlatScene = flatten(
            self.scene, self.scene_path, width, height,
            lambda obj, i, material: cached_records(
                obj, i, material, self.scene_path,
                lambda: mesh_triangles(obj, i, self.scene_path)[0]))
        self._dims = self.flat.dimensions
        self._columns = layout.columns_of(self._dims)

    @property
    def dimensions(self) -> tuple[str, ...]:
        return self._dims

    @property
    def provides_aux(self) -> bool:
        return True

    @property
    def camera_info(self) -> CameraInfo:
        """The thin lens of the scene's camera (optional extension of the oracle protocol):
        C1 = H / (2 tan(fov/2)), the focus distance along ``forward``, the aperture radius
        (0 when the scene has no lens dimensions) and the Shirley-Chiu concentric mapping."""
        cam = self.flat.camera[0]
        lens = float(cam.aperture) if "lens_u" in self._dims else 0.0
        return CameraInfo(focal_length_px=0.5 * float(cam.height) / float(cam.tan_half_fov),
                          focus_distance=float(cam.focus_distance), lens_radius=lens,
                          lens_mapping="concentric")

    def referenced_files(self) -> list[Path]:
        return referenced_paths(self.scene, self.scene_path)

    def close(self) -> None:
        pass

    def evaluator_args(self) -> tuple:
        """The arguments of :func:`._kernels.trace_batch` between ``points`` and
        ``want_aux``: the column record, the scene's record arrays, ``max_depth``."""
        f = self.flat
        return (self._columns, f.camera, f.prims, f.tris, f.nodes, f.materials,
                f.point_lights, f.area_lights, self.params.max_depth)

    def jitted_evaluator(self) -> tuple[Callable, tuple]:
        """The jitted batch kernel and its arguments, for callers that stay inside numba.

        Returns ``(kernel, args)``; ``kernel(points, *args, want_aux)`` returns
        ``(rgb, depth, velocity)``, exactly what :meth:`evaluate` computes, bit for bit:

        * ``points``: float64 ``(n, D)``, C-contiguous, columns in the order of
          :attr:`dimensions`, values in [0, 1]; ``n`` may be 0;
        * ``args``: a tuple to pass unchanged and in order (``*args``, inside or outside
          numba): the (1,) COLUMNS record, the (1,) CAMERA record, the prims, tris, nodes,
          materials, point_lights, area_lights record arrays (layouts in
          :mod:`oracles.analytic.layout`) and ``max_depth`` (int); the arrays are read only,
          and stay valid as long as the oracle;
        * ``want_aux``: a bool; with False depth is all ``inf`` and velocity all 0;
        * returns ``rgb`` float64 ``(n, 3)`` (radiance, >= 0), ``depth`` float64
          ``(n,)`` and ``velocity`` float64 ``(n, 3)`` (see the module docstring), new
          arrays owned by the caller.

        The kernel is single-threaded, ``nopython`` and cached on disk (``cache=True``).
        """
        return _kernels.trace_batch, self.evaluator_args()

    def evaluate(self, points: np.ndarray, want_aux: bool = False) -> OracleResult:
        points = np.ascontiguousarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != len(self._dims):
            raise ValueError(f"expected points of shape (n, {len(self._dims)}), "
                             f"got {points.shape}")
        rgb, depth, vel = _kernels.trace_batch(points, *self.evaluator_args(), bool(want_aux))
        if want_aux:
            return OracleResult(rgb, depth, vel)
        return OracleResult(rgb)


def _scene_of(config: Config) -> Path:
    if config.scene is None:
        raise UserError("the analytic oracle needs a scene file", config.source, "scene")
    return config.scene


def factory(config: Config) -> AnalyticOracle:
    return AnalyticOracle(_scene_of(config), config.image.width, config.image.height,
                          config.oracle)


def referenced_files(config: Config) -> list[Path]:
    path = _scene_of(config)
    return referenced_paths(read_scene(path), path)
