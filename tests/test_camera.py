import math

import numpy as np
import pytest

from ssrtruth.camera import MAX_IMAGE_SIDE, Camera
from ssrtruth.exceptions import InputError


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, np.cross(back, right), back, eye
    return m


@pytest.fixture
def camera():
    return Camera(320, 180, 50.0, 0.1, 40.0, look_at((1.0, 2.0, 5.0), (0.0, 0.5, 0.0)))


def test_view_matrix_inverts_camera_to_world(camera):
    np.testing.assert_allclose(camera.view_matrix @ camera.camera_to_world, np.eye(4), atol=1e-12)


def test_pixel_centres_round_trip(camera):
    x, y = camera.pixel_centres()
    depth = np.linspace(0.05, 0.999, x.size).reshape(x.shape)
    points = camera.pixel_to_view(x, y, depth)
    projected = camera.view_to_pixel(points)
    np.testing.assert_allclose(projected[..., 0], x, atol=1e-9)
    np.testing.assert_allclose(projected[..., 1], y, atol=1e-9)
    np.testing.assert_allclose(projected[..., 2], depth, atol=1e-9)


def test_frustum_corners_and_depth_range(camera):
    t = math.tan(math.radians(camera.fov_y) / 2)
    z = -7.0
    top_left = np.array([-t * camera.aspect * -z, t * -z, z])
    x, y, _ = camera.view_to_pixel(top_left)
    assert abs(x) < 1e-9 and abs(y) < 1e-9  # row 0 at the top, column 0 at the left
    assert camera.window_depth(-camera.near) == pytest.approx(0.0, abs=1e-12)
    assert camera.window_depth(-camera.far) == pytest.approx(1.0, abs=1e-12)
    z_values = -np.geomspace(camera.near, camera.far, 50)
    np.testing.assert_allclose(camera.linear_depth(camera.window_depth(z_values)), -z_values, rtol=1e-9)


def test_ray_directions_point_down_minus_z_through_centres(camera):
    d = camera.view_ray_directions()
    assert d.shape == (180, 320, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-12)
    x, y = camera.pixel_centres()
    p = camera.view_to_pixel(d * 3.0)
    np.testing.assert_allclose(p[..., 0], x, atol=1e-9)
    np.testing.assert_allclose(p[..., 1], y, atol=1e-9)


def test_world_view_conversions_are_inverse(camera):
    rng = np.random.default_rng(1)
    p = rng.normal(size=(100, 3))
    np.testing.assert_allclose(camera.view_to_world(camera.world_to_view(p)), p, atol=1e-12)
    eye_view = camera.world_to_view(camera.eye)
    np.testing.assert_allclose(eye_view, 0.0, atol=1e-12)
    forward = camera.view_to_world_directions(np.array([0.0, 0.0, -1.0]))
    target_dir = np.array([0.0, 0.5, 0.0]) - camera.eye
    np.testing.assert_allclose(forward, target_dir / np.linalg.norm(target_dir), atol=1e-12)


def test_dict_round_trip(camera):
    assert Camera.from_json(camera.to_json()) == camera


@pytest.mark.parametrize("kwargs, message", [
    (dict(near=1.0, far=1.0), "near 1.0 >= far 1.0"),
    (dict(near=5.0, far=1.0), "near 5.0 >= far 1.0"),
    (dict(near=0.0), "near 0.0: must be > 0"),
    (dict(width=0), "width and height"),
    (dict(height=MAX_IMAGE_SIDE + 1), "width and height"),
    (dict(fov_y=180.0), "fov_y"),
])
def test_bad_camera_parameters(kwargs, message):
    args = dict(width=64, height=32, fov_y=45.0, near=0.1, far=10.0, camera_to_world=np.eye(4)) | kwargs
    with pytest.raises(InputError, match=message):
        Camera(**args)


def test_from_mitsuba_sensor_converts_fov_and_frame(gt):
    import mitsuba as mi

    from ssrtruth.gt.sensor import camera_from_sensor

    sensor = mi.load_dict({
        "type": "perspective", "fov": 60.0, "fov_axis": "x", "near_clip": 0.5, "far_clip": 50.0,
        "to_world": mi.ScalarTransform4f().look_at(origin=[1, 2, 3], target=[0, 0, 0], up=[0, 1, 0]),
        "film": {"type": "hdrfilm", "width": 400, "height": 200},
    })
    camera = camera_from_sensor(sensor)
    assert camera.size == (400, 200)
    expected_fov_y = math.degrees(2 * math.atan(math.tan(math.radians(30.0)) * 200 / 400))
    assert camera.fov_y == pytest.approx(expected_fov_y, rel=1e-6)
    np.testing.assert_allclose(camera.eye, [1, 2, 3], atol=1e-6)
    forward = camera.view_to_world_directions(np.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(forward, -np.array([1, 2, 3]) / np.linalg.norm([1, 2, 3]), atol=1e-6)
    # Mitsuba's +X is left; OpenGL's +X must be right: (forward x up) direction.
    right = camera.view_to_world_directions(np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(right, np.cross(forward, [0, 1, 0]) / np.linalg.norm(np.cross(forward, [0, 1, 0])),
                               atol=1e-6)
    # Resizing keeps the vertical fov.
    assert camera_from_sensor(sensor, size=(100, 100)).fov_y == pytest.approx(camera.fov_y)


def test_sensor_to_world_is_mitsubas_look_at(gt):
    import mitsuba as mi

    from ssrtruth.camera import camera_to_world_matrix
    from ssrtruth.gt.sensor import camera_from_sensor, sensor_to_world

    eye, target = [1.0, 2.0, 3.0], [0.0, 0.5, -1.0]
    ours = sensor_to_world(camera_to_world_matrix(eye=eye, target=target, up=[0.0, 1.0, 0.0]))
    mitsuba = mi.ScalarTransform4f().look_at(origin=eye, target=target, up=[0, 1, 0])
    np.testing.assert_allclose(np.array(ours.matrix), np.array(mitsuba.matrix), atol=1e-6)
    sensor = mi.load_dict({"type": "perspective", "fov": 45.0, "fov_axis": "y", "to_world": ours,
                           "film": {"type": "hdrfilm", "width": 64, "height": 48}})
    camera = camera_from_sensor(sensor)
    np.testing.assert_allclose(camera.camera_to_world, look_at(eye, target), atol=1e-6)
