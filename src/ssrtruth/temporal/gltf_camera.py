"""A glTF file's camera animation as a :class:`~ssrtruth.temporal.camera_path.CameraPath`.

The first perspective camera node that an animation moves (itself or an
ancestor) is taken; its world transform at each frame's time is the product
of its ancestors' node transforms, each node's translation and rotation taken
from its animation channels where it has them (``LINEAR``: lerp and
shortest-arc slerp, so orientations never flip; ``STEP``; ``CUBICSPLINE``:
the glTF Hermite form, quaternions renormalised) and from the node otherwise.
glTF cameras look down their local -Z with +Y up, OpenGL's view space, so the
world transform (scale removed) is the camera-to-world matrix as it is; the
mesh loader keeps the file's world coordinates, so it fits the loaded scene.
The fov is the camera's ``yfov``; frames are evenly spaced over the animated
time range. Only float accessors are read (what exporters write for camera
animations); scale channels are ignored (a camera's scale changes no view).
"""

from __future__ import annotations

import base64
import json
import math
import struct
from pathlib import Path

import numpy as np

from ..exceptions import InputError
from .camera_path import CameraPath, check_frames

__all__ = ["GLTF_SUFFIXES", "gltf_camera_path"]

GLTF_SUFFIXES = (".gltf", ".glb")

_COMPONENTS = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _fail(path, problem: str) -> InputError:
    return InputError.for_parameter("keys", Path(path), problem)


def _read(path: Path) -> tuple[dict, bytes | None]:
    data = path.read_bytes()
    if path.suffix.lower() == ".glb":
        if len(data) < 20 or data[:4] != b"glTF":
            raise _fail(path, "not a binary glTF file (no glTF magic)")
        offset, document, binary = 12, None, None
        while offset + 8 <= len(data):
            length, kind = struct.unpack_from("<I4s", data, offset)
            chunk = data[offset + 8: offset + 8 + length]
            if kind == b"JSON":
                try:
                    document = json.loads(chunk.decode("utf-8"))
                except (UnicodeDecodeError, ValueError) as exc:
                    raise _fail(path, f"binary glTF whose JSON chunk is not valid JSON ({exc})") from None
            elif kind == b"BIN\x00":
                binary = chunk
            offset += 8 + length
        if document is None:
            raise _fail(path, "binary glTF without a JSON chunk")
        return document, binary
    try:
        return json.loads(data.decode("utf-8")), None
    except (UnicodeDecodeError, ValueError) as exc:  # ValueError: JSONDecodeError and NaN-like literals
        raise _fail(path, f"not valid glTF JSON ({exc})") from None


def _buffers(document: dict, binary: bytes | None, path: Path) -> list[bytes]:
    out = []
    for i, buffer in enumerate(document.get("buffers", [])):
        uri = buffer.get("uri")
        if uri is None:
            if binary is None:
                raise _fail(path, f"buffer {i} has no uri and there is no binary chunk")
            out.append(binary)
        elif uri.startswith("data:"):
            if "," not in uri:
                raise _fail(path, f"buffer {i}: a data URI without its ',' and data")
            try:
                out.append(base64.b64decode(uri.split(",", 1)[1], validate=True))
            except ValueError as exc:  # binascii.Error
                raise _fail(path, f"buffer {i}: its data URI is not valid base64 ({exc})") from None
        else:
            source = path.parent / uri
            if not source.is_file():
                raise _fail(path, f"buffer {i} refers to {uri}, which is not found")
            out.append(source.read_bytes())
    return out


def _accessor(document: dict, buffers: list[bytes], index: int, path: Path) -> np.ndarray:
    accessor = document["accessors"][index]
    if accessor.get("componentType") != 5126:
        raise _fail(path, f"accessor {index}: only float (5126) animation data is read, not "
                          f"componentType {accessor.get('componentType')}")
    width = _COMPONENTS[accessor["type"]]
    count = int(accessor["count"])
    view = document["bufferViews"][accessor["bufferView"]]
    stride = int(view.get("byteStride", 4 * width))
    start = int(view.get("byteOffset", 0)) + int(accessor.get("byteOffset", 0))
    raw = buffers[view["buffer"]]
    rows = [np.frombuffer(raw, dtype="<f4", count=width, offset=start + k * stride) for k in range(count)]
    return np.array(rows, dtype=np.float64).reshape(count, width)


def _quaternion_matrix(q) -> np.ndarray:
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _slerp(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    """Shortest-arc spherical interpolation of unit quaternions."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    dot = float(a @ b)
    if dot < 0.0:  # the other hemisphere: the same rotation, the shorter way
        b, dot = -b, -dot
    if dot > 0.9995:
        out = a + u * (b - a)
        return out / np.linalg.norm(out)
    theta = math.acos(dot)
    return (math.sin((1 - u) * theta) * a + math.sin(u * theta) * b) / math.sin(theta)


def _sample(times: np.ndarray, values: np.ndarray, interpolation: str, t: float, *, rotation: bool) -> np.ndarray:
    """A channel's value at time ``t`` (clamped to its range)."""
    n = times.size
    if interpolation == "CUBICSPLINE":
        triples = values.reshape(n, 3, -1)  # in-tangent, value, out-tangent
        points = triples[:, 1]
    else:
        points = values
    if t <= times[0] or n == 1:
        return points[0]
    if t >= times[-1]:
        return points[-1]
    k = int(np.searchsorted(times, t, side="right") - 1)
    span = times[k + 1] - times[k]
    u = (t - times[k]) / span
    if interpolation == "STEP":
        return points[k]
    if interpolation == "CUBICSPLINE":
        u2, u3 = u * u, u * u * u
        out = ((2 * u3 - 3 * u2 + 1) * triples[k, 1] + (u3 - 2 * u2 + u) * span * triples[k, 2]
               + (-2 * u3 + 3 * u2) * triples[k + 1, 1] + (u3 - u2) * span * triples[k + 1, 0])
        return out / np.linalg.norm(out) if rotation else out
    if rotation:
        return _slerp(points[k], points[k + 1], u)
    return (1 - u) * points[k] + u * points[k + 1]


def _local_matrix(node: dict, channels: dict, t: float) -> np.ndarray:
    """A node's local transform at time ``t`` (translation and rotation animated where channels say)."""
    if "matrix" in node and not channels:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major in the file
    translation = np.asarray(node.get("translation", [0.0, 0.0, 0.0]), dtype=np.float64)
    rotation = np.asarray(node.get("rotation", [0.0, 0.0, 0.0, 1.0]), dtype=np.float64)
    scale = np.asarray(node.get("scale", [1.0, 1.0, 1.0]), dtype=np.float64)
    if "translation" in channels:
        translation = _sample(*channels["translation"], t, rotation=False)
    if "rotation" in channels:
        rotation = _sample(*channels["rotation"], t, rotation=True)
    matrix = np.eye(4)
    matrix[:3, :3] = _quaternion_matrix(rotation) * scale
    matrix[:3, 3] = translation
    return matrix


def gltf_camera_path(path, *, frames: int) -> CameraPath:
    """The camera animation of a ``.gltf``/``.glb`` file, sampled at ``frames`` evenly spaced times.

    Raises
    ------
    InputError
        (parameter ``keys``) no perspective camera, no animation moving one, unreadable data.
    """
    frames = check_frames(frames)
    path = Path(path)
    try:
        document, binary = _read(path)
    except OSError as exc:
        raise _fail(path, f"cannot read ({exc.strerror})") from None
    if not isinstance(document, dict):
        raise _fail(path, f"the glTF JSON is a {type(document).__name__}, not an object")
    # node -> {"translation"/"rotation": (times, values, interpolation)} over every animation.
    animated: dict[int, dict] = {}
    try:
        nodes = list(document.get("nodes", []))
        parent = {child: i for i, node in enumerate(nodes) for child in node.get("children", [])}
        buffers = _buffers(document, binary, path) if document.get("animations") else []
        for animation in document.get("animations", []):
            samplers = animation.get("samplers", [])
            for channel in animation.get("channels", []):
                target = channel.get("target", {})
                if target.get("path") not in ("translation", "rotation") or "node" not in target:
                    continue
                sampler = samplers[channel["sampler"]]
                times = _accessor(document, buffers, sampler["input"], path).ravel()
                values = _accessor(document, buffers, sampler["output"], path)
                animated.setdefault(target["node"], {})[target["path"]] = (
                    times, values, sampler.get("interpolation", "LINEAR"))
    except (KeyError, IndexError, TypeError, ValueError, AttributeError) as exc:
        raise _fail(path, f"malformed animation data ({type(exc).__name__}: {exc})") from None

    def chain(index: int) -> list[int]:
        out = [index]
        while out[-1] in parent:
            out.append(parent[out[-1]])
        return out[::-1]  # root first

    cameras = document.get("cameras", [])
    if not isinstance(cameras, list) or not all(isinstance(c, dict) for c in cameras):
        raise _fail(path, "cameras: expected a list of objects")
    chosen = None
    for index, node in enumerate(nodes):
        camera = node.get("camera")
        if camera is None:
            continue
        if isinstance(camera, bool) or not isinstance(camera, int) or not 0 <= camera < len(cameras):
            raise _fail(path, f"node {index}: camera {camera!r} is not the index of one of its "
                              f"{len(cameras)} camera(s)")
        if cameras[camera].get("type") != "perspective":
            continue
        if any(i in animated for i in chain(index)):
            chosen = index
            break
    if chosen is None:
        problem = "has no perspective camera" if not any("camera" in n for n in nodes) else \
            "has no animation that moves its perspective camera"
        raise _fail(path, problem)
    lineage = chain(chosen)
    ranges = [channel[0] for i in lineage for channel in animated.get(i, {}).values()]
    start, end = min(float(r[0]) for r in ranges), max(float(r[-1]) for r in ranges)
    times = np.full(1, start) if frames == 1 else np.linspace(start, end, frames)
    matrices = np.empty((frames, 4, 4))
    for k, t in enumerate(times):
        world = np.eye(4)
        for i in lineage:
            world = world @ _local_matrix(nodes[i], animated.get(i, {}), float(t))
        rotation = world[:3, :3]
        scale = np.linalg.norm(rotation, axis=0)
        if np.any(scale <= 0) or not np.all(np.isfinite(world)):
            raise _fail(path, f"frame {k + 1}: the camera's transform is degenerate")
        world[:3, :3] = rotation / scale
        if np.linalg.det(world[:3, :3]) < 0:
            raise _fail(path, "the camera's transform mirrors (negative scale): not a camera pose")
        matrices[k] = world
    try:
        fov = math.degrees(float(cameras[nodes[chosen]["camera"]]["perspective"]["yfov"]))
    except (KeyError, TypeError, ValueError):
        raise _fail(path, f"camera {nodes[chosen]['camera']}: a perspective camera without a numeric "
                          "perspective.yfov") from None
    if not 0.0 < fov < 180.0:
        raise _fail(path, f"camera {nodes[chosen]['camera']}: yfov {math.radians(fov):g} rad is not between 0 "
                          "and pi")
    return CameraPath("keys", matrices, np.full(frames, fov), times, pivot=None,
                      parameters={"source": str(path), "camera_node": nodes[chosen].get("name", chosen),
                                  "interpolation": "glTF animation"})
