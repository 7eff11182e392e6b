"""The ``linear`` march (Bevy's depth raymarch): its numpy reference
(tests/ssr_reference_linear.py) on hand-made G-buffers with known answers, the
Dr.Jit kernel against the reference, and the GLSL pass against the kernel.

The analytic scenes are tests/test_ssr_reference.py's: a level camera over a
reflective floor (``y = -1``) facing a wall, optionally a pillar and a mirror.
Bounds and how they were measured: LINEAR in tests/tolerances.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from ssr_checks import assert_kernel_reused, glsl_and_drjit
from ssr_reference_linear import reference_jitter, reference_trace_linear
from test_ssr_reference import (FLOOR, MISS_REASONS, PILLAR, WALL, H, W, check_reported_hits, floor_mirror_truth,
                                make_pillar_ray, make_scene, random_rays_scene, wall_contact)
from tolerances import LINEAR, RASTER_SSR
from ssrtruth.exceptions import InputError
from ssrtruth.ssr_params import SSRParams
from ssrtruth.vocabulary import METHODS, EndReason

#: Bevy's own defaults (ScreenSpaceReflections::default(): 16 linear, 4 bisection,
#: secant, thickness 0.25); SSRParams's thickness default is the thesis marches' 0.2.
BEVY = SSRParams(thickness=0.25)


def _segment_steps(camera, P, R, L, linear_steps):
    """Linear step counts N of the specification, from the screen-clipped segment (float64)."""
    start = camera.view_to_pixel(P)[..., :2]
    delta = camera.view_to_pixel(P + np.asarray(L)[..., None] * R)[..., :2] - start
    with np.errstate(divide="ignore", invalid="ignore"):
        limits = np.where(delta > 0, (np.array([W, H]) - start) / delta,
                          np.where(delta < 0, -start / delta, np.inf))
    clip = np.minimum(1.0, limits.min(axis=-1))
    length = np.floor(np.linalg.norm(clip[..., None] * delta, axis=-1))
    return np.maximum(2, np.minimum(linear_steps, length)).astype(np.int64), clip


# ------------------------------------------------------------------ reference


def test_registered_with_a_kernel_and_a_glsl_pass():
    method = METHODS["linear"]
    assert method.kernel == "ssrtruth.kernels.linear:march" and method.glsl_shader == "linear_fragment"
    defaults = SSRParams()
    # Bevy's ScreenSpaceReflections::default() (bevy_pbr/src/ssr/mod.rs)
    assert (defaults.linear_steps, defaults.bisection_steps, defaults.use_secant, defaults.linear_exponent) == \
        (16, 4, True, 1.0)
    assert {"linear_steps", "linear_exponent", "bisection_steps", "use_secant", "linear_jitter"} <= \
        set(defaults.to_dict())


def test_floor_reflects_wall_where_the_ray_meets_it():
    """Every floor ray that meets the wall hits it (4 bisections + secant on a
    plane), near the analytic hit, with the wall's colour; the step counts are
    the specification's."""
    gbuffer, shape = make_scene()
    P, R, truth, _ = floor_mirror_truth(gbuffer)
    contact, reached, _ = wall_contact(gbuffer, shape)
    r = reference_trace_linear(gbuffer, params=BEVY)
    check_reported_hits(gbuffer, r, R)
    assert r["hit"][reached].all() and np.all(r["color"][r["hit"] & ~contact][:, 2] == WALL)
    # The top floor row meets the wall 0.61 px above its origin: there the bilinear
    # filter blends floor and wall into one crease the ray dips under at once, so
    # the hit stays within a pixel of its origin, on either side of the crease
    # (Bevy has no self-hit guard); most fetch the floor's own colour.
    rows = np.nonzero(contact)[0]
    assert r["hit"][contact].all()
    assert np.all(np.isin(np.floor(r["hit_pixel"][contact][:, 1]) - rows, (-1, 0)))
    assert np.mean(r["color"][contact][:, 2] == FLOOR) > 0.5
    error = np.linalg.norm(r["hit_pixel"][reached] - gbuffer.camera.view_to_pixel(truth)[reached][:, :2], axis=-1)
    assert np.quantile(error, 0.99) <= LINEAR.wall_hit_px_q99 and error.max() <= LINEAR.wall_hit_px_max, \
        (np.quantile(error, 0.99), error.max())
    steps, _ = _segment_steps(gbuffer.camera, P, R, gbuffer.camera.far, BEVY.linear_steps)
    hit = r["hit"]
    assert np.all(r["march_steps"][hit] <= steps[hit]) and np.all(r["march_steps"][hit] >= 1)
    # a hit took every bisection step and the secant one (no background here)
    assert np.all(r["refine_steps"][hit] == BEVY.bisection_steps + 1)


def test_steps_and_end_reasons_on_random_rays():
    """~1700 rays in every direction: a miss without a crossing took all N
    linear steps (no refinement); a crossing took the refinement whole; the
    linear steps cover the whole ray, so the budget never ends one."""
    gbuffer, R = random_rays_scene()
    camera = gbuffer.camera
    r = reference_trace_linear(gbuffer, params=BEVY)
    check_reported_hits(gbuffer, r, R)
    traced = gbuffer.reflective
    reason, k, b = r["end_reason"], r["march_steps"], r["refine_steps"]
    # (END is rare here: a ray towards the camera leaves the screen before the near plane)
    assert {EndReason.HIT, EndReason.OFFSCREEN, EndReason.THICKNESS} <= set(np.unique(reason[traced]))
    assert not np.any(reason == EndReason.BUDGET)
    P = gbuffer.position.astype(np.float64)
    near = -1.01 * camera.near
    with np.errstate(divide="ignore", invalid="ignore"):
        L = np.where(R[..., 2] > 0, np.minimum(camera.far, (near - P[..., 2]) / R[..., 2]), camera.far)
    steps, clip = _segment_steps(camera, P, R, L, BEVY.linear_steps)
    no_crossing = traced & np.isin(reason, (EndReason.OFFSCREEN, EndReason.END))
    np.testing.assert_array_equal(k[no_crossing], steps[no_crossing])
    assert np.all(b[no_crossing] == 0)
    # OFFSCREEN exactly where the screen clipped the segment (float64 limits, away from ties)
    clear = no_crossing & (np.abs(clip - 1.0) > 1e-9)
    np.testing.assert_array_equal(reason[clear] == EndReason.OFFSCREEN, clip[clear] < 1.0)
    crossed = traced & np.isin(reason, (EndReason.HIT, EndReason.THICKNESS))
    assert np.all(np.isin(b[crossed], (BEVY.bisection_steps, BEVY.bisection_steps + 1)))
    assert np.all((k[crossed] >= 1) & (k[crossed] <= steps[crossed]))


def test_a_rejected_crossing_ends_the_march():
    """Bevy examines only the first crossing: the pillar ray that the thesis's
    ``screen`` march follows past the pillar to the wall ends at the pillar,
    THICKNESS; a thickness above the gap takes the pillar as the reflector."""
    gbuffer, shape, (i, j), R, wall = make_pillar_ray()
    thin = reference_trace_linear(gbuffer, params=SSRParams(thickness=0.2, linear_jitter=False))
    check_reported_hits(gbuffer, thin, R)
    assert not thin["hit"][i, j] and thin["end_reason"][i, j] == EndReason.THICKNESS
    assert thin["refine_steps"][i, j] == 5
    thick = reference_trace_linear(gbuffer, params=SSRParams(thickness=3.0, linear_jitter=False))
    assert thick["hit"][i, j] and thick["color"][i, j, 2] == PILLAR
    assert thick["march_steps"][i, j] == thin["march_steps"][i, j]
    # with the pillar marked background, the same march reaches the wall
    gbuffer.valid = shape != PILLAR
    through = reference_trace_linear(gbuffer, params=SSRParams(thickness=0.2, linear_jitter=False))
    assert through["hit"][i, j] and through["color"][i, j, 2] == WALL
    np.testing.assert_allclose(through["hit_position"][i, j], wall, atol=0.05)


def test_linear_exponent_packs_the_steps_near_the_origin():
    """Step n at ((n + 1) / N) ** e (no jitter): a larger exponent reaches a
    given crossing later, never sooner; the hits stay on the wall."""
    gbuffer, shape = make_scene()
    contact, reached, _ = wall_contact(gbuffer, shape)
    even = reference_trace_linear(gbuffer, params=SSRParams(linear_jitter=False))
    packed = reference_trace_linear(gbuffer, params=SSRParams(linear_jitter=False, linear_exponent=2.0))
    both = even["hit"] & packed["hit"]
    assert both[reached].mean() > 0.99
    assert np.all(packed["march_steps"][both] >= even["march_steps"][both])
    assert np.mean(packed["march_steps"][both] > even["march_steps"][both]) > 0.5
    assert np.all(packed["color"][packed["hit"] & ~contact][:, 2] == WALL)


def test_secant_and_bisection_counts():
    """``bisection_steps`` halvings and one secant sample per crossing; without
    the secant the hit is the bracket's far end, which after 2 halvings is
    still deep behind the wall for the long rays of the near floor rows (a
    thickness miss); the secant lands (on a plane) near the truth."""
    gbuffer, shape = make_scene()
    P, R, truth, _ = floor_mirror_truth(gbuffer)
    _, reached, _ = wall_contact(gbuffer, shape)
    truth_px = gbuffer.camera.view_to_pixel(truth)[..., :2]
    results = {}
    for use_secant in (False, True):
        params = SSRParams(bisection_steps=2, use_secant=use_secant, linear_jitter=False)
        r = reference_trace_linear(gbuffer, params=params)
        check_reported_hits(gbuffer, r, R)
        crossed = np.isin(r["end_reason"], (EndReason.HIT, EndReason.THICKNESS))
        assert crossed[reached].all() and np.all(r["refine_steps"][crossed] == 2 + use_secant)
        results[use_secant] = r
    plain, secant = results[False], results[True]
    assert secant["hit"][reached].all() and plain["hit"][reached].mean() < 0.95
    assert np.all(plain["end_reason"][reached & ~plain["hit"]] == EndReason.THICKNESS)
    both = reached & plain["hit"]
    errors = {key: np.linalg.norm(r["hit_pixel"][both] - truth_px[both], axis=-1) for key, r in results.items()}
    assert np.median(errors[True]) < 0.1 * np.median(errors[False]), (np.median(errors[True]),
                                                                      np.median(errors[False]))


def test_background_is_never_hit_and_skips_the_secant():
    """The wall marked background: no floor ray hits anything but at the
    crease (the top floor row, whose rays dip under the bilinear blend of floor
    and background within a pixel of their origin; with inverse depth the
    blend is far behind, so only window depth shows it). The pillar in front
    of a background wall, seen in the mirror: a bracket whose front end saw
    only background (distance +inf) gets no secant step (its weight would be
    inf / inf)."""
    gbuffer, shape = make_scene()
    P, R, _, _ = floor_mirror_truth(gbuffer)
    contact, _, _ = wall_contact(gbuffer, shape)
    gbuffer.valid = shape != WALL
    for depth in ("linear", "ndc"):
        r = reference_trace_linear(gbuffer, params=SSRParams(depth=depth))
        check_reported_hits(gbuffer, r, R)
        assert not r["hit"][~contact].any() and np.all(r["refine_steps"][~contact] == 0)
        assert np.all(r["end_reason"][(shape == FLOOR) & ~contact] == EndReason.END)
        assert r["hit"][contact].sum() <= (0 if depth == "linear" else 2)
    gbuffer, shape = make_scene(wall_z=-10.0, mirror_x=2.0, pillar=True)
    gbuffer.valid = shape != WALL
    r = reference_trace_linear(gbuffer, params=SSRParams(thickness=3.0))
    crossed = np.isin(r["end_reason"], (EndReason.HIT, EndReason.THICKNESS))
    no_secant = crossed & (r["refine_steps"] == SSRParams().bisection_steps)
    assert no_secant.sum() >= 10 and (crossed & ~no_secant).sum() >= 10
    assert np.all(np.isin(r["color"][r["hit"]][:, 2], (FLOOR, PILLAR)))  # never the background wall


def test_jitter_is_bevys_frame_zero_noise():
    """The reference's PCG draws and the kernel module's (host-side) jitter
    agree bit for bit; the values are uniform in [0, 1]; jitter moves the
    first steps (the step counts change on many rays)."""
    from ssrtruth.kernels.linear import bevy_jitter

    rows, cols = np.mgrid[0:H, 0:W]
    ours = bevy_jitter(rows, cols)
    reference = np.array([[reference_jitter(i, j) for j in range(W)] for i in range(H)], dtype=np.float32)
    np.testing.assert_array_equal(ours, reference)
    assert ours.min() >= 0.0 and ours.max() <= 1.0
    # 2304 uniform values: the mean's standard error is 0.006
    assert abs(float(ours.mean()) - 0.5) < 0.03 and len(np.unique(ours)) > 2000
    gbuffer, shape = make_scene()
    plain = reference_trace_linear(gbuffer, params=SSRParams(linear_jitter=False))
    jittered = reference_trace_linear(gbuffer, params=BEVY)
    floor = shape == FLOOR
    assert np.mean(plain["march_steps"][floor] != jittered["march_steps"][floor]) > 0.2


@pytest.mark.parametrize("kwargs, message", [
    (dict(linear_steps=0), "linear_steps 0: must be an integer between 1"),
    (dict(bisection_steps=65), "bisection_steps 65: must be an integer between 0 and 64"),
    (dict(linear_exponent=0.0), "linear_exponent 0.0: must be a number > 0"),
    (dict(linear_exponent=float("nan")), "linear_exponent nan"),
    (dict(use_secant=1), "use_secant 1: must be True or False"),
    (dict(linear_jitter="no"), "linear_jitter 'no': must be True or False"),
])
def test_bad_parameters(kwargs, message):
    with pytest.raises(InputError, match="^" + message) as caught:
        SSRParams(**kwargs)
    assert caught.value.parameter == next(iter(kwargs)) and "\n" not in str(caught.value)


# --------------------------------------------------------- kernel vs reference

SMALL = (96, 54)

CASES = [
    ("mirror-sphere", BEVY),
    ("atrium", SSRParams()),
    ("atrium", SSRParams(depth="ndc", thickness=0.002)),
    ("atrium", SSRParams(linear_jitter=False, use_secant=False, linear_exponent=2.0, bisection_steps=0)),
    ("table-room", SSRParams(thickness=0.05, bisection_steps=2)),
    ("table-room", SSRParams(linear_steps=64, bisection_steps=8, edge_fade=0.0)),
]


@pytest.fixture(scope="module")
def small_gbuffers(render_cache):
    return {scene: render_cache.views(scene, view, size=SMALL)[0]
            for scene, view in (("mirror-sphere", "front"), ("atrium", "nave"), ("table-room", "table"))}


def _compare(ours, reference, reflective):
    same = {key: float((getattr(ours, key) == reference[key])[reflective].mean())
            for key in ("hit", "march_steps", "refine_steps", "end_reason")}
    both = ours.hit & reference["hit"]
    pixel_error = np.abs(ours.hit_pixel[both] - reference["hit_pixel"][both]).max(axis=-1)
    return same, both, pixel_error


@pytest.mark.mitsuba
@pytest.mark.parametrize("scene, params", CASES, ids=[f"{s}-{i}" for i, (s, _) in enumerate(CASES)])
def test_kernel_matches_reference(small_gbuffers, scene, params):
    from ssrtruth.ssr import trace

    gbuffer = small_gbuffers[scene]
    ours = trace(gbuffer, method="linear", params=params)
    reference = reference_trace_linear(gbuffer, params=params)
    reflective = gbuffer.reflective
    assert reference["hit"][reflective].mean() > 0.05, "the case should have hits to compare"
    same, both, pixel_error = _compare(ours, reference, reflective)
    for key, share in same.items():
        assert share >= LINEAR.agreement, f"{key} agrees on {share:.4f} of reflective pixels"
    assert np.mean(pixel_error <= LINEAR.hit_pixel_px) >= LINEAR.hit_pixel_share
    assert pixel_error.max(initial=0.0) <= LINEAR.hit_pixel_max_px, pixel_error.max()
    position_error = np.abs(ours.hit_position[both] - reference["hit_position"][both]).max(initial=0.0)
    assert position_error <= LINEAR.hit_position
    assert np.mean(np.all(ours.color[both] == reference["color"][both], axis=-1)) >= LINEAR.color_share
    assert np.all(ours.end_reason[~reflective] == EndReason.NOT_TRACED) and not ours.hit[~reflective].any()
    assert np.all(ours.march_steps <= params.linear_steps)
    assert np.all(ours.refine_steps <= params.bisection_steps + params.use_secant)
    assert np.all(np.isnan(ours.hit_pixel[~ours.hit]))


@pytest.mark.mitsuba
@pytest.mark.parametrize("params", [BEVY, SSRParams(thickness=0.0), SSRParams(linear_steps=3, bisection_steps=0)],
                         ids=["bevy", "thickness0", "short"])
def test_kernel_matches_reference_on_random_rays(params):
    from ssrtruth.ssr import trace

    gbuffer, _ = random_rays_scene()
    ours = trace(gbuffer, method="linear", params=params)
    reference = reference_trace_linear(gbuffer, params=params)
    reflective = gbuffer.reflective
    assert set(np.unique(reference["end_reason"][reflective])) - {EndReason.HIT} <= set(MISS_REASONS)
    same, _, pixel_error = _compare(ours, reference, reflective)
    for key, share in same.items():
        assert share >= LINEAR.agreement, f"{key} agrees on {share:.4f} of reflective pixels"
    assert pixel_error.max(initial=0.0) <= LINEAR.hit_pixel_max_px


@pytest.mark.mitsuba
def test_kernel_background_skips_the_secant():
    from ssrtruth.ssr import trace

    gbuffer, shape = make_scene(wall_z=-10.0, mirror_x=2.0, pillar=True)
    gbuffer.valid = shape != WALL
    params = SSRParams(thickness=3.0)
    ours = trace(gbuffer, method="linear", params=params)
    reference = reference_trace_linear(gbuffer, params=params)
    np.testing.assert_array_equal(ours.refine_steps, reference["refine_steps"])
    np.testing.assert_array_equal(ours.hit, reference["hit"])


@pytest.mark.mitsuba
def test_new_parameter_values_reuse_the_compiled_kernel(small_gbuffers):
    """Every parameter is an opaque kernel input; an exponent of 1 (Bevy's default,
    the power skipped) and any other exponent are the two compiled variants."""
    from ssrtruth.ssr import trace

    gbuffer = small_gbuffers["atrium"]
    for exponent in (1.0, 2.0):
        trace(gbuffer, method="linear", params=SSRParams(linear_exponent=exponent))
    for exponent in (1.0, 1.5):
        result = assert_kernel_reused(gbuffer, "linear", SSRParams(
            thickness=0.3, linear_steps=24, bisection_steps=6, use_secant=False, linear_exponent=exponent,
            linear_jitter=False, max_distance=30.0))
        assert result.hit.any() and result.march_steps.max() <= 24


# ----------------------------------------------------------- GLSL vs Dr.Jit

GL_CASES = [
    ("mirror-sphere", BEVY),
    ("atrium", BEVY),
    ("table-room", BEVY),
    ("cornell-mirror", BEVY),
    ("nave", BEVY),
    ("atrium", SSRParams(depth="ndc", thickness=0.002, linear_jitter=False)),
    ("cornell-mirror", SSRParams(linear_steps=48, bisection_steps=0, use_secant=False, linear_exponent=2.0,
                                 edge_fade=0.0)),
]


@pytest.mark.gl
@pytest.mark.mitsuba
@pytest.mark.parametrize("scene, params", GL_CASES, ids=[f"{s}-{i}" for i, (s, _) in enumerate(GL_CASES)])
def test_glsl_matches_drjit(gl_context, render_cache, scene, params):
    gbuffer = render_cache(scene)[1]
    glsl, drjit = glsl_and_drjit(gl_context, gbuffer, "linear", params)
    reflective = gbuffer.reflective
    both = glsl.hit & drjit.hit
    assert both.any()
    for key, bound in (("hit", RASTER_SSR.hit_mask_share), ("march_steps", RASTER_SSR.step_share),
                       ("refine_steps", RASTER_SSR.step_share), ("end_reason", RASTER_SSR.end_reason_share)):
        share = float((getattr(glsl, key) == getattr(drjit, key))[reflective].mean())
        assert share >= bound, f"{key} agrees on {share:.4f} of reflective pixels"
    distance = np.hypot(*(glsl.hit_pixel - drjit.hit_pixel)[both].T)
    within = float(np.mean(distance <= RASTER_SSR.hit_pixel))
    assert within >= LINEAR.glsl_hit_pixel_share, f"{within:.5f} of common hits within {RASTER_SSR.hit_pixel} px"
    assert distance.max() <= LINEAR.glsl_hit_pixel_max_px, distance.max()
    assert np.linalg.norm(glsl.hit_position - drjit.hit_position, axis=-1)[both].max() <= LINEAR.glsl_hit_position
    assert np.abs(glsl.confidence - drjit.confidence)[both].max() <= RASTER_SSR.confidence
    assert np.all(glsl.color == drjit.color, axis=-1)[both].mean() >= RASTER_SSR.color_share
    assert np.all(glsl.end_reason[~reflective] == EndReason.NOT_TRACED) and not glsl.hit[~reflective].any()
