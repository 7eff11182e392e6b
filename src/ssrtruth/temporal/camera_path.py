"""Camera paths: one camera pose per frame, from keyframes or generated about a view's camera.

A :class:`CameraPath` holds, per frame, the OpenGL camera-to-world matrix
(:mod:`ssrtruth.camera`'s convention), the vertical field of view and the
time. Paths come from

- keyframes (:func:`load_keyframes`, :func:`keyframe_path`): position,
  target, fov and time per key; positions and targets are interpolated by
  non-uniform Catmull-Rom splines whose knots are the key times (so the
  velocity is continuous in time across keys, :func:`catmull_rom`), the fov
  linearly, and each
  frame is oriented by look-at with one fixed ``up``: a frame's orientation
  depends on its own position, target and ``up`` only, so it cannot flip
  between frames unless the view direction passes through ``up`` itself,
  which is refused;
- a view's camera (:func:`orbit_path`, :func:`dolly_path`, :func:`pan_path`):
  rigid motions of its camera-to-world matrix, so frame 0 *is* the view and no
  frame can flip or roll.

Layer 0: numpy only.
"""

from __future__ import annotations

import json
import math
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..camera import Camera, camera_to_world_matrix
from ..exceptions import InputError

__all__ = ["CameraPath", "Keyframe", "PATH_KINDS", "check_frames", "world_up", "load_keyframes", "keyframe_path",
           "orbit_path", "dolly_path", "pan_path", "catmull_rom"]

#: How a path was made (``path.json``'s ``kind``).
PATH_KINDS = ("orbit", "dolly", "pan", "keys")

#: Largest frame count of a path (a 60 s path at 60 frames per second); memory grows with it only in the video.
MAX_FRAMES = 3600

#: |cos| between the view direction and ``up`` above which look-at has no defined orientation (0.5 degrees).
_PARALLEL_COSINE = math.cos(math.radians(0.5))


@dataclass(frozen=True)
class Keyframe:
    """One key of a camera path: world-space ``position`` and ``target``, vertical ``fov`` in degrees
    (None: the view's), ``time`` in seconds."""

    time: float
    position: tuple[float, float, float]
    target: tuple[float, float, float]
    fov: float | None = None


@dataclass(frozen=True, eq=False)
class CameraPath:
    """The camera of every frame of a path.

    Attributes
    ----------
    kind : str
        One of :data:`PATH_KINDS`.
    camera_to_world : (N, 4, 4) float64
        OpenGL camera-to-world matrix of each frame (rigid).
    fov_y : (N,) float64
        Vertical field of view of each frame, degrees.
    times : (N,) float64
        Time of each frame, seconds (generated paths: the frame index).
    pivot : (3,) float64 or None
        The world point the path is about (orbit centre, dolly target): the
        camera distance of each frame is measured to it.
    parameters : dict
        What made the path (JSON-serialisable; ``path.json``).
    """

    kind: str
    camera_to_world: np.ndarray
    fov_y: np.ndarray
    times: np.ndarray
    pivot: np.ndarray | None = None
    parameters: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.camera_to_world.shape[0])

    @property
    def eyes(self) -> np.ndarray:
        """(N, 3) float64 camera positions, world space."""
        return self.camera_to_world[:, :3, 3].copy()

    def camera(self, frame: int, base: Camera) -> Camera:
        """Frame ``frame``'s camera with ``base``'s size, near and far."""
        return Camera(base.width, base.height, float(self.fov_y[frame]), base.near, base.far,
                      self.camera_to_world[frame])

    def distances(self) -> np.ndarray:
        """(N,) float64 distance from each frame's eye to :attr:`pivot` (NaN without a pivot)."""
        if self.pivot is None:
            return np.full(len(self), np.nan)
        return np.linalg.norm(self.eyes - self.pivot, axis=1)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "frames": len(self), "parameters": self.parameters,
                "pivot": None if self.pivot is None else self.pivot.tolist(),
                "times": self.times.tolist(), "fov_y": self.fov_y.tolist(),
                "camera_to_world": self.camera_to_world.tolist()}


# ------------------------------------------------------------------ checks
def check_frames(frames) -> int:
    """Validate a frame count (1 to :data:`MAX_FRAMES`)."""
    if isinstance(frames, bool) or not isinstance(frames, numbers.Integral) or not 1 <= frames <= MAX_FRAMES:
        raise InputError.for_parameter("frames", frames, f"must be an integer between 1 and {MAX_FRAMES}")
    return int(frames)


def _finite(parameter: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise InputError.for_parameter(parameter, value, "must be a finite number")
    return float(value)


def _fractions(frames: int) -> np.ndarray:
    """0 .. 1 over the frames (a one-frame path: 0)."""
    return np.zeros(1) if frames == 1 else np.arange(frames, dtype=np.float64) / (frames - 1)


def world_up(camera: Camera) -> np.ndarray:
    """The world axis (+-X, +-Y, +-Z) nearest the camera's up: the axis orbits and pans turn about."""
    up = camera.camera_to_world[:3, 1]
    axis = int(np.argmax(np.abs(up)))
    out = np.zeros(3)
    out[axis] = math.copysign(1.0, up[axis])
    return out


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about the unit ``axis`` (right-handed; Rodrigues)."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) * c + s * k + (1.0 - c) * np.outer(axis, axis)


# --------------------------------------------------------- generated paths
def orbit_path(camera: Camera, *, degrees: float, frames: int, pivot, up=None) -> CameraPath:
    """Orbit the view's camera ``degrees`` about the vertical axis through ``pivot``.

    Frame ``k`` is the view's camera-to-world matrix turned by
    ``degrees * k / (frames - 1)`` about ``up`` (default :func:`world_up`)
    through ``pivot`` (positive: counter-clockwise seen from above, the
    right-handed sense about ``up``). The camera keeps its pitch and roll and
    its distance to the axis.
    """
    frames = check_frames(frames)
    degrees = _finite("orbit", degrees)
    pivot = np.asarray(pivot, dtype=np.float64).reshape(3)
    axis = world_up(camera) if up is None else np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    base = camera.camera_to_world
    matrices = np.repeat(base[None], frames, axis=0)
    for k, fraction in enumerate(_fractions(frames)):
        angle = math.radians(degrees) * fraction
        if angle == 0.0:
            continue  # the view itself, bit for bit (a static path must reproject exactly)
        rotation = _rotation(axis, angle)
        matrices[k, :3, :3] = rotation @ base[:3, :3]
        matrices[k, :3, 3] = pivot + rotation @ (base[:3, 3] - pivot)
    return CameraPath("orbit", matrices, np.full(frames, float(camera.fov_y)), np.arange(frames, dtype=np.float64),
                      pivot=pivot, parameters={"degrees": degrees, "up": axis.tolist()})


def dolly_path(camera: Camera, *, metres: float, frames: int, pivot=None) -> CameraPath:
    """Move the view's camera ``metres`` along its view direction (positive: forwards), orientation fixed.

    ``pivot`` (default: none) is the point camera distances are measured to.
    """
    frames = check_frames(frames)
    metres = _finite("dolly", metres)
    base = camera.camera_to_world
    forward = -base[:3, 2]
    matrices = np.repeat(base[None], frames, axis=0)
    matrices[:, :3, 3] = base[:3, 3] + np.outer(_fractions(frames) * metres, forward)
    pivot = None if pivot is None else np.asarray(pivot, dtype=np.float64).reshape(3)
    return CameraPath("dolly", matrices, np.full(frames, float(camera.fov_y)), np.arange(frames, dtype=np.float64),
                      pivot=pivot, parameters={"metres": metres})


def pan_path(camera: Camera, *, degrees: float, frames: int, up=None, pivot=None) -> CameraPath:
    """Turn the view's camera ``degrees`` about the vertical axis through its eye (positive: to the left)."""
    frames = check_frames(frames)
    degrees = _finite("pan", degrees)
    axis = world_up(camera) if up is None else np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    base = camera.camera_to_world
    matrices = np.repeat(base[None], frames, axis=0)
    for k, fraction in enumerate(_fractions(frames)):
        angle = math.radians(degrees) * fraction
        if angle != 0.0:
            matrices[k, :3, :3] = _rotation(axis, angle) @ base[:3, :3]
    pivot = None if pivot is None else np.asarray(pivot, dtype=np.float64).reshape(3)
    return CameraPath("pan", matrices, np.full(frames, float(camera.fov_y)), np.arange(frames, dtype=np.float64),
                      pivot=pivot, parameters={"degrees": degrees, "up": axis.tolist()})


# ---------------------------------------------------------------- keyframes
def _vector(source: str, where: str, value) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        values = ()
    if len(values) != 3:
        raise InputError.for_parameter("keys", source, f"{where}: expected 3 numbers, got {str(value)[:40]}")
    if not all(math.isfinite(v) for v in values):
        raise InputError.for_parameter("keys", source, f"{where}: {list(values)} is not finite (NaN or Inf)")
    return values


def _parse_keys(data, source: str) -> tuple[list[Keyframe], tuple[float, float, float] | None]:
    """Keyframes and ``up`` of a keyframe document (see :func:`load_keyframes`), validated."""
    up = None
    if isinstance(data, dict):
        if "up" in data:
            up = _vector(source, "up", data["up"])
            if math.hypot(*up) == 0.0:
                raise InputError.for_parameter("keys", source, "up: must not be zero")
        data = data.get("keys")
    if not isinstance(data, list):
        raise InputError.for_parameter("keys", source, "expected a list of keys or {\"keys\": [...]}")
    if len(data) < 2:
        raise InputError.for_parameter("keys", source, f"{len(data)} key(s): a path needs at least 2")
    keys = []
    for i, entry in enumerate(data):
        where = f"key {i}"
        if not isinstance(entry, dict):
            raise InputError.for_parameter("keys", source, f"{where}: expected an object with time, position, "
                                                           "target (and fov)")
        missing = [name for name in ("time", "position", "target") if name not in entry]
        if missing:
            raise InputError.for_parameter("keys", source, f"{where}: missing {', '.join(missing)}")
        time = entry["time"]
        if isinstance(time, bool) or not isinstance(time, numbers.Real) or not math.isfinite(time):
            raise InputError.for_parameter("keys", source, f"{where}: time {time!r} is not a finite number")
        position = _vector(source, f"{where} position", entry["position"])
        target = _vector(source, f"{where} target", entry["target"])
        if np.linalg.norm(np.subtract(target, position)) <= 1e-9 * max(1.0, np.linalg.norm(position)):
            raise InputError.for_parameter("keys", source, f"{where}: target equals position "
                                                           f"({list(position)}): no view direction")
        fov = entry.get("fov")
        if fov is not None and (isinstance(fov, bool) or not isinstance(fov, numbers.Real)
                                or not 0.0 < fov < 180.0):
            raise InputError.for_parameter("keys", source, f"{where}: fov {fov!r} must be between 0 and 180 degrees")
        if keys and not float(time) > keys[-1].time:
            raise InputError.for_parameter("keys", source, f"{where}: time {float(time):g} is not after key {i - 1}'s "
                                                           f"{keys[-1].time:g} (times must increase)")
        keys.append(Keyframe(float(time), position, target, None if fov is None else float(fov)))
    return keys, up


def load_keyframes(path: str | os.PathLike) -> tuple[list[Keyframe], tuple[float, float, float] | None]:
    """Read a keyframe file.

    The file is JSON: ``{"up": [0, 1, 0], "keys": [{"time": 0, "position":
    [x, y, z], "target": [x, y, z], "fov": 60}, ...]}`` (``up`` and each
    ``fov`` optional; a bare list of keys is accepted too). World space,
    seconds, vertical fov in degrees.

    Raises
    ------
    InputError
        (parameter ``keys``) an unreadable file, fewer than 2 keys, a missing
        or non-finite field, a target equal to its position, times that do not
        increase, a fov outside (0, 180).
    """
    source = Path(path)
    try:
        text = source.read_text()
    except OSError as exc:
        raise InputError.for_parameter("keys", source, f"cannot read ({exc.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError.for_parameter("keys", source, f"not valid JSON ({exc.msg}, line {exc.lineno})") from None
    except ValueError as exc:  # e.g. NaN literals json cannot turn into numbers
        raise InputError.for_parameter("keys", source, f"not valid JSON ({exc})") from None
    return _parse_keys(data, source)


def catmull_rom(points: np.ndarray, times: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Non-uniform Catmull-Rom spline through ``points`` at key ``times``, evaluated at times ``at``.

    Between keys ``i`` and ``i + 1`` the curve is the Barry-Goldman pyramid
    over ``points[i-1 .. i+2]`` with the key *times* as its knots, evaluated
    at the time itself: the tangent at a key is the same from both of its
    segments, so the velocity (and the speed) is continuous in time across the
    keys, however unevenly they are spaced. The end points and end times are
    mirrored (``P_{-1} = 2 P_0 - P_1``, ``t_{-1} = 2 t_0 - t_1``), so two keys
    give a straight line travelled at constant speed. A segment whose two keys
    are at one point stands still (a pause; the speed drops to zero there).

    Parameters
    ----------
    points : (K, D) array, K >= 2
    times : (K,) strictly increasing array, seconds
    at : (M,) array of times in ``[times[0], times[-1]]`` (clamped)

    Returns
    -------
    (M, D) float64 array
    """
    p = np.asarray(points, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    at = np.clip(np.asarray(at, dtype=np.float64), times[0], times[-1])
    padded = np.concatenate([2 * p[:1] - p[1:2], p, 2 * p[-1:] - p[-2:-1]])
    knots = np.concatenate([[2 * times[0] - times[1]], times, [2 * times[-1] - times[-2]]])
    i = np.clip(np.searchsorted(times, at, side="right") - 1, 0, len(times) - 2)
    p0, p1, p2, p3 = (padded[i + k] for k in range(4))
    t0, t1, t2, t3 = (knots[i + k][:, None] for k in range(4))
    t = at[:, None]
    a1 = ((t1 - t) * p0 + (t - t0) * p1) / (t1 - t0)
    a2 = ((t2 - t) * p1 + (t - t1) * p2) / (t2 - t1)
    a3 = ((t3 - t) * p2 + (t - t2) * p3) / (t3 - t2)
    b1 = ((t2 - t) * a1 + (t - t0) * a2) / (t2 - t0)
    b2 = ((t3 - t) * a2 + (t - t1) * a3) / (t3 - t1)
    out = ((t2 - t) * b1 + (t - t1) * b2) / (t2 - t1)
    still = np.all(p1 == p2, axis=1)
    out[still] = p1[still]  # a repeated key position: standing still over this segment
    return out


def keyframe_path(keys, *, frames: int, fov_y: float, up=None, source: str = "keys") -> CameraPath:
    """The path through ``keys`` (at least 2, times increasing), sampled at ``frames`` evenly spaced times
    from the first key's to the last's.

    Positions and targets: :func:`catmull_rom` (knots at the key times); fov: linear in
    time (a key without one has ``fov_y``, the view's); orientation: look-at
    with ``up`` (default +Y) at every frame.

    Raises
    ------
    InputError
        (parameter ``keys``) a frame whose interpolated target meets its
        position, or whose view direction is within 0.5 degrees of ``up``.
    """
    frames = check_frames(frames)
    keys = list(keys)
    if len(keys) < 2:
        raise InputError.for_parameter("keys", source, f"{len(keys)} key(s): a path needs at least 2")
    up = np.array([0.0, 1.0, 0.0]) if up is None else np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    times = np.array([k.time for k in keys])
    at = np.full(1, times[0]) if frames == 1 else np.linspace(times[0], times[-1], frames)
    positions = catmull_rom(np.array([k.position for k in keys]), times, at)
    targets = catmull_rom(np.array([k.target for k in keys]), times, at)
    fovs = np.interp(at, times, [fov_y if k.fov is None else k.fov for k in keys])
    matrices = np.empty((frames, 4, 4))
    for i, (eye, target) in enumerate(zip(positions, targets)):
        direction = target - eye
        length = np.linalg.norm(direction)
        if length <= 1e-9 * max(1.0, np.linalg.norm(eye)):
            raise InputError.for_parameter("keys", source, f"frame {i + 1}: the interpolated target meets the "
                                                           "position (no view direction)")
        if abs(float(direction @ up)) / length > _PARALLEL_COSINE:
            raise InputError.for_parameter("keys", source, f"frame {i + 1}: the view direction is parallel to up "
                                                           f"{up.tolist()} (orientation undefined; give another up)")
        matrices[i] = camera_to_world_matrix(eye=eye, up=up, target=target)
    parameters = {"keys": [{"time": k.time, "position": list(k.position), "target": list(k.target), "fov": k.fov}
                           for k in keys], "up": up.tolist(), "interpolation": "Catmull-Rom, knots at the key times"}
    return CameraPath("keys", matrices, fovs, at, pivot=None, parameters=parameters)
