"""Billboard reflections with Mitsuba: the capture's geometry, what ssr+bbr recovers of an occluded object,
the variants in every report, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ssrtruth import fallback
from ssrtruth.cli import main
from tolerances import BILLBOARDS

pytestmark = pytest.mark.mitsuba


@pytest.fixture(scope="module")
def blue_billboard(render_cache):
    from ssrtruth.gt.billboards import capture_billboards

    scene, gbuffer, truth, cubemap = render_cache("mirror-sphere", "front")
    board = capture_billboards(scene, ["sphere-blue"], probe=cubemap.probe, resolution=128)
    return scene, gbuffer, truth, cubemap, board


def test_the_capture_faces_the_probe_and_covers_the_object(blue_billboard):
    scene, _, _, cubemap, board = blue_billboard
    shape = scene.mitsuba.shapes()[scene.shape_names.index("sphere-blue")]
    lo, hi = np.array(shape.bbox().min, float), np.array(shape.bbox().max, float)
    centre, radius = (lo + hi) / 2, float((hi - lo)[0] / 2)
    towards = (cubemap.probe - centre) / np.linalg.norm(cubemap.probe - centre)
    np.testing.assert_allclose(board.normal[0], towards, atol=1e-9)
    np.testing.assert_allclose(board.centre[0], centre, atol=1e-9)
    alpha = board.alpha[0]
    # Covers the object: no texel on the border is covered (its projection lies inside the quad), and the
    # covered share is the disc's share of the quad.
    assert not alpha[0].any() and not alpha[-1].any() and not alpha[:, 0].any() and not alpha[:, -1].any()
    disc = np.pi * radius ** 2 / (4 * board.half_size[0, 0] * board.half_size[0, 1])
    assert abs(alpha.mean() / disc - 1) < BILLBOARDS.sphere_coverage_relative
    # Depth: each covered texel's point (texel centre + offset along the normal) lies on the sphere, on
    # its probe side (offset > 0).
    from ssrtruth.billboards import texel_centres

    points = texel_centres(board.quad(0), board.resolution) + board.offset[0][..., None] * board.normal[0]
    covered = alpha > 0
    distance = np.linalg.norm(points[covered] - centre, axis=-1)
    np.testing.assert_allclose(distance, radius, rtol=1e-4)  # float32 hit points
    assert np.all(board.offset[0][covered] > 0) and np.all(board.offset[0][covered] <= board.depth[0] + 1e-6)
    # Radiance only where the object is (its side away from the light is black: shadowed, as in the truth).
    assert board.color[0][covered].max() > 0 and not board.color[0][~covered].any()


def test_ssr_bbr_recovers_the_occluded_sphere_where_ssr_cm_does_not(blue_billboard):
    # mirror-sphere: the blue sphere stands behind the red one; the band of blue above the red sphere's
    # reflection is 'occluded' (catalog.json). SSR cannot see it; its billboard can.
    from ssrtruth.categories import Category, truth_categories
    from ssrtruth.classes import ErrorTolerance
    from ssrtruth.ssr import trace

    _, gbuffer, truth, cubemap, board = blue_billboard
    category = truth_categories(gbuffer, truth, tolerance=ErrorTolerance().category)
    blue = gbuffer.shape_names.index("sphere-blue")
    pixels = gbuffer.reflective & (category == Category.OCCLUDED) & (truth.hit_shape == blue)
    assert pixels.sum() >= BILLBOARDS.occluded_pixels_at_least
    result = trace(gbuffer, method="screen")
    resolved = fallback.resolve_variants(gbuffer, result, cubemap, billboards=board)
    _, hit = fallback.bbr_fallback(gbuffer, fallback.fallback_layers(gbuffer, cubemap)[0], board)
    assert hit[pixels].mean() >= BILLBOARDS.occluded_billboard_hit_share_at_least

    def median_relative(variant):
        error = np.abs(resolved.composite[variant][pixels] - truth.composite[pixels]).max(axis=-1)
        return float(np.median(error / truth.composite[pixels].max(axis=-1)))

    assert median_relative("ssr+bbr") <= BILLBOARDS.occluded_bbr_median_relative_at_most
    assert median_relative("ssr+cm") >= BILLBOARDS.occluded_cm_median_relative_at_least
    assert median_relative("ssr+bbr") < median_relative("ssr+pccm")


def _run(capsys, *args):
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_run_reports_the_bbr_variants_and_compare_reads_the_billboards_back(capsys, tmp_path):
    out = tmp_path / "run"
    code, _, err = _run(capsys, "run", "mirror-sphere", "--size", "64x36", "--cubemap-size", 16, "--method", "screen",
                        "--billboards", "sphere-blue,sphere-red", "--billboard-resolution", 32, "--fast", "-q",
                        "-o", out)
    assert code == 0, err
    assert (out / "billboards.exr").is_file() and (out / "billboards.png").is_file()
    report = json.loads((out / "report.json").read_text())
    assert report["billboards"]["shapes"] == ["sphere-red", "sphere-blue"]  # scene order
    assert report["billboards"]["resolution"] == 32
    metrics = report["methods"]["screen"]
    for variant in ("ssr+bbr", "bbr"):
        assert variant in metrics["reflection_error"] and variant in metrics["recovered"]
        assert variant in metrics["composite"]
    html = (out / "report.html").read_text()
    assert "SSR + BBR" in html and "sphere-red, sphere-blue" in html
    # compare on the directory: the billboards come from billboards.exr, the numbers are the run's.
    code, _, err = _run(capsys, "compare", out, "--fast", "-q")
    assert code == 0, err
    again = json.loads((out / "report.json").read_text())
    report.pop("created"), again.pop("created")
    assert again == report


def test_without_billboards_the_report_says_so_and_bbr_equals_cm(capsys, tmp_path):
    out = tmp_path / "none"
    code, _, err = _run(capsys, "run", "mirror-sphere", "--size", "48x27", "--cubemap-size", 8, "--method", "screen",
                        "--billboards", "none", "--fast", "-q", "-o", out)
    assert code == 0, err
    assert not (out / "billboards.exr").exists()
    report = json.loads((out / "report.json").read_text())
    assert report["billboards"]["shapes"] == [] and "no billboards" in report["billboards"]["note"]
    assert "no billboards" in (out / "report.html").read_text()
    metrics = report["methods"]["screen"]
    assert metrics["recovered"]["ssr+bbr"] == metrics["recovered"]["ssr+cm"]
    assert metrics["reflection_error"]["bbr"] == metrics["reflection_error"]["cm"]


@pytest.mark.parametrize("command", ["render", "run"])
def test_billboards_matching_no_shape_is_one_line_exit_2_and_nothing_written(capsys, tmp_path, command):
    out = tmp_path / "out"
    code, _, err = _run(capsys, command, "mirror-sphere", "--size", "32x18", "--billboards", "sphere-red",
                        "--billboards", "chair*", "-o", out)
    assert code == 2
    lines = [line for line in err.splitlines() if line.startswith("ssrtruth: error:")]
    assert lines == ["ssrtruth: error: --billboards 'chair*': matches no non-reflective shape of the scene"], err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.gl
@pytest.mark.parametrize("scene_name", ["atrium", "mirror-sphere"])
def test_the_glsl_composite_looks_billboards_up_as_numpy_does(gl_context, render_cache, scene_name):
    # The same G-buffer, trace, cubemap and billboards: the GLSL BBR variants against resolve_variants
    # (BILLBOARDS.glsl_agreement; measured at 320x180: every reflective pixel of table-room, mirror-sphere,
    # cornell-mirror and nave agrees, 1 of atrium's 27,004 differs, a ray meeting a texel's edge in float32).
    from ssrtruth.fallback import resolve_variants
    from ssrtruth.gt.billboards import capture_billboards, choose_billboards
    from ssrtruth.raster.composite import (CompositePass, read_composite, upload_billboards, upload_cubemap,
                                           upload_trace)
    from ssrtruth.raster.textures import upload_gbuffer
    from ssrtruth.ssr import trace

    scene, gbuffer, _, cubemap = render_cache(scene_name)
    boards = capture_billboards(scene, choose_billboards(scene, probe=cubemap.probe), probe=cubemap.probe,
                                resolution=64)
    result = trace(gbuffer, method="screen")
    expected = resolve_variants(gbuffer, result, cubemap, blend_mode="fade", billboards=boards)
    textures, traced = upload_gbuffer(gl_context, gbuffer), upload_trace(gl_context, result)
    cube, uploaded = upload_cubemap(gl_context, cubemap), upload_billboards(gl_context, boards)
    composite_pass = CompositePass(gl_context)
    reflective = gbuffer.reflective
    try:
        for variant in ("bbr", "ssr+bbr"):
            composite, reflection = read_composite(composite_pass.render(textures, traced, cube, cubemap,
                                                                         variant=variant, billboards=uploaded))
            close = np.all(np.abs(reflection - expected.reflection[variant]) <= BILLBOARDS.glsl_abs, axis=-1)
            assert close[reflective].mean() >= BILLBOARDS.glsl_agreement, variant
            assert np.all(close[~reflective])
        # Discriminating: the billboards show where CM alone would not.
        shown = np.any(expected.reflection["bbr"] != expected.reflection["cm"], axis=-1) & reflective
        assert shown.sum() > 0.01 * reflective.sum()
        # Without billboards the GLSL BBR is CM, as bbr_fallback(None) is.
        _, plain = read_composite(composite_pass.render(textures, traced, cube, cubemap, variant="bbr"))
        np.testing.assert_allclose(plain, expected.reflection["cm"], atol=BILLBOARDS.glsl_abs)
    finally:
        for texture in (textures, traced, cube, uploaded):
            texture.release()


@pytest.mark.gl
@pytest.mark.slow
def test_raster_composites_the_bbr_variant_with_the_captured_billboards(gl_context, capsys, tmp_path):
    from ssrtruth.exr import load_trace

    out = tmp_path / "raster"
    code, _, err = _run(capsys, "raster", "mirror-sphere", "--size", "96x54", "--variant", "bbr", "--frames", "1",
                        "--billboard-resolution", "32", "-o", out)
    assert code == 0, err
    bbr = load_trace(out / "raster-ssr-screen.exr")[2]
    code, _, err = _run(capsys, "raster", "mirror-sphere", "--size", "96x54", "--variant", "cm", "--frames", "1",
                        "-o", tmp_path / "cm")
    assert code == 0, err
    cm = load_trace(tmp_path / "cm" / "raster-ssr-screen.exr")[2]
    names = [n for n in bbr if n.startswith("composite-bbr.")]
    assert len(names) == 3  # the variant's own layer: R, G, B
    # The billboards show in BBR, where CM alone would not.
    assert any(not np.array_equal(bbr[n], cm[n.replace("-bbr.", "-cm.")]) for n in names)
    # --billboards on a variant that reads none: one line, exit 2, nothing written.
    code, _, err = _run(capsys, "raster", "mirror-sphere", "--size", "32x18", "--billboards", "sphere-red",
                        "-o", tmp_path / "refused")
    assert code == 2 and "--billboards 'sphere-red': applies to the BBR variants (ssr+bbr, bbr), not ssr+pccm" in err
    assert not (tmp_path / "refused").exists()


def test_objects_that_touch_are_captured_apart_and_each_as_if_alone():
    # table-room's default billboards are the table's top and legs (whose ends meet the top) and three chair
    # backs: the top and a leg never share a scene (the top would be met at the very distance of the leg's
    # flush end), the legs and chairs, apart, do. Every billboard equals the capture of its object on its own,
    # bit for bit. (Measured with one scene of all eight at 48x48: 283 and 221 texels of the legs' 2,304 lost
    # their coverage, their rays meeting the top first; passing the other objects' surfaces instead changed
    # 1,939 texels' offsets of each outer leg at 128x128, by up to 0.29 m.)
    from ssrtruth.gt import load_scene, render_cubemap
    from ssrtruth.gt.billboards import _disjoint_groups, capture_billboards, choose_billboards
    from ssrtruth.billboards import quad_facing

    scene = load_scene("table-room")
    probe = render_cubemap(scene, resolution=8).probe
    names = choose_billboards(scene, probe=probe)
    assert "table-top" in names and "table-leg-1" in names
    shapes = scene.mitsuba.shapes()
    index = [scene.shape_names.index(n) for n in names]
    lo = np.array([np.array(shapes[k].bbox().min, float) for k in index])
    hi = np.array([np.array(shapes[k].bbox().max, float) for k in index])
    groups = _disjoint_groups([quad_facing(lo[i], hi[i], probe) for i in range(len(names))], lo, hi)
    group_of = {names[i]: g for g, members in enumerate(groups) for i in members}
    assert all(group_of["table-top"] != group_of[n] for n in names if n.startswith("table-leg"))
    assert 2 <= len(groups) < len(names)
    together = capture_billboards(scene, names, probe=probe, resolution=48)
    for i, name in enumerate(names):
        alone = capture_billboards(scene, [name], probe=probe, resolution=48)
        for part in ("color", "alpha", "offset"):
            np.testing.assert_array_equal(getattr(together, part)[i], getattr(alone, part)[0], err_msg=(name, part))
