"""The projection functions of :mod:`ssrtruth.camera` against independent
computations and against the formulas they replaced (inlined here, marked
"pre-refactor", from shadows.py, meshes.py and the Camera class)."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest

from ssrtruth.camera import (Camera, camera_to_world_matrix, farthest_corner_distance, framing_distance,
                             look_at_matrix, orthographic_matrix, perspective_matrix, pixel_centres,
                             pixel_ray_directions, vertical_fov, world_to_view_matrix)

RNG = np.random.default_rng(7)
VIEWS = [((1.0, 2.0, 5.0), (0.0, 0.5, 0.0)), ((-3.0, 0.2, 1.0), (4.0, -1.0, 2.5)), ((0.0, 0.0, 0.0), (0.0, 0.3, -1.0))]


def _random_rigid(rng) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = q, rng.normal(size=3) * 5
    return m


def _pre_refactor_shadow_look_at(eye, forward, up) -> np.ndarray:
    """Pre-refactor formula: raster/shadows.py ``_look_at``."""
    f = np.asarray(forward, np.float64) / np.linalg.norm(forward)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ np.asarray(eye, np.float64)
    return m


@pytest.mark.parametrize("eye, target", VIEWS)
def test_camera_to_world_matrix_is_a_rigid_look_at(eye, target):
    m = camera_to_world_matrix(eye=eye, target=target, up=(0.0, 1.0, 0.0))
    rotation = m[:3, :3]
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(m[:3, 3], eye)
    np.testing.assert_array_equal(m[3], [0, 0, 0, 1])
    # View space looks down -Z; +Y (up) has a positive world-Y component; +X is forward x up.
    forward = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    np.testing.assert_allclose(-rotation[:, 2], forward, atol=1e-12)
    assert rotation[1, 1] > 0
    right = np.cross(forward, [0, 1, 0])
    np.testing.assert_allclose(rotation[:, 0], right / np.linalg.norm(right), atol=1e-12)
    np.testing.assert_array_equal(camera_to_world_matrix(eye=eye, forward=np.subtract(target, eye), up=(0, 1, 0)), m)


def test_camera_to_world_matrix_needs_one_of_target_and_forward():
    with pytest.raises(TypeError):
        camera_to_world_matrix(eye=(0, 0, 0), up=(0, 1, 0))
    with pytest.raises(TypeError):
        camera_to_world_matrix(eye=(0, 0, 0), up=(0, 1, 0), target=(0, 0, -1), forward=(0, 0, -1))


def test_world_to_view_matrix_is_the_inverse():
    for _ in range(20):
        m = _random_rigid(RNG)
        np.testing.assert_allclose(world_to_view_matrix(m), np.linalg.inv(m), atol=1e-12)


@pytest.mark.parametrize("forward, up", [((1, 0, 0), (0, 1, 0)), ((0, -1, 0), (0, 0, 1)), ((0, 0, -1), (0, 1, 0)),
                                         ((0.3, -0.9, 0.2), (0, 1, 0)), ((0.0, -1.0, 0.0), (1, 0, 0))])
def test_look_at_matrix_is_the_pre_refactor_shadow_look_at(forward, up):
    eye = np.array([0.5, 2.0, -1.0])
    # Within rounding: the translation is now Camera.view_matrix's -R^T t, summed in another order.
    np.testing.assert_allclose(look_at_matrix(eye=eye, forward=forward, up=up),
                               _pre_refactor_shadow_look_at(eye, forward, up), rtol=1e-15, atol=1e-15)


def test_camera_view_matrix_is_world_to_view_matrix():
    camera_to_world = camera_to_world_matrix(eye=(1, 2, 5), target=(0, 0.5, 0), up=(0, 1, 0))
    camera = Camera(320, 180, 50.0, 0.1, 40.0, camera_to_world)
    # Pre-refactor formula: Camera.view_matrix.
    r, t = camera.camera_to_world[:3, :3], camera.camera_to_world[:3, 3]
    expected = np.eye(4)
    expected[:3, :3], expected[:3, 3] = r.T, -r.T @ t
    np.testing.assert_array_equal(camera.view_matrix, expected)


@pytest.mark.parametrize("fov_y, aspect, near, far", [(50.0, 16 / 9, 0.1, 40.0), (90.0, 1.0, 1e-4, 3.0),
                                                      (20.0, 0.5, 2.0, 2000.0)])
def test_perspective_matrix(fov_y, aspect, near, far):
    m = perspective_matrix(fov_y=fov_y, aspect=aspect, near=near, far=far)
    # Pre-refactor formula: Camera.projection_matrix.
    f = 1.0 / math.tan(math.radians(fov_y) / 2.0)
    expected = np.array([[f / aspect, 0.0, 0.0, 0.0], [0.0, f, 0.0, 0.0],
                         [0.0, 0.0, (far + near) / (near - far), 2.0 * far * near / (near - far)], [0.0, 0.0, -1.0, 0.0]])
    np.testing.assert_array_equal(m, expected)
    # Independent: the frustum's corners on the near and far planes go to the NDC cube's corners.
    t = math.tan(math.radians(fov_y) / 2)
    for distance, z_ndc in ((near, -1.0), (far, 1.0)):
        clip = m @ np.array([t * aspect * distance, -t * distance, -distance, 1.0])
        np.testing.assert_allclose(clip[:3] / clip[3], [1.0, -1.0, z_ndc], atol=1e-9)
    camera = Camera(64, int(round(64 / aspect)), fov_y, near, far, np.eye(4))
    np.testing.assert_array_equal(camera.projection_matrix,
                                  perspective_matrix(fov_y=fov_y, aspect=camera.aspect, near=near, far=far))


def test_perspective_matrix_of_a_cube_face_is_the_pre_refactor_shadow_one():
    near, far = 1e-3, 12.5
    # Pre-refactor formula: raster/shadows.py ``_perspective_90``; 1 / tan(45 degrees) is 1 within rounding.
    expected = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0],
                         [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)], [0, 0, -1.0, 0]])
    np.testing.assert_allclose(perspective_matrix(fov_y=90.0, aspect=1.0, near=near, far=far), expected,
                               rtol=1e-15, atol=0)
    assert np.array_equal(perspective_matrix(fov_y=90.0, aspect=1.0, near=near, far=far).astype(np.float32),
                          expected.astype(np.float32)), "the uploaded (float32) matrix is unchanged"


def test_orthographic_matrix():
    half, near, far = 3.2, 0.0, 6.4
    m = orthographic_matrix(half_width=half, half_height=half, near=near, far=far)
    # Pre-refactor formula: raster/shadows.py ``_orthographic``.
    expected = np.array([[1.0 / half, 0, 0, 0], [0, 1.0 / half, 0, 0],
                         [0, 0, -2.0 / (far - near), -(far + near) / (far - near)], [0, 0, 0, 1.0]])
    np.testing.assert_array_equal(m, expected)
    m = orthographic_matrix(half_width=2.0, half_height=0.5, near=1.0, far=5.0)
    for point, ndc in (((2.0, -0.5, -1.0), (1.0, -1.0, -1.0)), ((-2.0, 0.5, -5.0), (-1.0, 1.0, 1.0))):
        np.testing.assert_allclose(m @ np.array([*point, 1.0]), [*ndc, 1.0], atol=1e-12)


def test_shadow_tiles_are_the_pre_refactor_ones():
    from ssrtruth.raster.shadows import TILE_SIZE, tile_matrices

    light = types.SimpleNamespace
    lights = [light(kind="directional", direction=(0.3, -0.9, 0.2), position=(0, 0, 0)),
              light(kind="point", direction=(0, 0, -1), position=(0.5, 2.0, -1.0))]
    lo, hi = np.array([-2.0, -1.0, -3.0]), np.array([2.5, 3.0, 1.5])
    matrices, first, texel = tile_matrices(lights, lo, hi)
    assert first == [0, 1] and len(matrices) == 7
    # Pre-refactor formulas of tile_matrices.
    centre, radius = (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)) / 2, 1e-3)
    direction = np.asarray(lights[0].direction, np.float64)
    up = (0, 1, 0) if abs(direction[1]) < 0.9 else (1, 0, 0)
    view = _pre_refactor_shadow_look_at(centre - direction * radius * 1.01, direction, up)
    half, near, far = radius * 1.01, 0.0, radius * 2.02
    ortho = np.array([[1.0 / half, 0, 0, 0], [0, 1.0 / half, 0, 0],
                      [0, 0, -2.0 / (far - near), -(far + near) / (far - near)], [0, 0, 0, 1.0]])
    np.testing.assert_allclose(matrices[0], ortho @ view, rtol=1e-15, atol=1e-15)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    position = np.asarray(lights[1].position, np.float64)
    far = max(float(np.max(np.linalg.norm(corners - position, axis=1))) * 1.01, 1e-2)
    near = max(far * 1e-4, 1e-4)
    cube = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                     [0, 0, -1.0, 0]])
    for matrix, axis in zip(matrices[1:], ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))):
        up = (0, 0, 1) if axis[1] != 0 else (0, 1, 0)
        np.testing.assert_allclose(matrix, cube @ _pre_refactor_shadow_look_at(position, axis, up), rtol=1e-15,
                                   atol=1e-15)
    # What the GPU gets is unchanged.
    np.testing.assert_array_equal(np.float32(matrices[0]), np.float32(ortho @ view))
    assert texel == [2.02 * radius / TILE_SIZE, 2.0 / TILE_SIZE]


def test_pixel_centres():
    x, y = pixel_centres(4, 3)
    assert x.shape == y.shape == (3, 4)
    np.testing.assert_array_equal(x[0], [0.5, 1.5, 2.5, 3.5])
    np.testing.assert_array_equal(y[:, 0], [0.5, 1.5, 2.5])


def test_pixel_ray_directions_are_the_pre_refactor_camera_rays():
    width, height, fov_y = 64, 36, 50.0
    px, py = pixel_centres(width, height)
    px, py = px + RNG.uniform(-0.5, 0.5, px.shape), py + RNG.uniform(-0.5, 0.5, py.shape)
    ours = pixel_ray_directions(px, py, width=width, height=height, fov_y=fov_y)
    # Pre-refactor formula: Camera.ray_direction.
    t = math.tan(math.radians(fov_y) / 2.0)
    dx = (px * (2.0 / width) - 1.0) * (t * (width / height))
    dy = (1.0 - py * (2.0 / height)) * t
    inverse_length = 1.0 / np.sqrt(dx * dx + dy * dy + 1.0)
    for a, b in zip(ours, (dx * inverse_length, dy * inverse_length, -inverse_length)):
        np.testing.assert_array_equal(a, b)
    # Independent: each ray projects back onto its screen point (the perspective matrix, NDC to pixels).
    direction = np.stack(ours, axis=-1)
    np.testing.assert_allclose(np.linalg.norm(direction, axis=-1), 1.0, atol=1e-12)
    clip = np.concatenate([direction * 2.0, np.ones(px.shape + (1,))], axis=-1) @ perspective_matrix(
        fov_y=fov_y, aspect=width / height, near=0.1, far=10.0).T
    ndc = clip[..., :2] / clip[..., 3:]
    np.testing.assert_allclose((ndc[..., 0] + 1) / 2 * width, px, atol=1e-9)
    np.testing.assert_allclose((1 - ndc[..., 1]) / 2 * height, py, atol=1e-9)


@pytest.mark.parametrize("eye, target", VIEWS)
def test_mesh_view_grid_is_the_pre_refactor_grid(eye, target):
    from ssrtruth.gt.meshes import _view_directions

    fov, columns, rows = 60.0, 32, 18
    # Pre-refactor formula: gt/meshes.py ``_view_directions`` (rows from the bottom; ours from the top).
    forward = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= max(np.linalg.norm(right), 1e-12)
    up = np.cross(right, forward)
    tan_half = math.tan(math.radians(fov) / 2)
    x = ((np.arange(columns) + 0.5) / columns * 2 - 1) * tan_half * 16 / 9
    y = ((np.arange(rows) + 0.5) / rows * 2 - 1) * tan_half
    xx, yy = np.meshgrid(x, y)
    expected = forward + xx.reshape(-1, 1) * right + yy.reshape(-1, 1) * up
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    ours = _view_directions(eye, target, fov, columns, rows)
    assert ours.shape == (rows * columns, 3)
    np.testing.assert_allclose(ours.reshape(rows, columns, 3)[::-1].reshape(-1, 3), expected, atol=1e-15)


def test_vertical_fov():
    # Pre-refactor formula: Camera.from_sensor.
    expected = math.degrees(2.0 * math.atan(math.tan(math.radians(60.0) / 2.0) * 200 / 400))
    assert vertical_fov(60.0, width=400, height=200) == expected
    # Independent: both fovs see the same frame, tan(h / 2) / tan(v / 2) = aspect.
    fov_y = vertical_fov(75.0, width=1280, height=720)
    assert math.tan(math.radians(75.0) / 2) / math.tan(math.radians(fov_y) / 2) == pytest.approx(1280 / 720, rel=1e-12)
    assert vertical_fov(40.0, width=100, height=100) == pytest.approx(40.0, rel=1e-12)


@pytest.mark.parametrize("extent", [(2.0, 1.0, 0.5), (0.3, 4.0, 1.0), (1.0, 0.5625, 0.0)])
def test_framing_distance(extent):
    fov = 45.0
    ours = framing_distance(half_width=extent[0] / 2, half_height=extent[1] / 2, fov_y=fov, aspect=1280 / 720)
    # Pre-refactor formula: gt/meshes.py's default camera distance (less its margins).
    tan_half = math.tan(math.radians(fov) / 2)
    expected = max(extent[1] / 2 / tan_half, extent[0] / 2 / (tan_half * 16 / 9))
    assert ours == pytest.approx(expected, rel=1e-15)
    # Independent: at that distance the rectangle's corner lies on the frame's border.
    m = perspective_matrix(fov_y=fov, aspect=1280 / 720, near=0.01, far=100.0)
    clip = m @ np.array([extent[0] / 2, extent[1] / 2, -ours, 1.0])
    assert max(abs(clip[0] / clip[3]), abs(clip[1] / clip[3])) == pytest.approx(1.0, rel=1e-12)


def test_farthest_corner_distance():
    lo, hi = np.array([-1.0, 0.0, -2.0]), np.array([3.0, 1.5, 0.5])
    for point in RNG.normal(size=(10, 3)) * 3:
        # Independent: the farthest of many points of the box is a corner, no farther.
        samples = lo + RNG.random((20000, 3)) * (hi - lo)
        brute = float(np.max(np.linalg.norm(samples - point, axis=1)))
        distance = farthest_corner_distance(point, bounds_min=lo, bounds_max=hi)
        assert brute <= distance
        # Pre-refactor formula: gt/render.py camera_for, raster/shadows.py tile_matrices.
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        assert distance == float(np.max(np.linalg.norm(corners - point, axis=1)))
