"""Wavefront OBJ + MTL, read as the format says.

Mitsuba rejects negative (relative) indices and ignores MTL files, and trimesh
resolves negative indices against the final vertex count instead of the count
at the face (McGuire's Cornell boxes come out scrambled). So OBJ gets its own
small reader: ``v``/``vt``/``vn``/``f`` with ``v``, ``v/t``, ``v//n``,
``v/t/n`` forms, negative indices relative to the vertices (texture
coordinates, normals) read so far, polygons fanned into triangles, one object
per ``o``/``g`` group and material; and the MTL values the G-buffer needs
(``Kd``, ``Ks``, ``Ns``, ``illum``, ``map_Kd``).

A mesh vertex is one distinct (position, texture coordinate, normal) triple of
the file, so UV seams and hard edges keep their own vertices.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ssrtruth.exceptions import InputError

__all__ = ["ObjObject", "ObjMaterial", "read_obj", "read_mtl"]


@dataclass
class ObjMaterial:
    name: str
    kd: tuple = (0.8, 0.8, 0.8)
    ks: tuple = (0.0, 0.0, 0.0)
    ns: float = 0.0
    illum: int = 2
    map_kd: str | None = None


@dataclass
class ObjObject:
    name: str
    material: str | None
    vertices: np.ndarray                     # (N, 3) float64, this object's own
    faces: np.ndarray                        # (F, 3) int64 into `vertices`
    normals: np.ndarray | None = field(default=None)  # (N, 3) per vertex, where the file gives them all
    texcoords: np.ndarray | None = field(default=None)  # (N, 2) per vertex (OBJ's v up), where the file gives them all


def _floats(parts, path, line_number, count):
    try:
        values = [float(p) for p in parts[:count]]
    except ValueError:
        raise InputError(f"scene {path}: line {line_number}: expected {count} numbers") from None
    if len(values) < count:
        raise InputError(f"scene {path}: line {line_number}: expected {count} numbers")
    return values


def read_mtl(path: Path) -> dict[str, ObjMaterial]:
    """Materials of an MTL file by name (the values the G-buffer uses)."""
    materials: dict[str, ObjMaterial] = {}
    current = None
    for line_number, raw in enumerate(path.read_text(errors="replace").splitlines(), 1):
        parts = raw.split("#", 1)[0].split()
        if not parts:
            continue
        key, args = parts[0].lower(), parts[1:]
        if key == "newmtl":
            current = ObjMaterial(name=" ".join(args) or f"material-{len(materials)}")
            materials[current.name] = current
        elif current is None:
            continue
        elif key in ("kd", "ks") and args:
            count = 3 if len(args) >= 3 else 1  # one value: grey
            values = _floats(args, path, line_number, count) * (3 // count)
            setattr(current, key, tuple(float(np.clip(v, 0.0, 1.0)) for v in values))
        elif key == "ns" and args:
            current.ns = _floats(args, path, line_number, 1)[0]
        elif key == "illum" and args:
            current.illum = int(_floats(args, path, line_number, 1)[0])
        elif key == "map_kd" and args:
            # Options (-s, -o, -bm ...) come first; exporters on Windows write backslashes.
            current.map_kd = args[-1].replace("\\", "/")
    return materials


def read_obj(path: Path) -> tuple[list[ObjObject], dict[str, ObjMaterial]]:
    """Objects (one per group and material) and the materials of an OBJ file.

    Raises
    ------
    InputError
        Malformed lines, indices out of range, no faces. A missing MTL file is
        a warning (default grey material).
    """
    text = path.read_text(errors="replace")
    positions: list[list[float]] = []
    normals: list[list[float]] = []
    texcoords: list[list[float]] = []
    groups: dict[tuple[str, str | None], list] = {}
    order: list[tuple[str, str | None]] = []
    group, material = "default", None
    materials: dict[str, ObjMaterial] = {}
    for line_number, raw in enumerate(text.splitlines(), 1):
        parts = raw.split("#", 1)[0].split()
        if not parts:
            continue
        key, args = parts[0], parts[1:]
        if key == "v":
            positions.append(_floats(args, path, line_number, 3))
        elif key == "vn":
            normals.append(_floats(args, path, line_number, 3))
        elif key == "vt":
            texcoords.append(_floats(args, path, line_number, 2) if len(args) >= 2
                              else _floats(args, path, line_number, 1) + [0.0])
        elif key in ("o", "g"):
            group = " ".join(args) or "default"
        elif key == "usemtl":
            material = " ".join(args) or None
        elif key == "mtllib" and args:
            library = path.parent / " ".join(args)
            if library.is_file():
                materials.update(read_mtl(library))
            else:
                warnings.warn(f"scene {path}: material library {library.name} not found; using grey", stacklevel=2)
        elif key == "f":
            if len(args) < 3:
                raise InputError(f"scene {path}: line {line_number}: a face needs at least 3 vertices")
            corners = []
            for token in args:
                fields = token.split("/")
                try:
                    index = _index(fields[0], len(positions))
                    texcoord = _index(fields[1], len(texcoords)) if len(fields) > 1 and fields[1] else -1
                    normal = _index(fields[2], len(normals)) if len(fields) > 2 and fields[2] else -1
                except ValueError:
                    raise InputError(f"scene {path}: line {line_number}: bad face index {token!r}") from None
                if not (0 <= index < len(positions) and texcoord < len(texcoords) and normal < len(normals)) \
                        or min(texcoord, normal) < -1:
                    raise InputError(f"scene {path}: line {line_number}: face index {token!r} out of range")
                corners.append((index, texcoord, normal))
            key_ = (group, material)
            if key_ not in groups:
                groups[key_] = []
                order.append(key_)
            for k in range(1, len(corners) - 1):  # fan polygons into triangles
                groups[key_].append((corners[0], corners[k], corners[k + 1]))
    if not order:
        raise InputError(f"scene {path}: contains no faces")
    all_positions = np.asarray(positions, dtype=np.float64)
    all_normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    all_texcoords = np.asarray(texcoords, dtype=np.float64).reshape(-1, 2)
    objects = []
    for group_name, material_name in order:
        corners = np.asarray(groups[(group_name, material_name)], dtype=np.int64).reshape(-1, 3)  # (3F, 3)
        has_normals = bool(np.all(corners[:, 2] >= 0))
        has_texcoords = bool(np.all(corners[:, 1] >= 0))
        # Attributes the object does not give at every corner are dropped for it,
        # so they do not split vertices either.
        keys = corners * np.array([1, has_texcoords, has_normals])
        _, first, local = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        chosen = corners[first]
        # Files often switch material without a new group (McGuire's boxes): the
        # material names the object then.
        objects.append(ObjObject(name=material_name or group_name, material=material_name,
                                 vertices=all_positions[chosen[:, 0]], faces=local.reshape(-1, 3),
                                 normals=all_normals[chosen[:, 2]] if has_normals else None,
                                 texcoords=all_texcoords[chosen[:, 1]] if has_texcoords else None))
    return objects, materials


def _index(token: str, count: int) -> int:
    """A 0-based index from an OBJ index: 1-based, or negative relative to the ``count`` read so far."""
    value = int(token)
    index = value - 1 if value > 0 else count + value
    return index if value != 0 and index >= 0 else -2  # -2: out of range (-1 means "not given")
