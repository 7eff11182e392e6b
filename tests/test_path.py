"""Camera paths, motion vectors and temporal metrics on synthetic buffers (numpy only; issue 16).

The renders and the ``ssrtruth path`` command are in test_path_render.py.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from plane_gbuffer import plane_gbuffer
from ssrtruth.buffers import GBuffer, Truth
from ssrtruth.camera import Camera, camera_to_world_matrix
from ssrtruth.classes import Outcome
from ssrtruth.exceptions import InputError
from ssrtruth.temporal.camera_path import (Keyframe, catmull_rom, dolly_path, keyframe_path, load_keyframes,
                                           orbit_path, pan_path)
from ssrtruth.temporal.metrics import FrameState, MethodFrame, distance_dependence, frame_metrics, path_summary
from ssrtruth.temporal.motion import motion_vectors, reproject_pixels, sample_bilinear
from tolerances import PATH


def _camera(eye, target, *, size=(96, 64), fov=50.0) -> Camera:
    return Camera(size[0], size[1], fov, 0.05, 50.0, camera_to_world_matrix(eye=eye, up=(0, 1, 0), target=target))


def _frame(gbuffer: GBuffer, seed: int) -> FrameState:
    """A frame with random truth and SSR results (the metrics do not care where they came from)."""
    rng = np.random.default_rng(seed)
    h, w = gbuffer.valid.shape
    hit = gbuffer.reflective & (rng.random((h, w)) < 0.7)
    hit_position = np.where(hit[..., None], gbuffer.position * 1.5, 0).astype(np.float32)
    composite = rng.random((h, w, 3)).astype(np.float32)
    truth = Truth(reflection=composite, hit=hit, hit_position=hit_position, hit_normal=gbuffer.normal,
                  hit_geometric_normal=gbuffer.normal, hit_distance=np.ones((h, w), np.float32),
                  hit_shape=np.zeros((h, w), np.int32), fresnel=composite * 0, composite=composite)
    category = np.where(gbuffer.reflective, rng.integers(1, 6, (h, w)), 0).astype(np.uint8)
    state = FrameState.of(gbuffer, truth, category)
    outcome = np.where(gbuffer.reflective, rng.choice([int(o) for o in Outcome], (h, w)), 0).astype(np.uint8)
    ssr_hit = hit & (rng.random((h, w)) < 0.8)
    state.methods["screen"] = MethodFrame(
        outcome=outcome, code=(category * 10 + outcome).astype(np.uint8), hit=ssr_hit,
        hit_world=gbuffer.camera.view_to_world(np.where(ssr_hit[..., None], hit_position, 0)),
        composites={"ssr": rng.random((h, w, 3)).astype(np.float32), "pccm": composite + 0.1})
    return state


# ------------------------------------------------------------------ paths
def test_catmull_rom_passes_through_the_keys_and_two_keys_are_a_line():
    points = np.array([[0.0, 0, 0], [1, 2, 0], [3, 2, 1], [4, 0, 5]])
    times = np.array([0.0, 1.0, 2.5, 3.0])
    np.testing.assert_allclose(catmull_rom(points, times, times), points, atol=1e-12)
    line = catmull_rom(points[:2], times[:2], np.linspace(0, 1, 5))
    # Mirrored end points: a straight line at constant speed.
    np.testing.assert_allclose(line, np.linspace(0, 1, 5)[:, None] * points[1], atol=1e-12)


def test_catmull_rom_speed_is_continuous_across_unevenly_spaced_keys():
    # Keys 0.3 s then 1.7 s then 0.5 s apart: the speed just before and just after each middle key agree.
    points = np.array([[0.0, 0, 0], [1, 2, 0], [3, 2, 1], [4, 0, 5], [6, 1, 5]])
    times = np.array([0.0, 0.3, 2.0, 2.5, 4.0])
    step = PATH.key_speed_step
    for key in times[1:-1]:
        before, at, after = catmull_rom(points, times, np.array([key - step, key, key + step]))
        speed_before = np.linalg.norm(at - before) / step
        speed_after = np.linalg.norm(after - at) / step
        assert abs(speed_after - speed_before) <= PATH.key_speed_relative * speed_before, (key, speed_before,
                                                                                        speed_after)


def test_catmull_rom_handles_a_repeated_key_position():
    points = np.array([[0.0, 0, 0], [0.0, 0, 0], [1, 0, 0]])
    out = catmull_rom(points, np.array([0.0, 1, 2]), np.linspace(0, 2, 9))
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[:5], 0.0)  # standing still over the first segment


def test_keyframe_path_orientation_changes_smoothly_without_flips():
    # A half circle around the origin, looking at it: no two frames may differ by more than the step's angle.
    keys = [Keyframe(float(i), (5 * math.sin(a), 1.0, 5 * math.cos(a)), (0.0, 0.5, 0.0))
            for i, a in enumerate(np.linspace(0, math.pi, 5))]
    path = keyframe_path(keys, frames=41, fov_y=50.0)
    rotations = path.camera_to_world[:, :3, :3]
    steps = [math.degrees(math.acos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1)))
             for a, b in zip(rotations[:-1], rotations[1:])]
    assert max(steps) < 2 * 180 / 40  # 4.5 degrees a frame on average; a flip would be ~180
    assert np.all(rotations[:, 1, 1] > 0)  # the camera's up stays up: no roll over
    np.testing.assert_allclose(path.eyes[0], keys[0].position, atol=1e-12)
    np.testing.assert_allclose(path.eyes[-1], keys[-1].position, atol=1e-12)


def test_generated_paths_start_at_the_view_and_move_as_asked():
    camera = _camera((0.0, 1.5, 6.0), (0.0, 0.5, 0.0))
    pivot = np.array([0.0, 0.5, 0.0])
    orbit = orbit_path(camera, degrees=90.0, frames=3, pivot=pivot)
    np.testing.assert_array_equal(orbit.camera_to_world[0], camera.camera_to_world)
    radius = np.linalg.norm((orbit.eyes - pivot)[:, [0, 2]], axis=1)
    np.testing.assert_allclose(radius, radius[0], rtol=1e-12)
    np.testing.assert_allclose(orbit.eyes[-1], [6.0, 1.5, 0.0], atol=1e-12)  # +90 degrees about +Y
    pan = pan_path(camera, degrees=30.0, frames=4)
    np.testing.assert_array_equal(pan.eyes, np.repeat(camera.eye[None], 4, axis=0))
    dolly = dolly_path(camera, metres=-2.0, frames=3, pivot=pivot)
    np.testing.assert_allclose(dolly.distances() - dolly.distances()[0], [0.0, 1.0, 2.0], atol=1e-12)
    static = orbit_path(camera, degrees=0.0, frames=3, pivot=pivot)
    assert all(np.array_equal(m, camera.camera_to_world) for m in static.camera_to_world)


@pytest.mark.parametrize("keys, problem", [
    ([{"time": 0, "position": [0, 1, 5], "target": [0, 0, 0]}], "1 key(s): a path needs at least 2"),
    ([{"time": 0, "position": [0, 1, 5], "target": [0, 0, 0]}, {"time": 1, "position": [float("nan"), 1, 5],
                                                                 "target": [0, 0, 0]}], "not finite"),
    ([{"time": 0, "position": [0, 1, 5], "target": [0, 1, 5]}, {"time": 1, "position": [1, 1, 5],
                                                                 "target": [0, 0, 0]}], "target equals position"),
    ([{"time": 1, "position": [0, 1, 5], "target": [0, 0, 0]}, {"time": 1, "position": [1, 1, 5],
                                                                 "target": [0, 0, 0]}], "times must increase"),
    ([{"time": 0, "position": [0, 1, 5], "target": [0, 0, 0]}, {"time": 1, "position": [1, 1, 5]}], "missing target"),
])
def test_bad_keyframe_files_are_one_line_naming_the_file(tmp_path, keys, problem):
    path = tmp_path / "keys.json"
    path.write_text(json.dumps({"keys": keys}))
    with pytest.raises(InputError) as caught:
        load_keyframes(path)
    message = str(caught.value)
    assert problem in message and str(path) in message and "\n" not in message
    assert caught.value.parameter == "keys"


def test_a_view_along_up_is_refused():
    keys = [Keyframe(0.0, (0.0, 5.0, 0.0), (0.0, 0.0, 0.0)), Keyframe(1.0, (1.0, 5.0, 0.0), (1.0, 0.0, 0.0))]
    with pytest.raises(InputError, match="parallel to up"):
        keyframe_path(keys, frames=3, fov_y=50.0)


# ---------------------------------------------------------------- motion
def test_static_frames_have_zero_motion_and_zero_temporal_metrics_exactly():
    gbuffer = plane_gbuffer(_camera((0.0, 1.5, 6.0), (0.0, 0.0, 0.0)))
    motion = motion_vectors(gbuffer, gbuffer)
    np.testing.assert_array_equal(motion.vector, 0.0)
    assert not motion.disoccluded[gbuffer.valid].any()
    state = _frame(gbuffer, seed=1)
    metrics = frame_metrics(state, state, motion, frame=2, time=1.0, distance=None)["screen"]
    assert metrics.compared == int(gbuffer.reflective.sum()) > 0
    assert metrics.flips == 0 and metrics.flip_rate == 0.0 and metrics.class_flip_rate == 0.0
    assert metrics.steady == metrics.compared and metrics.steady_flip_rate == 0.0
    assert metrics.temporal_error == {"ssr": 0.0, "pccm": 0.0}
    assert metrics.jumps == 0 and metrics.mean_ssr_jump == 0.0 and metrics.mean_truth_jump == 0.0


def test_reprojection_round_trips_through_the_previous_frames_depth():
    # Frame t-1 and t look at the same plane from two poses; a pixel of t reprojected into t-1 and back
    # through t-1's own (bilinearly sampled) window depth lands on its centre again. On a plane window depth
    # is affine in screen space, so bilinear sampling is exact away from the plane's edges.
    before = plane_gbuffer(_camera((0.0, 1.5, 6.0), (0.0, 0.0, 0.0)))
    after = plane_gbuffer(_camera((0.4, 1.6, 5.8), (0.2, 0.0, 0.1)))
    motion = motion_vectors(after, before)
    points = reproject_pixels(motion)
    depth, complete = sample_bilinear(before.depth, points, mask=before.valid)
    usable = after.valid & ~motion.disoccluded & complete
    assert usable.sum() > 0.3 * after.valid.sum()
    view = before.camera.pixel_to_view(points[..., 0], points[..., 1], depth)
    world = before.camera.view_to_world(view)
    back = after.camera.view_to_pixel(after.camera.world_to_view(world))[..., :2]
    centres = np.stack(after.camera.pixel_centres(), axis=-1)
    error = np.abs(back - centres)[usable]
    assert error.max() <= PATH.round_trip_pixels, error.max()


def test_moving_off_the_plane_edge_is_disoccluded():
    # Panning right reveals pixels at the right edge that were off screen in the previous frame.
    base = _camera((0.0, 1.5, 6.0), (0.0, 0.0, 0.0))
    path = pan_path(base, degrees=-10.0, frames=2)
    before = plane_gbuffer(path.camera(0, base))
    after = plane_gbuffer(path.camera(1, base))
    motion = motion_vectors(after, before)
    assert motion.disoccluded[:, -3:][after.valid[:, -3:]].all()
    # Away from the borders (the pitched camera's pan moves the bottom row a little down, off screen) nothing is.
    inner = (slice(2, -2), slice(0, after.camera.width // 2))
    assert not motion.disoccluded[inner][after.valid[inner]].any()


def test_a_plane_seen_edge_on_in_the_previous_frame_is_checked_at_the_points_own_depth():
    # Both cameras look level down -Z (odd sizes: the middle row's centre ray is exactly level). The previous
    # eye lies in the floor's plane (y = 0), so every floor point projects onto its middle row, whose rays
    # run parallel to the floor: the tangent plane's depth there is +inf. The previous frame saw a wall at
    # z = 5 (1 m from its eye), nearer than any floor point the current view sees (3.2 m and more): each
    # of them is hidden, so disoccluded, not matched against an infinite depth (|1 - inf| <= 0.02 * inf).
    size = (95, 63)
    after = plane_gbuffer(_camera((0.0, 1.5, 6.0), (0.0, 1.5, 0.0), size=size))
    before = plane_gbuffer(_camera((0.0, 0.0, 6.0), (0.0, 0.0, 0.0), size=size), height=5.0, normal=(0, 0, 1))
    assert before.valid.all() and after.valid.sum() > 1000
    motion = motion_vectors(after, before)
    world = after.camera.view_to_world(after.position.astype(np.float64))
    assert np.all(6.0 - world[..., 2][after.valid] > 3.0)  # depth in the previous view, behind the wall
    assert motion.disoccluded[after.valid].all()


def test_path_summary_weighs_frames_by_pixels_and_reads_distance_dependence():
    gbuffer = plane_gbuffer(_camera((0.0, 1.5, 6.0), (0.0, 0.0, 0.0)))
    first, second = _frame(gbuffer, seed=1), _frame(gbuffer, seed=2)
    motion = motion_vectors(gbuffer, gbuffer)
    rows = list(frame_metrics(second, first, motion, frame=2, time=1.0, distance=2.0).values())
    summary = path_summary(rows, distances_matter=False)["screen"]
    assert summary["flip_rate"] == rows[0].flips / rows[0].compared
    assert rows[0].steady + rows[0].category_changes == rows[0].compared
    assert summary["steady_flip_rate"] == rows[0].steady_flips / rows[0].steady
    # Random outcomes of 7 kinds, independent per frame: about 6/7 of the pixels flip.
    assert abs(summary["flip_rate"] - 6 / 7) < 0.05
    rising = distance_dependence([3.0, 1.0, 2.0], [0.3, 0.1, 0.2])
    assert rising["monotone"] == "increasing" and rising["spearman"] == pytest.approx(1.0)
    assert distance_dependence([1.0, 2.0, 3.0], [0.3, 0.1, 0.2])["monotone"] == "no"


def test_distance_dependence_ranks_ties_at_their_average_and_sorts_by_distance_alone():
    # Shares 0.5, 0.5, 0.6, 0.7 at distances 1 .. 4: share ranks 1.5, 1.5, 3, 4 against 1, 2, 3, 4; their
    # Pearson correlation is 4.5 / sqrt(5 * 4.5) = 3 / sqrt(10) (by hand), not 1 as with ranks by position.
    tied = distance_dependence([1.0, 2.0, 3.0, 4.0], [0.5, 0.5, 0.6, 0.7])
    assert tied["spearman"] == pytest.approx(3 / math.sqrt(10), abs=1e-12)
    # Frames at one distance keep their order along the path (not re-sorted by share).
    assert distance_dependence([1.0, 1.0, 2.0], [0.9, 0.1, 0.5])["points"] == [(1.0, 0.9), (1.0, 0.1), (2.0, 0.5)]


# --------------------------------------------------------------- bad input
@pytest.mark.parametrize("arguments, keys, expected", [
    (["--frames", "0", "--orbit", "10"], None, "--frames 0: must be an integer between 1 and"),
    (["--frames", "3"], [{"time": 0, "position": [0, 1, 5], "target": [0, 0, 0]}], "a path needs at least 2"),
    (["--frames", "3"], [{"time": 0, "position": [0, 1, 5], "target": [0, 0, 0]},
                         {"time": 1, "position": [0, "NaN", 5], "target": [0, 0, 0]}], "not finite"),
    (["--frames", "3"], [{"time": 0, "position": [0, 1, 5], "target": [0, 1, 5]},
                         {"time": 1, "position": [1, 1, 5], "target": [0, 0, 0]}], "target equals position"),
    (["--frames", "3"], [{"time": 2, "position": [0, 1, 5], "target": [0, 0, 0]},
                         {"time": 1, "position": [1, 1, 5], "target": [0, 0, 0]}], "times must increase"),
    (["--frames", "3", "--orbit", "10", "--dolly", "1"], None, "not allowed with argument"),
    (["--frames", "3", "--pan", "10", "--about", "0,1,0"], None, "--about: applies to orbit paths only"),
])
def test_cli_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, arguments, keys, expected):
    from ssrtruth.cli import main

    out = tmp_path / "out"
    if keys is not None:
        text = json.dumps({"keys": keys}).replace('"NaN"', "NaN")  # JSON's NaN literal, as json.dump writes it
        (tmp_path / "keys.json").write_text(text)
        arguments = arguments + ["--keys", str(tmp_path / "keys.json")]
    status = main(["path", "mirror-sphere", *arguments, "-o", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert len(err) == 1 and err[0].startswith("ssrtruth: error: ") and expected in err[0], err
    assert not out.exists()


# ------------------------------------------------------ glTF camera animation
def _gltf_document(rotations, translations, times=(0.0, 2.0)):
    """A camera node under a parent lifted 0.5 along +Y, animated in translation and rotation (LINEAR)."""
    import struct

    blob = struct.pack(f"<{len(times)}f", *times)
    blob += b"".join(struct.pack("<3f", *t) for t in translations)
    blob += b"".join(struct.pack("<4f", *q) for q in rotations)
    n = len(times)
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": 4 * n},
             {"buffer": 0, "byteOffset": 4 * n, "byteLength": 12 * n},
             {"buffer": 0, "byteOffset": 16 * n, "byteLength": 16 * n}]
    accessors = [{"bufferView": 0, "componentType": 5126, "count": n, "type": "SCALAR"},
                 {"bufferView": 1, "componentType": 5126, "count": n, "type": "VEC3"},
                 {"bufferView": 2, "componentType": 5126, "count": n, "type": "VEC4"}]
    document = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
                "nodes": [{"name": "rig", "translation": [0, 0.5, 0], "children": [1]},
                          {"name": "cam", "camera": 0}],
                "cameras": [{"type": "perspective", "perspective": {"yfov": math.radians(40), "znear": 0.1}}],
                "buffers": [{"byteLength": len(blob)}], "bufferViews": views, "accessors": accessors,
                "animations": [{"samplers": [{"input": 0, "output": 1}, {"input": 0, "output": 2}],
                                "channels": [{"sampler": 0, "target": {"node": 1, "path": "translation"}},
                                             {"sampler": 1, "target": {"node": 1, "path": "rotation"}}]}]}
    return document, blob


@pytest.mark.parametrize("binary", [False, True])
def test_gltf_camera_animation_is_read_with_its_hierarchy_and_the_short_arc(tmp_path, binary):
    import base64
    import struct

    from ssrtruth.temporal.gltf_camera import gltf_camera_path

    half = math.sqrt(0.5)
    # The second key's quaternion is the 90-degree turn about +Y with its sign flipped: the same rotation,
    # which the short arc must reach in 90 degrees, not 270.
    document, blob = _gltf_document([(0, 0, 0, 1), (0, -half, 0, -half)], [(0, 1, 5), (5, 1, 0)])
    if binary:
        text = json.dumps(document).encode()
        text += b" " * (-len(text) % 4)
        blob += b"\0" * (-len(blob) % 4)
        data = struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(text) + 8 + len(blob))
        data += struct.pack("<I4s", len(text), b"JSON") + text + struct.pack("<I4s", len(blob), b"BIN\0") + blob
        path = tmp_path / "camera.glb"
        path.write_bytes(data)
    else:
        document["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
        path = tmp_path / "camera.gltf"
        path.write_text(json.dumps(document))
    camera_path = gltf_camera_path(path, frames=3)
    np.testing.assert_allclose(camera_path.times, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(camera_path.fov_y, 40.0)
    np.testing.assert_allclose(camera_path.eyes, [[0, 1.5, 5], [2.5, 1.5, 2.5], [5, 1.5, 0]], atol=1e-6)
    forward = -camera_path.camera_to_world[:, :3, 2]
    # -Z turned about +Y by 0, 45 and 90 degrees: towards -X.
    s = math.sqrt(0.5)
    np.testing.assert_allclose(forward, [[0, 0, -1], [-s, 0, -s], [-1, 0, 0]], atol=1e-6)


def test_a_gltf_file_without_an_animated_camera_is_one_line(tmp_path):
    from ssrtruth.temporal.gltf_camera import gltf_camera_path

    document, _ = _gltf_document([(0, 0, 0, 1), (0, 0, 0, 1)], [(0, 1, 5), (0, 1, 5)])
    del document["animations"]
    path = tmp_path / "still.gltf"
    path.write_text(json.dumps(document))
    with pytest.raises(InputError, match="has no animation that moves its perspective camera"):
        gltf_camera_path(path, frames=3)


def _bad_glb(document_bytes: bytes) -> bytes:
    import struct

    document_bytes += b" " * (-len(document_bytes) % 4)
    return (struct.pack("<4sII", b"glTF", 2, 20 + len(document_bytes))
            + struct.pack("<I4s", len(document_bytes), b"JSON") + document_bytes)


def _bad_gltf(name):
    """A .gltf/.glb file that is wrong in one way, for the test below."""
    document, blob = _gltf_document([(0, 0, 0, 1), (0, 0, 0, 1)], [(0, 1, 5), (1, 1, 5)])
    import base64

    document["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    if name == "glb JSON":
        return ".glb", _bad_glb(b'{"asset": {"version": "2.0"')
    if name == "not an object":
        return ".gltf", b'[{"asset": {"version": "2.0"}}]'
    if name == "bad base64":
        document["buffers"][0]["uri"] = "data:application/octet-stream;base64,@@not base64@@"
    elif name == "data URI without data":
        document["buffers"][0]["uri"] = "data:application/octet-stream;base64"
    elif name == "no yfov":
        document["cameras"] = [{"type": "perspective", "perspective": {"znear": 0.1}}]
    elif name == "no perspective":
        document["cameras"] = [{"type": "perspective"}]
    elif name == "camera index":
        document["nodes"][1]["camera"] = "0"
    return ".gltf", json.dumps(document).encode()


@pytest.mark.parametrize("name, expected", [
    ("glb JSON", "JSON chunk is not valid JSON"),
    ("not an object", "the glTF JSON is a list, not an object"),
    ("bad base64", "buffer 0: its data URI is not valid base64"),
    ("data URI without data", "buffer 0: a data URI without its ',' and data"),
    ("no yfov", "camera 0: a perspective camera without a numeric perspective.yfov"),
    ("no perspective", "camera 0: a perspective camera without a numeric perspective.yfov"),
    ("camera index", "node 1: camera '0' is not the index of one of its 1 camera(s)"),
])
def test_bad_gltf_files_are_one_line_naming_the_file(tmp_path, name, expected):
    from ssrtruth.temporal.gltf_camera import gltf_camera_path

    suffix, data = _bad_gltf(name)
    path = tmp_path / f"camera{suffix}"
    path.write_bytes(data)
    with pytest.raises(InputError) as raised:
        gltf_camera_path(path, frames=3)
    message = str(raised.value)
    assert "\n" not in message and str(path) in message and expected in message, message


def _without_ffmpeg(monkeypatch) -> None:
    """Make ``import imageio_ffmpeg`` fail, as where the video extra is not installed."""
    import builtins

    real_import = builtins.__import__

    def no_ffmpeg(name, *args, **kwargs):
        if name == "imageio_ffmpeg":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ffmpeg)


def test_the_gif_is_streamed_to_disk_frame_by_frame(tmp_path, monkeypatch):
    # Without imageio-ffmpeg: each frame reaches the file as it is added (nothing kept for the end).
    from ssrtruth.temporal.files import VideoWriter

    _without_ffmpeg(monkeypatch)
    writer = VideoWriter(tmp_path)
    rng = np.random.default_rng(3)
    sizes = []
    for _ in range(3):
        writer.append(rng.integers(0, 256, (24, 32, 3), dtype=np.uint8))
        sizes.append(writer.path.stat().st_size)
    assert sizes[0] > 0 and sizes[1] > sizes[0] and sizes[2] > sizes[1]
    with pytest.raises(ValueError, match="differs from the first frame's"):
        writer.append(np.zeros((25, 32, 3), np.uint8))
    assert writer.close() == tmp_path / "path.gif"


@pytest.mark.parametrize("encoder", ["gif", "mp4"])
def test_the_video_is_written_frame_for_frame(tmp_path, monkeypatch, encoder):
    from ssrtruth.atomic import OutputSet
    from ssrtruth.temporal.files import encode_video

    if encoder == "mp4":
        pytest.importorskip("imageio_ffmpeg")
    else:  # as where imageio-ffmpeg is not installed
        _without_ffmpeg(monkeypatch)
    # Odd sides: the MP4 is padded to even ones, not resized.
    frames = [np.full((33, 47, 3), 40 * k, np.uint8) for k in range(4)]
    with OutputSet(tmp_path, command="path") as out:
        name = encode_video(frames, out)
    assert name.name == f"path.{encoder}" and name.is_file()
    import imageio.v2 as imageio

    if encoder == "gif":
        read = np.stack([np.asarray(f)[..., :3] for f in imageio.mimread(name)])
        assert read.shape == (4, 33, 47, 3)
    else:
        with imageio.get_reader(name, format="FFMPEG") as reader:
            read = np.stack([np.asarray(f) for f in reader])
        assert read.shape == (4, 34, 48, 3)  # padded by a row and a column
        read = read[:, :33, :47]
    # Grey levels survive the encoding: GIF's palette exactly; H.264 (yuv420p, limited range) moved the means
    # by at most 1.2 levels (measured: 0, 39.0, 80.1, 118.8), single pixels by up to 5.
    np.testing.assert_allclose(read.reshape(4, -1).mean(axis=1), [0, 40, 80, 120], atol=3)
