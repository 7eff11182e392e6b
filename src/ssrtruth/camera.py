"""The camera: the one place where projection math lives.

:class:`Camera` is the pinhole camera of a view; the plain functions beside it
(look-at, perspective and orthographic matrices, pixel rays, framing) are
what it, the shadow maps and the mesh loader's added camera are built from.
Mitsuba's sensors are converted in :mod:`ssrtruth.gt.sensor`.

Conventions (DESIGN.md): view space is OpenGL's (right-handed, the camera at
the origin looking down -Z, +Y up, +X right); the projection is an OpenGL
perspective matrix; window depth is ``z_ndc * 0.5 + 0.5`` in [0, 1]; pixel
``(row i, col j)`` is centred at screen ``x = j + 0.5, y = i + 0.5`` with row 0
at the top.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from ._array import sqrt
from .exceptions import InputError

__all__ = ["Camera", "MAX_IMAGE_SIDE", "check_size", "camera_to_world_matrix", "world_to_view_matrix",
           "look_at_matrix", "perspective_matrix", "orthographic_matrix", "pixel_centres", "pixel_ray_directions",
           "vertical_fov", "framing_distance", "farthest_corner_distance"]

#: Largest accepted image side in pixels (8K). Past it a 1-sample G-buffer,
#: truth and the Dr.Jit wavefront no longer fit a 24 GiB machine comfortably.
MAX_IMAGE_SIDE = 8192


def check_size(width: int, height: int, *, name: str = "size") -> tuple[int, int]:
    """Validate an image size and return it as ints.

    Raises
    ------
    InputError
        If a side is not an integer in ``[1, MAX_IMAGE_SIDE]``.
    """
    shown = _Size(f"{width}x{height}")
    try:
        w, h = int(width), int(height)
    except (TypeError, ValueError):
        raise InputError.for_parameter(name, shown, "width and height must be integers") from None
    if w != width or h != height or not (1 <= w <= MAX_IMAGE_SIDE and 1 <= h <= MAX_IMAGE_SIDE):
        raise InputError.for_parameter(name, shown,
                                       f"width and height must be integers between 1 and {MAX_IMAGE_SIDE}")
    return w, h


class _Size(str):
    """``WxH`` as error messages show it (unquoted)."""

    def __repr__(self) -> str:
        return str(self)


# ------------------------------------------------------- projection math
# Plain functions of numbers, so that the camera, the shadow maps and the mesh
# loader's framing share one formula for each matrix.
def camera_to_world_matrix(*, eye, up, target=None, forward=None) -> np.ndarray:
    """The camera-to-world transform of a camera at ``eye`` looking at ``target`` (or along ``forward``).

    The columns are the camera's right, up and back axes and ``eye``: OpenGL's
    view space (looking down -Z, +Y up) in world space. Give exactly one of
    ``target`` and ``forward``.

    Parameters
    ----------
    eye : (3,) array_like
        Camera position, world space.
    up : (3,) array_like
        World direction that appears upwards; must not be parallel to the view direction.
    target : (3,) array_like, optional
        World point at the centre of the view.
    forward : (3,) array_like, optional
        World view direction (need not be unit length).

    Returns
    -------
    (4, 4) float64 array
        A rigid transform (orthonormal, right-handed rotation).
    """
    if (target is None) == (forward is None):
        raise TypeError("camera_to_world_matrix: give exactly one of target and forward")
    eye = np.asarray(eye, np.float64)
    if forward is None:
        forward = np.asarray(target, np.float64) - eye
    forward = np.asarray(forward, np.float64) / np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    matrix = np.eye(4)
    matrix[:3, 0], matrix[:3, 1], matrix[:3, 2], matrix[:3, 3] = right, np.cross(right, forward), -forward, eye
    return matrix


def world_to_view_matrix(camera_to_world) -> np.ndarray:
    """The inverse of a rigid camera-to-world transform: the OpenGL "view" matrix.

    Parameters
    ----------
    camera_to_world : (4, 4) array_like
        Rotation and translation only.

    Returns
    -------
    (4, 4) float64 array
        ``[R^T, -R^T t]``, exact for a rigid transform (no general inversion).
    """
    camera_to_world = np.asarray(camera_to_world, np.float64)
    rotation, translation = camera_to_world[:3, :3], camera_to_world[:3, 3]
    matrix = np.eye(4)
    matrix[:3, :3] = rotation.T
    matrix[:3, 3] = -rotation.T @ translation
    return matrix


def look_at_matrix(*, eye, up, target=None, forward=None) -> np.ndarray:
    """World -> view matrix (``gluLookAt``) of a camera at ``eye``; see :func:`camera_to_world_matrix`.

    Returns
    -------
    (4, 4) float64 array
    """
    return world_to_view_matrix(camera_to_world_matrix(eye=eye, up=up, target=target, forward=forward))


def perspective_matrix(*, fov_y: float, aspect: float, near: float, far: float) -> np.ndarray:
    """View -> clip matrix of a symmetric perspective frustum (``gluPerspective``).

    Parameters
    ----------
    fov_y : float
        Full vertical field of view in degrees.
    aspect : float
        Width over height.
    near, far : float
        Clip distances along -Z in scene units, ``0 < near < far``.

    Returns
    -------
    (4, 4) float64 array
        Maps ``z = -near`` to ``z_ndc = -1`` and ``z = -far`` to ``+1``.
    """
    f = 1.0 / math.tan(math.radians(fov_y) / 2.0)
    return np.array(
        [
            [f / aspect, 0.0, 0.0, 0.0],
            [0.0, f, 0.0, 0.0],
            [0.0, 0.0, (far + near) / (near - far), 2.0 * far * near / (near - far)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )


def orthographic_matrix(*, half_width: float, half_height: float, near: float, far: float) -> np.ndarray:
    """View -> clip matrix of a box centred on the view axis (``glOrtho`` with ``left = -right``).

    Parameters
    ----------
    half_width, half_height : float
        Half the box's extent along X and Y, scene units.
    near, far : float
        Clip distances along -Z in scene units, ``near < far``.

    Returns
    -------
    (4, 4) float64 array
    """
    return np.array(
        [
            [1.0 / half_width, 0.0, 0.0, 0.0],
            [0.0, 1.0 / half_height, 0.0, 0.0],
            [0.0, 0.0, -2.0 / (far - near), -(far + near) / (far - near)],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def pixel_centres(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Screen coordinates ``x = j + 0.5, y = i + 0.5`` of every pixel centre.

    Returns
    -------
    x, y : (height, width) float64 arrays
        Pixels, row 0 at the top.
    """
    x = np.arange(width, dtype=np.float64) + 0.5
    y = np.arange(height, dtype=np.float64) + 0.5
    return np.meshgrid(x, y)


def pixel_ray_directions(px, py, *, width: int, height: int, fov_y: float):
    """Unit view-space directions of a pinhole camera's rays through screen points.

    Components in and out, with arithmetic only, so that the same formula runs
    on numpy arrays and inside Dr.Jit kernels.

    Parameters
    ----------
    px, py : array_like or Dr.Jit array
        Screen coordinates in pixels (x right, y down, row 0 at the top).
    width, height : int
        Image size in pixels.
    fov_y : float
        Full vertical field of view in degrees.

    Returns
    -------
    x, y, z : arrays like ``px``
        Unit directions in OpenGL view space (``z < 0``).
    """
    tan_half = math.tan(math.radians(fov_y) / 2.0)
    dx = (px * (2.0 / width) - 1.0) * (tan_half * (width / height))
    dy = (1.0 - py * (2.0 / height)) * tan_half
    inverse_length = 1.0 / sqrt(dx * dx + dy * dy + 1.0)
    return dx * inverse_length, dy * inverse_length, -inverse_length


def vertical_fov(horizontal_fov: float, *, width: int, height: int) -> float:
    """The vertical field of view, in degrees, of a horizontal one on a ``width x height`` image."""
    return math.degrees(2.0 * math.atan(math.tan(math.radians(horizontal_fov) / 2.0) * height / width))


def framing_distance(*, half_width: float, half_height: float, fov_y: float, aspect: float) -> float:
    """Distance at which a rectangle facing the camera just fills the frame.

    Parameters
    ----------
    half_width, half_height : float
        Half the rectangle's extent, scene units.
    fov_y : float
        Full vertical field of view in degrees.
    aspect : float
        Width over height of the frame.

    Returns
    -------
    float
        Scene units from the eye to the rectangle's plane; the rectangle's
        wider side (relative to the frame) touches the frame's border.
    """
    tan_half = math.tan(math.radians(fov_y) / 2.0)
    return max(half_height / tan_half, half_width / (tan_half * aspect))


def farthest_corner_distance(point, *, bounds_min, bounds_max) -> float:
    """Distance from ``point`` to the farthest corner of an axis-aligned box.

    A far plane at least this far keeps the whole box in front of it, whatever
    the view direction.

    Parameters
    ----------
    point, bounds_min, bounds_max : (3,) array_like
        World space.

    Returns
    -------
    float
    """
    lo, hi = np.asarray(bounds_min, np.float64), np.asarray(bounds_max, np.float64)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return float(np.max(np.linalg.norm(corners - np.asarray(point, np.float64), axis=1)))


def _as_matrix(value) -> np.ndarray:
    m = np.asarray(value, dtype=np.float64)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise InputError("camera_to_world: expected a finite 4x4 matrix")
    return m


@dataclass(frozen=True)
class Camera:
    """A pinhole camera with OpenGL conventions.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    fov_y : float
        Full vertical field of view in degrees, in (0, 180).
    near, far : float
        Clip distances along -Z in scene units, ``0 < near < far``.
    camera_to_world : (4, 4) array
        Rigid transform from OpenGL view space to world space.
    """

    width: int
    height: int
    fov_y: float
    near: float
    far: float
    camera_to_world: np.ndarray = field(repr=False)

    def __post_init__(self):
        check_size(self.width, self.height)
        if not (0.0 < float(self.fov_y) < 180.0):
            raise InputError(f"fov_y {self.fov_y}: must be in (0, 180) degrees")
        if not (math.isfinite(self.near) and math.isfinite(self.far)):
            raise InputError(f"near {self.near}, far {self.far}: must be finite")
        if self.near <= 0.0:
            raise InputError(f"near {self.near}: must be > 0")
        if self.near >= self.far:
            raise InputError(f"near {self.near} >= far {self.far}: near must be smaller than far")
        m = _as_matrix(self.camera_to_world)
        rotation = m[:3, :3]
        if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-5) or np.linalg.det(rotation) < 0:
            raise InputError("camera_to_world: the rotation part must be orthonormal and right-handed")
        object.__setattr__(self, "camera_to_world", m)

    # ----------------------------------------------------------------- basics
    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return (self.width, self.height)

    @property
    def aspect(self) -> float:
        return self.width / self.height

    @property
    def tan_half_fov_y(self) -> float:
        return math.tan(math.radians(self.fov_y) / 2.0)

    @property
    def eye(self) -> np.ndarray:
        """Camera position in world space, (3,) float64."""
        return self.camera_to_world[:3, 3].copy()

    @property
    def view_matrix(self) -> np.ndarray:
        """World -> view (OpenGL "view" matrix), (4, 4) float64."""
        return world_to_view_matrix(self.camera_to_world)

    @property
    def projection_matrix(self) -> np.ndarray:
        """View -> clip, OpenGL ``gluPerspective`` form, (4, 4) float64."""
        return perspective_matrix(fov_y=self.fov_y, aspect=self.aspect, near=self.near, far=self.far)

    def resized(self, width: int, height: int) -> "Camera":
        """The same camera with another image size; the vertical fov is kept."""
        return Camera(width, height, self.fov_y, self.near, self.far, self.camera_to_world)

    # ------------------------------------------- formulas on component arrays
    # These take and return tuples of components and use only arithmetic, so
    # the same formula runs on numpy arrays and inside Dr.Jit kernels.
    def rotate_to_world(self, x, y, z):
        """Rotate view-space direction components into world space."""
        m = self.camera_to_world
        return tuple(float(m[i, 0]) * x + float(m[i, 1]) * y + float(m[i, 2]) * z for i in range(3))

    def rotate_to_view(self, x, y, z):
        """Rotate world-space direction components into view space."""
        m = self.camera_to_world
        return tuple(float(m[0, i]) * x + float(m[1, i]) * y + float(m[2, i]) * z for i in range(3))

    def point_to_view(self, x, y, z):
        """World-space point components -> view space."""
        e = self.camera_to_world[:3, 3]
        return self.rotate_to_view(x - float(e[0]), y - float(e[1]), z - float(e[2]))

    def ray_direction(self, px, py):
        """Unit view-space direction through screen point ``(px, py)`` (pixels); see :func:`pixel_ray_directions`."""
        return pixel_ray_directions(px, py, width=self.width, height=self.height, fov_y=self.fov_y)

    def project(self, x, y, z):
        """View-space point -> ``(px, py, depth)``: screen pixels (row 0 at the
        top) and window depth. Only meaningful for ``z < 0``."""
        f = 1.0 / self.tan_half_fov_y
        inverse_w = 1.0 / -z
        px = (x * (f / self.aspect) * inverse_w * 0.5 + 0.5) * self.width
        py = (0.5 - y * f * inverse_w * 0.5) * self.height
        return px, py, self.window_depth(z)

    def window_depth(self, z_view):
        """Window depth in [0, 1] of view-space ``z`` (negative in front)."""
        n, f = self.near, self.far
        return ((f + n) / (f - n) + (2.0 * f * n / (f - n)) / z_view) * 0.5 + 0.5

    def linear_depth(self, depth):
        """Linear depth ``-z_view`` of window depth: ``2nf / (f + n - z_ndc (f - n))``."""
        n, f = self.near, self.far
        return (2.0 * n * f) / ((f + n) - (depth * 2.0 - 1.0) * (f - n))

    # ------------------------------------------------- numpy (..., 3) wrappers
    def world_to_view(self, points: np.ndarray) -> np.ndarray:
        """World -> view space for (..., 3) points (float64)."""
        p = np.asarray(points, dtype=np.float64)
        return np.stack(self.point_to_view(p[..., 0], p[..., 1], p[..., 2]), axis=-1)

    def view_to_world(self, points: np.ndarray) -> np.ndarray:
        """View -> world space for (..., 3) points (float64)."""
        m = self.camera_to_world
        return np.asarray(points, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]

    def world_to_view_directions(self, directions: np.ndarray) -> np.ndarray:
        """Rotate (..., 3) world-space directions (or normals) into view space."""
        d = np.asarray(directions, dtype=np.float64)
        return np.stack(self.rotate_to_view(d[..., 0], d[..., 1], d[..., 2]), axis=-1)

    def view_to_world_directions(self, directions: np.ndarray) -> np.ndarray:
        """Rotate (..., 3) view-space directions (or normals) into world space."""
        d = np.asarray(directions, dtype=np.float64)
        return np.stack(self.rotate_to_world(d[..., 0], d[..., 1], d[..., 2]), axis=-1)

    def view_to_clip(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) view-space points -> (..., 4) clip-space coordinates."""
        p = np.asarray(points, dtype=np.float64)
        homogeneous = np.concatenate([p, np.ones(p.shape[:-1] + (1,))], axis=-1)
        return homogeneous @ self.projection_matrix.T

    def view_to_pixel(self, points: np.ndarray) -> np.ndarray:
        """Project (..., 3) view-space points to (..., 3) ``(px, py, depth)``.

        See :meth:`project`; points at ``z >= 0`` give non-finite values.
        """
        p = np.asarray(points, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.stack(self.project(p[..., 0], p[..., 1], p[..., 2]), axis=-1)

    def pixel_to_view(self, px, py, depth) -> np.ndarray:
        """Unproject screen ``px, py`` (pixels) and window depth to view space."""
        px = np.asarray(px, dtype=np.float64)
        py = np.asarray(py, dtype=np.float64)
        z = -self.linear_depth(np.asarray(depth, dtype=np.float64))
        t = self.tan_half_fov_y
        ndc_x = 2.0 * px / self.width - 1.0
        ndc_y = 1.0 - 2.0 * py / self.height
        return np.stack([ndc_x * t * self.aspect * -z, ndc_y * t * -z, z], axis=-1)

    def pixel_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Screen coordinates of every pixel centre, two (H, W) float64 arrays; see :func:`pixel_centres`."""
        return pixel_centres(self.width, self.height)

    def view_ray_directions(self, px=None, py=None) -> np.ndarray:
        """Unit view-space directions through screen points (default: pixel centres).

        Returns
        -------
        (..., 3) float64 array; (H, W, 3) for the pixel centres.
        """
        if px is None or py is None:
            px, py = self.pixel_centres()
        return np.stack(self.ray_direction(np.asarray(px, dtype=np.float64),
                                           np.asarray(py, dtype=np.float64)), axis=-1)

    # ----------------------------------------------------------- persistence
    def to_dict(self) -> dict:
        """A JSON-serialisable description (the EXR metadata form)."""
        return {
            "width": self.width,
            "height": self.height,
            "fov_y": float(self.fov_y),
            "near": float(self.near),
            "far": float(self.far),
            "camera_to_world": self.camera_to_world.tolist(),
            "view_matrix": self.view_matrix.tolist(),
            "projection_matrix": self.projection_matrix.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Camera":
        try:
            return cls(int(data["width"]), int(data["height"]), float(data["fov_y"]),
                       float(data["near"]), float(data["far"]), np.asarray(data["camera_to_world"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"camera metadata: missing or malformed field ({exc})") from None

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> "Camera":
        try:
            return cls.from_dict(json.loads(text))
        except json.JSONDecodeError as exc:
            raise InputError(f"camera metadata: not valid JSON ({exc.msg})") from None

    def __eq__(self, other) -> bool:
        if not isinstance(other, Camera):
            return NotImplemented
        return (self.size == other.size and self.fov_y == other.fov_y and self.near == other.near
                and self.far == other.far and np.array_equal(self.camera_to_world, other.camera_to_world))

    __hash__ = None  # mutable numpy member; cameras are compared, not hashed
