"""The glossy truth's accuracy bar (issue 14): against Mitsuba's own ``path`` integrator.

A rough-gold GGX floor (alpha 0.1 and 0.3) under a point light and under an
envmap sky, every other surface diffuse (tests/glossy_scene.py). Our lobe
integral ``L_r = ∫ f_spec L cos dω`` (``LobeIntegral.radiance``), with ``L``
the one shading function (direct light at a diffuse surface, or the sky where
a lobe ray escapes), covers the light paths eye -> floor -> surface -> light
and eye -> floor -> sky. Mitsuba's ``path`` with ``max_depth`` 3 traces
exactly those plus eye -> floor -> light (next-event estimation at the floor):
under the point light that term is Mitsuba's ``path`` with ``max_depth`` 2
(deterministic there: one delta light, nothing for BSDF rays to hit), which is
subtracted; under the sky, ``max_depth`` 2 is the floor seeing the sky, which
our escaped lobe samples already are, so nothing is subtracted. Both are
evaluated along the rays through the pixel centres.
"""

from __future__ import annotations

import numpy as np
import pytest

from glossy_scene import write_glossy_scene
from mitsuba_reference import integrator_estimates
from tolerances import GLOSSY

pytestmark = pytest.mark.mitsuba

#: Lobe samples of ours and repeats of Mitsuba's one-sample path estimate (the measured setting).
SAMPLES = 256
REPEATS = 256
SIZE = (32, 24)


@pytest.mark.parametrize("lighting", ["point", "envmap"])
@pytest.mark.parametrize("alpha", [0.1, 0.3])
def test_glossy_truth_agrees_with_mitsubas_path_integrator(gt, tmp_path, lighting, alpha):
    from ssrtruth.gt.glossy import lobe_integral

    scene = gt.load_scene(write_glossy_scene(tmp_path, alpha, lighting), environment_lighting=True)
    shading = gt.ShadingOptions(samples=SAMPLES)
    gbuffer, truth = gt.render_views(scene, size=SIZE, shading=shading, glossy=False)
    materials = gt.shape_materials(scene.mitsuba.shapes(), scene.shape_names, [])
    lobe = lobe_integral(scene, gbuffer.camera, materials, gbuffer, glossy_samples=SAMPLES, shading=shading)
    floor = lobe.mask.ravel()
    assert floor.sum() > 250, "the floor should fill most of the view"
    np.testing.assert_allclose(gbuffer.roughness[lobe.mask], alpha, rtol=1e-6)

    camera = gbuffer.camera
    directions = camera.view_to_world_directions(camera.view_ray_directions().reshape(-1, 3))[floor]
    origins = np.broadcast_to(camera.eye, directions.shape)
    reference, reference_se = integrator_estimates(scene.mitsuba, origins, directions,
                                                   {"type": "path", "max_depth": 3}, repeats=REPEATS, seed=7)
    if lighting == "point":
        direct, direct_se = integrator_estimates(scene.mitsuba, origins, directions,
                                                 {"type": "path", "max_depth": 2}, repeats=REPEATS, seed=8)
        np.testing.assert_array_equal(direct_se, 0.0)  # deterministic: the subtraction adds no noise
        reference, reference_se = reference - direct, np.sqrt(reference_se**2 + direct_se**2)

    ours = lobe.radiance.reshape(-1, 3)[floor].astype(np.float64)
    ours_se = lobe.radiance_stderr.reshape(-1, 3)[floor].astype(np.float64)
    spread = np.sqrt(ours_se**2 + reference_se**2)
    assert np.mean(spread > 0) > 0.9, "the floor's estimates should be noisy"
    # Where neither is noisy (a lobe that only sees unlit surfaces or black), both must be 0.
    np.testing.assert_allclose(ours[spread == 0], reference[spread == 0], atol=1e-7)
    z = (ours - reference) / np.where(spread > 0, spread, np.inf)
    within = np.all(np.abs(z) <= GLOSSY.accuracy_z, axis=-1)
    assert within.mean() >= GLOSSY.accuracy_share, \
        f"{within.mean():.4f} of floor pixels within {GLOSSY.accuracy_z} standard errors (worst {np.abs(z).max():.1f})"
    summed = (ours - reference).sum() / np.sqrt(np.square(spread).sum())
    assert abs(summed) <= GLOSSY.accuracy_sum_z, f"summed difference {summed:.2f} standard errors from 0"
    # The bar discriminates: the mirror ray's radiance times the lobe's albedo (no lobe spread) fails it.
    mirror = (truth.reflection * lobe.albedo).reshape(-1, 3)[floor].astype(np.float64)
    mirror_within = np.all(np.abs(mirror - reference) <= GLOSSY.accuracy_z * spread, axis=-1)
    assert mirror_within.mean() < GLOSSY.mirror_passes_below
