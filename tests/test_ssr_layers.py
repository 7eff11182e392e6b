"""Per-pixel thickness and the second depth layer (issue 13, items 4 and 5).

The G-buffer layers from Mitsuba (``ssrtruth.gt.layers``), their EXR round trip,
the kernels' ``thickness_mode`` / ``layers`` against the methods' numpy
references (tests/ssr_reference*.py), the invariances that keep today's outputs bit
for bit, a measured recovery of occluded pixels, and the bad input.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ssr_checks import reference_agreement
from ssrtruth.exceptions import InputError
from ssrtruth.ssr_params import SSRParams
from tolerances import KERNEL, LAYERS

SMALL = (96, 54)
KERNEL_METHODS = ("screen", "view", "dda", "hiz", "linear")
ARRAYS = ("hit", "hit_pixel", "hit_position", "march_steps", "refine_steps", "color", "confidence", "end_reason")


def test_params_validate_the_layer_options():
    assert SSRParams().thickness_mode == "constant" and SSRParams().layers == 1
    for bad in ({"thickness_mode": "per-pixel"}, {"layers": 3}, {"layers": True}, {"layers": 2.0}):
        with pytest.raises(InputError, match=next(iter(bad))):
            SSRParams(**bad)
    assert SSRParams(thickness_mode="backface", layers=2).to_dict()["layers"] == 2


@pytest.fixture(scope="module")
def layered(render_cache):
    """(gbuffer with layers, truth) of table-room's and atrium's default views at SMALL."""
    from ssrtruth.gt.layers import add_layers

    out = {}
    for scene in ("table-room", "atrium"):
        gbuffer, truth = render_cache.views(scene, size=SMALL)
        out[scene] = (add_layers(render_cache.scene(scene), gbuffer), truth)
    return out


def _same(a, b) -> bool:
    return all(np.array_equal(getattr(a, name), getattr(b, name), equal_nan=name != "hit" and
                              getattr(a, name).dtype.kind == "f") for name in ARRAYS)


@pytest.mark.mitsuba
def test_layers_lie_behind_the_visible_surface(layered):
    for scene, (gbuffer, _) in layered.items():
        finite = np.isfinite(gbuffer.back_depth)
        assert not (finite & ~gbuffer.valid).any(), f"{scene}: a back face behind the background"
        assert (gbuffer.back_depth[finite] >= gbuffer.linear_depth[finite]).all()
        assert finite.any(), f"{scene}: closed objects should have back faces"
        second = gbuffer.second_valid
        assert second.any() and not (second & ~gbuffer.valid).any()
        assert (gbuffer.second_depth[second] > gbuffer.linear_depth[second]).all()
        assert np.isposinf(gbuffer.second_depth[~second]).all()
        np.testing.assert_allclose(np.linalg.norm(gbuffer.second_normal[second], axis=-1), 1.0, atol=1e-4)
        # Turned towards the camera, as the G-buffer's own normals.
        assert (np.sum(gbuffer.second_normal[second] * gbuffer.position[second], axis=-1) <= 1e-4).all()
        assert (gbuffer.second_color[~second] == 0).all() and (gbuffer.second_color[second] >= 0).all()


@pytest.mark.mitsuba
def test_sphere_thickness_is_its_chord(render_cache):
    """mirror-sphere: where the pixel ray crosses the sphere, back_depth - linear_depth is the chord's depth."""
    from ssrtruth.gt.layers import add_layers

    loaded = render_cache.scene("mirror-sphere")
    gbuffer, _ = render_cache.views("mirror-sphere", size=SMALL)
    gbuffer = add_layers(loaded, gbuffer, second_layer=False)
    assert gbuffer.second_depth is None
    spheres = [i for i, name in enumerate(gbuffer.shape_names) if name.startswith("sphere")]
    index = max(spheres, key=lambda i: np.sum(gbuffer.shape_id == i))  # the largest in view
    on = gbuffer.valid & (gbuffer.shape_id == index)
    assert on.sum() > 100
    # The analytic sphere (its bounding box), in view space.
    box = loaded.mitsuba.shapes()[index].bbox()
    lo, hi = np.array(box.min, dtype=np.float64), np.array(box.max, dtype=np.float64)
    centre = np.array(gbuffer.camera.point_to_view(*((lo + hi) / 2)), dtype=np.float64)
    radius = (hi - lo)[0] / 2
    p = gbuffer.position[on].astype(np.float64)
    d = p / np.linalg.norm(p, axis=1, keepdims=True)
    along = d @ centre
    half_chord = np.sqrt(np.maximum(along ** 2 - (centre @ centre - radius ** 2), 0.0))
    expected = -(d * (along + half_chord)[:, None])[:, 2]
    # Near the silhouette the chord's end moves fast with the ray (float32 rays, Mitsuba's float32 hit).
    inner = half_chord >= LAYERS.sphere_inner_half_chord * radius
    assert inner.mean() > 0.8
    np.testing.assert_allclose(gbuffer.back_depth[on][inner], expected[inner],
                               rtol=LAYERS.sphere_back_depth_relative)


@pytest.mark.mitsuba
def test_layers_round_trip_through_exr(tmp_path, layered):
    from ssrtruth.exr import load_gbuffer, save_gbuffer

    gbuffer, _ = layered["table-room"]
    save_gbuffer(tmp_path / "g.exr", gbuffer)
    loaded, _ = load_gbuffer(tmp_path / "g.exr")
    for name in ("back_depth", "second_depth", "second_normal", "second_color", "second_valid"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(gbuffer, name))
    # A file without them loads as before; half a second layer is refused in one line naming the layer.
    plain = replace(gbuffer, back_depth=None, second_depth=None, second_normal=None, second_color=None,
                    second_valid=None)
    save_gbuffer(tmp_path / "plain.exr", plain)
    again, _ = load_gbuffer(tmp_path / "plain.exr")
    assert again.back_depth is None and again.second_depth is None
    from ssrtruth.exr import read_exr, write_exr

    channels, attributes = read_exr(tmp_path / "g.exr")
    del channels["layer2_color.G"]
    write_exr(tmp_path / "half.exr", channels, attributes)
    with pytest.raises(InputError, match="layer2_color"):
        load_gbuffer(tmp_path / "half.exr")
    with pytest.raises(ValueError, match="all or none"):
        replace(plain, second_depth=gbuffer.second_depth)


@pytest.mark.mitsuba
@pytest.mark.parametrize("method", KERNEL_METHODS)
def test_defaults_and_empty_layers_change_nothing(layered, method):
    """Constant thickness with one layer ignores the layers; backface thickness without any back face, and a
    second layer that is nowhere, give today's trace bit for bit."""
    from ssrtruth.ssr import trace

    gbuffer, _ = layered["table-room"]
    plain = replace(gbuffer, back_depth=None, second_depth=None, second_normal=None, second_color=None,
                    second_valid=None)
    today = trace(plain, method=method, params=SSRParams())
    assert _same(trace(gbuffer, method=method, params=SSRParams()), today)
    empty = replace(gbuffer, back_depth=np.full_like(gbuffer.back_depth, np.inf),
                    second_valid=np.zeros_like(gbuffer.second_valid))
    assert _same(trace(empty, method=method, params=SSRParams(thickness_mode="backface", layers=2)), today)
    # And they do change something with the real layers.
    layered_trace = trace(gbuffer, method=method, params=SSRParams(thickness_mode="backface", layers=2))
    assert not np.array_equal(layered_trace.hit, today.hit)


LAYER_CASES = [
    ("table-room", "dda", SSRParams(thickness_mode="backface", layers=2)),
    ("atrium", "dda", SSRParams(thickness_mode="backface", layers=2, stride=3.0, jitter=0.5)),
    ("table-room", "hiz", SSRParams(thickness_mode="backface", layers=2)),
    ("atrium", "hiz", SSRParams(thickness_mode="backface", layers=2, depth="ndc", thickness=0.002)),
    ("table-room", "linear", SSRParams(thickness_mode="backface", layers=2)),
    ("atrium", "linear", SSRParams(thickness_mode="backface", layers=2, linear_steps=64)),
    ("table-room", "screen", SSRParams(thickness_mode="backface")),
    ("table-room", "screen", SSRParams(layers=2)),
    ("table-room", "view", SSRParams(thickness_mode="backface", layers=2, view_step=0.05, max_steps=200)),
    ("atrium", "screen", SSRParams(thickness_mode="backface", layers=2)),
    ("atrium", "screen", SSRParams(thickness_mode="backface", layers=2, depth="ndc", thickness=0.002)),
    ("atrium", "view", SSRParams(layers=2, view_step=0.25)),
]


@pytest.mark.mitsuba
@pytest.mark.parametrize("scene, method, params", LAYER_CASES,
                         ids=[f"{s}-{m}-{i}" for i, (s, m, _) in enumerate(LAYER_CASES)])
def test_kernel_matches_layers_reference(layered, scene, method, params):
    from ssr_reference import reference_trace
    from ssr_reference_dda import reference_dda_trace
    from ssr_reference_hiz import reference_trace_hiz
    from ssr_reference_linear import reference_trace_linear
    from ssrtruth.ssr import trace

    gbuffer, _ = layered[scene]
    ours = trace(gbuffer, method=method, params=params)
    if method == "dda":
        reference = reference_dda_trace(gbuffer, params=params)
    elif method == "hiz":
        reference = reference_trace_hiz(gbuffer, params=params)
    elif method == "linear":
        reference = reference_trace_linear(gbuffer, params=params)
    else:
        reference = reference_trace(gbuffer, method=method, params=params)
    reflective = gbuffer.reflective
    m = reference_agreement(ours, reference, reflective)
    assert m["hit"] >= KERNEL.agreement, f"hit masks agree on {m['hit']:.4f} of reflective pixels"
    assert m["steps"] >= KERNEL.agreement, f"step counts agree on {m['steps']:.4f}"
    assert m["reason"] >= KERNEL.end_reason_agreement, f"end reasons agree on {m['reason']:.4f}"
    within = np.mean(m["pixel"] <= KERNEL.hit_pixel_px)
    assert within >= KERNEL.hit_pixel_share, f"hit pixels within {KERNEL.hit_pixel_px} px on {within:.4f}"
    both = m["both"]
    np.testing.assert_allclose(ours.color[both], reference["color"][both], atol=1e-6)
    if params.layers == 2:
        assert reference["second"].any(), "the case should have second-layer hits"


@pytest.mark.mitsuba
@pytest.mark.parametrize("method", ("screen", "dda", "hiz"))
def test_second_layer_recovers_occluded_reflections(layered, method):
    """table-room: the floor's reflections of what the table hides. With layers=2 SSR lands on the truth's
    hit (2 px, the category's relative depth tolerance) on most occluded pixels; with one layer it cannot."""
    from ssrtruth.categories import Category, truth_categories
    from ssrtruth.classes import ErrorTolerance
    from ssrtruth.ssr import trace

    gbuffer, truth = layered["table-room"]
    occluded = gbuffer.reflective & (truth_categories(gbuffer, truth) == Category.OCCLUDED)
    assert occluded.sum() >= LAYERS.occluded_pixels_at_least
    tolerance = ErrorTolerance()
    projected = gbuffer.camera.view_to_pixel(truth.hit_position.astype(np.float64))
    truth_depth = -truth.hit_position[..., 2].astype(np.float64)

    def landed(result):
        with np.errstate(invalid="ignore"):
            distance = np.linalg.norm(result.hit_pixel - projected[..., :2], axis=-1)
        same_depth = np.abs(-result.hit_position[..., 2] - truth_depth) <= \
            tolerance.category.depth_relative * truth_depth
        return result.hit & (distance <= tolerance.pixels) & same_depth

    one = landed(trace(gbuffer, method=method, params=SSRParams()))[occluded].mean()
    two_trace = trace(gbuffer, method=method, params=SSRParams(layers=2))
    two = landed(two_trace)[occluded].mean()
    assert one <= LAYERS.occluded_recovered_one_layer_at_most, f"{method}: one layer lands on {one:.3f}"
    assert two >= LAYERS.occluded_recovered_two_layers_at_least, f"{method}: two layers land on {two:.3f}"
    # The colour fetched there is the second layer's.
    hits = landed(two_trace) & occluded
    rows = np.floor(two_trace.hit_pixel[hits][:, 1]).astype(int)
    cols = np.floor(two_trace.hit_pixel[hits][:, 0]).astype(int)
    from_second = np.all(two_trace.color[hits] == gbuffer.second_color[rows, cols], axis=-1)
    assert from_second.mean() >= LAYERS.occluded_recovered_two_layers_at_least


@pytest.mark.mitsuba
@pytest.mark.parametrize("method", ("screen", "dda", "hiz"))
def test_second_layer_hits_on_occluded_points_are_correct(layered, method):
    """With layers=2 the G-buffer holds occluded points in its second layer, so a hit there that lands on the
    truth's point is `occluded & correct` (class 41); one-layer traces of the same G-buffer keep correct on
    visible pixels only, and a layers=2 trace changes nothing on visible pixels' outcome rule."""
    from ssrtruth.categories import Category
    from ssrtruth.classes import Outcome, class_code, classify
    from ssrtruth.ssr import trace

    gbuffer, truth = layered["table-room"]
    one = classify(gbuffer, truth, trace(gbuffer, method=method, params=SSRParams()))
    assert not ((one.outcome == Outcome.CORRECT) & (one.category != Category.VISIBLE)).any()
    two = classify(gbuffer, truth, trace(gbuffer, method=method, params=SSRParams(layers=2)))
    occluded = gbuffer.reflective & (two.category == Category.OCCLUDED)
    recovered = (two.outcome[occluded] == Outcome.CORRECT).mean()
    # The share that lands on the truth's point (the test above) less the hits whose pixel's second layer is
    # another surface: measured correct 0.57 / 0.67 / 0.45 of 58 occluded pixels (screen / dda / hiz, landed
    # 0.64 / 0.72 / 0.52), table-room 96x54, 2026-12-17; the bar is the landing test's.
    assert recovered >= LAYERS.occluded_recovered_two_layers_at_least, f"{method}: {recovered:.3f}"
    assert (two.code[occluded & (two.outcome == Outcome.CORRECT)] == class_code(Category.OCCLUDED,
                                                                                  Outcome.CORRECT)).all()
    # Correct stays impossible where no layer holds the answer (escaped, offscreen, backface).
    elsewhere = gbuffer.reflective & ~np.isin(two.category, [Category.VISIBLE, Category.OCCLUDED])
    assert not (two.outcome[elsewhere] == Outcome.CORRECT).any()


@pytest.mark.mitsuba
@pytest.mark.parametrize("method", KERNEL_METHODS)
def test_missing_layers_are_refused(render_cache, method):
    from ssrtruth.ssr import trace

    gbuffer, _ = render_cache.views("table-room", size=SMALL)
    with pytest.raises(InputError, match="thickness_mode.*back-face depth"):
        trace(gbuffer, method=method, params=SSRParams(thickness_mode="backface"))
    with pytest.raises(InputError, match="layers.*second depth layer"):
        trace(gbuffer, method=method, params=SSRParams(layers=2))


@pytest.mark.mitsuba
@pytest.mark.gl
def test_cli_renders_traces_and_refuses_missing_layers(tmp_path, capsys, gt):
    """render --layers 2 writes the layers; trace uses them; a render without them is refused (exit 2, one line,
    nothing written); run --gbuffer raster renders the rasterizer's own layers."""
    from ssrtruth.cli import main
    from ssrtruth.exr import read_exr

    layered_dir, plain_dir = tmp_path / "layered", tmp_path / "plain"
    layered_dir.mkdir()
    plain_dir.mkdir()
    size = "48x27"
    assert main(["render", "table-room", "--size", size, "--layers", "2", "-o", str(layered_dir), "-q"]) == 0
    channels, _ = read_exr(layered_dir / "gbuffer.exr")
    assert {"back_depth.Z", "layer2_depth.Z", "layer2_color.R", "layer2_normal.X", "layer2_valid.A"} <= set(channels)
    assert main(["trace", str(layered_dir), "--method", "hiz", "--thickness-mode", "backface", "--layers", "2",
                 "-q"]) == 0
    assert main(["render", "table-room", "--size", size, "-o", str(plain_dir), "-q"]) == 0
    channels, _ = read_exr(plain_dir / "gbuffer.exr")
    assert not any(name.startswith(("back_depth", "layer2")) for name in channels)
    before = sorted(p.name for p in plain_dir.iterdir())
    capsys.readouterr()
    for flags, message in ((["--thickness-mode", "backface"], "--thickness-mode 'backface': needs a G-buffer"),
                           (["--layers", "2"], "--layers 2: needs a G-buffer with a second depth layer")):
        assert main(["trace", str(plain_dir), "--method", "dda", *flags]) == 2
        errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("ssrtruth: error:")]
        assert len(errors) == 1 and message in errors[0], errors
    assert sorted(p.name for p in plain_dir.iterdir()) == before
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    # The rasterizer renders its own layers (back-face pass, depth peel) for run --gbuffer raster.
    assert main(["run", "table-room", "--size", size, "--gbuffer", "raster", "--layers", "2", "--fast", "-q",
                 "-o", str(run_dir)]) == 0
    channels, _ = read_exr(run_dir / "gbuffer.exr")
    assert {"back_depth.Z", "layer2_depth.Z"} <= set(channels)


@pytest.mark.mitsuba
def test_references_with_empty_layers_are_the_one_layer_references(layered):
    """Backface thickness without any back face and a second layer that is nowhere give each method's reference
    with the defaults, value for value (the layers' rules reduce to the methods' own)."""
    from ssr_reference import reference_trace
    from ssr_reference_dda import reference_dda_trace
    from ssr_reference_hiz import reference_trace_hiz
    from ssr_reference_linear import reference_trace_linear

    gbuffer, _ = layered["atrium"]
    empty = replace(gbuffer, back_depth=np.full_like(gbuffer.back_depth, np.inf),
                    second_valid=np.zeros_like(gbuffer.second_valid))
    layers = SSRParams(thickness_mode="backface", layers=2)
    for reference in (lambda g, p: reference_trace(g, method="screen", params=p),
                      lambda g, p: reference_dda_trace(g, params=p), lambda g, p: reference_trace_hiz(g, params=p),
                      lambda g, p: reference_trace_linear(g, params=p)):
        ours, theirs = reference(empty, layers), reference(gbuffer, SSRParams())
        assert not ours["second"].any() and not theirs["second"].any()
        for name, value in theirs.items():
            np.testing.assert_array_equal(ours[name], value, err_msg=name)
