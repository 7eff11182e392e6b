"""The ``dda`` method (McGuire & Mara 2014): its numpy reference on the analytic
room of tests/test_ssr_reference.py (a level camera over a reflective floor
``y = -1`` facing a wall ``z = -6``, 64x36), the Dr.Jit kernel against the
reference on rendered and random-ray G-buffers, the GLSL pass against the
kernel, and bad parameters.

Samples sit ``(k + o) stride`` pixels along the major axis from the origin
(``o``: the jittered offset); each covers the ray's depth range over its step
and hits where that range meets ``[scene, scene + thickness]``. The tolerances
are DDA in tests/tolerances.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import save_failure_images
from ssr_checks import assert_kernel_reused, glsl_and_drjit, reference_agreement
from ssr_reference_dda import reference_dda_trace
from test_ssr_reference import (FLOOR, MISS_REASONS, PILLAR, WALL, check_reported_hits, floor_mirror_truth,
                                make_scene, normal_for, only_pixel, pixel_distance)
from tolerances import DDA, KERNEL, RASTER_SSR
from ssrtruth.exceptions import InputError
from ssrtruth.ssr_params import DDA_JITTER_PATTERN, SSRParams
from ssrtruth.vocabulary import METHODS, EndReason


@pytest.fixture(scope="module")
def room():
    return make_scene()


def floor_rays(gbuffer):
    P, R, _, _ = floor_mirror_truth(gbuffer)
    return P, R / np.linalg.norm(R, axis=-1, keepdims=True)


# ------------------------------------------------------------ the reference
@pytest.mark.parametrize("params", [SSRParams(), SSRParams(stride=4.0, jitter=1.0), SSRParams(stride=3.0)])
def test_floor_reflects_the_wall(room, params):
    gbuffer, shape = room
    camera = gbuffer.camera
    result = reference_dda_trace(gbuffer, params=params)
    P, R = floor_rays(gbuffer)
    check_reported_hits(gbuffer, result, R)
    floor = shape == FLOOR
    hit = result["hit"]
    _, _, truth, _ = floor_mirror_truth(gbuffer)
    # Floor rays that meet the wall beyond the 2 px guard and a stride from the origin all hit it.
    reach = pixel_distance(camera, P, truth)
    reached = floor & (reach > max(params.stride, params.min_hit_distance) + 1.0)
    assert reached.sum() > 600  # of 832 floor pixels
    assert hit[reached].all()
    # ... the wall: the fetched pixel shows it, a pixel or so from the exact crossing (one pixel
    # of the wall's depth slab at stride 1; the bisection's last interval above it).
    fetched = result["color"][..., 2]
    assert np.all(fetched[reached] == WALL)
    miss = np.linalg.norm(camera.view_to_pixel(truth)[..., :2] - result["hit_pixel"], axis=-1)
    assert miss[reached].max() <= 1.5 + params.stride * 2.0 ** -params.binary_steps
    # Refinement only above one pixel a step: binary_steps samples per hit.
    expected_b = params.binary_steps if params.stride > 1 else 0
    assert np.all(result["refine_steps"][hit] == expected_b)


def test_stride_divides_the_steps(room):
    """A wall crossing ``c`` pixels away is found at the first sample whose step reaches it."""
    gbuffer, shape = room
    camera = gbuffer.camera
    P, R = floor_rays(gbuffer)
    _, _, truth, _ = floor_mirror_truth(gbuffer)
    reach = pixel_distance(camera, P, truth)
    major = np.abs(camera.view_to_pixel(truth)[..., :2] - camera.view_to_pixel(P)[..., :2]).max(axis=-1)
    reached = (shape == FLOOR) & (reach > 9.0)
    steps = {}
    for stride in (1.0, 2.0, 4.0, 8.0):
        result = reference_dda_trace(gbuffer, params=SSRParams(stride=stride))
        assert result["hit"][reached].all()
        steps[stride] = result["march_steps"][reached]
        # Sample k covers u in [(k - 1/2) stride, (k + 1/2) stride] (u: major-axis pixels); the
        # wall's pixels start `major` pixels out, within a pixel of rounding to its row or column.
        assert np.all(steps[stride] <= np.ceil(major[reached] / stride + 0.5) + 1)
        assert np.all(steps[stride] >= np.floor(major[reached] / stride - 0.5) - 1)
    assert steps[1.0].mean() > 3.5 * steps[4.0].mean()


def test_jitter_moves_the_samples_by_the_pattern():
    i, j = 30, 33  # a floor pixel; pattern entry DDA_JITTER_PATTERN[2][1] = 11
    gbuffer = only_pixel(make_scene()[0], i, j)
    assert DDA_JITTER_PATTERN[i % 4][j % 4] == 11
    plain = reference_dda_trace(gbuffer, params=SSRParams(stride=8.0, binary_steps=0))
    jittered = reference_dda_trace(gbuffer, params=SSRParams(stride=8.0, binary_steps=0, jitter=1.0))
    assert plain["hit"][i, j] and jittered["hit"][i, j]
    # Without bisection the hit is the sample itself: 11/16 of a stride further along the major axis,
    # or one stride less of it where the shifted sample already meets the wall.
    shift = (jittered["hit_pixel"][i, j] - plain["hit_pixel"][i, j])
    major = np.argmax(np.abs(shift))
    assert math.isclose(abs(shift[major]) % 8.0, 8.0 * 11 / 16, abs_tol=1e-9) or \
        math.isclose(abs(shift[major]) % 8.0, 8.0 - 8.0 * 11 / 16, abs_tol=1e-9)
    # A pixel whose pattern entry is 0 is not moved.
    gbuffer = only_pixel(make_scene()[0], 28, 32)
    assert DDA_JITTER_PATTERN[0][0] == 0
    a = reference_dda_trace(gbuffer, params=SSRParams(stride=8.0))
    b = reference_dda_trace(gbuffer, params=SSRParams(stride=8.0, jitter=1.0))
    for key in ("hit", "hit_pixel", "march_steps", "refine_steps"):
        np.testing.assert_array_equal(a[key], b[key])


def test_thickness_zero_still_hits_where_the_ray_straddles_the_surface(room):
    gbuffer, shape = room
    thick = reference_dda_trace(gbuffer, params=SSRParams())
    thin = reference_dda_trace(gbuffer, params=SSRParams(thickness=0.0))
    floor = shape == FLOOR
    # The ray's depth range over a step crosses the wall's depth: a hit without any thickness.
    assert thin["hit"][floor].mean() > 0.9 * thick["hit"][floor].mean()
    assert not (thin["hit"] & ~thick["hit"]).any()


def test_end_reasons(room):
    gbuffer, shape = room
    floor = shape == FLOOR
    # A short budget binds.
    budget = reference_dda_trace(gbuffer, params=SSRParams(max_steps=3))
    assert (budget["end_reason"][floor] == EndReason.BUDGET).mean() > 0.5
    assert budget["march_steps"].max() == 3
    # Floor pixels turned into mirrors that send their rays sideways leave the screen.
    sideways = make_scene()[0]
    P = sideways.position.astype(np.float64)
    R = np.broadcast_to([1.0, 0.3, -0.02], P.shape)  # up and to the right, nearly parallel to the wall
    V = P / np.linalg.norm(P, axis=-1, keepdims=True)
    n = V - R / np.linalg.norm(R, axis=-1, keepdims=True)
    sideways.normal = np.where(floor[..., None], n / np.linalg.norm(n, axis=-1, keepdims=True),
                               sideways.normal).astype(np.float32)
    leave = reference_dda_trace(sideways, params=SSRParams())
    assert (leave["end_reason"][floor] == EndReason.OFFSCREEN).mean() > 0.5
    # A short ray ends (reason end) before the wall.
    short = reference_dda_trace(gbuffer, params=SSRParams(max_distance=0.5))
    assert (short["end_reason"][floor] == EndReason.END).mean() > 0.5
    # A ray straight back at the camera is shortened to the near plane; one that starts in
    # front of it ends at once with 0 steps.
    toward = only_pixel(make_scene()[0], 30, 32, normal=[0.0, 0.0, 1.0], position=[0.0, -0.05, -0.1])
    result = reference_dda_trace(toward, params=SSRParams())
    assert result["end_reason"][30, 32] == EndReason.END and result["march_steps"][30, 32] == 0
    for r in (budget, leave, short):
        assert set(np.unique(r["end_reason"][floor & ~r["hit"]])) <= set(MISS_REASONS)


def test_a_ray_behind_the_pillar():
    """A floor ray passing beside the pillar (``z = -4``, ``|x| <= 0.5``) to ``T``,
    0.4 m behind it: ending there it ends behind a surface thicker than
    ``thickness`` (reason thickness); going on, it meets the wall behind the pillar
    (McGuire's test has no front gating); with a thickness over 0.4 m the pillar's
    slab takes it (a false hit at the pillar)."""
    gbuffer, shape = make_scene(pillar=True)
    camera = gbuffer.camera
    column, row, _ = (int(v) for v in camera.view_to_pixel(np.array([1.5, -1.0, -3.7])))
    assert shape[row, column] == FLOOR
    P = gbuffer.position[row, column].astype(np.float64)
    T = np.array([0.0, -0.4, -4.4])  # the ray crosses z = -4 at x = 0.87: beside the pillar
    R = (T - P) / np.linalg.norm(T - P)
    target_column, target_row, _ = (int(v) for v in camera.view_to_pixel(T))
    assert shape[target_row, target_column] == PILLAR
    only_pixel(gbuffer, row, column, normal=normal_for(P, R))
    reach = float(np.linalg.norm(T - P))
    ends = reference_dda_trace(gbuffer, params=SSRParams(thickness=0.05, max_distance=reach))
    assert not ends["hit"][row, column] and ends["end_reason"][row, column] == EndReason.THICKNESS
    on = reference_dda_trace(gbuffer, params=SSRParams(thickness=0.05))
    assert on["hit"][row, column] and on["color"][row, column, 2] == WALL
    thick = reference_dda_trace(gbuffer, params=SSRParams(thickness=1.0))
    assert thick["hit"][row, column] and thick["color"][row, column, 2] == PILLAR


# ------------------------------------------------ the Dr.Jit kernel vs the reference
SMALL = (96, 54)
CASES = [
    ("mirror-sphere", SSRParams()),
    ("atrium", SSRParams()),
    ("atrium", SSRParams(stride=4.0, jitter=1.0)),
    ("table-room", SSRParams(stride=3.0, jitter=0.5, thickness=0.05, binary_steps=4)),
    ("atrium", SSRParams(depth="ndc", thickness=0.002, stride=2.0)),
    ("table-room", SSRParams(thickness=0.0)),
    ("atrium", SSRParams(max_steps=16, stride=2.0)),
]


@pytest.fixture(scope="module")
def small_gbuffers(render_cache):
    return {scene: render_cache.views(scene, view, size=SMALL)[0]
            for scene, view in (("mirror-sphere", "front"), ("atrium", "nave"), ("table-room", "table"))}


@pytest.mark.parametrize("scene, params", CASES, ids=[f"{s}-{i}" for i, (s, _) in enumerate(CASES)])
def test_kernel_matches_reference(request, small_gbuffers, scene, params):
    from ssrtruth.ssr import trace

    gbuffer = small_gbuffers[scene]
    ours = trace(gbuffer, method="dda", params=params)
    reference = reference_dda_trace(gbuffer, params=params)
    reflective = gbuffer.reflective
    m = reference_agreement(ours, reference, reflective)
    if min(m["hit"], m["steps"], m["reason"]) < KERNEL.agreement:
        save_failure_images(f"ssr-dda-{request.node.callspec.id}", ours=ours.hit, reference=reference["hit"],
                            steps_differ=m["steps_differ"])
    assert reference["hit"][reflective].mean() > 0.2, "the case should have hits to compare"
    assert m["hit"] >= KERNEL.agreement, f"hit masks agree on {m['hit']:.4f} of reflective pixels"
    assert m["steps"] >= KERNEL.agreement, f"step counts agree on {m['steps']:.4f} of reflective pixels"
    assert m["reason"] >= KERNEL.end_reason_agreement, f"end reasons agree on {m['reason']:.4f}"
    assert np.mean(m["pixel"] <= DDA.hit_pixel_px) >= DDA.hit_pixel_share
    last_interval = 1.5 * params.stride * 2.0 ** -params.binary_steps if params.stride > 1 else 0.0
    assert m["pixel"].max(initial=0.0) <= last_interval + DDA.hit_pixel_slack_px
    both = m["both"]
    position_error = np.abs(ours.hit_position[both] - reference["hit_position"][both]).max()
    assert position_error <= 1e-3 * max(1.0, float(np.abs(reference["hit_position"][both]).max()))
    np.testing.assert_allclose(ours.color[both], reference["color"][both], atol=1e-6)
    assert ours.end_reason.dtype == np.int32 and np.all(ours.end_reason[~reflective] == EndReason.NOT_TRACED)
    assert np.all(ours.march_steps <= params.resolved(gbuffer.camera).max_steps)
    assert not ours.hit[~reflective].any() and np.all(np.isnan(ours.hit_pixel[~ours.hit]))


@pytest.mark.mitsuba
@pytest.mark.parametrize("params", [SSRParams(), SSRParams(stride=5.0, jitter=1.0, max_steps=10),
                                    SSRParams(thickness=0.0, stride=2.0)], ids=["default", "stride5", "thin"])
def test_kernel_matches_reference_on_random_rays(params):
    from test_ssr_reference import random_rays_scene

    from ssrtruth.ssr import trace

    gbuffer, _ = random_rays_scene()
    ours = trace(gbuffer, method="dda", params=params)
    reference = reference_dda_trace(gbuffer, params=params)
    reflective = gbuffer.reflective
    reasons = set(np.unique(reference["end_reason"][reflective]))
    assert {EndReason.HIT, EndReason.OFFSCREEN, EndReason.END} <= reasons
    m = reference_agreement(ours, reference, reflective)
    assert m["hit"] >= KERNEL.agreement and m["steps"] >= KERNEL.agreement
    assert m["reason"] >= KERNEL.end_reason_agreement


def test_new_parameter_values_reuse_the_compiled_kernel(small_gbuffers):
    from ssrtruth.ssr import trace

    gbuffer = small_gbuffers["atrium"]
    trace(gbuffer, method="dda", params=SSRParams(stride=2.0, jitter=0.5))
    result = assert_kernel_reused(gbuffer, "dda", SSRParams(stride=1.0, jitter=0.25, thickness=0.3, max_steps=90,
                                                             binary_steps=3))
    assert result.hit.any()


# ------------------------------------------------------------ bad input
@pytest.mark.parametrize("kwargs, message", [
    (dict(stride=0.0), "stride 0.0: must be a number between 1 and 8192"),
    (dict(stride=0.5), "stride 0.5: must be a number between 1 and 8192"),
    (dict(stride=float("nan")), "stride nan: must be"),
    (dict(stride=True), "stride True: must be"),
    (dict(jitter=1.5), "jitter 1.5: must be a number between 0 and 1"),
    (dict(jitter=-0.1), "jitter -0.1: must be"),
])
def test_bad_parameters(kwargs, message):
    with pytest.raises(InputError, match="^" + message) as caught:
        SSRParams(**kwargs)
    assert caught.value.parameter == next(iter(kwargs))


def test_registered():
    method = METHODS["dda"]
    assert method.kernel == "ssrtruth.kernels.dda:march" and method.glsl_shader == "dda_fragment"
    assert SSRParams().to_dict()["stride"] == 1.0 and SSRParams().to_dict()["jitter"] == 0.0


# ------------------------------------------------------------ GLSL vs Dr.Jit
GL_CASES = [
    ("mirror-sphere", SSRParams()),
    ("atrium", SSRParams()),
    ("table-room", SSRParams(stride=4.0, jitter=1.0)),
    ("cornell-mirror", SSRParams(stride=3.0, jitter=0.5, thickness=0.05, binary_steps=4)),
    ("nave", SSRParams(depth="ndc", thickness=0.002, stride=2.0)),
]


@pytest.mark.gl
@pytest.mark.parametrize("scene, params", GL_CASES, ids=[f"{s}-{i}" for i, (s, _) in enumerate(GL_CASES)])
def test_glsl_matches_drjit(request, gl_context, render_cache, scene, params):
    gbuffer = render_cache(scene)[1]
    glsl, drjit = glsl_and_drjit(gl_context, gbuffer, "dda", params)
    reflective = gbuffer.reflective
    both = glsl.hit & drjit.hit
    hit_share = (glsl.hit == drjit.hit)[reflective].mean()
    same_steps = (glsl.march_steps == drjit.march_steps) & (glsl.refine_steps == drjit.refine_steps)
    step_share = same_steps[reflective].mean()
    reason_share = (glsl.end_reason == drjit.end_reason)[reflective].mean()
    distance = np.hypot(*(glsl.hit_pixel - drjit.hit_pixel)[both].T)
    if hit_share < RASTER_SSR.hit_mask_share or step_share < RASTER_SSR.step_share:
        save_failure_images(f"raster-dda-{request.node.callspec.id}", glsl_hit=glsl.hit, drjit_hit=drjit.hit,
                            steps_differ=~same_steps & reflective)
    assert drjit.hit[reflective].mean() > 0.1, "the case should have hits to compare"
    assert hit_share >= RASTER_SSR.hit_mask_share, f"hit masks agree on {hit_share:.4f}"
    assert step_share >= RASTER_SSR.step_share, f"step counts agree on {step_share:.4f}"
    assert reason_share >= RASTER_SSR.end_reason_share, f"end reasons agree on {reason_share:.4f}"
    assert distance.max(initial=0.0) <= RASTER_SSR.hit_pixel
    assert np.linalg.norm(glsl.hit_position - drjit.hit_position, axis=-1)[both].max(initial=0.0) \
        <= RASTER_SSR.hit_position
    assert np.abs(glsl.confidence - drjit.confidence)[both].max(initial=0.0) <= RASTER_SSR.confidence
    assert not glsl.hit[~reflective].any() and np.all(glsl.end_reason[~reflective] == EndReason.NOT_TRACED)
