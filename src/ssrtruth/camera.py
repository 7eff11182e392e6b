"""The camera: the one place where projection math lives.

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

__all__ = ["Camera", "MAX_IMAGE_SIDE", "check_size"]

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
        r = self.camera_to_world[:3, :3]
        t = self.camera_to_world[:3, 3]
        m = np.eye(4)
        m[:3, :3] = r.T
        m[:3, 3] = -r.T @ t
        return m

    @property
    def projection_matrix(self) -> np.ndarray:
        """View -> clip, OpenGL ``gluPerspective`` form, (4, 4) float64."""
        f = 1.0 / self.tan_half_fov_y
        n, fa = self.near, self.far
        return np.array(
            [
                [f / self.aspect, 0.0, 0.0, 0.0],
                [0.0, f, 0.0, 0.0],
                [0.0, 0.0, (fa + n) / (n - fa), 2.0 * fa * n / (n - fa)],
                [0.0, 0.0, -1.0, 0.0],
            ]
        )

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
        """Unit view-space direction through screen point ``(px, py)`` (pixels)."""
        t = self.tan_half_fov_y
        dx = (px * (2.0 / self.width) - 1.0) * (t * self.aspect)
        dy = (1.0 - py * (2.0 / self.height)) * t
        inverse_length = 1.0 / sqrt(dx * dx + dy * dy + 1.0)
        return dx * inverse_length, dy * inverse_length, -inverse_length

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
        """Screen coordinates of every pixel centre, two (H, W) float64 arrays."""
        x = np.arange(self.width, dtype=np.float64) + 0.5
        y = np.arange(self.height, dtype=np.float64) + 0.5
        return np.meshgrid(x, y)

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

    # ------------------------------------------------------------ Mitsuba side
    @classmethod
    def from_sensor(cls, sensor, *, size: tuple[int, int] | None = None,
                    far: float | None = None) -> "Camera":
        """Build the camera of a Mitsuba ``perspective`` sensor.

        Mitsuba stores the horizontal fov for the film's aspect; it is converted
        to the vertical axis, which is kept when ``size`` changes the aspect.
        Mitsuba's camera frame (+X left, +Y up, +Z forward) becomes OpenGL's by
        flipping X and Z.

        Parameters
        ----------
        sensor : mitsuba.Sensor
            A ``perspective`` sensor without principal-point offset.
        size : (int, int), optional
            ``(width, height)``; default: the sensor's film size.
        far : float, optional
            Far distance; default: the sensor's ``far_clip``.
        """
        import mitsuba as mi

        name = sensor.id() or "sensor"
        params = mi.traverse(sensor)
        if "x_fov" not in params:
            raise InputError(f"view {name!r}: only 'perspective' sensors are supported")
        for key in ("principal_point_offset_x", "principal_point_offset_y"):
            if key in params and abs(float(params[key][0])) > 1e-9:
                raise InputError(f"view {name!r}: a principal point offset is not supported")
        film_w, film_h = (int(v) for v in sensor.film().size())
        x_fov = float(params["x_fov"][0])
        fov_y = math.degrees(2.0 * math.atan(math.tan(math.radians(x_fov) / 2.0) * film_h / film_w))
        width, height = size if size is not None else (film_w, film_h)
        matrix = np.array(sensor.world_transform().matrix, dtype=np.float64).reshape(4, 4)
        if matrix.ndim == 3:
            matrix = matrix[..., 0]
        camera_to_world = matrix @ np.diag([-1.0, 1.0, -1.0, 1.0])
        # Scale in to_world would change the fov; keep only the rotation.
        camera_to_world[:3, :3] /= np.linalg.norm(camera_to_world[:3, :3], axis=0, keepdims=True)
        return cls(width, height, fov_y, float(sensor.near_clip()),
                   float(far if far is not None else sensor.far_clip()), camera_to_world)
