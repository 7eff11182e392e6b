"""Report pictures and the HTML page, from a tiny real run of the mirror-sphere scene."""

from __future__ import annotations

import re

import numpy as np
import pytest
from PIL import Image

from ssrtruth import report
from ssrtruth.errors import CLASS_CODES, class_color

SIZE = (64, 36)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run(gt):
    from ssrtruth import errors, ssr

    loaded = gt.load_scene("mirror-sphere")
    gbuffer, truth, cubemap = gt.render(loaded, size=SIZE, cubemap_size=8)
    shared = {}
    methods, classes, layers = {}, {}, {}
    for method in ("screen", "view"):
        trace = ssr.trace(gbuffer, method=method)
        methods[method], classes[method], layers[method] = errors.compare(gbuffer, truth, trace, cubemap,
                                                                          shared=shared)
    return {"gbuffer": gbuffer, "truth": truth, "methods": methods, "classes": classes, "layers": layers}


def open_png(path):
    with open(path, "rb") as handle:
        assert handle.read(8) == PNG_SIGNATURE
    image = Image.open(path)
    image.load()
    assert image.format == "PNG"
    return image


def test_legend_entries_of_a_known_map():
    codes = np.array([[0, 51], [51, 10]], dtype=np.uint8)
    assert report.class_legend_entries(codes) == [
        "not reflective (1 px, 25.0 %)",
        "escaped / none (1 px, 25.0 %)",
        "visible / correct (2 px, 50.0 %)",
    ]
    with pytest.raises(ValueError, match="unknown class codes"):
        report.class_legend_entries(np.array([[0, 7]]))


def test_legend_lists_exactly_the_classes_present(run):
    classes = run["classes"]["screen"]
    present, counts = np.unique(classes.code, return_counts=True)
    entries = report.class_legend_entries(classes)
    assert len(entries) == len(present)
    for code, count, entry in zip(present, counts, entries):
        name = "not reflective" if code == 0 else " / ".join(CLASS_CODES[int(code)])
        assert entry.startswith(f"{name} ({count} px, ")
    absent = set(CLASS_CODES) - set(int(c) for c in present)
    for code in absent:
        assert not any(e.startswith(" / ".join(CLASS_CODES[code]) + " (") for e in entries)


def test_class_map_image_uses_class_colors(run):
    classes = run["classes"]["screen"]
    picture = report.class_map_image(classes)
    assert picture.shape == classes.code.shape + (3,) and picture.dtype == np.uint8
    for code in np.unique(classes.code):
        assert np.all(picture[classes.code == code] == class_color(int(code)))


def test_save_class_map_writes_png_to_the_given_path(run, tmp_path):
    path = tmp_path / "classes.tmp.png"
    report.save_class_map(path, run["classes"]["screen"], title="mirror-sphere <screen>")
    image = open_png(path)
    assert image.width > image.height >= 100  # the legend sits beside the image
    assert list(tmp_path.iterdir()) == [path]


def test_shared_error_scale(run):
    reflective = run["gbuffer"].reflective
    maps = run["layers"]["screen"]["error"]
    pooled = np.concatenate([m[reflective] for m in maps.values()])
    assert report.shared_error_scale(maps, reflective) == pytest.approx(float(np.percentile(pooled, 99)))
    zeros = {"a": np.zeros(reflective.shape, np.float32)}
    assert report.shared_error_scale(zeros, reflective) == 1e-6
    # Non-reflective pixels do not count.
    loud = np.where(reflective, 0.0, 1e6).astype(np.float32)
    assert report.shared_error_scale({"a": loud}, reflective) == 1e-6


def test_save_error_heatmap(run, tmp_path):
    reflective = run["gbuffer"].reflective
    error = run["layers"]["screen"]["error"]["ssr"]
    vmax = report.shared_error_scale(run["layers"]["screen"]["error"], reflective)
    path = tmp_path / "error.png"
    report.save_error_heatmap(path, error, reflective, vmax=vmax, title="error")
    image = open_png(path)
    assert image.width > image.height >= 100
    pixels = np.asarray(image.convert("RGB")).reshape(-1, 3)
    assert np.any(np.all(pixels == (217, 217, 217), axis=1))  # masked non-reflective pixels: light grey
    with pytest.raises(ValueError, match="vmax"):
        report.save_error_heatmap(path, error, reflective, vmax=0.0, title="error")
    with pytest.raises(ValueError, match="shape"):
        report.save_error_heatmap(path, error, reflective[:-1], vmax=vmax, title="error")


def test_save_panels(run, tmp_path):
    layers = run["layers"]["screen"]
    reflective = run["gbuffer"].reflective
    path = tmp_path / "panels.tmp.png"
    report.save_panels(path, truth=run["truth"].composite,
                       variants={v: layers["composite"][v] for v in ("ssr", "ssr+cm", "ssr+pccm")},
                       error=layers["error"]["ssr"], reflective=reflective, exposure=1.0,
                       vmax=report.shared_error_scale(layers["error"], reflective))
    image = open_png(path)
    assert image.width > 4 * image.height and image.height >= 100


def test_class_bar_chart_png(run):
    data = report.class_bar_chart_png(run["methods"])
    assert data.startswith(PNG_SIGNATURE)
    import io

    image = Image.open(io.BytesIO(data))
    assert image.format == "PNG" and image.width >= 200 and image.height >= 200
    # A method without metrics gets an empty bar instead of an error.
    assert report.class_bar_chart_png({"screen": run["methods"]["screen"], "dda": None}).startswith(PNG_SIGNATURE)


def make_report(run, scene="mirror-sphere", methods=None):
    camera = run["gbuffer"].camera
    return {"scene": scene, "view": "front", "size": list(SIZE),
            "camera": {"fov_y": camera.fov_y, "near": camera.near, "far": None},
            "versions": {"ssrtruth": "0.1.0", "mitsuba": None}, "created": "2025-01-02T03:04:05",
            "methods": run["methods"] if methods is None else methods}


def test_write_html(run, tmp_path):
    reflective = run["gbuffer"].reflective
    classes_path = tmp_path / "classes.tmp.png"
    report.save_class_map(classes_path, run["classes"]["screen"], title="screen")
    error_path = tmp_path / "error.png"
    report.save_error_heatmap(error_path, run["layers"]["screen"]["error"]["ssr"], reflective, vmax=1.0, title="e")
    # One file may appear under two captions: each caption is its own figure.
    images = {"class map <screen>": classes_path, "class map again": str(classes_path), "error & more": error_path}

    out = tmp_path / "report.html"
    report.write_html(out, make_report(run, scene="<b>x</b>"), images)
    text = out.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert "http://" not in text and "https://" not in text
    assert not re.search(r"""(src|href)\s*=\s*["'](?!data:)""", text)
    assert "<script" not in text and "<link" not in text
    assert text.count("data:image/png;base64,") == len(images) + 1  # + the bar chart
    assert "<b>x</b>" not in text and "&lt;b&gt;x&lt;/b&gt;" in text
    assert "class map &lt;screen&gt;" in text and "error &amp; more" in text
    for method, metrics in run["methods"].items():
        assert f"Method: {method}" in text
        for category, row in metrics["confusion"].items():
            for outcome, count in row.items():
                assert f"<td>{count} <span" in text, (method, category, outcome)
    assert "Screen-space vs view-space" in text
    assert "\u2013" in text  # None values (camera far, a version) render as a dash


def test_write_html_one_method_and_missing_values(run, tmp_path):
    out = tmp_path / "one.html"
    report.write_html(out, make_report(run, methods={"screen": run["methods"]["screen"], "view": None}), {})
    text = out.read_text(encoding="utf-8")
    assert "Screen-space vs view-space" not in text
    assert text.count("data:image/png;base64,") == 1
    empty = {"scene": None, "view": None, "size": None, "camera": None, "versions": None, "created": None,
             "methods": {}}
    report.write_html(tmp_path / "empty.html", empty, {})
    assert "data:image" not in (tmp_path / "empty.html").read_text(encoding="utf-8")
