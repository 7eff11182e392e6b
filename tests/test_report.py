"""Report pictures, the typed report and its HTML page, from a tiny real run of the mirror-sphere scene."""

from __future__ import annotations

import base64
import dataclasses
import io
import json
import re
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import markupsafe
import numpy as np
import pytest
from PIL import Image

from ssrtruth import figures, report
from ssrtruth.classes import CLASS_CODES, Outcome, class_color
from ssrtruth.errors import ORACLES
from ssrtruth.metrics import DisplayTransform, MethodMetrics, Report, ShadingSummary
from ssrtruth.vocabulary import FALLBACK_VARIANTS, VARIANTS

SIZE = (64, 36)
#: The render's shading metadata as ``ssrtruth render`` records it (the default options).
SHADING = {"samples": 16, "environment_lighting": False}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
CHROMIUM = Path("/usr/bin/chromium")


@pytest.fixture(scope="module")
def run(gt):
    """Both methods scored by :func:`ssrtruth.report.build_report`, as ``ssrtruth compare`` does."""
    from ssrtruth import ssr
    from ssrtruth.jobs import RenderDirectory
    from ssrtruth.outputs import ground_truth_metadata

    loaded = gt.load_scene("mirror-sphere")
    gbuffer, truth, cubemap = gt.render(loaded, size=SIZE, cubemap_size=8)
    traces = {method: (ssr.trace(gbuffer, method=method), {"blend": "fade", "blur": 0.0})
              for method in ("screen", "view")}
    inputs = RenderDirectory(directory=Path("."), gbuffer=gbuffer, truth=truth, cubemap=cubemap, traces=traces,
                             metadata=ground_truth_metadata(loaded, "front", truth=truth, shading=SHADING))
    scored = report.build_report(inputs)
    return {"gbuffer": gbuffer, "truth": truth, "cubemap": cubemap, "scored": scored, "report": scored.report,
            "methods": {m: r[0] for m, r in scored.results.items()},
            "classes": {m: r[1] for m, r in scored.results.items()},
            "layers": {m: r[2] for m, r in scored.results.items()}}


@pytest.fixture(scope="module")
def written(run, tmp_path_factory):
    """The report's files, as ``ssrtruth compare`` writes them."""
    from ssrtruth.outputs import write_report

    folder = tmp_path_factory.mktemp("report")
    assert write_report(folder, run["scored"]) == folder / "report.html"
    return folder


def open_png(path):
    with open(path, "rb") as handle:
        assert handle.read(8) == PNG_SIGNATURE
    image = Image.open(path)
    image.load()
    assert image.format == "PNG"
    return image


# ----------------------------------------------------------------- figures

def test_legend_entries_of_a_known_map():
    codes = np.array([[0, 51], [51, 10]], dtype=np.uint8)
    # Shares of the reflective pixels (the report's one denominator); not reflective: a count only.
    assert figures.class_legend_entries(codes) == [
        "not reflective (1 px)",
        "escaped / none: reason not recorded (1 px, 33.3 %)",
        "visible / correct (2 px, 66.7 %)",
    ]
    # By category, then the hits, each reason of none, and none without a reason last.
    codes = np.array([[50, 53, 56], [52, 51, 14]], dtype=np.uint8)
    assert [entry.split(" (")[0] for entry in figures.class_legend_entries(codes)] == [
        "escaped / none: offscreen", "visible / correct", "visible / wrong", "visible / none: budget",
        "visible / none: thickness", "visible / none: reason not recorded"]
    with pytest.raises(ValueError, match="unknown class codes"):
        figures.class_legend_entries(np.array([[0, 7]]))


def test_legend_lists_exactly_the_classes_present(run):
    classes = run["classes"]["screen"]
    present, counts = np.unique(classes.code, return_counts=True)
    entries = figures.class_legend_entries(classes)
    assert len(entries) == len(present)

    def name(code):
        if code == 0:
            return "not reflective"
        return f"{CLASS_CODES[code][0]} / {figures.outcome_label(Outcome(code % 10))}"

    reflective = int(np.count_nonzero(classes.code))
    for code, count in zip(present, counts):
        expected = f"{name(int(code))} ({count} px)" if code == 0 else \
            f"{name(int(code))} ({count} px, {figures.format_share(count / reflective)})"
        assert entries.count(expected) == 1
    absent = set(CLASS_CODES) - set(int(c) for c in present)
    for code in absent:
        assert not any(e.startswith(name(code) + " (") for e in entries)


def test_format_share_keeps_tiny_shares_visible():
    assert figures.format_share(0.5) == "50.0 %"
    assert figures.format_share(0.0001) == "<0.1 %"
    assert figures.format_share(0.0) == "0.0 %"


def test_class_map_image_uses_class_colors(run):
    classes = run["classes"]["screen"]
    picture = figures.class_map_image(classes)
    assert picture.shape == classes.code.shape + (3,) and picture.dtype == np.uint8
    for code in np.unique(classes.code):
        assert np.all(picture[classes.code == code] == class_color(int(code)))


def test_save_class_map_writes_png_to_the_given_path(run, tmp_path):
    path = tmp_path / "classes.tmp.png"
    figures.save_class_map(path, run["classes"]["screen"], title="mirror-sphere <screen>")
    image = open_png(path)
    assert image.width > image.height >= 100  # the legend sits beside the image
    assert list(tmp_path.iterdir()) == [path]
    # Over the dimmed composite: the figure changes (the non-reflective pixels are no longer grey).
    background = figures.dimmed_image(figures.display_image(run["truth"].composite, exposure=1.0))
    over = tmp_path / "over.png"
    figures.save_class_map(over, run["classes"]["screen"], title="screen", background=background)
    assert not np.array_equal(np.asarray(open_png(over)), np.asarray(image))


def test_shared_error_scale(run):
    reflective = run["gbuffer"].reflective
    maps = run["layers"]["screen"]["error"]
    pooled = np.concatenate([m[reflective] for m in maps.values()])
    assert figures.shared_error_scale(maps, reflective) == pytest.approx(float(np.percentile(pooled, 99)))
    zeros = {"a": np.zeros(reflective.shape, np.float32)}
    assert figures.shared_error_scale(zeros, reflective) == 1e-6
    # Non-reflective pixels do not count.
    loud = np.where(reflective, 0.0, 1e6).astype(np.float32)
    assert figures.shared_error_scale({"a": loud}, reflective) == 1e-6


def test_save_error_heatmap(run, tmp_path):
    reflective = run["gbuffer"].reflective
    error = run["layers"]["screen"]["error"]["ssr"]
    vmax = figures.shared_error_scale(run["layers"]["screen"]["error"], reflective)
    path = tmp_path / "error.png"
    figures.save_error_heatmap(path, error, reflective, vmax=vmax, title="error")
    image = open_png(path)
    assert image.width > image.height >= 100
    pixels = np.asarray(image.convert("RGB")).reshape(-1, 3)
    assert np.any(np.all(pixels == (217, 217, 217), axis=1))  # masked non-reflective pixels: light grey
    with pytest.raises(ValueError, match="vmax"):
        figures.save_error_heatmap(path, error, reflective, vmax=0.0, title="error")
    with pytest.raises(ValueError, match="shape"):
        figures.save_error_heatmap(path, error, reflective[:-1], vmax=vmax, title="error")


def test_save_panels_at_the_render_s_resolution(run, tmp_path):
    layers = run["layers"]["screen"]
    reflective = run["gbuffer"].reflective
    path = tmp_path / "panels.tmp.png"
    variants = {v: layers["composite"][v] for v, variant in VARIANTS.items() if variant.uses_ssr}
    vmax = figures.shared_error_scale(layers["error"], reflective)
    figures.save_panels(path, truth=run["truth"].composite, variants=variants, error=layers["error"]["ssr"],
                        reflective=reflective, exposure=1.0, vmax=vmax)
    image = np.asarray(open_png(path).convert("RGB"))
    width, height = SIZE
    gap = figures.PANEL_GAP
    # truth, one panel per SSR variant, the error heatmap
    assert image.shape == (height, (len(variants) + 2) * width + (len(variants) + 1) * gap, 3)
    pictures = [run["truth"].composite, *variants.values()]
    for k, picture in enumerate(pictures):
        assert np.array_equal(image[:, k * (width + gap):k * (width + gap) + width],
                              figures.display_image(picture, exposure=1.0))
        assert np.all(image[:, k * (width + gap) + width:(k + 1) * (width + gap)] == 255)  # the white gaps
    assert np.array_equal(image[:, len(pictures) * (width + gap):],
                          figures.error_image(layers["error"]["ssr"], reflective, vmax=vmax))


def test_class_bar_chart_png(run):
    data = figures.class_bar_chart_png(run["methods"])
    assert data.startswith(PNG_SIGNATURE)
    image = Image.open(io.BytesIO(data))
    assert image.format == "PNG" and image.width >= 200 and image.height >= 200
    # report.json's dicts draw the same chart.
    assert figures.class_bar_chart_png({m: v.to_dict() for m, v in run["methods"].items()}) == data
    # A method without metrics gets an empty bar instead of an error.
    assert figures.class_bar_chart_png({"screen": run["methods"]["screen"], "dda": None}).startswith(PNG_SIGNATURE)


def test_class_colours_stay_apart():
    """Every two classes classify can produce (correct on visible pixels, and occluded ones with a second
    layer), and the legend's grey of non-reflective pixels, are at least 9.5 CIEDE2000 apart (measured
    minimum 9.8: escaped / wrong against escaped / none: unknown); the old palette's offscreen / wrong and
    occluded / wrong were 2.6."""
    import itertools

    from skimage.color import deltaE_ciede2000, rgb2lab

    from ssrtruth.categories import Category

    # Correct is possible on visible pixels and, with a second depth layer, occluded ones (nearest other
    # class to occluded / correct: visible / correct at 14.7, measured).
    codes = [0] + [c for c in CLASS_CODES if Outcome(c % 10) != Outcome.CORRECT
                   or c // 10 in (Category.VISIBLE, Category.OCCLUDED)]
    lab = {c: rgb2lab(np.array(class_color(c), float).reshape(1, 1, 3) / 255.0)[0, 0] for c in codes}
    distance = min(float(deltaE_ciede2000(lab[a], lab[b])) for a, b in itertools.combinations(codes, 2))
    assert distance >= 9.5
    assert len({class_color(c) for c in (0, *CLASS_CODES)}) == len(CLASS_CODES) + 1


def test_display_image_is_the_tone_map_in_8_bits(run):
    from ssrtruth.images import to_uint8, tonemap

    radiance = np.concatenate([run["truth"].composite,
                               np.array([np.nan, np.inf, -1.0, 0.0031308, 2.0, 0.5], np.float32)
                               .reshape(1, 2, 3).repeat(SIZE[0] // 2, axis=1)], axis=0)
    for exposure in (1.0, 3.7):
        shown = figures.display_image(radiance, exposure=exposure).astype(int)
        expected = to_uint8(tonemap(radiance, exposure=exposure)).astype(int)
        # The look-up table's 65536 levels: one code at most, where a value sits on a rounding boundary.
        assert np.abs(shown - expected).max() <= 1 and np.mean(shown != expected) < 0.01


def test_png_bytes_decode_to_the_same_pixels(run):
    rgb = figures.display_image(run["truth"].composite, exposure=1.0)
    for image in (rgb, rgb[..., 1], rgb[:1, :1], np.zeros((3, 1, 3), np.uint8)):
        data = figures.png_bytes(image)
        assert data.startswith(PNG_SIGNATURE)
        decoded = Image.open(io.BytesIO(data))
        assert np.array_equal(np.asarray(decoded), image)
    with pytest.raises(ValueError, match="uint8"):
        figures.png_bytes(rgb.astype(np.float32))
    with pytest.raises(ValueError, match="at least 1 x 1"):
        figures.png_bytes(np.zeros((0, 4, 3), np.uint8))


def test_error_image_colours_and_masks():
    from matplotlib import colormaps

    # The table in figures is matplotlib's magma, 8 bits.
    magma = np.rint(colormaps["magma"](np.linspace(0.0, 1.0, 256))[:, :3] * 255.0).astype(int)
    assert figures.error_scale_colors() == ["#{:02x}{:02x}{:02x}".format(*rgb) for rgb in magma.tolist()]
    error = np.array([[0.0, 0.5, 1.0, 7.0, np.nan, 0.3]], np.float32)
    reflective = np.array([[True, True, True, True, True, False]])
    image = figures.error_image(error, reflective, vmax=1.0)
    colours = figures.error_scale_colors()
    as_hex = ["#{:02x}{:02x}{:02x}".format(*pixel) for pixel in image[0].tolist()]
    assert as_hex[0] == colours[0] and as_hex[1] == colours[128] and as_hex[2] == colours[255]
    assert as_hex[3] == colours[255]  # saturates
    assert image[0, 4].tolist() == image[0, 5].tolist() == [217, 217, 217]  # not finite, not reflective
    with pytest.raises(ValueError, match="vmax"):
        figures.error_image(error, reflective, vmax=float("nan"))


def test_class_map_over_the_dimmed_composite(run):
    classes = run["classes"]["screen"]
    shown = figures.display_image(run["truth"].composite, exposure=1.0)
    background = figures.dimmed_image(shown)
    # Dimmed: a third of the contrast, so the classes stand out.
    assert np.ptp(background.astype(int)) <= 0.36 * np.ptp(shown.astype(int)) + 1
    picture = figures.class_overlay_image(classes, background)
    reflective = classes.code != 0
    assert np.array_equal(picture[~reflective], background[~reflective])
    for code in np.unique(classes.code[reflective]):
        assert np.all(picture[classes.code == code] == class_color(int(code)))
    with pytest.raises(ValueError, match="background"):
        figures.class_overlay_image(classes, background[:-1])


def test_the_viewer_data_reads_back(run):
    from ssrtruth import viewer

    scored = run["scored"]
    packed = viewer.pack_viewer(scored)
    reflective = run["gbuffer"].reflective
    assert (packed["width"], packed["height"]) == SIZE
    blobs = packed["blobs"]
    assert np.array_equal(viewer.unpack_array(blobs[packed["reflective"]]).astype(bool), reflective.ravel())
    # cm and pccm do not depend on the method: stored once.
    methods = packed["methods"]
    assert methods["screen"]["errors"]["cm"] == methods["view"]["errors"]["cm"]
    assert methods["screen"]["errors"]["ssr"] != methods["view"]["errors"]["ssr"]
    for method, entry in methods.items():
        trace = scored.traces[method]
        assert np.array_equal(viewer.unpack_array(blobs[entry["code"]]), run["classes"][method].code.ravel())
        assert np.array_equal(viewer.unpack_array(blobs[entry["steps"]]), trace.steps[reflective])
        hits = viewer.unpack_array(blobs[entry["ssr_hit"]]).reshape(-1, 2)
        hit = trace.hit[reflective]
        assert np.array_equal(hits[hit], np.floor(trace.hit_pixel[reflective][hit]).astype(np.int16))
        assert np.all(hits[~hit] == viewer.NO_PIXEL)
        for name in VARIANTS:
            expected = run["layers"][method]["error"][name][reflective]
            back = viewer.unpack_array(blobs[entry["errors"][name]])
            # 12 significant bits: relative rounding at most 2**-12.
            assert np.allclose(back, expected, rtol=2.0 ** -12, atol=0.0)


def test_quantize_error_keeps_12_bits_and_special_values():
    from ssrtruth.viewer import ERROR_SIGNIFICANT_BITS, quantize_error

    values = np.array([0.0, 1.0, 1.0 + 2.0 ** -13, 3.14159, 1e-30, 3.4e38, np.inf, np.nan, -2.5], np.float32)
    rounded = quantize_error(values)
    assert ERROR_SIGNIFICANT_BITS == 12
    assert np.all(rounded.view(np.uint32)[np.isfinite(values)] & 0xFFF == 0)
    finite = np.isfinite(values)
    assert np.allclose(rounded[finite], values[finite], rtol=2.0 ** -12, atol=0.0)
    assert np.isinf(rounded[6]) and np.isnan(rounded[7])


# ----------------------------------------------------------------- the typed report

def test_report_json_is_the_reports_to_dict_and_reads_back(run, written):
    scored_report = run["report"]
    text = (written / "report.json").read_text()
    data = json.loads(text)
    assert list(data) == ["scene", "view", "scene_file", "size", "camera", "mirror", "versions", "created", "warnings",
                          "shading", "cubemap", "billboards", "display_transform", "methods", "roughness", "defaults",
                          "error_scale", "files"]
    assert list(data["methods"]["screen"]) == [
        "method", "params", "tolerance", "blend", "blur", "display_transform", "counts", "shares", "confusion",
        "correct_share_of_visible", "wrong_share", "reflection_error", "noise_floor", "recovered", "composite",
        "steps", "seconds"]
    assert data["shading"] == SHADING
    cubemap = run["cubemap"]
    assert data["cubemap"] == {"size": 8, "probe": cubemap.probe.tolist(), "proxy_min": cubemap.proxy_min.tolist(),
                               "proxy_max": cubemap.proxy_max.tolist()}
    assert data["warnings"] == report.setting_warnings(run["gbuffer"], cubemap, scored_report.methods)
    exposure = run["scored"].exposure
    assert data["display_transform"] == {"exposure": exposure, "encoding": "sRGB", "clip": [0.0, 1.0]}
    assert scored_report.display_transform == DisplayTransform(exposure=exposure)
    assert scored_report.shading == ShadingSummary(samples=16, environment_lighting=False)
    assert all(m["display_transform"] == data["display_transform"] for m in data["methods"].values())
    assert data == scored_report.to_dict()
    back = Report.from_dict(data)
    assert back == scored_report
    assert json.dumps(back.to_dict(), indent=1) == text
    # Every file the report names, and besides them only the publish manifest (ssrtruth.atomic).
    from ssrtruth import atomic

    assert data["files"] == sorted(p.name for p in written.iterdir() if p.name != getattr(atomic, "MANIFEST", None))


def test_method_metrics_read_back_and_keep_units(run):
    for method, metrics in run["methods"].items():
        data = metrics.to_dict()
        assert MethodMetrics.from_dict(json.loads(json.dumps(data))) == metrics
        assert metrics.method == method and metrics.counts.reflective == int(run["gbuffer"].reflective.sum())
        assert list(metrics.reflection_error) == list(VARIANTS) + list(ORACLES)
        assert list(metrics.composite) == list(VARIANTS)
        assert list(metrics.recovered) == list(FALLBACK_VARIANTS)
        assert metrics.reflection_error["ssr"].all.pixels == metrics.counts.reflective
        assert metrics.composite["ssr"].ssim is not None and 0 <= metrics.composite["ssr"].flip <= 1
        assert metrics.steps.max >= metrics.steps.p99 >= metrics.steps.p50 > 0
    # to_dict gives copies: changing them leaves the metrics as they were.
    data = run["methods"]["screen"].to_dict()
    data["confusion"]["visible"]["correct"] = -1
    assert run["methods"]["screen"].confusion["visible"]["correct"] >= 0


def test_composite_ssim_is_the_mean_of_the_map_over_reflective_pixels(run):
    from skimage.metrics import structural_similarity

    from ssrtruth.images import tonemap

    reflective, truth = run["gbuffer"].reflective, run["truth"]
    for method, metrics in run["methods"].items():
        exposure = metrics.display_transform.exposure
        reference = tonemap(truth.composite, exposure=exposure).astype(np.float32)
        for variant in ("ssr", "ssr+pccm"):
            test = tonemap(run["layers"][method]["composite"][variant], exposure=exposure).astype(np.float32)
            _, ssim_map = structural_similarity(reference, test, data_range=1.0, channel_axis=-1, full=True)
            # The module crops to the reflective pixels' box plus 8 px: the 7 x 7 windows there are the
            # same; float32 filters of other sizes round differently (measured below 1e-6).
            assert metrics.composite[variant].ssim == pytest.approx(float(ssim_map[reflective].mean()), abs=1e-5)
            assert metrics.composite[variant].ssim < structural_similarity(reference, test, data_range=1.0,
                                                                           channel_axis=-1)


def test_reports_of_older_files_read_without_warnings_cubemap_or_fallback(run):
    data = run["report"].to_dict()
    del data["warnings"], data["cubemap"]
    back = Report.from_dict(data)
    assert back.warnings == [] and back.cubemap is None and "cubemap" not in back.to_dict()
    assert back.to_dict()["warnings"] == []
    assert all(m.fallback is None and "fallback" not in m.to_dict() for m in back.methods.values())


def test_the_trace_s_fallback_reaches_the_metrics_and_the_page(run, tmp_path):
    from ssrtruth.jobs import RenderDirectory

    inputs = RenderDirectory(directory=Path("."), gbuffer=run["gbuffer"], truth=run["truth"], cubemap=run["cubemap"],
                             traces={"screen": (_trace_of(run), {"blend": "binary", "blur": 0.5,
                                                                 "fallback": "none"})},
                             metadata={"scene": "mirror-sphere", "view": "front"})
    scored = report.build_report(inputs, perceptual=False)
    metrics = scored.report.methods["screen"]
    assert (metrics.fallback, metrics.blend, metrics.blur) == ("none", "binary", 0.5)
    data = metrics.to_dict()
    assert list(data)[:6] == ["method", "params", "tolerance", "blend", "blur", "fallback"]
    assert MethodMetrics.from_dict(json.loads(json.dumps(data))) == metrics
    out = tmp_path / "report.html"
    report.write_html(out, scored.report, {})
    text = out.read_text(encoding="utf-8")
    assert "fallback = none; blend = binary; blur = 0.5" in text
    assert '<tr><th scope="row">cubemap</th><td>8 texels per face, probe (' in text


def _trace_of(run):
    from ssrtruth import ssr

    return ssr.trace(run["gbuffer"], method="screen")


def test_warnings_come_first_on_the_page(run, tmp_path):
    lines = ["screen: the step budget (--max-steps 4) ended 90.0 % of rays on screen; raise it or use auto",
             "a <b>hostile</b> & warning"]
    out = tmp_path / "report.html"
    report.write_html(out, dataclasses.replace(run["report"], warnings=lines), {})
    text = out.read_text(encoding="utf-8")
    box = text.index('<section class="warnings" role="alert"><h2>Warnings</h2>')
    assert text.index("<h1>") < box < text.index('<table class="meta">')
    for line in lines:
        assert f"<li>{markupsafe.escape(line)}</li>" in text
    out_none = tmp_path / "none.html"
    report.write_html(out_none, dataclasses.replace(run["report"], warnings=[]), {})
    assert 'class="warnings"' not in out_none.read_text(encoding="utf-8")


def test_reports_without_shading_metadata_omit_it(run):
    data = run["report"].to_dict()
    del data["shading"]
    back = Report.from_dict(data)
    assert back.shading is None and "shading" not in back.to_dict()


def test_from_dict_names_what_is_missing(run):
    data = run["report"].to_dict()
    del data["methods"]["view"]["steps"]["p99"]
    with pytest.raises(ValueError, match="step statistics: missing 'p99'"):
        Report.from_dict(data)
    with pytest.raises(ValueError, match="report: expected a mapping, got list"):
        Report.from_dict([])


def test_testing_helpers_take_the_typed_report(run):
    from ssrtruth.testing import Bound, check_bounds, metric_value

    typed = run["report"]
    bounds = [Bound("correct_share_of_visible", minimum=2.0), Bound("steps.mean", maximum=1e9)]
    failures = check_bounds(typed, bounds, method="view")
    assert failures == check_bounds(typed.to_dict(), bounds, method="view") and len(failures) == 1
    assert metric_value(typed.methods["screen"], "steps.mean") == typed.methods["screen"].steps.mean


# ----------------------------------------------------------------- the HTML page

def make_report(run, scene="mirror-sphere", methods=None):
    """A hand-made report dict with missing values (camera far, a version)."""
    camera = run["gbuffer"].camera
    methods = {m: v.to_dict() for m, v in run["methods"].items()} if methods is None else methods
    return {"scene": scene, "view": "front", "size": list(SIZE),
            "camera": {"fov_y": camera.fov_y, "near": camera.near, "far": None},
            "versions": {"ssrtruth": "0.1.0", "mitsuba": None}, "created": "2025-01-02T03:04:05",
            "methods": methods}


def test_write_html(run, tmp_path):
    reflective = run["gbuffer"].reflective
    classes_path = tmp_path / "classes.tmp.png"
    figures.save_class_map(classes_path, run["classes"]["screen"], title="screen")
    error_path = tmp_path / "error.png"
    figures.save_error_heatmap(error_path, run["layers"]["screen"]["error"]["ssr"], reflective, vmax=1.0, title="e")
    # One file may appear under two captions: each caption is its own figure.
    images = {"class map <screen>": classes_path, "class map again": str(classes_path), "error & more": error_path}

    out = tmp_path / "report.html"
    report.write_html(out, make_report(run, scene="<b>x</b>"), images)
    text = out.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert "http://" not in text and "https://" not in text
    assert not re.search(r"""(src|href)\s*=\s*["'](?!data:)""", text)
    assert "<script" not in text and "<link" not in text  # no pictures, no viewer: no script at all
    assert text.count("data:image/png;base64,") == len(images)
    assert "<b>x</b>" not in text and "&lt;b&gt;x&lt;/b&gt;" in text
    assert "class map &lt;screen&gt;" in text and "error &amp; more" in text
    for method, metrics in run["methods"].items():
        assert f"Method: {method}" in text
        for category, row in metrics.confusion.items():
            for outcome, count in row.items():
                assert f"<td>{count} <span" in text, (method, category, outcome)
    assert '<section class="comparison"><h2>Methods compared: screen vs view</h2>' in text
    for note in (report.ORACLE_NOTE, report.NOISE_FLOOR_NOTE, report.SHADING_NOTE, report.DISPLAY_NOTE):
        assert str(markupsafe.escape(note)) in text
    assert "<th>view \u2212 screen</th>" in text
    assert "\u2013" in text  # None values (camera far, a version) render as a dash


def test_typed_report_renders_like_its_dict(run, tmp_path):
    typed, from_dict = tmp_path / "typed.html", tmp_path / "dict.html"
    report.write_html(typed, run["report"], {})
    report.write_html(from_dict, run["report"].to_dict(), {})
    assert typed.read_text(encoding="utf-8") == from_dict.read_text(encoding="utf-8")


def test_every_variant_label_of_the_vocabulary_is_shown(run, tmp_path):
    out = tmp_path / "report.html"
    report.write_html(out, run["report"], {})
    text = out.read_text(encoding="utf-8")
    for variant in VARIANTS.values():
        # A row of the reflection-error and composite tables of each method.
        assert text.count(f'<th scope="row">{markupsafe.escape(variant.label)}</th>') >= 2 * len(run["methods"])
    for name in FALLBACK_VARIANTS:
        assert f'<th scope="row">{markupsafe.escape(VARIANTS[name].label)}</th><td>' in text


def _tiny_png(folder: Path) -> Path:
    path = folder / "tiny.png"
    Image.new("RGB", (4, 4), (200, 30, 30)).save(path)
    return path


def test_html_is_autoescaped(run, tmp_path):
    hostile = "<script>alert('x')</script>"
    out = tmp_path / "report.html"
    report.write_html(out, dataclasses.replace(run["report"], scene=hostile, versions={hostile: hostile}),
                      {hostile: _tiny_png(tmp_path)})
    text = out.read_text(encoding="utf-8")
    assert "<script" not in text
    assert text.count(str(markupsafe.escape(hostile))) >= 5  # title, heading, meta table, versions, figure


def test_write_html_one_method_and_missing_values(run, tmp_path):
    out = tmp_path / "one.html"
    report.write_html(out, make_report(run, methods={"screen": run["methods"]["screen"].to_dict(), "view": None}), {})
    text = out.read_text(encoding="utf-8")
    assert 'class="comparison"' not in text
    assert "No metrics (\u2013)" in text
    assert "data:image" not in text
    empty = {"scene": None, "view": None, "size": None, "camera": None, "versions": None, "created": None,
             "methods": {}}
    report.write_html(tmp_path / "empty.html", empty, {})
    text = (tmp_path / "empty.html").read_text(encoding="utf-8")
    assert "data:image" not in text and "No SSR method measured" in text


def test_the_lead_sentence_states_report_json_s_numbers(run, written):
    data = json.loads((written / "report.json").read_text())
    text = (written / "report.html").read_text(encoding="utf-8")
    for method, metrics in data["methods"].items():
        sentence = report.lead_sentence(method, metrics)
        assert sentence == report.lead_sentence(method, run["methods"][method])  # typed or dict, the same
        share = figures.format_share
        category, recovered = metrics["shares"]["category"], metrics["recovered"]["ssr+pccm"]
        expected = (f"{method} finds {share(metrics['correct_share_of_visible'])} of visible reflections; "
                    f"{share(category['escaped'] + category['offscreen'])} of reflective pixels are off-screen "
                    "or escaped")
        assert sentence.startswith(expected), sentence
        if category["escaped"] > 0:
            assert f"SSR + PCCM recovers {share(recovered['escaped'])} of the escaped error" in sentence
        assert sentence.endswith(f"; {share(metrics['wrong_share'])} of reflective pixels get a wrong hit.")
        # On the page, in the lead, before any table.
        line = f'<li data-method="{method}">{markupsafe.escape(sentence)}</li>'
        assert line in text and text.index(line) < text.index("<table")
    # Missing values leave their clause out instead of printing a dash.
    assert report.lead_sentence("x", {"correct_share_of_visible": None, "wrong_share": 0.25}) == \
        "x has no visible reflection to find; 25.0 % of reflective pixels get a wrong hit."


def test_one_denominator_units_in_values_and_integers_as_integers(run, written):
    text = (written / "report.html").read_text(encoding="utf-8")
    data = json.loads((written / "report.json").read_text())
    for method, metrics in data["methods"].items():
        total = metrics["counts"]["reflective"]
        for code, (category, outcome) in CLASS_CODES.items():
            count = metrics["confusion"][category][outcome]
            if count:
                # The class map's legend: pixels and their share of the reflective pixels.
                legend = (f'<th scope="row">{figures.class_name(code)}</th><td>{count} px</td>'
                          f"<td>{markupsafe.escape(figures.format_share(count / total))}</td>")
                assert legend in text, legend
                # The confusion table: the same denominator.
                assert f"<td>{count} <span class=\"share\">({markupsafe.escape(figures.format_share(count / total))})" \
                    in text
        p99 = metrics["steps"]["p99"]
        shown_p99 = str(int(p99)) if float(p99).is_integer() else f"{p99:.1f}"
        assert f" / {shown_p99}</td></tr>" in text
    assert "share of image" not in text
    # The comparison's PSNR carries its unit in the values, not in the label.
    psnr = {m: v["composite"]["ssr+pccm"]["psnr"] for m, v in data["methods"].items()}
    assert f"<td>{psnr['screen']:.2f} dB</td>" in text and "(dB)" not in text
    p99 = [data["methods"][m]["steps"]["p99"] for m in ("screen", "view")]
    if all(float(v).is_integer() for v in p99):
        assert f"<td>{int(p99[1] - p99[0]):+d}</td>" in text
    assert (report._change(713.0, 264.0, "steps"), report._change(367.5, 109.0, "steps")) == ("-449", "-258.5")
    assert report._change(12.14, 12.09, "psnr") == "-0.05 dB"


def test_the_full_page_is_self_contained_and_escaped(run, tmp_path):
    from ssrtruth.outputs import write_report

    hostile = "<script>alert('x')</script>"
    scored = dataclasses.replace(run["scored"], report=dataclasses.replace(run["report"], scene=hostile))
    write_report(tmp_path, scored)
    text = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert hostile not in text and str(markupsafe.escape(hostile)) in text
    # Our three scripts: the viewer's configuration, its data and its code; nothing fetched.
    assert text.count("<script") == 3
    assert not re.search(r"""(src|href)\s*=\s*["'](?!data:)""", text)
    assert "http://" not in text and "https://" not in text
    # Every picture is embedded once: the class map, the panels and one error heatmap per variant, per method.
    assert text.count("data:image/png;base64,") == (2 + len(VARIANTS)) * len(run["methods"])


@pytest.mark.slow
def test_the_page_at_720p_stays_small(gt, tmp_path):
    """The page at 1280 x 720 with both methods: at most 15 MB. Measured 12.9 MB on the mirror-sphere
    (58 % of the pixels reflective, so most of the viewer's data); its per-pixel data 7.4 MB of it."""
    from ssrtruth import ssr
    from ssrtruth.jobs import RenderDirectory
    from ssrtruth.outputs import ground_truth_metadata, write_report

    loaded = gt.load_scene("mirror-sphere")
    gbuffer, truth, cubemap = gt.render(loaded, size=(1280, 720), cubemap_size=32)
    traces = {m: (ssr.trace(gbuffer, method=m), {}) for m in ("screen", "view")}
    inputs = RenderDirectory(directory=Path("."), gbuffer=gbuffer, truth=truth, cubemap=cubemap, traces=traces,
                             metadata=ground_truth_metadata(loaded, "front", truth=truth))
    write_report(tmp_path, report.build_report(inputs, perceptual=False))
    size = (tmp_path / "report.html").stat().st_size
    assert size <= 15e6, f"{size / 1e6:.1f} MB"


# ----------------------------------------------------------------- in a browser

class _Page(HTMLParser):
    """Tables, captions, headings and images of a (dumped) page."""

    def __init__(self):
        super().__init__()
        self.tables, self.images, self._open = 0, [], None
        self.texts = {"caption": [], "h2": [], "figcaption": [], "th": []}

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self.tables += 1
        elif tag == "img":
            self.images.append(dict(attrs))
        elif tag in self.texts:
            self._open = tag
            self.texts[tag].append("")

    def handle_endtag(self, tag):
        if tag == self._open:
            self._open = None

    def handle_data(self, data):
        if self._open:
            self.texts[self._open][-1] += data


def _chromium(profile: Path, *arguments: str) -> subprocess.CompletedProcess:
    command = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               f"--user-data-dir={profile}", *arguments]
    return subprocess.run(command, capture_output=True, text=True, timeout=180, check=True)


@pytest.mark.browser
@pytest.mark.skipif(not CHROMIUM.is_file(), reason=f"no headless browser: {CHROMIUM} not found "
                                                    "(apt-get install chromium)")
def test_the_page_in_a_browser(run, written, tmp_path):
    page = (written / "report.html").as_uri()
    dumped = _chromium(tmp_path / "profile", "--dump-dom", page).stdout
    dom = _Page()
    dom.feed(dumped)
    methods = run["report"].methods
    # The meta table, the two scene tables, a legend and eight per method, and the comparison.
    assert dom.tables == 1 + 2 + (1 + 8) * len(methods) + 1
    # The confusion's columns: none by reason and in all; the oracle and noise-floor rows.
    headers = dom.texts["th"]
    for column in ("correct", "wrong", "none: budget", "none: offscreen", "none: end", "none: thickness",
                   "none"):
        assert headers.count(column) == len(methods), column
    assert "none: reason not recorded" not in headers  # every march records why it ended
    for row in (*report.ORACLE_LABELS.values(), "noise floor"):
        assert headers.count(row) >= 2 * len(methods), row  # the per-category and per-class tables
    assert "shading" in headers and "display transform" in headers
    assert dom.texts["caption"].count("Summary") == len(methods)
    assert "The thesis's comparison, measured on this view" in dom.texts["caption"]
    warned = ["Warnings"] if run["report"].warnings else []
    # The answer first, the tables below.
    assert dom.texts["h2"] == [*warned, "The answer", "Run", "Scene", *(f"Method: {m}" for m in methods),
                               "Classes per method", "Methods compared: screen vs view", "Error heatmaps"]
    assert sum("at the render's resolution (64 \u00d7 36 px" in c for c in dom.texts["figcaption"]) == len(methods)
    # Every image is embedded and decodes at the render's resolution: per method the panels (truth and
    # the five variants), the class map and one heatmap per variant.
    assert len(dom.images) == len(methods) * (2 + len(VARIANTS))
    width, height = SIZE
    for image in dom.images:
        header, _, payload = image["src"].partition(",")
        assert header == "data:image/png;base64"
        decoded = Image.open(io.BytesIO(base64.b64decode(payload)))
        decoded.load()
        assert decoded.height == height
        assert decoded.width in (width, len(VARIANTS) * (width + figures.PANEL_GAP) + width)

    shot = tmp_path / "page.png"
    _chromium(tmp_path / "profile", "--hide-scrollbars", "--window-size=1280,12000", f"--screenshot={shot}", page)
    pixels = np.asarray(Image.open(shot).convert("RGB"))
    drawn = np.nonzero((pixels != 255).any(axis=(1, 2)))[0]
    assert drawn.size and drawn.max() - drawn.min() > 5000  # tables and 14 pictures, not a blank or broken page
    # The pictures are drawn: each class colour of the screen's class map appears (map, legend, bar chart).
    packed = np.unique((pixels[..., 0].astype(np.uint32) << 16) | (pixels[..., 1].astype(np.uint32) << 8)
                       | pixels[..., 2])
    for code in np.unique(run["classes"]["screen"].code):
        red, green, blue = class_color(int(code))
        assert (red << 16 | green << 8 | blue) in packed, code
