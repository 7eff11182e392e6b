"""Monte Carlo noise of the truth: per-pixel standard errors, MIS, agreement
with Mitsuba's own ``direct`` integrator, and the ``samples`` option.

The shading (``gt/render.py``, ``_Shader.radiance``) is Monte Carlo for area
lights and lighting environments: N samples per shaded point, each one
direction from every such emitter and one from the BSDF's diffuse lobe,
combined with the power heuristic as Mitsuba's ``direct`` integrator combines
``emitter_samples`` and ``bsdf_samples``. The scenes (``material_scene.py``,
``write_noise_scene``) are diffuse over a mirror floor, lit by one non-delta
emitter, so Mitsuba's ``direct`` integrator computes exactly our shading
(it includes specular lobes, which these scenes' shaded surfaces lack).

The statistical test: for every pixel and channel, ``z = (ours - mitsuba) /
sqrt(se_ours^2 + se_mitsuba^2)``, both standard errors from each estimator's
own samples. Unbiased estimators with honest standard errors give z of mean 0
and spread 1 (Student-t with 63 degrees of freedom per side: spread 1.016).
The bounds below are the measured values (2 shared cores, mitsuba 3.9.1,
drjit 1.5.0, N = 64, 96x54 pixels) with margins of several sampling standard
deviations, noted per constant.

Provenance: the estimator follows Mitsuba 3's ``src/integrators/direct.cpp``
(mitsuba-renderer/mitsuba3): emitter samples weighted by ``mis_weight(ds.pdf,
bsdf.pdf)``, BSDF samples that hit an emitter by ``mis_weight(bs.pdf,
pdf_emitter_direction)``, ``mis_weight`` the power heuristic ``a^2 / (a^2 +
b^2)``. Ours draws every non-delta emitter per sample (not one chosen at
random), so its emitter density is the emitter's own ``pdf_direction``; with
one emitter, as here, the two estimators are the same. The issue's "2.4x wider
z-scores" is reproduced by ``mis=False`` (the estimator before MIS): its
standard error is 2.43x Mitsuba's on the constant sky at equal samples.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from material_scene import write_noise_scene
from mitsuba_reference import integrator_estimates
from tolerances import NOISE

pytestmark = pytest.mark.mitsuba

#: Samples of ours and repeats of Mitsuba's 1 + 1 sample ``direct`` estimate: equal sample counts.
SAMPLES = 64
#: Mitsuba's reference: one emitter and one BSDF sample per repeat, MIS-weighted (direct.cpp).
DIRECT = {"type": "direct", "emitter_samples": 1, "bsdf_samples": 1}
LIGHTINGS = ("area", "constant", "envmap")



@pytest.fixture(scope="module")
def noise_folder(tmp_path_factory):
    return tmp_path_factory.mktemp("noise")


@pytest.fixture(scope="module", params=LIGHTINGS)
def lit(request, gt, noise_folder):
    """Our G-buffer and truth (MIS and emitter-only) and Mitsuba's ``direct`` along the same rays."""
    scene = gt.load_scene(write_noise_scene(noise_folder, request.param))
    gbuffer, truth = gt.render_views(scene, shading=gt.ShadingOptions(samples=SAMPLES))
    # Another seed, so that the two estimates are independent.
    _, truth_emitter_only = gt.render_views(scene, shading=gt.ShadingOptions(samples=SAMPLES, mis=False, seed=1))
    camera = gbuffer.camera
    shape = (camera.height, camera.width, 3)

    # Primary rays through the pixel centres, as render_views traces them.
    directions = camera.view_to_world_directions(camera.view_ray_directions().reshape(-1, 3))
    origins = np.broadcast_to(camera.eye, directions.shape)
    color_mean, color_se = integrator_estimates(scene.mitsuba, origins, directions, DIRECT, repeats=SAMPLES)

    # Mirror rays r = d - 2 (n.d) n from the reflective points that hit something, nudged off the floor.
    mirrored = gbuffer.reflective & truth.hit
    point = camera.view_to_world(gbuffer.position[mirrored].astype(np.float64))
    normal = camera.view_to_world_directions(gbuffer.normal[mirrored].astype(np.float64))
    d = point - camera.eye
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    r = d - 2.0 * np.sum(normal * d, axis=-1, keepdims=True) * normal
    origin = point + 1e-4 * normal
    truth_mean, truth_se = integrator_estimates(scene.mitsuba, origin, r, DIRECT, repeats=SAMPLES)
    # Keep the rays whose hit is the truth's (the nudged origin may graze a silhouette differently).
    same = _same_hits(scene.mitsuba, origin, r, camera.view_to_world(truth.hit_position[mirrored]))
    return {"name": request.param, "gbuffer": gbuffer, "truth": truth, "emitter_only": truth_emitter_only,
            "color_mean": color_mean.reshape(shape), "color_se": color_se.reshape(shape), "mirrored": mirrored,
            "truth_mean": truth_mean, "truth_se": truth_se, "same": same}


def _same_hits(scene, origins, directions, expected, rel: float = 1e-3):
    import mitsuba as mi

    o, d = origins.astype(np.float32), directions.astype(np.float32)
    si = scene.ray_intersect(mi.Ray3f(mi.Point3f(o[:, 0], o[:, 1], o[:, 2]), mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])))
    hit = np.stack([np.asarray(si.p.x), np.asarray(si.p.y), np.asarray(si.p.z)], axis=-1)
    distance = np.linalg.norm(expected - origins, axis=-1)
    return np.asarray(si.is_valid()) & (np.linalg.norm(hit - expected, axis=-1) <= rel * distance)


def _z(ours, ours_se, reference, reference_se):
    """z-scores of ours - reference where either has a standard error; both must agree exactly elsewhere."""
    spread = np.sqrt(np.square(ours_se.astype(np.float64)) + np.square(reference_se))
    noisy = spread > 0
    np.testing.assert_allclose(ours[~noisy], reference[~noisy], rtol=1e-4, atol=1e-6)
    return (ours[noisy] - reference[noisy]) / spread[noisy]


def _check_z(z, what):
    assert z.size > 1000, f"{what}: only {z.size} noisy values"
    assert abs(z.mean()) <= NOISE.z_mean_abs, f"{what}: mean z {z.mean():.3f}"
    assert NOISE.z_std[0] <= z.std() <= NOISE.z_std[1], f"{what}: z spread {z.std():.3f}"


def _check_sum(ours, ours_se, reference, reference_se, what):
    """The summed difference over every pixel against its standard error: the test of equal means.

    Per-pixel z can have a mean off 0 without any bias, where an estimate's
    standard error grows with its value (skewed samples: emitter-only on a
    constant sky, mean z 0.07-0.14 over four seeds while the summed
    difference stayed within 1.7 of its standard error). Channels are summed
    per pixel first, with the channels' standard errors added (an upper bound:
    they share samples), so the statistic is conservative.
    """
    difference = np.sum(ours.astype(np.float64) - reference, axis=-1)
    spread = np.sum(ours_se, axis=-1, dtype=np.float64) + np.sum(reference_se, axis=-1)
    z = difference.sum() / np.sqrt(np.square(spread).sum())
    assert abs(z) <= NOISE.sum_z_abs, f"{what}: summed difference {z:.2f} standard errors from 0"


def test_gbuffer_colour_agrees_with_mitsuba_direct(lit):
    g = lit["gbuffer"]
    shaded = g.valid & ~g.reflective  # reflective pixels' colour is their base part; direct adds the mirror lobe
    z = _z(g.color[shaded], g.color_stderr[shaded], lit["color_mean"][shaded], lit["color_se"][shaded])
    _check_z(z, f"{lit['name']} colour")
    _check_sum(g.color[shaded], g.color_stderr[shaded], lit["color_mean"][shaded], lit["color_se"][shaded],
               f"{lit['name']} colour")


def test_truth_agrees_with_mitsuba_direct_along_the_mirror_rays(lit):
    truth, same = lit["truth"], lit["same"]
    assert same.mean() > 0.95
    reflection = truth.reflection[lit["mirrored"]][same]
    stderr = truth.reflection_stderr[lit["mirrored"]][same]
    z = _z(reflection, stderr, lit["truth_mean"][same], lit["truth_se"][same])
    _check_z(z, f"{lit['name']} truth")
    _check_sum(reflection, stderr, lit["truth_mean"][same], lit["truth_se"][same], f"{lit['name']} truth")


def test_standard_error_equals_mitsubas_at_equal_samples(lit):
    """Our MIS is Mitsuba's: the same variance at equal samples (the issue's 2.4x without MIS)."""
    g = lit["gbuffer"]
    shaded = g.valid & ~g.reflective
    ratio = g.color_stderr[shaded].mean() / lit["color_se"][shaded].mean()
    assert NOISE.se_ratio[0] <= ratio <= NOISE.se_ratio[1], f"colour: ours / Mitsuba's standard error {ratio:.3f}"
    same = lit["same"]
    ratio = lit["truth"].reflection_stderr[lit["mirrored"]][same].mean() / lit["truth_se"][same].mean()
    assert NOISE.se_ratio[0] <= ratio <= NOISE.se_ratio[1], f"truth: ours / Mitsuba's standard error {ratio:.3f}"


def test_mis_lowers_the_standard_error_at_equal_samples(lit):
    mirrored = lit["mirrored"]
    mis = lit["truth"].reflection_stderr[mirrored].mean()
    emitter_only = lit["emitter_only"].reflection_stderr[mirrored].mean()
    assert mis / emitter_only <= NOISE.mis_gain_max[lit["name"]], f"MIS / emitter-only {mis / emitter_only:.3f}"


def test_emitter_only_estimate_has_the_same_mean(lit):
    """Both estimators are unbiased: MIS changes the noise, not the expected value."""
    mirrored = lit["mirrored"]
    a, b = lit["truth"], lit["emitter_only"]
    _check_sum(a.reflection[mirrored], a.reflection_stderr[mirrored], b.reflection[mirrored].astype(np.float64),
               b.reflection_stderr[mirrored].astype(np.float64), f"{lit['name']} MIS vs emitter-only")


@pytest.mark.parametrize("lighting", ["area", "envmap"])
def test_standard_error_predicts_the_spread_between_seeds(gt, noise_folder, lighting):
    """Two seeds' estimates differ by what their standard errors say (16 samples, the G-buffer and truth)."""
    scene = gt.load_scene(write_noise_scene(noise_folder, lighting))
    (ga, ta), (gb, tb) = (gt.render_views(scene, shading=gt.ShadingOptions(samples=16, seed=seed))
                          for seed in (3, 4))
    assert not np.array_equal(ga.color, gb.color)
    z = np.concatenate([_z(ga.color[ga.valid], ga.color_stderr[ga.valid], gb.color[ga.valid].astype(np.float64),
                           gb.color_stderr[ga.valid].astype(np.float64)),
                        _z(ta.reflection[ta.hit], ta.reflection_stderr[ta.hit],
                           tb.reflection[ta.hit].astype(np.float64), tb.reflection_stderr[ta.hit].astype(np.float64))])
    # t with 15 degrees of freedom per side: spread about 1.07.
    assert abs(z.mean()) <= NOISE.z_mean_abs and 0.9 <= z.std() <= 1.2, f"z mean {z.mean():.3f}, spread {z.std():.3f}"


def test_renders_are_deterministic(gt, noise_folder):
    scene = gt.load_scene(write_noise_scene(noise_folder, "envmap"))
    (g1, t1), (g2, t2) = (gt.render_views(scene, shading=gt.ShadingOptions(samples=4)) for _ in range(2))
    for a, b in ((g1.color, g2.color), (g1.color_stderr, g2.color_stderr), (t1.reflection, t2.reflection),
                 (t1.reflection_stderr, t2.reflection_stderr)):
        np.testing.assert_array_equal(a, b)


def test_delta_lights_only_have_no_standard_error(gt, tmp_path):
    from scene_files import write_scene

    scene = gt.load_scene(write_scene(tmp_path), environment_lighting=False)  # a point light; the sky unlit
    gbuffer, truth = gt.render_views(scene, size=(32, 18))
    assert np.all(gbuffer.color_stderr == 0) and np.all(truth.reflection_stderr == 0)
    lit_gbuffer, lit_truth = gt.render_views(gt.load_scene(write_scene(tmp_path)), size=(32, 18))  # the sky lights
    diffuse = lit_gbuffer.valid & ~lit_gbuffer.reflective  # the mirror floor has no diffuse part to shade
    assert np.all(lit_gbuffer.color_stderr[diffuse] > 0)
    assert np.all(lit_gbuffer.color_stderr[~lit_gbuffer.valid] == 0)  # the sky seen directly is exact
    escaped = lit_gbuffer.reflective & ~lit_truth.hit
    assert escaped.any() and np.all(lit_truth.reflection_stderr[escaped] == 0)


def test_one_sample_cannot_estimate_a_standard_error(gt, noise_folder, tmp_path):
    from ssrtruth import exr

    scene = gt.load_scene(write_noise_scene(noise_folder, "constant"))
    gbuffer, truth = gt.render_views(scene, size=(24, 14), shading=gt.ShadingOptions(samples=1))
    assert np.all(np.isnan(gbuffer.color_stderr[gbuffer.valid]))
    assert np.all(gbuffer.color_stderr[~gbuffer.valid] == 0)
    assert np.all(np.isnan(truth.reflection_stderr[truth.hit])) and np.all(truth.reflection_stderr[~truth.hit] == 0)
    # NaN ("not estimated") is a legal value of the layers, not a corrupt file.
    exr.save_truth(tmp_path / "truth.exr", truth, gbuffer.camera)
    loaded, _ = exr.load_truth(tmp_path / "truth.exr")
    np.testing.assert_array_equal(loaded.reflection_stderr, truth.reflection_stderr)


@pytest.mark.parametrize("value", [0, 4097, 2.5, True, "16"])
def test_samples_are_validated(gt, value):
    from ssrtruth.exceptions import InputError

    with pytest.raises(InputError) as caught:
        gt.ShadingOptions(samples=value)
    assert caught.value.parameter == "samples" and "between 1 and 4096" in str(caught.value)


@pytest.mark.parametrize("command", ["render", "run"])
def test_cli_rejects_bad_samples_before_any_work(capsys, tmp_path, command):
    from ssrtruth.cli import main

    assert main([command, "--samples", "0", "-o", str(tmp_path / "out"), "-q"]) == 2
    assert capsys.readouterr().err.strip() == "ssrtruth: error: --samples 0: must be an integer between 1 and 4096"
    assert not (tmp_path / "out").exists()


def test_render_directory_writes_stderr_layers_and_shading_metadata(gt, noise_folder, tmp_path):
    from ssrtruth import exr
    from ssrtruth.jobs import render_directory

    scene = write_noise_scene(noise_folder, "area")
    rendered = render_directory(tmp_path / "out", scene, size=(32, 18), cubemap_size=4, samples=8)
    channels, _ = exr.read_exr(tmp_path / "out" / "gbuffer.exr")
    assert {"color_stderr.R", "color_stderr.G", "color_stderr.B"} <= set(channels)
    channels, _ = exr.read_exr(tmp_path / "out" / "truth.exr")
    assert {"truth_stderr.R", "truth_stderr.G", "truth_stderr.B"} <= set(channels)
    gbuffer, meta = exr.load_gbuffer(tmp_path / "out" / "gbuffer.exr")
    truth, truth_meta = exr.load_truth(tmp_path / "out" / "truth.exr")
    assert meta["shading"] == truth_meta["shading"] == {"samples": 8, "environment_lighting": True}
    np.testing.assert_array_equal(gbuffer.color_stderr, rendered.gbuffer.color_stderr)
    np.testing.assert_array_equal(truth.reflection_stderr, rendered.truth.reflection_stderr)
    assert truth.reflection_stderr[truth.hit].max() > 0


@pytest.mark.slow
def test_run_takes_samples_and_records_the_shading(gt, noise_folder, tmp_path):
    from ssrtruth import exr
    from ssrtruth.jobs import run

    scene = write_noise_scene(noise_folder, "envmap")
    run(scene, size=(32, 18), methods=["screen"], output=tmp_path / "out", perceptual=False, samples=3)
    for name in ("gbuffer.exr", "truth.exr", "cubemap.exr"):
        _, meta = exr.read_exr(tmp_path / "out" / name)
        assert json.loads(meta["shading"]) == {"samples": 3, "environment_lighting": True}, name


def test_area_lit_bundled_scene_keeps_the_point_lights_power(gt, tmp_path):
    """The default sample count was measured on bundled scenes made area-lit by ``write_area_lit``:
    their lighting is the point lights' (softer shadows aside), so their SSR errors are comparable."""
    from importlib import resources

    from material_scene import write_area_lit

    info = gt.bundled_scenes()["cornell-mirror"]
    source = resources.files("ssrtruth.scenes").joinpath(info.file)
    area = gt.load_scene(write_area_lit(source, tmp_path), environment_lighting=False)
    point = gt.load_scene("cornell-mirror")
    a, _ = gt.render_views(area, view=info.default_view, size=(80, 45), shading=gt.ShadingOptions(samples=64))
    p, _ = gt.render_views(point, size=(80, 45))
    lit = a.valid & p.valid & (p.color.sum(axis=-1) > 0.01)
    assert np.median(a.color[lit].sum(axis=-1) / p.color[lit].sum(axis=-1)) == pytest.approx(1.0, abs=0.02)
    assert np.all(p.color_stderr == 0) and a.color_stderr[lit].max() > 0
