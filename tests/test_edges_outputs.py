"""Edge cases of the outputs (issue 12, items 6 and 8): films without pixels or
with a crop window, a full disk, ``bench --repeat 0``, what every EXR header
holds, byte-identical reruns and previews that emitters do not darken."""

from __future__ import annotations

import errno
import json

import numpy as np
import pytest

from scene_files import write_scene

from test_cli_errors import assert_nothing_written, assert_one_line_error, run_cli

FILM = '<film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="36"/></film>'


def _scene_with_film(folder, film: str, *, fov_axis: str = "x"):
    path = write_scene(folder)
    text = path.read_text().replace(FILM, f'<film type="hdrfilm">{film}</film>')
    text = text.replace('<string name="fov_axis" value="y"/>', f'<string name="fov_axis" value="{fov_axis}"/>')
    path.write_text(text)
    assert film in path.read_text()
    return path


# --- films -------------------------------------------------------------------------------------------

@pytest.mark.mitsuba
@pytest.mark.parametrize("film, fragment", [
    ('<integer name="width" value="0"/><integer name="height" value="36"/>', "film size 0x36 has no pixels"),
    ('<integer name="width" value="64"/><integer name="height" value="36"/>'
     '<integer name="crop_offset_x" value="8"/><integer name="crop_offset_y" value="4"/>'
     '<integer name="crop_width" value="16"/><integer name="crop_height" value="12"/>',
     "crop window (crop_offset 8,4, crop size 16x12 of 64x36) is not supported"),
])
@pytest.mark.parametrize("command", ["render", "raster"])
def test_film_without_pixels_or_with_a_crop_window_is_one_line(command, film, fragment, capsys, tmp_path):
    # A crop window is refused, not honoured: its pixels need an off-axis projection the Camera lacks.
    scene = _scene_with_film(tmp_path, film)
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, command, scene, "-o", out)
    assert_one_line_error(code, err, str(scene), "view 'front'", fragment)
    assert_nothing_written(out)


@pytest.mark.mitsuba
def test_film_without_pixels_and_a_vertical_fov_is_one_line_naming_the_file(capsys, tmp_path):
    # Mitsuba itself refuses this sensor while loading (its fov conversion divides by the width).
    scene = _scene_with_film(tmp_path, '<integer name="width" value="0"/><integer name="height" value="36"/>',
                             fov_axis="y")
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "render", scene, "-o", out)
    assert_one_line_error(code, err, str(scene), "perspective")
    assert_nothing_written(out)


@pytest.mark.mitsuba
def test_film_without_pixels_is_refused_by_the_library_with_a_size_too(tmp_path):
    from ssrtruth.exceptions import InputError
    from ssrtruth.gt import load_scene
    from ssrtruth.gt.render import camera_for

    scene = load_scene(_scene_with_film(tmp_path, '<integer name="width" value="0"/><integer name="height" value="36"/>'))
    with pytest.raises(InputError, match="no pixels"):
        camera_for(scene, None, (32, 18))  # the film's aspect sets the fov: still meaningless


# --- a full disk -------------------------------------------------------------------------------------

def _disk_full_on(monkeypatch, name: str):
    """Make ``exr.write_exr`` write half a file and raise ENOSPC when it writes ``name``'s temporary."""
    from ssrtruth import exr

    real = exr.write_exr

    def write(path, channels, attributes=None):
        stem = name.rsplit(".", 1)[0]
        if path.name.startswith(f".{stem}."):
            path.write_bytes(b"v/1\x01half")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, channels, attributes)

    monkeypatch.setattr(exr, "write_exr", write)


def _no_temporaries(folder):
    return [p.name for p in folder.iterdir() if p.name.startswith(".")]


@pytest.mark.mitsuba
def test_full_disk_during_render_is_one_line_and_writes_nothing(capsys, tmp_path, monkeypatch):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    _disk_full_on(monkeypatch, "truth.exr")  # after gbuffer.exr was written under its temporary name
    code, _, err = run_cli(capsys, "render", scene, "--size", "32x18", "--cubemap-size", "8", "-q", "-o", out)
    assert_one_line_error(code, err, str(out / "truth.exr"), "No space left on device", "nothing was written")
    assert ".tmp" not in err
    assert_nothing_written(out)


@pytest.mark.mitsuba
def test_full_disk_during_compare_is_one_line_and_keeps_nothing_half_written(capsys, tmp_path, monkeypatch):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    assert run_cli(capsys, "render", scene, "--size", "32x18", "--cubemap-size", "8", "-q", "-o", out)[0] == 0
    assert run_cli(capsys, "trace", out, "--method", "screen", "-q")[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    _disk_full_on(monkeypatch, "errors-screen.exr")
    code, _, err = run_cli(capsys, "compare", out, "--fast", "-q")
    assert_one_line_error(code, err, str(out / "errors-screen.exr"), "No space left on device")
    assert ".tmp" not in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # no report file, no temporary
    assert _no_temporaries(out) == []


def test_output_set_removes_its_temporaries_and_names_the_file_on_enospc(tmp_path):
    from ssrtruth.atomic import OutputSet

    with pytest.raises(OSError) as caught:
        with OutputSet(tmp_path) as out:
            out.path("a.exr").write_bytes(b"complete")
            half = out.path("b.exr")
            half.write_bytes(b"ha")
            raise OSError(errno.ENOSPC, "No space left on device", str(half))
    assert caught.value.errno == errno.ENOSPC
    assert caught.value.filename == str(tmp_path / "b.exr")
    assert list(tmp_path.iterdir()) == []


# --- bench --repeat 0 --------------------------------------------------------------------------------

@pytest.mark.parametrize("what", ["gt", "ssr", "run", "scenes", "raster"])
def test_bench_refuses_repeat_zero(what, capsys):
    from ssrtruth.bench import bench

    code, out, err = run_cli(capsys, "bench", what, "--repeat", "0")
    assert_one_line_error(code, err, "--repeat 0: must be an integer >= 1")
    assert out == ""
    from ssrtruth.exceptions import InputError

    with pytest.raises(InputError, match="repeat -1: must be an integer >= 1"):
        bench(what, repeat=-1)


def test_bench_functions_refuse_zero_counts():
    from ssrtruth import bench
    from ssrtruth.exceptions import InputError

    for function, keyword in ((bench.bench_gt, "repeat"), (bench.bench_ssr, "repeat"), (bench.bench_run, "repeat"),
                              (bench.bench_raster, "frames")):
        with pytest.raises(InputError, match=f"{keyword} 0: must be an integer >= 1"):
            function(**{keyword: 0})


# --- EXR headers and reruns --------------------------------------------------------------------------

#: What the README says every EXR header holds.
HEADER_KEYS = ("scene", "view", "camera", "shape_names", "versions", "worldToCamera", "worldToNDC")


@pytest.fixture(scope="module")
def twice(tmp_path_factory):
    """The same tiny scene rendered and traced twice, into two directories."""
    import contextlib
    import io

    from ssrtruth.cli import main

    folder = tmp_path_factory.mktemp("twice")
    scene = write_scene(folder)
    outs = []
    for name in ("first", "second"):
        out = folder / name
        with contextlib.redirect_stderr(io.StringIO()):
            assert main(["render", str(scene), "--size", "32x18", "--cubemap-size", "8", "-q", "-o", str(out)]) == 0
            for method in ("screen", "view"):
                assert main(["trace", str(out), "--method", method, "-q"]) == 0
        outs.append(out)
    return outs


@pytest.mark.mitsuba
def test_every_exr_header_holds_what_the_readme_says(twice):
    from ssrtruth.exr import read_exr

    first = twice[0]
    exrs = sorted(p.name for p in first.glob("*.exr"))
    # billboards.exr: the scene's ball above its mirror floor, captured by default (the BBR variants).
    assert exrs == ["billboards.exr", "cubemap.exr", "gbuffer.exr", "ssr-screen.exr", "ssr-view.exr", "truth.exr"]
    reference = None
    for name in exrs:
        _, header = read_exr(first / name)
        missing = [key for key in HEADER_KEYS if key not in header]
        assert not missing, (name, missing)
        assert "seconds" not in header and "created" not in header, name
        same = {key: header[key] for key in ("scene", "view", "camera", "shape_names")}
        reference = reference or same
        assert same == reference, name
    assert '"ball"' in reference["shape_names"] or "ball" in reference["shape_names"]


@pytest.mark.mitsuba
def test_reruns_are_byte_identical(twice):
    first, second = twice
    names = sorted(p.name for p in first.iterdir())
    assert names == sorted(p.name for p in second.iterdir())
    timing = {"ssr-screen-timing.json", "ssr-view-timing.json"}  # the trace's wall time: allowed to differ
    assert timing <= set(names)
    for name in names:
        if name not in timing and name != "manifest.json":
            assert (first / name).read_bytes() == (second / name).read_bytes(), name
    # The manifest differs only in the timing files' sizes.
    manifests = [json.loads((folder / "manifest.json").read_text()) for folder in twice]
    for manifest in manifests:
        for name in timing:
            manifest["files"].pop(name)
    assert manifests[0] == manifests[1]


@pytest.mark.mitsuba
def test_trace_seconds_travel_through_the_timing_file(twice):
    from ssrtruth import exr

    trace, meta, _ = exr.load_trace(twice[0] / "ssr-screen.exr")
    assert "seconds" not in meta and trace.seconds > 0


def test_a_trace_without_timing_file_loads_with_zero_seconds(tmp_path):
    from ssrtruth import exr
    from ssrtruth.buffers import Trace
    from ssrtruth.camera import Camera
    from ssrtruth.ssr_params import SSRParams

    h, w = 4, 6
    trace = Trace(method="screen", params=SSRParams(), hit=np.zeros((h, w), bool),
                  hit_pixel=np.full((h, w, 2), np.nan, np.float32), hit_position=np.zeros((h, w, 3), np.float32),
                  color=np.zeros((h, w, 3), np.float32), march_steps=np.zeros((h, w), np.int32),
                  refine_steps=np.zeros((h, w), np.int32), confidence=np.zeros((h, w), np.float32),
                  end_reason=np.zeros((h, w), np.int32), seconds=1.5)
    camera = Camera(w, h, 45.0, 0.1, 10.0, np.eye(4))
    path = tmp_path / "ssr-screen.exr"
    exr.save_trace(path, trace, camera, metadata={"scene": "s", "view": "v", "seconds": 3.0}, shape_names=["a"])
    loaded, meta, _ = exr.load_trace(path)
    assert loaded.seconds == 0.0 and "seconds" not in meta and meta["shape_names"] == ["a"]
    exr.trace_timing_path(path).write_text('{"seconds": 2.5}')
    assert exr.load_trace(path)[0].seconds == 2.5
    exr.trace_timing_path(path).write_text("not json")
    from ssrtruth.exceptions import InputError

    with pytest.raises(InputError, match="ssr-screen-timing.json: not a readable trace timing"):
        exr.load_trace(path)


# --- previews ----------------------------------------------------------------------------------------

def _room(seed=0):
    """A synthetic render: diffuse surfaces around 0.1-0.5, a black sky strip on top."""
    rng = np.random.default_rng(seed)
    image = rng.uniform(0.1, 0.5, (60, 80, 1)) * np.array([1.0, 0.9, 0.8])
    valid = np.ones((60, 80), bool)
    valid[:10] = False
    return image, valid


def test_auto_exposure_ignores_a_few_very_bright_emitter_pixels():
    from ssrtruth.images import auto_exposure

    image, valid = _room()
    plain = auto_exposure(image, valid=valid)
    lit = image.copy()
    lit[20:24, 10:14] = 500.0  # two light spheres, 32 px of 4800 (0.7 %, and 2 % would do too)
    lit[30:34, 60:64] = 800.0
    assert auto_exposure(lit, valid=valid) == pytest.approx(plain, rel=0.05)
    assert auto_exposure(lit) == pytest.approx(plain, rel=0.1)  # without a mask as well
    level = 1.0 / auto_exposure(lit, valid=valid)
    assert 0.4 < level < 0.5  # the surfaces' 99th percentile, not the lamps (the old rule gave 500)


def test_auto_exposure_ignores_the_sky_outside_the_valid_pixels():
    from ssrtruth.images import auto_exposure

    image, valid = _room()
    sky = image.copy()
    sky[:10] = 40.0  # a bright sky behind the scene: 17 % of the pixels
    assert auto_exposure(sky, valid=valid) == pytest.approx(auto_exposure(image, valid=valid))
    assert auto_exposure(sky, valid=valid) > 1.5  # surfaces end up near white, not near black


def test_auto_exposure_keeps_a_lit_region_beside_large_shadows():
    from ssrtruth.images import auto_exposure

    image = np.full((50, 50, 3), 0.02)  # mostly in shadow
    image[:20, :20] = 0.6  # a spot's pool, 16 % of the picture, 30x the shadow: surface, not emitter
    assert 1.0 / auto_exposure(image) == pytest.approx(0.6)


def test_auto_exposure_of_black_or_non_finite_images_is_one():
    from ssrtruth.images import auto_exposure

    assert auto_exposure(np.zeros((4, 4, 3))) == 1.0
    assert auto_exposure(np.full((4, 4, 3), np.nan)) == 1.0
    assert auto_exposure(np.ones((4, 4, 3)), valid=np.zeros((4, 4), bool)) == 1.0


def test_common_attributes_hold_the_camera_and_leave_timings_out(tmp_path):
    from ssrtruth import exr
    from ssrtruth.camera import Camera

    camera = Camera(8, 6, 45.0, 0.1, 10.0, np.eye(4))
    attrs = exr.common_attributes(camera, "errors", {"scene": "s", "view": "v", "shape_names": ["a", "b"],
                                                     "seconds": 1.0, "created": "today"})
    path = tmp_path / "e.exr"
    exr.write_exr(path, {"class.I": np.zeros((6, 8), np.uint32)}, attrs)
    _, header = exr.read_exr(path)
    for key in ("kind", "scene", "view", "camera", "shape_names", "worldToCamera", "worldToNDC"):
        assert key in header, key
    assert "seconds" not in header and "created" not in header
    assert Camera.from_json(header["camera"]) == camera
