"""The glossy SSR modes in GLSL (ssrtruth.raster.ssr.glossy_pass; issue 14, item 2) against the Dr.Jit
driver (ssrtruth.glossy_ssr through ssrtruth.ssr.trace) on the same G-buffer: the mean-colour pyramid, the
sampled visible normals, every method with ``mip``, ``stochastic`` and ``blur`` and the roughness cut-off on
the bundled ``glossy-strips`` scene (rough strips alpha 0.02-0.5), the pipeline and ``ssrtruth raster``.

Bounds, and how they were measured: GLOSSY_GLSL in tests/tolerances.py.
"""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pytest
from conftest import save_failure_images
from ssr_checks import upload_cache
from tolerances import GLOSSY_GLSL

from ssrtruth.ssr_params import SSRParams, hiz_level_limit
from ssrtruth.vocabulary import EndReason

METHODS = ("screen", "view", "dda", "hiz", "linear")
#: Every method with each mode; the cut-offs (one between strips, one inside the range) on two marches.
CASES = ([(method, SSRParams(glossy="mip")) for method in METHODS]
         + [(method, SSRParams(glossy="stochastic", glossy_rays=4, glossy_seed=3)) for method in METHODS]
         + [(method, SSRParams(glossy="stochastic", glossy_rays=3, roughness_cutoff=0.3))
            for method in ("screen", "hiz")]
         + [(method, SSRParams(glossy="blur", roughness_cutoff=0.15)) for method in ("view", "linear")])


def _case_id(case) -> str:
    method, params = case
    return f"{method}-{params.glossy}-{params.glossy_rays if params.glossy == 'stochastic' else ''}" \
           f"-{params.roughness_cutoff:g}"


@pytest.fixture(scope="module")
def uploaded(_gl_session, render_cache):
    """``get(scene) -> (gbuffer, GBufferTextures)``: the 320x180 Mitsuba G-buffer and its upload."""
    yield from upload_cache(_gl_session, render_cache)


def _rough_floor():
    """tests/test_ssr_reference.py's floor and wall, the floor in 4-column strips of alpha 0, 0.05, 0.3, 0.7."""
    from test_ssr_reference import make_scene

    gbuffer, _ = make_scene(pillar=True)
    columns = np.broadcast_to(np.arange(gbuffer.reflective.shape[1]), gbuffer.reflective.shape)
    strips = np.array([0.0, 0.05, 0.3, 0.7], dtype=np.float32)[(columns // 4) % 4]
    return dataclasses.replace(gbuffer, roughness=np.where(gbuffer.reflective, strips, 0).astype(np.float32))


# ------------------------------------------------------------------ the pieces
@pytest.mark.parametrize("size", [(64, 36), (45, 23), (1, 1)])
def test_colour_pyramid_matches_the_kernel(gl_context, size):
    """The GPU pyramid is numpy's: ceil-sized levels (not GL's floor), each texel the mean of the pixels of
    its block that exist, on sizes that are not powers of two."""
    from ssrtruth.camera import Camera
    from ssrtruth.kernels.glossy import colour_pyramid
    from ssrtruth.raster.pyramid import colour_pyramid_pass, read_colour_pyramid
    from ssrtruth.raster.textures import upload_image

    width, height = size
    colour = np.random.default_rng(5).random((height, width, 3), dtype=np.float32)
    texture = upload_image(gl_context, colour)
    try:
        textures = types.SimpleNamespace(camera=Camera(width, height, 60.0, 0.1, 100.0, np.eye(4)), color=texture)
        levels = hiz_level_limit(width, height)
        pyramid = colour_pyramid_pass(gl_context, textures, levels=levels)
        ours = read_colour_pyramid(pyramid, levels, size)
    finally:
        texture.release()
    expected = colour_pyramid(colour, levels=levels)
    assert [level.shape for level in ours] == [level.shape for level in expected]
    assert ours[-1].shape[:2] == (1, 1)
    for level, (got, want) in enumerate(zip(ours, expected)):
        np.testing.assert_allclose(got, want, rtol=0, atol=GLOSSY_GLSL.pyramid, err_msg=f"level {level}")


@pytest.mark.mitsuba  # the Dr.Jit sampler
@pytest.mark.parametrize("scene", ["floor", "glossy-strips"])
def test_lobe_samples_match_the_kernel(gl_context, uploaded, scene):
    """The GLSL sampler is the Dr.Jit one: the same hash, lattice point and visible normal per pixel (the
    normals agree to float32 rounding, amplified where the lobe is narrow and the sample grazes it; a
    different hash or lattice point would move them by the lobe's width), 0 off the pixels it samples."""
    from ssrtruth.kernels.glossy import visible_normals
    from ssrtruth.raster.ssr import read_lobe_sample
    from ssrtruth.raster.textures import upload_gbuffer

    if scene == "floor":
        gbuffer = _rough_floor()
        textures = upload_gbuffer(gl_context, gbuffer)
    else:
        gbuffer, textures = uploaded(scene)
    sampled = gbuffer.reflective & (gbuffer.roughness > 0) & ~(gbuffer.roughness > 0.3)
    pixels = np.flatnonzero(sampled)
    try:
        for sample, count, seed in ((0, 4, 7), (3, 4, 7), (5, 13, 0), (0, 1, 2 ** 32 - 1)):
            params = SSRParams(glossy="stochastic", glossy_rays=count, glossy_seed=seed, roughness_cutoff=0.3)
            normal, weight = read_lobe_sample(gl_context, textures, params=params, sample=sample)
            want_normal, want_weight = visible_normals(gbuffer, pixels.astype(np.uint32), sample=sample,
                                                       count=count, seed=seed)
            error = np.abs(normal.reshape(-1, 3)[pixels] - want_normal).max(axis=-1)
            assert error.max() <= GLOSSY_GLSL.normal_max, (sample, count, seed, error.max())
            assert np.percentile(error, 99.9) <= GLOSSY_GLSL.normal_p999, (sample, count, seed)
            np.testing.assert_allclose(weight.ravel()[pixels], want_weight, rtol=0, atol=GLOSSY_GLSL.weight)
            assert not normal[~sampled].any() and not weight[~sampled].any()
            assert (want_weight > 0).mean() > 0.5  # most samples leave above the surface
    finally:
        if scene == "floor":
            textures.release()


@pytest.mark.mitsuba  # the Dr.Jit driver
@pytest.mark.parametrize("method", ["screen", "hiz"])
def test_modes_match_drjit_on_a_hand_made_rough_floor(gl_context, method):
    """Mirror, rough and cut-off strips side by side (alpha 0, 0.05, 0.3, 0.7; cut-off 0.5): the same hits,
    steps and reasons as the Dr.Jit driver; the cut-off strips are not traced at all."""
    from ssrtruth.raster.ssr import trace as glsl_trace
    from ssrtruth.raster.textures import upload_gbuffer
    from ssrtruth.ssr import trace

    gbuffer = _rough_floor()
    cut = gbuffer.reflective & (gbuffer.roughness > 0.5)
    textures = upload_gbuffer(gl_context, gbuffer)
    try:
        for params in (SSRParams(glossy="mip", roughness_cutoff=0.5),
                       SSRParams(glossy="stochastic", glossy_rays=5, roughness_cutoff=0.5),
                       SSRParams(glossy="blur", roughness_cutoff=0.5)):
            glsl = glsl_trace(gl_context, textures, method=method, params=params)
            drjit = trace(gbuffer, method=method, params=params)
            measured = _agreement(glsl, drjit, gbuffer)
            _check(measured, params, f"raster_glossy_floor_{method}_{params.glossy}", glsl, drjit)
            assert np.all(glsl.end_reason[cut] == EndReason.NOT_TRACED) and not glsl.hit[cut].any()
            assert not glsl.march_steps[cut].any() and not glsl.refine_steps[cut].any()
            assert glsl.hit[gbuffer.reflective & ~cut].mean() > 0.5
    finally:
        textures.release()


# ------------------------------------------------------------------ against Dr.Jit on glossy-strips
def _agreement(glsl, drjit, gbuffer) -> dict:
    """The measures GLOSSY_GLSL bounds (shares of reflective pixels or of common hits)."""
    reflective = gbuffer.reflective
    both = glsl.hit & drjit.hit
    distance = np.hypot(*(glsl.hit_pixel - drjit.hit_pixel)[both].T)
    scale = np.maximum(np.abs(drjit.color[both]).max(axis=-1), GLOSSY_GLSL.colour_floor)
    colour = np.abs(glsl.color[both] - drjit.color[both]).max(axis=-1) / scale
    same_steps = (glsl.march_steps == drjit.march_steps) & (glsl.refine_steps == drjit.refine_steps)
    return {
        "hit_mask_share": float((glsl.hit == drjit.hit)[reflective].mean()),
        "hit_pixel": float(distance.max(initial=0.0)),
        "hit_pixel_share": float((distance <= GLOSSY_GLSL.hit_pixel).mean()) if both.any() else 1.0,
        "colour_share": float((colour <= GLOSSY_GLSL.colour).mean()) if both.any() else 1.0,
        "confidence_share": float((np.abs(glsl.confidence - drjit.confidence)[both]
                                   <= GLOSSY_GLSL.confidence).mean()) if both.any() else 1.0,
        "step_share": float(same_steps[reflective].mean()),
        "end_reason_share": float((glsl.end_reason == drjit.end_reason)[reflective].mean()),
    }


def _check(measured: dict, params: SSRParams, name: str, glsl, drjit) -> None:
    # mip and blur keep the mirror march's hit, held to the bar for every common hit; stochastic reports
    # the strongest lobe ray's, which another ray can overtake when two strengths are nearly equal.
    pixel_ok = (measured["hit_pixel"] <= GLOSSY_GLSL.hit_pixel if params.glossy != "stochastic"
                else measured["hit_pixel_share"] >= GLOSSY_GLSL.hit_pixel_share)
    passed = (pixel_ok and measured["hit_mask_share"] >= GLOSSY_GLSL.hit_mask_share
              and measured["colour_share"] >= GLOSSY_GLSL.colour_share
              and measured["confidence_share"] >= GLOSSY_GLSL.colour_share
              and measured["step_share"] >= GLOSSY_GLSL.step_share
              and measured["end_reason_share"] >= GLOSSY_GLSL.step_share)
    if not passed:
        folder = save_failure_images(name, glsl_hit=glsl.hit, drjit_hit=drjit.hit, hit_differs=glsl.hit != drjit.hit,
                                     glsl_color=glsl.color, drjit_color=drjit.color)
        pytest.fail(f"{name}: {measured} against {GLOSSY_GLSL} (images in {folder})")


@pytest.mark.parametrize("case", CASES, ids=[_case_id(case) for case in CASES])
def test_glsl_matches_drjit_on_glossy_strips(gl_context, uploaded, case):
    from ssrtruth.raster.ssr import trace as glsl_trace
    from ssrtruth.ssr import trace

    method, params = case
    gbuffer, textures = uploaded("glossy-strips")
    glossy = gbuffer.reflective & (gbuffer.roughness > 0)
    assert glossy.mean() > 0.1  # the strips are in view
    glsl = glsl_trace(gl_context, textures, method=method, params=params)
    drjit = trace(gbuffer, method=method, params=params)
    _check(_agreement(glsl, drjit, gbuffer), params, f"raster_glossy_{_case_id(case)}", glsl, drjit)
    cut = glossy & (gbuffer.roughness > params.roughness_cutoff)
    assert np.all(glsl.end_reason[cut] == EndReason.NOT_TRACED) and not glsl.march_steps[cut].any()
    traced = glossy & ~cut
    if params.glossy != "blur":  # the mode changes what the mirror march found on the rough strips
        mirror = glsl_trace(gl_context, textures, method=method, params=dataclasses.replace(params, glossy="none"))
        both = glsl.hit & mirror.hit & traced
        assert np.any(np.abs(glsl.color - mirror.color).max(axis=-1)[both] > 1e-3)
    if params.glossy == "stochastic":  # K rays' steps
        assert glsl.march_steps[traced].sum() > mirror.march_steps[traced].sum()


# ------------------------------------------------------------------ the pipeline and the CLI
@pytest.mark.mitsuba  # the pipeline draws the scene Mitsuba loaded; the Dr.Jit driver
def test_pipeline_traces_the_glossy_mode(gl_context):
    """``pipeline(params=...)`` runs the glossy mode on its rasterized G-buffer, as Dr.Jit does on the G-buffer
    read back; its timings hold the mode's passes under ``ssr-<method>``."""
    from ssrtruth.raster.pipeline import pipeline
    from ssrtruth.ssr import trace

    params = SSRParams(glossy="stochastic", glossy_rays=2, roughness_cutoff=0.3)
    result = pipeline("glossy-strips", size=(160, 90), methods=["screen"], params=params, frames=1,
                      cubemap_size=16, ctx=gl_context)
    glsl = result.traces["screen"]
    assert glsl.params.glossy == "stochastic" and glsl.params.glossy_rays == 2
    drjit = trace(result.gbuffer, method="screen", params=params)
    glossy = result.gbuffer.reflective & (result.gbuffer.roughness > 0)
    assert glossy.mean() > 0.1
    _check(_agreement(glsl, drjit, result.gbuffer), params, "raster_glossy_pipeline", glsl, drjit)
    cut = glossy & (result.gbuffer.roughness > 0.3)
    assert cut.any() and np.all(glsl.end_reason[cut] == EndReason.NOT_TRACED)
    assert len(result.timings["ssr-screen"]) == 1


def _run_cli(capsys, *args):
    from ssrtruth.cli import main

    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.mitsuba
def test_cli_raster_takes_the_glossy_options(capsys, tmp_path):
    from ssrtruth import exr

    out = tmp_path / "out"
    code, stdout, err = _run_cli(capsys, "raster", "glossy-strips", "--size", "96x54", "--frames", "1",
                                 "--method", "screen", "--glossy", "mip", "--roughness-cutoff", "0.3",
                                 "--cubemap-size", "16", "-o", out)
    assert code == 0, err
    assert "ssr-screen" in stdout
    trace, _, _ = exr.load_trace(out / "raster-ssr-screen.exr")
    assert trace.params.glossy == "mip" and trace.params.roughness_cutoff == 0.3
    gbuffer, _ = exr.load_gbuffer(out / "raster-gbuffer.exr")
    cut = gbuffer.reflective & (gbuffer.roughness > 0.3)
    assert cut.any() and np.all(trace.end_reason[cut] == EndReason.NOT_TRACED)
    assert trace.hit[gbuffer.reflective & ~cut].any()


@pytest.mark.parametrize("args, fragment", [
    (("--glossy", "blur"), "--blur"),
    (("--glossy", "stochastic", "--rays", "0"), "--rays"),
    (("--roughness-cutoff", "1.5"), "--roughness-cutoff"),
    (("--blur", "-1"), "--blur"),
])
def test_cli_raster_refuses_bad_glossy_options(capsys, tmp_path, args, fragment):
    """One line naming the flag, exit 2, nothing written (before the scene is loaded)."""
    out = tmp_path / "out"
    code, _, err = _run_cli(capsys, "raster", "glossy-strips", "--size", "96x54", *args, "-o", out)
    lines = [line for line in err.splitlines() if line.startswith("ssrtruth: error:")]
    assert code == 2 and len(lines) == 1 and fragment in lines[0], err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.mitsuba
def test_cli_raster_warns_of_a_glossy_mode_without_rough_surfaces(capsys, tmp_path):
    code, _, err = _run_cli(capsys, "raster", "cornell-mirror", "--size", "64x36", "--frames", "1", "--method",
                            "screen", "--glossy", "mip", "--cubemap-size", "16", "-o", tmp_path / "out")
    assert code == 0, err
    assert "no rough reflective pixels" in err
