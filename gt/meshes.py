"""Users' mesh files (OBJ + MTL, PLY, glTF/GLB) as Mitsuba scenes.

Mitsuba rejects OBJ files with negative indices and ignores MTL files: OBJ goes
through :mod:`ssrtruth.gt.obj`, PLY and glTF/GLB through trimesh, and every
object becomes an ``mi.Mesh`` shape with its own id. What the files give is
kept: texture coordinates, the diffuse/base-colour texture (MTL ``map_Kd``,
glTF ``baseColorTexture``) as a Mitsuba ``bitmap`` texture, and vertex normals
(smooth shading; flat where the file has none). Files carry no camera or
lights: a camera framing the bounds (or inside them, for a closed room), a
light rig and a sky for escaped rays are added, and :data:`MeshScene.defaults`
says which were.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ssrtruth.exceptions import InputError

__all__ = ["MESH_SUFFIXES", "load_mesh_file", "CameraChoice", "MeshScene"]

MESH_SUFFIXES = (".obj", ".ply", ".gltf", ".glb")


@dataclass(frozen=True)
class CameraChoice:
    """A camera chosen on the command line; ``None`` fields are framed automatically."""

    look_from: tuple | None = None
    look_at: tuple | None = None
    fov: float | None = None


@dataclass
class MeshScene:
    scene_dict: dict
    shape_names: list
    defaults: list = field(default_factory=list)
    mirror: list = field(default_factory=list)


def _name(raw: str, taken: set) -> str:
    base = re.sub(r"[^A-Za-z0-9_-]+", "-", raw).strip("-") or "shape"  # "." is a path delimiter in Mitsuba
    name, k = base, 2
    while name in taken:
        name, k = f"{base}-{k}", k + 1
    taken.add(name)
    return name


@dataclass
class _Part:
    """One object of a mesh file, before it becomes an ``mi.Mesh``."""

    name: str
    vertices: np.ndarray                   # (N, 3) float64
    faces: np.ndarray                      # (F, 3) int64
    bsdf: dict
    normals: np.ndarray | None = None      # (N, 3), the file's vertex normals
    texcoords: np.ndarray | None = None    # (N, 2), v up (OBJ's convention; trimesh turns glTF's into it)


_GREY = {"type": "rgb", "value": [0.8, 0.8, 0.8]}


def _srgb_to_linear(encoded: np.ndarray) -> np.ndarray:
    """The sRGB transfer function's inverse (IEC 61966-2-1), for 8-bit colour textures."""
    return np.where(encoded <= 0.04045, encoded / 12.92, ((encoded + 0.055) / 1.055) ** 2.4)


def _image_texture(image, factor) -> dict:
    """A Mitsuba ``bitmap`` texture from an in-memory image (PIL) times a linear RGB factor (glTF)."""
    import mitsuba as mi

    pixels = np.asarray(image.convert("RGB"), dtype=np.float64) / 255.0
    linear = _srgb_to_linear(pixels) * np.asarray(factor, dtype=np.float64)[:3]
    # A float bitmap is taken as linear (no sRGB flag): the decoding is ours.
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(linear, dtype=np.float32))}


def _bsdf(material, *, texcoords: bool = False) -> dict:
    """A Mitsuba BSDF from a trimesh (glTF) material: metallic-roughness to a
    rough conductor or rough plastic; grey diffuse without a material (PLY).
    The base-colour texture, times the base-colour factor, is the base where
    the mesh has texture coordinates (``texcoords``)."""
    import trimesh

    if isinstance(material, trimesh.visual.material.PBRMaterial):
        base = np.asarray(material.baseColorFactor if material.baseColorFactor is not None else [255] * 4, float)
        base = base[:3] / (255.0 if base.max() > 1.0 else 1.0)
        colour = {"type": "rgb", "value": base.tolist()}
        if texcoords and material.baseColorTexture is not None:
            colour = _image_texture(material.baseColorTexture, base)
        metallic = float(material.metallicFactor if material.metallicFactor is not None else 1.0)
        roughness = float(material.roughnessFactor if material.roughnessFactor is not None else 1.0)
        alpha = max(roughness**2, 1e-3)
        if metallic >= 0.5:
            return {"type": "roughconductor", "alpha": alpha, "specular_reflectance": colour}
        if roughness >= 0.9:
            return {"type": "diffuse", "reflectance": colour}
        return {"type": "roughplastic", "alpha": alpha, "diffuse_reflectance": colour}
    return {"type": "diffuse", "reflectance": dict(_GREY)}


def _bsdf_from_mtl(material, *, texture: dict | None = None) -> dict:
    """A Mitsuba BSDF from MTL values: ``Kd`` (or the ``map_Kd`` texture, given
    as ``texture``) as the diffuse base, ``Ks`` as a reflective lobe. ``illum``
    3, 5, 6 and 7 ask for ray-traced (mirror) reflection; otherwise the Phong
    exponent ``Ns`` gives a Beckmann roughness (Walter et al. 2007:
    ``alpha = sqrt(2 / (Ns + 2))``). As in Blender's importer, a texture
    replaces ``Kd`` rather than being scaled by it."""
    if material is None:
        return {"type": "diffuse", "reflectance": dict(_GREY)}
    kd, ks = np.asarray(material.kd, float), np.asarray(material.ks, float)
    base = texture if texture is not None else {"type": "rgb", "value": kd.tolist()}
    if ks.max() <= 1e-3:
        return {"type": "diffuse", "reflectance": base}
    alpha = 0.0 if material.illum in (3, 5, 6, 7) else float(np.sqrt(2.0 / (max(material.ns, 0.0) + 2.0)))
    specular = {"type": "rgb", "value": ks.tolist()}
    if kd.max() < 0.05 and texture is None:  # no real diffuse base: a metal
        if alpha < 0.02:
            return {"type": "conductor", "material": "none", "specular_reflectance": specular}
        return {"type": "roughconductor", "alpha": alpha, "specular_reflectance": specular}
    if alpha < 0.02:
        return {"type": "plastic", "diffuse_reflectance": base, "specular_reflectance": specular}
    return {"type": "roughplastic", "alpha": alpha, "diffuse_reflectance": base, "specular_reflectance": specular}


def _mtl_texture(path: Path, material, textures: dict, *, has_texcoords: bool, object_name: str):
    """The ``map_Kd`` texture of an MTL material as a bitmap dict, or None with a
    warning naming the file and the default used (the material's ``Kd``)."""
    import mitsuba as mi

    if material is None or not material.map_kd:
        return None
    kd = [round(v, 3) for v in material.kd]
    file = (path.parent / material.map_kd)
    if not has_texcoords:
        warnings.warn(f"scene {path}: object {object_name!r} has no texture coordinates; texture "
                      f"{material.map_kd} not used, Kd {kd} instead", stacklevel=3)
        return None
    if file not in textures:
        if not file.is_file():
            warnings.warn(f"scene {path}: texture {material.map_kd} (material {material.name!r}) not found; "
                          f"using its Kd {kd}", stacklevel=3)
            textures[file] = None
        else:
            try:
                textures[file] = mi.Bitmap(str(file))
            except Exception as exc:  # Mitsuba's RuntimeError for unknown or broken images
                detail = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
                warnings.warn(f"scene {path}: texture {material.map_kd} (material {material.name!r}) cannot be "
                              f"read ({detail}); using its Kd {kd}", stacklevel=3)
                textures[file] = None
    bitmap = textures[file]
    return None if bitmap is None else {"type": "bitmap", "bitmap": bitmap}


def _read_parts(path: Path) -> list[_Part]:
    """The objects of a mesh file, with the file's normals, texture coordinates and materials."""
    suffix = path.suffix.lower()
    if suffix == ".obj":
        from .obj import read_obj

        objects, materials = read_obj(path)
        parts, textures = [], {}
        for o in objects:
            material = materials.get(o.material)
            texture = _mtl_texture(path, material, textures, has_texcoords=o.texcoords is not None,
                                   object_name=o.name)
            parts.append(_Part(o.name, o.vertices, o.faces, _bsdf_from_mtl(material, texture=texture),
                               normals=o.normals, texcoords=o.texcoords if texture is not None else None))
        return parts
    import trimesh

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # process=False: the file's vertices as they are (merging would
            # average nothing away, but keeps stray data out of our checks).
            loaded = trimesh.load(str(path), force="scene", process=False)
    except Exception as exc:  # trimesh raises many exception types for broken files
        raise InputError(f"scene {path}: cannot be read as {suffix[1:].upper()} ({_one_line(exc)})") from None
    gltf = suffix in (".gltf", ".glb")
    parts = []
    for name, mesh in loaded.geometry.items():
        if not isinstance(mesh, trimesh.Trimesh) or not len(mesh.faces):
            continue
        # Normals the file gives (trimesh computes them otherwise, lazily).
        file_normals = np.asarray(mesh.vertex_normals, np.float64) if "vertex_normals" in mesh._cache else None
        uv = getattr(mesh.visual, "uv", None)
        texcoords = np.asarray(uv, np.float64) if uv is not None and len(uv) == len(mesh.vertices) else None
        material = getattr(mesh.visual, "material", None) if gltf else None
        bsdf = _bsdf(material, texcoords=texcoords is not None)
        # Place instances with their scene-graph transforms.
        for node in loaded.graph.geometry_nodes.get(name, [name]):
            matrix, _ = loaded.graph[node]
            vertices = trimesh.transformations.transform_points(mesh.vertices, matrix)
            normals = None
            if file_normals is not None:
                normals = file_normals @ np.linalg.inv(np.asarray(matrix)[:3, :3])  # inverse transpose, row vectors
            parts.append(_Part(node, vertices, np.asarray(mesh.faces, np.int64), bsdf, normals=normals,
                               texcoords=texcoords))
    if not parts:
        raise InputError(f"scene {path}: contains no triangles")
    return parts


def _one_line(exc: Exception) -> str:
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines[-1] if lines else type(exc).__name__


def _checked_normals(path: Path, part: _Part) -> np.ndarray | None:
    """The part's normals, unit length; None (flat shading, with a warning) where
    some are not finite or zero."""
    if part.normals is None:
        return None
    normals = np.asarray(part.normals, np.float64)
    length = np.linalg.norm(normals, axis=1)
    if normals.shape != part.vertices.shape or not np.all(np.isfinite(length)) or np.any(length <= 1e-12):
        warnings.warn(f"scene {path}: object {part.name!r} has zero, NaN or infinite vertex normals; "
                      "shading it flat", stacklevel=3)
        return None
    return normals / length[:, None]


def _mitsuba_mesh(name: str, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None, bsdf: dict,
                  texcoords: np.ndarray | None = None):
    import mitsuba as mi

    mesh = mi.Mesh(name, vertex_count=len(vertices), face_count=len(faces), has_vertex_normals=normals is not None,
                   has_vertex_texcoords=texcoords is not None, props=mi.Properties())
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(vertices, dtype=np.float32).ravel())
    params["faces"] = mi.UInt32(np.ascontiguousarray(faces, dtype=np.uint32).ravel())
    if normals is not None:
        params["vertex_normals"] = mi.Float(np.ascontiguousarray(normals, dtype=np.float32).ravel())
    if texcoords is not None:
        # Mitsuba's v runs down the image (its own OBJ loader stores 1 - v):
        # checked against that loader on a 2x2 texture, texel for texel.
        flipped = np.column_stack([texcoords[:, 0], 1.0 - texcoords[:, 1]])
        params["vertex_texcoords"] = mi.Float(np.ascontiguousarray(flipped, dtype=np.float32).ravel())
    params.update()
    # Users' meshes often mix face windings: every material is two-sided.
    mesh.set_bsdf(mi.load_dict({"type": "twosided", "bsdf": bsdf}))
    return mesh


def load_mesh_file(path: Path, *, camera: CameraChoice | None = None, mirror_floor: bool = False) -> MeshScene:
    """Read a mesh file into a Mitsuba scene dict (shapes as ``mi.Mesh`` objects).

    Raises
    ------
    InputError
        Unreadable or empty file, non-finite vertices, face indices out of
        range, only degenerate faces. Missing MTL or texture files, bad normals
        and dropped degenerate faces are warnings.
    """
    camera = camera or CameraChoice()
    parts = _read_parts(path)
    shapes, names, taken = {}, [], set()
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    floors = []
    dropped = total = 0
    for part in parts:
        vertices, faces = np.asarray(part.vertices, dtype=np.float64), np.asarray(part.faces, dtype=np.int64)
        bad = ~np.all(np.isfinite(vertices), axis=1)
        if bad.any():
            raise InputError(f"scene {path}: object {part.name!r} has NaN or infinite vertex positions "
                             f"({int(bad.sum())} of {len(vertices)} vertices, the first at index {int(np.argmax(bad))})")
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise InputError(f"scene {path}: object {part.name!r} has face indices outside its {len(vertices)} vertices")
        triangles = vertices[faces]
        cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        areas = 0.5 * np.linalg.norm(cross, axis=1)
        keep = areas > 0  # degenerate (zero-area) faces only: tiny ones are real geometry
        total += len(faces)
        dropped += int(np.count_nonzero(~keep))
        if not keep.any():
            continue  # only degenerate faces
        name = _name(str(part.name), taken)
        shapes[name] = _mitsuba_mesh(name, vertices, faces[keep], _checked_normals(path, part), part.bsdf,
                                     part.texcoords)
        names.append(name)
        used = triangles[keep].reshape(-1, 3)  # bounds of what faces use (PLY scans carry stray vertices)
        lo, hi = np.minimum(lo, used.min(axis=0)), np.maximum(hi, used.max(axis=0))
        face_normals = cross[keep] / (2.0 * areas[keep][:, None])
        horizontal = np.abs(face_normals[:, 1]) > 0.9
        flat = np.ptp(vertices[:, 1]) <= 1e-2 * max(float(np.ptp(vertices, axis=0).max()), 1e-30)
        if flat:  # a floor is a plane, not the base of a closed object
            floors.append((name, triangles[keep][horizontal].mean(axis=1)[:, 1], areas[keep][horizontal]))
    if not shapes:
        raise InputError(f"scene {path}: every face is degenerate (zero area; {total} faces)")
    if dropped:
        warnings.warn(f"scene {path}: dropped {dropped} degenerate (zero-area) faces of {total}", stacklevel=2)
    defaults = []
    centre, radius = (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)) / 2, 1e-6)
    scene = {"type": "scene"}
    scene.update(shapes)
    if mirror_floor:
        # The largest horizontal surface near the bottom of the bounds.
        height = hi[1] - lo[1]
        area, floor = max(((float(a[y <= lo[1] + 0.05 * height].sum()), n) for n, y, a in floors),
                          default=(0.0, None))
        if floor is None or area < 0.25 * (hi - lo)[0] * (hi - lo)[2]:
            floor = _name("floor", taken)
            size = 2.5 * radius
            scene[floor] = {"type": "rectangle", "to_world": _floor_transform(centre, lo[1] - 1e-3 * radius, size),
                            "bsdf": {"type": "diffuse"}}
            names.append(floor)
            defaults.append(f"floor: added a {2 * size:.3g} m plane under the bounds (the file has none)")
        defaults.append(f"mirror: {floor!r} is a perfect mirror (--mirror-floor)")
        mirror_names = [floor]
    else:
        mirror_names = []
    fov = camera.fov or 45.0
    target = np.asarray(camera.look_at, float) if camera.look_at is not None else centre
    if camera.look_from is not None:
        eye = np.asarray(camera.look_from, float)
    else:
        # From the front (+Z, glTF's and most models' front), a little above:
        # far enough back that the bounds' front face fills the 16:9 frame.
        extent = hi - lo
        tan_half = math.tan(math.radians(fov) / 2)
        distance = 1.05 * max(extent[1] / 2 / tan_half, extent[0] / 2 / (tan_half * 16 / 9)) + extent[2] / 2
        eye = target + np.array([0.05 * extent[0], 0.2 * extent[1], distance])
        defaults.append(f"camera: framing the bounds from {np.round(eye, 3).tolist()} (--look-from/--look-at/--fov)")
    if np.linalg.norm(eye - target) <= 1e-9 * radius:
        raise InputError(f"--look-from {eye.tolist()}: equals --look-at; the camera needs a direction")
    far = float(np.linalg.norm(eye - centre)) + 4.0 * radius  # the whole bounds and an added floor
    scene["auto"] = {"type": "perspective", "fov": fov, "fov_axis": "y", "near_clip": radius * 1e-3,
                     "far_clip": far, "to_world": _look_at(eye, target),
                     "film": {"type": "hdrfilm", "width": 1280, "height": 720}}
    # Lights that work for an object on a floor and inside a closed room alike:
    # a headlight above the camera, one under the top of the bounds, a fill.
    intensity = 2.0 * radius**2
    extent = hi - lo
    up = np.array([0.0, 1.0, 0.0])
    rig = (("key-light", eye + up * 0.15 * radius, 1.0),
           ("top-light", np.array([centre[0], lo[1] + 0.95 * extent[1], centre[2]]), 0.5),
           ("fill-light", centre + np.array([-0.4 * extent[0], 0.3 * extent[1], 0.4 * extent[2]]), 0.25))
    for label, position, weight in rig:
        scene[label] = {"type": "point", "position": [float(v) for v in position],
                        "intensity": {"type": "rgb", "value": [intensity * weight] * 3}}
    scene["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": [0.55, 0.7, 0.95]}}
    defaults.append("lights: a headlight above the camera, a light under the top of the bounds and a fill; "
                    "a constant sky seen by escaped rays")
    return MeshScene(scene_dict=scene, shape_names=names, defaults=defaults, mirror=mirror_names)


def _look_at(eye, target):
    import mitsuba as mi

    up = [0.0, 1.0, 0.0] if abs(np.dot(np.subtract(target, eye), [0, 1, 0])) < 0.99 * np.linalg.norm(
        np.subtract(target, eye)) else [0.0, 0.0, 1.0]
    return mi.ScalarTransform4f().look_at(origin=[float(v) for v in eye], target=[float(v) for v in target], up=up)


def _floor_transform(centre, height, size):
    import mitsuba as mi

    return (mi.ScalarTransform4f().translate([float(centre[0]), float(height), float(centre[2])])
            @ mi.ScalarTransform4f().rotate([1, 0, 0], -90) @ mi.ScalarTransform4f().scale([size, size, 1.0]))
