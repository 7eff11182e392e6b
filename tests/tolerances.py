"""Every tolerance the tests use, in one place, each with how it was chosen.

Measured on the project's CPU machine (2 cores, llvm_ad_rgb, mitsuba 3.9.1,
drjit 1.5.0) unless stated otherwise.
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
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
    # float32 noise) may differ (measured 0.99982 front, 0.99976 low).
    analytic_hit_agreement: float = 0.999
    # Fresnel: stored float32 vs an independent float64 Schlick evaluation.
    fresnel_abs: float = 1e-5


TOL = Tolerances()
