"""Accuracy thresholds: for every bundled scene x view x method, how often SSR
is right, how often it invents a hit, and what the fallbacks give back.

Every bound is a measured value with a stated margin. The measured values are
in tests/accuracy_measured.json, written by `make accuracy-references`
(tools/measure_accuracy.py: 320x180, cubemap 32^2, default SSR parameters and
tolerances, on the project's CPU machine with llvm_ad_rgb); the margins are
ACCURACY in tests/tolerances.py. The renders are the session's (render_cache in
tests/conftest.py, the same size and cubemap resolution). A failing case writes its class map, error map and metrics to
test-artifacts/accuracy-<scene>-<view>-<method>/.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import ARTIFACTS
from ssrtruth.classes import Outcome, classify
from ssrtruth import errors, ssr
from ssrtruth.categories import Category
from ssrtruth.testing import Bound, check_bounds
from tolerances import ACCURACY, TOL

MEASURED = json.loads((Path(__file__).parent / "accuracy_measured.json").read_text())
SIZE = tuple(MEASURED["size"])

CASES = sorted(MEASURED["values"])


def bounds_for(key: str) -> list[Bound]:
    values = MEASURED["values"][key]
    why = f"measured {{:.4f}} for {key} by tools/measure_accuracy.py"
    out = [Bound("correct_share_of_visible", minimum=values["correct_share_of_visible"] - ACCURACY.correct_margin,
                 why=why.format(values["correct_share_of_visible"])),
           Bound("wrong_share", maximum=max(values["wrong_share"] + ACCURACY.wrong_margin,
                                            values["wrong_share"] * ACCURACY.wrong_factor),
                 why=why.format(values["wrong_share"]))]
    for metric in ("recovered.ssr+cm.escaped", "recovered.ssr+pccm.escaped", "recovered.ssr+cm.offscreen",
                   "recovered.ssr+pccm.offscreen"):
        value = values[metric]
        if value is not None:
            out.append(Bound(metric, minimum=value - ACCURACY.recovery_margin, why=why.format(value)))
    return out


def write_artifacts(key, classes, layers, metrics):
    from ssrtruth import figures

    folder = ARTIFACTS / ("accuracy-" + key.replace("/", "-"))
    folder.mkdir(parents=True, exist_ok=True)
    figures.save_class_map(folder / "classes.png", classes, title=key)
    reflective = classes.category != Category.NOT_REFLECTIVE
    figures.save_error_heatmap(folder / "error-ssr.png", layers["error"]["ssr"], reflective,
                               vmax=figures.shared_error_scale({"ssr": layers["error"]["ssr"]}, reflective), title=key)
    (folder / "metrics.json").write_text(json.dumps(metrics.to_dict(), indent=1, default=float))
    return folder


@pytest.fixture(scope="module")
def renders(render_cache):
    """The session's renders (tests/conftest.py) at the measured size and cubemap resolution."""

    def get(scene, view):
        return render_cache(scene, view, size=SIZE, cubemap_size=MEASURED["cubemap"])

    return get


@pytest.mark.parametrize("key", CASES)
def test_accuracy_within_measured_bounds(renders, key):
    scene, view, method = key.split("/")
    _, gbuffer, truth, cubemap = renders(scene, view)
    result = ssr.trace(gbuffer, method=method)
    metrics, classes, layers = errors.compare(gbuffer, truth, result, cubemap)
    failures = check_bounds(metrics, bounds_for(key))
    if failures:
        folder = write_artifacts(key, classes, layers, metrics)
        pytest.fail(f"{key}: " + "; ".join(failures) + f" (images in {folder})")


def test_mirror_sphere_categories_follow_the_geometry(renders):
    """Escaped: exactly the analytic escape set; visible: only camera-facing sphere points."""
    from test_gt_mirror_sphere import intersect_spheres, scene_geometry

    loaded, gbuffer, truth, _ = renders("mirror-sphere", "front")
    result = ssr.trace(gbuffer, method="screen")
    classes = classify(gbuffer, truth, result)
    camera = gbuffer.camera
    _, spheres = scene_geometry(loaded, gbuffer)
    rows, cols = np.nonzero(gbuffer.reflective)
    start = camera.view_to_world(gbuffer.position[rows, cols])
    d = camera.view_to_world_directions(camera.view_ray_directions()[rows, cols]) * np.array([1.0, -1.0, 1.0])
    t, which = intersect_spheres(start, d, spheres)
    analytic_escaped = ~np.isfinite(t)
    escaped = classes.category[rows, cols] == Category.ESCAPED
    assert np.mean(escaped == analytic_escaped) >= TOL.analytic_hit_agreement  # grazing silhouettes only
    visible = classes.category[rows, cols] == Category.VISIBLE
    hit = start + d * np.where(np.isfinite(t), t, 0.0)[:, None]
    centres = np.array([spheres[k][0] if k >= 0 else np.zeros(3) for k in which])
    facing_camera = np.sum((hit - centres) * (camera.eye - hit), axis=1) > 0
    assert visible.sum() > 500
    assert np.mean(facing_camera[visible & ~analytic_escaped]) >= 0.999
    # SSR never claims a correct hit where the truth escaped.
    assert not np.any((classes.outcome == Outcome.CORRECT) & (classes.category == Category.ESCAPED))


def test_table_underside_is_backface_or_occluded(renders):
    loaded, gbuffer, truth, _ = renders("table-room", "table")
    result = ssr.trace(gbuffer, method="screen")
    classes = classify(gbuffer, truth, result)
    table = loaded.shape_names.index("table-top")
    normal_world = gbuffer.camera.view_to_world_directions(truth.hit_normal)
    underside = truth.hit & (truth.hit_shape == table) & (normal_world[..., 1] < -0.9)
    assert underside.sum() > 50
    category = classes.category[underside]
    assert np.all((category == Category.BACKFACE) | (category == Category.OCCLUDED))
    # SSR cannot see it: the table top's upper side lies within the depth
    # tolerance, but faces the other way, so it is never a correct hit.
    assert not np.any(classes.outcome[underside] == Outcome.CORRECT)


def test_atrium_upper_gallery_reflects_from_off_screen(renders):
    loaded, gbuffer, truth, _ = renders("atrium", "nave")
    result = ssr.trace(gbuffer, method="screen")
    classes = classify(gbuffer, truth, result)
    upper = [i for i, n in enumerate(loaded.shape_names) if n.startswith("gallery")]
    assert upper, loaded.shape_names
    on_upper = truth.hit & np.isin(truth.hit_shape, upper)
    assert on_upper.sum() > 200
    assert np.mean(classes.category[on_upper] == Category.OFFSCREEN) >= ACCURACY.atrium_gallery_offscreen
    assert not np.any(classes.outcome[on_upper & (classes.category == Category.OFFSCREEN)] == Outcome.CORRECT)
