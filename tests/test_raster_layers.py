"""Per-pixel thickness and the second depth layer in the raster pipeline (issue 13, items 4-5, GLSL side).

- every GLSL march with ``thickness_mode="backface"`` and ``layers=2`` against the Dr.Jit kernel on the same
  G-buffer, layers included: Mitsuba's (``gt.layers.add_layers``, uploaded) and the rasterizer's own
  (the pipeline's passes, read back);
- the rasterized back-face depth and depth peel against ``ssrtruth.gt.layers`` on bundled scenes;
- the defaults compile today's passes (no layer sampler), and one-line refusals where a G-buffer lacks a layer.

Tolerances: RASTER_LAYERS in tests/tolerances.py (with how each number was measured).
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import save_failure_images
from ssr_checks import trace_agreement as _agreement
from tolerances import RASTER_LAYERS as TOL

from ssrtruth.exceptions import InputError
from ssrtruth.ssr_params import SSRParams
from ssrtruth.vocabulary import EndReason

SMALL = (160, 90)
METHODS = ("screen", "view", "dda", "hiz", "linear")
SCENES = ("table-room", "atrium")
#: The two options apart, and together with window-depth comparison.
OPTIONS = {
    "backface": SSRParams(thickness_mode="backface"),
    "layers2": SSRParams(layers=2),
    "both-ndc": SSRParams(thickness_mode="backface", layers=2, depth="ndc"),
}


def _check(glsl, drjit, reflective, name: str) -> dict:
    measured = _agreement(glsl, drjit, reflective)
    passed = (measured["hit_mask_share"] >= TOL.hit_mask_share and measured["hit_pixel"] <= TOL.hit_pixel
              and measured["step_share"] >= TOL.step_share and measured["end_reason_share"] >= TOL.end_reason_share
              and measured["color_share"] >= TOL.color_share)
    if not passed:
        folder = save_failure_images(name, glsl_hit=glsl.hit, drjit_hit=drjit.hit, hit_differs=glsl.hit != drjit.hit,
                                     steps_differ=glsl.march_steps != drjit.march_steps,
                                     reasons_differ=glsl.end_reason != drjit.end_reason)
        pytest.fail(f"{name}: {measured} against {TOL} (images in {folder})")
    assert not glsl.hit[~reflective].any() and np.all(glsl.end_reason[~reflective] == EndReason.NOT_TRACED)
    return measured


@pytest.fixture(scope="module")
def layered_upload(_gl_session, render_cache):
    """``get(scene) -> (gbuffer with both layers, GBufferTextures)``: Mitsuba's G-buffer at SMALL, its
    layers from ``gt.layers``, uploaded once per module."""
    from ssrtruth.gt.layers import add_layers
    from ssrtruth.raster.textures import upload_gbuffer

    cache = {}

    def get(scene: str):
        if scene not in cache:
            gbuffer, _ = render_cache.views(scene, size=SMALL)
            gbuffer = add_layers(render_cache.scene(scene), gbuffer)
            cache[scene] = (gbuffer, upload_gbuffer(_gl_session, gbuffer))
        return cache[scene]

    yield get
    with _gl_session:
        for _, textures in cache.values():
            textures.release()


@pytest.mark.parametrize("option", OPTIONS)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("scene", SCENES)
def test_glsl_layers_match_drjit_on_mitsuba_layers(gl_context, layered_upload, scene, method, option):
    from ssrtruth.raster.ssr import trace as glsl_trace
    from ssrtruth.ssr import trace

    gbuffer, textures = layered_upload(scene)
    params = OPTIONS[option]
    glsl = glsl_trace(gl_context, textures, method=method, params=params)
    drjit = trace(gbuffer, method=method, params=params)
    _check(glsl, drjit, gbuffer.reflective, f"raster_layers_{scene}_{method}_{option}")
    # The option is exercised: it changes the result of the defaults somewhere on these views.
    default = trace(gbuffer, method=method, params=SSRParams(depth=params.depth))
    changed = (default.hit != drjit.hit) | (default.march_steps != drjit.march_steps) | \
        np.any(default.color != drjit.color, axis=-1)
    assert changed[gbuffer.reflective].any(), f"{scene} {method} {option}: same result as without the option"
    if params.layers == 2:  # some hits show the second layer's colour, in GLSL as in Dr.Jit
        on_second = glsl.hit & np.all(glsl.color == gbuffer.second_color, axis=-1) & \
            np.any(glsl.color != gbuffer.color, axis=-1)
        assert on_second.any(), f"{scene} {method}: no hit on the second layer"


@pytest.fixture(scope="module")
def raster_layers(render_cache):
    """``get(scene) -> RasterResult``: the pipeline at SMALL with both options and every method, once."""
    from ssrtruth.raster.pipeline import pipeline

    cache = {}

    def get(scene: str):
        if scene not in cache:
            cache[scene] = pipeline(render_cache.scene(scene), None, SMALL, methods=METHODS, frames=1,
                                    params=SSRParams(thickness_mode="backface", layers=2),
                                    cubemap=render_cache.cubemap(scene, resolution=16))
        return cache[scene]

    return get


@pytest.mark.parametrize("scene", SCENES)
def test_pipeline_renders_the_layers_its_marches_read(gl_context, raster_layers, scene):
    """The rasterizer's own layers, read back, traced by Dr.Jit: the pipeline's GLSL passes agree."""
    from ssrtruth.ssr import trace

    result = raster_layers(scene)
    gbuffer = result.gbuffer
    assert gbuffer.has_back_depth and gbuffer.has_second_layer
    for name in ("back-depth", "layer2", "resolve-layers"):
        assert result.timings[name] and name in result.summary()["passes"]
    for method in METHODS:
        drjit = trace(gbuffer, method=method, params=result.traces[method].params)
        _check(result.traces[method], drjit, gbuffer.reflective, f"raster_layers_pipeline_{scene}_{method}")


def _layer_agreement(raster, mitsuba) -> dict:
    """Shares over the pixels whose first layer is the same surface in both G-buffers (same shape, valid,
    linear depth within ``TOL.same_surface_relative``)."""
    with np.errstate(invalid="ignore"):
        same = (raster.valid & mitsuba.valid & (raster.shape_id == mitsuba.shape_id)
                & (np.abs(raster.linear_depth - mitsuba.linear_depth) <= TOL.same_surface_relative
                   * mitsuba.linear_depth))
        back_r, back_m = np.isfinite(raster.back_depth), np.isfinite(mitsuba.back_depth)
        backs = same & back_r & back_m
        back_close = np.abs(raster.back_depth - mitsuba.back_depth) <= TOL.depth_relative * mitsuba.back_depth
        seconds = same & raster.second_valid & mitsuba.second_valid
        second_close = seconds & (np.abs(raster.second_depth - mitsuba.second_depth)
                                  <= TOL.depth_relative * mitsuba.second_depth)
    cosine = np.sum(raster.second_normal * mitsuba.second_normal, axis=-1)
    return {
        "same_pixels": int(same.sum()), "back_pixels": int(backs.sum()), "second_pixels": int(seconds.sum()),
        "back_presence": float((back_r == back_m)[same].mean()),
        "back_depth": float(back_close[backs].mean()),
        "second_presence": float((raster.second_valid == mitsuba.second_valid)[same].mean()),
        "second_depth": float(second_close[seconds].mean()),
        "second_normal": float((cosine[second_close] >= TOL.normal_cos).mean()),
        "_second_close": second_close,
    }


@pytest.mark.parametrize("scene", ("table-room", "atrium", "nave"))
def test_rasterized_layers_match_mitsuba_layers(gl_context, render_cache, raster_layers, scene):
    from ssrtruth.gt.layers import add_layers

    raster = raster_layers(scene).gbuffer if scene in SCENES else _pipeline_gbuffer(render_cache, scene)
    mitsuba = add_layers(render_cache.scene(scene), render_cache.views(scene, size=SMALL)[0])
    measured = _layer_agreement(raster, mitsuba)
    measured.pop("_second_close")
    assert measured["back_pixels"] > 1000 and measured["second_pixels"] > 1000, measured  # of 14400
    failed = [key for key in ("back_presence", "back_depth", "second_presence", "second_depth", "second_normal")
              if measured[key] < getattr(TOL, key)]
    if failed:
        save_failure_images(f"raster_layers_vs_mitsuba_{scene}", raster_back=raster.back_depth,
                            mitsuba_back=mitsuba.back_depth, raster_second=raster.second_depth,
                            mitsuba_second=mitsuba.second_depth)
    assert not failed, f"{scene}: {failed} below {TOL}: {measured}"


def _pipeline_gbuffer(render_cache, scene: str, *, depth_bits: int = 24):
    from ssrtruth.raster.pipeline import pipeline

    return pipeline(render_cache.scene(scene), None, SMALL, methods=["screen"], frames=1, depth_bits=depth_bits,
                    params=SSRParams(layers=2), cubemap=render_cache.cubemap(scene, resolution=16)).gbuffer


@pytest.mark.parametrize("scene", ("mirror-sphere", "cornell-mirror"))
def test_second_layer_colour_is_the_raster_shading(gl_context, render_cache, scene):
    """On scenes lit by point lights (where the raster's shading is the truth's up to shadow-map edges),
    the second layer's colour matches Mitsuba's second layer's as the first layer's colour does."""
    from ssrtruth.gt.layers import add_layers

    raster = _pipeline_gbuffer(render_cache, scene)
    mitsuba = add_layers(render_cache.scene(scene), render_cache.views(scene, size=SMALL)[0])
    close = _layer_agreement(raster, mitsuba)["_second_close"]
    assert close.sum() > 1000
    scale = np.maximum(np.abs(mitsuba.second_color).max(axis=-1), TOL.second_color_floor)
    relative = np.abs(raster.second_color - mitsuba.second_color).max(axis=-1) / scale
    share = float((relative[close] <= TOL.second_color_relative).mean())
    assert share >= TOL.second_color_share, f"{scene}: {share:.4f} of second-layer colours within " \
        f"{TOL.second_color_relative}"


@pytest.mark.parametrize("bits", (16, 24, 32))
def test_depth_peel_never_returns_the_first_layer(gl_context, render_cache, bits):
    """The peel's margin (``raster.gbuffer.peel_epsilon``) drops layer 1 itself at every depth precision:
    mirror-sphere's spheres and floor have nothing within TOL.peel_gap of their surface."""
    gbuffer = _pipeline_gbuffer(render_cache, "mirror-sphere", depth_bits=bits)
    finite = gbuffer.valid & np.isfinite(gbuffer.back_depth)
    assert finite.sum() > 500 and gbuffer.second_valid.sum() > 500
    assert (gbuffer.back_depth[finite] - gbuffer.linear_depth[finite]).min() > TOL.peel_gap
    second = gbuffer.second_valid
    assert (gbuffer.second_depth[second] - gbuffer.linear_depth[second]).min() > TOL.peel_gap
    assert np.isposinf(gbuffer.second_depth[~second]).all() and not gbuffer.second_color[~second].any()
    assert np.isposinf(gbuffer.back_depth[~gbuffer.valid]).all()


def test_defaults_render_and_bind_no_layer(gl_context, render_cache):
    """Without the options the G-buffer pass renders no layer and the marches declare no layer sampler
    (today's programs: the defaults are bit for bit as before)."""
    from ssrtruth.gt.drawables import raster_scene
    from ssrtruth.raster.gbuffer import GBufferPass, read_gbuffer
    from ssrtruth.raster.programs import program
    from ssrtruth.raster.ssr import VERTEX_SHADER, _defines
    from ssrtruth.vocabulary import METHODS as REGISTRY

    loaded = render_cache.scene("mirror-sphere")
    gbuffer_pass = GBufferPass(gl_context, raster_scene(loaded), shadows=False)
    try:
        camera = render_cache.views("mirror-sphere", size=(32, 18))[0].camera
        textures = gbuffer_pass.render(camera)
        assert textures.back_depth is None and textures.second_depth is None
        gbuffer = read_gbuffer(textures, loaded.shape_names)
        assert gbuffer.back_depth is None and gbuffer.second_depth is None
    finally:
        gbuffer_pass.release()
    samplers = ("back_depth_texture", "second_depth_texture", "second_color_texture")
    for method in METHODS:
        entry = REGISTRY[method]
        prog = program(gl_context, VERTEX_SHADER, entry.glsl_shader, defines=_defines(gl_context, entry, SSRParams()))
        assert not any(name in prog for name in samplers), method
        both = _defines(gl_context, entry, SSRParams(thickness_mode="backface", layers=2))
        assert both["SSR_THICKNESS_BACKFACE"] == 1 and both["SSR_LAYERS_2"] == 1


@pytest.mark.parametrize("params, named", [(SSRParams(thickness_mode="backface"), "thickness_mode"),
                                           (SSRParams(layers=2), "layers")])
def test_a_gbuffer_without_the_layer_is_refused_in_one_line(gl_context, render_cache, params, named):
    """A user's G-buffer (uploaded) without the layer an option reads: one line naming the parameter."""
    from ssrtruth.raster.ssr import ssr_pass
    from ssrtruth.raster.textures import upload_gbuffer

    gbuffer, _ = render_cache.views("mirror-sphere", size=(32, 18))
    textures = upload_gbuffer(gl_context, gbuffer)
    try:
        for method in ("screen", "hiz"):
            with pytest.raises(InputError) as error:
                ssr_pass(gl_context, textures, method=method, params=params)
            message = str(error.value)
            assert "\n" not in message and named in message, message
        with pytest.raises(InputError, match="thickness_mode"):  # the glossy passes check first too
            ssr_pass(gl_context, textures, method="linear", params=SSRParams(thickness_mode="backface",
                                                                             glossy="stochastic"))
    finally:
        textures.release()


@pytest.mark.parametrize("option", ("backface", "layers2"))
@pytest.mark.parametrize("glossy", ("mip", "stochastic"))
@pytest.mark.parametrize("method", ("screen", "hiz"))
def test_glossy_passes_carry_the_options(gl_context, render_cache, method, glossy, option):
    """The glossy modes' marches get the options too (they run the method's own pass): GLSL against the Dr.Jit
    driver on glossy-strips with its layers, to GLOSSY_GLSL's bounds (measured: every share 1.0 but
    stochastic screen with layers 2, 0.99981: one pixel whose strongest lobe ray changes)."""
    from test_raster_glossy import _agreement as glossy_agreement, _check as glossy_check

    from ssrtruth.gt.layers import add_layers
    from ssrtruth.raster.ssr import trace as glsl_trace
    from ssrtruth.raster.textures import upload_gbuffer
    from ssrtruth.ssr import trace

    gbuffer, _ = render_cache.views("glossy-strips", size=SMALL)
    gbuffer = add_layers(render_cache.scene("glossy-strips"), gbuffer)
    params = SSRParams(glossy=glossy, glossy_rays=4, thickness_mode=OPTIONS[option].thickness_mode,
                       layers=OPTIONS[option].layers)
    textures = upload_gbuffer(gl_context, gbuffer)
    try:
        glsl = glsl_trace(gl_context, textures, method=method, params=params)
    finally:
        textures.release()
    drjit = trace(gbuffer, method=method, params=params)
    glossy_check(glossy_agreement(glsl, drjit, gbuffer), params, f"raster_layers_glossy_{method}_{glossy}_{option}",
                 glsl, drjit)
