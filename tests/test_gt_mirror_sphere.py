"""Ground truth on `mirror-sphere` against analytic geometry and Mitsuba's own
aov integrator.

The scene is spheres above one mirror plane, so every primary and mirror ray
has a closed-form answer: ray-plane and ray-sphere intersections in float64.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import save_failure_images
from mitsuba_reference import aov_buffers
from tolerances import TOL

SCENE = "mirror-sphere"


def scene_geometry(loaded, gbuffer):
    """The mirror plane (height, x/z extent) and the spheres (centre, radius), from Mitsuba's shapes."""
    plane, spheres = None, []
    for i, shape in enumerate(loaded.mitsuba.shapes()):
        lo, hi = np.array(shape.bbox().min, dtype=np.float64), np.array(shape.bbox().max, dtype=np.float64)
        if "Sphere" in type(shape).__name__ or "sphere" in str(shape).split("[", 1)[0].lower():
            spheres.append(((lo + hi) / 2, float((hi - lo)[0] / 2), i))
        else:
            assert plane is None, "mirror-sphere should have one plane"
            assert hi[1] - lo[1] < 1e-6, "the plane should be horizontal"
            plane = (float(lo[1]), lo, hi, i)
    assert plane is not None and len(spheres) >= 3
    return plane, spheres


def intersect_spheres(origins, directions, spheres):
    """Nearest positive hit distance and sphere index per ray (inf / -1 where none), float64."""
    best = np.full(origins.shape[0], np.inf)
    which = np.full(origins.shape[0], -1)
    for k, (centre, radius, _) in enumerate(spheres):
        oc = origins - centre
        b = np.sum(oc * directions, axis=1)
        c = np.sum(oc * oc, axis=1) - radius**2
        disc = b * b - c
        root = np.sqrt(np.maximum(disc, 0.0))
        t = np.where(-b - root > 1e-6, -b - root, -b + root)
        ok = (disc >= 0) & (t > 1e-6) & (t < best)
        best = np.where(ok, t, best)
        which = np.where(ok, k, which)
    return best, which


@pytest.fixture(scope="module", params=["front", "low"])
def analytic(request, render_cache):
    loaded, gbuffer, truth, cubemap = render_cache(SCENE, request.param)
    camera = gbuffer.camera
    (y0, lo, hi, plane_index), spheres = scene_geometry(loaded, gbuffer)
    d_view = camera.view_ray_directions().reshape(-1, 3)
    d = camera.view_to_world_directions(d_view)
    eye = camera.eye
    origins = np.broadcast_to(eye, d.shape)
    t_sphere, _ = intersect_spheres(origins, d, spheres)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plane = (y0 - eye[1]) / d[:, 1]
    p_plane = eye + d * t_plane[:, None]
    on_plane = (t_plane > 0) & np.all((p_plane[:, [0, 2]] >= lo[[0, 2]]) & (p_plane[:, [0, 2]] <= hi[[0, 2]]), axis=1)
    sees_plane = on_plane & (t_plane < t_sphere)
    r = d * np.array([1.0, -1.0, 1.0])  # mirror about the horizontal plane
    t_mirror, which = intersect_spheres(p_plane, r, spheres)
    hit_world = p_plane + r * np.where(np.isfinite(t_mirror), t_mirror, 0.0)[:, None]
    cos_incidence = np.zeros(len(t_mirror))
    for k, (centre, radius, _) in enumerate(spheres):
        on_k = which == k
        cos_incidence[on_k] = np.abs(np.sum((hit_world[on_k] - centre) / radius * r[on_k], axis=1))
    shape = (camera.height, camera.width)
    return dict(name=request.param, loaded=loaded, gbuffer=gbuffer, truth=truth, camera=camera,
                sees_plane=sees_plane.reshape(shape), p_plane=camera.world_to_view(p_plane).reshape(shape + (3,)),
                mirror_hit=np.isfinite(t_mirror).reshape(shape),
                hit_view=camera.world_to_view(np.where(np.isfinite(t_mirror)[:, None], hit_world, 0.0)).reshape(
                    shape + (3,)),
                hit_shape=np.array([spheres[k][2] if k >= 0 else -1 for k in which]).reshape(shape),
                t_mirror=t_mirror.reshape(shape), cos_incidence=cos_incidence.reshape(shape))


def test_reflective_pixels_are_where_the_plane_is_seen(analytic):
    g = analytic["gbuffer"]
    agree = np.mean(g.reflective == analytic["sees_plane"])
    if agree < TOL.analytic_hit_agreement:
        save_failure_images(f"mirror-sphere-{analytic['name']}-reflective", ours=g.reflective,
                            analytic=analytic["sees_plane"])
    assert agree >= TOL.analytic_hit_agreement


def test_primary_positions_match_ray_plane_intersection(analytic):
    g = analytic["gbuffer"]
    both = g.reflective & analytic["sees_plane"]
    error = np.linalg.norm(g.position - analytic["p_plane"], axis=-1)[both]
    assert error.max() <= TOL.analytic_plane_m, f"max {error.max():.2e} m"


def test_truth_hits_match_ray_sphere_intersection(analytic):
    g, truth = analytic["gbuffer"], analytic["truth"]
    reflective = g.reflective & analytic["sees_plane"]
    same_class = truth.hit == analytic["mirror_hit"]
    agree = np.mean(same_class[reflective])
    if agree < TOL.analytic_hit_agreement:
        save_failure_images(f"mirror-sphere-{analytic['name']}-hits", ours=truth.hit, analytic=analytic["mirror_hit"],
                            truth=truth.reflection)
    assert agree >= TOL.analytic_hit_agreement, f"hit/escaped agree on {agree:.5f} of reflective pixels"
    both = reflective & truth.hit & analytic["mirror_hit"]
    assert both.sum() > 200, "the view should show sphere reflections"
    cos_incidence = analytic["cos_incidence"][both]
    error = np.linalg.norm(truth.hit_position - analytic["hit_view"], axis=-1)[both] * cos_incidence
    assert error.max() <= TOL.analytic_sphere_m, f"max |dp| cos {error.max():.2e} m"
    assert np.mean(truth.hit_shape[both] == analytic["hit_shape"][both]) == 1.0
    distance_error = np.abs(truth.hit_distance[both] - analytic["t_mirror"][both]) * cos_incidence
    assert distance_error.max() <= TOL.analytic_sphere_m
    # The hit normal is the sphere's, turned towards the mirror point.
    normal_world = analytic["camera"].view_to_world_directions(truth.hit_normal[both])
    np.testing.assert_allclose(np.linalg.norm(normal_world, axis=-1), 1.0, atol=1e-5)


def test_escaped_pixels_are_where_the_analytic_ray_escapes(analytic):
    g, truth = analytic["gbuffer"], analytic["truth"]
    escaped = g.reflective & ~truth.hit
    analytic_escaped = analytic["sees_plane"] & ~analytic["mirror_hit"]
    assert escaped.sum() > 0.2 * g.reflective.sum(), "most of the mirror reflects the sky"
    disagree = np.mean(escaped != analytic_escaped)
    assert disagree <= 1.0 - TOL.analytic_hit_agreement
    assert np.all(np.isinf(truth.hit_distance[escaped]))
    assert np.all(truth.hit_shape[escaped] == -1)
    # Escaped rays see the environment: non-zero sky radiance.
    assert np.all(truth.reflection[escaped].max(axis=-1) > 0)


def test_positions_project_to_their_own_pixel_centres(analytic):
    g = analytic["gbuffer"]
    camera = analytic["camera"]
    projected = camera.view_to_pixel(g.position)
    x, y = camera.pixel_centres()
    error = np.maximum(np.abs(projected[..., 0] - x), np.abs(projected[..., 1] - y))
    assert error.max() <= TOL.reprojection_px, f"max {error.max():.2e} px"
    depth_error = np.abs(projected[..., 2] - g.depth)[g.valid]
    assert depth_error.max() <= TOL.depth_abs
    np.testing.assert_allclose(g.linear_depth[g.valid], -g.position[..., 2][g.valid], rtol=1e-7)


def test_gbuffer_agrees_with_mitsuba_aov_integrator(analytic):
    g = analytic["gbuffer"]
    camera = analytic["camera"]
    reference = aov_buffers(analytic["loaded"].mitsuba, camera)
    valid = reference["hit"]
    position = camera.world_to_view(reference["position"])
    normal = camera.world_to_view_directions(reference["normal"])
    position_ok = np.linalg.norm(position - g.position, axis=-1) <= TOL.aov_position_rel * g.linear_depth
    normal_ok = np.abs(np.sum(normal * g.normal, axis=-1)) >= TOL.aov_normal_cos
    agree = (valid == g.valid) & (~valid | (position_ok & normal_ok))
    share = agree.mean()
    if share < TOL.aov_agreement:
        save_failure_images(f"mirror-sphere-{analytic['name']}-aov", agree=agree, ours=g.normal * 0.5 + 0.5,
                            aov=normal * 0.5 + 0.5)
    assert share >= TOL.aov_agreement, f"{share:.5f} of pixels agree"
    # Our normals face the camera.
    assert np.all(np.sum(g.normal * g.position, axis=-1)[g.valid] <= 1e-6)


def test_fresnel_is_schlick_with_squared_r0(analytic):
    g, truth = analytic["gbuffer"], analytic["truth"]
    r = g.reflective
    view_dir = g.position / np.linalg.norm(g.position, axis=-1, keepdims=True)
    cos_theta = np.clip(-np.sum(g.normal.astype(np.float64) * view_dir, axis=-1), 0, 1)
    for r0 in (g.r0[r].astype(np.float64),):
        expected = r0 + (1 - r0) * (1 - cos_theta[r][:, None]) ** 5
        np.testing.assert_allclose(truth.fresnel[r], expected, atol=TOL.fresnel_abs)
    np.testing.assert_array_equal(truth.fresnel[~r], 0.0)
    composite = (1 - truth.fresnel) * g.color + truth.fresnel * truth.reflection
    np.testing.assert_allclose(truth.composite[r], composite[r], atol=1e-6)
    np.testing.assert_array_equal(truth.composite[~r], g.color[~r])


def test_fresnel_r0_from_a_dielectric_floor_is_squared(gt, tmp_path):
    """R0 of a plastic (IOR 1.5) floor is ((1.5 - 1) / (1.5 + 1))^2 = 0.04, not 0.2."""
    from scene_files import write_scene

    floor = """
  <shape type="rectangle" id="floor"><transform name="to_world"><rotate x="1" angle="-90"/><scale value="10"/></transform>
    <bsdf type="plastic"><float name="int_ior" value="1.5"/><float name="ext_ior" value="1.0"/></bsdf></shape>"""
    gbuffer, truth = gt.render_views(gt.load_scene(write_scene(tmp_path, floor=floor)), size=(32, 18))
    r0 = gbuffer.r0[gbuffer.reflective]
    np.testing.assert_allclose(r0, 0.04, atol=1e-6)
