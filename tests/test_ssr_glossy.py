"""Glossy SSR modes (issue 14, item 2): the Dr.Jit sampler and fetch against their numpy references
(tests/ssr_reference_glossy.py), the visible-normal distribution against Mitsuba's, the limits
(alpha -> 0 is the mirror march; a flat colour is kept by the pyramid), the resolve, and bad input.

Scenes are tests/test_ssr_reference.py's hand-made G-buffers (a floor facing a wall) with the floor made
rough. Bounds and how they were measured: GLOSSY_SSR in tests/tolerances.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ssr_reference_glossy import (pcg, reference_cone_level, reference_fetch, reference_pyramid, reference_resolve,
                                  reference_visible_normals, sample_vndf, smith_g1)
from test_ssr_reference import H, W, make_scene
from tolerances import GLOSSY_SSR
from ssrtruth.exceptions import InputError
from ssrtruth.ssr_params import SSRParams, hiz_level_limit
from ssrtruth.vocabulary import EndReason

# The kernels are Dr.Jit's (loaded with Mitsuba's variant).
pytestmark = pytest.mark.mitsuba


def rough_scene(alpha: float = 0.3, **options):
    gbuffer, shape = make_scene(**options)
    roughness = np.where(gbuffer.reflective, alpha, 0.0).astype(np.float32)
    return dataclasses.replace(gbuffer, roughness=roughness), shape


# ------------------------------------------------------------------ the pieces
def test_hash_is_the_same_in_numpy_python_and_drjit():
    import drjit as dr  # noqa: F401  (the kernels' arrays)

    from ssrtruth.backend import array_module
    from ssrtruth.kernels.glossy import pcg_hash, pcg_hash_int

    values = np.array([0, 1, 2, 12345, 2 ** 31, 2 ** 32 - 1], dtype=np.uint32)
    expected = [pcg(int(v)) for v in values]
    with np.errstate(over="ignore"):
        assert [int(v) for v in pcg_hash(values)] == expected
    assert [pcg_hash_int(int(v)) for v in values] == expected
    xp = array_module()
    assert [int(v) for v in np.asarray(pcg_hash(xp.UInt32(values)))] == expected


@pytest.mark.parametrize("alpha", [0.05, 0.3, 0.8])
def test_visible_normals_match_the_reference(alpha):
    from ssrtruth.kernels.glossy import visible_normals

    gbuffer, _ = rough_scene(alpha)
    pixels = np.flatnonzero(gbuffer.reflective)[::37]
    for sample, count in ((0, 4), (3, 4), (5, 13)):
        normal, weight = visible_normals(gbuffer, pixels.astype(np.uint32), sample=sample, count=count, seed=7)
        ref_normal, ref_weight = reference_visible_normals(gbuffer, pixels, sample=sample, count=count, seed=7)
        np.testing.assert_allclose(normal, ref_normal, rtol=0, atol=GLOSSY_SSR.normal)
        np.testing.assert_allclose(weight, ref_weight, rtol=0, atol=GLOSSY_SSR.weight)
        assert np.all(np.abs(np.linalg.norm(normal, axis=-1) - 1) <= GLOSSY_SSR.normal)


@pytest.mark.parametrize("alpha, theta", [(0.1, 0.3), (0.3, 1.0), (0.6, 1.3)])
def test_visible_normal_distribution_is_mitsubas(gt, alpha, theta):
    """Heitz 2018's mapping (ours) and Mitsuba's visible-normal sampler map the square differently, so
    the two are compared as distributions: 4096 seeded samples each, two-sample Kolmogorov-Smirnov on
    cos(theta_m) and the azimuth, and the mean G1(wi) weight (the lobe's albedo without Fresnel)."""
    import mitsuba as mi
    from scipy.stats import ks_2samp

    wo = np.array([np.sin(theta), 0.0, np.cos(theta)])
    rng = np.random.default_rng(20261217)
    count = GLOSSY_SSR.distribution_samples
    ours_u, theirs_u = rng.random((count, 2)), rng.random((count, 2))
    ours = np.array([sample_vndf(wo, alpha, u1, u2) for u1, u2 in ours_u])
    distribution = mi.MicrofacetDistribution(mi.MicrofacetType.GGX, alpha, True)
    m, _ = distribution.sample(mi.Vector3f(*map(float, wo)), mi.Point2f(theirs_u[:, 0], theirs_u[:, 1]))
    theirs = np.stack([np.asarray(m.x), np.asarray(m.y), np.asarray(m.z)], axis=-1).astype(np.float64)
    assert ks_2samp(ours[:, 2], theirs[:, 2]).pvalue > GLOSSY_SSR.ks_pvalue
    assert ks_2samp(np.arctan2(ours[:, 1], ours[:, 0]), np.arctan2(theirs[:, 1], theirs[:, 0])).pvalue > \
        GLOSSY_SSR.ks_pvalue

    def weights(normals):
        wi = 2 * (normals @ wo)[:, None] * normals - wo
        return np.array([smith_g1(w, alpha) if w[2] > 0 else 0.0 for w in wi])

    a, b = weights(ours), weights(theirs)
    spread = np.sqrt(a.var() / a.size + b.var() / b.size)
    assert abs(a.mean() - b.mean()) <= 4 * spread + 1e-12, (a.mean(), b.mean(), spread)


def test_colour_pyramid_and_fetch_match_the_reference():
    from ssrtruth.kernels.glossy import colour_pyramid, mip_fetch

    rng = np.random.default_rng(3)
    color = rng.random((37, 53, 3)).astype(np.float32)  # odd sizes: the clipped last rows and columns
    levels = hiz_level_limit(53, 37)
    pyramid = colour_pyramid(color, levels=levels)
    reference = reference_pyramid(color.astype(np.float64), levels)
    assert [p.shape[:2] for p in pyramid] == [r.shape[:2] for r in reference]
    for ours, theirs in zip(pyramid, reference):
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=GLOSSY_SSR.pyramid)
    x, y = rng.uniform(0, 53, 200), rng.uniform(0, 37, 200)
    level = rng.uniform(-1, levels + 1, 200)
    fetched = mip_fetch(pyramid, x, y, level)
    expected = np.array([reference_fetch(reference, a, b, c) for a, b, c in zip(x, y, level)])
    np.testing.assert_allclose(fetched, expected, rtol=0, atol=GLOSSY_SSR.fetch)
    # A flat colour stays flat at every level and place.
    flat = colour_pyramid(np.full((37, 53, 3), 0.25, np.float32), levels=levels)
    np.testing.assert_allclose(mip_fetch(flat, x, y, level), 0.25, rtol=0, atol=GLOSSY_SSR.fetch)


def test_cone_levels_match_the_reference():
    from ssrtruth import ssr
    from ssrtruth.glossy_ssr import cone_levels

    gbuffer, _ = rough_scene(0.3)
    trace = ssr.trace(gbuffer, method="screen")
    pixels = np.flatnonzero(trace.hit)[::11]
    levels = hiz_level_limit(W, H)
    ours = cone_levels(gbuffer, trace, pixels, levels=levels)
    rows, cols = np.divmod(pixels, W)
    hit = trace.hit_pixel.reshape(-1, 2)[pixels].astype(np.float64)
    expected = [reference_cone_level(0.3, float(np.hypot(hx - c - 0.5, hy - r - 0.5)), levels)
                for (hx, hy), r, c in zip(hit, rows, cols)]
    np.testing.assert_allclose(ours, expected, rtol=0, atol=GLOSSY_SSR.level)


# ------------------------------------------------------------------ the modes
@pytest.mark.parametrize("method", ["screen", "linear"])
def test_stochastic_resolve_matches_the_reference(method):
    from ssrtruth import ssr
    from ssrtruth.vocabulary import check_method

    gbuffer, _ = rough_scene(0.2)
    params = SSRParams(glossy="stochastic", glossy_rays=3, glossy_seed=11)
    ours = ssr.trace(gbuffer, method=method, params=params)
    # The reference: its own normals, the method's march (tested on its own elsewhere), its own resolve.
    kernel = check_method(method).load_kernel()
    resolved = params.resolved(gbuffer.camera)
    pixels = np.flatnonzero(gbuffer.reflective)
    rays, weights = [], []
    for sample in range(3):
        normal, weight = reference_visible_normals(gbuffer, pixels, sample=sample, count=3, seed=11)
        sampled = gbuffer.normal.copy()
        sampled.reshape(-1, 3)[pixels] = normal
        out = kernel(dataclasses.replace(gbuffer, normal=sampled), resolved, method=method)
        rays.append({"hit": out["hit"][pixels], "confidence": out["confidence"][pixels].astype(np.float64),
                     "color": out["color"].reshape(-1, 3)[pixels].astype(np.float64),
                     "steps": out["march_steps"][pixels] + out["refine_steps"][pixels]})
        weights.append(weight)
    colour, confidence, found = reference_resolve(rays, weights)
    agree = np.mean(ours.hit.ravel()[pixels] == found)
    assert agree >= GLOSSY_SSR.hit_agreement, agree
    close = (np.abs(ours.color.reshape(-1, 3)[pixels] - colour).max(axis=-1) <= GLOSSY_SSR.colour) & \
        (np.abs(ours.confidence.ravel()[pixels] - confidence) <= GLOSSY_SSR.colour)
    assert np.mean(close) >= GLOSSY_SSR.hit_agreement, np.mean(close)
    # Steps are every ray's together.
    summed = sum(ray["steps"] for ray in rays)
    assert np.mean(ours.steps.ravel()[pixels] == summed) >= GLOSSY_SSR.hit_agreement


def test_alpha_to_zero_is_the_mirror_march():
    from ssrtruth import ssr

    gbuffer, _ = rough_scene(1e-6)
    mirror = ssr.trace(dataclasses.replace(gbuffer, roughness=np.zeros_like(gbuffer.roughness)), method="screen")
    for mode in ("stochastic", "mip"):
        glossy = ssr.trace(gbuffer, method="screen", params=SSRParams(glossy=mode, glossy_rays=4))
        reflective = gbuffer.reflective
        agree = np.mean(glossy.hit[reflective] == mirror.hit[reflective])
        assert agree >= GLOSSY_SSR.limit_hit_agreement, (mode, agree)
        both = reflective & glossy.hit & mirror.hit
        if mode == "stochastic":
            # Every lobe ray is the mirror ray: the same pixel's colour, the same fade.
            same = np.all(np.floor(glossy.hit_pixel[both]) == np.floor(mirror.hit_pixel[both]), axis=-1)
            assert np.mean(same) >= GLOSSY_SSR.limit_hit_agreement
            # sum(w f c) / sum(w f) of K equal colours: the colour itself (measured: exactly, 0 difference).
            np.testing.assert_allclose(glossy.color[both][same], mirror.color[both][same], rtol=0, atol=1e-6)
        else:
            # A cone of no width: level 0, the bilinear fetch of the G-buffer's colour at the mirror hit.
            level0 = [gbuffer.color.astype(np.float64)]
            expected = np.array([reference_fetch(level0, x, y, 0.0) for x, y in mirror.hit_pixel[both]])
            np.testing.assert_allclose(glossy.color[both], expected, rtol=0, atol=GLOSSY_SSR.fetch_scaled * W)


def test_mip_blurs_more_on_rougher_floors():
    from ssrtruth import ssr

    # The wall's colour is (column, row, shape): a sharp image whose mean is kept, whose detail a blur loses.
    levels = []
    for alpha in (0.05, 0.3, 0.8):
        gbuffer, _ = rough_scene(alpha)
        mirror = ssr.trace(dataclasses.replace(gbuffer, roughness=np.zeros_like(gbuffer.roughness)),
                           method="screen")
        glossy = ssr.trace(gbuffer, method="screen", params=SSRParams(glossy="mip"))
        hit = gbuffer.reflective & glossy.hit
        levels.append(float(np.abs(glossy.color[hit] - mirror.color[hit]).mean()))
    assert levels[0] < levels[1] < levels[2], levels


def test_seed_and_cutoff():
    from ssrtruth import ssr

    gbuffer, _ = rough_scene(0.3)
    a = ssr.trace(gbuffer, method="screen", params=SSRParams(glossy="stochastic", glossy_seed=1))
    b = ssr.trace(gbuffer, method="screen", params=SSRParams(glossy="stochastic", glossy_seed=1))
    c = ssr.trace(gbuffer, method="screen", params=SSRParams(glossy="stochastic", glossy_seed=2))
    np.testing.assert_array_equal(a.color, b.color)
    assert not np.array_equal(a.color, c.color)
    for mode in ("stochastic", "mip", "blur"):
        cut = ssr.trace(gbuffer, method="screen", params=SSRParams(glossy=mode, roughness_cutoff=0.25))
        reflective = gbuffer.reflective
        assert not cut.hit[reflective].any()
        assert np.all(cut.end_reason[reflective] == EndReason.NOT_TRACED)
        assert np.all(cut.steps[reflective] == 0)
        kept = ssr.trace(gbuffer, method="screen", params=SSRParams(glossy=mode, roughness_cutoff=0.3))
        assert kept.hit[reflective].any()  # the cut-off is "above", not "at"


def test_bad_parameters_name_themselves():
    for field, value in (("glossy", "cone"), ("glossy_rays", 0), ("glossy_rays", 65), ("roughness_cutoff", 1.5),
                         ("roughness_cutoff", -0.1), ("glossy_seed", -1)):
        with pytest.raises(InputError, match=field):
            SSRParams(**{field: value})
