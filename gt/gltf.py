"""A loaded scene as binary glTF 2.0 (``scene.glb``), so that an engine can render the frame we rendered.

What goes in: every shape as the triangles the rasterizer draws (Mitsuba's
own world-space vertex buffers; spheres and disks tessellated, see
:mod:`ssrtruth.gt.drawables`, whose readers this reuses), one material per
shape in glTF's metallic-roughness model, the view's camera, and the point,
spot and directional lights as ``KHR_lights_punctual``. Coordinates are the
scene's world space unchanged, which glTF reads as right-handed, +Y up,
metres (the bundled scenes are +Y up, one unit a metre); an engine's glTF
importer then applies its own axis change, the one
:attr:`ssrtruth.conventions.Convention.world_basis` records.

Materials (glTF 2.0 spec, 'Metallic-roughness material', appendix B: the
BRDF's alpha is ``roughness^2``):

- ``baseColorFactor``: the diffuse reflectance Mitsuba's
  ``eval_diffuse_reflectance`` gives, or 1 with a ``baseColorTexture`` (PNG,
  sRGB-encoded as the spec requires) where it varies over the surface;
- ``roughnessFactor = sqrt(alpha)`` of the BSDF (0 for delta lobes), 1 on
  non-reflective shapes;
- conductors and ``--mirror`` overrides: ``metallicFactor`` 1 and the base
  colour their Fresnel ``R0``; reflective dielectrics: ``metallicFactor`` 0 and
  ``KHR_materials_ior`` with ``ior = (1 + sqrt(R0)) / (1 - sqrt(R0))``;
- area emitters: ``emissiveFactor`` (with ``KHR_materials_emissive_strength``
  above 1); they light nothing in an engine without global illumination.

Light intensities are Mitsuba's radiometric values (W/sr for point and spot
lights, W/m² for directional ones) where glTF asks for candela and lux; the
file says so in each light's ``extras``. An environment emitter is not
exported (glTF has no environment light); the summary's warnings say so.

The file is written here rather than with trimesh's exporter, which stores
base colours as 8-bit and writes the camera's aspect as a ratio of angles;
trimesh reads it back (the tests do).
"""

from __future__ import annotations

import io
import json
import math
import struct
from dataclasses import dataclass, field

import numpy as np

from ssrtruth.camera import Camera, camera_to_world_matrix

__all__ = ["GlbScene", "scene_glb", "GLB_MAGIC"]

GLB_MAGIC = b"glTF"
_JSON_CHUNK, _BIN_CHUNK = 0x4E4F534A, 0x004E4942
_FLOAT, _UNSIGNED_INT = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TRIANGLES = 4
#: Radiometric intensities are written unchanged; engines wanting photometric units multiply by this (lm/W).
_RADIOMETRIC_NOTE = ("Mitsuba's radiometric intensity ({unit}) written unchanged where glTF expects {photometric}; "
                     "multiply by 683 lm/W for photometric units")


@dataclass(eq=False)
class GlbScene:
    """A scene as a glTF binary, and what it holds.

    Attributes
    ----------
    data : bytes
        The ``.glb`` file.
    triangles : int
        Triangles over all meshes (one mesh per drawn shape).
    materials : int
    lights : int
        ``KHR_lights_punctual`` lights.
    shapes : tuple of str
        The shapes written, in order (shapes without triangles are left out).
    warnings : list of str
        What could not be written (environment emitters, area lights as lights).
    """

    data: bytes
    triangles: int
    materials: int
    lights: int
    shapes: tuple
    warnings: list = field(default_factory=list)


class _Buffer:
    """The binary chunk: bufferViews and accessors appended one array at a time (4-byte aligned)."""

    def __init__(self, tree: dict):
        self.tree = tree
        self.data = io.BytesIO()

    def view(self, payload: bytes, target: int | None = None) -> int:
        offset = self.data.tell()
        self.data.write(payload)
        self.data.write(b"\0" * (-len(payload) % 4))
        entry = {"buffer": 0, "byteOffset": offset, "byteLength": len(payload)}
        if target is not None:
            entry["target"] = target
        self.tree["bufferViews"].append(entry)
        return len(self.tree["bufferViews"]) - 1

    def accessor(self, array: np.ndarray, kind: str, *, target: int, bounds: bool = False) -> int:
        array = np.ascontiguousarray(array)
        component = _UNSIGNED_INT if array.dtype == np.uint32 else _FLOAT
        entry = {"bufferView": self.view(array.tobytes(), target), "componentType": component,
                 "count": int(array.shape[0]), "type": kind}
        if bounds:  # required for POSITION
            entry["min"] = [float(v) for v in array.min(axis=0)]
            entry["max"] = [float(v) for v in array.max(axis=0)]
        self.tree["accessors"].append(entry)
        return len(self.tree["accessors"]) - 1


def _weld(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows of (N, 8) float32 corners and each corner's row: ``unique[inverse] == corners``.

    Rows compare by their bits, sorted as four 64-bit words (``lexsort``: a
    tenth of ``np.unique(axis=0)``'s time on a tessellated sphere).
    """
    corners = np.ascontiguousarray(corners, dtype=np.float32)
    keys = corners.view(np.uint64).reshape(len(corners), -1)
    order = np.lexsort(keys.T[::-1])
    ordered = keys[order]
    first = np.ones(len(keys), dtype=bool)
    first[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    inverse = np.empty(len(keys), dtype=np.int64)
    inverse[order] = np.cumsum(first) - 1
    return corners[order[first]], inverse


def _column_major(matrix: np.ndarray) -> list:
    """glTF's ``matrix``: 16 numbers, column by column."""
    return [float(v) for v in np.asarray(matrix, dtype=np.float64).T.ravel()]


def _png(texture: np.ndarray) -> bytes:
    from PIL import Image

    from ssrtruth.images import srgb_encode, to_uint8

    buffer = io.BytesIO()
    Image.fromarray(to_uint8(srgb_encode(texture))).save(buffer, format="PNG")
    return buffer.getvalue()


def _ior(r0: float) -> float:
    """Index of refraction of a dielectric with normal-incidence reflectance ``r0`` (inverse of Schlick's R0)."""
    root = math.sqrt(min(max(r0, 0.0), 0.99))
    return (1.0 + root) / (1.0 - root)


def _material(item, kind: str, source: str, tree: dict, buffer: _Buffer, used: set) -> dict:
    reflective = bool(item.reflective)
    metal = reflective and (source == "mirror override" or "Conductor" in kind)
    pbr: dict = {"metallicFactor": 1.0 if metal else 0.0,
                 "roughnessFactor": min(math.sqrt(max(float(item.roughness), 0.0)), 1.0) if reflective else 1.0}
    if metal:
        pbr["baseColorFactor"] = [*(float(v) for v in item.r0), 1.0]
    elif item.texture is not None:
        tree["images"].append({"bufferView": buffer.view(_png(item.texture)), "mimeType": "image/png"})
        tree["textures"].append({"source": len(tree["images"]) - 1, "sampler": 0})
        pbr["baseColorFactor"] = [1.0, 1.0, 1.0, 1.0]
        pbr["baseColorTexture"] = {"index": len(tree["textures"]) - 1}
    else:
        pbr["baseColorFactor"] = [*(float(v) for v in item.base_color), 1.0]
    material = {"name": item.name, "pbrMetallicRoughness": pbr, "doubleSided": bool(item.twosided),
                "extras": {"ssrtruth": {"shape": item.name, "shape_index": int(item.shape_index), "bsdf": kind,
                                        "reflective": reflective, "alpha": float(item.roughness),
                                        "r0": [float(v) for v in item.r0], "source": source}}}
    extensions = {}
    if reflective and not metal:
        extensions["KHR_materials_ior"] = {"ior": _ior(float(np.mean(item.r0)))}
    emission = np.asarray(item.emission, dtype=np.float64)
    strength = float(emission.max()) if emission.size else 0.0
    if strength > 0.0:
        material["emissiveFactor"] = [float(v) for v in (emission / strength if strength > 1.0 else emission)]
        if strength > 1.0:
            extensions["KHR_materials_emissive_strength"] = {"emissiveStrength": strength}
    if extensions:
        material["extensions"] = extensions
        used.update(extensions)
    return material


def _light_node(light, index: int) -> dict:
    node = {"name": light.name, "extensions": {"KHR_lights_punctual": {"light": index}}}
    if light.kind == "point":
        node["translation"] = [float(v) for v in light.position]
        return node
    forward = np.asarray(light.direction, dtype=np.float64)
    up = [0.0, 1.0, 0.0] if abs(forward[1]) < 0.9 * np.linalg.norm(forward) else [1.0, 0.0, 0.0]
    # A glTF spot or directional light shines down its node's local -Z, like a camera looks.
    node["matrix"] = _column_major(camera_to_world_matrix(eye=light.position, up=up, forward=forward))
    return node


def _light(light) -> dict:
    intensity = np.asarray(light.intensity, dtype=np.float64)
    peak = float(intensity.max())
    colour = intensity / peak if peak > 0 else np.ones(3)
    entry = {"name": light.name, "type": light.kind, "color": [float(v) for v in colour], "intensity": peak}
    if light.kind == "spot":
        outer = min(float(light.cutoff), math.pi / 2)
        # glTF asks 0 <= inner < outer <= pi/2; Mitsuba's beam_width may equal its cutoff_angle.
        entry["spot"] = {"innerConeAngle": min(float(light.beam), outer * (1.0 - 1e-6)), "outerConeAngle": outer}
    unit, photometric = ("W/m^2", "lux") if light.kind == "directional" else ("W/sr", "candela")
    entry["extras"] = {"ssrtruth": {"intensity_units": _RADIOMETRIC_NOTE.format(unit=unit, photometric=photometric)}}
    return entry


def _camera_node(camera: Camera, view: str) -> tuple[dict, dict]:
    entry = {"name": view, "type": "perspective",
             "perspective": {"yfov": math.radians(camera.fov_y), "aspectRatio": camera.width / camera.height,
                             "znear": float(camera.near), "zfar": float(camera.far)},
             "extras": {"ssrtruth": {"width": camera.width, "height": camera.height}}}
    # glTF cameras look down their local -Z with +Y up: OpenGL's view space, so the node is our camera-to-world.
    node = {"name": f"camera {view}", "camera": 0, "matrix": _column_major(camera.camera_to_world)}
    return entry, node


def scene_glb(scene, camera: Camera, *, view: str, mirror=None) -> GlbScene:
    """The scene, the view's camera and its lights as a glTF binary.

    Parameters
    ----------
    scene : ssrtruth.gt.Scene
    camera : Camera
        The view's camera (the render's: size, fov, near/far and pose), written
        as the file's one camera.
    view : str
        Its name (the camera's name in the file).
    mirror : sequence of str, optional
        Shape ids or globs made perfect mirrors, as for the render.

    Returns
    -------
    GlbScene

    Raises
    ------
    ssrtruth.gt.drawables.UnsupportedGeometryError
        A shape or light that cannot be turned into triangles or a punctual
        light (an InputError: one line naming it).
    """
    import mitsuba as mi

    from .drawables import raster_scene

    from .materials import bsdf_kind, shape_materials

    drawn = raster_scene(scene, mirror=mirror)
    shapes = scene.mitsuba.shapes()
    materials = shape_materials(shapes, scene.shape_names, list(mirror or ()) + list(getattr(scene, "mirror", ())))
    tree: dict = {"asset": {"version": "2.0", "generator": _generator()}, "scene": 0,
                  "scenes": [{"name": scene.name, "nodes": []}], "nodes": [], "meshes": [], "materials": [],
                  "accessors": [], "bufferViews": [], "buffers": [], "images": [], "textures": [],
                  "samplers": [{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}]}
    buffer = _Buffer(tree)
    used: set = set()
    triangles = 0
    for item in drawn.items:
        # The rasterizer's triangle soup, welded: corners equal in position, normal and uv share a vertex
        # (a tessellated sphere shrinks about six times; the triangles are the same).
        corners, inverse = _weld(item.corners)
        count = len(item.corners)
        normals = corners[:, 3:6].astype(np.float64)
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)  # glTF wants unit normals
        attributes = {
            "POSITION": buffer.accessor(corners[:, 0:3].astype(np.float32), "VEC3", target=_ARRAY_BUFFER,
                                        bounds=True),
            "NORMAL": buffer.accessor(normals.astype(np.float32), "VEC3", target=_ARRAY_BUFFER),
            # Mitsuba's uv has v = 0 at the image's first row, as glTF's: written unchanged.
            "TEXCOORD_0": buffer.accessor(corners[:, 6:8].astype(np.float32), "VEC2", target=_ARRAY_BUFFER),
        }
        indices = buffer.accessor(inverse.reshape(-1).astype(np.uint32), "SCALAR", target=_ELEMENT_ARRAY_BUFFER)
        shape = shapes[item.shape_index]
        tree["materials"].append(_material(item, bsdf_kind(shape.bsdf()), materials[item.shape_index].source,
                                           tree, buffer, used))
        tree["meshes"].append({"name": item.name, "primitives": [
            {"attributes": attributes, "indices": indices, "material": len(tree["materials"]) - 1,
             "mode": _TRIANGLES}]})
        tree["nodes"].append({"name": item.name, "mesh": len(tree["meshes"]) - 1})
        triangles += count // 3
    camera_entry, camera_node = _camera_node(camera, view)
    tree["cameras"] = [camera_entry]
    tree["nodes"].append(camera_node)
    warnings = []
    if drawn.lights:
        tree["extensions"] = {"KHR_lights_punctual": {"lights": [_light(light) for light in drawn.lights]}}
        used.add("KHR_lights_punctual")
        for index, light in enumerate(drawn.lights):
            tree["nodes"].append(_light_node(light, index))
    for i, emitter in enumerate(scene.mitsuba.emitters()):
        name = emitter.id() or f"emitter-{i}"
        kind = str(emitter).split("[", 1)[0].strip()
        if kind == "DirectionalEmitter":
            continue  # infinite in Mitsuba's flags, but a punctual light here
        if mi.has_flag(emitter.flags(), mi.EmitterFlags.Infinite):
            warnings.append(f"scene.glb: environment {name!r} is not exported (glTF has no environment light)")
        elif emitter.get_shape() is not None:
            warnings.append(f"scene.glb: area light {name!r} is exported as its shape's emission only")
    tree["scenes"][0]["nodes"] = list(range(len(tree["nodes"])))
    tree["scenes"][0]["extras"] = {"ssrtruth": {
        "scene": scene.name, "view": view,
        "world": "the scene's world coordinates unchanged (glTF: right-handed, +Y up, one unit a metre)"}}
    if used:
        tree["extensionsUsed"] = sorted(used)
    for key in ("images", "textures"):
        if not tree[key]:
            del tree[key]
    if "textures" not in tree:
        del tree["samplers"]
    binary = buffer.data.getvalue()
    tree["buffers"] = [{"byteLength": len(binary)}]
    return GlbScene(data=_glb(tree, binary), triangles=triangles, materials=len(tree["materials"]),
                    lights=len(drawn.lights), shapes=tuple(item.name for item in drawn.items), warnings=warnings)


def _generator() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"ssrtruth {version('ssrtruth')}"
    except PackageNotFoundError:
        return "ssrtruth"


def _glb(tree: dict, binary: bytes) -> bytes:
    """glTF 2.0 binary container: 12-byte header, JSON chunk (space-padded), BIN chunk (zero-padded)."""
    text = json.dumps(tree, separators=(",", ":"), allow_nan=False).encode("utf-8")
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return (GLB_MAGIC + struct.pack("<II", 2, total) + struct.pack("<II", len(text), _JSON_CHUNK) + text
            + struct.pack("<II", len(binary), _BIN_CHUNK) + binary)
