"""Engine conventions (numpy only): every conversion and its inverse, and known matrices."""

from __future__ import annotations

import numpy as np
import pytest

from ssrtruth import conventions
from ssrtruth.camera import Camera, camera_to_world_matrix
from ssrtruth.conventions import CONVENTIONS
from ssrtruth.exceptions import InputError

# Round trips are float64 algebra with signed permutations and one rigid
# transform: measured worst error over these arrays (every convention and
# space) 1.4e-16 of the largest position, 2.3e-16 relative for linear and
# radial depth; 1e-12 leaves room for other BLAS builds and still catches any
# wrong sign or scale.
ROUND_TRIP = 1e-12


@pytest.fixture(scope="module")
def camera():
    # A tilted, off-origin camera (table-room's "table" view) so that no axis is special.
    pose = camera_to_world_matrix(eye=[-1.7, 1.6, 0.35], target=[0.25, 0.55, 3.3], up=[0.0, 1.0, 0.0])
    return Camera(16, 9, 55.0, 0.05, 200.0, pose)


@pytest.fixture(scope="module")
def points(camera):
    """View-space points at every pixel centre, linear depths spread from near to far."""
    rng = np.random.default_rng(15)
    directions = camera.view_ray_directions()
    linear = np.exp(rng.uniform(np.log(camera.near), np.log(camera.far), size=directions.shape[:2]))
    return directions * (linear / -directions[..., 2])[..., None], linear


def _unit(rng, shape):
    v = rng.normal(size=shape + (3,))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.mark.parametrize("name", CONVENTIONS)
def test_positions_and_normals_round_trip(name, camera, points):
    q, _ = points
    normals = _unit(np.random.default_rng(1), q.shape[:2])
    for space in conventions.NORMAL_SPACES:
        back = conventions.positions_to_ours(conventions.positions_from_ours(q, camera, name, space=space),
                                             camera, name, space=space)
        np.testing.assert_allclose(back, q, rtol=ROUND_TRIP, atol=ROUND_TRIP * camera.far)
        converted = conventions.normals_from_ours(normals, camera, name, space=space)
        np.testing.assert_allclose(np.linalg.norm(converted, axis=-1), 1.0, rtol=ROUND_TRIP)
        back = conventions.normals_to_ours(converted, camera, name, space=space)
        np.testing.assert_allclose(back, normals, atol=ROUND_TRIP)


@pytest.mark.parametrize("name", CONVENTIONS)
@pytest.mark.parametrize("kind", conventions.DEPTH_KINDS)
def test_depth_round_trip(name, kind, camera, points):
    _, linear = points
    depth = conventions.depth_from_ours(linear, camera, name, kind=kind)
    back = conventions.linear_depth_to_ours(depth, camera, name, kind=kind)
    # Device depth near the far plane is d = 1 - O(n/L): inverting it loses up to log10(f/n) = 3.6
    # digits here (200 / 0.05); measured worst 2.8e-13 relative, so 1e-9 bounds it with room.
    np.testing.assert_allclose(back, linear, rtol=1e-9 if kind == "device" else ROUND_TRIP)
    window = conventions.window_depth_to_ours(depth, camera, name, kind=kind)
    np.testing.assert_allclose(window, camera.window_depth(-linear), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", CONVENTIONS)
def test_screen_coordinates_round_trip(name, camera):
    px, py = camera.pixel_centres()
    convention = CONVENTIONS[name]
    u, v = conventions.uv_from_pixels(px, py, camera, name)
    # Texel (row i, col j) centre: u = (j + .5)/W; v = (i + .5)/H, or 1 - that where texture y points up.
    i, j = np.indices(px.shape)
    np.testing.assert_array_equal(u, (j + 0.5) / camera.width)
    expected_v = (i + 0.5) / camera.height
    np.testing.assert_allclose(v, expected_v if convention.texture_y_down else 1.0 - expected_v, atol=1e-15)
    back = conventions.uv_to_pixels(u, v, camera, name)
    np.testing.assert_allclose(back, (px, py), atol=1e-12)
    x, y = conventions.pixels_from_ours(px, py, camera, name)
    np.testing.assert_allclose(conventions.pixels_to_ours(x, y, camera, name), (px, py), atol=1e-12)


@pytest.mark.parametrize("name", CONVENTIONS)
def test_matrices_agree_with_the_point_and_depth_conversions(name, camera, points):
    """P_c V_c applied to the convention's world points gives the NDC of our pixel and the device depth."""
    q, linear = points
    convention = CONVENTIONS[name]
    world = conventions.positions_from_ours(q, camera, name, space="world")
    view = conventions.positions_from_ours(q, camera, name, space="view")
    homogeneous = np.concatenate([world, np.ones(world.shape[:-1] + (1,))], axis=-1)
    view_matrix = conventions.view_matrix(camera, name)
    np.testing.assert_allclose((homogeneous @ view_matrix.T)[..., :3], view, rtol=1e-12,
                               atol=1e-12 * convention.unit_scale * camera.far)
    np.testing.assert_allclose(conventions.camera_to_world_matrix(camera, name) @ view_matrix, np.eye(4),
                               atol=1e-12 * convention.unit_scale)
    rotation = view_matrix[:3, :3]
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-14)
    # A rotation between spaces of the same handedness, a reflection between different ones (Unity).
    same = convention.handedness == convention.view_handedness
    assert np.linalg.det(rotation) == pytest.approx(1.0 if same else -1.0)

    clip = np.concatenate([view, np.ones(view.shape[:-1] + (1,))], axis=-1) @ \
        conventions.projection_matrix(camera, name).T
    ndc = clip[..., :3] / clip[..., 3:]
    px, py = camera.pixel_centres()
    ndc_x, ndc_y = conventions.ndc_from_pixels(px, py, camera, name)
    np.testing.assert_allclose(ndc[..., 0], ndc_x, atol=1e-12)
    np.testing.assert_allclose(ndc[..., 1], ndc_y, atol=1e-12)
    device = ndc[..., 2] * 0.5 + 0.5 if tuple(convention.ndc_z_range) == (-1.0, 1.0) else ndc[..., 2]
    np.testing.assert_allclose(device, conventions.depth_from_ours(linear, camera, name, kind="device"),
                               atol=1e-12)


def _ndc_z(name, camera, distance):
    """NDC z of the view-axis point ``distance`` scene units in front of the camera."""
    point = conventions.positions_from_ours([0.0, 0.0, -distance], camera, name)
    clip = conventions.projection_matrix(camera, name) @ np.append(point, 1.0)
    return clip[2] / clip[3]


def test_known_projections(camera):
    n, f = camera.near, camera.far
    np.testing.assert_array_equal(conventions.projection_matrix(camera, "opengl"), camera.projection_matrix)
    assert _ndc_z("opengl", camera, n) == pytest.approx(-1.0) and _ndc_z("opengl", camera, f) == pytest.approx(1.0)
    # D3D: XMMatrixPerspectiveFovLH, near -> 0, far -> 1, w = +z (left-handed, looking down +Z).
    d3d = conventions.projection_matrix(camera, "d3d")
    np.testing.assert_allclose(d3d[2], [0.0, 0.0, f / (f - n), -n * f / (f - n)], rtol=1e-12)
    np.testing.assert_array_equal(d3d[3], [0.0, 0.0, 1.0, 0.0])
    assert _ndc_z("d3d", camera, n) == pytest.approx(0.0, abs=1e-12)
    assert _ndc_z("d3d", camera, f) == pytest.approx(1.0)
    assert _ndc_z("vulkan", camera, n) == pytest.approx(0.0, abs=1e-12)
    # Reverse-Z: near -> 1, far -> 0; Unreal's finite-far FReversedZPerspectiveMatrix row 2.
    for name in ("reverse-z", "unreal", "unity"):
        assert _ndc_z(name, camera, n) == pytest.approx(1.0)
        assert _ndc_z(name, camera, f) == pytest.approx(0.0, abs=1e-12)
    scale = CONVENTIONS["unreal"].unit_scale
    np.testing.assert_allclose(conventions.projection_matrix(camera, "unreal")[2],
                               [0.0, 0.0, -n / (f - n), scale * n * f / (f - n)], rtol=1e-12)
    # Vulkan: clip y down, so the top of the image is NDC y = -1.
    top = conventions.ndc_from_pixels(camera.width / 2, 0.0, camera, "vulkan")[1]
    assert top == -1.0 and conventions.ndc_from_pixels(camera.width / 2, 0.0, camera, "d3d")[1] == 1.0


def test_unreal_is_left_handed_z_up_in_centimetres(camera):
    unreal = CONVENTIONS["unreal"]
    assert np.linalg.det(unreal.world_matrix3) == pytest.approx(-1.0)
    # One metre up in ours (glTF's +Y) is 100 cm along Unreal's +Z.
    np.testing.assert_allclose(conventions.world_matrix("unreal") @ [0.0, 1.0, 0.0, 1.0], [0.0, 0.0, 100.0, 1.0])
    eye = conventions.camera_to_world_matrix(camera, "unreal")[:3, 3]
    np.testing.assert_allclose(eye, [-170.0, 35.0, 160.0])  # (x, z, y) of (-1.7, 1.6, 0.35) m, in cm
    # The camera looks down +Z of Unreal's view space; a point 2 m ahead is 200 cm there.
    ahead = camera.eye + 2.0 * camera.camera_to_world[:3, :3] @ [0.0, 0.0, -1.0]
    view = conventions.view_matrix(camera, "unreal") @ (conventions.world_matrix("unreal") @ np.append(ahead, 1.0))
    np.testing.assert_allclose(view[:3], [0.0, 0.0, 200.0], atol=1e-12)
    # SceneDepth (planar, cm) by default.
    assert conventions.depth_from_ours(2.0, camera, "unreal") == pytest.approx(200.0)


def test_unity_and_blender_axes(camera):
    assert np.linalg.det(CONVENTIONS["unity"].world_matrix3) == pytest.approx(-1.0)
    np.testing.assert_array_equal(conventions.world_matrix("unity") @ [1.0, 2.0, 3.0, 1.0], [-1.0, 2.0, 3.0, 1.0])
    # Blender: right-handed, glTF (x, y, z) -> (x, -z, y); our +Y is its +Z.
    assert np.linalg.det(CONVENTIONS["blender"].world_matrix3) == pytest.approx(1.0)
    np.testing.assert_array_equal(conventions.world_matrix("blender") @ [1.0, 2.0, 3.0, 1.0], [1.0, -3.0, 2.0, 1.0])


def test_blender_planar_depth_is_our_linear_depth(camera, points):
    q, linear = points
    np.testing.assert_array_equal(conventions.depth_from_ours(linear, camera, "blender"), linear)
    assert CONVENTIONS["blender"].layer_names["depth"] == "ViewLayer.Depth"
    assert CONVENTIONS["blender"].channel_names()["normal"] == ["ViewLayer.Normal.X", "ViewLayer.Normal.Y",
                                                                "ViewLayer.Normal.Z"]
    # Radial depth is the distance to the eye.
    np.testing.assert_allclose(conventions.depth_from_ours(linear, camera, "blender", kind="radial"),
                               np.linalg.norm(q, axis=-1), rtol=1e-13)


def test_unknown_names_are_one_line_errors():
    with pytest.raises(InputError) as info:
        conventions.check_convention("metal")
    message = str(info.value)
    assert "\n" not in message and message.startswith("convention 'metal': unknown convention")
    assert all(name in message for name in CONVENTIONS)
    with pytest.raises(InputError, match=r"^depth 'z': unknown depth kind \(choose device, linear, radial\)$"):
        conventions.check_depth_kind("z")
    with pytest.raises(InputError, match=r"^normals 'camera': unknown space \(choose view, world\)$"):
        conventions.check_normal_space("camera")


def test_an_inconsistent_convention_is_refused():
    unreal = CONVENTIONS["unreal"]
    with pytest.raises(ValueError, match="handedness"):
        type(unreal)(**{**unreal.__dict__, "handedness": "right"})
    with pytest.raises(ValueError, match="up axis"):
        type(unreal)(**{**unreal.__dict__, "up_axis": "+Y"})
