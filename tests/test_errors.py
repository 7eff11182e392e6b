"""Failure classes, their metrics, `ssrtruth compare`/`run`, and ssrtruth.testing."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from scene_files import write_scene
from ssrtruth.classes import CLASS_CODES, ErrorTolerance, Outcome, class_code, class_color
from ssrtruth import errors, ssr
from ssrtruth.categories import Category
from ssrtruth.cli import main
from ssrtruth.metrics import Report
from ssrtruth.testing import Bound, assert_bounds, check_bounds


@pytest.fixture(scope="module")
def atrium(render_cache):
    _, gbuffer, truth, cubemap = render_cache("atrium", "nave")
    result = ssr.trace(gbuffer, method="screen")
    metrics, classes, layers = errors.compare(gbuffer, truth, result, cubemap, perceptual=False)
    return gbuffer, truth, cubemap, result, metrics, classes, layers


def test_class_codes_are_stable_and_distinct():
    assert class_code(Category.VISIBLE, Outcome.CORRECT) == 51
    assert class_code(Category.OCCLUDED, Outcome.WRONG) == 42
    assert class_code(Category.NOT_REFLECTIVE, Outcome.WRONG) == 0
    colours = {class_color(code) for code in CLASS_CODES}
    assert len(colours) == len(CLASS_CODES)


def test_outcomes_partition_reflective_pixels(atrium):
    gbuffer, truth, _, result, metrics, classes, _ = atrium
    reflective = gbuffer.reflective
    assert metrics.counts.reflective == reflective.sum()
    assert sum(metrics.counts.category.values()) == reflective.sum()
    assert sum(metrics.counts.outcome.values()) == reflective.sum()
    assert sum(sum(row.values()) for row in metrics.confusion.values()) == reflective.sum()
    # No SSR hit -> none; escaped or off-screen truth -> never correct.
    assert np.all(classes.outcome[reflective & ~result.hit] == Outcome.NONE)
    for category in (Category.ESCAPED, Category.OFFSCREEN):
        assert not np.any((classes.category == category) & (classes.outcome == Outcome.CORRECT))


def test_correct_hits_land_on_the_truths_hit(atrium):
    gbuffer, truth, _, result, _, classes, _ = atrium
    correct = classes.outcome == Outcome.CORRECT
    projected = gbuffer.camera.view_to_pixel(truth.hit_position[correct])
    distance = np.linalg.norm(result.hit_pixel[correct] - projected[:, :2], axis=-1)
    assert distance.max() <= ErrorTolerance().pixels


def test_cell_statistics_equal_scikit_image(atrium):
    from skimage.metrics import peak_signal_noise_ratio

    gbuffer, truth, _, _, metrics, classes, layers = atrium
    reference = truth.reflection
    data_range = float(reference[gbuffer.reflective].max())
    cell = (classes.category == Category.VISIBLE) & (classes.outcome == Outcome.CORRECT)
    test = layers["reflection"]["ssr+cm"][cell]
    stats = metrics.reflection_error["ssr+cm"].cells["visible"]["correct"]
    assert stats.pixels == cell.sum()
    assert stats.mae == pytest.approx(float(np.abs(test - reference[cell]).mean()), rel=1e-6)
    assert stats.psnr == pytest.approx(peak_signal_noise_ratio(reference[cell], test, data_range=data_range),
                                       rel=1e-6)


def test_cubemap_recovers_most_escaped_error_in_the_open_atrium(atrium):
    # The sky is infinitely far: CM gives it back (measured 0.976 at 320x180).
    _, _, _, _, metrics, _, _ = atrium
    assert metrics.recovered["ssr+cm"]["escaped"] > 0.9


def test_testing_helper_explains_failures(atrium):
    metrics = atrium[4]
    bounds = [Bound("correct_share_of_visible", minimum=0.5), Bound("wrong_share", maximum=0.0001, why="made up"),
              Bound("recovered.ssr+cm.nowhere", minimum=0)]
    failures = check_bounds(metrics, bounds)
    assert len(failures) == 2
    assert "wrong_share" in failures[0] and "above the maximum" in failures[0] and "made up" in failures[0]
    assert "no 'nowhere'" in failures[1]
    with pytest.raises(AssertionError, match="2 accuracy bound"):
        assert_bounds(metrics, bounds)
    assert_bounds({"methods": {"screen": metrics}}, bounds[:1], method="screen")
    assert check_bounds(metrics.to_dict(), bounds) == failures


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("run")
    scene = write_scene(folder)
    out = folder / "out"
    assert main(["run", str(scene), "--size", "64x36", "--fast", "-q", "-o", str(out)]) == 0
    return out


def test_run_writes_the_whole_report(run_dir):
    from ssrtruth.outputs import report_files

    for name in report_files(["screen", "view"]):
        assert (run_dir / name).is_file(), name
    data = json.loads((run_dir / "report.json").read_text())
    report = Report.from_dict(data)
    assert report.to_dict() == data
    assert set(report.methods) == {"screen", "view"}
    assert report.scene == "scene" and report.size == (64, 36)
    assert report.files == sorted(report_files(["screen", "view"]))
    html = (run_dir / "report.html").read_text()
    assert "http://" not in html and "https://" not in html
    assert html.count("data:image/png;base64,") >= 2 * 7
    assert not [p for p in run_dir.iterdir() if ".tmp" in p.name]


def test_compare_bad_inputs(capsys, tmp_path, run_dir):
    from test_cli_errors import assert_one_line_error, run_cli

    code, _, err = run_cli(capsys, "compare", tmp_path / "nothing")
    assert_one_line_error(code, err, "not a directory")
    code, _, err = run_cli(capsys, "compare", run_dir, "--method", "dda")
    assert_one_line_error(code, err, "--method 'dda'")
    partial = tmp_path / "partial"
    shutil.copytree(run_dir, partial)
    (partial / "ssr-view.exr").unlink()
    code, _, err = run_cli(capsys, "compare", partial, "--method", "screen,view", "--fast")
    assert_one_line_error(code, err, "ssr-view.exr", "file not found")
    # A truth from another view than the G-buffer's.
    from ssrtruth import exr

    mixed = tmp_path / "mixed"
    shutil.copytree(run_dir, mixed)
    truth, meta = exr.load_truth(mixed / "truth.exr")
    gbuffer, _ = exr.load_gbuffer(mixed / "gbuffer.exr")
    exr.save_truth(mixed / "truth.exr", truth, gbuffer.camera.resized(64, 36), metadata={"scene": "scene",
                                                                                        "view": "elsewhere"})
    before = sorted(p.name for p in mixed.iterdir())
    code, _, err = run_cli(capsys, "compare", mixed, "--fast")
    assert_one_line_error(code, err, "truth.exr", "view 'elsewhere' differs")
    assert sorted(p.name for p in mixed.iterdir()) == before
