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
``DDA``            the dda kernel vs its numpy ref      test_ssr_dda
``RASTER_SSR``     GLSL SSR pass vs Dr.Jit kernels      test_raster_ssr
``RASTER_GBUFFER`` raster G-buffer vs Mitsuba's         test_raster_gbuffer
``RASTER_LAYERS``  raster depth layers, GLSL options    test_raster_layers
``MESHES``         users' mesh files                    test_mesh_files, test_mesh_textures
=================  ===================================  ==============================
"""

from dataclasses import dataclass, field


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
    """Bounds around the references in tests/accuracy_measured.json, by kind of value.

    The references are written by `make accuracy-references`
    (tools/measure_accuracy.py, which applies the same bounds in its check
    mode); each value is tagged with its kind there:

    - ``geometry`` (the truth's category shares): one ray per pixel centre, no
      radiance: only pixel rounding (float32 intersections at silhouettes and at
      the depth tolerance) moves them. Two-sided absolute band.
    - ``outcome`` (SSR's correct share of visible, wrong share, misses by
      reason): geometry only too, but they measure the march; the regression
      margins the accuracy tests have had since they were written.
    - ``radiance`` (reflection errors, recovered shares): relative margins.
    - ``monte-carlo`` (a radiance value that depends on the sampler's seed):
      a statistical test on the combined standard error.
    """

    # Geometry: |new - old| <= this, as a share of the view's reflective pixels.
    # Pixel rounding only: at 320x180 a view has 10.9k (cornell-mirror corner)
    # to 33.6k (mirror-sphere front) reflective pixels, so 0.002 is 22-67
    # pixels changing category (16 times as many at 1280x720). Measured on the
    # project's CPU machine: bit-identical on a re-run (all 620 values of the
    # references) and across the 16 seeds of the Monte Carlo case; not yet
    # measured against the CUDA variant.
    geometry_abs: float = 0.002
    # Outcome: the correct share of visible pixels may drop this much (kept
    # since the tests were written: a broken depth test moves it by > 0.1) ...
    correct_margin: float = 0.02
    # ... the false-hit share may rise this much (absolute) ...
    wrong_margin: float = 0.01
    # ... or by this factor, whichever is larger (kept likewise).
    wrong_factor: float = 1.25
    # ... and each share of misses by reason (none: budget / offscreen / end /
    # thickness, of the reflective pixels) may move this much either way: a
    # pixel that leaves `correct` lands in one of them, so the same width as
    # correct_margin.
    miss_margin: float = 0.02
    # Radiance: the share of SSR-alone's reflection error a fallback recovers
    # (1 - E_variant / E_ssr) may drop this much (kept since the tests were
    # written). It is a ratio of two errors, so this is already a relative
    # margin: the fallback's error may grow by 5 % of SSR-alone's.
    recovery_margin: float = 0.05
    # Radiance: a variant's mean absolute reflection error may grow by this
    # fraction of itself. Measured at 320x180 (screen, every view): changing
    # the thickness from 0.2 to 0.15 or 0.3 (the same algorithm, another
    # parameter) moved a variant's MAE by at most 7.5 % (cornell-mirror) while
    # the correct share moved by at most 0.013, within correct_margin.
    error_relative: float = 0.10
    # Monte Carlo: |new - old| <= this many combined standard errors,
    # sqrt(stderr_old**2 + stderr_new**2) (one render: stderr_new is the
    # reference's per-render standard deviation `sd`). Two-sided 4 sigma:
    # 6e-5 false alarms per value for a normal estimate; the standard error
    # itself is estimated from 16 seeds, and 4 estimated sigmas stay above
    # 2.7 true ones for 95 % of such estimates (chi, 15 degrees of freedom).
    monte_carlo_sigmas: float = 4.0
    # At each view's own film size the default budget is max(W, H): a
    # `screen` ray tests every pixel at most once, so the budget never ends it
    # on screen (ssr_params). Share of reflective pixels whose miss is
    # `none: budget` there: 0 by construction.
    full_size_budget_share: float = 0.0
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
    # Required share of reflective pixels with the same end reason
    # (ssrtruth.vocabulary.EndReason): the hit/step bound above, as a reason
    # differs only where a float32 tie falls the other way (delta = 0 at a
    # step, a sample on the screen's edge or at s_end). Measured on the nine
    # CASES of test_ssr_kernels (96x54): 100 % equal in every case, every reason
    # present (reference shares hit / budget / offscreen / end / thickness, e.g.
    # mirror-sphere view 0.21 / 0.38 / 0.37 / 0 / 0.05, atrium screen
    # max_steps=16 0.25 / 0.70 / 0.02 / 0.001 / 0.03); and on the RANDOM_CASES
    # (1674 random rays, seeds 3-5): 100 %. The one tie seen: view with
    # thickness 0 (seed 3), 1 ray of 1674 (0.9994) where delta_hi is 0 in
    # float32: a hit for the kernel, a thickness miss for the reference.
    end_reason_agreement: float = 0.999


KERNEL = KernelTolerances()


@dataclass(frozen=True)
class RasterSSRTolerances:
    """The GLSL SSR pass (ssrtruth.raster.ssr) against the Dr.Jit kernel on the same G-buffer.

    How they were measured: every case of tests/test_raster_ssr.py (the five
    bundled scenes at 320x180, default views; both methods with the default
    SSRParams; the variants there), Mesa 22.3.6 llvmpipe (LLVM 15) against
    Dr.Jit 1.5.0 on the LLVM backend (AVX-512), 2 cores. All 20 cases gave the
    same hit flag and the same march and refinement counts on 100 % of the
    reflective pixels (re-measured with the default budget max(W, H) and the
    end reasons: the 20 cases and the 2 of the uniforms test gave the same hit
    flags, step counts and end reasons on 100 % of the reflective pixels, and
    the maxima below unchanged); 78-90 % of the common hits at the
    bit-identical screen point; the largest hit-point distance 0.028 px
    (table-room, view, linear);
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
    #: Share of reflective pixels with the same end reason
    #: (ssrtruth.vocabulary.EndReason): the step bar, since a reason changes
    #: only with a hit or a step count (measured: 1.0 in all 22 cases, every
    #: reason present, e.g. budget 0.60 of mirror-sphere's rays with max_steps=64).
    end_reason_share: float = 0.995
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


@dataclass(frozen=True)
class NoiseTolerances:
    """Monte Carlo shading against Mitsuba's own `direct` integrator (test_gt_noise).

    z = (ours - Mitsuba's) / sqrt(se_ours^2 + se_mitsuba^2) per pixel and
    channel, 64 samples each, 96x54, one non-delta emitter (area panel,
    constant sky, envmap); measured on the project's 2-core CPU machine.
    """

    # |mean z| bound. Measured (G-buffer colour and truth, per lighting): -0.04 .. 0.00 over 2600-7200
    # correlated channel values (1290-2400 pixels), whose mean has a sampling spread of about 0.03.
    z_mean_abs: float = 0.15
    # Spread of z. Measured 0.97 .. 1.03 (expected 1.016 for t with 63 degrees of freedom).
    z_std: tuple = (0.9, 1.12)
    # Our mean standard error over Mitsuba's at equal samples. Measured 0.99 .. 1.003 with MIS; without it
    # (emitter sampling only, the estimator before MIS) 2.43 on the constant sky and 1.44 on the envmap.
    se_ratio: tuple = (0.93, 1.07)
    # |summed difference| / its conservative standard error (see _check_sum): a 4-sigma bound on equal means.
    # Measured -0.63 .. 0.71 (ours vs Mitsuba, and MIS vs emitter-only).
    sum_z_abs: float = 4.0
    # MIS over emitter-only standard error at equal samples, mean over the truth's hit pixels. Measured:
    # constant 0.41, envmap 0.70, area 0.97-0.98 (a 2 m x 1.2 m panel 2 m above: emitter sampling is
    # already near-optimal for diffuse surfaces, and BSDF directions rarely reach the light). MIS traces
    # one BSDF ray per sample more; at equal rays (emitter-only with 2N samples, one emitter) the ratios
    # would be about 0.58, 0.99 and 1.38.
    mis_gain_max: dict = field(default_factory=lambda: {"constant": 0.5, "envmap": 0.8, "area": 1.03})


NOISE = NoiseTolerances()


@dataclass(frozen=True)
class DDATolerances:
    """The ``dda`` kernel (float32) against its numpy reference (float64), test_ssr_dda.

    The hit-mask, step and end-reason bounds are KERNEL's (the issue's).
    Measured on the seven CASES of test_ssr_dda (96x54; strides 1-4, jitter
    0-1, linear and ndc depth, thickness 0, a binding budget) and its three
    random-ray cases (1674 rays): hit masks, step counts and end reasons equal
    on 100 % of reflective pixels in every case (every reason present, e.g.
    atrium max_steps=16 stride 2: hit 0.48 / budget 0.44 / offscreen 0.04 /
    end 0.001 / thickness 0.04). The GLSL pass (``dda_fragment.glsl``) is held to
    RASTER_SSR's bounds: on the five GL_CASES of test_ssr_dda (320x180, Mesa
    llvmpipe vs Dr.Jit LLVM) hit flags, step counts and end reasons equal on
    100 % of reflective pixels; common hits at most 0.012 px and 0.0039 m apart
    (nave, ndc depth, stride 2; <= 6.1e-5 px with linear depth), confidence
    within 6.5e-4.
    """

    #: The issue's hit-pixel bound where both hit ...
    hit_pixel_px: float = 1e-3
    #: ... met on this share of common hits. The rest differ by one final
    #: bisection interval (1.5 stride / 2**binary_steps px) where the ray's
    #: depth at the last midpoint ties the scene's in float32. Measured: 1.0 at
    #: stride 1 (no bisection: max 1.3e-5 px), 0.9993 at stride 4 (max 0.023 px,
    #: exactly one interval), 0.9955 with ndc depth at stride 2 (max 0.012 px).
    hit_pixel_share: float = 0.99
    #: Slack added to one final interval for the largest difference on any
    #: common hit (float32 rounding of the sample point; measured <= 1.3e-5 px).
    hit_pixel_slack_px: float = 1e-4


DDA = DDATolerances()


# --- linear (Bevy, h3r2tic) ---
@dataclass(frozen=True)
class LinearTolerances:
    """The ``linear`` march (Bevy's depth raymarch): the numpy reference on the analytic
    floor scene, and the Dr.Jit kernel (float32) against the reference (float64), test_ssr_linear.

    Kernel against reference measured at 96x54 on the six CASES of test_ssr_linear and
    on its three random-ray cases (1674 rays), Dr.Jit 1.5.0 LLVM, 2 cores: hit flags,
    march and refinement counts and end reasons equal on 100 % of reflective pixels in
    every case (reference shares hit / offscreen / end / thickness e.g. mirror-sphere
    0.20 / 0.45 / 0.18 / 0.18, atrium no jitter, no secant, exponent 2 0.10 / 0.27 /
    0.004 / 0.63; never budget); the same colour on 100 % of common hits.
    """

    #: Share of reflective pixels with the same hit flag, march and refinement
    #: counts and end reason (the issue's kernel bound; measured 1.0).
    agreement: float = 0.999
    #: The issue's hit-pixel bound where both hit ...
    hit_pixel_px: float = 1e-3
    #: ... met on this share of common hits. Measured: 1.0 with linear depth but for
    #: table-room with 64 linear and 8 bisection steps (0.9975, max 0.0038 px: a
    #: bisection comparison tied in float32); 0.9938 with ndc depth (window depth
    #: near 1 has float32 steps of 6e-8, and the secant weight divides such differences).
    hit_pixel_share: float = 0.985
    #: Largest hit-pixel difference on any common hit. Measured: 0.0038 px with linear
    #: depth, 0.154 px with ndc depth (atrium, thickness 0.002: the secant step).
    hit_pixel_max_px: float = 0.25
    #: Largest view-space hit-position difference (scene units). Measured: 2.9e-4 with
    #: linear depth, 0.128 with ndc depth (the same atrium hit, far from the camera).
    hit_position: float = 0.2
    #: Share of common hits that fetch the same colour (measured 1.0).
    color_share: float = 0.99
    #: GLSL pass against the kernel (test_ssr_linear's GL_CASES at 320x180, Mesa llvmpipe
    #: against Dr.Jit 1.5.0 LLVM; the other bounds are RASTER_SSR's): hit flags, both step
    #: counts and end reasons equal on 100 % of reflective pixels in all 7 cases; common
    #: hits within RASTER_SSR.hit_pixel (0.5 px) on this share of each case's ... (measured:
    #: all but one of 78,000 common hits, one of 8,364 on cornell-mirror with Bevy's
    #: defaults, 0.99988, where the secant's acceptance
    #: test ties in float32 and the hit moves by most of a final bracket, 0.654 px;
    #: otherwise at most 0.0012 px) ...
    glsl_hit_pixel_share: float = 0.999
    #: ... and all within this (one final bracket is |segment| / N / 2**bisection_steps:
    #: 1.4 px for a 367 px ray, the 320x180 diagonal, with 16 and 4 steps).
    glsl_hit_pixel_max_px: float = 1.5
    #: Largest view-space hit-position difference (scene units). Measured: 0.019 at that
    #: cornell-mirror hit, at most 7.5e-4 elsewhere.
    glsl_hit_position: float = 0.05
    #: Reference on the floor-and-wall scene (Bevy's defaults, 64x36): hit point against
    #: the analytic wall hit, 99th percentile and maximum, pixels. Measured: 4.0e-4 and
    #: 4.1e-4 px over the 768 floor pixels that meet the wall (median 9e-5: on a plane
    #: the secant step after 4 bisections lands almost on the root).
    wall_hit_px_q99: float = 0.002
    wall_hit_px_max: float = 0.005


LINEAR = LinearTolerances()
# --- end linear ---


# --- hiz (FidelityFX SSSR, Uludag 2014) ---
@dataclass(frozen=True)
class HiZTolerances:
    """The ``hiz`` kernel (float32) against tests/ssr_reference_hiz.py (float64), and against ``screen``
    (test_ssr_hiz)."""

    # Share of reflective pixels with the same hit mask, the same depth-read
    # count and the same end reason. Measured at 96x54 on the eight CASES of
    # test_ssr_hiz and on its four RANDOM_CASES (1674 random rays): 100 % in
    # every case. The traversal has no bisection, and every step lands 0.005 px
    # (HIZ_CROSS_EPSILON) past a cell edge, far from float32's 1e-4 px at these
    # sizes, so float32 and float64 only part at a depth tie (ray = zmin), which
    # decides a hit only with thickness 0 (1.4 % of the random rays differ there).
    agreement: float = 0.999
    # Largest hit-pixel difference on a common hit. Measured: 7e-5 px (atrium
    # 96x54); a hit is a cell entry or a depth-plane crossing computed from the
    # same s, so float32 rounding of s (1e-7 of the segment) is all that differs.
    hit_pixel_px: float = 1e-3
    # Depth reads of ``screen`` (march + refinement) per read of ``hiz``, both
    # with the default budget max(W, H). Measured on atrium's default view:
    # 4.24x at 320x180 (101.1 vs 23.8), 6.6x at 640x360 (195.0 vs 29.7),
    # 13.3x at 1920x1080 (571.2 vs 43.1). The bound leaves 20 % margin.
    fewer_reads_than_screen: float = 3.5
    # Share of reflective pixels on which ``hiz`` and ``screen`` agree about
    # hitting at all. Measured: 0.991 on atrium 320x180 (screen's bisection and
    # hiz's exact crossing disagree at silhouettes and near the thickness bound).
    same_hits_as_screen: float = 0.98
    # The GLSL pass (raster/shaders/hiz_fragment.glsl after the pyramid pass)
    # against the Dr.Jit kernel: the bounds (hit mask on >= 99.5 % of
    # reflective pixels, hit pixel within 0.5 px, steps on >= 99 %). Measured
    # on Mesa 22.3.6 llvmpipe against Dr.Jit 1.5.0 (LLVM, AVX-512), 320x180,
    # the five GL_SCENES with the defaults and the four GL_VARIANTS: hit mask
    # and end reason 100 %, steps >= 99.996 % (one pixel on nave and on the
    # sphere with 4 levels), hit pixels within 8.6e-4 px (ndc), colours 100 %.
    # What differs is Dr.Jit's rsqrt (see RASTER_SSR): R moves by ~1e-7.
    glsl_hit_mask_share: float = 0.995
    glsl_hit_pixel_px: float = 0.5
    glsl_step_share: float = 0.99


HIZ = HiZTolerances()
# --- end hiz ---


# --- memory ---
@dataclass(frozen=True)
class MemoryTolerances:
    """How close :func:`ssrtruth.memory.estimate_peak` must be to a measured peak (tests/test_memory.py)."""

    # The size the test measures (one fresh `ssrtruth` process per command, --samples 4).
    measured_size: tuple = (320, 180)
    # Estimate over measured peak RSS, upper bound (the lower bound is 1: the estimate must cover
    # the peak). Measured on the 2-core machine of ssrtruth.memory.PROVENANCE, 320x180, --samples 4:
    # 1.25 for `render` (235 MiB peak) and for `run --fast` (260 MiB), i.e. the safety margin over a
    # fit within 1-4 % there. 2.0 leaves room for other machines' allocators and libraries.
    estimate_over_peak: float = 2.0


MEMORY = MemoryTolerances()
# --- end memory ---


# --- export (issue 15): ours -> convention (float32) -> ours ---------------------------------------------
@dataclass(frozen=True)
class ExportTolerances:
    """Round-trip bounds in units of float32's epsilon (every exported layer is a
    float64 conversion stored as float32). Each is twice the worst measured over
    every convention x depth kind x space on table-room 64x36 (2026-12-17)."""

    #: float32's machine epsilon.
    eps32: float = 2.0 ** -23
    #: positions: |dq| <= k (|q| + |eye|) eps; measured 0.40 (unreal, view space in cm).
    position: float = 1.0
    #: normals: |dn| <= k eps; measured 0.20.
    normal: float = 0.5
    #: linear depth: |dL| <= k eps (L + L^2 (f - n) / (n f)) for non-reversed device depth (its float32
    #: spacing near 1 bounds it), k eps L otherwise; measured 0.50.
    linear: float = 1.0
    #: window depth: |dd| <= k eps; measured 0.62.
    window: float = 1.5


EXPORT = ExportTolerances()


# --- import (issue 15): our trace -> an engine's result file -> ours, scored -----------------------------
@dataclass(frozen=True)
class ImportTolerances:
    """Bounds of the import round trip (tests/test_external.py) on cornell-mirror 96x64."""

    #: Per-pixel reflection error (linear radiance) of the imported result against the built-in method's:
    #: float32 rounding of the hit's coordinates (y -> H - y -> y in the y-up conventions) moves the edge
    #: fade by an ulp; measured at most 2.0e-7 (0 in the y-down ones) over the 7 conventions x uv/pixels
    #: (2026-12-17, /tmp script comparing errors-screen.exr with errors-mine.exr); 1e-5 leaves room.
    error: float = 1e-5
    #: Correct share of visible pixels an import without hit_depth may lose against the ray's own depth
    #: (the G-buffer's surface at the hit pixel stands in, and where the hit pixel's floor lands on another
    #: surface than the ray's point the depth test fails): measured 0.031 (0.9585 -> 0.9275) on cornell-mirror
    #: 96x64 (2026-12-17); 0.05 bounds it.
    depthless_correct: float = 0.05


IMPORT = ImportTolerances()


# --- user shader (issue 15 item 3): examples/ssr_linear.glsl through raster --shader vs its numpy port -----
@dataclass(frozen=True)
class UserShaderTolerances:
    """The example user shader (GLSL, float32, Mesa llvmpipe) against tests/ssr_reference_user_linear.py
    (float64), tests/test_raster_user_shader.py, on the Mitsuba G-buffers at 320x180.

    Measured 2026-12-17 on the 2-core machine (llvmpipe, LLVM 15) with a /tmp script running both on
    atrium, table-room, cornell-mirror, mirror-sphere and nave, each with the default SSRParams and with
    max_steps 64, thickness 0.5 (10 cases).
    """

    #: Share of reflective pixels with the same class (truth category x outcome). The issue asks >= 99.5 %;
    #: measured >= 0.99996 (1 pixel of 33,559 on mirror-sphere, 1 of 27,004 on atrium, the others all equal:
    #: where float32 and float64 fall on two sides of one of the march's comparisons).
    class_share: float = 0.995
    #: Share of reflective pixels with the same hit flag: measured >= 0.99997 (the same mirror-sphere pixel).
    hit_share: float = 0.999
    #: Largest hit-point difference on common hits, pixels (either axis): measured 4.9e-5 px (float32 of the
    #: projection and of UV -> pixels); 5e-4 leaves 10x.
    hit_pixel: float = 5e-4
    #: UV -> pixels of a hit at a pixel centre (gl_FragCoord.xy / resolution in the shader, then u W and
    #: (1 - v) H in float32), pixels, at 320x180: three float32 roundings of values below 1 scaled by at most
    #: 320 give <= 3 * 2^-24 * 320 = 5.7e-5 px; measured 7.6e-6 px (y = 90.50000763 for 90.5).
    uv_round_trip: float = 6e-5
    #: |P' - P| / |P| of view-space points sent through projection, inverse_projection, view_to_world and
    #: world_to_view in float32 (test_every_uniform_arrives_with_its_value, cornell-mirror 320x180): measured
    #: 1.5e-5 (the perspective divide of a window depth near 1); a transposed or wrong matrix is off by O(1).
    matrix_round_trip: float = 1e-4
    #: view_to_world of the same points against Camera.view_to_world, scene units: measured 1.1e-6.
    view_to_world: float = 1e-5


USER_SHADER = UserShaderTolerances()
# --- end user shader ---


# --- glossy truth (issue 14): the lobe integral of gt/glossy.py ------------------------------------------
@dataclass(frozen=True)
class GlossyTolerances:
    """Bounds of the glossy truth's tests (tests/test_gt_glossy*.py).

    Measured 2026-12-17 on the project's 2-core CPU machine (llvm_ad_rgb) with /tmp scripts running the
    tests' own scenes (tests/glossy_scene.py: the noise room over a rough-gold GGX floor).
    """

    #: The accuracy bar (the issue's): our L_r within this many combined standard errors of Mitsuba's
    #: ``path`` (max_depth 3) on at least ``accuracy_share`` of the floor pixels. Measured at 256 lobe
    #: samples against 256 repeats, 32x24 (304 floor pixels): 100 % within 4 in all four cases (point /
    #: envmap x alpha 0.1 / 0.3); z spread 0.52-0.95 (our standard error treats the stratified lattice
    #: as independent samples: an overestimate), summed z -2.0 .. 0.4 at 1024 samples.
    accuracy_z: float = 4.0
    accuracy_share: float = 0.99
    #: |summed difference| / its standard error over the floor (no bias): measured |z| <= 2.0 (above).
    accuracy_sum_z: float = 4.0
    #: The alpha -> 0 limit, point light (exact shading), 96x54, 16 lobe samples: the relative difference
    #: |glossy - mirror| / max(mirror, 1e-3) (max over RGB) had median 2.1e-3 / 9e-5 / 1e-5 at alpha
    #: 1e-2 / 1e-3 / 1e-4 (linear in alpha) and 99th percentile 9.1e-4 at 1e-4; the lobe's categories
    #: equalled the mirror ray's (share 1) on 83.6 % / 97.8 % / 99.89 % of the floor pixels (the rest:
    #: lobes grazing the room's edges, escaped <-> visible).
    limit_alpha: float = 1e-4
    limit_relative_p99: float = 2e-3
    limit_median_per_alpha: float = 0.5  # median relative difference <= this x alpha (measured 0.09-0.21)
    limit_share_pixels: float = 0.99
    #: The limit under the envmap (Monte Carlo shading at both ends): |glossy - mirror| <= 4 combined
    #: standard errors (+1e-3 relative) on this share of pixels; measured 100 % at alpha 1e-2 .. 1e-4.
    limit_noisy_share: float = 0.99
    #: Two seeds' difference over its combined standard error (test_gt_glossy, 96x54, 16 + 16 samples,
    #: 5574 values): spread measured 0.86 / 0.95 (envmap, alpha 0.3 / 0.1) and 0.64 (point, 0.3), below 1
    #: because the stratified lattice's error is overestimated; mean 0.01-0.02.
    seed_z_std: tuple = (0.4, 1.15)
    seed_z_mean_abs: float = 0.1
    #: The accuracy bar discriminates: the mirror ray's radiance times the lobe's albedo is within
    #: ``accuracy_z`` standard errors on 0.27-0.76 of the floor pixels (measured, the four cases).
    mirror_passes_below: float = 0.9
    #: Every lobe category holds at least this share of glossy-strips' rough pixels' samples (160x90,
    #: 16 samples; the smallest measured at 320x180: 0.005 backface, view low).
    strips_category_share: float = 0.003


GLOSSY = GlossyTolerances()


# ---------------------------------------------------------------- PATH (issue 16)
@dataclass(frozen=True)
class PathTolerances:
    """Camera paths and motion vectors (tests/test_path.py, tests/test_path_render.py).

    Measured 2026-12-17 on the project's 2-core CPU machine (llvm_ad_rgb).
    """

    #: Reprojection round trip (the issue's bar): a pixel of frame t into t-1 and back through t-1's
    #: bilinearly sampled window depth, on a plane. The positions are float32, the math float64;
    #: measured max 1.9e-5 px over 4479 pixels at 96x64 (tests/test_path.py's two poses).
    round_trip_pixels: float = 1e-3
    #: Motion vectors of a pure pan against the closed form (azimuth shifted by the pan angle, independent
    #: of depth): measured max 7.6e-7 px on the mirror plane, the ball and the sky at 96x64, 3 degrees a
    #: frame (motion 4.0 .. 5.8 px; float32 view positions from Mitsuba's rays, float64 math).
    analytic_motion_pixels: float = 1e-3
    #: The dolly of the distance-dependence test: with this fixed step budget the screen march's correct
    #: share of visible pixels rose 0.35, 0.45, 0.53, 0.63 over camera distances 5.4 .. 8.4 m
    #: (tests/scene_files.py's mirror floor and ball, 96x64); at 8 steps it was not monotone (0.05 .. 0.17
    #: with a dip at the end), at 4 steps all but zero.
    dolly_max_steps: int = 16
    #: One-sided finite-difference step (s) of the key speed test; tests/test_path.py's keys 0.3, 1.7, 0.5 s
    #: apart, speeds about 1 .. 9 m/s.
    key_speed_step: float = 1e-6
    #: Relative difference of the speeds just before and after a middle key (the curve's own curvature over
    #: one step): measured at most 3.2e-6 with the key times as knots; the earlier per-segment time mapping
    #: differed by 0.77 .. 3.9 (relative) there.
    key_speed_relative: float = 1e-4


PATH = PathTolerances()


# --- glossy SSR modes (issue 14, item 2): Dr.Jit kernels against tests/ssr_reference_glossy.py -----------
@dataclass(frozen=True)
class GlossySSRTolerances:
    """Bounds of tests/test_ssr_glossy.py (hand-made floor-and-wall G-buffers, 2026-12-17)."""

    #: Sampled microfacet normals, float32 kernel against the float64 reference: measured 1.3e-6.
    normal: float = 5e-6
    #: G1 weights: measured 4.2e-6 (grazing wi at alpha 0.3, where G1 is steep).
    weight: float = 1e-5
    #: Colour pyramid levels of values in [0, 1] (float32 means): measured 3.0e-8.
    pyramid: float = 1e-6
    #: Trilinear fetch of values in [0, 1] (float32 weights): measured 9.0e-7.
    fetch: float = 5e-6
    #: The same for the wall's colours (column, row, shape: up to W = 160), per unit of W: measured
    #: 3.8e-6 in all, 2.4e-8 per unit.
    fetch_scaled: float = 2e-7
    #: Cone levels (log2, float32 against float64): measured 2.7e-7.
    level: float = 1e-5
    #: Samples per sampler in the distribution comparison with Mitsuba.
    distribution_samples: int = 4096
    #: Kolmogorov-Smirnov p-value below which the two samplers' distributions differ; the samples are
    #: seeded, so the p-values are fixed (measured 0.62-0.90 over the three lobes and two coordinates).
    ks_pvalue: float = 1e-3
    #: Pixels whose stochastic hit, summed steps, and resolved colour and confidence (within ``colour``)
    #: agree with the reference's: the float32 normals differ from the reference's by ~1e-7, which moves a
    #: ray across a pixel edge now and then; measured 0.9992 (2 of 2496 pixels, screen and linear).
    hit_agreement: float = 0.995
    #: Resolved colour and confidence elsewhere: measured 3e-6 on colours up to W = 160.
    colour: float = 1e-4
    #: alpha = 1e-6 against the mirror march: measured 1.0 (stochastic and mip).
    limit_hit_agreement: float = 0.995


GLOSSY_SSR = GlossySSRTolerances()


# --- sweep (issue 17) -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepTolerances:
    """tests/test_sweep.py: the size of its views and how close engines must agree."""

    #: Views small enough that a sweep of 8 cases takes seconds (mirror-sphere still has every class there).
    size: tuple = (64, 48)
    #: Metrics of the same case from 1 worker, 2 spawn workers and Ray local: equal to the bit (every
    #: engine reads the same cached EXRs and runs the same kernels; measured identical on mirror-sphere 64x48,
    #: 2026-12-17), so the tests compare the rows with ==.
    engines_identical: float = 0.0


SWEEP = SweepTolerances()
# --- end sweep ---


# --- the report's glossy section (issue 14, item 3): tests/test_glossy_report.py --------------------------
@dataclass(frozen=True)
class GlossyReportTolerances:
    """glossy-strips at 96x54, 4 light samples (2026-12-17)."""

    #: Lobe samples of the module's glossy truth: enough that every bin's lobe shares are stable to a few
    #: points, few enough that the render takes about a second.
    lobe_samples: int = 16
    #: Lobe shares of a bin sum to 1 (each pixel's do, up to float32): measured at most 4e-8.
    share_sum: float = 1e-5
    #: |one seed's MSE - (bias^2 + variance)| / (bias^2 + variance): their expectations differ by
    #: variance / seeds and the seeds are few; measured 0.017 at 160x90 and 0.042 at 96x54.
    split_relative: float = 0.25


GLOSSY_REPORT = GlossyReportTolerances()


# --- GLOSSY_GLSL: the glossy SSR modes in GLSL (issue 14, item 2): tests/test_raster_glossy.py ------------
@dataclass(frozen=True)
class GlossyGLSLTolerances:
    """ssrtruth.raster.ssr.glossy_pass (Mesa 22.3.6 llvmpipe, LLVM 15) against the Dr.Jit driver
    (Dr.Jit 1.5.0, LLVM backend) on the same G-buffers: glossy-strips at 320x180 (every case of
    test_glsl_matches_drjit_on_glossy_strips, and K = 16), the hand-made rough floor, 2026-12-17."""

    #: Colour pyramid levels of values in [0, 1] (float32 means of means against numpy's float64 sums):
    #: measured 1.2e-7.
    pyramid: float = 1e-6
    #: Sampled microfacet normals (GLSL's float32 cos, sin and sqrt against Dr.Jit's), largest component
    #: difference over the sampled pixels (cut-off 0.3) of 4 (sample, K, seed) cases: at most, measured
    #: 6.9e-6 (hand-made floor) and 7.4e-5 (glossy-strips: alpha 0.02, a sample at the lobe's edge, where
    #: nh.z = sqrt(1 - p1^2 - p2^2) is ill-conditioned) ...
    normal_max: float = 2e-4
    #: ... and the 99.9th percentile per case: measured at most 4.3e-6 (floor) and 7.0e-6 (glossy-strips).
    normal_p999: float = 2e-5
    #: Their G1 weights: measured at most 6.5e-5 (floor) and 3.2e-4 (glossy-strips, grazing wi).
    weight: float = 1e-3
    #: Share of reflective pixels whose hit flag agrees: the issue's bar (measured 1.0 in every case).
    hit_mask_share: float = 0.995
    #: Largest distance (pixels) between the hit points of a common hit: the issue's bar (mip and blur,
    #: every common hit: measured at most 0.004 px).
    hit_pixel: float = 0.5
    #: stochastic: share of common hits within ``hit_pixel`` (the strongest lobe ray's hit; another ray
    #: overtakes it where two strengths nearly tie or a ray's hit flips): measured >= 0.99987
    #: (3 of 22603 pixels, dda, K = 4).
    hit_pixel_share: float = 0.999
    #: Colour difference relative to the Dr.Jit colour's largest channel (at least ``colour_floor``), and
    #: confidence difference, on common hits ...
    colour: float = 1e-3
    colour_floor: float = 1e-3
    confidence: float = 1e-3
    #: ... held on this share of them: a lobe ray whose hit flips changes the resolve; measured >= 0.99974
    #: for colour (linear, K = 4: 5 of 19382) and >= 0.9999 for confidence (every case, K = 16 included).
    colour_share: float = 0.999
    #: Share of reflective pixels with the same (summed) march and refinement steps, and the same end
    #: reason: measured >= 0.99914 (hiz, K = 16) and 1.0.
    step_share: float = 0.995


GLOSSY_GLSL = GlossyGLSLTolerances()
# --- end GLOSSY_GLSL ---


# --- layers (issue 13 items 4-5: per-pixel thickness, second depth layer) ---------------------------------
@dataclass(frozen=True)
class LayersTolerances:
    """tests/test_ssr_layers.py: the G-buffer's depth layers and what the second layer recovers."""

    # mirror-sphere at 96x54, its largest sphere: back_depth (Mitsuba's float32 exit hit) against the far end
    # of the analytic sphere's chord along the pixel ray (float64). Measured: largest relative difference
    # 4.8e-4 on the pixels below; up to 3.4e-3 at the silhouette, where the chord's end moves fast with the ray.
    sphere_back_depth_relative: float = 1e-3
    # ... on the pixels whose ray passes at least this fraction of the radius from the tangent (the half
    # chord): 0.2 keeps over 80 % of the sphere's pixels.
    sphere_inner_half_chord: float = 0.2
    # table-room default view at 96x54: reflective pixels whose truth category is occluded. Measured 58.
    occluded_pixels_at_least: int = 40
    # Share of those occluded pixels where SSR lands on the truth's hit (2 px, the category's depth
    # tolerance), screen / dda / hiz. Measured at 96x54: 3.4 / 5.2 / 3.4 % with one layer, 64 / 72 / 52 %
    # with layers=2 (at 320x180, /work/helpers/measure_layers.py: 1.8 / 11.4 / 2.3 % and 86 / 88 / 82 %).
    occluded_recovered_one_layer_at_most: float = 0.15
    occluded_recovered_two_layers_at_least: float = 0.4


LAYERS = LayersTolerances()
# --- end layers ---


# --- ACCUMULATE: temporal accumulation of the stochastic glossy trace (issue 16, item 4) ------------------
@dataclass(frozen=True)
class AccumulateTolerances:
    """Bounds of tests/test_accumulate.py (synthetic 96x64 floor G-buffers) and test_accumulate_render.py."""

    #: The first 1/alpha frames' accumulation against the float64 mean of the frames (float32 lerps of
    #: values about 0.6 +- 0.6): measured max 1.8e-7 over 5376 pixels x 3 channels, 10 frames.
    running_mean: float = 1e-6
    #: Pixel variance of the accumulated colour against its closed form (sigma^2 / t, then the EMA's): the
    #: sample variance of N = 3 x 5376 independent values has a relative standard error sqrt(2 / N) = 1.1 %;
    #: 6 of them, 6.7 %. Measured -1.1, -1.4, -0.6, -1.7, +0.6 % at frames 1, 5, 10, 20, 60 (seed 7).
    variance_relative: float = 0.067
    #: Mean of the accumulated colour after 60 frames against the estimates' mean 0.6 (per pixel the EMA's
    #: standard deviation 0.2 sqrt(alpha / (2 - alpha)) = 0.046, over 3 x 5376 values: standard error
    #: 3.6e-4): 5.5 standard errors; measured 6.6e-4 (seed 7).
    mean_absolute: float = 2e-3
    #: A constant history reprojected bilinearly under a 2-degree pan, relative: the float32 weights sum
    #: to 1 within an ulp or two; measured max 1.7e-7 (5815 pixels).
    constant_reprojection: float = 5e-7
    #: A ramp of slope <= 0.02 per px reprojected bilinearly under a 2-degree pan: bilinear interpolation is
    #: exact on affine functions, so only float32 rounding of the footprint weights and values remains;
    #: measured max 4.0e-7 over 5815 pixels (values 0.1 .. 2.4).
    ramp_reprojection: float = 5e-6
    #: Static camera, 1 lobe ray: the accumulated composite's temporal error over the per-frame trace's at
    #: frames 2-4. Frame 2 is 0.5 exactly (w = 1/2 of a resolve linear in the premultiplied signal); i.i.d.
    #: frames give sqrt(1/12) = 0.29 and sqrt(1/24) = 0.20 at frames 3 and 4; measured 0.50, 0.35, 0.25
    #: (tests/glossy_scene.py's rough-gold floor, alpha 0.2, 96x64).
    static_temporal_ratio: float = 0.6


ACCUMULATE = AccumulateTolerances()
# --- end ACCUMULATE ---


# --- billboards (issue 13 item 6: billboard reflections, BBR) ----------------------------------------------
@dataclass(frozen=True)
class BillboardTolerances:
    """tests/test_billboards.py and tests/test_billboards_mitsuba.py."""

    # Hand-made floor view (48x32, numpy): a nearest-texel lookup of a uniform texture returns the texel's
    # float32 value itself; composites differ from it by float32 rounding only.
    exact_lookup: float = 1e-6
    # ... floor pixels whose mirror ray crosses the 2 m quad at least 1 cm inside its edges. Counted: 84.
    hand_made_pixels_at_least: int = 60
    # mirror-sphere front at 320x180 (TEST_SIZE), the blue sphere's billboard alone at 128 texels:
    # reflective pixels whose truth hit is the blue sphere and whose category is occluded (hidden by the
    # red sphere). Measured: 298 pixels (74 at 160x90); SSR hits none of them. Per pixel, the max-channel
    # |composite - truth| over the truth's max channel: median 0.23 for SSR + BBR (the billboard shows
    # the side facing the probe, shaded for that direction, not the side the mirror sees), 1.94 for
    # SSR + CM and 0.64 for SSR + PCCM (they show what lies behind the sphere from the probe).
    occluded_pixels_at_least: int = 150
    occluded_bbr_median_relative_at_most: float = 0.35
    occluded_cm_median_relative_at_least: float = 1.0
    # Share of those pixels whose mirror ray hits the blue billboard (measured 100 % at 320x180 and at 160x90).
    occluded_billboard_hit_share_at_least: float = 0.95
    # Capture geometry: the sphere's coverage of its quad (one ray per texel centre, 128 x 128 texels)
    # against the disc's area pi r^2 over the quad's 4 half_u half_v. Measured: 0.6797 against 0.6787.
    sphere_coverage_relative: float = 0.01
    # The GLSL composite's BBR against resolve_variants on the same inputs: share of reflective pixels within
    # glsl_abs (float32 rounding, as RASTER_GBUFFER.composite_abs). Measured at 320x180 with 128^2 billboards:
    # 1.0 on table-room, mirror-sphere, cornell-mirror and nave, 0.99996 on atrium (1 pixel: a ray through a
    # texel's edge picks its neighbour in float32).
    glsl_abs: float = 1e-5
    glsl_agreement: float = 0.999


BILLBOARDS = BillboardTolerances()
# --- end billboards ---


# --- raster layers (issue 13 items 4-5, GLSL side: back-face depth pass, depth peel, the marches' options) --
@dataclass(frozen=True)
class RasterLayersTolerances:
    """tests/test_raster_layers.py. Measured at 160x90 on the 2-core machine (Mesa llvmpipe vs Dr.Jit LLVM),
    /work/helpers/h-raster-layers: every method x {backface, layers 2, both with ndc depth} on table-room and
    atrium, on Mitsuba's G-buffer with gt.layers and on the rasterizer's own read back."""

    #: GLSL vs Dr.Jit on the same G-buffer, the issue's bars. Measured: hit flags, step counts, end reasons
    #: and colours equal on 100 % of reflective pixels in every case; common hits at most 0.0087 px apart
    #: (table-room, view, both options with ndc depth).
    hit_mask_share: float = 0.995
    hit_pixel: float = 0.5
    step_share: float = 0.99
    end_reason_share: float = 0.99
    color_share: float = 0.999
    #: Raster layers vs gt.layers, on the pixels whose first layer is the same surface in both (same shape,
    #: both valid, linear depth within this relative difference: 87-98 % of the pixels).
    same_surface_relative: float = 1e-3
    #: A layer's depth "agrees" within this relative difference of Mitsuba's.
    depth_relative: float = 1e-2
    #: Share of those pixels with a back face in both or neither. Measured 0.99936 (table-room), 1.0
    #: (atrium), 0.99971 (nave), 1.0 (mirror-sphere); cornell-mirror 0.985, not tested: its boxes stand on
    #: the floor, and gt.layers' spawned ray skips the box's bottom face coplanar with it.
    back_presence: float = 0.995
    #: Share of back faces in both whose depths agree. Measured 0.99806 (table-room), 0.98365 (atrium:
    #: tessellated columns' silhouettes), 0.99494 (nave), 1.0 (mirror-sphere, cornell-mirror).
    back_depth: float = 0.97
    #: Share with a second layer in both or neither. Measured 0.99824, 0.99802, 0.99720 (table-room,
    #: atrium, nave; cornell-mirror 0.989, the coplanar floor again).
    second_presence: float = 0.995
    #: Share of second layers in both whose depths agree. Measured 0.99804, 0.98698, 0.99624.
    second_depth: float = 0.98
    #: Share of agreeing second layers whose normals are within this cosine ... measured 0.99969 (table-room),
    #: 1.0 (atrium), 0.99962 (nave) at cos 0.9999.
    normal_cos: float = 0.9999
    second_normal: float = 0.995
    #: Second-layer colour (max channel difference over Mitsuba's, floored at second_color_floor) within
    #: second_color_relative on this share of agreeing second layers, on scenes lit by point lights.
    #: Measured 0.9995 (mirror-sphere) and 0.9812 (cornell-mirror: shadow-map edges; its first layer: 0.9991).
    second_color_relative: float = 1e-2
    second_color_floor: float = 1e-3
    second_color_share: float = 0.97
    #: The peel never returns layer 1 itself: every layer lies more than this behind it (metres). Measured on
    #: mirror-sphere: smallest gap 0.0066 m (back faces near the spheres' silhouettes, 24/32 bits; 0.034 m at
    #: 16) and 0.30 m (second layer); with no peel margin, half the 16-bit pixels peeled themselves (gap < 1 mm).
    peel_gap: float = 1e-3


RASTER_LAYERS = RasterLayersTolerances()
# --- end raster layers ---


# --- SHADING: `--shading path` (issue 14, item 5): tests/test_gt_shading.py ---------------------------------
@dataclass(frozen=True)
class ShadingTolerances:
    """Bounds of the path shading's tests: the closed room lit by a sun through its window.

    Measured 2026-12-17 on the project's 2-core CPU machine (llvm_ad_rgb), 48x36, with /tmp scripts
    running the test's own scene and seeds.
    """

    #: Lit where direct light is zero: shading samples and path depth of that test, and the share of the
    #: direct-dark surface pixels (95.4 % of the surface pixels) that path shading lights: measured 0.991
    #: (and 0.996 of the mirror's hits) at 256 samples, depth 4; 0.85 at 64, 0.66 at 32 (the light comes
    #: from a small sunlit patch, which few diffuse samples find). Also the glossy test's bound (its
    #: direct shading lights under 0.1 of the lobes).
    lit_samples: int = 256
    lit_depth: int = 4
    lit_share: float = 0.95
    #: Against Mitsuba's `path` (same max_depth, 256 repeats along the pixel-centre rays), at 256 samples:
    #: 100 % of the 1295 surface pixels within 4 combined standard errors at depth 3 and 4; z spread
    #: 0.85 / 1.00, mean z -0.011 / 0.011 (at 64 samples: 99.8 % within 4, mean z -0.32: the heavy tail
    #: of a small sunlit patch seen by few samples).
    reference_samples: int = 256
    reference_z: float = 4.0
    reference_share: float = 0.99
    reference_mean_z: float = 0.15
    #: G-buffer colour at the mirror hit's pixel against the truth's reflection: within consistency_z
    #: combined standard errors plus the colour's smallest step to a neighbouring pixel, depth 3: measured
    #: on the 227 visible mirror pixels 100 % at 64 and 128 samples (99.1 / 98.7 % within 2; without the
    #: step term 100 / 99.6 % within 3).
    consistency_samples: int = 64
    consistency_z: float = 4.0
    consistency_share: float = 0.98


SHADING = ShadingTolerances()
# --- end SHADING ---
