"""The ``hiz`` march: its min-depth pyramid against a brute-force minimum, the
Dr.Jit kernel against the numpy reference (tests/ssr_reference_hiz.py) pixel
for pixel, its bad input, and what the hierarchy is for (fewer depth reads
than ``screen`` for the same hits).

Bounds: HIZ in tests/tolerances.py, with how they were measured.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import save_failure_images
from ssr_checks import assert_kernel_reused, reference_agreement, upload_cache
from ssr_reference_hiz import brute_force_pyramid, reference_trace_hiz
from ssrtruth.exceptions import InputError
from ssrtruth.kernels.pyramid import flatten_pyramid, min_depth_pyramid
from ssrtruth.ssr_params import SSRParams, hiz_level_limit
from ssrtruth.vocabulary import EndReason
from tolerances import HIZ

SMALL = (96, 54)


# ------------------------------------------------------------------ pyramid
@pytest.mark.parametrize("size", [(1, 1), (2, 1), (7, 5), (33, 17), (96, 54), (64, 64)])
def test_pyramid_is_the_minimum_over_each_texel_footprint(size):
    width, height = size
    rng = np.random.default_rng(width * 1000 + height)
    depth = rng.uniform(0.1, 50.0, size=(height, width)).astype(np.float32)
    depth[rng.random((height, width)) < 0.2] = np.inf  # background
    levels = hiz_level_limit(width, height)
    ours = min_depth_pyramid(depth, levels=levels)
    expected = brute_force_pyramid(depth.astype(np.float64), levels)
    assert len(ours) == levels
    for level, (a, b) in enumerate(zip(ours, expected)):
        assert a.dtype == np.float32
        assert a.shape == (-(-height // 2**level), -(-width // 2**level)), level
        np.testing.assert_array_equal(a, b.astype(np.float32))  # a minimum is exact
    # the coarsest level covers the whole image in one texel
    assert ours[-1].shape == (1, 1) and ours[-1][0, 0] == depth.min()
    values, offsets, widths = flatten_pyramid(ours)
    assert values.size == sum(a.size for a in ours) and offsets[0] == 0 and widths[0] == width
    last = ours[-1]
    assert values[offsets[-1]] == last[0, 0]


def test_pyramid_odd_edge_keeps_every_pixel():
    # The nearest pixel sits in the last (odd) row and column: a floor-sized
    # 2x2 reduction would drop it at level 1.
    depth = np.full((5, 7), 10.0, dtype=np.float32)
    depth[4, 6] = 1.0
    pyramid = min_depth_pyramid(depth, levels=4)
    assert [level.shape for level in pyramid] == [(5, 7), (3, 4), (2, 2), (1, 1)]
    assert pyramid[1][2, 3] == 1.0 and pyramid[2][1, 1] == 1.0 and pyramid[3][0, 0] == 1.0
    assert pyramid[1][0, 0] == 10.0


@pytest.mark.parametrize("width, height, limit", [(1, 1, 1), (2, 1, 2), (3, 3, 3), (4, 4, 3), (5, 2, 4),
                                                  (96, 54, 8), (640, 360, 11), (1920, 1080, 12)])
def test_level_limit(width, height, limit):
    assert hiz_level_limit(width, height) == limit
    assert 2 ** (limit - 1) >= max(width, height) > 2 ** (limit - 2) or limit == 1


def test_pyramid_bad_input():
    with pytest.raises(InputError, match=r"^levels 9: must be an integer between 1 and 8 for a 96x54 image$"):
        min_depth_pyramid(np.ones((54, 96)), levels=9)
    with pytest.raises(InputError, match="^levels 0: "):
        min_depth_pyramid(np.ones((54, 96)), levels=0)
    with pytest.raises(InputError, match="^depth .shape"):
        min_depth_pyramid(np.ones(5), levels=1)
    with pytest.raises(InputError, match="^depth: has NaN"):
        min_depth_pyramid(np.array([[1.0, np.nan]]), levels=1)


# --------------------------------------------------------------- parameters
@pytest.mark.parametrize("value", [0, 33, -1, True, 2.0, "4"])
def test_bad_level_count(value):
    with pytest.raises(InputError, match="^hiz_levels .*: must be an integer between 1 and 32$") as caught:
        SSRParams(hiz_levels=value)
    assert caught.value.parameter == "hiz_levels"


def test_level_count_above_what_the_size_allows_is_one_line():
    from ssrtruth.camera import Camera

    camera = Camera(96, 54, 0.8, 0.1, 100.0, np.eye(4))
    assert SSRParams().resolved(camera).hiz_levels == 8
    assert SSRParams(hiz_levels=3).resolved(camera).hiz_levels == 3
    with pytest.raises(InputError) as caught:
        SSRParams(hiz_levels=9).resolved(camera)
    message = str(caught.value)
    assert message.startswith("hiz_levels 9: must be at most 8 for a 96x54 image") and "\n" not in message
    assert caught.value.parameter == "hiz_levels"
    assert "hiz_levels" in SSRParams().to_dict()


# ------------------------------------------------------ kernel vs reference
@pytest.fixture(scope="module")
def small_gbuffers(render_cache):
    return {scene: render_cache.views(scene, view, size=SMALL)[0]
            for scene, view in (("mirror-sphere", "front"), ("atrium", "nave"), ("table-room", "table"))}


CASES = [
    ("mirror-sphere", SSRParams()),
    ("atrium", SSRParams()),
    ("table-room", SSRParams()),
    ("table-room", SSRParams(thickness=0.05)),
    ("atrium", SSRParams(depth="ndc", thickness=0.002)),
    # a short budget binds (FidelityFX's sample uses 128; 8 ends most rays here)
    ("atrium", SSRParams(max_steps=8)),
    # one level: no hierarchy, a cell-by-cell march; three: a shallow pyramid
    ("atrium", SSRParams(hiz_levels=1)),
    ("mirror-sphere", SSRParams(hiz_levels=3, min_hit_distance=0.0, edge_fade=0.0)),
]


def _compare(ours, reference, reflective):
    m = reference_agreement(ours, reference, reflective)
    return m["hit"], m["steps"], m["reason"]


@pytest.mark.parametrize("scene, params", CASES, ids=[f"{s}-{i}" for i, (s, _) in enumerate(CASES)])
def test_kernel_matches_reference(request, small_gbuffers, scene, params):
    from ssrtruth.ssr import trace

    gbuffer = small_gbuffers[scene]
    ours = trace(gbuffer, method="hiz", params=params)
    reference = reference_trace_hiz(gbuffer, params=params)
    reflective = gbuffer.reflective
    same_hit, same_steps, same_reason = _compare(ours, reference, reflective)
    if min(same_hit, same_steps, same_reason) < HIZ.agreement:
        save_failure_images(f"ssr-hiz-{request.node.callspec.id}", ours=ours.hit, reference=reference["hit"],
                            steps_differ=(ours.march_steps != reference["march_steps"]) & reflective)
    # (a budget of 8 reads leaves 9 % of atrium's rays with a hit)
    assert reference["hit"][reflective].mean() > (0.05 if params.max_steps else 0.2), "the case should have hits"
    assert same_hit >= HIZ.agreement, f"hit masks agree on {same_hit:.4f} of reflective pixels"
    assert same_steps >= HIZ.agreement, f"step counts agree on {same_steps:.4f} of reflective pixels"
    assert same_reason >= HIZ.agreement, f"end reasons agree on {same_reason:.4f} of reflective pixels"
    resolved = params.resolved(gbuffer.camera)
    assert np.all(ours.march_steps <= resolved.max_steps) and not ours.refine_steps.any()
    assert np.all(ours.end_reason[~reflective] == EndReason.NOT_TRACED) and not ours.hit[~reflective].any()
    both = ours.hit & reference["hit"]
    pixel_error = np.abs(ours.hit_pixel[both] - reference["hit_pixel"][both]).max(axis=-1)
    assert pixel_error.max(initial=0.0) <= HIZ.hit_pixel_px, f"hit pixels differ by up to {pixel_error.max():.2e}"
    position_error = np.abs(ours.hit_position[both] - reference["hit_position"][both]).max()
    assert position_error <= 1e-3 * max(1.0, float(np.abs(reference["hit_position"][both]).max()))
    np.testing.assert_allclose(ours.color[both], reference["color"][both], atol=1e-6)
    np.testing.assert_allclose(ours.confidence[both], reference["confidence"][both], atol=1e-4)
    assert np.all(np.isnan(ours.hit_pixel[~ours.hit]))
    if params.max_steps is not None:
        assert (reference["end_reason"][reflective] == EndReason.BUDGET).mean() > 0.3, "the budget should bind"


#: Thickness 1e-4 m rejects every side-wall hit here (pillar-room depths ~1-10 m) while
#: depth-plane crossings inside a pixel (delta 0) still hit. Thickness exactly 0 is a
#: float tie: after a descent at a depth-plane crossing the ray's depth equals zmin up
#: to rounding, so float32 and float64 disagree on ~1.4 % of these rays.
RANDOM_CASES = [SSRParams(), SSRParams(max_steps=6), SSRParams(thickness=1e-4), SSRParams(hiz_levels=2)]


@pytest.mark.mitsuba
@pytest.mark.parametrize("params", RANDOM_CASES, ids=[f"random-{i}" for i in range(len(RANDOM_CASES))])
def test_every_end_reason_on_random_rays(params):
    """Rays in every direction (towards the camera and away, across and off
    the screen) in the analytic pillar room: kernel and reference agree, every
    reported hit lies on its ray, and every reason occurs."""
    from test_ssr_reference import check_reported_hits, random_rays_scene

    from ssrtruth.ssr import trace

    gbuffer, R = random_rays_scene()
    reference = reference_trace_hiz(gbuffer, params=params)
    check_reported_hits(gbuffer, reference, R)
    ours = trace(gbuffer, method="hiz", params=params)
    reflective = gbuffer.reflective
    for name, share in zip(("hit", "steps", "end reason"), _compare(ours, reference, reflective)):
        assert share >= HIZ.agreement, f"{name} agrees on {share:.4f} of reflective pixels"
    reasons = set(np.unique(reference["end_reason"][reflective]))
    assert {EndReason.HIT, EndReason.OFFSCREEN, EndReason.END} <= reasons
    assert (EndReason.BUDGET in reasons) == (params.max_steps is not None)
    budget = params.resolved(gbuffer.camera).max_steps
    steps = reference["march_steps"]
    assert np.all(steps <= budget) and np.all(steps[reference["end_reason"] == EndReason.BUDGET] == budget)
    towards = R[..., 2] > 0
    if params.thickness >= 1e-3:
        assert (reference["hit"] & towards & reflective).any(), "rays towards the camera find hits too"
    else:
        # No side-wall hit survives; rays towards the camera have no depth plane
        # (they can only enter a surface through a cell's side), so none hits.
        assert EndReason.THICKNESS in reasons
        assert not (reference["hit"] & towards).any()
        assert (reference["hit"] & ~towards).any()


def test_new_parameter_values_reuse_the_compiled_kernel(small_gbuffers):
    from ssrtruth.ssr import trace

    gbuffer = small_gbuffers["atrium"]
    trace(gbuffer, method="hiz", params=SSRParams(thickness=0.2, max_steps=100, hiz_levels=5))
    result = assert_kernel_reused(gbuffer, "hiz", SSRParams(thickness=0.3, max_steps=120, hiz_levels=7,
                                                             edge_fade=0.2, min_hit_distance=1.5))
    assert result.hit.any()


def test_fewer_depth_reads_than_screen_for_the_same_hits(render_cache):
    """What the hierarchy is for: at 320x180 on atrium, ``hiz`` reads the depth
    buffer HIZ.fewer_reads_than_screen times less often than ``screen`` (march
    plus refinement samples), and hits where ``screen`` hits."""
    from ssrtruth.ssr import trace

    gbuffer = render_cache.views("atrium")[0]
    screen = trace(gbuffer, method="screen")
    hiz = trace(gbuffer, method="hiz")
    reflective = gbuffer.reflective
    screen_reads = (screen.march_steps + screen.refine_steps)[reflective].mean()
    hiz_reads = hiz.march_steps[reflective].mean()
    assert screen_reads >= HIZ.fewer_reads_than_screen * hiz_reads, (screen_reads, hiz_reads)
    same_hit = (screen.hit == hiz.hit)[reflective].mean()
    assert same_hit >= HIZ.same_hits_as_screen, same_hit


# --------------------------------------------------------------- GLSL pass
GL_SCENES = ("mirror-sphere", "atrium", "cornell-mirror", "table-room", "nave")
GL_VARIANTS = (
    ("atrium", SSRParams(depth="ndc", thickness=0.002)),
    ("table-room", SSRParams(depth="ndc", thickness=0.002)),
    ("mirror-sphere", SSRParams(max_steps=64, hiz_levels=4, thickness=0.1, edge_fade=0.0, min_hit_distance=0.0)),
    ("cornell-mirror", SSRParams(max_steps=64, hiz_levels=4, thickness=0.1, edge_fade=0.0, min_hit_distance=0.0)),
)


@pytest.fixture(scope="module")
def uploaded(_gl_session, render_cache):
    """``get(scene) -> (gbuffer, GBufferTextures)`` at 320x180, once per module."""
    yield from upload_cache(_gl_session, render_cache)


def test_glsl_pyramid_equals_numpy(gl_context, uploaded):
    from ssrtruth.raster.pyramid import pyramid_pass, pyramid_size, read_pyramid

    gbuffer, textures = uploaded("atrium")
    linear = np.where(gbuffer.valid, gbuffer.linear_depth, np.inf)
    for levels in (1, 4, hiz_level_limit(gbuffer.width, gbuffer.height)):
        texture = pyramid_pass(gl_context, textures, levels=levels)
        assert texture.size == pyramid_size(gbuffer.width, gbuffer.height, levels)
        for level, (got, expected) in enumerate(zip(read_pyramid(texture, levels),
                                                    min_depth_pyramid(linear, levels=levels))):
            rows, cols = expected.shape
            np.testing.assert_array_equal(got[:rows, :cols], expected, err_msg=f"level {level} of {levels}")
            assert np.isinf(got[rows:]).all() and np.isinf(got[:, cols:]).all(), "padding must be +inf"
    # 320x180 allows 10 levels (level 9: one texel of 512 px)
    with pytest.raises(InputError, match="^hiz_levels 11: must be an integer between 1 and 10 for a 320x180 image$"):
        pyramid_pass(gl_context, textures, levels=11)


def _check_glsl(ctx, uploaded, scene, params):
    from ssrtruth.raster.ssr import trace as glsl_trace
    from ssrtruth.ssr import trace

    gbuffer, textures = uploaded(scene)
    glsl = glsl_trace(ctx, textures, method="hiz", params=params)
    drjit = trace(gbuffer, method="hiz", params=params)
    reflective = gbuffer.reflective
    both = glsl.hit & drjit.hit
    distance = np.hypot(*(glsl.hit_pixel - drjit.hit_pixel)[both].T)
    hit_share = (glsl.hit == drjit.hit)[reflective].mean()
    step_share = ((glsl.march_steps == drjit.march_steps) & (glsl.refine_steps == 0))[reflective].mean()
    reason_share = (glsl.end_reason == drjit.end_reason)[reflective].mean()
    if hit_share < HIZ.glsl_hit_mask_share or step_share < HIZ.glsl_step_share:
        save_failure_images(f"raster-hiz-{scene}", glsl_hit=glsl.hit, drjit_hit=drjit.hit,
                            steps_differ=glsl.march_steps != drjit.march_steps)
    assert drjit.hit[reflective].mean() > 0.1, "the case should have hits to compare"
    assert hit_share >= HIZ.glsl_hit_mask_share, f"hit masks agree on {hit_share:.4f}"
    assert step_share >= HIZ.glsl_step_share, f"step counts agree on {step_share:.4f}"
    assert reason_share >= HIZ.glsl_step_share, f"end reasons agree on {reason_share:.4f}"
    assert distance.max(initial=0.0) <= HIZ.glsl_hit_pixel_px, f"hit pixels up to {distance.max():.3f} px apart"
    assert np.all(glsl.color == drjit.color, axis=-1)[both].mean() >= HIZ.glsl_hit_mask_share
    assert not glsl.hit[~reflective].any() and np.all(glsl.end_reason[~reflective] == EndReason.NOT_TRACED)
    return glsl


@pytest.mark.parametrize("scene", GL_SCENES)
def test_glsl_matches_drjit(gl_context, uploaded, scene):
    _check_glsl(gl_context, uploaded, scene, SSRParams())


@pytest.mark.parametrize("scene, params", GL_VARIANTS, ids=[f"{s}-{i}" for i, (s, _) in enumerate(GL_VARIANTS)])
def test_glsl_matches_drjit_variants(gl_context, uploaded, scene, params):
    glsl = _check_glsl(gl_context, uploaded, scene, params)
    if params.max_steps:
        assert glsl.march_steps.max() <= params.max_steps


def test_glsl_new_parameter_values_compile_nothing(gl_context, uploaded):
    from ssrtruth.raster.ssr import ssr_pass

    _, textures = uploaded("cornell-mirror")
    ssr_pass(gl_context, textures, method="hiz")
    compiled = (len(gl_context.extra["ssrtruth.programs"]), len(gl_context.extra["ssrtruth.hiz.programs"]))
    _check_glsl(gl_context, uploaded, "cornell-mirror", SSRParams(max_steps=30, hiz_levels=6, thickness=0.05))
    assert (len(gl_context.extra["ssrtruth.programs"]), len(gl_context.extra["ssrtruth.hiz.programs"])) == compiled


@pytest.mark.slow  # a whole raster pipeline
@pytest.mark.mitsuba  # the pipeline draws the scene Mitsuba loaded
def test_pipeline_times_the_pyramid_pass_apart(gl_context):
    from ssrtruth.raster.pipeline import pipeline
    from ssrtruth.ssr import trace

    result = pipeline("mirror-sphere", size=(96, 54), methods=("hiz",), frames=2, cubemap_size=16,
                      ctx=gl_context)
    assert len(result.timings["pyramid-hiz"]) == 2 and len(result.timings["ssr-hiz"]) == 2
    summary = result.summary()
    parts = ("gbuffer", "resolve", "pyramid-hiz", "ssr-hiz", "composite-hiz")
    expected = sum(summary["passes"][name]["median_ms"] for name in parts)
    assert summary["frames"]["hiz"]["frame_ms"] == pytest.approx(expected)
    # the pipeline's own G-buffer, traced by the kernel: the GLSL pass agrees with it
    glsl = result.traces["hiz"]
    drjit = trace(result.gbuffer, method="hiz")
    reflective = result.gbuffer.reflective
    assert glsl.hit[reflective].any()
    assert (glsl.hit == drjit.hit)[reflective].mean() >= HIZ.glsl_hit_mask_share
