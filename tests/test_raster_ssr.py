"""The GLSL SSR pass (ssrtruth.raster.ssr) against the Dr.Jit kernel
(ssrtruth.ssr.trace) on the same Mitsuba G-buffer, uploaded with upload_gbuffer.

The tolerances, and how they were measured, are RASTER_SSR in
tests/tolerances.py. The remaining differences come from Dr.Jit's rsqrt
(rsqrt14 and a Newton step), which the shader cannot reproduce bit for bit:
a 1-ulp change of R flips a comparison in the bisection now and then, which
moves the hit by one bisection interval (2^-binary_steps of a step).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import save_failure_images
from ssr_checks import trace_agreement as _agreement
from ssr_checks import upload_cache
from tolerances import RASTER_SSR

from ssrtruth.exceptions import InputError
from ssrtruth.ssr import trace as drjit_trace
from ssrtruth.ssr_params import SSRParams
from ssrtruth.vocabulary import EndReason

SCENES = ("mirror-sphere", "atrium", "cornell-mirror", "table-room", "nave")
METHODS = ("screen", "view")
#: Window-depth comparison, and a non-default parameter set (no refinement, thick
#: surfaces), on scenes other than each other's; engine-like budgets on the sphere.
VARIANTS = (
    ("atrium", SSRParams(depth="ndc")),
    ("table-room", SSRParams(depth="ndc")),
    ("cornell-mirror", SSRParams(binary_steps=0, thickness=0.5)),
    ("nave", SSRParams(binary_steps=0, thickness=0.5)),
    ("mirror-sphere", SSRParams(max_steps=64, binary_steps=4, thickness=0.1, edge_fade=0.0, min_hit_distance=0.0)),
)


@pytest.fixture(scope="module")
def uploaded(_gl_session, render_cache):
    """``get(scene) -> (gbuffer, GBufferTextures)``: the 320x180 Mitsuba G-buffer
    and its upload, once per module."""
    yield from upload_cache(_gl_session, render_cache)


def _check_against_drjit(ctx, uploaded, scene: str, method: str, params: SSRParams, name: str):
    from ssrtruth.raster.ssr import trace

    gbuffer, textures = uploaded(scene)
    glsl = trace(ctx, textures, method=method, params=params)
    drjit = drjit_trace(gbuffer, method=method, params=params)
    reflective = gbuffer.reflective
    measured = _agreement(glsl, drjit, reflective)
    passed = (measured["hit_mask_share"] >= RASTER_SSR.hit_mask_share
              and measured["hit_pixel"] <= RASTER_SSR.hit_pixel
              and measured["step_share"] >= RASTER_SSR.step_share
              and measured["end_reason_share"] >= RASTER_SSR.end_reason_share
              and measured["hit_position"] <= RASTER_SSR.hit_position
              and measured["confidence"] <= RASTER_SSR.confidence
              and measured["color_share"] >= RASTER_SSR.color_share)
    if not passed:
        folder = save_failure_images(name, glsl_hit=glsl.hit, drjit_hit=drjit.hit,
                                     hit_differs=glsl.hit != drjit.hit,
                                     steps_differ=glsl.march_steps != drjit.march_steps,
                                     reasons_differ=glsl.end_reason != drjit.end_reason,
                                     glsl_color=glsl.color, drjit_color=drjit.color)
        pytest.fail(f"{scene} {method} {params}: {measured} against {RASTER_SSR} (images in {folder})")
    # Pixels that are not traced: no hit, no steps, no end reason, as the kernel.
    assert not glsl.hit[~reflective].any()
    assert not glsl.march_steps[~reflective].any() and not glsl.refine_steps[~reflective].any()
    assert np.all(glsl.end_reason[~reflective] == EndReason.NOT_TRACED)
    assert glsl.hit.any(), "no hits at all: the comparison would be empty"
    return glsl, drjit


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("scene", SCENES)
def test_glsl_matches_drjit(gl_context, uploaded, scene, method):
    _check_against_drjit(gl_context, uploaded, scene, method, SSRParams(), f"raster_ssr_{scene}_{method}")


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("scene, params", VARIANTS, ids=[f"{scene}-{index}" for index, (scene, _) in
                                                          enumerate(VARIANTS)])
def test_glsl_matches_drjit_variants(gl_context, uploaded, scene, params, method):
    _check_against_drjit(gl_context, uploaded, scene, method, params,
                         f"raster_ssr_{scene}_{method}_{params.depth}_{params.binary_steps}")


def test_new_parameter_values_reuse_the_program(gl_context, uploaded):
    """Numeric parameters are uniforms: new values compile nothing, and take effect."""
    from ssrtruth.raster.ssr import ssr_pass

    _, textures = uploaded("cornell-mirror")
    for method in METHODS:
        ssr_pass(gl_context, textures, method=method)
    programs = gl_context.extra["ssrtruth.programs"]
    compiled = len(programs)
    changed = SSRParams(max_steps=40, binary_steps=3, thickness=0.05, view_step=0.05, max_distance=4.0,
                        edge_fade=0.2, min_hit_distance=5.0)
    for method in METHODS:
        glsl, _ = _check_against_drjit(gl_context, uploaded, "cornell-mirror", method, changed,
                                       f"raster_ssr_uniforms_{method}")
        # the step that found the budget is not counted; at most one search a step
        assert glsl.march_steps.max() <= changed.max_steps
        assert glsl.refine_steps.max() <= changed.max_steps * changed.binary_steps
        assert (glsl.end_reason == EndReason.BUDGET).any(), "a budget of 40 should bind"
        assert len(programs) == compiled, "a numeric parameter compiled a new program"


def test_trace_layout(gl_context, uploaded):
    from ssrtruth.raster.ssr import trace

    gbuffer, textures = uploaded("mirror-sphere")
    result = trace(gl_context, textures, method="screen")
    h, w = gbuffer.height, gbuffer.width
    assert result.method == "screen" and result.params == SSRParams().resolved(gbuffer.camera)
    assert result.hit.shape == (h, w) and result.hit.dtype == bool
    assert result.hit_pixel.shape == (h, w, 2) and result.hit_pixel.dtype == np.float32
    assert result.hit_position.shape == (h, w, 3) and result.color.shape == (h, w, 3)
    assert result.march_steps.dtype == np.int32 and result.refine_steps.dtype == np.int32
    assert result.end_reason.shape == (h, w) and result.end_reason.dtype == np.int32
    reflective = gbuffer.reflective
    assert np.all(result.end_reason[result.hit] == EndReason.HIT)
    misses = result.end_reason[reflective & ~result.hit]
    assert np.all((misses >= EndReason.BUDGET) & (misses <= EndReason.THICKNESS))
    assert np.isnan(result.hit_pixel[~result.hit]).all() and np.isfinite(result.hit_pixel[result.hit]).all()
    assert not result.hit_position[~result.hit].any() and not result.color[~result.hit].any()
    assert not result.confidence[~result.hit].any()
    assert ((result.confidence >= 0) & (result.confidence <= 1)).all()
    assert result.seconds > 0


def test_render_targets_are_reused_and_released(gl_context, uploaded):
    from ssrtruth.raster.ssr import ssr_pass

    _, textures = uploaded("mirror-sphere")
    first = ssr_pass(gl_context, textures, method="view")
    again = ssr_pass(gl_context, textures, method="view", params=SSRParams(thickness=0.3))
    assert again.result is first.result and again.framebuffer is first.framebuffer
    private = ssr_pass(gl_context, textures, method="view", reuse=False)
    assert private.result is not first.result
    private.release()
    again.release()
    fresh = ssr_pass(gl_context, textures, method="view")  # a released target is not handed out again
    assert fresh.result is not first.result


def test_unknown_method_is_one_line(gl_context, uploaded):
    from ssrtruth.raster.ssr import ssr_pass

    _, textures = uploaded("mirror-sphere")
    with pytest.raises(InputError) as error:
        ssr_pass(gl_context, textures, method="nonsense")
    assert "\n" not in str(error.value) and "'nonsense'" in str(error.value)


def test_shader_includes_are_expanded_once(monkeypatch):
    """``#include "name.glsl"`` lines are replaced by that file (nested includes
    too); a file included twice appears once."""
    from ssrtruth.raster import programs

    files = {"main": '#version 430\n#include "a.glsl"\n#include "b.glsl"\nvoid main() {}\n',
             "a": "float a;\n", "b": '#include "a.glsl"\nfloat b;\n'}
    monkeypatch.setattr(programs, "_read_shader", files.get)
    source = programs.shader_source.__wrapped__("main")  # uncached: the files are this test's
    assert source == "#version 430\nfloat a;\n\nfloat b;\nvoid main() {}\n"


def test_missing_include_is_one_line_naming_both(monkeypatch):
    from ssrtruth.raster import RasterError, programs

    files = {"main": '#version 430\n#include "absent.glsl"\n'}
    monkeypatch.setattr(programs, "_read_shader", files.get)
    with pytest.raises(RasterError) as error:
        programs.shader_source.__wrapped__("main")
    message = str(error.value)
    assert "\n" not in message and "'main'" in message and "'absent.glsl'" in message


@pytest.mark.parametrize("shader", ["ssr_fragment", "dda_fragment", "hiz_fragment", "linear_fragment"])
def test_ssr_shaders_share_the_common_part(shader):
    """Each SSR fragment shader includes ssr_common.glsl, and nothing is left to the GLSL compiler's
    (unsupported) #include."""
    from ssrtruth.raster.programs import shader_source

    source = shader_source(shader)
    assert "bool mirror_ray(ivec2 texel" in source and source.count("float fused(") == 2  # the two FMA variants
    assert not any(line.lstrip().startswith("#include") for line in source.splitlines())
