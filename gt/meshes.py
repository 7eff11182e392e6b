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

import json
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from ssrtruth.camera import camera_to_world_matrix, framing_distance, pixel_centres, pixel_ray_directions
from ssrtruth.exceptions import InputError
from ssrtruth.images import srgb_decode

from .obj import read_obj
from .sensor import sensor_to_world

__all__ = ["MESH_SUFFIXES", "load_mesh_file", "place_room_camera", "CameraChoice", "MeshScene", "unique_name",
           "find_floor", "FloorChoice"]

MESH_SUFFIXES = (".obj", ".ply", ".gltf", ".glb")
#: Film of the camera added to mesh files, (width, height) pixels.
FILM_SIZE = (1280, 720)
#: A shape is flat when its height is at most this fraction of its largest side ...
FLAT_RATIO = 1e-2
#: ... and at the floor's level within this fraction of the scene's height from the bottom.
FLOOR_BAND = 0.05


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
    room_views: list = field(default_factory=list)  #: candidate (eye, target) pairs inside a closed room
    room_lights: tuple = ()                         #: (ceiling height for lights, headlight lift) in a room


def unique_name(raw: str, taken: set) -> str:
    """``raw`` as a Mitsuba-safe id (``"."`` and other odd characters become ``-``), made unique among ``taken``
    with a ``-2``, ``-3`` ... suffix, and added to it."""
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


def _image_texture(image, factor) -> dict:
    """A Mitsuba ``bitmap`` texture from an in-memory image (PIL) times a linear RGB factor (glTF)."""
    import mitsuba as mi

    pixels = np.asarray(image.convert("RGB"), dtype=np.float64) / 255.0
    linear = srgb_decode(pixels) * np.asarray(factor, dtype=np.float64)[:3]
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

    if suffix == ".ply":
        _check_ply_header(path)
    elif suffix == ".gltf":
        _check_gltf_files(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # process=False: the file's vertices and faces as they are; our own
            # checks refuse NaN and drop degenerate faces, with a message.
            loaded = trimesh.load(str(path), force="scene", process=False)
    except FileNotFoundError as exc:  # a file the glTF refers to
        raise InputError(f"scene {path}: refers to {exc.args[0] if exc.args else 'a file'}, which is not "
                         "found") from None
    except Exception as exc:  # trimesh raises many exception types for broken files
        detail = _one_line(exc)
        if "unexpected length" in detail:  # trimesh's word for binary PLY data cut short (or padded)
            raise InputError(f"scene {path}: truncated or corrupt PLY: its data is not as long as its header "
                             "says") from None
        raise InputError(f"scene {path}: cannot be read as {suffix[1:].upper()} ({detail})") from None
    gltf = suffix in (".gltf", ".glb")
    try:
        parts = _trimesh_parts(loaded, gltf=gltf)
    except InputError:
        raise
    except (TypeError, ValueError, AttributeError, IndexError, KeyError) as exc:
        # Values of the wrong type that trimesh passes on (a material's texture ``false``, a node tree
        # without a path from the root): the file is malformed, said in one line.
        raise InputError(f"scene {path}: cannot be read as {suffix[1:].upper()} (malformed: {_one_line(exc)})") \
            from None
    if not parts:
        raise InputError(f"scene {path}: contains no triangles")
    return parts


def _trimesh_parts(loaded, *, gltf: bool) -> list[_Part]:
    """The objects of a trimesh scene, placed with their scene-graph transforms."""
    import trimesh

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
    return parts


def _check_ply_header(path: Path) -> None:
    """One-line errors for what trimesh reports obscurely: no PLY magic, a header cut short."""
    with open(path, "rb") as handle:
        head = handle.read(65536)
    if not head.startswith(b"ply"):
        raise InputError(f"scene {path}: not a PLY file (it does not start with 'ply')")
    if b"end_header" not in head:
        raise InputError(f"scene {path}: truncated or corrupt PLY: its header has no end_header line")


def _check_gltf_files(path: Path) -> None:
    """A .gltf's JSON and the files it refers to: a missing buffer is an error,
    a missing image a warning (trimesh drops it; the base-colour factor is used)."""
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"scene {path}: not a glTF file (invalid JSON: {_one_line(exc)})") from None
    if not isinstance(document, dict):
        raise InputError(f"scene {path}: not a glTF file (its JSON is not an object)")
    for kind in ("buffers", "images"):
        entries = document.get(kind)
        if entries is not None and not isinstance(entries, list):
            raise InputError(f"scene {path}: not a valid glTF file (its {kind!r} is not an array)")
        for entry in entries or []:
            uri = entry.get("uri") if isinstance(entry, dict) else None
            if not isinstance(uri, str) or uri.startswith("data:"):
                continue
            if not (path.parent / unquote(uri)).is_file():
                if kind == "buffers":
                    raise InputError(f"scene {path}: buffer file {unquote(uri)} not found")
                warnings.warn(f"scene {path}: texture {unquote(uri)} not found; using the base-colour factor",
                              stacklevel=4)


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


def _mitsuba_mesh(name: str, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None, bsdf,
                  texcoords: np.ndarray | None = None):
    """An ``mi.Mesh``; ``bsdf`` a dict (made two-sided) or a loaded ``mi.BSDF`` (set as it is: a Mitsuba XML
    shape's own)."""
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
    if isinstance(bsdf, dict):
        # Users' meshes often mix face windings: every material is two-sided.
        bsdf = mi.load_dict({"type": "twosided", "bsdf": bsdf})
    mesh.set_bsdf(bsdf)
    return mesh


@dataclass
class _Object:
    """A part after the checks: degenerate faces dropped, only the vertices its faces use."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    bsdf: dict
    normals: np.ndarray | None
    texcoords: np.ndarray | None
    face_normals: np.ndarray   # (F, 3) unit, from the winding
    areas: np.ndarray          # (F,)

    @classmethod
    def from_faces(cls, name: str, vertices: np.ndarray, faces: np.ndarray, bsdf, normals, texcoords) -> _Object:
        """An object whose face normals and areas are computed from its triangles (zero-area faces kept)."""
        triangles = vertices[faces]
        cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        areas = 0.5 * np.linalg.norm(cross, axis=1)
        return cls(name, vertices, faces, bsdf, normals, texcoords, cross / np.maximum(2.0 * areas, 1e-300)[:, None],
                   areas)

    def subset(self, mask: np.ndarray, name: str) -> _Object:
        """The faces where ``mask`` holds, with only the vertices they use."""
        used, local = np.unique(self.faces[mask], return_inverse=True)
        return _Object(name, self.vertices[used], local.reshape(-1, 3), self.bsdf,
                       None if self.normals is None else self.normals[used],
                       None if self.texcoords is None else self.texcoords[used],
                       self.face_normals[mask], self.areas[mask])


def _checked_objects(path: Path, parts: list[_Part]) -> list[_Object]:
    objects = []
    dropped = total = 0
    for part in parts:
        vertices, faces = np.asarray(part.vertices, dtype=np.float64), np.asarray(part.faces, dtype=np.int64)
        bad = ~np.all(np.isfinite(vertices), axis=1)
        if bad.any():
            raise InputError(f"scene {path}: object {part.name!r} has NaN or infinite vertex positions "
                             f"({int(bad.sum())} of {len(vertices)} vertices, the first at index {int(np.argmax(bad))})")
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise InputError(f"scene {path}: object {part.name!r} has face indices outside its {len(vertices)} vertices")
        whole = _Object.from_faces(str(part.name), vertices, faces, part.bsdf, _checked_normals(path, part),
                                   None if part.texcoords is None else np.asarray(part.texcoords, np.float64))
        keep = whole.areas > 0  # degenerate (zero-area) faces only: tiny ones are real geometry
        total += len(faces)
        dropped += int(np.count_nonzero(~keep))
        if not keep.any():
            continue  # only degenerate faces
        # Only the vertices faces use: PLY scans carry stray ones, and Mitsuba's
        # bounds of a shape (the cubemap probe's) count every vertex.
        objects.append(whole.subset(keep, whole.name))
    if not objects:
        raise InputError(f"scene {path}: every face is degenerate (zero area; {total} faces)")
    if dropped:
        warnings.warn(f"scene {path}: dropped {dropped} degenerate (zero-area) faces of {total}", stacklevel=3)
    return objects


#: A side of the bounds is walled where wall faces cover this share of it.
ROOM_COVERAGE = 0.75


def _closed_room(objects: list[_Object], lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether the geometry is a closed room: each of the six sides of the bounds
    is walled (faces within 5 % of the extent of that side, facing along its
    axis, cover at least :data:`ROOM_COVERAGE` of a 16 x 16 grid on it) and most
    of that wall area faces inwards (a closed object's shell faces outwards).

    Measured on the third-party assets (coverage of the least covered side /
    inward share): conference room 0.97 / 0.95; Cornell boxes 0.0-0.17 (their
    open front) / 0.97-1.0; teapot 0.0 / 0.47; bunny 0.02 / 0.0.
    """
    rng = np.random.default_rng(0)  # deterministic sample points
    extent = np.maximum(hi - lo, 1e-30)
    triangles = np.concatenate([o.vertices[o.faces] for o in objects])
    normals = np.concatenate([o.face_normals for o in objects])
    areas = np.concatenate([o.areas for o in objects])
    centroids = triangles.mean(axis=1)
    cells, samples = 16, 4096
    inward_area = wall_area = 0.0
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        for side, plane in ((-1.0, lo[axis]), (1.0, hi[axis])):
            wall = (np.abs(centroids[:, axis] - plane) <= 0.05 * extent[axis]) & (np.abs(normals[:, axis]) > 0.9)
            if not wall.any():
                return False
            area, chosen = areas[wall], triangles[wall]
            # Area-uniform points on the wall faces, binned on the side's grid.
            pick = rng.choice(len(area), size=samples, p=area / area.sum())
            r1, r2 = np.sqrt(rng.random(samples)), rng.random(samples)
            points = ((1 - r1)[:, None] * chosen[pick, 0] + (r1 * (1 - r2))[:, None] * chosen[pick, 1]
                      + (r1 * r2)[:, None] * chosen[pick, 2])
            cell = np.clip(((points[:, others] - lo[others]) / extent[others] * cells).astype(int), 0, cells - 1)
            grid = np.zeros((cells, cells), bool)
            grid[cell[:, 0], cell[:, 1]] = True
            if grid.mean() < ROOM_COVERAGE:
                return False
            inward_area += float(area[-side * normals[wall, axis] > 0].sum())
            wall_area += float(area.sum())
    return inward_area > 0.5 * wall_area


def _split_floor(objects: list[_Object], lo: np.ndarray, hi: np.ndarray, taken: set) -> list[str]:
    """Split the floor (the upward faces at the most covered level in the
    bottom 5 % of the bounds: a room's own floor, or a floor that is part of
    one big mesh) out of the objects that hold it, as shapes named ``floor``;
    their names, empty where it covers under a quarter of the bounds'
    footprint."""
    height = hi[1] - lo[1]
    candidates = []
    for index, o in enumerate(objects):
        centroid_y = o.vertices[o.faces][:, :, 1].mean(axis=1)
        # Facing up: a room's faces face inwards (:func:`_closed_room`), and
        # the down-facing soles of furniture at that level are no floor.
        low = (o.face_normals[:, 1] > 0.9) & (centroid_y <= lo[1] + FLOOR_BAND * height)
        candidates.append((index, centroid_y, low))
    if not candidates:
        return []
    heights = np.concatenate([y[low] for _, y, low in candidates])
    weights = np.concatenate([objects[i].areas[low] for i, _, low in candidates])
    if not heights.size:
        return []
    # The floor's level: the area-weighted mean height in the area-weighted
    # mode bin (0.5 % of the height); its faces lie within 0.1 % of the height
    # of that level (the conference room: 2 floor triangles, 160 tiny faces of
    # furniture feet on it; 14,900 more at up to 0.4 % above are not taken).
    bins = np.floor((heights - lo[1]) / (0.005 * height)).astype(int)
    mode = bins == np.argmax(np.bincount(bins, weights=weights))
    level = float(np.average(heights[mode], weights=weights[mode]))
    masks = [(i, low & (np.abs(y - level) <= 0.001 * height)) for i, y, low in candidates]
    if sum(float(objects[i].areas[m].sum()) for i, m in masks) < 0.25 * (hi - lo)[0] * (hi - lo)[2]:
        return []
    names = []
    for i, mask in masks:
        if not mask.any():
            continue
        floor = objects[i].subset(mask, unique_name("floor", taken))
        if mask.all():
            objects[i] = floor
        else:
            objects[i] = objects[i].subset(~mask, objects[i].name)
            objects.append(floor)
        names.append(floor.name)
    return names


@dataclass(frozen=True)
class FloorChoice:
    """What :func:`find_floor` found: the floor's shape names and how (``"object"``: a whole flat shape;
    ``"split"``: faces split out of the objects, which :func:`find_floor` has replaced; ``""``: none)."""

    names: tuple = ()
    how: str = ""


def find_floor(objects: list[_Object], lo, hi, taken: set, *, flat_shapes=()) -> FloorChoice:
    """The largest floor near the bottom of the bounds ``lo``-``hi``: a flat
    object (a closed object's base is no floor) or one of ``flat_shapes``
    (``(area, name)`` of flat horizontal shapes that are no ``_Object``, such
    as a Mitsuba rectangle) whose horizontal area near the bottom covers a
    quarter of the bounds' footprint; else the upward faces at the floor level,
    split out of the objects that hold them (:func:`_split_floor`; ``objects``
    is changed in place). Used by mesh files and Mitsuba XML scenes alike."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    extent = hi - lo
    floors = list(flat_shapes)
    for o in objects:
        flat = np.ptp(o.vertices[:, 1]) <= FLAT_RATIO * max(float(np.ptp(o.vertices, axis=0).max()), 1e-30)
        if flat:
            horizontal = np.abs(o.face_normals[:, 1]) > 0.9
            low = o.vertices[o.faces][:, :, 1].mean(axis=1) <= lo[1] + FLOOR_BAND * extent[1]
            floors.append((float(o.areas[horizontal & low].sum()), o.name))
    area, floor = max(floors, default=(0.0, None))
    if floor is not None and area >= 0.25 * extent[0] * extent[2]:
        return FloorChoice((floor,), "object")
    split = _split_floor(objects, lo, hi, taken)
    return FloorChoice(tuple(split), "split" if split else "")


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
    objects = _checked_objects(path, _read_parts(path))
    lo = np.min([o.vertices.min(axis=0) for o in objects], axis=0)
    hi = np.max([o.vertices.max(axis=0) for o in objects], axis=0)
    extent = hi - lo
    centre, radius = (lo + hi) / 2, max(float(np.linalg.norm(extent)) / 2, 1e-6)
    room = _closed_room(objects, lo, hi)
    taken: set = set()
    for o in objects:
        o.name = unique_name(o.name, taken)
    defaults, mirror_names, added_floor = [], [], None
    if mirror_floor:
        # The largest horizontal surface near the bottom of the bounds: a flat
        # object, or a room's own floor (or a floor inside one big mesh), split out.
        choice = find_floor(objects, lo, hi, taken)
        mirror_names = list(choice.names)
        if choice.how == "split":
            what = "the room's floor faces" if room else "the upward faces at the floor level"
            defaults.append(f"floor: {what}, split out of the file's object as {mirror_names}")
        if not mirror_names:
            added_floor = unique_name("floor", taken)
            mirror_names = [added_floor]
            defaults.append(f"floor: added a {5 * radius:.3g}-unit plane under the bounds (the file has none)")
        shown = mirror_names[0] if len(mirror_names) == 1 else mirror_names
        defaults.append(f"mirror: {shown!r} {'is a perfect mirror' if len(mirror_names) == 1 else 'are perfect mirrors'}"
                        " (--mirror-floor)")
    scene = {"type": "scene"}
    names = []
    for o in objects:
        scene[o.name] = _mitsuba_mesh(o.name, o.vertices, o.faces, o.normals, o.bsdf, o.texcoords)
        names.append(o.name)
    if added_floor is not None:
        size = 2.5 * radius
        scene[added_floor] = {"type": "rectangle", "to_world": _floor_transform(centre, lo[1] - 1e-3 * radius, size),
                              "bsdf": {"type": "diffuse"}}
        names.append(added_floor)

    inside = room and camera.look_from is None
    fov = camera.fov or (60.0 if inside else 45.0)
    room_views = []
    if inside:
        # Candidates inside: near either end of the longest horizontal axis,
        # looking along it and a little down (the floor in view); the one that
        # sees the most front faces is chosen once the scene is built
        # (:func:`place_room_camera`: rooms hold closed blocks, pillars, cupboards).
        axis = 0 if extent[0] >= extent[2] else 2
        across = 2 - axis
        for inset in (0.05, 0.15, 0.3):
            for lateral in (0.5, 0.25, 0.75):
                for start, end in ((lo[axis], hi[axis]), (hi[axis], lo[axis])):
                    eye, far_end = np.empty(3), np.empty(3)
                    eye[axis] = start + np.sign(end - start) * inset * extent[axis]
                    far_end[axis] = end - np.sign(end - start) * 0.05 * extent[axis]
                    eye[across] = far_end[across] = lo[across] + lateral * extent[across]
                    eye[1], far_end[1] = lo[1] + 0.6 * extent[1], lo[1] + 0.35 * extent[1]
                    target = np.asarray(camera.look_at, float) if camera.look_at is not None else far_end
                    room_views.append((eye, target))
        eye, target = room_views[0]
        defaults.append(f"camera: inside the closed room (every side of its bounds walled, the walls facing in), "
                        f"along its longest horizontal axis ({'xyz'[axis]}), fov {fov:g}; "
                        "(--look-from/--look-at/--fov)")
    else:
        target = np.asarray(camera.look_at, float) if camera.look_at is not None else centre
        if camera.look_from is not None:
            eye = np.asarray(camera.look_from, float)
        else:
            # From the front (+Z, glTF's and most models' front), a little above:
            # far enough back that the bounds' front face fills the frame.
            distance = 1.05 * framing_distance(half_width=extent[0] / 2, half_height=extent[1] / 2, fov_y=fov,
                                               aspect=FILM_SIZE[0] / FILM_SIZE[1]) + extent[2] / 2
            eye = target + np.array([0.05 * extent[0], 0.2 * extent[1], distance])
            defaults.append(f"camera: framing the bounds from {np.round(eye, 3).tolist()} "
                            "(--look-from/--look-at/--fov)")
    if np.linalg.norm(eye - target) <= 1e-9 * radius:
        raise InputError.for_parameter("look_from", eye.tolist(),
                                       "equals the point looked at; the camera needs a direction")
    far = float(np.linalg.norm(eye - centre)) + 4.0 * radius  # the whole bounds and an added floor
    scene["auto"] = {"type": "perspective", "fov": fov, "fov_axis": "y", "near_clip": radius * 1e-3,
                     "far_clip": far, "to_world": sensor_to_world(_camera_to_world(eye, target)),
                     "film": {"type": "hdrfilm", "width": FILM_SIZE[0], "height": FILM_SIZE[1]}}
    # Lights that work for an object on a floor and inside a closed room alike:
    # a headlight above the camera (under the ceiling in a room), one under the
    # top of the bounds, a fill.
    intensity = 2.0 * radius**2
    key = eye + np.array([0.0, 0.15 * radius, 0.0])
    if room:
        key[1] = min(key[1], lo[1] + 0.9 * extent[1])
    rig = (("key-light", key, 1.0),
           ("top-light", np.array([centre[0], lo[1] + 0.95 * extent[1], centre[2]]), 0.5),
           ("fill-light", centre + np.array([-0.4 * extent[0], 0.3 * extent[1], 0.4 * extent[2]]), 0.25))
    for label, position, weight in rig:
        scene[label] = {"type": "point", "position": [float(v) for v in position],
                        "intensity": {"type": "rgb", "value": [intensity * weight] * 3}}
    scene["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": [0.55, 0.7, 0.95]}}
    defaults.append("lights: a headlight above the camera, a light under the top of the bounds and a fill; "
                    "a constant sky seen by escaped rays")
    return MeshScene(scene_dict=scene, shape_names=names, defaults=defaults, mirror=mirror_names,
                     room_views=room_views, room_lights=(lo[1] + 0.9 * extent[1], 0.15 * radius))


def _camera_to_world(eye, target) -> np.ndarray:
    """The added camera's (4, 4) camera-to-world matrix: world +Y up, +Z where the view is near vertical."""
    forward = np.subtract(target, eye)
    up = [0.0, 1.0, 0.0] if abs(forward[1]) < 0.99 * np.linalg.norm(forward) else [0.0, 0.0, 1.0]
    return camera_to_world_matrix(eye=eye, target=target, up=up)


def _view_directions(eye, target, fov: float, columns: int = 32, rows: int = 18) -> np.ndarray:
    """(rows * columns, 3) unit world directions through the pixel centres of a coarse image of the
    added camera's view (vertical ``fov`` in degrees; 32 x 18 has the film's 16:9 aspect)."""
    px, py = pixel_centres(columns, rows)
    view = np.stack(pixel_ray_directions(px.ravel(), py.ravel(), width=columns, height=rows, fov_y=fov), axis=-1)
    return view @ _camera_to_world(eye, target)[:3, :3].T


def front_face_shares(mitsuba_scene, views: list, fov: float) -> list[tuple[float, float]]:
    """For each view ``(eye, target)``: the share of its rays (a 32 x 18 grid)
    that hit a surface from its front (the side its winding's normal points to),
    and their median hit distance (0 without such hits). One wavefront for all
    views, so one kernel (scalars would be baked into one kernel per view)."""
    import mitsuba as mi

    grids = [_view_directions(eye, target, fov) for eye, target in views]
    count = len(grids[0])
    d = np.ascontiguousarray(np.concatenate(grids), np.float32)
    o = np.ascontiguousarray(np.repeat([eye for eye, _ in views], count, axis=0), np.float32)
    ray = mi.Ray3f(mi.Point3f(o[:, 0], o[:, 1], o[:, 2]), mi.Vector3f(d[:, 0], d[:, 1], d[:, 2]))
    si = mitsuba_scene.ray_intersect(ray)
    front = si.is_valid().numpy() & (np.sum(si.n.numpy().T * d, axis=1) < 0)
    distance = si.t.numpy()
    out = []
    for k in range(len(views)):
        chosen = slice(k * count, (k + 1) * count)
        hits = distance[chosen][front[chosen]]
        out.append((float(front[chosen].mean()), float(np.median(hits)) if hits.size else 0.0))
    return out


def place_room_camera(mitsuba_scene, loaded: MeshScene) -> None:
    """Move the camera of a room (``loaded.room_views``) to the candidate view
    that sees the most front faces (ties: the deeper view), with its headlight;
    the choice is added to ``loaded.defaults``."""
    import mitsuba as mi

    if not loaded.room_views:
        return
    sensor = mitsuba_scene.sensors()[0]
    params = mi.traverse(mitsuba_scene)
    fov = float(loaded.scene_dict["auto"]["fov"])
    scores = [(round(share, 2), depth) for share, depth in front_face_shares(mitsuba_scene, loaded.room_views, fov)]
    best = max(range(len(scores)), key=lambda k: scores[k])
    eye, target = loaded.room_views[best]
    sensor_key = next(k for k in params.keys() if k.endswith("to_world") and k.startswith(f"{sensor.id()}."))
    to_world = sensor_to_world(_camera_to_world(eye, target))
    params[sensor_key] = to_world
    ceiling, lift = loaded.room_lights
    key = [float(eye[0]), float(min(eye[1] + lift, ceiling)), float(eye[2])]
    if "key-light.position" in params:
        params["key-light.position"] = mi.Point3f(*key)
    params.update()
    loaded.scene_dict["auto"]["to_world"] = to_world
    loaded.scene_dict["key-light"]["position"] = key
    line = next(k for k, text in enumerate(loaded.defaults) if text.startswith("camera: inside"))
    loaded.defaults[line] = loaded.defaults[line].replace(
        "; (", f"; from {np.round(eye, 3).tolist()} towards {np.round(target, 3).tolist()}, the best of "
               f"{len(scores)} candidate views ({100 * scores[best][0]:.0f} % of its rays on front faces) (")


def _floor_transform(centre, height, size):
    import mitsuba as mi

    return (mi.ScalarTransform4f().translate([float(centre[0]), float(height), float(centre[2])])
            @ mi.ScalarTransform4f().rotate([1, 0, 0], -90) @ mi.ScalarTransform4f().scale([size, size, 1.0]))
