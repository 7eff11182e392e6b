"""``compare --ssr`` and ``ssrtruth.score``: an external SSR result scored like the built-in methods.

The round trip of issue 15: our own ``screen`` trace, written as an engine's
result in every convention, imported back, gives the built-in method's classes
exactly and its errors to float rounding; the self-checks name the convention
that fits a result read in the wrong one; bad files get one line and change
nothing.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from ssrtruth import conventions, exr, external
from ssrtruth.cli import main
from ssrtruth.conventions import CONVENTIONS

from tolerances import IMPORT

# One worker renders the module's small render once (`make test` runs --dist loadgroup).
pytestmark = [pytest.mark.mitsuba, pytest.mark.xdist_group("test_external.render")]


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from ssrtruth.jobs import render_directory, trace_directory

    directory = tmp_path_factory.mktemp("render")
    render_directory(directory, "cornell-mirror", size=(96, 64), cubemap_size=8, samples=4)
    trace_directory(directory, method="screen")
    trace, _, _ = exr.load_trace(directory / "ssr-screen.exr")
    gbuffer, _ = exr.load_gbuffer(directory / "gbuffer.exr")
    return directory, gbuffer, trace


@pytest.fixture
def directory(rendered, tmp_path):
    copy = tmp_path / "render"
    shutil.copytree(rendered[0], copy)
    return copy


def run_cli(capsys, *args):
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _snapshot(directory):
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir()) if p.is_file()}


def _errors(directory, method):
    channels, _ = exr.read_exr(directory / f"errors-{method}.exr")
    return channels


# Every convention with texture coordinates; pixel coordinates differ from them by the scale alone, so two
# conventions (one per y direction) cover them.
@pytest.mark.parametrize("name, coordinates", [*((name, "uv") for name in CONVENTIONS),
                                               ("opengl", "pixels"), ("d3d", "pixels")])
def test_round_trip_gives_the_built_in_methods_classes_and_errors(name, coordinates, rendered, directory, tmp_path,
                                                                  capsys):
    _, gbuffer, trace = rendered
    result = tmp_path / f"mine-{name}.exr"
    external.write_result(result, trace, gbuffer.camera, name, coordinates=coordinates, with_end_reason=True)
    code, _, err = run_cli(capsys, "compare", directory, "--ssr", f"mine={result}", "--convention", name, "--fast")
    assert code == 0, err
    assert "warning" not in err, err  # the self-checks find nothing wrong with a result in its own convention
    ours, theirs = _errors(directory, "screen"), _errors(directory, "mine")
    for channel in ("class.I", "category.I", "outcome.I"):
        np.testing.assert_array_equal(theirs[channel], ours[channel], err_msg=channel)
    for channel in ours:
        if channel.startswith("error"):
            np.testing.assert_allclose(theirs[channel], ours[channel], rtol=0, atol=IMPORT.error, err_msg=channel)
    report = json.loads((directory / "report.json").read_text())
    screen, mine = report["methods"]["screen"], report["methods"]["mine"]
    assert mine["confusion"] == screen["confusion"]
    assert mine["correct_share_of_visible"] == screen["correct_share_of_visible"]
    assert mine["steps"] is None and mine["seconds"] is None  # the file brought neither
    assert mine["params"]["imported"]["convention"] == name
    assert mine["params"]["imported"]["coordinates"] == coordinates
    for variant, error in screen["reflection_error"].items():
        assert mine["reflection_error"][variant]["all"]["mae"] == pytest.approx(error["all"]["mae"], abs=IMPORT.error)


def test_without_depth_or_reasons_the_hits_still_agree(rendered, directory, tmp_path, capsys):
    # An engine that writes the hit mask and UV only: the hit's point is the G-buffer's there, misses "unknown".
    _, gbuffer, trace = rendered
    channels = external.result_channels(trace, gbuffer.camera, "vulkan")
    del channels["hit_depth.Z"]
    exr.write_exr(tmp_path / "uv-only.exr", channels)
    code, _, err = run_cli(capsys, "compare", directory, "--ssr", f"uvonly={tmp_path / 'uv-only.exr'}",
                           "--convention", "vulkan", "--fast")
    assert code == 0, err
    report = json.loads((directory / "report.json").read_text())
    screen, theirs = report["methods"]["screen"], report["methods"]["uvonly"]
    hits = sum(screen["counts"]["outcome"][k] for k in ("correct", "wrong"))
    assert sum(theirs["counts"]["outcome"][k] for k in ("correct", "wrong")) == hits
    # The depth test now compares the surface at the hit pixel instead of the ray's point: a ray that
    # hit the depth buffer within the thickness still lands within the category tolerance on most pixels.
    assert theirs["correct_share_of_visible"] >= screen["correct_share_of_visible"] - IMPORT.depthless_correct
    misses = {k: v for k, v in theirs["counts"]["outcome"].items() if k.startswith("none: ") and k != "none: unknown"}
    assert not any(misses.values()), misses


def test_our_own_trace_file_imports_as_itself(rendered, directory, tmp_path, capsys):
    # A trace EXR of ours (ssr-<method>.exr, raster-ssr-<name>.exr) is read in our conventions, steps and
    # reasons included, whatever --convention says.
    shutil.copy(directory / "ssr-screen.exr", tmp_path / "again.exr")
    code, _, err = run_cli(capsys, "compare", directory, "--ssr", f"again={tmp_path / 'again.exr'}",
                           "--convention", "d3d", "--fast")
    assert code == 0 and not _warnings(err), err
    report = json.loads((directory / "report.json").read_text())
    screen, again = report["methods"]["screen"], report["methods"]["again"]
    assert again["confusion"] == screen["confusion"] and again["steps"] == screen["steps"]
    np.testing.assert_array_equal(_errors(directory, "again")["class.I"], _errors(directory, "screen")["class.I"])


def test_a_trace_of_another_camera_is_refused(rendered, directory, tmp_path, capsys):
    import dataclasses

    _, gbuffer, trace = rendered
    other = dataclasses.replace(gbuffer.camera, fov_y=gbuffer.camera.fov_y + 5.0)
    exr.save_trace(tmp_path / "other.exr", trace, other)
    _assert_refused(capsys, directory, "--ssr", f"x={tmp_path / 'other.exr'}",
                    fragments=("other.exr", "another camera"))


def test_score_api_equals_the_file(rendered, directory, tmp_path):
    import ssrtruth

    _, gbuffer, trace = rendered
    channels = external.result_channels(trace, gbuffer.camera, "unity", with_end_reason=True)
    report = ssrtruth.score(directory, "arrays", hit=channels["hit.A"],
                            hit_uv=np.stack([channels["hit_uv.U"], channels["hit_uv.V"]], axis=-1),
                            hit_depth=channels["hit_depth.Z"], end_reason=channels["end_reason.Y"],
                            convention="unity", perceptual=False)
    assert report.methods["arrays"].confusion == report.methods["screen"].confusion
    np.testing.assert_array_equal(_errors(directory, "arrays")["class.I"], _errors(directory, "screen")["class.I"])


def test_own_colour_is_used_in_the_composite(rendered, directory, tmp_path, capsys):
    # A result that brings a black colour everywhere: its SSR-only reflection error equals the truth's
    # reflected radiance on its hits (ours fetched the right colour on the correct ones).
    _, gbuffer, trace = rendered
    channels = external.result_channels(trace, gbuffer.camera, "opengl", with_color=True, with_end_reason=True)
    for c in "RGB":
        channels[f"color.{c}"][:] = 0
    exr.write_exr(tmp_path / "black.exr", channels)
    code, _, err = run_cli(capsys, "compare", directory, "--ssr", f"black={tmp_path / 'black.exr'}", "--fast")
    assert code == 0, err
    report = json.loads((directory / "report.json").read_text())
    ours = report["methods"]["screen"]["reflection_error"]["ssr"]["cells"]["visible"]["correct"]["mae"]
    black = report["methods"]["black"]["reflection_error"]["ssr"]["cells"]["visible"]["correct"]["mae"]
    assert black > 10 * ours  # measured 2026-12-17 on cornell-mirror 96x64: 0.0049 against several tenths


def test_a_plain_compare_removes_the_imported_reports(rendered, directory, tmp_path, capsys):
    _, gbuffer, trace = rendered
    external.write_result(tmp_path / "r.exr", trace, gbuffer.camera, "opengl")
    assert run_cli(capsys, "compare", directory, "--ssr", f"engine={tmp_path / 'r.exr'}", "--fast")[0] == 0
    assert (directory / "errors-engine.exr").is_file() and (directory / "classes-engine.png").is_file()
    assert "engine" in (directory / "report.html").read_text()
    assert run_cli(capsys, "compare", directory, "--fast")[0] == 0
    assert not list(directory.glob("*-engine*")), sorted(p.name for p in directory.glob("*-engine*"))
    assert "engine" not in json.loads((directory / "report.json").read_text())["methods"]


# ---------------------------------------------------------------- self-checks
def _warnings(err):
    return [line for line in err.splitlines() if line.startswith("ssrtruth: warning:")]


def test_a_y_flipped_result_is_named(rendered, directory, tmp_path, capsys):
    _, gbuffer, trace = rendered
    external.write_result(tmp_path / "d3d.exr", trace, gbuffer.camera, "d3d")
    code, _, err = run_cli(capsys, "compare", directory, "--ssr", f"flipped={tmp_path / 'd3d.exr'}",
                           "--convention", "opengl", "--fast")
    assert code == 0, err
    lines = [w for w in _warnings(err) if "y flipped" in w]
    assert len(lines) == 1 and "d3d" in lines[0], err
    report = json.loads((directory / "report.json").read_text())
    assert any("y flipped" in w for w in report["warnings"])


def test_reversed_depth_and_world_normals_are_named(rendered, directory, tmp_path, capsys):
    _, gbuffer, trace = rendered
    channels = external.result_channels(trace, gbuffer.camera, "reverse-z")
    camera = gbuffer.camera
    depth = conventions.depth_from_ours(gbuffer.linear_depth.astype(np.float64), camera, "reverse-z")
    channels["depth.Z"] = np.where(gbuffer.valid, depth, 0).astype(np.float32)
    normal = conventions.normals_from_ours(gbuffer.normal.astype(np.float64), camera, "reverse-z", space="world")
    for i, c in enumerate("XYZ"):
        channels[f"normal.{c}"] = normal[..., i].astype(np.float32)
    exr.write_exr(tmp_path / "rz.exr", channels)
    code, _, err = run_cli(capsys, "compare", directory, "--ssr", f"rz={tmp_path / 'rz.exr'}",
                           "--convention", "d3d", "--fast")
    assert code == 0, err
    lines = _warnings(err)
    assert any("hit_depth" in w and "--convention reverse-z" in w for w in lines), err
    assert any(": depth differs" in w and "--convention reverse-z" in w for w in lines), err
    assert any("normal is" in w and "--ssr-normals world" in w for w in lines), err
    code, _, err = run_cli(capsys, "compare", directory, "--ssr", f"rz={tmp_path / 'rz.exr'}",
                           "--convention", "reverse-z", "--ssr-normals", "world", "--fast")
    assert code == 0 and not _warnings(err), err


# ---------------------------------------------------------------- bad input
def _assert_refused(capsys, directory, *args, fragments=()):
    before = _snapshot(directory)
    code, _, err = run_cli(capsys, "compare", directory, *args, "--fast")
    lines = [ln for ln in err.splitlines() if ln.startswith("ssrtruth: error:")]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    assert _snapshot(directory) == before  # nothing written, nothing removed


def _bad_file(tmp_path, rendered, edit, name="bad.exr", **options):
    _, gbuffer, trace = rendered
    channels = external.result_channels(trace, gbuffer.camera, "opengl", **options)
    channels = edit(channels) or channels
    path = tmp_path / name
    exr.write_exr(path, channels)
    return path


def test_refuses_another_size(rendered, directory, tmp_path, capsys):
    path = _bad_file(tmp_path, rendered, lambda ch: {k: np.ascontiguousarray(v[:-1]) for k, v in ch.items()})
    _assert_refused(capsys, directory, "--ssr", f"x={path}", fragments=(str(path), "96x63", "96x64"))


def test_refuses_missing_layers(rendered, directory, tmp_path, capsys):
    no_mask = _bad_file(tmp_path, rendered, lambda ch: {k: v for k, v in ch.items() if k != "hit.A"}, "a.exr")
    _assert_refused(capsys, directory, "--ssr", f"x={no_mask}", fragments=(str(no_mask), "missing layer hit"))
    no_uv = _bad_file(tmp_path, rendered, lambda ch: {k: v for k, v in ch.items() if "uv" not in k}, "b.exr")
    _assert_refused(capsys, directory, "--ssr", f"x={no_uv}", fragments=(str(no_uv), "hit_uv"))


def test_refuses_nan_where_a_hit_is_claimed(rendered, directory, tmp_path, capsys):
    def poison(ch):
        rows, cols = np.nonzero(ch["hit.A"] > 0.5)
        ch["hit_uv.U"][rows[0], cols[0]] = np.nan
    path = _bad_file(tmp_path, rendered, poison)
    _assert_refused(capsys, directory, "--ssr", f"x={path}", fragments=(str(path), "NaN or infinite", "1 of"))


def test_refuses_uv_outside_the_unit_square_on_hits(rendered, directory, tmp_path, capsys):
    def push(ch):
        rows, cols = np.nonzero(ch["hit.A"] > 0.5)
        ch["hit_uv.V"][rows[:3], cols[:3]] = 1.5
    path = _bad_file(tmp_path, rendered, push)
    _assert_refused(capsys, directory, "--ssr", f"x={path}", fragments=(str(path), "outside [0, 1]", "3 of"))


def test_refuses_unknown_convention_names_and_files(rendered, directory, tmp_path, capsys):
    path = _bad_file(tmp_path, rendered, lambda ch: None)
    _assert_refused(capsys, directory, "--ssr", f"x={path}", "--convention", "opengles", fragments=("opengles",))
    _assert_refused(capsys, directory, "--ssr", f"screen={path}", fragments=("screen", "built-in"))
    _assert_refused(capsys, directory, "--ssr", f"a-b={path}", fragments=("a-b",))
    _assert_refused(capsys, directory, "--ssr", str(path), fragments=("NAME=FILE",))
    _assert_refused(capsys, directory, "--ssr", f"x={path}", "--ssr", f"x={path}", fragments=("twice",))
    _assert_refused(capsys, directory, "--ssr", f"x={tmp_path / 'none.exr'}", fragments=("none.exr", "not found"))
    text = tmp_path / "text.exr"
    text.write_text("not an EXR")
    _assert_refused(capsys, directory, "--ssr", f"x={text}", fragments=(str(text), "not a readable EXR"))


def test_refuses_device_depths_outside_the_unit_range(rendered, directory, tmp_path, capsys):
    def push(ch):
        rows, cols = np.nonzero(ch["hit.A"] > 0.5)
        ch["hit_depth.Z"][rows[0], cols[0]] = -1.0  # -1 would read as a depth in front of the camera
    path = _bad_file(tmp_path, rendered, push)
    _assert_refused(capsys, directory, "--ssr", f"x={path}", fragments=(str(path), "outside [0, 1]", "hit_depth"))


def test_arrays_that_are_not_numbers_are_one_line(rendered, directory):
    import ssrtruth
    from ssrtruth.exceptions import InputError

    _, gbuffer, trace = rendered
    hit = np.full(gbuffer.reflective.shape, "yes")
    with pytest.raises(InputError, match="hit is not numeric"):
        ssrtruth.score(directory, "words", hit=hit, hit_pixel=np.zeros(hit.shape + (2,)), perceptual=False)


def test_the_engine_depth_reads_back_as_ours(rendered):
    _, gbuffer, trace = rendered
    camera = gbuffer.camera
    depth = conventions.depth_from_ours(gbuffer.linear_depth.astype(np.float64), camera, "d3d")
    channels = external.result_channels(trace, camera, "d3d")
    result = external.result_from_arrays(
        "engine", camera, hit=channels["hit.A"], hit_uv=np.stack([channels["hit_uv.U"], channels["hit_uv.V"]], -1),
        depth=np.where(gbuffer.valid, depth, 1.0), convention="d3d")
    valid = gbuffer.valid
    np.testing.assert_allclose(result.depth[valid], gbuffer.linear_depth[valid], rtol=1e-5)


def test_refuses_both_coordinates_and_bad_codes(rendered, directory, tmp_path, capsys):
    def both(ch):
        ch["hit_pixel.X"], ch["hit_pixel.Y"] = ch["hit_uv.U"] * 96, ch["hit_uv.V"] * 64
    path = _bad_file(tmp_path, rendered, both, "both.exr")
    _assert_refused(capsys, directory, "--ssr", f"x={path}", fragments=(str(path), "both hit_uv and hit_pixel"))

    def codes(ch):
        ch["end_reason.Y"][0, 0] = 17
    path = _bad_file(tmp_path, rendered, codes, "codes.exr", with_end_reason=True)
    _assert_refused(capsys, directory, "--ssr", f"x={path}", fragments=(str(path), "end_reason"))
