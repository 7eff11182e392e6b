"""Mitsuba sensors and :class:`ssrtruth.camera.Camera`: the frame and fov conversions.

Mitsuba's camera frame is +X left, +Y up, +Z forward; OpenGL's view space
(the camera's) is +X right, +Y up, -Z forward. The two differ by flipping X
and Z, in both directions, here only.
"""

from __future__ import annotations

import numpy as np

from ssrtruth.camera import Camera, vertical_fov
from ssrtruth.exceptions import InputError

__all__ = ["camera_from_sensor", "sensor_to_world"]

#: Right-multiplied, turns a camera-to-world matrix of one frame into the other's.
_FLIP_X_Z = np.diag([-1.0, 1.0, -1.0, 1.0])


def camera_from_sensor(sensor, *, size: tuple[int, int] | None = None, far: float | None = None,
                       source=None) -> Camera:
    """The camera of a Mitsuba ``perspective`` sensor.

    Mitsuba stores the horizontal fov for the film's aspect; it is converted
    to the vertical axis, which is kept when ``size`` changes the aspect.

    Parameters
    ----------
    sensor : mitsuba.Sensor
        A ``perspective`` sensor without principal-point offset.
    size : (int, int), optional
        ``(width, height)`` in pixels; default: the sensor's film size.
    far : float, optional
        Far distance in scene units; default: the sensor's ``far_clip``.
    source : str or path, optional
        The scene file, named first in error messages.

    Raises
    ------
    InputError
        Another kind of sensor, a principal-point offset, a film with no
        pixels (width or height 0), or a film crop window. A crop window is
        refused rather than honoured: its pixels are an off-centre part of the
        film's frustum, which needs an off-axis projection that
        :class:`Camera` (like the principal-point offset) does not have, and
        ignoring it would silently render another picture than the file asks for.
    """
    import mitsuba as mi

    name = sensor.id() or "sensor"
    where = f"{source}: view {name!r}" if source is not None else f"view {name!r}"
    params = mi.traverse(sensor)
    if "x_fov" not in params:
        raise InputError(f"{where}: only 'perspective' sensors are supported")
    for key in ("principal_point_offset_x", "principal_point_offset_y"):
        if key in params and abs(float(params[key][0])) > 1e-9:
            raise InputError(f"{where}: a principal point offset is not supported")
    film = sensor.film()
    film_width, film_height = (int(v) for v in film.size())
    if film_width < 1 or film_height < 1:
        raise InputError(f"{where}: film size {film_width}x{film_height} has no pixels "
                         "(width and height must be >= 1)")
    crop_size = tuple(int(v) for v in film.crop_size())
    crop_offset = tuple(int(v) for v in film.crop_offset())
    if crop_size != (film_width, film_height) or crop_offset != (0, 0):
        raise InputError(f"{where}: a film crop window (crop_offset {crop_offset[0]},{crop_offset[1]}, "
                         f"crop size {crop_size[0]}x{crop_size[1]} of {film_width}x{film_height}) is not "
                         "supported; remove crop_* from the film (and use --size for another size)")
    fov_y = vertical_fov(float(params["x_fov"][0]), width=film_width, height=film_height)
    width, height = size if size is not None else (film_width, film_height)
    matrix = np.array(sensor.world_transform().matrix, dtype=np.float64).reshape(4, 4)
    camera_to_world = matrix @ _FLIP_X_Z
    # Scale in to_world would change the fov; keep only the rotation.
    camera_to_world[:3, :3] /= np.linalg.norm(camera_to_world[:3, :3], axis=0, keepdims=True)
    return Camera(width, height, fov_y, float(sensor.near_clip()),
                  float(far if far is not None else sensor.far_clip()), camera_to_world)


def sensor_to_world(camera_to_world):
    """A sensor's ``to_world`` transform for an OpenGL camera-to-world matrix.

    Parameters
    ----------
    camera_to_world : (4, 4) array_like
        Rigid transform from OpenGL view space to world space, e.g. from
        :func:`ssrtruth.camera.camera_to_world_matrix`.

    Returns
    -------
    mitsuba.ScalarTransform4f
    """
    import mitsuba as mi

    return mi.ScalarTransform4f((np.asarray(camera_to_world, np.float64) @ _FLIP_X_Z).tolist())
