"""The analytic tracer's scene file: YAML, validated into pydantic models, then flattened.

Top-level keys: ``camera`` (required), ``background``, ``materials``, ``objects``,
``lights``. Every block forbids unknown keys (with a suggestion of the closest valid one),
every number must be finite, and every error is a :class:`kdpar.errors.UserError` naming
the scene (or mesh) file and the field, e.g. ``scene.yaml: objects[2].radius: ...``.

==================  =====================================================================
block               keys (defaults)
==================  =====================================================================
``camera``          ``position``, ``look_at``, ``up`` [0, 1, 0], ``fov`` 40 (vertical,
                    degrees), ``aperture`` 0 (thin-lens radius, world units),
                    ``focus_distance`` (|look_at - position|), ``shutter`` [0, 1]
``background``      radiance of rays that escape, [0, 0, 0] (it lights nothing)
``materials``       name -> ``{type: diffuse, color | checker: {colors: [a, b], scale}}``,
                    ``{type: glossy, color, exponent, diffuse [0, 0, 0]}``,
                    ``{type: mirror, color}``, ``{type: emissive, radiance}``
``objects``         ``sphere`` (center, radius), ``plane`` (point, normal), ``quad``
                    (corner, edge_u, edge_v), ``box`` (min, max), ``mesh`` (``file`` or
                    ``generator``, translate, rotate, scale); each with ``material`` and,
                    except planes, ``velocity`` [0, 0, 0] (world units per unit of scene
                    time: at time tau the object is at rest position + velocity * tau)
``lights``          ``{type: point, position, intensity}``, ``{type: area, corner,
                    edge_u, edge_v, radiance}`` (one-sided: it emits towards
                    edge_u x edge_v)
==================  =====================================================================

Mesh ``file`` paths are relative to the scene file's folder. ``rotate`` is in degrees about
x, then y, then z (R = Rz Ry Rx); a vertex becomes ``R (scale * v) + translate``.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from kdpar import yamlio
from kdpar.errors import UserError
from oracles.analytic import layout

# Bounds that keep the kernels' float64 arithmetic finite: a coordinate or length beyond
# MAX_COORDINATE, or a colour, radiance or intensity beyond MAX_RADIANCE, is refused (the
# kernels form squares and triple products of coordinates, and the film stores float32).
MAX_COORDINATE = 1e30
MAX_RADIANCE = 1e30
# a lens ray starts up to ``aperture`` from the camera and aims at the focal plane, where
# its position is good to about 1e-16 aperture: keep that far below the focus distance
MAX_APERTURE_RATIO = 1e6
Coord = Annotated[float, Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE)]
Length = Annotated[float, Field(gt=0, le=MAX_COORDINATE)]
NonNeg = Annotated[float, Field(ge=0, le=MAX_RADIANCE)]
Vec3 = tuple[Coord, Coord, Coord]
Color = tuple[NonNeg, NonNeg, NonNeg]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Camera(_Model):
    position: Vec3
    look_at: Vec3
    up: Vec3 = (0.0, 1.0, 0.0)
    fov: float = Field(default=40.0, gt=0, lt=180)
    aperture: float = Field(default=0.0, ge=0, le=MAX_COORDINATE)
    focus_distance: Length | None = None
    shutter: tuple[Coord, Coord] = (0.0, 1.0)


class Checker(_Model):
    colors: tuple[Color, Color]
    scale: Length = 1.0


class Diffuse(_Model):
    type: Literal["diffuse"]
    color: Color | None = None
    checker: Checker | None = None


class Glossy(_Model):
    type: Literal["glossy"]
    color: Color
    exponent: float = Field(gt=0, le=1e5)
    diffuse: Color = (0.0, 0.0, 0.0)


class Mirror(_Model):
    type: Literal["mirror"]
    color: Color = (1.0, 1.0, 1.0)


class Emissive(_Model):
    type: Literal["emissive"]
    radiance: Color


class Sphere(_Model):
    type: Literal["sphere"]
    center: Vec3
    radius: Length
    material: str
    velocity: Vec3 = (0.0, 0.0, 0.0)


class Plane(_Model):
    type: Literal["plane"]
    point: Vec3
    normal: Vec3
    material: str


class Quad(_Model):
    type: Literal["quad"]
    corner: Vec3
    edge_u: Vec3
    edge_v: Vec3
    material: str
    velocity: Vec3 = (0.0, 0.0, 0.0)


class Box(_Model):
    type: Literal["box"]
    min: Vec3
    max: Vec3
    material: str
    velocity: Vec3 = (0.0, 0.0, 0.0)


class Generator(_Model):
    """A procedurally generated mesh (see :mod:`oracles.analytic.meshgen`)."""

    type: Literal["knot"]
    p: int = Field(default=2, ge=1, le=16)
    q: int = Field(default=3, ge=1, le=16)
    segments: int = Field(default=2048, ge=8, le=1 << 16)
    sides: int = Field(default=64, ge=3, le=4096)
    tube: float = Field(default=0.18, gt=0, le=1e3)
    spikes: int = Field(default=180, ge=0, le=1 << 16)
    spike_height: float = Field(default=0.9, ge=0, le=1e3)
    ridges: int = Field(default=24, ge=0, le=4096)
    ridge_depth: float = Field(default=0.08, ge=0, lt=1)


class Mesh(_Model):
    type: Literal["mesh"]
    file: str | None = None
    generator: Generator | None = None
    translate: Vec3 = (0.0, 0.0, 0.0)
    rotate: Vec3 = (0.0, 0.0, 0.0)
    # checked in check_scene (one clear message instead of pydantic's per-branch errors)
    scale: float | tuple[float, ...] = 1.0
    material: str
    velocity: Vec3 = (0.0, 0.0, 0.0)


class PointLight(_Model):
    type: Literal["point"]
    position: Vec3
    intensity: Color


class AreaLight(_Model):
    type: Literal["area"]
    corner: Vec3
    edge_u: Vec3
    edge_v: Vec3
    radiance: Color


MaterialModel = Annotated[Diffuse | Glossy | Mirror | Emissive, Field(discriminator="type")]
ObjectModel = Annotated[Sphere | Plane | Quad | Box | Mesh, Field(discriminator="type")]
LightModel = Annotated[PointLight | AreaLight, Field(discriminator="type")]

TAGGED: dict[str, dict[str, type[_Model]]] = {
    "materials": {"diffuse": Diffuse, "glossy": Glossy, "mirror": Mirror,
                  "emissive": Emissive},
    "objects": {"sphere": Sphere, "plane": Plane, "quad": Quad, "box": Box, "mesh": Mesh},
    "lights": {"point": PointLight, "area": AreaLight},
}


class SceneModel(_Model):
    camera: Camera
    background: Color = (0.0, 0.0, 0.0)
    materials: dict[str, MaterialModel] = Field(default_factory=dict)
    objects: list[ObjectModel] = Field(default_factory=list)
    lights: list[LightModel] = Field(default_factory=list)


# -- errors -------------------------------------------------------------------------------
def _suggest(key: str, names) -> str:
    close = difflib.get_close_matches(str(key), list(names), n=1, cutoff=0.5)
    return f"; did you mean '{close[0]}'?" if close else ""


def field_path(loc: tuple) -> str:
    """``('objects', 2, 'sphere', 'radius')`` -> ``objects[2].radius``."""
    parts: list[str] = []
    loc = list(loc)
    if len(loc) > 2 and loc[0] in TAGGED and loc[2] in TAGGED[loc[0]]:
        del loc[2]
    for p in loc:
        if isinstance(p, int):
            if parts:
                parts[-1] += f"[{p}]"
            else:
                parts.append(f"[{p}]")
        else:
            parts.append(str(p))
    return ".".join(parts)


def _holder(loc: tuple) -> type[BaseModel] | None:
    """The model class holding the last key of ``loc`` (for key suggestions)."""
    loc = list(loc)
    model: Any = SceneModel
    i = 0
    while i < len(loc):
        part = loc[i]
        if model is SceneModel and part in TAGGED:
            if i + 2 < len(loc) and loc[i + 2] in TAGGED[part]:
                model = TAGGED[part][loc[i + 2]]
                i += 3
                continue
            return None
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            return None
        f = model.model_fields.get(str(part))
        if f is None:
            return None
        ann = f.annotation
        cands = [a for a in (getattr(ann, "__args__", ()) or (ann,))
                 if isinstance(a, type) and issubclass(a, BaseModel)]
        model = cands[0] if cands else ann
        i += 1
    return model if isinstance(model, type) and issubclass(model, BaseModel) else None


# pydantic's bound errors, reworded so that a bound such as 1e30 prints as 1e+30
_BOUND_WORDS = {"greater_than": ("gt", "greater than"),
                "greater_than_equal": ("ge", "greater than or equal to"),
                "less_than": ("lt", "less than"),
                "less_than_equal": ("le", "less than or equal to")}


def _validation_error(exc: ValidationError, path: Path) -> UserError:
    err = exc.errors(include_url=False)[0]
    loc = tuple(err["loc"])
    kind = err["type"]
    if kind == "extra_forbidden":
        holder = _holder(loc[:-1]) if loc[:-1] else SceneModel
        msg = f"unknown key '{loc[-1]}'" + _suggest(loc[-1], holder.model_fields if holder
                                                    else ())
    elif kind == "missing" and loc and isinstance(loc[-1], int):
        msg = f"too few values (no item {loc[-1]})"
        loc = loc[:-1]
    elif kind == "missing":
        msg = "missing required key"
    elif kind in ("union_tag_invalid", "union_tag_not_found"):
        block = loc[0] if loc else ""
        tags = list(TAGGED.get(block, {}))
        got = (err.get("ctx") or {}).get("tag", "")
        msg = (f"unknown type '{got}'" + _suggest(got, tags) if got else "missing 'type'")
        msg += f" (one of: {', '.join(tags)})"
    elif kind in _BOUND_WORDS:
        key, words = _BOUND_WORDS[kind]
        msg = f"Input should be {words} {err['ctx'][key]:g} (got {err.get('input')!r})"
    else:
        msg = err["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        got = err.get("input")
        if not isinstance(got, dict | list):
            msg += f" (got {got!r})"
    return UserError(msg, path, field_path(loc) or None)


# -- loading ------------------------------------------------------------------------------
def read_scene(path: Path) -> SceneModel:
    """Parse and validate a scene file (geometry checks included, meshes not loaded)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read scene: {exc}", path) from None
    raw = yamlio.load(text, path)      # safe tags, no duplicate keys, no alias bombs
    if not isinstance(raw, dict):
        raise UserError("a scene must be a mapping with at least 'camera'", path)
    try:
        scene = SceneModel.model_validate(raw)
    except ValidationError as exc:
        raise _validation_error(exc, path) from None
    check_scene(scene, path)
    return scene


def _norm(v) -> float:
    return math.sqrt(sum(c * c for c in v))


def _cross(a, b) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def check_camera(cam: Camera, path: Path | None, where: str = "camera") -> None:
    """Geometric checks of a camera (also used by the POV-Ray oracle's camera block);
    ``where`` is the block's field path in ``path``."""
    fwd = tuple(b - a for a, b in zip(cam.position, cam.look_at, strict=True))
    if _norm(fwd) == 0.0:
        raise UserError("look_at equals position: the camera looks nowhere", path,
                        f"{where}.look_at")
    if _norm(cam.up) == 0.0:
        raise UserError("zero-length up vector", path, f"{where}.up")
    if _norm(_cross(fwd, cam.up)) <= 1e-9 * _norm(fwd) * _norm(cam.up):
        raise UserError("the camera looks along its up vector (forward and up are parallel)",
                        path, f"{where}.up")
    focus = cam.focus_distance if cam.focus_distance is not None else _norm(fwd)
    if cam.aperture > MAX_APERTURE_RATIO * focus:
        raise UserError(f"aperture {cam.aperture:g} is more than {MAX_APERTURE_RATIO:g} times "
                        f"the focus distance {focus:g}: lens rays would lose all precision",
                        path, f"{where}.aperture")
    if cam.shutter[1] < cam.shutter[0]:
        raise UserError("shutter closes before it opens", path, f"{where}.shutter")


def check_scene(scene: SceneModel, path: Path) -> None:
    """Geometric checks pydantic cannot express; each names its field."""
    check_camera(scene.camera, path)
    for name, m in scene.materials.items():
        if isinstance(m, Diffuse) and (m.color is None) == (m.checker is None):
            raise UserError("a diffuse material takes exactly one of 'color' or 'checker'",
                            path, f"materials.{name}")
    for i, o in enumerate(scene.objects):
        where = f"objects[{i}]"
        if o.material not in scene.materials:
            raise UserError(f"unknown material '{o.material}'"
                            + _suggest(o.material, scene.materials), path,
                            f"{where}.material")
        if isinstance(o, Plane) and _norm(o.normal) == 0.0:
            raise UserError("zero-length normal", path, f"{where}.normal")
        if isinstance(o, Quad):
            _check_edges(o.edge_u, o.edge_v, path, where)
        if isinstance(o, Box):
            for a in range(3):
                if not o.min[a] < o.max[a]:
                    raise UserError(f"min must be below max on every axis (axis {a})", path,
                                    f"{where}.max")
        if isinstance(o, Mesh):
            if (o.file is None) == (o.generator is None):
                raise UserError("a mesh takes exactly one of 'file' or 'generator'", path,
                                where)
            _check_scale(o.scale, path, f"{where}.scale")
    for i, lt in enumerate(scene.lights):
        if isinstance(lt, AreaLight):
            _check_edges(lt.edge_u, lt.edge_v, path, f"lights[{i}]")


def _check_scale(scale, path: Path, where: str) -> None:
    values = scale if isinstance(scale, tuple) else (scale,)
    if isinstance(scale, tuple) and len(values) != 3:
        raise UserError(f"scale is a number or three numbers (got {len(values)})", path, where)
    for a, v in enumerate(values):
        at = f"{where}[{a}]" if isinstance(scale, tuple) else where
        if not 0.0 < v <= MAX_COORDINATE:
            raise UserError(f"scale must be positive and at most {MAX_COORDINATE:.0e} "
                            f"(got {v!r})", path, at)


def _check_edges(u, v, path: Path, where: str) -> None:
    if _norm(u) == 0.0:
        raise UserError("zero-length edge", path, f"{where}.edge_u")
    if _norm(v) == 0.0:
        raise UserError("zero-length edge", path, f"{where}.edge_v")
    if _norm(_cross(u, v)) <= 1e-12 * _norm(u) * _norm(v):
        raise UserError("edge_u and edge_v are parallel (zero area)", path, f"{where}.edge_v")


def dimensions_of(scene: SceneModel) -> tuple[str, ...]:
    """x, y; t if something moves and the shutter is open; lens if aperture > 0; light
    if there is an area light."""
    dims = ["x", "y"]
    moving = any(any(c != 0.0 for c in getattr(o, "velocity", (0.0, 0.0, 0.0)))
                 for o in scene.objects)
    if moving and scene.camera.shutter[1] > scene.camera.shutter[0]:
        dims.append("t")
    if scene.camera.aperture > 0.0:
        dims += ["lens_u", "lens_v"]
    if any(isinstance(lt, AreaLight) for lt in scene.lights):
        dims += ["light_u", "light_v"]
    return tuple(dims)


# -- flattening ---------------------------------------------------------------------------
@dataclass
class FlatScene:
    """The scene as the record arrays of :mod:`oracles.analytic.layout`."""

    camera: np.ndarray
    prims: np.ndarray
    tris: np.ndarray
    nodes: np.ndarray
    materials: np.ndarray
    point_lights: np.ndarray
    area_lights: np.ndarray
    dimensions: tuple[str, ...]


def camera_frame(cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal forward, right, up of the camera (right = forward x up)."""
    f = np.subtract(cam.look_at, cam.position, dtype=float)
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(cam.up, float))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    return f, r, u


def camera_record(scene: SceneModel, width: int, height: int) -> np.ndarray:
    """The (1,) CAMERA record of the scene's camera for a ``width`` x ``height`` image."""
    cam = scene.camera
    f, r, u = camera_frame(cam)
    focus = cam.focus_distance if cam.focus_distance is not None else float(
        np.linalg.norm(np.subtract(cam.look_at, cam.position)))
    rec = np.zeros(1, layout.CAMERA)
    c = rec[0]
    c.position, c.forward, c.right, c.up = cam.position, f, r, u
    c.tan_half_fov = math.tan(math.radians(cam.fov) / 2)
    c.aspect = width / height
    c.aperture, c.focus_distance = cam.aperture, focus
    c.shutter_open, c.shutter_close = cam.shutter
    c.width, c.height = width, height
    c.background = scene.background
    return rec


def material_records(materials: list) -> np.ndarray:
    """MATERIAL records of the scene's materials, in their order."""
    rows = np.zeros(len(materials), layout.MATERIAL)
    for row, m in zip(rows, materials, strict=True):
        if isinstance(m, Diffuse):
            row.kind = layout.DIFFUSE
            if m.checker is not None:
                row.color, row.color2 = m.checker.colors
                row.checker_scale = m.checker.scale
            else:
                row.color = m.color
        elif isinstance(m, Glossy):
            row.kind = layout.GLOSSY
            row.color, row.exponent, row.diffuse = m.color, m.exponent, m.diffuse
        elif isinstance(m, Mirror):
            row.kind = layout.MIRROR
            row.color = m.color
        else:
            row.kind = layout.EMISSIVE
            row.radiance = m.radiance
    return rows


def _prim(row, kind: int, material: int, velocity, **fields) -> None:
    row.kind, row.material, row.velocity = kind, material, velocity
    for name, value in fields.items():
        row[name] = value


def flatten(scene: SceneModel, path: Path, width: int, height: int,
            mesh_loader) -> FlatScene:
    """The record arrays of ``scene``; ``mesh_loader(obj, index, material)`` returns a
    mesh object's records with material index ``material``
    (:func:`oracles.analytic.bvh.mesh_records`)."""
    from oracles.analytic import bvh as bvh_mod

    names = list(scene.materials)
    mats = material_records([scene.materials[k] for k in names])
    mid = {k: i for i, k in enumerate(names)}
    prims = np.zeros(len(scene.objects), layout.PRIM)
    mesh_rows, meshes = [], []
    for i, (o, row) in enumerate(zip(scene.objects, prims, strict=True)):
        m = mid[o.material]
        if isinstance(o, Sphere):
            _prim(row, layout.SPHERE, m, o.velocity, center=o.center, radius=o.radius)
        elif isinstance(o, Plane):
            n = np.asarray(o.normal, float)
            _prim(row, layout.PLANE, m, (0.0, 0.0, 0.0), point=o.point,
                  normal=n / np.linalg.norm(n))
        elif isinstance(o, Quad):
            n = np.cross(o.edge_u, o.edge_v)
            _prim(row, layout.QUAD, m, o.velocity, corner=o.corner, edge_u=o.edge_u,
                  edge_v=o.edge_v, w=n / np.dot(n, n))
        elif isinstance(o, Box):
            _prim(row, layout.BOX, m, o.velocity, box_min=o.min, box_max=o.max)
        else:
            meshes.append(mesh_loader(o, i, m))
            mesh_rows.append(i)
            _prim(row, layout.MESH, m, o.velocity)
    tris, nodes, spans = bvh_mod.build_scene_bvh(meshes)
    for i, (root, first, count) in zip(mesh_rows, spans, strict=True):
        prims[i].root, prims[i].first_triangle, prims[i].triangle_count = root, first, count
    pls = [lt for lt in scene.lights if isinstance(lt, PointLight)]
    point_lights = np.zeros(len(pls), layout.POINT_LIGHT)
    for row, lt in zip(point_lights, pls, strict=True):
        row.position, row.intensity = lt.position, lt.intensity
    als = [lt for lt in scene.lights if isinstance(lt, AreaLight)]
    area_lights = np.zeros(len(als), layout.AREA_LIGHT)
    for row, lt in zip(area_lights, als, strict=True):
        n = np.cross(lt.edge_u, lt.edge_v)
        row.area = float(np.linalg.norm(n))
        row.corner, row.edge_u, row.edge_v = lt.corner, lt.edge_u, lt.edge_v
        row.radiance, row.normal = lt.radiance, n / row.area
    return FlatScene(
        camera=camera_record(scene, width, height), prims=prims, tris=tris, nodes=nodes,
        materials=mats, point_lights=point_lights, area_lights=area_lights,
        dimensions=dimensions_of(scene))
