"""Cubemap and parallax-corrected fallbacks, blend modes, blur, composites."""

from __future__ import annotations

import numpy as np
import pytest

from ssr_reference import reference_pccm_direction
from ssrtruth import fallback
from ssrtruth.exceptions import InputError
from ssrtruth.ssr import trace
from ssrtruth.vocabulary import VARIANTS
from tolerances import FALLBACK


def test_pccm_directions_match_the_reference():
    rng = np.random.default_rng(7)
    lo, hi = np.array([-3.0, 0.0, -5.0]), np.array([4.0, 3.0, 6.0])
    positions = rng.uniform(lo - 1.0, hi + 1.0, size=(2000, 3))  # some outside the box
    directions = rng.normal(size=(2000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    probe = np.array([0.5, 1.5, 0.0])
    ours = fallback.pccm_directions(positions, directions, probe, lo, hi)
    reference = reference_pccm_direction(positions, directions, probe, lo, hi)
    reference = reference / np.linalg.norm(reference, axis=-1, keepdims=True)
    np.testing.assert_allclose(ours, reference, atol=1e-9)


def test_pccm_corrects_points_on_the_boxs_own_floor():
    # The mirror floor is the proxy's bottom face; float32 puts its points a
    # hair below it. They must still be parallax-corrected, not fall back to CM.
    lo, hi = np.array([-5.0, 0.0, -5.0]), np.array([5.0, 4.0, 5.0])
    floor = np.array([[1.0, -1e-7, 2.0], [-3.0, 0.0, 0.5]])
    up = np.array([[0.0, 1.0, 0.0], [0.6, 0.8, 0.0]])
    probe = np.array([0.0, 2.0, 0.0])
    ours = fallback.pccm_directions(floor, up, probe, lo, hi)
    exit_points = np.array([[1.0, 4.0, 2.0], [-3.0 + 0.75 * 4.0, 4.0, 0.5]])
    expected = (exit_points - probe) / np.linalg.norm(exit_points - probe, axis=1, keepdims=True)
    np.testing.assert_allclose(ours, expected, atol=1e-6)
    np.testing.assert_allclose(reference_pccm_direction(floor, up, probe, lo, hi), expected, atol=1e-6)


def test_pccm_at_the_probe_is_the_plain_cubemap_direction():
    d = np.array([[0.3, 0.4, -0.866]])
    d /= np.linalg.norm(d)
    probe = np.array([1.0, 1.0, 1.0])
    np.testing.assert_allclose(fallback.pccm_directions(probe[None], d, probe, [-5, -5, -5], [5, 5, 5]), d,
                               atol=1e-12)


@pytest.fixture(scope="module")
def mirror_sphere(render_cache):
    _, gbuffer, truth, cubemap = render_cache("mirror-sphere", "front")
    return gbuffer, truth, cubemap


def test_cubemap_gives_back_the_sky_where_mirror_rays_escape(mirror_sphere):
    # The sky is infinitely far away: seen from the probe or from the mirror it is
    # the same, so CM must reproduce the truth on escaped pixels except where a
    # sphere hides that direction from the probe (FALLBACK: how it was measured).
    gbuffer, truth, cubemap = mirror_sphere
    escaped = gbuffer.reflective & ~truth.hit
    _, directions = fallback.reflection_world(gbuffer)
    cm = fallback.cubemap_lookup(cubemap, directions[escaped])
    relative = np.abs(cm - truth.reflection[escaped]).max(axis=-1) / truth.reflection[escaped].max(axis=-1)
    assert np.median(relative) < FALLBACK.sky_median_rel
    assert np.mean(relative < FALLBACK.sky_close_rel) > FALLBACK.sky_close_share


def test_variants_share_the_truths_fresnel_and_keep_non_reflective_pixels(mirror_sphere):
    gbuffer, truth, cubemap = mirror_sphere
    result = trace(gbuffer, method="screen")
    resolved = fallback.resolve_variants(gbuffer, result, cubemap)
    assert set(resolved.reflection) == set(VARIANTS)
    np.testing.assert_allclose(resolved.fresnel, truth.fresnel, atol=1e-6)
    for composite in resolved.composite.values():
        np.testing.assert_array_equal(composite[~gbuffer.reflective], gbuffer.color[~gbuffer.reflective])
    ssr_only = resolved.reflection["ssr"]
    assert np.all(ssr_only[gbuffer.reflective & ~result.hit] == 0)
    np.testing.assert_array_equal(ssr_only[result.hit], result.color[result.hit])


def test_blend_modes():
    ssr = np.full((1, 3, 3), 2.0)
    fb = np.full((1, 3, 3), 1.0)
    hit = np.array([[True, True, False]])
    confidence = np.array([[1.0, 0.25, 0.9]])
    np.testing.assert_allclose(fallback.blend(ssr, hit, confidence, fb, "add")[0, :, 0], [3.0, 3.0, 1.0])
    np.testing.assert_allclose(fallback.blend(ssr, hit, confidence, fb, "binary")[0, :, 0], [2.0, 2.0, 1.0])
    np.testing.assert_allclose(fallback.blend(ssr, hit, confidence, fb, "fade")[0, :, 0], [2.0, 1.25, 1.0])
    with pytest.raises(InputError, match="^blend 'mix': unknown blend mode"):
        fallback.blend(ssr, hit, confidence, fb, "mix")


def test_blur_averages_vertically_and_grows_with_distance(mirror_sphere):
    import dataclasses

    gbuffer, _, _ = mirror_sphere
    h, w = gbuffer.height, gbuffer.width
    ramp = np.repeat(np.arange(h, dtype=np.float32)[:, None, None], w, axis=1).repeat(3, axis=2)
    g = dataclasses.replace(gbuffer, color=ramp)
    result = trace(g, method="screen")
    blurred = fallback.blur_along_screen_y(g, result, pixels_per_metre=4.0)
    rows = np.floor(result.hit_pixel[result.hit][:, 1])
    # A linear ramp averaged over a window centred on the hit row keeps its value
    # wherever the window is not clipped by the image border.
    length = np.linalg.norm(result.hit_position[result.hit] - g.position[result.hit], axis=-1)
    half = np.maximum(2.0 * length, 0.5)
    inside = (rows - half > 1) & (rows + half < h - 2)
    assert inside.sum() > 50
    assert np.all(np.abs(blurred[result.hit][inside, 0] - rows[inside]) <= 1.0)
    np.testing.assert_array_equal(fallback.blur_along_screen_y(g, result, pixels_per_metre=0.0), result.color)
