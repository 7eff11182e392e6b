"""``ssrtruth path`` on rendered frames (issue 16): a static path, a pan's analytic motion vectors, the
distance dependence on a dolly, the published files and the CLI's warnings."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from scene_files import BALL, FLOOR_MIRROR, write_scene
from ssrtruth.cli import main
from ssrtruth.exr import read_exr
from ssrtruth.ssr_params import SSRParams
from ssrtruth.temporal.job import run_path
from ssrtruth.vocabulary import VARIANT_NAMES
from tolerances import PATH

pytestmark = [pytest.mark.mitsuba, pytest.mark.slow]

SIZE = (96, 64)

LEVEL_SENSOR = """
  <sensor type="perspective" id="level">
    <float name="fov" value="45"/><string name="fov_axis" value="y"/>
    <float name="near_clip" value="0.05"/><float name="far_clip" value="100"/>
    <transform name="to_world"><lookat origin="0,1,4" target="0,1,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="96"/><integer name="height" value="64"/></film>
  </sensor>"""


def _level_scene(folder):
    """A level camera (no pitch or roll) over a mirror plane, a ball and a point light: a pan about +Y is a
    pure rotation about the view's own vertical axis."""
    path = folder / "level.xml"
    path.write_text(f'<scene version="3.0.0">{LEVEL_SENSOR}{FLOOR_MIRROR}{BALL}\n</scene>\n')
    return path


def test_static_path_gives_zero_flips_and_zero_temporal_error_and_publishes_every_file(tmp_path):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    left = out / ".path-staging.999999999.abc"  # what a killed path leaves (that pid cannot run)
    left.mkdir(parents=True)
    result = run_path(str(scene), frames=3, orbit=0.0, size=SIZE, cubemap_size=8, output=out, progress=False)
    assert not left.exists()
    later = [row for row in result.rows if row.frame > 1]
    assert len(later) == 4 and all(row.compared > 0 for row in later)
    for row in later:
        assert row.flips == 0 and row.class_flips == 0 and row.jumps == 0
        assert set(row.temporal_error) == set(VARIANT_NAMES)
        assert all(value == 0.0 for value in row.temporal_error.values())
        assert row.error_pixels > 0 and row.jump_pixels_compared > 0
    for method in ("screen", "view"):
        assert result.summary[method]["flip_rate"] == 0.0
        assert result.summary[method]["steady_flip_rate"] == 0.0
        assert result.summary[method]["hit_jump_rate"] == 0.0
    channels, header = read_exr(out / "frame-0002" / "gbuffer.exr")
    assert header["kind"] == "gbuffer" and header["motion_sign"] == "current minus previous"
    np.testing.assert_array_equal(channels["motion.X"], 0.0)
    np.testing.assert_array_equal(channels["motion.Y"], 0.0)
    np.testing.assert_array_equal(channels["disoccluded.A"], 0.0)
    # A frame's G-buffer loads as any other, its motion layers with it.
    from ssrtruth.exr import load_gbuffer

    frame, _ = load_gbuffer(out / "frame-0002" / "gbuffer.exr")
    assert frame.motion.shape == (*frame.depth.shape, 2) and not frame.disoccluded.any()
    for name in ("path.json", "metrics.csv", "metrics.png", "path.html", "cubemap.exr", "manifest.json"):
        assert (out / name).is_file(), name
    assert (out / "path.gif").is_file() or (out / "path.mp4").is_file()
    for frame in ("frame-0001", "frame-0002", "frame-0003"):
        for name in ("gbuffer.exr", "truth.exr", "ssr-screen.exr", "ssr-view.exr", "frame.json"):
            assert (out / frame / name).is_file(), (frame, name)
    lines = (out / "metrics.csv").read_text().splitlines()
    assert len(lines) == 1 + 3 * 2  # a header, then a row per frame and method
    document = json.loads((out / "path.json").read_text())
    assert document["path"]["frames"] == 3 and document["summary"]["screen"]["flip_rate"] == 0.0
    assert "Outcome flip rate" in (out / "path.html").read_text()
    assert not list(out.glob(".path-staging.*"))
    # A shorter path replaces the frames and removes the earlier path's extra one.
    run_path(str(scene), frames=2, orbit=0.0, size=SIZE, cubemap_size=8, output=out, progress=False, video=False)
    assert (out / "frame-0002").is_dir() and not (out / "frame-0003").exists()
    assert not (out / "path.gif").exists() and not (out / "path.mp4").exists()  # stale: not this path's


def test_pure_pan_over_a_mirror_plane_gives_the_analytic_motion_vectors(tmp_path):
    out = tmp_path / "out"
    step = 3.0  # degrees a frame, to the left (counter-clockwise about +Y)
    run_path(str(_level_scene(tmp_path)), frames=3, pan=2 * step, size=SIZE, methods=("screen",), cubemap_size=8,
             output=out, progress=False, video=False)
    channels, _ = read_exr(out / "frame-0002" / "gbuffer.exr")
    motion = np.stack([channels["motion.X"], channels["motion.Y"]], axis=-1).astype(np.float64)
    # Closed form: the previous frame's view direction of a pixel is its own turned by the pan step about the
    # view's vertical axis, whatever the depth: its azimuth tangent a becomes (a cos d - sin d) / (a sin d + cos d).
    width, height = SIZE
    tan_half, aspect, d = math.tan(math.radians(45.0 / 2)), width / height, math.radians(step)
    x, y = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    a = (2 * x / width - 1) * tan_half * aspect
    b = (1 - 2 * y / height) * tan_half
    w = a * math.sin(d) + math.cos(d)
    previous_x = ((a * math.cos(d) - math.sin(d)) / w / (tan_half * aspect) + 1) * width / 2
    previous_y = (1 - b / w / tan_half) * height / 2
    expected = np.stack([x - previous_x, y - previous_y], axis=-1)
    gbuffer, _ = read_exr(out / "frame-0002" / "gbuffer.exr")
    assert gbuffer["reflective.A"].sum() > 0.2 * width * height  # the mirror plane fills the lower part
    assert np.abs(expected[..., 0]).min() > 2.0  # every pixel moves: 4.0 .. 5.8 px a frame
    error = np.abs(motion - expected)
    assert error.max() <= PATH.analytic_motion_pixels, error.max()


def test_distance_dependence_is_monotone_for_screen_with_a_fixed_pixel_budget(tmp_path):
    result = run_path(str(write_scene(tmp_path)), frames=4, dolly=-3.0, size=SIZE, methods=("screen",),
                      params=SSRParams(max_steps=PATH.dolly_max_steps), cubemap_size=8, output=tmp_path / "out",
                      progress=False, video=False, write_frames=False)
    dependence = result.summary["screen"]["distance_dependence"]
    distances = [d for d, _ in dependence["points"]]
    np.testing.assert_allclose(np.diff(distances), 1.0, atol=1e-9)  # 3 m backwards in 4 frames
    assert dependence["monotone"] == "increasing", dependence["points"]
    assert dependence["spearman"] == pytest.approx(1.0)
    assert (tmp_path / "out" / "distance.png").is_file()


def test_orbit_about_a_point_inside_geometry_warns_and_still_runs(tmp_path, capsys):
    out = tmp_path / "out"
    status = main(["path", str(write_scene(tmp_path)), "--frames", "2", "--orbit", "4", "--about", "0,1,0",
                   "--size", "48x32", "--cubemap-size", "8", "--method", "screen", "--no-video", "-o", str(out)])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    warnings = [line for line in captured.err.splitlines() if "inside geometry" in line]
    assert len(warnings) == 1 and "orbit centre 0, 1, 0" in warnings[0]
    assert captured.out.strip().endswith("path.html")


def test_a_failure_in_a_later_frame_leaves_the_directory_as_it_was(tmp_path, monkeypatch):
    from ssrtruth.temporal import files

    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    run_path(str(scene), frames=2, orbit=0.0, size=SIZE, methods=("screen",), cubemap_size=8, output=out,
             progress=False, video=False)
    before = {p.relative_to(out): p.stat().st_mtime_ns for p in out.rglob("*")}
    written = []
    original = files.write_frame

    def failing(folder, *args, **kwargs):
        if written:
            raise OSError(28, "No space left on device")
        written.append(folder)
        return original(folder, *args, **kwargs)

    monkeypatch.setattr(files, "write_frame", failing)
    with pytest.raises(OSError):
        run_path(str(scene), frames=3, orbit=2.0, size=SIZE, methods=("screen",), cubemap_size=8, output=out,
                 progress=False, video=False)
    after = {p.relative_to(out): p.stat().st_mtime_ns for p in out.rglob("*")}
    assert after == before  # the same files, untouched; no staging folder left


def test_each_frame_has_its_own_far_plane_and_the_ssr_distances_stay_frame_ones(tmp_path):
    # Backwards 3 m: the last frame's eye is farther from the floor's far corners than the first's, so
    # frame 1's far plane (clipped to the scene from its own eye) would cut them off.
    import imageio.v2 as imageio

    from ssrtruth.camera import farthest_corner_distance
    from ssrtruth.gt import load_scene

    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    result = run_path(str(scene), frames=2, dolly=-3.0, size=SIZE, methods=("screen",), cubemap_size=8,
                      output=out, progress=False)
    bbox = load_scene(str(scene)).mitsuba.bbox()
    lo, hi = np.array(bbox.min, dtype=np.float64), np.array(bbox.max, dtype=np.float64)
    # The renderer's own clip (gt/render.py camera_for): the farthest bounding-box corner, 0.1 % more.
    expected = [farthest_corner_distance(eye, bounds_min=lo, bounds_max=hi) * 1.001 for eye in result.path.eyes]
    far = [json.loads((out / f"frame-000{k}" / "frame.json").read_text())["camera"]["far"] for k in (1, 2)]
    # The frames' eyes pass through Mitsuba's float32 sensor transform: measured 1.7e-8 relative.
    assert far == pytest.approx(expected, rel=1e-6)
    assert far[1] > far[0] + 2.0
    settings = json.loads((out / "path.json").read_text())["settings"]
    # SSRParams' far-plane defaults, resolved once from frame 1 (ssr_params.py: far and far / 256).
    assert settings["params"]["max_distance"] == pytest.approx(far[0], rel=1e-12)
    assert settings["params"]["view_step"] == pytest.approx(far[0] / 256, rel=1e-12)
    video = next(out.glob("path.*[fg4]"))  # path.mp4 or path.gif, streamed frame by frame
    assert len(imageio.mimread(video, memtest=False)) == 2


def test_a_failed_publish_keeps_the_earlier_paths_frames_and_files(tmp_path):
    from ssrtruth.exceptions import InputError

    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    run_path(str(scene), frames=2, orbit=0.0, size=SIZE, methods=("screen",), cubemap_size=8, output=out,
             progress=False, video=False)
    (out / "path.html").unlink()
    (out / "path.html").mkdir()  # the next publish cannot put its page there
    before = {p.relative_to(out): p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    with pytest.raises(InputError, match="exists and is not a file"):
        # One frame: a publish that went through would replace frame-0001 and remove frame-0002.
        run_path(str(scene), frames=1, orbit=2.0, size=SIZE, methods=("screen",), cubemap_size=8, output=out,
                 progress=False, video=False)
    after = {p.relative_to(out): p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    assert after == before
    assert not list(out.glob(".path-staging.*"))


def test_a_folder_in_the_frames_way_is_refused_before_any_rendering(tmp_path, monkeypatch):
    import ssrtruth.gt
    from ssrtruth.exceptions import InputError

    def no_rendering(*args, **kwargs):
        raise AssertionError("rendered before refusing")

    monkeypatch.setattr(ssrtruth.gt, "render_cubemap", no_rendering)
    out = tmp_path / "out"
    (out / "frame-0002").mkdir(parents=True)  # a user's folder: no frame.json
    with pytest.raises(InputError, match="frame-0002: exists and is not a frame of an earlier path"):
        run_path(str(write_scene(tmp_path)), frames=2, orbit=2.0, size=SIZE, methods=("screen",), cubemap_size=8,
                 output=out, progress=False, video=False)
    assert sorted(p.name for p in out.iterdir()) == ["frame-0002"]


def test_a_failed_run_removes_the_output_folder_it_created(tmp_path, monkeypatch):
    import ssrtruth.gt

    def failing(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ssrtruth.gt, "render_cubemap", failing)
    out = tmp_path / "new" / "out"
    with pytest.raises(OSError):
        run_path(str(write_scene(tmp_path)), frames=2, orbit=2.0, size=SIZE, methods=("screen",), cubemap_size=8,
                 output=out, progress=False, video=False)
    assert not out.exists()


def test_without_frames_path_json_lists_none_and_glossy_samples_are_passed_on(tmp_path):
    from ssrtruth.exceptions import InputError

    out = tmp_path / "out"
    scene = str(write_scene(tmp_path))
    with pytest.raises(InputError, match="glossy"):  # checked before the scene loads
        run_path(scene, frames=2, orbit=2.0, size=SIZE, cubemap_size=8, output=out, progress=False,
                 glossy_samples=0)
    assert not out.exists()
    run_path(scene, frames=2, orbit=2.0, size=SIZE, methods=("screen",), cubemap_size=8, output=out,
             progress=False, video=False, write_frames=False, glossy_samples=8)
    document = json.loads((out / "path.json").read_text())
    assert document["frames"] == [] and document["settings"]["glossy_samples"] == 8
    assert not list(out.glob("frame-*"))


def _glb_with_animated_camera(path):
    """A trimesh-made .glb (a 1 m box on a floor slab) with an animated camera added: from (0, 0.5, 5) to
    (1, 0.5, 5), looking down -Z at the box."""
    import struct

    import trimesh

    from test_path import _gltf_document

    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.box(extents=(1, 1, 1), transform=trimesh.transformations.translation_matrix(
        (0, 0.5, 0))), node_name="box")
    scene.add_geometry(trimesh.creation.box(extents=(20, 0.1, 20), transform=trimesh.transformations.translation_matrix(
        (0, -0.05, 0))), node_name="floor")
    data = scene.export(file_type="glb")
    length, _ = struct.unpack_from("<I4s", data, 12)
    document = json.loads(data[20:20 + length])
    offset = 20 + length
    binary_length, _ = struct.unpack_from("<I4s", data, offset)
    binary = data[offset + 8: offset + 8 + binary_length]
    extra, blob = _gltf_document([(0, 0, 0, 1), (0, 0, 0, 1)], [(0, 0.5, 5), (1, 0.5, 5)])
    base_view, base_accessor, base_node = (len(document.get(k, [])) for k in ("bufferViews", "accessors", "nodes"))
    for view in extra["bufferViews"]:
        document.setdefault("bufferViews", []).append(dict(view, byteOffset=view["byteOffset"] + len(binary)))
    for accessor in extra["accessors"]:
        document.setdefault("accessors", []).append(dict(accessor, bufferView=accessor["bufferView"] + base_view))
    camera_node = {"name": "cam", "camera": 0}
    document["nodes"].append(camera_node)
    document["scenes"][document.get("scene", 0)]["nodes"].append(base_node)
    document["cameras"] = extra["cameras"]
    channels = [dict(c, target={"node": base_node, "path": c["target"]["path"]}) for c in
                extra["animations"][0]["channels"]]
    samplers = [{"input": s["input"] + base_accessor, "output": s["output"] + base_accessor}
                for s in extra["animations"][0]["samplers"]]
    document["animations"] = [{"channels": channels, "samplers": samplers}]
    binary = binary + blob
    binary += b"\0" * (-len(binary) % 4)
    document["buffers"][0]["byteLength"] = len(binary)
    text = json.dumps(document).encode()
    text += b" " * (-len(text) % 4)
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 28 + len(text) + len(binary))
                     + struct.pack("<I4s", len(text), b"JSON") + text + struct.pack("<I4s", len(binary), b"BIN\0")
                     + binary)
    return path


def test_a_glb_scenes_own_camera_animation_drives_the_path(tmp_path):
    glb = _glb_with_animated_camera(tmp_path / "animated.glb")
    out = tmp_path / "out"
    result = run_path(str(glb), frames=2, keys=str(glb), size=(48, 32), methods=("screen",), cubemap_size=8,
                      mirror_floor=True, output=out, progress=False, video=False)
    np.testing.assert_allclose(result.path.eyes, [[0, 0.5, 5], [1, 0.5, 5]], atol=1e-6)
    channels, _ = read_exr(out / "frame-0001" / "gbuffer.exr")
    # The first frame looks straight at the box's front face, 4.5 m ahead in the file's own coordinates.
    assert channels["linear_depth.Z"][16, 24] == pytest.approx(4.5, rel=1e-4)
    assert channels["reflective.A"][-1].all()  # the mirrored floor fills the bottom row
