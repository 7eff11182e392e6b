"""Every tolerance the tests use, in one place, each with how it was chosen.

Measured on the project's CPU machine (2 cores, llvm_ad_rgb, mitsuba 3.9.1,
drjit 1.5.0) unless stated otherwise.
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    # Reprojection of G-buffer positions to their own pixel centre. Positions are
    # float32 (pixel ray direction x distance); float32 rounding gives up to
    # ~2.4e-5 px at 320x180 and ~1e-4 px at 1920x1080 (measured); the issue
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
    # world coordinates (measured max 3e-6 relative on mirror-sphere).
    aov_position_rel: float = 1e-4
    # Normals: angle between ours (turned towards the eye) and aov's sh_normal.
    aov_normal_cos: float = 0.9999
    # Analytic ray-plane / ray-sphere hits vs Mitsuba's, in scene units
    # (metres) for a scene ~10 m across: float32 world coordinates ~10 have an
    # ulp of 1e-6; the sphere intersection and spawn offsets add a few 1e-5
    # (measured max 4e-5 m on mirror-sphere at 320x180).
    analytic_position_m: float = 5e-4
    # Share of reflective pixels whose hit/escaped classification must equal the
    # analytic one: only rays grazing a sphere's silhouette (|discriminant| at
    # float32 noise) may differ.
    analytic_hit_agreement: float = 0.999
    # Fresnel: stored float32 vs an independent float64 Schlick evaluation.
    fresnel_abs: float = 1e-5


TOL = Tolerances()
