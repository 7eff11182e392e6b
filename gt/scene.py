"""Loading scenes: bundled ones by name, Mitsuba XML files by path."""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from ssrtruth import backend
from ssrtruth.exceptions import InputError

from .meshes import MESH_SUFFIXES, load_mesh_file, place_room_camera

__all__ = ["Scene", "bundled_scenes", "default_scene_name", "load_scene"]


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
        Shape ids in ``mitsuba.shapes()`` order (``shape-<i>`` where unnamed).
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
    """Load a bundled scene by name or a Mitsuba XML file by path.

    Parameters
    ----------
    scene : str or path-like
        A name from :func:`bundled_scenes` or the path of a Mitsuba XML file.
    environment_lighting : bool, optional
        Override whether environment emitters light surfaces (default: the
        catalogue's choice for bundled scenes, True for files).

    Raises
    ------
    InputError
        Unknown name, missing or malformed file, or no perspective view.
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
    if mirror_floor or camera is not None:
        raise InputError.for_parameter("mirror_floor" if mirror_floor else "camera", None,
                                       f"applies to mesh files only; the Mitsuba scene {text} names its own sensors "
                                       "and materials (make its shapes mirrors by id instead)")
    mitsuba_scene = _load_xml(path)

    views = {}
    for i, sensor in enumerate(mitsuba_scene.sensors()):
        key = sensor.id() or f"view-{i}"
        views[key] = sensor
    if not views:
        raise InputError(f"scene {text}: defines no view (a perspective sensor)")
    default_view = bundled.default_view if bundled and bundled.default_view in views else next(iter(views))

    names = []
    for i, shape in enumerate(mitsuba_scene.shapes()):
        names.append(shape.id() or f"shape-{i}")
    if environment_lighting is None:
        environment_lighting = bundled.environment_lighting if bundled else True
    return Scene(mitsuba=mitsuba_scene, name=name, source=path, views=views, default_view=default_view,
                 environment_lighting=bool(environment_lighting), shape_names=tuple(names),
                 bundled=bundled is not None)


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
    names = tuple(shape.id() or f"shape-{i}" for i, shape in enumerate(mitsuba_scene.shapes()))
    return Scene(mitsuba=mitsuba_scene, name=path.stem, source=path, views={"auto": mitsuba_scene.sensors()[0]},
                 default_view="auto", environment_lighting=False, shape_names=names, mirror=tuple(loaded.mirror),
                 defaults=tuple(loaded.defaults))
