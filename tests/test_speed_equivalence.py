"""The fast paths of the error module give the numbers of the plain whole-image computations.

``errors.compare`` works on the reflective pixels only, shares what does not depend on the
SSR method between the calls of one view, and measures each distinct displayed composite
once (issue 12, item 7); ``fallback.resolve_variants`` and ``errors.oracle_reflection`` work
on the pixels they change; ``images.srgb_encode`` takes the power only where it is used.
Each is checked here against the whole-image formula it replaced, on a random view, for
exact (bit for bit) equality: they perform the same floating-point operations on the same
values, only on fewer pixels, so no tolerance is needed.

Numpy only (no Mitsuba, no Dr.Jit); the perceptual metrics (FLIP, SSIM) on a 40 x 30 view.
"""

from __future__ import annotations

import numpy as np
import pytest

from ssrtruth import errors, fallback, images
from ssrtruth.buffers import Cubemap, GBuffer, Trace, Truth
from ssrtruth.camera import Camera
from ssrtruth.optics import composite as composite_of
from ssrtruth.ssr_params import SSRParams
from ssrtruth.vocabulary import VARIANTS, EndReason

W, H = 40, 30


def make_view(seed: int = 0):
    """A random wall 5 m away, its lower 60 % reflective (ragged edge), and a truth whose
    mirror hits land on random wall pixels (some escaped, some behind the camera)."""
    rng = np.random.default_rng(seed)
    camera = Camera(W, H, 60.0, 0.1, 100.0, np.eye(4))
    directions = camera.view_ray_directions()
    position = (directions * (5.0 / -directions[..., 2:3]) * rng.uniform(0.9, 1.1, (H, W, 1))).astype(np.float32)
    normal = rng.normal([0, 0.3, 1], 0.1, (H, W, 3))
    normal = (normal / np.linalg.norm(normal, axis=-1, keepdims=True)).astype(np.float32)
    rows = np.arange(H)[:, None] + rng.integers(-2, 3, (1, W))
    reflective = rows >= int(0.4 * H)
    color = rng.uniform(0.0, 3.0, (H, W, 3)).astype(np.float32)
    gbuffer = GBuffer(camera=camera, color=color, position=position, normal=normal,
                      depth=camera.window_depth(position[..., 2].astype(np.float64)).astype(np.float32),
                      linear_depth=-position[..., 2], albedo=np.zeros((H, W, 3), np.float32), reflective=reflective,
                      roughness=np.zeros((H, W), np.float32), r0=rng.uniform(0.02, 0.9, (H, W, 3)).astype(np.float32),
                      shape_id=(np.arange(W)[None, :] // 10 + np.zeros((H, 1), int)).astype(np.int32),
                      valid=np.ones((H, W), bool))
    target_row, target_col = rng.integers(0, H // 2, (H, W)), rng.integers(0, W, (H, W))
    kind = rng.integers(0, 10, (H, W))  # 0: escaped, 1: behind the camera, else on the wall
    hit = reflective & (kind != 0)
    hit_position = np.where((kind == 1)[..., None], np.float32([0.0, 0.0, 3.0]),
                            position[target_row, target_col]).astype(np.float32)
    hit_position = np.where(hit[..., None], hit_position, 0.0).astype(np.float32)
    hit_normal = np.broadcast_to(np.float32([0, 0, 1]), (H, W, 3)).copy()
    reflection = np.where(hit[..., None], color[target_row, target_col] + rng.normal(0, 0.05, (H, W, 3)),
                          rng.uniform(0.0, 3.0, (H, W, 3)))
    reflection = np.where(reflective[..., None], np.clip(reflection, 0, None), 0.0).astype(np.float32)
    truth = Truth(reflection=reflection, hit=hit, hit_position=hit_position, hit_normal=hit_normal,
                  hit_geometric_normal=hit_normal.copy(), hit_distance=np.where(hit, 3.0, np.inf).astype(np.float32),
                  hit_shape=np.where(hit, gbuffer.shape_id[target_row, target_col], -1).astype(np.int32),
                  fresnel=fallback.fresnel(gbuffer), composite=np.zeros((H, W, 3), np.float32))
    truth.composite = composite_of(color, reflection, truth.fresnel, reflective).astype(np.float32)
    cubemap = Cubemap(faces=rng.uniform(0.0, 2.0, (6, 4, 4, 3)).astype(np.float32), probe=np.zeros(3),
                      proxy_min=-np.ones(3) * 10, proxy_max=np.ones(3) * 10)
    return gbuffer, truth, cubemap


def make_trace(gbuffer, truth, *, method: str = "screen", seed: int = 1, hits: bool = True):
    """SSR hits near the truth's on a random half of the reflective pixels (``hits``), misses elsewhere."""
    rng = np.random.default_rng(seed)
    hit = gbuffer.reflective & (rng.random((H, W)) < 0.5) if hits else np.zeros((H, W), bool)
    projected = gbuffer.camera.view_to_pixel(truth.hit_position.astype(np.float64))[..., :2]
    hit_pixel = np.where(hit[..., None], np.nan_to_num(projected) + rng.normal(0, 1.5, (H, W, 2)), np.nan)
    reasons = rng.choice([EndReason.BUDGET, EndReason.OFFSCREEN, EndReason.END, EndReason.THICKNESS], (H, W))
    return Trace(method=method, params=SSRParams().resolved(gbuffer.camera), hit=hit,
                 hit_pixel=hit_pixel.astype(np.float32),
                 hit_position=np.where(hit[..., None], truth.hit_position, 0.0).astype(np.float32),
                 march_steps=rng.integers(1, 50, (H, W)).astype(np.int32), refine_steps=np.zeros((H, W), np.int32),
                 color=np.where(hit[..., None], rng.uniform(0, 3, (H, W, 3)), 0.0).astype(np.float32),
                 confidence=np.where(hit, rng.random((H, W)), 0.0).astype(np.float32),
                 end_reason=np.where(gbuffer.reflective, np.where(hit, EndReason.HIT, reasons),
                                     EndReason.NOT_TRACED).astype(np.int32))


def srgb_reference(linear):
    """The formula srgb_encode had: both branches everywhere, then np.where."""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def test_srgb_encode_is_the_formula_bit_for_bit():
    rng = np.random.default_rng(3)
    values = np.concatenate([rng.uniform(-0.5, 1.5, 10_000).astype(np.float32),
                             np.float32([np.nan, np.inf, -np.inf, 0.0, -0.0, 0.0031308, 0.0031309, 1.0, 2.0])])
    for linear in (values, values.astype(np.float64), values.reshape(-1, 1)[:9_000].reshape(-1, 3)):
        kept = np.array(linear, copy=True)
        np.testing.assert_array_equal(images.srgb_encode(linear), srgb_reference(linear))
        np.testing.assert_array_equal(linear, kept)  # the input is never clipped in place


def test_tonemap_maps_non_finite_values_as_before():
    radiance = np.float32([[0.5, np.nan, np.inf], [-np.inf, 2.0, 1e-4]])
    for exposure in (0.3, 1.0, 7.0):
        expected = srgb_reference(np.nan_to_num(radiance, nan=0.0, posinf=1.0, neginf=0.0) * exposure)
        np.testing.assert_array_equal(images.tonemap(radiance, exposure=exposure), expected)
        finite = radiance[:, :2].copy()
        finite[0, 1] = 0.25
        np.testing.assert_array_equal(images.tonemap(finite, exposure=exposure), srgb_reference(finite * exposure))


def test_put_rows_is_fancy_assignment():
    rng = np.random.default_rng(4)
    for dtype, channels in ((np.float32, 3), (np.float64, 3), (np.float32, 1), (np.int32, 2)):
        out, expected = np.zeros((50, channels), dtype), np.zeros((50, channels), dtype)
        index = rng.choice(50, 20, replace=False)
        values = rng.uniform(-5, 5, (20, channels)).astype(dtype)
        expected[index] = values
        np.testing.assert_array_equal(fallback.put_rows(out, index, values), expected)


def resolve_reference(gbuffer, trace, cubemap, *, blend_mode, blur):
    """The whole-image resolve_variants the compact one replaced."""
    reflective = gbuffer.reflective
    cm, pccm = fallback.fallback_layers(gbuffer, cubemap)
    ssr_color = fallback.blur_along_screen_y(gbuffer, trace, pixels_per_metre=blur) if blur else trace.color
    # Without billboards, BBR falls back to the cubemap everywhere: its layer is CM's.
    fallback_color = {"none": np.zeros_like(gbuffer.color), "cm": cm, "pccm": pccm, "bbr": cm}
    layers = {}
    for name, variant in VARIANTS.items():
        behind = fallback_color[variant.fallback]
        if not variant.uses_ssr:
            layers[name] = behind
        elif variant.fallback == "none":
            layers[name] = np.where(trace.hit[..., None], ssr_color, 0.0)
        else:
            layers[name] = fallback.blend(ssr_color, trace.hit, trace.confidence, behind, blend_mode)
    layers = {k: np.where(reflective[..., None], v, 0.0).astype(np.float32) for k, v in layers.items()}
    f = fallback.fresnel(gbuffer)
    composites = {k: composite_of(gbuffer.color, v, f, reflective).astype(np.float32) for k, v in layers.items()}
    return layers, composites, f


@pytest.mark.parametrize("blend_mode", ["fade", "add", "binary"])
@pytest.mark.parametrize("blur", [0.0, 3.0])
def test_resolve_variants_equals_the_whole_image_computation(blend_mode, blur):
    gbuffer, truth, cubemap = make_view()
    trace = make_trace(gbuffer, truth)
    resolved = fallback.resolve_variants(gbuffer, trace, cubemap, blend_mode=blend_mode, blur=blur)
    layers, composites, f = resolve_reference(gbuffer, trace, cubemap, blend_mode=blend_mode, blur=blur)
    np.testing.assert_array_equal(resolved.fresnel, f)
    for variant in VARIANTS:
        assert resolved.reflection[variant].dtype == resolved.composite[variant].dtype == np.float32
        np.testing.assert_array_equal(resolved.reflection[variant], layers[variant])
        np.testing.assert_array_equal(resolved.composite[variant], composites[variant])


def test_fallback_layers_equal_the_whole_image_computation():
    gbuffer, _, cubemap = make_view(seed=12)
    cm, pccm = fallback.fallback_layers(gbuffer, cubemap)
    positions, directions = fallback.reflection_world(gbuffer)
    reflective = gbuffer.reflective
    np.testing.assert_array_equal(cm[reflective], fallback.cubemap_lookup(cubemap, directions[reflective]))
    corrected = fallback.pccm_directions(positions[reflective], directions[reflective], cubemap.probe,
                                         cubemap.proxy_min, cubemap.proxy_max)
    np.testing.assert_array_equal(pccm[reflective], fallback.cubemap_lookup(cubemap, corrected))
    assert not cm[~reflective].any() and not pccm[~reflective].any()


def pccm_reference(positions, directions, probe, box_min, box_max):
    """The pccm_directions whose reductions over the last axis the column operations replaced."""
    x = np.asarray(positions, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    lo, hi = np.asarray(box_min, dtype=np.float64), np.asarray(box_max, dtype=np.float64)
    slack = 1e-4 * float(np.max(hi - lo))
    near_box = np.all((x >= lo - slack) & (x <= hi + slack), axis=-1)
    x = np.clip(x, lo, hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        far_plane = np.where(d > 0, hi, lo)
        t_axes = np.where(d != 0, (far_plane - x) / d, np.inf)
    t_exit = np.min(t_axes, axis=-1)
    inside = near_box & np.isfinite(t_exit) & (t_exit >= 0)
    exit_point = x + d * np.where(inside, t_exit, 0.0)[..., None]
    corrected = exit_point - np.asarray(probe, dtype=np.float64)
    length = np.linalg.norm(corrected, axis=-1, keepdims=True)
    corrected = np.where(length > 1e-12, corrected / np.maximum(length, 1e-12), d)
    return np.where(inside[..., None], corrected, d / np.linalg.norm(d, axis=-1, keepdims=True))


def test_pccm_directions_equal_the_reductions_they_replaced():
    rng = np.random.default_rng(13)
    positions = rng.uniform(-12, 12, (5000, 3))  # inside and outside the box
    positions[:500, 1] = -10.0 - 1e-5 * rng.random(500)  # a hair under the floor: clamped onto it
    directions = rng.normal(0, 1, (5000, 3))
    directions[:100, 0] = 0.0  # parallel to a pair of faces
    for shape in ((5000, 3), (50, 100, 3)):
        got = fallback.pccm_directions(positions.reshape(shape), directions.reshape(shape), (1.0, 2.0, 0.5),
                                       (-10.0, -10.0, -10.0), (10.0, 10.0, 10.0))
        want = pccm_reference(positions.reshape(shape), directions.reshape(shape), (1.0, 2.0, 0.5),
                              (-10.0, -10.0, -10.0), (10.0, 10.0, 10.0))
        np.testing.assert_array_equal(got, want)


def oracle_reference(gbuffer, truth, *, neighbourhood, mask):
    """The whole-image oracle_reflection the compact one replaced."""
    shape = gbuffer.reflective.shape
    height, width = shape
    position = truth.hit_position.astype(np.float64)
    projected = gbuffer.camera.view_to_pixel(position)
    x, y = projected[..., 0], projected[..., 1]
    with np.errstate(invalid="ignore"):
        inside = (position[..., 2] < 0) & (x >= 0) & (x < width) & (y >= 0) & (y < height)
    defined = mask & truth.hit & inside
    col = np.where(defined, np.floor(np.where(defined, x, 0.0)), 0).astype(np.int64)
    row = np.where(defined, np.floor(np.where(defined, y, 0.0)), 0).astype(np.int64)
    if neighbourhood == 3:
        best_row, best_col = row.copy(), col.copy()
        best = np.full(shape, np.inf)
        offsets = [(0, 0)] + [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
        for dr, dc in offsets:
            r, c = row + dr, col + dc
            on_image = defined & (r >= 0) & (r < height) & (c >= 0) & (c < width)
            r, c = np.clip(r, 0, height - 1), np.clip(c, 0, width - 1)
            same_shape = on_image & (gbuffer.shape_id[r, c] == truth.hit_shape)
            distance = np.mean(np.abs(gbuffer.color[r, c].astype(np.float64) - truth.reflection), axis=-1)
            closer = same_shape & (distance < best)
            best = np.where(closer, distance, best)
            best_row, best_col = np.where(closer, r, best_row), np.where(closer, c, best_col)
        row, col = best_row, best_col
    reflection = np.where(defined[..., None], gbuffer.color[row, col], 0.0).astype(np.float32)
    return reflection, defined, row, col


@pytest.mark.parametrize("neighbourhood", [1, 3])
def test_oracle_equals_the_whole_image_computation(neighbourhood):
    gbuffer, truth, _ = make_view(seed=5)
    mask = gbuffer.reflective & (np.random.default_rng(6).random((H, W)) < 0.8)
    oracle = errors.oracle_reflection(gbuffer, truth, neighbourhood=neighbourhood, mask=mask)
    expected = oracle_reference(gbuffer, truth, neighbourhood=neighbourhood, mask=mask)
    assert oracle.defined.sum() > 100  # most of the 40 x 30 x 0.6 x 0.8 x 0.8 pixels: a real check
    for got, want in zip(oracle, expected):
        # The indices became int32 after this reference was written (half the memory): same values.
        assert got.dtype == (np.int32 if want.dtype == np.int64 else want.dtype)
        np.testing.assert_array_equal(got, want)


def outcome_reference(gbuffer, truth, trace, category, tolerance):
    """The whole-image outcome of classify that the compact one replaced."""
    from ssrtruth.classes import _MISS_BY_END_REASON, Outcome

    camera, reflective = gbuffer.camera, gbuffer.reflective
    outcome = np.full(category.shape, Outcome.NONE, dtype=np.uint8)
    ssr_hit = trace.hit & reflective
    with np.errstate(invalid="ignore", divide="ignore"):
        projected = camera.view_to_pixel(truth.hit_position.astype(np.float64))
    distance = np.linalg.norm(trace.hit_pixel.astype(np.float64) - projected[..., :2], axis=-1)
    ssr_depth = -trace.hit_position[..., 2].astype(np.float64)
    truth_depth = -truth.hit_position[..., 2].astype(np.float64)
    visible = (category == errors.Category.VISIBLE) & truth.hit
    x, y = np.nan_to_num(trace.hit_pixel[..., 0]), np.nan_to_num(trace.hit_pixel[..., 1])
    h, w = reflective.shape
    fetch_row = np.clip(np.floor(y), 0, h - 1).astype(np.int64)
    fetch_col = np.clip(np.floor(x), 0, w - 1).astype(np.int64)
    same_side = np.sum(gbuffer.normal[fetch_row, fetch_col] * truth.hit_normal, axis=-1) >= tolerance.normal_cosine
    same_depth = np.abs(ssr_depth - truth_depth) <= tolerance.category.depth_relative * truth_depth
    agrees = visible & same_side & (distance <= tolerance.pixels) & same_depth
    for reason, miss in _MISS_BY_END_REASON.items():
        outcome[reflective & ~ssr_hit & (trace.end_reason == reason)] = miss
    outcome[ssr_hit] = Outcome.WRONG
    outcome[ssr_hit & agrees] = Outcome.CORRECT
    outcome[~reflective] = Outcome.NONE
    return outcome


def test_classify_equals_the_whole_image_computation():
    from ssrtruth.categories import truth_categories
    from ssrtruth.classes import ErrorTolerance, Outcome, classify

    gbuffer, truth, _ = make_view(seed=16)
    trace = make_trace(gbuffer, truth, seed=17)
    tolerance = ErrorTolerance(pixels=2.5)
    category = truth_categories(gbuffer, truth, tolerance=tolerance.category)
    expected = outcome_reference(gbuffer, truth, trace, category, tolerance)
    assert {Outcome.CORRECT, Outcome.WRONG, Outcome.BUDGET} <= set(np.unique(expected[gbuffer.reflective]))
    for classes in (classify(gbuffer, truth, trace, tolerance=tolerance),
                    classify(gbuffer, truth, trace, tolerance=tolerance, categories=category)):
        np.testing.assert_array_equal(classes.category, category)
        np.testing.assert_array_equal(classes.outcome, expected)
        assert classes.outcome.dtype == classes.code.dtype == np.uint8


def test_shared_compare_equals_compare_alone():
    """What one view's calls share (fallbacks, oracles, noise, displayed truth, image metrics)
    changes no number of any method, in either order."""
    gbuffer, truth, cubemap = make_view(seed=7)
    traces = [make_trace(gbuffer, truth, method="screen", seed=8), make_trace(gbuffer, truth, method="view", seed=9)]
    alone = [errors.compare(gbuffer, truth, t, cubemap, exposure=0.7) for t in traces]
    for order in ([0, 1], [1, 0]):
        shared = {}
        for i in order:
            metrics, classes, layers = errors.compare(gbuffer, truth, traces[i], cubemap, exposure=0.7, shared=shared)
            assert metrics.to_dict() == alone[i][0].to_dict()
            np.testing.assert_array_equal(classes.code, alone[i][1].code)
            for kind in ("reflection", "composite", "oracle", "error"):
                for name, image in layers[kind].items():
                    np.testing.assert_array_equal(image, alone[i][2][kind][name])
    assert all(v.flip is not None and v.ssim is not None for v in alone[0][0].composite.values())


def test_noise_floor_of_compare_is_the_whole_image_one():
    gbuffer, truth, cubemap = make_view(seed=14)
    rng = np.random.default_rng(15)
    gbuffer.color_stderr = rng.uniform(0, 0.02, (H, W, 3)).astype(np.float32)
    truth.reflection_stderr = rng.uniform(0, 0.02, (H, W, 3)).astype(np.float32)
    metrics, classes, _ = errors.compare(gbuffer, truth, make_trace(gbuffer, truth), cubemap, perceptual=False)
    on_screen = gbuffer.reflective & (classes.category != errors.Category.ESCAPED) & \
        (classes.category != errors.Category.OFFSCREEN)
    oracle = errors.oracle_reflection(gbuffer, truth, mask=on_screen)
    expected = errors._noise_floor(errors.noise_floor(gbuffer, truth, oracle), classes.code.ravel().astype(np.int64))
    assert expected.all is not None and expected.all > 0
    assert metrics.noise_floor == expected


def test_each_distinct_displayed_composite_is_measured_once(monkeypatch):
    """Without a hit, SSR+CM is CM and SSR+PCCM is PCCM (fade: 0 SSR + 1 fallback): FLIP and
    SSIM run on SSR, CM and PCCM only, and a second method without a hit adds nothing."""
    calls = []
    measured = errors._perceptual_metrics

    def counting(reference, test, mask):
        calls.append(test)
        return measured(reference, test, mask)

    monkeypatch.setattr(errors, "_perceptual_metrics", counting)
    gbuffer, truth, cubemap = make_view(seed=10)
    shared = {}
    first, _, _ = errors.compare(gbuffer, truth, make_trace(gbuffer, truth, hits=False), cubemap, shared=shared)
    assert len(calls) == 3
    assert first.composite["ssr+cm"] == first.composite["cm"] and first.composite["ssr+pccm"] == first.composite["pccm"]
    assert first.composite["ssr"] != first.composite["cm"]
    second, _, _ = errors.compare(gbuffer, truth, make_trace(gbuffer, truth, method="view", hits=False), cubemap,
                                  shared=shared)
    assert len(calls) == 3 and second.composite == first.composite
    errors.compare(gbuffer, truth, make_trace(gbuffer, truth, method="view", seed=11), cubemap, shared=shared)
    assert len(calls) == 6  # with hits: SSR, SSR+CM and SSR+PCCM are new images


def test_bench_run_stage_timer_counts_calls_and_restores_the_functions():
    """`bench run` times the stages of a run by wrapping the functions the jobs call; the
    wrappers count each call under the SSR method it is for and go away afterwards."""
    from ssrtruth import bench

    original = images.tonemap
    stages = (("tone map", "ssrtruth.images", "tonemap", 0, None),
              ("compare", "ssrtruth.errors", "compare", 1, "trace"),
              ("gone", "ssrtruth.images", "no_such_function", 0, None))  # a stage the code lost: skipped
    gbuffer, truth, cubemap = make_view(seed=18)
    with bench._timed_stages(stages) as seconds:
        images.tonemap(np.ones((2, 2, 3), np.float32))
        errors.compare(gbuffer, truth, make_trace(gbuffer, truth, method="view"), cubemap, perceptual=False)
    assert images.tonemap is original and not hasattr(images, "no_such_function")
    assert set(seconds) == {"tone map", "compare view"}
    assert seconds["compare view"][1] == 1 and seconds["compare view"][2] == 1
    # compare imports tonemap when it runs, as the jobs import their stages: its calls count too.
    assert seconds["tone map"][1] > 1
    assert all(entry[0] >= 0 and entry[3] >= 0 for entry in seconds.values())


def test_fast_then_perceptual_calls_on_one_shared_view():
    """A view first compared without the perceptual metrics, then with them, gets the numbers
    of a fresh comparison with them (the fallbacks' composites are displayed again for FLIP)."""
    gbuffer, truth, cubemap = make_view(seed=19)
    trace = make_trace(gbuffer, truth, seed=20)
    shared = {}
    fast, _, _ = errors.compare(gbuffer, truth, trace, cubemap, shared=shared, perceptual=False)
    assert all(v.flip is None and v.ssim is None for v in fast.composite.values())
    full, _, _ = errors.compare(gbuffer, truth, trace, cubemap, shared=shared)
    assert full.to_dict() == errors.compare(gbuffer, truth, trace, cubemap)[0].to_dict()
    assert {v: m.psnr for v, m in full.composite.items()} == {v: m.psnr for v, m in fast.composite.items()}


def test_pixel_errors_in_blocks_equal_one_block(monkeypatch):
    """compare takes its per-pixel errors in blocks of errors._BLOCK pixels (temporaries of one
    block, not of the image): blocks of 7 pixels, with a last partial block, give every number and
    layer of one block holding all of them."""
    gbuffer, truth, cubemap = make_view(seed=21)
    traces = [make_trace(gbuffer, truth, method="screen", seed=22), make_trace(gbuffer, truth, method="view", seed=23)]
    assert int(gbuffer.reflective.sum()) % 7 != 0  # a partial last block

    def compared(block):
        monkeypatch.setattr(errors, "_BLOCK", block)
        shared = {}
        return [errors.compare(gbuffer, truth, t, cubemap, exposure=0.7, shared=shared) for t in traces]

    whole, blocks = compared(W * H), compared(7)
    for (metrics, classes, layers), (expected, expected_classes, expected_layers) in zip(blocks, whole):
        assert metrics.to_dict() == expected.to_dict()
        for kind in ("reflection", "composite", "oracle", "error"):
            for name, image in layers[kind].items():
                np.testing.assert_array_equal(image, expected_layers[kind][name])


def test_pixel_errors_are_the_whole_array_formulas():
    """Each per-pixel error of errors._pixel_errors, taken in blocks, is the formula on the whole
    (N, 3) arrays at once, bit for bit (the error map value is the mean over RGB)."""
    gbuffer, truth, cubemap = make_view(seed=24)
    view = errors._View(gbuffer, truth, 0.7)
    rng = np.random.default_rng(25)
    reflection = rng.uniform(0, 3, view.reference.shape).astype(np.float32)
    reflection[0] = [np.nan, np.inf, -np.inf]  # the tone map's non-finite values, in one block only
    composite = rng.uniform(0, 3, view.reference.shape).astype(np.float32)
    old_block, errors._BLOCK = errors._BLOCK, 5
    try:
        pixel = errors._pixel_errors(reflection, composite, view)
    finally:
        errors._BLOCK = old_block
    difference = reflection.astype(np.float64) - view.reference
    shown = images.tonemap(composite, exposure=0.7)
    expected = {"absolute": np.abs(difference).sum(axis=1), "squared": np.square(difference).sum(axis=1),
                "fresnel": (view.fresnel * np.abs(difference)).sum(axis=1),
                "display": np.abs(images.tonemap(reflection, exposure=0.7) - view.reference_display).sum(axis=1),
                "display_composite": np.abs(shown - view.composite_display).sum(axis=1),
                "error": np.mean(np.abs(difference), axis=-1)}
    for name, values in expected.items():
        np.testing.assert_array_equal(getattr(pixel, name), values, err_msg=name)
    np.testing.assert_array_equal(pixel.shown, shown)


def test_perceptual_crops_are_made_in_the_workers_from_float32_pixels(monkeypatch):
    """FLIP and SSIM see each composite's crop as the float32 copy of its float64 display (the
    crops are built from float32 pixels, one per worker at a time): the same crop, bit for bit."""
    gbuffer, truth, cubemap = make_view(seed=26)
    trace = make_trace(gbuffer, truth, seed=27)
    seen = []
    measured = errors._perceptual_metrics

    def recording(reference, test, mask):
        seen.append(test)
        return measured(reference, test, mask)

    monkeypatch.setattr(errors, "_perceptual_metrics", recording)
    metrics, _, layers = errors.compare(gbuffer, truth, trace, cubemap, exposure=0.7)
    view = errors._View(gbuffer, truth, 0.7)
    expected = []
    for variant in ("ssr", "ssr+cm", "ssr+pccm", "cm", "pccm"):
        crop = images.tonemap(gbuffer.color[view.crop], exposure=0.7)  # the displayed crop in float64
        crop[view.crop_mask] = images.tonemap(layers["composite"][variant][gbuffer.reflective], exposure=0.7)
        expected.append(crop.astype(np.float32))
    # Two workers: the calls may come in either order.
    assert len(seen) == len(expected) and all(test.dtype == np.float32 for test in seen)
    assert sorted(next(i for i, crop in enumerate(expected) if np.array_equal(test, crop)) for test in seen) == \
        list(range(len(expected)))


def test_flip_on_the_reflective_crop_is_flip_on_the_whole_image():
    """FLIP is local (errors.FLIP_REACH): on a crop of the reflective pixels' bounding box plus that
    margin, its values there are the whole image's, bit for bit, and the mean compare reports is the
    whole image's mean over the reflective pixels. A margin 2 pixels short of the reach changes them."""
    import flip_evaluator

    rng = np.random.default_rng(28)
    height, width = 120, 160
    reference = rng.random((height, width, 3)).astype(np.float32)
    reflective = np.zeros((height, width), bool)
    reflective[40:80, 50:110] = rng.random((40, 60)) < 0.9  # a ragged region well inside the image
    test = reference.copy()
    test[reflective] = rng.random((int(reflective.sum()), 3)).astype(np.float32)

    def flip_map(a, b):
        values, _, _ = flip_evaluator.evaluate(a, b, "LDR", inputsRGB=True, applyMagma=False, computeMeanError=False)
        return np.asarray(values).reshape(a.shape[:2])

    whole = flip_map(reference, test)
    crop = errors._reflective_crop(reflective)
    np.testing.assert_array_equal(flip_map(reference[crop], test[crop])[reflective[crop]], whole[reflective])
    _, flip = errors._perceptual_metrics(reference[crop], test[crop], reflective[crop])
    assert flip == float(whole[reflective].mean())
    short = errors._reflective_crop(reflective, margin=errors.FLIP_REACH - 2)
    assert not np.array_equal(flip_map(reference[short], test[short])[reflective[short]], whole[reflective])
