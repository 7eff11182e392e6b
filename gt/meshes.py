"""Users' mesh files (OBJ + MTL, PLY, glTF/GLB) as Mitsuba scenes, through trimesh.

Mitsuba rejects OBJ files with negative indices and ignores MTL files; trimesh
reads both, so every format goes through it and becomes ``mi.Mesh`` shapes with
per-object ids. Files carry no camera or lights: a camera framing the bounds,
a three-point light rig and a sky for escaped rays are added, and
:data:`MeshScene.defaults` says which were.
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


def _bsdf(material) -> dict:
    """A Mitsuba BSDF from a trimesh (glTF) material: metallic-roughness to a
    rough conductor or rough plastic; grey diffuse without a material (PLY)."""
    import trimesh

    if isinstance(material, trimesh.visual.material.PBRMaterial):
        base = np.asarray(material.baseColorFactor if material.baseColorFactor is not None else [255] * 4, float)
        base = base[:3] / (255.0 if base.max() > 1.0 else 1.0)
        metallic = float(material.metallicFactor if material.metallicFactor is not None else 1.0)
        roughness = float(material.roughnessFactor if material.roughnessFactor is not None else 1.0)
        alpha = max(roughness**2, 1e-3)
        if metallic >= 0.5:
            return {"type": "roughconductor", "alpha": alpha, "specular_reflectance": {"type": "rgb",
                                                                                     "value": base.tolist()}}
        if roughness >= 0.9:
            return {"type": "diffuse", "reflectance": {"type": "rgb", "value": base.tolist()}}
        return {"type": "roughplastic", "alpha": alpha, "diffuse_reflectance": {"type": "rgb", "value": base.tolist()}}
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.8, 0.8, 0.8]}}


def _bsdf_from_mtl(material) -> dict:
    """A Mitsuba BSDF from MTL values: ``Kd`` as the diffuse base, ``Ks`` as a
    reflective lobe. ``illum`` 3, 5, 6 and 7 ask for ray-traced (mirror)
    reflection; otherwise the Phong exponent ``Ns`` gives a Beckmann roughness
    (Walter et al. 2007: ``alpha = sqrt(2 / (Ns + 2))``)."""
    if material is None:
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.8, 0.8, 0.8]}}
    kd, ks = np.asarray(material.kd, float), np.asarray(material.ks, float)
    if ks.max() <= 1e-3:
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": kd.tolist()}}
    alpha = 0.0 if material.illum in (3, 5, 6, 7) else float(np.sqrt(2.0 / (max(material.ns, 0.0) + 2.0)))
    specular = {"type": "rgb", "value": ks.tolist()}
    if kd.max() < 0.05:  # no real diffuse base: a metal
        if alpha < 0.02:
            return {"type": "conductor", "material": "none", "specular_reflectance": specular}
        return {"type": "roughconductor", "alpha": alpha, "specular_reflectance": specular}
    base = {"type": "rgb", "value": kd.tolist()}
    if alpha < 0.02:
        return {"type": "plastic", "diffuse_reflectance": base, "specular_reflectance": specular}
    return {"type": "roughplastic", "alpha": alpha, "diffuse_reflectance": base, "specular_reflectance": specular}


def _read_parts(path: Path) -> list:
    """(name, vertices, faces, normals or None, bsdf dict) per object of a mesh file."""
    suffix = path.suffix.lower()
    if suffix == ".obj":
        from .obj import read_obj

        objects, materials = read_obj(path)
        return [(o.name, o.vertices, o.faces, o.normals, _bsdf_from_mtl(materials.get(o.material)))
                for o in objects]
    import trimesh

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(str(path), force="scene")
    except Exception as exc:  # trimesh raises many exception types for broken files
        raise InputError(f"scene {path}: cannot be read as {suffix[1:].upper()} ({exc})") from None
    parts = []
    for name, mesh in loaded.geometry.items():
        if not isinstance(mesh, trimesh.Trimesh) or not len(mesh.faces):
            continue
        # Place instances with their scene-graph transforms.
        for node in loaded.graph.geometry_nodes.get(name, [name]):
            matrix, _ = loaded.graph[node]
            vertices = trimesh.transformations.transform_points(mesh.vertices, matrix)
            material = getattr(mesh.visual, "material", None)
            parts.append((node, vertices, np.asarray(mesh.faces, np.int64), None,
                          _bsdf(material) if suffix in (".gltf", ".glb") else _bsdf(None)))
    if not parts:
        raise InputError(f"scene {path}: contains no triangles")
    return parts


def _mitsuba_mesh(name: str, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None, bsdf: dict):
    import mitsuba as mi

    mesh = mi.Mesh(name, vertex_count=len(vertices), face_count=len(faces), has_vertex_normals=normals is not None,
                   props=mi.Properties())
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(vertices, dtype=np.float32).ravel())
    params["faces"] = mi.UInt32(np.ascontiguousarray(faces, dtype=np.uint32).ravel())
    if normals is not None:
        params["vertex_normals"] = mi.Float(np.ascontiguousarray(normals, dtype=np.float32).ravel())
    params.update()
    # Users' meshes often mix face windings: every material is two-sided.
    mesh.set_bsdf(mi.load_dict({"type": "twosided", "bsdf": bsdf}))
    return mesh


def load_mesh_file(path: Path, *, camera: CameraChoice | None = None, mirror_floor: bool = False) -> MeshScene:
    """Read a mesh file into a Mitsuba scene dict (shapes as ``mi.Mesh`` objects).

    Raises
    ------
    InputError
        Unreadable or empty file, non-finite vertices.
    """
    camera = camera or CameraChoice()
    parts = _read_parts(path)
    shapes, names, taken = {}, [], set()
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    floors = []
    for raw_name, vertices, faces, normals, bsdf in parts:
        vertices = np.asarray(vertices, dtype=np.float64)
        if not np.all(np.isfinite(vertices)):
            raise InputError(f"scene {path}: object {raw_name!r} has NaN or infinite vertex positions")
        triangles = vertices[faces]
        cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        areas = 0.5 * np.linalg.norm(cross, axis=1)
        keep = areas > 0  # degenerate (zero-area) faces only: tiny ones are real geometry
        if not keep.any():
            continue  # only degenerate faces
        name = _name(str(raw_name), taken)
        shapes[name] = _mitsuba_mesh(name, vertices, faces[keep], normals, bsdf)
        names.append(name)
        used = triangles[keep].reshape(-1, 3)  # bounds of what faces use (PLY scans carry stray vertices)
        lo, hi = np.minimum(lo, used.min(axis=0)), np.maximum(hi, used.max(axis=0))
        face_normals = cross[keep] / (2.0 * areas[keep][:, None])
        horizontal = np.abs(face_normals[:, 1]) > 0.9
        flat = np.ptp(vertices[:, 1]) <= 1e-2 * max(float(np.ptp(vertices, axis=0).max()), 1e-30)
        if flat:  # a floor is a plane, not the base of a closed object
            floors.append((name, triangles[keep][horizontal].mean(axis=1)[:, 1], areas[keep][horizontal]))
    if not shapes:
        raise InputError(f"scene {path}: every face is degenerate")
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
