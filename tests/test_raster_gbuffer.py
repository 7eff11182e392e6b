"""The rasterized G-buffer against Mitsuba's G-buffer of the same view, and the
composite pass against ssrtruth.fallback on identical inputs.

Silhouettes aside (pixels whose 3x3 neighbourhood holds two shape ids in
Mitsuba's G-buffer), depth and normals must agree on at least 99 % of pixels
(the issue's bar); every test fails on any GL error (``gl_context``).
"""

from __future__ import annotations

import numpy as np
import pytest

from scene_files import write_cylinder_scene

from conftest import save_failure_images
from tolerances import RASTER_GBUFFER as TOL

VIEWS = [("mirror-sphere", "front"), ("mirror-sphere", "low"), ("cornell-mirror", "front"),
         ("cornell-mirror", "corner"), ("atrium", "nave"), ("atrium", "aisle"), ("table-room", "table"),
         ("table-room", "window"), ("nave", "aisle"), ("nave", "altar")]


def _on_worker_of(scene: str):
    """Tests of one scene share its G-buffer passes (shadow atlases) and rasterized
    views: under ``--dist loadgroup`` they run on one xdist worker."""
    return pytest.mark.xdist_group(f"raster-gbuffer-{scene}")


@pytest.fixture(scope="module")
def raster_scenes(render_cache):
    from ssrtruth.gt.drawables import raster_scene

    cache = {}

    def get(name):
        if name not in cache:
            loaded = render_cache.scene(name)
            cache[name] = (loaded, raster_scene(loaded))
        return cache[name]

    return get


@pytest.fixture(scope="module")
def rasterized(_gl_session, raster_scenes):
    """``get(scene, view, camera, bits) -> GBuffer``: the view rasterized with
    shadow maps, once per module. One GBufferPass (one shadow atlas) per scene
    and depth precision renders all its views, as it does a game's frames."""
    from ssrtruth.raster.gbuffer import GBufferPass, read_gbuffer

    passes, results = {}, {}

    def get(scene_name, view, camera, bits):
        key = (scene_name, view, camera.size, bits)
        if key not in results:
            loaded, raster = raster_scenes(scene_name)
            if (scene_name, bits) not in passes:
                passes[(scene_name, bits)] = GBufferPass(_gl_session, raster, depth_bits=bits)
            results[key] = read_gbuffer(passes[(scene_name, bits)].render(camera), loaded.shape_names)
        return results[key]

    yield get
    with _gl_session:  # see gl_context
        _gl_session.error  # errors of the last test are its own (gl_context)
        for gbuffer_pass in passes.values():
            gbuffer_pass.release()
        error = _gl_session.error
    assert error == "GL_NO_ERROR", f"GL error releasing the G-buffer passes: {error}"


def _silhouettes(shape_id: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    return ndimage.maximum_filter(shape_id, 3) != ndimage.minimum_filter(shape_id, 3)


# 24 bits on every view; 16 and 32 on one view of a curved and of a flat scene.
DEPTH_CASES = [pytest.param(scene, view, bits, marks=_on_worker_of(scene)) for scene, view, bits in
               [(scene, view, 24) for scene, view in VIEWS] +
               [(scene, view, bits) for scene, view in (("mirror-sphere", "front"), ("nave", "altar"))
                for bits in (16, 32)]]


@pytest.mark.parametrize("scene_name, view, bits", DEPTH_CASES)
def test_rasterized_depth_and_normals_match_mitsuba(gl_context, render_cache, rasterized, scene_name, view, bits):
    _, mitsuba, _, _ = render_cache(scene_name, view)
    ours = rasterized(scene_name, view, mitsuba.camera, bits)
    inner = mitsuba.valid & ~_silhouettes(mitsuba.shape_id)
    depth_ok = np.abs(ours.depth - mitsuba.depth) <= TOL.depth_tolerance(bits)
    normal_ok = np.sum(ours.normal * mitsuba.normal, axis=-1) >= TOL.normal_cos
    shapes_ok = (ours.shape_id == mitsuba.shape_id) & (ours.valid == mitsuba.valid)
    # Linear depth is resolved from the depth buffer as an engine does, in float32.
    expected_linear = mitsuba.camera.linear_depth(ours.depth.astype(np.float64))
    np.testing.assert_allclose(ours.linear_depth[ours.valid], expected_linear[ours.valid], rtol=TOL.linear_depth_rel)
    shares = {"depth": depth_ok[inner].mean(), "normal": normal_ok[inner].mean(), "shape": shapes_ok.mean()}
    if min(shares["depth"], shares["normal"]) < TOL.agreement or shares["shape"] < TOL.shape_agreement:
        save_failure_images(f"raster-gbuffer-{scene_name}-{view}-{bits}", depth_ok=depth_ok, normal_ok=normal_ok,
                            raster_depth=ours.linear_depth, mitsuba_depth=mitsuba.linear_depth)
    assert shares["depth"] >= TOL.agreement, shares
    assert shares["normal"] >= TOL.agreement, shares
    assert shares["shape"] >= TOL.shape_agreement, shares
    # Reflective masks and materials come from the same materials table.
    both = ours.valid & mitsuba.valid & (ours.shape_id == mitsuba.shape_id)
    assert np.array_equal(ours.reflective[both], mitsuba.reflective[both])
    np.testing.assert_allclose(ours.r0[both & ours.reflective], mitsuba.r0[both & ours.reflective], atol=1e-6)


@_on_worker_of("mirror-sphere")
def test_depth_buffer_has_the_requested_precision(gl_context, render_cache, rasterized):
    _, mitsuba, _, _ = render_cache("mirror-sphere", "front")
    quantum = 65535.0
    depth16 = rasterized("mirror-sphere", "front", mitsuba.camera, 16).depth[mitsuba.valid]
    # A 16-bit buffer stores k / 65535: read back as float, every value is within float32 rounding of one.
    np.testing.assert_allclose(depth16 * quantum, np.round(depth16 * quantum), atol=2e-3)
    depth32 = rasterized("mirror-sphere", "front", mitsuba.camera, 32).depth[mitsuba.valid]
    off_grid = np.abs(depth32 * quantum - np.round(depth32 * quantum)) > 2e-3
    assert off_grid.mean() > 0.9  # a float buffer is not on the 16-bit grid


@_on_worker_of("mirror-sphere")
def test_background_and_positions_follow_gbuffer_conventions(gl_context, render_cache, rasterized):
    _, mitsuba, _, _ = render_cache("mirror-sphere", "front")
    ours = rasterized("mirror-sphere", "front", mitsuba.camera, 32)
    camera = mitsuba.camera
    background = ~ours.valid
    assert background.any()
    assert np.all(ours.depth[background] == 1.0) and np.all(ours.shape_id[background] == -1)
    np.testing.assert_allclose(ours.linear_depth[background], camera.far, rtol=1e-6)
    # The sky: escaped pixels show the environment, drawn from a 128^2 cubemap (a skybox).
    relative = np.abs(ours.color - mitsuba.color)[background] / np.maximum(mitsuba.color[background], 1e-6)
    assert np.median(relative) < TOL.sky_median_rel and relative.max() < TOL.sky_max_rel
    # Positions are reconstructed from depth and reproject onto their own pixel centres.
    rows, cols = np.nonzero(ours.valid)
    projected = camera.view_to_pixel(ours.position[rows, cols].astype(np.float64))
    np.testing.assert_allclose(projected[:, 0], cols + 0.5, atol=1e-3)
    np.testing.assert_allclose(projected[:, 1], rows + 0.5, atol=1e-3)


def _colour_agreement(ours, mitsuba) -> float:
    """Share of non-reflective, non-silhouette pixels whose colour is within 1 % of Mitsuba's."""
    inner = mitsuba.valid & ours.valid & ~mitsuba.reflective & ~_silhouettes(mitsuba.shape_id)
    relative = np.abs(ours.color - mitsuba.color).max(axis=-1) / (mitsuba.color.max(axis=-1) + 1e-3)
    return float((relative[inner] <= 0.01).mean())


@pytest.mark.parametrize("scene_name, view", [pytest.param(*case, marks=_on_worker_of(case[0])) for case in VIEWS])
def test_lighting_with_shadow_maps_matches_the_ground_truth_colour(gl_context, render_cache, rasterized,
                                                                   scene_name, view):
    # The G-buffer pass shades like the truth's colour layer, shadows from a
    # depth atlas where the truth traces shadow rays (TOL.colour_agreement).
    _, mitsuba, _, _ = render_cache(scene_name, view)
    ours = rasterized(scene_name, view, mitsuba.camera, 24)
    agreement = _colour_agreement(ours, mitsuba)
    if agreement < TOL.colour_agreement:
        save_failure_images(f"raster-colour-{scene_name}-{view}", raster=ours.color, mitsuba=mitsuba.color)
    assert agreement >= TOL.colour_agreement


@_on_worker_of("atrium")
def test_shadow_maps_are_what_makes_the_colours_agree(gl_context, render_cache, raster_scenes):
    from ssrtruth.raster.gbuffer import GBufferPass, read_gbuffer

    # Without them the sunlit hall is lit everywhere (TOL.unshadowed_colour_agreement).
    loaded, raster = raster_scenes("atrium")
    _, mitsuba, _, _ = render_cache("atrium", "nave")
    unshadowed = GBufferPass(gl_context, raster, shadows=False)
    try:
        ours = read_gbuffer(unshadowed.render(mitsuba.camera), loaded.shape_names)
    finally:
        unshadowed.release()
    assert _colour_agreement(ours, mitsuba) < TOL.unshadowed_colour_agreement


@pytest.mark.parametrize("blur", [0.0, 20.0])
@pytest.mark.parametrize("blend_mode", ["add", "binary", "fade"])
def test_composite_pass_matches_resolve_variants(gl_context, render_cache, blend_mode, blur):
    from ssrtruth.fallback import resolve_variants
    from ssrtruth.vocabulary import VARIANTS
    from ssrtruth.raster.composite import CompositePass, read_composite, upload_cubemap, upload_trace
    from ssrtruth.raster.textures import upload_gbuffer
    from ssrtruth.ssr import trace

    _, gbuffer, _, cubemap = render_cache("atrium", "nave")
    result = trace(gbuffer, method="screen")
    expected = resolve_variants(gbuffer, result, cubemap, blend_mode=blend_mode, blur=blur)
    textures = upload_gbuffer(gl_context, gbuffer)
    traced = upload_trace(gl_context, result)
    cube = upload_cubemap(gl_context, cubemap)
    composite_pass = CompositePass(gl_context)
    for variant in VARIANTS:
        composite, reflection = read_composite(composite_pass.render(textures, traced, cube, cubemap, variant=variant,
                                                                     blend_mode=blend_mode, blur=blur))
        np.testing.assert_allclose(reflection, expected.reflection[variant], atol=TOL.composite_abs,
                                   rtol=TOL.composite_abs, err_msg=variant)
        np.testing.assert_allclose(composite, expected.composite[variant], atol=TOL.composite_abs,
                                   rtol=TOL.composite_abs, err_msg=variant)
    for texture in (cube,):
        texture.release()
    textures.release()
    traced.release()


def test_unsupported_shape_is_named(gl_context, gt, tmp_path):
    from ssrtruth.gt.drawables import UnsupportedGeometryError, raster_scene

    xml = write_cylinder_scene(tmp_path)
    with pytest.raises(UnsupportedGeometryError, match=r"shape 'pillar' \(Cylinder\): not supported by the rasterizer") as info:
        raster_scene(gt.load_scene(xml))
    assert "\n" not in str(info.value)


def test_shader_compile_error_is_one_line_with_the_log(gl_context):
    from ssrtruth.raster import RasterError
    from ssrtruth.raster.programs import program

    # A define that breaks the source: the compiler's first error line is in the message.
    with pytest.raises(RasterError, match=r"shader fullscreen_vertex\+resolve_fragment: does not compile: .*") as info:
        program(gl_context, "fullscreen_vertex", "resolve_fragment", defines={"out_linear_depth": "1.0 +"})
    assert "\n" not in str(info.value)
    with pytest.raises(RasterError, match="no such file"):
        program(gl_context, "fullscreen_vertex", "no_such_shader")


def test_programs_are_cached_per_context(gl_context):
    from ssrtruth.raster.programs import program

    first = program(gl_context, "fullscreen_vertex", "resolve_fragment")
    assert program(gl_context, "fullscreen_vertex", "resolve_fragment") is first
