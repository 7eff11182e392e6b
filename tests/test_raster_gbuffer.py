"""The rasterized G-buffer against Mitsuba's G-buffer of the same view, and the
composite pass against ssrtruth.fallback on identical inputs.

Silhouettes aside (pixels whose 3x3 neighbourhood holds two shape ids in
Mitsuba's G-buffer), depth and normals must agree on at least 99 % of pixels
(the issue's bar); every test fails on any GL error (``gl_context``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from scene_files import write_cylinder_scene

from conftest import save_failure_images


@dataclass(frozen=True)
class RasterTolerances:
    # Share of non-silhouette pixels that must agree (required by the issue).
    agreement: float = 0.99
    # Window depth, |raster - Mitsuba|. 16 bits: one quantum 2^-16 = 1.5e-5
    # (measured max 9.2e-6 over the 10 bundled views at 320x180). 24 bits and
    # 32-bit float: the float32 window depth near 1 has an ulp of 6e-8, and
    # Mitsuba's float32 sphere hits are off by ~4e-4 m (tests/tolerances.py):
    # measured p99 9.5e-7, max 3.0e-6 (mirror-sphere low), 1.8e-7 elsewhere.
    depth: dict = None
    # Normals: cos between the raster's interpolated normal and Mitsuba's
    # shading normal; measured p1 0.9999999 on every view (tessellated
    # spheres: 256 x 128 segments).
    normal_cos: float = 0.9999
    # Shape ids and valid masks, share of all pixels: measured >= 0.9930
    # (nave altar, 16 bits: z-fighting of coplanar floor decals), >= 0.9999
    # with 24 bits.
    shape_agreement: float = 0.99
    # Colour of non-reflective pixels within 1 % of Mitsuba's, share (see the test).
    colour_agreement: float = 0.9
    # Composite pass vs resolve_variants on the same inputs: float32 rounding
    # (measured max 1.2e-6 on atrium with blur 20).
    composite_abs: float = 1e-5

    def depth_tolerance(self, bits: int) -> float:
        return 2.0 ** -16 if bits == 16 else 2e-6


TOL = RasterTolerances()

VIEWS = [("mirror-sphere", "front"), ("mirror-sphere", "low"), ("cornell-mirror", "front"),
         ("cornell-mirror", "corner"), ("atrium", "nave"), ("atrium", "aisle"), ("table-room", "table"),
         ("table-room", "window"), ("nave", "aisle"), ("nave", "altar")]


@pytest.fixture(scope="module")
def raster_scenes(gt):
    from ssrtruth.raster.scene import raster_scene

    cache = {}

    def get(name):
        if name not in cache:
            loaded = gt.load_scene(name)
            cache[name] = (loaded, raster_scene(loaded))
        return cache[name]

    return get


def _silhouettes(shape_id: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    return ndimage.maximum_filter(shape_id, 3) != ndimage.minimum_filter(shape_id, 3)


def _rasterize(ctx, raster, camera, shape_names, bits):
    from ssrtruth.raster.gbuffer import GBufferPass, read_gbuffer

    gbuffer_pass = GBufferPass(ctx, raster, depth_bits=bits)
    try:
        return read_gbuffer(gbuffer_pass.render(camera), shape_names)
    finally:
        gbuffer_pass.release()


# 24 bits on every view; 16 and 32 on one view of a curved and of a flat scene.
DEPTH_CASES = [(scene, view, 24) for scene, view in VIEWS] + \
    [(scene, view, bits) for scene, view in (("mirror-sphere", "front"), ("nave", "altar")) for bits in (16, 32)]


@pytest.mark.parametrize("scene_name, view, bits", DEPTH_CASES)
def test_rasterized_depth_and_normals_match_mitsuba(gl_context, render_cache, raster_scenes, scene_name, view, bits):
    loaded, raster = raster_scenes(scene_name)
    _, mitsuba, _, _ = render_cache(scene_name, view)
    ours = _rasterize(gl_context, raster, mitsuba.camera, loaded.shape_names, bits)
    inner = mitsuba.valid & ~_silhouettes(mitsuba.shape_id)
    depth_ok = np.abs(ours.depth - mitsuba.depth) <= TOL.depth_tolerance(bits)
    normal_ok = np.sum(ours.normal * mitsuba.normal, axis=-1) >= TOL.normal_cos
    shapes_ok = (ours.shape_id == mitsuba.shape_id) & (ours.valid == mitsuba.valid)
    # Linear depth is resolved from the depth buffer as an engine does, in
    # float32: linearising a window depth near 1 amplifies its rounding by about
    # z / near (measured max 4.1e-5 relative against float64, every view).
    expected_linear = mitsuba.camera.linear_depth(ours.depth.astype(np.float64))
    np.testing.assert_allclose(ours.linear_depth[ours.valid], expected_linear[ours.valid], rtol=2e-4)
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


def test_depth_buffer_has_the_requested_precision(gl_context, render_cache, raster_scenes):
    loaded, raster = raster_scenes("mirror-sphere")
    _, mitsuba, _, _ = render_cache("mirror-sphere", "front")
    quantum = 65535.0
    depth16 = _rasterize(gl_context, raster, mitsuba.camera, loaded.shape_names, 16).depth[mitsuba.valid]
    # A 16-bit buffer stores k / 65535: read back as float, every value is within float32 rounding of one.
    np.testing.assert_allclose(depth16 * quantum, np.round(depth16 * quantum), atol=2e-3)
    depth32 = _rasterize(gl_context, raster, mitsuba.camera, loaded.shape_names, 32).depth[mitsuba.valid]
    off_grid = np.abs(depth32 * quantum - np.round(depth32 * quantum)) > 2e-3
    assert off_grid.mean() > 0.9  # a float buffer is not on the 16-bit grid


def test_background_and_positions_follow_gbuffer_conventions(gl_context, render_cache, raster_scenes):
    loaded, raster = raster_scenes("mirror-sphere")
    _, mitsuba, _, _ = render_cache("mirror-sphere", "front")
    ours = _rasterize(gl_context, raster, mitsuba.camera, loaded.shape_names, 32)
    camera = mitsuba.camera
    background = ~ours.valid
    assert background.any()
    assert np.all(ours.depth[background] == 1.0) and np.all(ours.shape_id[background] == -1)
    np.testing.assert_allclose(ours.linear_depth[background], camera.far, rtol=1e-6)
    # The sky: escaped pixels show the environment, drawn from a 128^2 cubemap
    # baked with Mitsuba's own eval and filtered bilinearly (a skybox): measured
    # median relative difference 1e-5, max 3.7 % on mirror-sphere's gradient sky.
    relative = np.abs(ours.color - mitsuba.color)[background] / np.maximum(mitsuba.color[background], 1e-6)
    assert np.median(relative) < 1e-3 and relative.max() < 0.05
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


@pytest.mark.parametrize("scene_name, view", VIEWS)
def test_lighting_with_shadow_maps_matches_the_ground_truth_colour(gl_context, render_cache, raster_scenes,
                                                                   scene_name, view):
    # The G-buffer pass shades like the truth's colour layer (emission + Lambert
    # from delta lights), shadows from a 1024^2-per-tile depth atlas where the
    # truth traces shadow rays. Measured share within 1 % at 320x180: 0.924
    # (atrium aisle: blurred sun-shadow edges) to 0.9995 (cornell-mirror corner).
    loaded, raster = raster_scenes(scene_name)
    _, mitsuba, _, _ = render_cache(scene_name, view)
    ours = _rasterize(gl_context, raster, mitsuba.camera, loaded.shape_names, 24)
    agreement = _colour_agreement(ours, mitsuba)
    if agreement < TOL.colour_agreement:
        save_failure_images(f"raster-colour-{scene_name}-{view}", raster=ours.color, mitsuba=mitsuba.color)
    assert agreement >= TOL.colour_agreement


def test_shadow_maps_are_what_makes_the_colours_agree(gl_context, render_cache, raster_scenes):
    from ssrtruth.raster.gbuffer import GBufferPass, read_gbuffer

    # Without them the sunlit hall is lit everywhere: measured 0.157 (atrium nave) against 0.952 with them.
    loaded, raster = raster_scenes("atrium")
    _, mitsuba, _, _ = render_cache("atrium", "nave")
    unshadowed = GBufferPass(gl_context, raster, shadows=False)
    try:
        ours = read_gbuffer(unshadowed.render(mitsuba.camera), loaded.shape_names)
    finally:
        unshadowed.release()
    assert _colour_agreement(ours, mitsuba) < 0.5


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
    from ssrtruth.raster import RasterError
    from ssrtruth.raster.scene import raster_scene

    xml = write_cylinder_scene(tmp_path)
    with pytest.raises(RasterError, match=r"shape 'pillar' \(Cylinder\): not supported by the rasterizer") as info:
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
