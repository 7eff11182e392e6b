"""What the rasterizer draws, taken from a loaded Mitsuba scene (CPU side, no GL).

Meshes keep Mitsuba's own world-space vertex buffers; spheres and disks,
which Mitsuba intersects analytically, are tessellated finely enough that their
silhouettes move by less than a thousandth of their radius. Every triangle is
expanded to its three corners (a triangle soup), so meshes without normals get
flat face normals, as Mitsuba shades them. Materials come from the same
:func:`ssrtruth.gt.materials.shape_materials` as the ground truth; base colours
are Mitsuba's own ``eval_diffuse_reflectance``, baked into a texture where they
vary over the surface (bitmaps, checkerboards).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ssrtruth.cube import texel_directions
from ssrtruth.exceptions import InputError

from .materials import shape_materials


class UnsupportedGeometryError(InputError):
    """A shape or light that cannot be drawn as triangles and punctual lights (the
    rasterizer and the glTF export both need that). One line."""


__all__ = ["DrawItem", "Light", "RasterScene", "raster_scene", "environment_faces", "TESSELLATION",
           "UnsupportedGeometryError"]

#: Sphere tessellation (longitude, latitude segments) and disk segments. With
#: 256 segments per turn a chord lies at most r (1 - cos(pi/256)) = 7.5e-5 r
#: inside the analytic silhouette.
TESSELLATION = {"sphere": (256, 128), "disk": 256}

#: Texture size used to bake base colours that vary over a surface (procedural
#: textures); bitmaps keep their own resolution up to this size.
BAKE_SIZE = 512


@dataclass(eq=False)
class DrawItem:
    """One shape: a triangle soup and its material.

    Attributes
    ----------
    shape_index : int
        Index into ``scene.shapes()`` (the G-buffer's ``shape_id``).
    name : str
    corners : (3 T, 8) float32
        World position, world unit normal (facing the side of Mitsuba's
        geometric normal), texture coordinates, per triangle corner.
    base_color : (3,) float32
        Diffuse reflectance where uniform; the texture's mean otherwise.
    texture : (H, W, 3) float32 or None
        Baked diffuse reflectance over ``uv`` in [0, 1]² (row 0 at v = 0).
    emission : (3,) float32
        Radiance of an area emitter on the front side.
    twosided : bool
        Whether the back side shades like the front (``twosided`` BSDFs).
    reflective : bool
    roughness : float
    r0 : (3,) float32
    """

    shape_index: int
    name: str
    corners: np.ndarray
    base_color: np.ndarray
    texture: np.ndarray | None
    emission: np.ndarray
    twosided: bool
    reflective: bool
    roughness: float
    r0: np.ndarray


@dataclass(frozen=True)
class Light:
    """A light the rasterizer shades with (world space).

    ``kind`` is ``point``, ``spot`` or ``directional``. ``intensity`` is W/sr
    (point, spot) or irradiance (directional); ``direction`` is where a spot
    or directional light shines towards; angles in radians.
    """

    kind: str
    name: str
    position: tuple
    direction: tuple
    intensity: tuple
    cutoff: float = math.pi
    beam: float = math.pi


@dataclass(eq=False)
class RasterScene:
    """Draw items, lights and the environment of one scene."""

    items: list
    lights: list
    environment: object  # mitsuba emitter or None
    warnings: list = field(default_factory=list)
    shape_names: tuple = ()

    @property
    def triangles(self) -> int:
        return sum(len(item.corners) // 3 for item in self.items)


def _flat(value) -> np.ndarray:
    return np.asarray(value, dtype=np.float64).ravel()


def _transform(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def _transform_normals(matrix: np.ndarray, normals: np.ndarray) -> np.ndarray:
    out = normals @ np.linalg.inv(matrix[:3, :3])  # inverse transpose
    return out / np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-30)


def _soup(positions, faces, normals=None, uvs=None) -> np.ndarray:
    """Expand indexed triangles into corners (position, normal, uv)."""
    p = positions[faces]  # (T, 3, 3)
    face_normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    length = np.linalg.norm(face_normal, axis=-1, keepdims=True)
    keep = length[:, 0] > 0  # degenerate triangles cover no pixel
    face_normal = face_normal / np.maximum(length, 1e-30)
    if normals is not None:
        n = normals[faces]  # Mitsuba shades with the interpolated vertex normal
    else:
        n = np.repeat(face_normal[:, None], 3, axis=1)
    uv = uvs[faces] if uvs is not None else np.zeros(faces.shape + (2,))
    corners = np.concatenate([p, n, uv], axis=-1)[keep]
    return np.ascontiguousarray(corners.reshape(-1, 8), dtype=np.float32)


def _mesh_corners(shape) -> np.ndarray:
    positions = _flat(shape.vertex_positions_buffer()).reshape(-1, 3)
    faces = np.asarray(shape.faces_buffer(), dtype=np.int64).reshape(-1, 3)
    normals = _flat(shape.vertex_normals_buffer()).reshape(-1, 3) if shape.has_vertex_normals() else None
    uvs = _flat(shape.vertex_texcoords_buffer()).reshape(-1, 2) if shape.has_vertex_texcoords() else None
    return _soup(positions, faces, normals, uvs)


def _sphere_corners(to_world: np.ndarray) -> np.ndarray:
    """Unit sphere (Mitsuba's local frame and uv: u = phi / 2pi, v = theta / pi)."""
    segments, rings = TESSELLATION["sphere"]
    u = np.linspace(0.0, 1.0, segments + 1)
    v = np.linspace(0.0, 1.0, rings + 1)
    uu, vv = np.meshgrid(u, v)
    phi, theta = uu * 2.0 * np.pi, vv * np.pi
    local = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)
    index = np.arange((rings + 1) * (segments + 1)).reshape(rings + 1, segments + 1)
    a, b = index[:-1, :-1].ravel(), index[:-1, 1:].ravel()
    c, d = index[1:, :-1].ravel(), index[1:, 1:].ravel()
    # Winding with outward geometric normals (theta grows towards -z).
    faces = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
    points = local.reshape(-1, 3)
    uvs = np.stack([uu.ravel(), vv.ravel()], axis=-1)
    world = _transform(to_world, points)
    normals = _transform_normals(to_world, points)
    return _soup(world, faces, normals, uvs)  # drops the zero-area triangles at the poles


def _disk_corners(to_world: np.ndarray) -> np.ndarray:
    segments = TESSELLATION["disk"]
    angle = np.linspace(0.0, 2.0 * np.pi, segments + 1)[:-1]
    rim = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=-1)
    points = np.concatenate([np.zeros((1, 3)), rim])
    k = np.arange(segments)
    faces = np.stack([np.zeros_like(k), 1 + k, 1 + (k + 1) % segments], axis=1)
    uvs = np.concatenate([[[0.0, 0.0]], np.stack([np.ones_like(angle), angle / (2 * np.pi)], axis=-1)])
    normals = _transform_normals(to_world, np.tile([0.0, 0.0, 1.0], (len(points), 1)))
    return _soup(_transform(to_world, points), faces, normals, uvs)


def _shape_kind(shape) -> str:
    return str(shape).split("[", 1)[0].strip()


def _to_world(mi, shape) -> np.ndarray:
    params = mi.traverse(shape)
    if "to_world" not in params:
        raise UnsupportedGeometryError(f"shape {shape.id()!r} ({_shape_kind(shape)}): has no transform the "
                                       "rasterizer can read")
    return _matrix(params["to_world"])


def _matrix(transform) -> np.ndarray:
    """A (4, 4) float64 matrix of a Mitsuba transform (scalar or a width-1 array)."""
    return np.array(transform.matrix, dtype=np.float64).reshape(4, 4)


def _bake_base_color(mi, dr, shape) -> tuple[np.ndarray, np.ndarray | None]:
    """Mitsuba's diffuse reflectance over the surface's uv square."""
    bsdf = shape.bsdf()
    if bsdf is None:
        return np.zeros(3, np.float32), None

    def evaluate(size):
        centres = (np.arange(size) + 0.5) / size
        u, v = np.meshgrid(centres, centres)
        si = dr.zeros(mi.SurfaceInteraction3f, size * size)
        si.uv = mi.Point2f(u.ravel().astype(np.float32), v.ravel().astype(np.float32))
        si.wi = mi.Vector3f(0.0, 0.0, 1.0)
        si.sh_frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))
        si.n = mi.Vector3f(0.0, 0.0, 1.0)
        value = bsdf.eval_diffuse_reflectance(si)
        channels = [np.broadcast_to(np.asarray(value[c]).ravel(), (size * size,)) for c in range(3)]
        return np.stack(channels, axis=-1).reshape(size, size, 3)

    probe = evaluate(16)
    if np.all(np.abs(probe - probe[0, 0]) <= 1e-6 * max(1.0, float(np.abs(probe).max()))):
        return probe[0, 0].astype(np.float32), None
    size = BAKE_SIZE
    params = mi.traverse(bsdf)
    for key in params.keys():
        if key.endswith(".data"):
            size = min(BAKE_SIZE, max(int(params[key].shape[0]), int(params[key].shape[1]), 16))
    texture = evaluate(size).astype(np.float32)
    return texture.reshape(-1, 3).mean(axis=0), texture


def _emission(mi, dr, shape) -> np.ndarray:
    emitter = shape.emitter()
    if emitter is None:
        return np.zeros(3, np.float32)
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = mi.Vector3f(0.0, 0.0, 1.0)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))
    value = emitter.eval(si)
    return np.array([float(np.asarray(value[c]).ravel()[0]) for c in range(3)], np.float32)


def _spectrum(params, key) -> tuple:
    value = _flat(params[key])
    return tuple(float(v) for v in (np.repeat(value, 3) if value.size == 1 else value[:3]))


def _lights(mi, scene, environment_lighting: bool, warnings: list) -> list:
    lights = []
    for i, emitter in enumerate(scene.emitters()):
        kind = _shape_kind(emitter)
        name = emitter.id() or f"emitter-{i}"
        params = mi.traverse(emitter)
        if kind == "PointLight":
            lights.append(Light("point", name, tuple(_flat(params["position"])), (0.0, 0.0, 0.0),
                                _spectrum(params, "intensity.value")))
        elif kind in ("SpotLight", "DirectionalEmitter"):
            matrix = _matrix(params["to_world"])
            direction = matrix[:3, 2] / np.linalg.norm(matrix[:3, 2])
            if kind == "SpotLight":
                lights.append(Light("spot", name, tuple(matrix[:3, 3]), tuple(direction),
                                    _spectrum(params, "intensity.value"),
                                    math.radians(float(_flat(params["cutoff_angle"])[0])),
                                    math.radians(float(_flat(params["beam_width"])[0]))))
            else:
                lights.append(Light("directional", name, (0.0, 0.0, 0.0), tuple(direction),
                                    _spectrum(params, "irradiance.value")))
        elif kind == "AreaLight":
            warnings.append(f"raster: area light {name!r} is drawn as emission but lights nothing "
                            "(the rasterizer shades with point, spot and directional lights)")
        elif mi.has_flag(emitter.flags(), mi.EmitterFlags.Infinite):
            if environment_lighting:
                warnings.append(f"raster: environment {name!r} is seen in the background but lights nothing")
        else:
            raise UnsupportedGeometryError(f"light {name!r} ({kind}): not supported by the rasterizer "
                              "(point, spot, directional, area and environment lights are)")
    return lights


def raster_scene(scene, *, mirror=None) -> RasterScene:
    """Gather the draw items, lights and environment of a loaded :class:`ssrtruth.gt.Scene`.

    Parameters
    ----------
    scene : ssrtruth.gt.Scene
    mirror : sequence of str, optional
        Shape ids or globs made perfect mirrors, as for the ground truth.

    Raises
    ------
    UnsupportedGeometryError
        A shape or light the rasterizer cannot show, named.
    """
    import drjit as dr
    import mitsuba as mi

    shapes = scene.mitsuba.shapes()
    mirror = list(mirror or ()) + list(getattr(scene, "mirror", ()))
    materials = shape_materials(shapes, scene.shape_names, mirror)
    items = []
    for index, (shape, material) in enumerate(zip(shapes, materials)):
        name = scene.shape_names[index]
        kind = _shape_kind(shape)
        if shape.is_mesh():
            corners = _mesh_corners(shape)
        elif kind == "Sphere":
            corners = _sphere_corners(_to_world(mi, shape))
        elif kind == "Disk":
            corners = _disk_corners(_to_world(mi, shape))
        else:
            raise UnsupportedGeometryError(f"shape {name!r} ({kind}): not supported by the rasterizer "
                              "(meshes, rectangles, cubes, spheres and disks are)")
        if len(corners) == 0:
            continue
        base_color, texture = _bake_base_color(mi, dr, shape)
        bsdf = shape.bsdf()
        twosided = bsdf is not None and _shape_kind(bsdf).lower().startswith("twosided")
        items.append(DrawItem(index, name, corners, base_color, texture, _emission(mi, dr, shape), twosided,
                              material.reflective, material.roughness, np.asarray(material.r0, np.float32)))
    warnings: list = []
    environment_lighting = bool(getattr(scene, "environment_lighting", False))
    lights = _lights(mi, scene.mitsuba, environment_lighting, warnings)
    return RasterScene(items=items, lights=lights, environment=scene.mitsuba.environment(), warnings=warnings,
                       shape_names=tuple(scene.shape_names))


def environment_faces(environment, resolution: int) -> np.ndarray:
    """The environment's radiance at every texel of a GL cubemap, (6, N, N, 3) float32 (black without one)."""
    if environment is None:
        return np.zeros((6, resolution, resolution, 3), np.float32)
    import drjit as dr
    import mitsuba as mi

    directions = texel_directions(resolution).reshape(-1, 3).astype(np.float32)
    si = dr.zeros(mi.SurfaceInteraction3f, len(directions))
    si.wi = -mi.Vector3f(directions[:, 0], directions[:, 1], directions[:, 2])
    value = environment.eval(si)
    # A constant emitter evaluates to one value for every direction (width 1): broadcast it.
    out = np.stack([np.broadcast_to(np.asarray(value[c], dtype=np.float32).ravel(), (len(directions),))
                    for c in range(3)], axis=-1)
    return out.reshape(6, resolution, resolution, 3).astype(np.float32)
