"""``ssrtruth raster`` and ``ssrtruth run --gbuffer raster``: outputs, timings, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scene_files import write_cylinder_scene

from test_cli_errors import assert_nothing_written, assert_one_line_error, run_cli


@pytest.mark.slow  # a whole raster pipeline through the CLI
@pytest.mark.mitsuba  # the pipeline draws the scene Mitsuba loaded
def test_raster_command_writes_buffers_results_and_timings(gl_context, capsys, tmp_path):
    from ssrtruth import exr
    from ssrtruth.outputs import raster_files

    out = tmp_path / "out"
    code, stdout, err = run_cli(capsys, "raster", "mirror-sphere", "--size", "96x54", "--frames", "3",
                                "--depth-bits", "16", "-q", "-o", out)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == sorted([*raster_files(["screen", "view"]), "manifest.json"])
    assert "llvmpipe" in stdout or "renderer:" in stdout
    timings = json.loads((out / "raster-timings.json").read_text())
    for name in ("gbuffer", "resolve", "ssr-screen", "ssr-view", "composite-screen", "composite-view"):
        assert timings["passes"][name]["frames"] == 3
        assert len(timings["samples_ms"][name]) == 3
        assert 0 < timings["passes"][name]["median_ms"] <= timings["passes"][name]["p90_ms"] + 1e-9
    assert timings["frames"]["screen"]["fps"] > 0
    gbuffer, meta = exr.load_gbuffer(out / "raster-gbuffer.exr")
    assert meta["depth_bits"] == 16 and meta["renderer"] == timings["renderer"]
    stored = gbuffer.depth[gbuffer.valid] * 65535.0
    np.testing.assert_allclose(stored, np.round(stored), atol=2e-3)  # a real 16-bit depth buffer
    trace, trace_meta, channels = exr.load_trace(out / "raster-ssr-screen.exr")
    assert trace.hit.any() and trace_meta["method"] == "screen"
    assert "seconds" not in trace_meta  # timings live in raster-timings.json: reruns keep the EXRs identical
    assert trace_meta["shape_names"] == list(gbuffer.shape_names) == meta["shape_names"]
    assert "composite-ssr-pccm.R" in channels and "reflection.R" in channels


@pytest.mark.slow  # a whole raster pipeline through the CLI
def test_run_with_raster_gbuffer_traces_the_rasterized_buffer(gl_context, capsys, tmp_path):
    from ssrtruth import exr

    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "run", "mirror-sphere", "--size", "96x54", "--method", "screen", "--fast",
                           "--gbuffer", "raster", "--depth-bits", "16", "-q", "-o", out)
    assert code == 0, err
    gbuffer, meta = exr.load_gbuffer(out / "gbuffer.exr")
    assert meta["gbuffer_source"]["kind"] == "raster" and meta["gbuffer_source"]["depth_bits"] == 16
    stored = gbuffer.depth[gbuffer.valid] * 65535.0
    np.testing.assert_allclose(stored, np.round(stored), atol=2e-3)
    report = json.loads((out / "report.json").read_text())
    assert report["methods"]["screen"]["correct_share_of_visible"] > 0.5


@pytest.mark.mitsuba  # the command loads the scene before it fails
def test_raster_bad_frames(capsys, tmp_path):
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "raster", "mirror-sphere", "--size", "32x18", "--frames", "0", "-o", out)
    assert_one_line_error(code, err, "--frames 0")
    assert_nothing_written(out)


def test_raster_unsupported_shape_names_it(gl_context, capsys, tmp_path):
    xml = write_cylinder_scene(tmp_path)
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "raster", xml, "-o", out)
    assert_one_line_error(code, err, "pillar", "not supported by the rasterizer")
    assert_nothing_written(out)


@pytest.mark.mitsuba  # the command loads the scene before it fails
def test_no_gl_context_is_one_line(capsys, tmp_path, monkeypatch):
    import moderngl

    def refuse(*args, **kwargs):
        raise moderngl.Error("eglInitialize failed\n(0x3001)")

    monkeypatch.setattr(moderngl, "create_standalone_context", refuse)
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "raster", "mirror-sphere", "--size", "32x18", "-o", out)
    assert_one_line_error(code, err, "GL context (egl): cannot be created: eglInitialize failed (0x3001)")
    assert_nothing_written(out)
