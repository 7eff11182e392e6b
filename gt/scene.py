"""Loading scenes: bundled ones by name, Mitsuba XML files by path; their shapes' names and the table of
their shapes (:func:`scene_shapes`, what ``ssrtruth scenes FILE`` prints)."""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ssrtruth import backend
from ssrtruth.exceptions import InputError

from .materials import bsdf_id, bsdf_kind, shape_materials
from .meshes import MESH_SUFFIXES, find_floor, load_mesh_file, place_room_camera, unique_name

__all__ = ["Scene", "ShapeRow", "bundled_scenes", "default_scene_name", "load_scene", "scene_shapes", "shape_names"]


@dataclass(frozen=True)
class BundledScene:
    name: str
    file: str
    description: str
    default_view: str
    environment_lighting: bool
    shows: dict = field(default_factory=dict)


def _catalog() -> dict:
    resource = resources.files("ssrtruth.scenes").joinpath("catalog.json")
    if not resource.is_file():  # a broken install; files by path still load
        return {"default": None, "scenes": {}}
    return json.loads(resource.read_text())


def bundled_scenes() -> dict[str, BundledScene]:
    """The scenes shipped in :mod:`ssrtruth.scenes`, by name."""
    out = {}
    for name, info in _catalog()["scenes"].items():
        out[name] = BundledScene(name=name, file=info["file"], description=info.get("description", ""),
                                 default_view=info.get("default_view", ""),
                                 environment_lighting=bool(info.get("environment_lighting", True)),
                                 shows=info.get("shows", {}))
    return out


def default_scene_name() -> str:
    return _catalog()["default"]


@dataclass(eq=False)
class Scene:
    """A loaded scene and what ssrtruth needs to know about it.

    Attributes
    ----------
    mitsuba : mitsuba.Scene
        Loaded with ``optimize=False`` so that shapes keep their ids.
    name : str
        Bundled name, or the file's stem.
    source : Path
        The XML file.
    views : dict of str -> mitsuba.Sensor
        Perspective sensors by id, in file order.
    default_view : str
    environment_lighting : bool
        Whether environment emitters light surfaces (Monte Carlo) or are only
        seen by rays that escape. Bundled scenes keep them for escaped rays
        only, so every buffer is deterministic.
    shape_names : tuple of str
        Shape names in ``mitsuba.shapes()`` order: the shape's id, or for an
        unnamed shape its file's stem, else its BSDF's id, else its kind
        (``sphere``), made unique with ``-2``, ``-3`` ... (:func:`shape_names`).
    """

    mitsuba: object
    name: str
    source: Path
    views: dict
    default_view: str
    environment_lighting: bool
    shape_names: tuple[str, ...]
    bundled: bool = False
    mirror: tuple[str, ...] = ()    #: shapes made mirrors by the loader (--mirror-floor)
    defaults: tuple[str, ...] = ()  #: what the loader chose because the file did not say

    def sensor(self, view: str | None):
        """The sensor of a view (default view when ``None``)."""
        name = view or self.default_view
        if name not in self.views:
            raise InputError(f"view {name!r}: scene {self.name!r} has views {', '.join(self.views)}")
        return self.views[name]


def _load_xml(path: Path):
    import mitsuba as mi

    backend.init()
    mi.set_log_level(mi.LogLevel.Warn)
    try:
        return mi.load_file(str(path), optimize=False)
    except Exception as exc:  # Mitsuba raises RuntimeError with a multi-line message
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        detail = lines[-1] if lines else type(exc).__name__
        detail = re.sub(r"\[[\w.]+\.cpp:\d+\]\s*", "", detail)  # Mitsuba's source locations
        raise InputError(f"scene {path}: cannot be loaded: {detail}") from None


def load_scene(scene: str | os.PathLike, *, environment_lighting: bool | None = None, camera=None,
               mirror_floor: bool = False) -> Scene:
    """Load a bundled scene by name, a Mitsuba XML file or a mesh file by path.

    Parameters
    ----------
    scene : str or path-like
        A name from :func:`bundled_scenes` or the path of a Mitsuba XML file.
    environment_lighting : bool, optional
        Override whether environment emitters light surfaces (default: the
        catalogue's choice for bundled scenes, True for files).
    camera : meshes.CameraChoice, optional
        Mesh files only (Mitsuba scenes name their own sensors).
    mirror_floor : bool
        Make the largest floor a perfect mirror (:func:`meshes.find_floor`): a
        whole flat shape, or the upward faces at the floor level split out of
        the mesh that holds them as a shape ``floor``; mesh files get a plane
        where they have none, Mitsuba scenes an error.

    Raises
    ------
    InputError
        Unknown name, missing or malformed file, no shapes, no perspective
        view, no floor for ``mirror_floor`` in a Mitsuba scene.
    """
    catalogue = bundled_scenes()
    text = os.fspath(scene)
    bundled = catalogue.get(text)
    if bundled is not None:
        path = Path(str(resources.files("ssrtruth.scenes").joinpath(bundled.file)))
        name = bundled.name
    else:
        path = Path(text)
        if not path.exists():
            if path.suffix == "" and os.sep not in text:
                raise InputError(f"scene {text!r}: not a bundled scene ({', '.join(catalogue)}) "
                                 "and no such file")
            raise InputError(f"scene {text}: file not found")
        if path.is_dir():
            raise InputError(f"scene {text}: is a directory, expected a Mitsuba XML file")
        if path.suffix.lower() in MESH_SUFFIXES:
            return _load_mesh(path, camera=camera, mirror_floor=mirror_floor)
        if path.suffix.lower() != ".xml":
            raise InputError(f"scene {text}: unsupported format {path.suffix or '(none)'!r}; "
                             f"expected a Mitsuba .xml file or a mesh ({', '.join(MESH_SUFFIXES)})")
        name = path.stem
    if camera is not None:
        raise InputError.for_parameter("camera", None, f"applies to mesh files only; the Mitsuba scene {text} "
                                                       "names its own sensors (choose one of its views instead)")
    mitsuba_scene = _load_xml(path)
    if not len(mitsuba_scene.shapes()):
        raise InputError(f"scene {text}: contains no shapes")

    views = {}
    for i, sensor in enumerate(mitsuba_scene.sensors()):
        key = sensor.id() or f"view-{i}"
        views[key] = sensor
    if not views:
        raise InputError(f"scene {text}: defines no view (a perspective sensor)")

    names = shape_names(mitsuba_scene.shapes())
    mirror, defaults = (), ()
    if mirror_floor:
        mitsuba_scene, names, mirror, defaults = _mirror_floor(text, mitsuba_scene, names, views)
        views = dict(zip(views, mitsuba_scene.sensors()))
    default_view = bundled.default_view if bundled and bundled.default_view in views else next(iter(views))
    if environment_lighting is None:
        environment_lighting = bundled.environment_lighting if bundled else True
    return Scene(mitsuba=mitsuba_scene, name=name, source=path, views=views, default_view=default_view,
                 environment_lighting=bool(environment_lighting), shape_names=tuple(names),
                 bundled=bundled is not None, mirror=tuple(mirror), defaults=tuple(defaults))


def _shape_file_stem(shape) -> str:
    """The stem of the file a Mitsuba mesh was read from (``<shape type="ply">``'s ``filename``), or ``""``."""
    head = "\n".join(str(shape).splitlines()[:3])  # PLYMesh[ / OBJMesh[ ... name = "floor.ply"
    match = re.search(r'^\s*name = "([^"]*)"', head, re.MULTILINE)
    return Path(match.group(1)).stem if match and "Mesh[" in head.split("\n", 1)[0] else ""


def _shape_kind(shape) -> str:
    kind = str(shape).split("[", 1)[0].strip()
    return "mesh" if kind.endswith("Mesh") else kind.lower() or "shape"


def shape_names(shapes) -> tuple[str, ...]:
    """Names of Mitsuba shapes, in order: the shape's id; for an unnamed shape
    the stem of its file (``<string name="filename" value="floor.ply"/>``),
    else its BSDF's id, else its kind (``sphere``, ``rectangle``), made Mitsuba-safe and unique with
    ``-2``, ``-3`` ... (ids first: they keep their names). The same file
    gives the same names on every run."""
    shapes = list(shapes)
    taken = {shape.id() for shape in shapes if shape.id()}
    names = []
    for shape in shapes:
        if shape.id():
            names.append(shape.id())
            continue
        names.append(unique_name(_shape_file_stem(shape) or bsdf_id(shape) or _shape_kind(shape), taken))
    return tuple(names)


def _mirror_floor(text: str, mitsuba_scene, names, views):
    """``--mirror-floor`` on a Mitsuba scene: the largest floor (:func:`meshes.find_floor`) becomes a mirror.
    Where its faces are split out of a mesh, the scene is rebuilt with the split meshes (the shapes' own
    BSDFs, emitters and sensors kept). Returns (scene, names, mirror names, defaults)."""
    import mitsuba as mi

    from .meshes import FLAT_RATIO, FLOOR_BAND, _mitsuba_mesh, _Object

    bbox = mitsuba_scene.bbox()
    lo, hi = np.array(bbox.min, dtype=np.float64), np.array(bbox.max, dtype=np.float64)
    shapes = list(mitsuba_scene.shapes())
    objects, sources, flat_shapes = [], [], []
    for index, (shape, name) in enumerate(zip(shapes, names)):
        if shape.is_emitter() or shape.is_sensor():
            continue  # an area light is no floor
        if not shape.is_mesh() or shape.has_mesh_attributes():
            low = np.array(shape.bbox().min, dtype=np.float64)
            size = np.array(shape.bbox().max, dtype=np.float64) - low
            if size[1] <= FLAT_RATIO * max(float(size.max()), 1e-30) and low[1] <= lo[1] + FLOOR_BAND * (hi - lo)[1]:
                flat_shapes.append((float(np.asarray(shape.surface_area()).ravel()[0]), name))
            continue
        vertices = np.asarray(shape.vertex_positions_buffer().numpy(), np.float64).reshape(-1, 3)
        faces = np.asarray(shape.faces_buffer().numpy(), np.int64).reshape(-1, 3)
        if not len(faces):
            continue
        normals = (np.asarray(shape.vertex_normals_buffer().numpy(), np.float64).reshape(-1, 3)
                   if shape.has_vertex_normals() else None)
        texcoords = None
        if shape.has_vertex_texcoords():  # Mitsuba's v runs down; _mitsuba_mesh flips it back
            uv = np.asarray(shape.vertex_texcoords_buffer().numpy(), np.float64).reshape(-1, 2)
            texcoords = np.column_stack([uv[:, 0], 1.0 - uv[:, 1]])
        objects.append(_Object.from_faces(name, vertices, faces, shape.bsdf(), normals, texcoords))
        sources.append(index)
    before = list(objects)
    taken = set(names)
    choice = find_floor(objects, lo, hi, taken, flat_shapes=flat_shapes)
    if not choice.names:
        raise InputError.for_parameter(
            "mirror_floor", None, f"the Mitsuba scene {text} has no floor: no flat shape and no upward faces near "
            "the bottom of its bounds cover a quarter of its footprint (make shapes mirrors by name or material "
            "instead)")
    shown = choice.names[0] if len(choice.names) == 1 else list(choice.names)
    verb = "is a perfect mirror" if len(choice.names) == 1 else "are perfect mirrors"
    if choice.how == "object":
        line = f"mirror: {shown!r} {verb} (the largest floor, --mirror-floor)"
        return mitsuba_scene, tuple(names), choice.names, (line,)
    # Faces split out of meshes: the changed meshes replace their shapes, the floors follow the file's shapes.
    changed = {sources[k]: objects[k] for k in range(len(before)) if objects[k] is not before[k]}
    split_from = [names[sources[k]] for k in range(len(before)) if objects[k] is not before[k]]
    entries = []
    for index, (shape, name) in enumerate(zip(shapes, names)):
        o = changed.get(index)
        entries.append((name, shape) if o is None else
                       (o.name, _mitsuba_mesh(o.name, o.vertices, o.faces, o.normals, o.bsdf, o.texcoords)))
    for o in objects[len(before):]:
        entries.append((o.name, _mitsuba_mesh(o.name, o.vertices, o.faces, o.normals, o.bsdf, o.texcoords)))
    description = {"type": "scene"}

    def add(key: str, value) -> None:  # sensors, emitters and the integrator keep their ids where they are free
        description[unique_name(key, set(description)) if key in description else key] = value

    for name, shape in entries:
        description[name] = shape
    for sensor_name, sensor in views.items():
        add(sensor_name, sensor)
    for i, emitter in enumerate(mitsuba_scene.emitters()):
        if emitter.get_shape() is None:  # an area light comes with its shape
            add(emitter.id() or f"emitter-{i}", emitter)
    if mitsuba_scene.integrator() is not None:
        add("integrator", mitsuba_scene.integrator())
    try:
        rebuilt = mi.load_dict(description, optimize=False)
    except Exception as exc:  # Mitsuba's RuntimeError
        detail = re.sub(r"\[[\w.]+\.cpp:\d+\]\s*", "", str(exc).strip().splitlines()[-1])
        raise InputError(f"scene {text}: cannot be rebuilt with its floor split out ({detail})") from None
    rebuilt_names = tuple(shape.id() for shape in rebuilt.shapes())
    floor_line = (f"floor: the upward faces at the floor level, split out of {', '.join(map(repr, split_from))} "
                  f"as {list(choice.names)}")
    defaults = (floor_line, f"mirror: {shown!r} {verb} (--mirror-floor)")
    return rebuilt, rebuilt_names, choice.names, defaults


@dataclass(frozen=True)
class ShapeRow:
    """One shape of a scene, as ``ssrtruth scenes FILE`` lists it.

    Attributes
    ----------
    name : str
        The name ``--mirror`` globs and the report use (:attr:`Scene.shape_names`).
    material : str
        Its BSDF's id (``--mirror`` globs match it too); ``""`` for an unnamed BSDF.
    bsdf : str
        The BSDF's class (the wrapped one of a ``twosided``), e.g. ``"RoughConductor"``.
    kind : str
        ``"mesh"``, or the analytic shape's kind (``"sphere"``, ``"cylinder"``).
    triangles : int or None
        Triangle count of a mesh (rectangles are meshes too); None for analytic shapes.
    area : float
        Surface area in scene units squared (world space).
    reflective, roughness, source
        From :func:`materials.shape_materials`, overrides applied: ``source``
        is ``"mirror override"`` for ``mirror`` globs and ``--mirror-floor``.
    """

    name: str
    material: str
    bsdf: str
    kind: str
    triangles: int | None
    area: float
    reflective: bool
    roughness: float
    source: str


def scene_shapes(scene: Scene, mirror=None) -> list[ShapeRow]:
    """The shapes of a loaded scene, in order, with their materials (``mirror``: shape
    names, BSDF ids or globs made perfect mirrors, as in :func:`render`)."""
    shapes = list(scene.mitsuba.shapes())
    materials = shape_materials(shapes, scene.shape_names, list(mirror or ()) + list(scene.mirror))
    rows = []
    for shape, name, material in zip(shapes, scene.shape_names, materials):
        mesh = bool(shape.is_mesh())
        rows.append(ShapeRow(name=name, material=bsdf_id(shape), bsdf=bsdf_kind(shape.bsdf()),
                             kind="mesh" if mesh else _shape_kind(shape),
                             triangles=int(shape.face_count()) if mesh else None,
                             area=float(np.asarray(shape.surface_area()).ravel()[0]),
                             reflective=material.reflective, roughness=material.roughness, source=material.source))
    return rows


def _load_mesh(path: Path, *, camera=None, mirror_floor: bool = False) -> Scene:
    import mitsuba as mi

    backend.init()
    mi.set_log_level(mi.LogLevel.Warn)
    loaded = load_mesh_file(path, camera=camera, mirror_floor=mirror_floor)
    try:
        mitsuba_scene = mi.load_dict(loaded.scene_dict, optimize=False)
    except Exception as exc:
        detail = re.sub(r"\[[\w.]+\.cpp:\d+\]\s*", "", str(exc).strip().splitlines()[-1])
        raise InputError(f"scene {path}: cannot be built ({detail})") from None
    place_room_camera(mitsuba_scene, loaded)
    names = shape_names(mitsuba_scene.shapes())
    return Scene(mitsuba=mitsuba_scene, name=path.stem, source=path, views={"auto": mitsuba_scene.sensors()[0]},
                 default_view="auto", environment_lighting=False, shape_names=names, mirror=tuple(loaded.mirror),
                 defaults=tuple(loaded.defaults))
