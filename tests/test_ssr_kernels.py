"""The Dr.Jit SSR kernels against the plain-numpy references, pixel for pixel.

The kernels run in float32, the references in float64, so a sample that lands
within rounding of a pixel border or of ``delta = 0`` may go either way; the
issue's bounds allow for that: the same hit mask on >= 99.9 % of reflective
pixels, hit pixels within 1e-3 px, the same step counts and the same end
reasons (:class:`~ssrtruth.vocabulary.EndReason`) on as many.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import save_failure_images
from ssr_checks import assert_kernel_reused, reference_agreement
from ssr_reference import reference_trace
from ssrtruth.exceptions import InputError
from ssrtruth.ssr import trace
from ssrtruth.ssr_params import SSRParams
from ssrtruth.vocabulary import EndReason
from tolerances import KERNEL

SMALL = (96, 54)
# The bounds (the issue's, and the share of common hits on which the hit-pixel
# bound holds, with how it was measured) are KERNEL in tests/tolerances.py.


@pytest.fixture(scope="module")
def small_gbuffers(render_cache):
    return {scene: render_cache.views(scene, view, size=SMALL)[0]
            for scene, view in (("mirror-sphere", "front"), ("atrium", "nave"), ("table-room", "table"))}


CASES = [
    ("mirror-sphere", "screen", SSRParams()),
    ("mirror-sphere", "view", SSRParams()),
    ("atrium", "screen", SSRParams()),
    ("atrium", "view", SSRParams(view_step=0.25)),
    ("table-room", "screen", SSRParams(thickness=0.05, binary_steps=4)),
    ("table-room", "view", SSRParams(view_step=0.05, max_steps=200)),
    ("atrium", "screen", SSRParams(depth="ndc", thickness=0.002)),
    ("table-room", "screen", SSRParams(binary_steps=0, thickness=0.5)),
    # the default budget never ends a screen ray; a short one does (70 % of rays)
    ("atrium", "screen", SSRParams(max_steps=16)),
]


@pytest.mark.parametrize("scene, method, params", CASES,
                         ids=[f"{s}-{m}-{i}" for i, (s, m, _) in enumerate(CASES)])
def test_kernel_matches_reference(request, small_gbuffers, scene, method, params):
    gbuffer = small_gbuffers[scene]
    ours = trace(gbuffer, method=method, params=params)
    reference = reference_trace(gbuffer, method=method, params=params)
    reflective = gbuffer.reflective
    m = reference_agreement(ours, reference, reflective)
    hit_share, steps_share, reason_share = m["hit"], m["steps"], m["reason"]
    if hit_share < KERNEL.agreement or steps_share < KERNEL.agreement or reason_share < KERNEL.end_reason_agreement:
        # One folder per case (two cases share scene and method; xdist may run them at once).
        save_failure_images(f"ssr-{request.node.callspec.id}", ours=ours.hit, reference=reference["hit"],
                            steps_differ=m["steps_differ"], reasons_differ=m["reasons_differ"])
    assert reference["hit"][reflective].mean() > 0.2, "the case should have hits to compare"
    assert hit_share >= KERNEL.agreement, f"hit masks agree on {hit_share:.4f} of reflective pixels"
    assert steps_share >= KERNEL.agreement, f"step counts agree on {steps_share:.4f} of reflective pixels"
    assert reason_share >= KERNEL.end_reason_agreement, \
        f"end reasons agree on {reason_share:.4f} of reflective pixels"
    assert ours.end_reason.dtype == np.int32 and np.all(ours.end_reason[~reflective] == EndReason.NOT_TRACED)
    assert np.all(ours.march_steps <= params.resolved(gbuffer.camera).max_steps)
    both, pixel_error = m["both"], m["pixel"]
    within = np.mean(pixel_error <= KERNEL.hit_pixel_px)
    assert within >= KERNEL.hit_pixel_share, \
        f"hit pixels within {KERNEL.hit_pixel_px} px on {within:.4f} of common hits"
    last_interval = 2.0 ** -params.binary_steps + 1e-4
    assert pixel_error.max() <= last_interval, f"hit pixels differ by up to {pixel_error.max():.2e} px"
    position_error = np.abs(ours.hit_position[both] - reference["hit_position"][both]).max()
    assert position_error <= 1e-3 * max(1.0, float(np.abs(reference["hit_position"][both]).max()))
    np.testing.assert_allclose(ours.color[both], reference["color"][both], atol=1e-6)
    # Confidence follows the hit pixel: up to last_interval / (edge_fade min(W, H)) apart.
    confidence_tol = last_interval / (params.edge_fade * min(SMALL)) + 1e-5 if params.edge_fade else 1e-6
    np.testing.assert_allclose(ours.confidence[both], reference["confidence"][both], atol=confidence_tol)
    assert not ours.hit[~reflective].any()
    assert np.all(np.isnan(ours.hit_pixel[~ours.hit]))


#: Random ray directions in the analytic pillar room (tests/test_ssr_reference.py):
#: every end reason on ~1700 rays, short budgets binding, thickness 0 rejecting
#: every search.
RANDOM_CASES = [
    ("screen", SSRParams()),
    ("screen", SSRParams(max_steps=10)),
    ("screen", SSRParams(thickness=0.0)),
    ("view", SSRParams()),
    ("view", SSRParams(max_steps=10)),
]


@pytest.mark.mitsuba
@pytest.mark.parametrize("method, params", RANDOM_CASES, ids=[f"{m}-{i}" for i, (m, _) in enumerate(RANDOM_CASES)])
def test_kernel_matches_reference_on_every_end_reason(method, params):
    from test_ssr_reference import random_rays_scene

    gbuffer, _ = random_rays_scene()
    ours = trace(gbuffer, method=method, params=params)
    reference = reference_trace(gbuffer, method=method, params=params)
    reflective = gbuffer.reflective
    reasons = reference["end_reason"][reflective]
    # the case exercises what it is for: misses of every kind but the budget
    # (which only a short one makes happen), and the budget where it is short
    assert {EndReason.OFFSCREEN, EndReason.END, EndReason.THICKNESS} <= set(np.unique(reasons))
    assert (EndReason.BUDGET in reasons) == (params.max_steps is not None)
    for key, measured in (("hit", ours.hit), ("march_steps", ours.march_steps),
                          ("refine_steps", ours.refine_steps), ("end_reason", ours.end_reason)):
        bound = KERNEL.end_reason_agreement if key == "end_reason" else KERNEL.agreement
        share = (measured == reference[key])[reflective].mean()
        assert share >= bound, f"{key} agrees on {share:.4f} of reflective pixels"
    assert np.all(ours.march_steps <= params.resolved(gbuffer.camera).max_steps)


@pytest.mark.parametrize("method", ["screen", "view"])
def test_new_parameter_values_reuse_the_compiled_kernel(small_gbuffers, method):
    gbuffer = small_gbuffers["atrium"]
    trace(gbuffer, method=method, params=SSRParams(thickness=0.2, max_steps=100, view_step=0.3))
    result = assert_kernel_reused(gbuffer, method, SSRParams(thickness=0.3, max_steps=120, binary_steps=5,
                                                            view_step=0.2, edge_fade=0.2, min_hit_distance=1.5))
    assert result.hit.any()


@pytest.mark.parametrize("kwargs, message", [
    (dict(thickness=-1.0), "thickness -1.0: must be a finite number >= 0"),
    (dict(max_steps=0), "max_steps 0: must be an integer between 1"),
    (dict(binary_steps=-2), "binary_steps -2"),
    (dict(depth="log"), "depth 'log'"),
    (dict(view_step=0.0), "view_step 0.0"),
])
def test_bad_parameters(kwargs, message):
    # The library names the parameter; the CLI renames it to its flag (test_cli_errors).
    with pytest.raises(InputError, match="^" + message.replace("(", r"\(").replace(")", r"\)")) as caught:
        SSRParams(**kwargs)
    assert caught.value.parameter == next(iter(kwargs))


def test_unknown_method_and_non_finite_depth(small_gbuffers):
    import dataclasses

    gbuffer = small_gbuffers["mirror-sphere"]
    with pytest.raises(InputError, match="^method 'nonsense': unknown SSR method"):
        trace(gbuffer, method="nonsense")
    broken = dataclasses.replace(gbuffer, normal=gbuffer.normal.copy())
    broken.normal[3, 5, 0] = np.nan
    with pytest.raises(InputError, match="normal has 1 NaN/Inf values"):
        trace(broken)


def test_gbuffer_from_another_camera_is_refused(small_gbuffers):
    import dataclasses

    gbuffer = small_gbuffers["mirror-sphere"]
    camera = gbuffer.camera
    other = dataclasses.replace(camera, fov_y=camera.fov_y * 1.2)
    moved = dataclasses.replace(gbuffer, camera=other)
    with pytest.raises(InputError, match="do not project to their pixels"):
        trace(moved)
