"""Every tolerance the tests use, in one place, each with how it was chosen.

Measured on the project's CPU machine (2 cores, llvm_ad_rgb, mitsuba 3.9.1,
drjit 1.5.0) unless stated otherwise. One frozen dataclass per area, one
instance of each:

=================  ===================================  ==============================
instance           area                                 used by
=================  ===================================  ==============================
``TOL``            ground truth vs analytic / aov       test_gt_mirror_sphere, test_accuracy
``ACCURACY``       margins on the measured accuracy     test_accuracy
``SCENES``         what the bundled scenes show         test_scenes
``FALLBACK``       cubemap fallback vs the truth        test_fallback
``KERNEL``         Dr.Jit SSR kernels vs numpy refs     test_ssr_kernels
``RASTER_SSR``     GLSL SSR pass vs Dr.Jit kernels      test_raster_ssr
``RASTER_GBUFFER`` raster G-buffer vs Mitsuba's         test_raster_gbuffer
``MESHES``         users' mesh files                    test_mesh_files, test_mesh_textures
=================  ===================================  ==============================
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    """The ground truth (ssrtruth.gt) against analytic geometry and Mitsuba's aov integrator."""

    # Reprojection of G-buffer positions to their own pixel centre. Positions are
    # float32 (pixel ray direction x distance); float32 rounding gives up to
    # up to 4e-5 px at 320x180 (measured, mirror-sphere front and low); the issue
    # asks for 1e-3 px.
    reprojection_px: float = 1e-3
    # Window depth recomputed from the stored position (float32 storage of a
    # float64 value): half an ulp of float32 near 1 is 6e-8.
    depth_abs: float = 1e-6
    # Share of pixels on which the G-buffer must agree with Mitsuba's own aov
    # integrator (required by the issue).
    aov_agreement: float = 0.999
    # G-buffer vs aov position, relative to the distance from the eye: the aov
    # position is Mitsuba's barycentric/analytic hit point, ours is the pixel
    # ray times Mitsuba's t; both float32, they differ by a few ulps of the
    # world coordinates (measured max 6.1e-6 relative on mirror-sphere 320x180;
    # the valid masks agreed on 100 % of pixels, normals to cos 0.9999997).
    aov_position_rel: float = 1e-4
    # Normals: angle between ours (turned towards the eye) and aov's sh_normal.
    aov_normal_cos: float = 0.9999
    # Analytic ray-plane hits (float64) vs the G-buffer's plane positions, in
    # metres: float32 world coordinates ~10 m have an ulp of 1e-6 (measured
    # max 6e-6 m on mirror-sphere at 320x180).
    analytic_plane_m: float = 1e-4
    # Analytic ray-sphere hits vs Mitsuba's mirror-ray hits, as |dp| * cos(incidence)
    # in metres. Mitsuba's float32 sphere intersection is off by ~4e-4 m at
    # normal incidence and the error grows as 1/cos towards grazing rays (the
    # quadratic's conditioning); Mitsuba reprojects the point onto the sphere.
    # Measured on mirror-sphere 320x180: median |dp| 3.8e-4 m, max |dp| cos 5.9e-4 m
    # (front), 2.8e-4 m and 5.0e-4 m (low).
    analytic_sphere_m: float = 1e-3
    # Share of reflective pixels whose hit/escaped classification must equal the
    # analytic one: only rays grazing a sphere's silhouette (|discriminant| at
    # float32 noise) may differ (measured 0.99982 front, 0.99976 low). Also the
    # bound on escaped-category vs analytic escape set (test_accuracy).
    analytic_hit_agreement: float = 0.999
    # Fresnel: stored float32 vs an independent float64 Schlick evaluation.
    fresnel_abs: float = 1e-5


TOL = Tolerances()


@dataclass(frozen=True)
class AccuracyMargins:
    """Margins on the values in tests/accuracy_measured.json (tools/measure_accuracy.py).

    Shares move by a few tenths of a percent between LLVM builds and kernel
    changes that do not change the algorithm; these margins catch real
    regressions (a broken depth test moves correct_share by > 0.1).
    """

    # Correct share of visible pixels may drop this much.
    correct_margin: float = 0.02
    # False-hit share may rise this much (absolute) ...
    wrong_margin: float = 0.01
    # ... or by this factor, whichever is larger.
    wrong_factor: float = 1.25
    # Share of SSR's error a fallback recovers may drop this much.
    recovery_margin: float = 0.05
    # Share of the atrium's upper-gallery reflections that are off-screen (view
    # nave): measured 0.669 at 320x180 (the camera looks down 10 degrees; the
    # rest is the gallery the camera does see). Margin 0.1.
    atrium_gallery_offscreen: float = 0.57


ACCURACY = AccuracyMargins()


@dataclass(frozen=True)
class SceneTolerances:
    """What the bundled scenes were designed to show (test_scenes)."""

    # Smallest category share among the five default views, measured at 320x180
    # with `truth_categories` (default tolerance): mirror-sphere front occluded
    # 0.009, cornell-mirror front backface 0.026, table-room table occluded 0.027;
    # atrium nave and nave aisle have every class above 0.02. Half the smallest,
    # so that each class stays plainly visible.
    min_category_share: float = 0.0045


SCENES = SceneTolerances()


@dataclass(frozen=True)
class FallbackTolerances:
    """The cubemap fallback against the truth on escaped pixels (test_fallback).

    The sky is infinitely far away: seen from the probe or from the mirror it is
    the same, so CM must reproduce the truth on escaped pixels except where a
    sphere hides that direction from the probe; nearest-texel lookup of a 32^2
    cubemap adds a little. Measured (mirror-sphere, 320x180, view front): 0.990
    of escaped pixels within 5 %, median relative error 0.0070.
    """

    # Median relative error on escaped pixels.
    sky_median_rel: float = 0.02
    # Relative error that counts as "within" ...
    sky_close_rel: float = 0.05
    # ... and the share of escaped pixels that must be within it.
    sky_close_share: float = 0.95


FALLBACK = FallbackTolerances()


@dataclass(frozen=True)
class KernelTolerances:
    """The Dr.Jit SSR kernels (float32) against the numpy references (float64), test_ssr_kernels."""

    # Required share of reflective pixels with the same hit mask and the same
    # step counts (the bound).
    agreement: float = 0.999
    # The hit-pixel bound where both hit ...
    hit_pixel_px: float = 1e-3
    # ... met on this share of common hits. The rest differ by one final bisection
    # interval (ds / 2**binary_steps: 1/256 px by default) where delta at the last
    # midpoint is 0 within float32 rounding. Measured at 96x54 (these cases): all
    # hit masks and step counts equal; hit pixels beyond 1e-3 px on 0-0.3 % of
    # common hits with linear depth and 1.15 % with ndc (window depth near 1 has
    # float32 steps of 6e-8, so ties are common), never beyond 0.0039 px.
    hit_pixel_share: float = 0.985


KERNEL = KernelTolerances()


@dataclass(frozen=True)
class RasterSSRTolerances:
    """The GLSL SSR pass (ssrtruth.raster.ssr) against the Dr.Jit kernel on the same G-buffer.

    How they were measured: every case of tests/test_raster_ssr.py (the five
    bundled scenes at 320x180, default views; both methods with the default
    SSRParams; the variants there), Mesa 22.3.6 llvmpipe (LLVM 15) against
    Dr.Jit 1.5.0 on the LLVM backend (AVX-512), 2 cores. All 20 cases gave the
    same hit flag and the same march and refinement counts on 100 % of the
    reflective pixels; 78-90 % of the common hits at the bit-identical screen
    point; the largest hit-point distance 0.028 px (table-room, view, linear);
    the largest hit-position distance 0.0016 m (atrium, screen, ndc); confidence
    within 3.6e-4; the same colour on >= 99.99 % of the common hits (atrium,
    view, ndc: one hit 0.014 px from a pixel border).
    """

    #: Share of reflective pixels whose hit flag agrees: the issue's bar
    #: (measured: 1.0 in every case).
    hit_mask_share: float = 0.995
    #: Largest distance (pixels) between the hit points of a common hit, for
    #: every common hit: the issue's bar (measured: at most 0.028 px).
    hit_pixel: float = 0.5
    #: Share of reflective pixels with the same march and refinement counts
    #: (measured: 1.0 in every case; the margin is for a float tie at a step).
    step_share: float = 0.995
    #: Largest distance (scene units) between the view-space hit positions
    #: (measured: at most 0.0016 on atrium).
    hit_position: float = 0.01
    #: Largest confidence difference on common hits (measured: at most 3.6e-4).
    confidence: float = 1e-3
    #: Share of common hits that fetch the same colour (measured: >= 0.9999;
    #: a hit point a hundredth of a pixel from a pixel border may change pixel).
    color_share: float = 0.999


RASTER_SSR = RasterSSRTolerances()


@dataclass(frozen=True)
class RasterGBufferTolerances:
    """The rasterized G-buffer against Mitsuba's G-buffer of the same view (test_raster_gbuffer)."""

    # Share of non-silhouette pixels that must agree (required by the issue).
    agreement: float = 0.99
    # Window depth, |raster - Mitsuba|. 16 bits: one quantum 2^-16 = 1.5e-5
    # (measured max 9.2e-6 over the 10 bundled views at 320x180). 24 bits and
    # 32-bit float: the float32 window depth near 1 has an ulp of 6e-8, and
    # Mitsuba's float32 sphere hits are off by ~4e-4 m (TOL.analytic_sphere_m):
    # measured p99 9.5e-7, max 3.0e-6 (mirror-sphere low), 1.8e-7 elsewhere.
    depth_16: float = 2.0 ** -16
    depth_24_32: float = 2e-6
    # Linear depth is resolved from the depth buffer as an engine does, in
    # float32: linearising a window depth near 1 amplifies its rounding by about
    # z / near (measured max 4.1e-5 relative against float64, every view).
    linear_depth_rel: float = 2e-4
    # Normals: cos between the raster's interpolated normal and Mitsuba's
    # shading normal; measured p1 0.9999999 on every view (tessellated
    # spheres: 256 x 128 segments).
    normal_cos: float = 0.9999
    # Shape ids and valid masks, share of all pixels: measured >= 0.9930
    # (nave altar, 16 bits: z-fighting of coplanar floor decals), >= 0.9999
    # with 24 bits.
    shape_agreement: float = 0.99
    # The sky: escaped pixels show the environment, drawn from a 128^2 cubemap
    # baked with Mitsuba's own eval and filtered bilinearly (a skybox): measured
    # median relative difference 1e-5, max 3.7 % on mirror-sphere's gradient sky.
    sky_median_rel: float = 1e-3
    sky_max_rel: float = 0.05
    # Colour of non-reflective pixels within 1 % of Mitsuba's, share. The G-buffer
    # pass shades like the truth's colour layer (emission + Lambert from delta
    # lights), shadows from a 1024^2-per-tile depth atlas where the truth traces
    # shadow rays. Measured share within 1 % at 320x180: 0.924 (atrium aisle:
    # blurred sun-shadow edges) to 0.9995 (cornell-mirror corner).
    colour_agreement: float = 0.9
    # The same share without shadow maps must stay below this: the sunlit hall
    # is lit everywhere, measured 0.157 (atrium nave) against 0.952 with them.
    unshadowed_colour_agreement: float = 0.5
    # Composite pass vs resolve_variants on the same inputs: float32 rounding
    # (measured max 1.2e-6 on atrium with blur 20).
    composite_abs: float = 1e-5

    def depth_tolerance(self, bits: int) -> float:
        return self.depth_16 if bits == 16 else self.depth_24_32


RASTER_GBUFFER = RasterGBufferTolerances()


@dataclass(frozen=True)
class MeshTolerances:
    """Users' mesh files (test_mesh_files, test_mesh_textures)."""

    # OBJ map_Kd albedo vs the same file through Mitsuba's own OBJ loader:
    # measured max difference 9.5e-7 (float32 rounding of the two paths); 1e-5
    # is ten times that.
    native_obj_albedo_abs: float = 1e-5
    # A model on an added mirror floor, 160x90, default camera: measured
    # reflective share 0.285 (bunny) / 0.32 (teapot) ...
    model_reflective_share: float = 0.2
    # ... and 8.4 % / 19.4 % of mirror rays hit the model.
    model_in_mirror_share: float = 0.05
    # Conference room at 96x54: measured 95.3 % of pixels on lit front faces,
    # 98.4 % on front faces (from the earlier camera outside, at [468, 454,
    # 2598]: 1.4 %, the rest the back of the walls).
    conference_lit_front_share: float = 0.9


MESHES = MeshTolerances()
