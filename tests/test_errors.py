"""Failure classes, their metrics, `ssrtruth compare`/`run`, and ssrtruth.testing."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from scene_files import write_scene
from ssrtruth.classes import CLASS_CODES, MISSES, OUTCOME_NAMES, ErrorTolerance, Outcome, class_code, class_color
from ssrtruth import errors, ssr
from ssrtruth.categories import Category
from ssrtruth.cli import main
from ssrtruth.images import tonemap
from ssrtruth.metrics import NONE_TOTAL, Report
from ssrtruth.testing import Bound, assert_bounds, check_bounds, metric_value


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
    assert sum(metrics.counts.outcome[name] for name in OUTCOME_NAMES.values()) == reflective.sum()
    assert sum(sum(row.values()) for row in metrics.confusion.values()) == reflective.sum()
    # No SSR hit -> a none outcome (by reason); escaped or off-screen truth -> never correct.
    assert np.all(np.isin(classes.outcome[reflective & ~result.hit], [int(o) for o in MISSES]))
    for category in (Category.ESCAPED, Category.OFFSCREEN):
        assert not np.any((classes.category == category) & (classes.outcome == Outcome.CORRECT))


def test_none_by_reason_adds_up_to_the_pixels_without_a_hit(atrium):
    gbuffer, _, _, result, metrics, _, _ = atrium
    no_hit = int(np.sum(gbuffer.reflective & ~result.hit))
    reasons = [OUTCOME_NAMES[o] for o in MISSES]
    assert metrics.counts.outcome[NONE_TOTAL] == no_hit == sum(metrics.counts.outcome[name] for name in reasons)
    assert sum(row[name] for row in metrics.confusion.values() for name in reasons) == no_hit
    assert metrics.shares.outcome[NONE_TOTAL] == pytest.approx(no_hit / metrics.counts.reflective)
    assert metrics.counts.outcome["none: unknown"] == 0  # the kernels record why every march ended
    assert metric_value(metrics, "confusion.visible.none: thickness") == metrics.confusion["visible"]["none: thickness"]
    assert metric_value(metrics, f"shares.outcome.{NONE_TOTAL}") == metrics.shares.outcome[NONE_TOTAL]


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


def test_composite_psnr_is_masked_and_on_the_displayed_images(atrium):
    from skimage.metrics import peak_signal_noise_ratio

    gbuffer, truth, _, _, metrics, _, layers = atrium
    reflective, exposure = gbuffer.reflective, metrics.display_transform.exposure
    reference = tonemap(truth.composite, exposure=exposure)
    for variant, image in metrics.composite.items():
        test = tonemap(layers["composite"][variant], exposure=exposure)
        masked = peak_signal_noise_ratio(reference[reflective], test[reflective], data_range=1.0)
        assert image.psnr == pytest.approx(masked, rel=1e-9)  # float64 of the same values
        # The whole frame reads higher: its non-reflective pixels are equal.
        assert peak_signal_noise_ratio(reference, test, data_range=1.0) > image.psnr


def test_oracles_exist_where_the_truths_hit_is_on_screen(atrium):
    gbuffer, _, _, _, metrics, classes, layers = atrium
    on_screen = gbuffer.reflective & ~np.isin(classes.category, [Category.ESCAPED, Category.OFFSCREEN])
    for name in errors.ORACLES:
        error = metrics.reflection_error[name]
        assert error.all.pixels == int(on_screen.sum()) < metrics.counts.reflective
        assert error.category["escaped"].pixels == error.category["offscreen"].pixels == 0
        assert error.category["visible"].pixels == metrics.counts.category["visible"]
        assert np.all(layers["oracle"][name][~on_screen] == 0) and np.all(layers["error"][name][~on_screen] == 0)
    # On visible pixels SSR's correct hits fetch about the oracle's pixel (measured 0.0197 vs 0.0194 at
    # 320x180): within a factor 1.5 of each other; the 3x3 oracle picks the best neighbour: lower.
    ssr_error = metrics.reflection_error["ssr"].cells["visible"]["correct"].mae
    oracle = metrics.reflection_error["oracle"].cells["visible"]["correct"].mae
    assert oracle / 1.5 < ssr_error < oracle * 1.5
    assert metrics.reflection_error["oracle-3x3"].cells["visible"]["correct"].mae < oracle
    # Point lights only: no Monte Carlo noise, no floor.
    assert metrics.noise_floor.all == 0.0


def test_noise_floor_of_an_environment_lit_view(gt):
    # The environment lights surfaces with 8 samples: every buffer carries Monte Carlo noise.
    loaded = gt.load_scene("mirror-sphere")
    gbuffer, truth, cubemap = gt.render(loaded, size=(64, 36), cubemap_size=8,
                                        shading=gt.ShadingOptions(environment_lighting=True, samples=8))
    metrics, _, _ = errors.compare(gbuffer, truth, ssr.trace(gbuffer, method="screen"), cubemap, perceptual=False)
    floor = metrics.noise_floor
    assert floor.category["escaped"] == 0.0  # the environment seen directly is exact
    assert floor.category["visible"] > 0
    # The nearest oracle is the truth's expectation plus a bias plus noise: E|b + n| >= E|n|
    # (measured 0.044 against a floor of 0.030; 0.9 leaves room for the estimated standard errors).
    assert metrics.reflection_error["oracle"].cells["visible"]["correct"].mae > 0.9 * floor.cells["visible"]["correct"]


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
    code, _, err = run_cli(capsys, "compare", run_dir, "--method", "nonsense")
    assert_one_line_error(code, err, "--method 'nonsense'")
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
