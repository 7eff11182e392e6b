"""The report's scene section: the loader's defaults (from the ground truth's
metadata) and the reflective surfaces' roughness, with the plain statement that
the truth stays the exact mirror ray on glossy surfaces."""

from __future__ import annotations

import markupsafe
import numpy as np
import pytest
from material_scene import BALL_ALPHA, FLOOR_ALPHA, write_material_scene

from ssrtruth import report
from ssrtruth.metrics import SceneSummary
from ssrtruth.outputs import ground_truth_metadata

SIZE = (64, 36)


@pytest.fixture(scope="module")
def glossy(gt, tmp_path_factory):
    scene = gt.load_scene(write_material_scene(tmp_path_factory.mktemp("glossy")))
    gbuffer, _ = gt.render_views(scene, view="front", size=SIZE)
    return scene, gbuffer


def minimal_report(**extra):
    return dict({"scene": "s", "view": "v", "size": list(SIZE), "camera": None, "versions": None,
                 "created": None, "methods": {}}, **extra)


def test_roughness_summary_counts_glossy_pixels_and_their_range(glossy):
    scene, gbuffer = glossy
    summary = report.scene_summary(gbuffer, ground_truth_metadata(scene, "front"))
    rough = summary.roughness
    names = scene.shape_names
    pixels = {n: int(np.count_nonzero(gbuffer.reflective & (gbuffer.shape_id == names.index(n)))) for n in names}
    assert rough.reflective == int(gbuffer.reflective.sum()) == pixels["floor"] + pixels["ball"] + pixels["glass"]
    assert rough.glossy == pixels["floor"] + pixels["ball"] and rough.mirror == pixels["glass"]
    assert rough.glossy_share == pytest.approx(rough.glossy / rough.reflective)
    assert rough.min == pytest.approx(FLOOR_ALPHA) and rough.max == pytest.approx(BALL_ALPHA)
    by_shape = {entry.shape: entry for entry in rough.shapes}
    assert set(by_shape) == {"floor", "ball", "glass"}
    assert by_shape["ball"].roughness == pytest.approx(BALL_ALPHA) and by_shape["glass"].roughness == 0
    assert [e.pixels for e in rough.shapes] == sorted((e.pixels for e in rough.shapes), reverse=True)
    assert summary.defaults == []  # a Mitsuba XML scene states everything
    assert SceneSummary.from_dict(summary.to_dict()) == summary


def test_html_shows_roughness_and_says_which_truth_it_is(glossy, tmp_path):
    scene, gbuffer = glossy
    summary = report.scene_summary(gbuffer, ground_truth_metadata(scene, "front"))
    out = tmp_path / "report.html"
    report.write_html(out, minimal_report(**summary.to_dict()), {})
    text = out.read_text(encoding="utf-8")
    assert "Reflective surfaces and roughness" in text
    # A report without a shading record of the glossy truth: the mirror-ray note.
    assert markupsafe.escape(report.MIRROR_TRUTH_NOTE) in text and 'class="note glossy"' in text
    assert f"<td>{summary.roughness.glossy} <span" in text
    assert f"{FLOOR_ALPHA:.3g} / " in text and f" / {BALL_ALPHA:.3g}" in text  # min / median / max
    assert "None: the scene file states its camera" in text


def test_html_lists_the_loaders_defaults_of_a_mesh_file(gt, tmp_path):
    (tmp_path / "tri.obj").write_text("v -1 0 -1\nv 1 0 -1\nv 0 0 1\nf 1 2 3\nv 0 0.2 0\nv 0.3 0.6 0\n"
                                      "v 0 0.6 0.3\nf 4 5 6\n")
    scene = gt.load_scene(tmp_path / "tri.obj", mirror_floor=True)
    gbuffer, _ = gt.render_views(scene, size=SIZE)
    metadata = ground_truth_metadata(scene, "auto")
    summary = report.scene_summary(gbuffer, metadata)
    assert summary.defaults == list(scene.defaults) and len(summary.defaults) >= 3
    assert summary.roughness.glossy == 0 and summary.roughness.min is None
    out = tmp_path / "report.html"
    report.write_html(out, minimal_report(**summary.to_dict()), {})
    text = out.read_text(encoding="utf-8")
    assert "Loader defaults" in text
    for line in scene.defaults:
        assert f"<li>{markupsafe.escape(line)}</li>" in text
    assert markupsafe.escape(report.MIRROR_TRUTH_NOTE) in text and 'class="note glossy"' not in text


def test_no_scene_section_without_scene_information(tmp_path):
    out = tmp_path / "report.html"
    report.write_html(out, minimal_report(), {})
    text = out.read_text(encoding="utf-8")
    assert "Loader defaults" not in text and "Reflective surfaces and roughness" not in text
    report.write_html(out, minimal_report(defaults=["camera: <auto>"], roughness={"reflective": None}), {})
    text = out.read_text(encoding="utf-8")
    assert "<li>camera: &lt;auto&gt;</li>" in text and "\u2013" in text
