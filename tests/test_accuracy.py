"""Accuracy thresholds: for every bundled scene x view x method, how the truth's
categories split the mirror, how often SSR is right, how often it invents a hit,
why it misses, and what the fallbacks give back.

Every bound is a measured reference with a stated margin. The references are
tests/accuracy_measured.json, written by `make accuracy-references`
(tools/measure_accuracy.py; its ``provenance`` says which commit, versions,
Dr.Jit variant, machine and date measured them). Each value is tagged with its
kind, which picks its bound (``band`` in the tool; the margins are ACCURACY in
tests/tolerances.py):

- ``geometry`` (category shares): +-ACCURACY.geometry_abs, pixel rounding only;
- ``outcome`` (correct share of visible, wrong share, misses by reason): the
  regression margins these tests have always had;
- ``radiance`` (reflection errors, recovered shares): relative margins;
- ``monte-carlo`` (radiance of the view lit by its sky, sampled):
  ``|new - old| <= ACCURACY.monte_carlo_sigmas * combined standard error``.

Cases: every view x method at 320x180 (cubemap 32^2), the renders of the
session (render_cache in tests/conftest.py, the same size and cubemap); every
view at its own film size (1280x720) with the ``screen`` method, where the
default budget, max(W, H), must never end a ray (``slow``: 7-12 s each, all
ten ~2 min on one core of the project's 2-core machine while other jobs ran);
and mirror-sphere front lit by its sky (Monte Carlo, ``slow``: ~3 s). A failing
case writes its class map, error map and metrics to
test-artifacts/accuracy-<case>/.

``SSRTRUTH_ACCURACY_REFERENCES`` points the tests at another references file
(a candidate written with ``tools/measure_accuracy.py --references PATH
--overwrite``) before it replaces the committed one.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ARTIFACTS, TEST_CUBEMAP, TEST_SIZE
from tolerances import ACCURACY, TOL

from ssrtruth import ssr
from ssrtruth.categories import Category
from ssrtruth.classes import Outcome, classify
from ssrtruth.testing import check_bounds, metric_value

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
import measure_accuracy as tool  # after the path insert: tools/ is a folder of scripts, not a package

REFERENCES = Path(os.environ.get("SSRTRUTH_ACCURACY_REFERENCES", Path(__file__).parent / "accuracy_measured.json"))
MEASURED = tool.load(REFERENCES) or {"format": None, "cases": {}}
CURRENT = MEASURED["format"] == tool.FORMAT
CASES = sorted(MEASURED["cases"]) if CURRENT else []
assert tool.SIZE == TEST_SIZE and tool.CUBEMAP == TEST_CUBEMAP, "the tool measures at the session renders' size"


def _param(key: str):
    case = tool.Case.from_dict(MEASURED["cases"][key])
    # Full size: 7-12 s each (1280x720, measured on the 2-core machine under load); lit by the sky: ~3 s.
    slow = case.full_size or case.lighting != "scene"
    marks = [pytest.mark.mitsuba] + ([pytest.mark.slow] if slow else [])
    return pytest.param(key, marks=marks, id=key)


def bounds_for(key: str, *, one_render: bool = True) -> list:
    """The bounds of one case: every reference value that is defined, by its kind (``tool.band``).

    ``one_render``: the new value comes from one render (seed 0), so a Monte
    Carlo value's own standard error is the reference's per-render ``sd``.
    """
    out = []
    for metric, record in sorted(MEASURED["cases"][key]["values"].items()):
        if record["value"] is None:  # no pixels of that kind, or a figure the metrics did not have
            continue
        new_stderr = record.get("sd") if one_render else None
        why = f"reference {record['value']:.4g} ({record['kind']}) for {key} from {REFERENCES.name}"
        out.append(tool.band(metric, record, new_stderr=new_stderr).bound(metric, why))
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


def _render(render_cache, gt, case):
    """``(gbuffer, truth, cubemap)`` of a case: the session's renders at the tests' size, else its own render.

    Full-size and sky-lit renders are used by one test each: rendered here and
    dropped, not kept in the session cache (a 1280x720 view is ~150 MB).
    """
    if not case.full_size and case.lighting == "scene":
        _, gbuffer, truth, cubemap = render_cache(case.scene, case.view, size=case.size,
                                                  cubemap_size=case.cubemap)
        return gbuffer, truth, cubemap
    return gt.render(render_cache.scene(case.scene), view=case.view, size=case.size, cubemap_size=case.cubemap,
                     shading=case.shading(seed=0))


#: compare's per-view work (fallback layers, billboards) of the session's renders, shared by a view's methods
#: as the tool shares it.
_SHARED: dict = {}


def _shared(render_cache, case, gbuffer, cubemap) -> dict:
    key = (case.scene, case.view, tuple(case.size), case.cubemap)
    if case.full_size or case.lighting != "scene":  # renders of their own: nothing to share
        return tool.view_shared(render_cache.scene(case.scene), gbuffer, cubemap, case, seed=0)
    if key not in _SHARED:
        _SHARED.clear()  # the cases of one view follow each other: keep one view's
        _SHARED[key] = tool.view_shared(render_cache.scene(case.scene), gbuffer, cubemap, case, seed=0)
    return _SHARED[key]


def test_references_are_current():
    """The references file is the tool's current format (with kinds and provenance)."""
    assert CURRENT, (f"{REFERENCES} is format {MEASURED['format']}, the tool writes format {tool.FORMAT}: "
                     "regenerate it with `make accuracy-references OVERWRITE=1` (and say why in the commit)")
    provenance = MEASURED["provenance"]
    for field in ("commit", "dirty", "versions", "variant", "date", "machine", "command"):
        assert field in provenance, field


@pytest.mark.parametrize("key", [_param(key) for key in CASES])
def test_accuracy_within_measured_bounds(render_cache, gt, key):
    case = tool.Case.from_dict(MEASURED["cases"][key])
    gbuffer, truth, cubemap = _render(render_cache, gt, case)
    shared = _shared(render_cache, case, gbuffer, cubemap)
    metrics, classes, layers = tool.compare(gbuffer, truth, cubemap, case.method, shared=shared)
    failures = check_bounds(metrics, bounds_for(key))
    if case.full_size:
        # The default budget is max(W, H): it never ends a `screen` ray on screen.
        try:
            budget = metric_value(metrics, "shares.outcome.none: budget")
        except KeyError:  # the report does not split `none` by reason (yet): count it here
            budget = float(np.mean(classes.outcome[gbuffer.reflective] == Outcome.BUDGET))
        if budget > ACCURACY.full_size_budget_share:
            failures.append(f"none: budget = {budget:.4g} at {case.size[0]}x{case.size[1]}, above "
                            f"{ACCURACY.full_size_budget_share:g} (the default budget is max(W, H))")
    if failures:
        folder = write_artifacts(key, classes, layers, metrics)
        pytest.fail(f"{key}: " + "; ".join(failures) + f" (images in {folder})")


# ------------------------------------------------------ the tool's own logic (no renders)
# The values below are made up: they exercise the bands, not any scene.
def _record(kind, value, **extra):
    return {"kind": kind, "value": value, **extra}


def _references(values: dict) -> dict:
    case = tool.Case("s", "v", "screen", tool.SIZE)
    return {"format": tool.FORMAT, "cases": {case.key: {**case.to_dict(), "values": values}}}


def test_bands_follow_the_kind():
    geometry = tool.band("shares.category.visible", _record("geometry", 0.3))
    assert geometry.status(0.3 + 0.9 * ACCURACY.geometry_abs) == "ok"
    assert geometry.status(0.3 - 1.1 * ACCURACY.geometry_abs) == "FAIL"
    correct = tool.band("correct_share_of_visible", _record("outcome", 0.9))
    assert correct.status(0.9 - 1.1 * ACCURACY.correct_margin) == "FAIL"
    assert correct.status(0.9 + 1.1 * ACCURACY.correct_margin) == "moved"  # better: the reference is stale
    wrong = tool.band("wrong_share", _record("outcome", 0.2))
    assert wrong.status(0.2 * ACCURACY.wrong_factor * 0.99) == "ok" and wrong.status(0.2 * 1.3) == "FAIL"
    error = tool.band("reflection_error.ssr.all.mae", _record("radiance", 2.0))
    assert error.status(2.0 * (1 + 0.9 * ACCURACY.error_relative)) == "ok"
    assert error.status(2.0 * (1 + 1.1 * ACCURACY.error_relative)) == "FAIL"
    mc = tool.band("recovered.ssr+cm.escaped", _record("monte-carlo", 0.5, sd=0.004, stderr=0.001), new_stderr=0.004)
    limit = ACCURACY.monte_carlo_sigmas * np.hypot(0.001, 0.004)
    assert mc.status(0.5 + 0.99 * limit) == "ok" and mc.status(0.5 - 1.01 * limit) == "FAIL"
    assert mc.bound("m").minimum == pytest.approx(0.5 - limit)


def test_check_mode_reports_moves_and_new_values():
    old = _references({"shares.category.visible": _record("geometry", 0.3),
                       "wrong_share": _record("outcome", 0.05), "recovered.ssr+cm.escaped": _record("radiance", None)})
    new = _references({"shares.category.visible": _record("geometry", 0.31),
                       "wrong_share": _record("outcome", 0.05), "recovered.ssr+cm.escaped": _record("radiance", None),
                       "shares.outcome.none: end": _record("outcome", 0.1)})
    rows = {row["metric"]: row for row in tool.compare_references(old, new["cases"])}
    assert rows["shares.category.visible"]["status"] == "FAIL"
    assert rows["wrong_share"]["status"] == rows["recovered.ssr+cm.escaped"]["status"] == "same"
    assert rows["shares.outcome.none: end"]["status"] == "new"
    assert {r["metric"] for r in tool.beyond(list(rows.values()))} == {"shares.category.visible",
                                                                        "shares.outcome.none: end"}
    table = tool.format_table(list(rows.values()))
    assert "0.3000" in table and "0.3100" in table and "+0.0100" in table and "4 values" in table


def test_references_are_written_only_with_overwrite(tmp_path, monkeypatch):
    """Check mode never writes; ``--overwrite`` replaces the file atomically (no temporary left)."""
    target = tmp_path / "refs.json"
    old = _references({"shares.category.visible": _record("geometry", 0.3)})
    target.write_text(json.dumps(old))
    fresh = _references({"shares.category.visible": _record("geometry", 0.5)})["cases"]
    monkeypatch.setattr(tool, "measure", lambda selected=None, **_: fresh)
    monkeypatch.setattr(tool, "cases", lambda seeds=tool.SEEDS: [])
    monkeypatch.setattr(tool, "provenance", lambda argv=None: {"commit": "x"})
    monkeypatch.setattr("ssrtruth.backend.init", lambda *a, **k: "test")
    assert tool.main(["--references", str(target)]) == 1
    assert json.loads(target.read_text()) == old
    fresh["s/v/screen/320x180"]["values"]["shares.category.visible"]["value"] = 0.3
    assert tool.main(["--references", str(target)]) == 0
    assert tool.main(["--references", str(target), "--overwrite"]) == 0
    written = json.loads(target.read_text())
    assert written["format"] == tool.FORMAT and written["provenance"] == {"commit": "x"}
    assert [p.name for p in tmp_path.iterdir()] == ["refs.json"]


def test_format_1_references_are_read_for_the_table(tmp_path):
    path = tmp_path / "old.json"
    path.write_text(json.dumps({"size": [320, 180], "cubemap": 32,
                                "values": {"a/b/screen": {"wrong_share": 0.1, "recovered.ssr+cm.escaped": None}}}))
    data = tool.load(path)
    assert data["format"] == 1
    assert data["cases"]["a/b/screen/320x180"]["values"]["wrong_share"] == {"kind": "outcome", "value": 0.1}


# -------------------------------------------------------------- what the categories mean
@pytest.fixture(scope="module")
def renders(render_cache):
    """The session's renders (tests/conftest.py) at the tests' size and cubemap resolution."""

    def get(scene, view):
        return render_cache(scene, view, size=TEST_SIZE, cubemap_size=TEST_CUBEMAP)

    return get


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
