"""Bad input: one line on stderr naming the input, exit status 2, nothing written."""

from __future__ import annotations

import numpy as np
import pytest

from scene_files import FLOOR_DIFFUSE, write_scene
from ssrtruth.cli import main


def run_cli(capsys, *args):
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(code, err, *fragments):
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.startswith("ssrtruth: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


@pytest.fixture
def out_dir(tmp_path):
    return tmp_path / "out"


def assert_nothing_written(path):
    assert not path.exists() or not any(path.iterdir()), list(path.iterdir())


def test_missing_scene_file(capsys, tmp_path, out_dir):
    code, _, err = run_cli(capsys, "render", tmp_path / "nope.xml", "-o", out_dir)
    assert_one_line_error(code, err, "nope.xml", "file not found")
    assert_nothing_written(out_dir)


@pytest.mark.mitsuba  # the CLI loads the scene with Mitsuba
def test_malformed_scene_file(capsys, tmp_path, out_dir):
    bad = tmp_path / "bad.xml"
    bad.write_text('<scene version="3.0.0"><shape type="sphere">\n')
    code, _, err = run_cli(capsys, "render", bad, "-o", out_dir)
    assert_one_line_error(code, err, "bad.xml", "cannot be loaded")
    assert_nothing_written(out_dir)


def test_unknown_bundled_scene(capsys, out_dir):
    code, _, err = run_cli(capsys, "render", "no-such-scene", "-o", out_dir)
    assert_one_line_error(code, err, "no-such-scene", "not a bundled scene")


@pytest.mark.mitsuba  # the CLI loads the scene with Mitsuba
def test_unknown_view(capsys, tmp_path, out_dir):
    code, _, err = run_cli(capsys, "render", write_scene(tmp_path), "--view", "side", "-o", out_dir)
    assert_one_line_error(code, err, "view 'side'", "front")
    assert_nothing_written(out_dir)


@pytest.mark.parametrize("size, fragment", [("0x36", "between 1 and"), ("9000x100", "between 1 and"),
                                            ("64by36", "expected WIDTHxHEIGHT")])
def test_bad_size(capsys, tmp_path, out_dir, size, fragment):
    code, _, err = run_cli(capsys, "render", write_scene(tmp_path), "--size", size, "-o", out_dir)
    assert_one_line_error(code, err, "--size", fragment)
    assert_nothing_written(out_dir)


@pytest.mark.mitsuba  # the CLI loads the scene with Mitsuba
def test_near_not_below_far(capsys, tmp_path, out_dir):
    code, _, err = run_cli(capsys, "render", write_scene(tmp_path, near=5.0, far=2.0), "-o", out_dir)
    assert_one_line_error(code, err, "near", "far")
    assert_nothing_written(out_dir)


@pytest.mark.mitsuba  # the CLI loads the scene with Mitsuba
def test_no_reflective_surface_in_view(capsys, tmp_path, out_dir):
    code, _, err = run_cli(capsys, "render", write_scene(tmp_path, floor=FLOOR_DIFFUSE), "-o", out_dir)
    assert_one_line_error(code, err, "no reflective surface in view", "--mirror")
    assert_nothing_written(out_dir)


@pytest.mark.mitsuba  # the CLI loads the scene with Mitsuba
def test_mirror_override_makes_it_reflective(capsys, tmp_path, out_dir):
    scene = write_scene(tmp_path, floor=FLOOR_DIFFUSE)
    code, out, err = run_cli(capsys, "render", scene, "--mirror", "flo*", "--cubemap-size", 8, "-q", "-o", out_dir)
    assert code == 0, err
    assert (out_dir / "truth.exr").is_file()


@pytest.mark.mitsuba  # the CLI loads the scene with Mitsuba
def test_mirror_glob_matching_nothing(capsys, tmp_path, out_dir):
    code, _, err = run_cli(capsys, "render", write_scene(tmp_path), "--mirror", "wall-*", "-o", out_dir)
    assert_one_line_error(code, err, "--mirror 'wall-*'", "matches no shape")
    assert_nothing_written(out_dir)


def test_output_is_a_file(capsys, tmp_path):
    target = tmp_path / "taken"
    target.write_text("x")
    code, _, err = run_cli(capsys, "render", write_scene(tmp_path), "-o", target)
    assert_one_line_error(code, err, str(target), "not a directory")
    assert target.read_text() == "x"


@pytest.mark.mitsuba  # the CLI loads the scene with Mitsuba
def test_scene_without_views(capsys, tmp_path, out_dir):
    code, _, err = run_cli(capsys, "render", write_scene(tmp_path, sensor=False), "-o", out_dir)
    assert_one_line_error(code, err, "defines no view")
    assert_nothing_written(out_dir)


def test_failure_while_writing_leaves_no_partial_output(tmp_path, monkeypatch, gt):
    from ssrtruth import images
    from ssrtruth.outputs import write_ground_truth

    scene = gt.load_scene(write_scene(tmp_path))
    gbuffer, truth, cubemap = gt.render(scene, size=(32, 18), cubemap_size=4)

    def broken(path, display):
        raise OSError("disk full")

    monkeypatch.setattr(images, "save_png", broken)
    out = tmp_path / "partial"
    with pytest.raises(OSError):
        write_ground_truth(out, gbuffer, truth, cubemap)
    assert list(out.iterdir()) == []


@pytest.mark.mitsuba  # the CLI loads the scene with Mitsuba
def test_successful_render_writes_every_file_and_no_temporaries(capsys, tmp_path, out_dir):
    from ssrtruth.atomic import MANIFEST
    from ssrtruth.outputs import BILLBOARD_FILES, GROUND_TRUTH_FILES

    code, out, err = run_cli(capsys, "render", write_scene(tmp_path), "--size", "48x27", "--cubemap-size", 8,
                             "-o", out_dir)
    assert code == 0, err
    # The scene's objects near its floor are captured as billboards by default (the BBR variants).
    assert sorted(p.name for p in out_dir.iterdir()) == sorted([*GROUND_TRUTH_FILES, *BILLBOARD_FILES, MANIFEST])
    assert "tracing G-buffer" in err  # progress lines


@pytest.mark.mitsuba  # the CLI loads the scene with Mitsuba
def test_scenes_lists_bundled_scenes_and_views(capsys):
    code, out, err = run_cli(capsys, "scenes")
    assert code == 0, err
    assert "mirror-sphere (default):" in out
    assert "views: nave, aisle (default nave)" in out
    assert sum(1 for line in out.splitlines() if not line.startswith(" ")) == 6  # six bundled scenes


@pytest.mark.mitsuba  # the CLI loads the scene with Mitsuba
def test_bench_command_prints_its_figures(capsys):
    # Not a timing test: only that the benchmark runs and reports each figure.
    code, out, err = run_cli(capsys, "bench", "gt", "--scene", "mirror-sphere", "--size", "64x36",
                             "--cubemap-size", 8, "--repeat", 1)
    assert code == 0, err
    for label in ("cold", "warm", "rays", "throughput", "peak memory", "bytes/pixel"):
        assert label in out


@pytest.fixture(scope="module")
def rendered_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("render")
    scene = write_scene(folder)
    out = folder / "out"
    assert main(["render", str(scene), "--size", "64x36", "--cubemap-size", "8", "-q", "-o", str(out)]) == 0
    return out


def test_trace_writes_its_layers_and_previews(capsys, rendered_dir):
    import OpenEXR

    from ssrtruth.outputs import trace_files

    code, out, err = run_cli(capsys, "trace", rendered_dir, "--method", "view", "--fallback", "cm", "-q")
    assert code == 0, err
    for name in trace_files("view"):
        assert (rendered_dir / name).is_file(), name
    channels = set(OpenEXR.File(str(rendered_dir / "ssr-view.exr"), separate_channels=True).channels())
    for layer in ("reflection.R", "hit.A", "hit_pixel.X", "hit_pixel.Y", "steps.I", "confidence.Y",
                  "composite-ssr.R", "composite-ssr-cm.G", "composite-ssr-pccm.B", "composite-cm.R",
                  "composite-pccm.R"):
        assert layer in channels, layer


def test_trace_round_trips_through_its_exr(rendered_dir, capsys):
    from ssrtruth import exr
    from ssrtruth.ssr import trace

    assert run_cli(capsys, "trace", rendered_dir, "--method", "screen", "--thickness", "0.3", "-q")[0] == 0
    loaded, meta, _ = exr.load_trace(rendered_dir / "ssr-screen.exr")
    gbuffer, _ = exr.load_gbuffer(rendered_dir / "gbuffer.exr")
    again = trace(gbuffer, method="screen", params=loaded.params)
    assert loaded.params.thickness == 0.3 and meta["method"] == "screen"
    assert loaded.seconds > 0  # the kernel's time travels with the trace, for the report
    np.testing.assert_array_equal(loaded.hit, again.hit)
    np.testing.assert_array_equal(loaded.march_steps, again.march_steps)


@pytest.mark.parametrize("args, fragment", [
    (["--method", "nonsense"], "invalid choice: 'nonsense'"),
    (["--thickness", "-1"], "--thickness -1.0: must be a finite number >= 0"),
    (["--max-steps", "0"], "--max-steps 0"),
    (["--blur", "-2"], "--blur -2.0"),
    # The methods issue's parameters: messages from SSRParams, named by their flags.
    (["--method", "dda", "--stride", "0"], "--stride 0.0: must be a number between 1 and 8192"),
    (["--method", "dda", "--jitter", "2"], "--jitter 2.0"),
    (["--method", "linear", "--linear-steps", "0"], "--linear-steps 0: must be an integer between 1 and 65536"),
    (["--method", "hiz", "--hiz-levels", "40"], "--hiz-levels 40"),
    (["--method", "hiz", "--hiz-levels", "30"], "--hiz-levels 30: must be at most"),  # above what the size allows
])
def test_trace_bad_options(capsys, rendered_dir, args, fragment):
    before = sorted(p.name for p in rendered_dir.iterdir())
    code, _, err = run_cli(capsys, "trace", rendered_dir, *args)
    assert_one_line_error(code, err, fragment)
    assert sorted(p.name for p in rendered_dir.iterdir()) == before


@pytest.mark.mitsuba  # the CLI loads the scene (cheap) before refusing
def test_run_refuses_pyramid_levels_the_size_cannot_hold_before_rendering(capsys, tmp_path):
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", write_scene(tmp_path), "--size", "64x36", "--hiz-levels", "12", "-o", out)
    assert_one_line_error(code, err, "--hiz-levels 12: must be at most")
    assert "rendering the ground truth" not in err and not out.exists()


def test_trace_needs_the_render_outputs(capsys, tmp_path, rendered_dir):
    import shutil

    code, _, err = run_cli(capsys, "trace", tmp_path / "missing")
    assert_one_line_error(code, err, "not a directory")
    partial = tmp_path / "partial"
    partial.mkdir()
    shutil.copy(rendered_dir / "gbuffer.exr", partial / "gbuffer.exr")
    code, _, err = run_cli(capsys, "trace", partial)
    assert_one_line_error(code, err, "cubemap.exr", "file not found")
    assert sorted(p.name for p in partial.iterdir()) == ["gbuffer.exr"]


def test_trace_refuses_nan_depth(capsys, tmp_path, rendered_dir):
    import shutil

    from ssrtruth import exr

    broken = tmp_path / "broken"
    shutil.copytree(rendered_dir, broken)
    gbuffer, meta = exr.load_gbuffer(broken / "gbuffer.exr")
    gbuffer.linear_depth[2, 3] = np.nan
    exr.save_gbuffer(broken / "gbuffer.exr", gbuffer, metadata={k: meta[k] for k in ("scene", "view")})
    code, _, err = run_cli(capsys, "trace", broken)
    assert_one_line_error(code, err, "'linear_depth' has 1 NaN/Inf values")


def test_trace_refuses_a_cubemap_of_another_view(capsys, tmp_path, rendered_dir):
    import shutil

    from ssrtruth import exr

    mixed = tmp_path / "mixed"
    shutil.copytree(rendered_dir, mixed)
    cubemap, meta = exr.load_cubemap(mixed / "cubemap.exr")
    exr.save_cubemap(mixed / "cubemap.exr", cubemap, metadata={"scene": meta["scene"], "view": "other"})
    code, _, err = run_cli(capsys, "trace", mixed)
    assert_one_line_error(code, err, "view 'other' differs")


def test_outputs_are_readable_by_others(capsys, rendered_dir):
    import os
    import stat

    mode = stat.S_IMODE(os.stat(rendered_dir / "gbuffer.exr").st_mode)
    assert mode & stat.S_IRGRP and mode & stat.S_IROTH, oct(mode)


def run_subprocess(*args):
    """The CLI in its own process: all of stderr, C libraries' output included."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "ssrtruth", *[str(a) for a in args]], capture_output=True,
                          text=True)
    return done.returncode, done.stdout, done.stderr


def test_corrupt_exr_gives_exactly_one_line(tmp_path, rendered_dir):
    import shutil

    broken = tmp_path / "corrupt"
    shutil.copytree(rendered_dir, broken)
    data = (broken / "gbuffer.exr").read_bytes()
    (broken / "gbuffer.exr").write_bytes(data[: len(data) // 3])
    code, _, err = run_subprocess("trace", broken, "-q")
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("ssrtruth: error:"), err
    assert "gbuffer.exr" in err


def test_output_name_taken_by_a_directory_publishes_nothing(tmp_path):
    out = tmp_path / "out"
    (out / "truth.exr").mkdir(parents=True)
    code, _, err = run_subprocess("render", write_scene(tmp_path), "--size", "32x18", "--cubemap-size", "4", "-q",
                                  "-o", out)
    assert code == 2 and err.count("\n") == 1, err
    assert "truth.exr" in err and "not a file" in err
    assert sorted(p.name for p in out.iterdir()) == ["truth.exr"]  # no new file, no temporaries


@pytest.mark.parametrize("value", ["nan", "inf", "-1"])
def test_trace_refuses_non_finite_blur(capsys, rendered_dir, value):
    code, _, err = run_cli(capsys, "trace", rendered_dir, "--blur", value)
    assert_one_line_error(code, err, "--blur", "finite number >= 0")


def test_broken_camera_metadata_is_one_line(capsys, tmp_path, rendered_dir):
    import json as json_module
    import shutil

    from ssrtruth import exr

    broken = tmp_path / "camera"
    shutil.copytree(rendered_dir, broken)
    channels, attributes = exr.read_exr(broken / "gbuffer.exr")
    camera = json_module.loads(attributes["camera"])
    camera["width"] = "abc"
    exr.write_exr(broken / "gbuffer.exr", channels, {"kind": "gbuffer", "camera": json_module.dumps(camera)})
    code, _, err = run_cli(capsys, "trace", broken)
    assert_one_line_error(code, err, "camera metadata")
    camera["width"] = 10
    exr.write_exr(broken / "gbuffer.exr", channels, {"kind": "gbuffer", "camera": json_module.dumps(camera)})
    code, _, err = run_cli(capsys, "trace", broken)
    assert_one_line_error(code, err, "gbuffer.exr", "shape")
