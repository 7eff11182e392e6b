"""The glossy truth (issue 14 items 1, 4, 6): lobe integral, its layers, the alpha -> 0 limit, CLI and scene.

The accuracy bar against Mitsuba's ``path`` integrator is test_gt_glossy_accuracy.py.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from glossy_scene import write_glossy_scene
from tolerances import GLOSSY

SIZE = (96, 54)


def _render(gt, folder, alpha, lighting="point", *, samples=64, glossy_samples=16, seed=0, **options):
    scene = gt.load_scene(write_glossy_scene(folder, alpha, lighting), environment_lighting=True)
    return gt.render_views(scene, size=options.pop("size", SIZE),
                           shading=gt.ShadingOptions(samples=samples, seed=seed), glossy_samples=glossy_samples,
                           **options)


# ------------------------------------------------------------------ sampling (numpy only)
@pytest.mark.parametrize("count", [1, 2, 3, 16, 64, 89, 100, 257])
def test_lattice_puts_one_sample_in_each_stratum_of_both_dimensions(count):
    from ssrtruth.gt.glossy import lattice_generator

    g = lattice_generator(count)
    assert math.gcd(g, count) == 1
    k = np.arange(count)
    assert sorted(k) == sorted(k * g % count)  # the second coordinate is a permutation of the strata too


def test_lattice_is_fibonacci_for_fibonacci_counts():
    from ssrtruth.gt.glossy import lattice_generator

    def smallest_distance(count, g):
        k = np.arange(1, count)
        u, v = k / count, (k * g % count) / count
        return np.min(np.minimum(u, 1 - u) ** 2 + np.minimum(v, 1 - v) ** 2)

    assert lattice_generator(89) in (34, 55)  # F(11) = 89: g = F(10) or N - F(10), the Fibonacci lattice
    # F(12) = 144: another generator may tie or beat Fibonacci's spacing, never lose to it.
    assert smallest_distance(144, lattice_generator(144)) >= smallest_distance(144, 89)
    assert smallest_distance(144, lattice_generator(144)) > 10 * smallest_distance(144, 1)


@pytest.mark.parametrize("value", [0, -1, 4097, 1.5, True, "8"])
def test_glossy_samples_are_validated(value):
    from ssrtruth.exceptions import InputError
    from ssrtruth.gt.glossy import check_glossy_samples

    with pytest.raises(InputError) as caught:
        check_glossy_samples(value)
    assert caught.value.parameter == "glossy_samples" and "between 1 and 4096" in str(caught.value)


# ------------------------------------------------------------------ the truth's layers
@pytest.mark.mitsuba
def test_glossy_layers_leave_the_mirror_truth_as_it_was(gt, tmp_path):
    from ssrtruth.buffers import Truth
    from ssrtruth.optics import composite

    gbuffer, truth = _render(gt, tmp_path, 0.2)
    plain_gbuffer, plain = _render(gt, tmp_path, 0.2, glossy=False)
    assert truth.has_glossy and not plain.has_glossy
    for layer in Truth.LAYERS:
        if layer.field != "composite":
            np.testing.assert_array_equal(getattr(truth, layer.field), getattr(plain, layer.field), layer.field)
    for layer in type(gbuffer).LAYERS:
        np.testing.assert_array_equal(getattr(gbuffer, layer.field), getattr(plain_gbuffer, layer.field))
    rough = gbuffer.reflective & (gbuffer.roughness > 0)
    assert rough.sum() > 1000
    np.testing.assert_array_equal(truth.composite[~rough], plain.composite[~rough])
    expected = composite(gbuffer.color, truth.glossy, truth.fresnel, gbuffer.reflective)
    np.testing.assert_allclose(truth.composite[rough], expected[rough], rtol=1e-6, atol=1e-7)
    assert np.abs(truth.glossy[rough] - truth.reflection[rough]).max() > 0.05  # the lobe does change it
    np.testing.assert_array_equal(truth.reference, truth.glossy)
    np.testing.assert_array_equal(plain.reference, plain.reflection)
    assert np.all(truth.glossy[~gbuffer.reflective] == 0) and np.all(truth.lobe_shares[~gbuffer.reflective] == 0)
    # Shares: fractions summing to 1 on every reflective pixel (every lobe here has valid samples).
    shares = truth.lobe_shares[gbuffer.reflective]
    assert np.all((shares >= 0) & (shares <= 1))
    np.testing.assert_allclose(shares.sum(axis=-1), 1.0, atol=1e-5)
    assert np.all(truth.glossy_stderr[rough] >= 0) and truth.glossy_stderr[rough].max() > 0


@pytest.mark.mitsuba
def test_mirror_pixels_keep_the_exact_ray_and_its_category(gt, tmp_path):
    """A scene with a mirror and a rough surface: the mirror's glossy layers are its mirror truth."""
    from ssrtruth.categories import truth_categories

    scene = gt.load_scene(write_glossy_scene(tmp_path, 0.2))
    gbuffer, truth = gt.render_views(scene, size=SIZE, mirror=["box"], glossy_samples=8)
    mirror = gbuffer.reflective & (gbuffer.roughness == 0)
    assert mirror.sum() > 20 and (gbuffer.reflective & (gbuffer.roughness > 0)).sum() > 1000
    np.testing.assert_array_equal(truth.glossy[mirror], truth.reflection[mirror])
    np.testing.assert_array_equal(truth.glossy_stderr[mirror], truth.reflection_stderr[mirror])
    codes = truth_categories(gbuffer, truth)[mirror]
    np.testing.assert_array_equal(truth.lobe_shares[mirror], np.eye(5, dtype=np.float32)[codes - 1])


@pytest.mark.mitsuba
def test_glossy_truth_is_deterministic_and_seeded(gt, tmp_path):
    _, first = _render(gt, tmp_path, 0.3, "envmap", samples=8)
    _, again = _render(gt, tmp_path, 0.3, "envmap", samples=8)
    _, other = _render(gt, tmp_path, 0.3, "envmap", samples=8, seed=1)
    for field in ("glossy", "glossy_stderr", "lobe_shares"):
        np.testing.assert_array_equal(getattr(first, field), getattr(again, field), field)
    assert not np.array_equal(first.glossy, other.glossy)


@pytest.mark.mitsuba
def test_standard_error_bounds_the_spread_between_seeds(gt, tmp_path):
    """Two seeds' difference against their combined standard error: z spread at most about 1.

    The lattice is stratified, so the error computed as if the samples were independent is an
    overestimate: measured z spread 0.52-0.95 against Mitsuba (test_gt_glossy_accuracy), and here (seeds
    0 and 5, 16 + 16 samples, 96x54, 5574 values) 0.86 at alpha 0.3 and 0.95 at 0.1 under the envmap,
    0.64 at 0.3 under the point light; mean 0.01-0.02. It must neither be far below (a standard error
    much too large is useless) nor above 1.15 (too small).
    """
    gbuffer, first = _render(gt, tmp_path, 0.3, "envmap", samples=16, glossy_samples=16)
    _, second = _render(gt, tmp_path, 0.3, "envmap", samples=16, glossy_samples=16, seed=5)
    rough = gbuffer.reflective & (gbuffer.roughness > 0)
    spread = np.sqrt(first.glossy_stderr[rough] ** 2 + second.glossy_stderr[rough] ** 2)
    noisy = spread > 0
    z = (first.glossy[rough] - second.glossy[rough])[noisy] / spread[noisy]
    assert z.size > 3000
    assert GLOSSY.seed_z_std[0] <= z.std() <= GLOSSY.seed_z_std[1], z.std()
    assert abs(z.mean()) <= GLOSSY.seed_z_mean_abs, z.mean()


# ------------------------------------------------------------------ the alpha -> 0 limit
def _relative_difference(truth, rough):
    difference = np.abs(truth.glossy[rough] - truth.reflection[rough]).max(axis=-1)
    return difference / np.maximum(truth.reflection[rough].max(axis=-1), 1e-3)


@pytest.mark.mitsuba
def test_alpha_to_zero_tends_to_the_mirror_truth(gt, tmp_path):
    """Point light (exact shading): the lobe's mean tends to the mirror ray's radiance linearly in alpha,
    and the lobe's categories to the mirror ray's."""
    from ssrtruth.categories import truth_categories

    medians = {}
    for alpha in (1e-3, GLOSSY.limit_alpha):
        gbuffer, truth = _render(gt, tmp_path, alpha)
        rough = gbuffer.reflective & (gbuffer.roughness > 0)
        assert rough.sum() > 1500
        relative = _relative_difference(truth, rough)
        medians[alpha] = float(np.median(relative))
        assert medians[alpha] <= GLOSSY.limit_median_per_alpha * alpha, (alpha, medians[alpha])
    assert np.percentile(relative, 99) <= GLOSSY.limit_relative_p99
    codes = truth_categories(gbuffer, truth)[rough]
    same = truth.lobe_shares[rough][np.arange(codes.size), codes - 1] == 1.0
    assert same.mean() >= GLOSSY.limit_share_pixels, same.mean()
    assert medians[GLOSSY.limit_alpha] < medians[1e-3]
    # A visibly rough floor is not the mirror: the same measure is orders of magnitude above.
    gbuffer, truth = _render(gt, tmp_path, 0.2)
    assert np.median(_relative_difference(truth, gbuffer.reflective & (gbuffer.roughness > 0))) > 0.01


@pytest.mark.mitsuba
def test_alpha_to_zero_under_the_sky_agrees_within_the_noise(gt, tmp_path):
    gbuffer, truth = _render(gt, tmp_path, 1e-3, "envmap")
    rough = gbuffer.reflective & (gbuffer.roughness > 0)
    difference = np.abs(truth.glossy[rough] - truth.reflection[rough])
    spread = np.sqrt(truth.glossy_stderr[rough] ** 2 + truth.reflection_stderr[rough] ** 2)
    scale = np.maximum(truth.reflection[rough], 1e-3)
    within = np.all(difference <= 4 * spread + 1e-3 * scale, axis=-1)
    assert within.mean() >= GLOSSY.limit_noisy_share, within.mean()
    assert spread.max() > 0


# ------------------------------------------------------------------ files, jobs, CLI
@pytest.mark.mitsuba
def test_truth_exr_round_trips_the_glossy_layers_and_old_files_load(gt, tmp_path):
    from ssrtruth import exr
    from ssrtruth.exceptions import InputError

    gbuffer, truth = _render(gt, tmp_path, 0.2, size=(32, 18), glossy_samples=4)
    exr.save_truth(tmp_path / "truth.exr", truth, gbuffer.camera)
    channels, _ = exr.read_exr(tmp_path / "truth.exr")
    assert {"glossy.R", "glossy.G", "glossy.B", "glossy_stderr.R", "lobe.escaped", "lobe.offscreen",
            "lobe.backface", "lobe.occluded", "lobe.visible"} <= set(channels)
    loaded, _ = exr.load_truth(tmp_path / "truth.exr")
    for field in ("glossy", "glossy_stderr", "lobe_shares", "reflection", "composite"):
        np.testing.assert_array_equal(getattr(loaded, field), getattr(truth, field), field)

    _, plain = _render(gt, tmp_path, 0.2, size=(32, 18), glossy=False)
    exr.save_truth(tmp_path / "old.exr", plain, gbuffer.camera)  # a truth from before the glossy truth
    channels, attributes = exr.read_exr(tmp_path / "old.exr")
    assert not any(name.startswith(("glossy", "lobe")) for name in channels)
    assert not exr.load_truth(tmp_path / "old.exr")[0].has_glossy

    # Some glossy channels without the others: refused, naming the missing layer.
    channels, attributes = exr.read_exr(tmp_path / "truth.exr")
    del channels["lobe.visible"]
    exr.write_exr(tmp_path / "partial.exr", channels, {k: v for k, v in attributes.items() if isinstance(v, str)})
    with pytest.raises(InputError, match="missing EXR layer 'lobe'"):
        exr.load_truth(tmp_path / "partial.exr")


@pytest.mark.mitsuba
def test_render_directory_writes_the_glossy_truth_and_says_so(gt, tmp_path, caplog):
    from ssrtruth import exr
    from ssrtruth.jobs import render_directory

    scene = write_glossy_scene(tmp_path, 0.2)
    with caplog.at_level(logging.INFO, logger="ssrtruth"):
        rendered = render_directory(tmp_path / "out", scene, size=(32, 18), cubemap_size=4, samples=4)
    assert any("glossy truth:" in r.getMessage() and "64 lobe samples" in r.getMessage() for r in caplog.records)
    truth, meta = exr.load_truth(tmp_path / "out" / "truth.exr")
    assert meta["shading"] == {"samples": 4, "environment_lighting": True, "glossy_samples": 64}
    np.testing.assert_array_equal(truth.glossy, rendered.truth.glossy)
    render_directory(tmp_path / "out8", scene, size=(32, 18), cubemap_size=4, samples=4, glossy_samples=8)
    assert exr.load_truth(tmp_path / "out8" / "truth.exr")[1]["shading"]["glossy_samples"] == 8


@pytest.mark.mitsuba
def test_no_rough_surface_means_no_glossy_layers_and_a_count_is_a_warning(gt, tmp_path, caplog):
    from material_scene import write_noise_scene
    from ssrtruth import exr
    from ssrtruth.jobs import render_directory

    scene = write_noise_scene(tmp_path, "constant")  # a perfect-mirror floor
    render_directory(tmp_path / "auto", scene, size=(32, 18), cubemap_size=4, samples=2)
    truth, meta = exr.load_truth(tmp_path / "auto" / "truth.exr")
    assert not truth.has_glossy and "glossy_samples" not in meta["shading"]
    with caplog.at_level(logging.INFO, logger="ssrtruth"):
        render_directory(tmp_path / "asked", scene, size=(32, 18), cubemap_size=4, samples=2, glossy_samples=8)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warnings == ["glossy samples 8: no rough reflective surface in view; the truth is the mirror ray"]
    assert not exr.load_truth(tmp_path / "asked" / "truth.exr")[0].has_glossy


@pytest.mark.parametrize("command", ["render", "run"])
@pytest.mark.parametrize("value", ["0", "4097"])
def test_cli_rejects_bad_glossy_samples_before_any_work(capsys, tmp_path, command, value):
    from ssrtruth.cli import main

    assert main([command, "glossy-strips", "--glossy-samples", value, "-o", str(tmp_path / "out"), "-q"]) == 2
    assert capsys.readouterr().err.strip() == \
        f"ssrtruth: error: --glossy-samples {value}: must be an integer between 1 and 4096"
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ the bundled scene
@pytest.mark.mitsuba
def test_glossy_strips_shows_every_roughness_and_every_lobe_category(gt):
    scene = gt.load_scene("glossy-strips")
    assert scene.default_view == "strips" and "low" in scene.views
    for view in scene.views:
        gbuffer, truth = gt.render_views(scene, view=view, size=(160, 90), glossy_samples=16)
        rough = gbuffer.reflective & (gbuffer.roughness > 0)
        assert gbuffer.reflective.mean() >= 0.15, view
        # The six strips (alpha 0.02 .. 0.5) are all in view.
        np.testing.assert_allclose(np.unique(gbuffer.roughness[rough]), [0.02, 0.05, 0.1, 0.2, 0.35, 0.5],
                                   rtol=1e-6)
        shares = truth.lobe_shares[rough].mean(axis=0)
        assert np.all(shares > GLOSSY.strips_category_share), (view, shares)  # escaped, offscreen, backface, occluded, visible


@pytest.mark.mitsuba
def test_bench_prints_the_glossy_truth_per_sample_count(gt, capsys):
    from ssrtruth.bench import bench_glossy_truth

    figures = bench_glossy_truth(size=(48, 27), samples=(2, 4), repeat=1)
    out = capsys.readouterr().out
    assert set(figures) == {2, 4} and all(seconds > 0 and rate > 0 for seconds, rate in figures.values())
    assert "glossy-strips" in out and "time(4) / time(2)" in out and "Mrays/s at 4 samples" in out


@pytest.mark.mitsuba
def test_the_lobe_is_the_specular_part_only(gt, tmp_path):
    """roughplastic's diffuse base is the G-buffer colour's job: the lobe's albedo is its dielectric
    coating's (measured 0.07 mean, 0.04-0.27 with grazing angles, against a diffuse albedo of 0.3-0.4),
    and grey; the rough aluminium floor's is the metal's (measured 0.80-0.92)."""
    from material_scene import write_material_scene
    from ssrtruth.gt.glossy import lobe_integral

    scene = gt.load_scene(write_material_scene(tmp_path))
    shading = gt.ShadingOptions(samples=4)
    gbuffer, _ = gt.render_views(scene, shading=shading, glossy=False)
    materials = gt.shape_materials(scene.mitsuba.shapes(), scene.shape_names, [])
    lobe = lobe_integral(scene, gbuffer.camera, materials, gbuffer, glossy_samples=64, shading=shading)
    ball = lobe.mask & (gbuffer.shape_id == scene.shape_names.index("ball"))
    floor = lobe.mask & (gbuffer.shape_id == scene.shape_names.index("floor"))
    assert ball.sum() > 50 and floor.sum() > 1000
    assert lobe.albedo[ball].mean() < 0.1 and lobe.albedo[ball].max() < 0.35
    np.testing.assert_allclose(lobe.albedo[ball][:, 0], lobe.albedo[ball][:, 2], rtol=1e-5)
    assert 0.75 < lobe.albedo[floor].min() and lobe.albedo[floor].max() < 0.95


@pytest.mark.mitsuba
def test_one_lobe_sample_cannot_estimate_a_standard_error(gt, tmp_path):
    from ssrtruth import exr

    from ssrtruth.gt.glossy import lobe_integral

    gbuffer, truth = _render(gt, tmp_path, 0.2, "envmap", samples=1, glossy_samples=1, size=(32, 18))
    scene = gt.load_scene(write_glossy_scene(tmp_path, 0.2, "envmap"))
    materials = gt.shape_materials(scene.mitsuba.shapes(), scene.shape_names, [])
    lobe = lobe_integral(scene, gbuffer.camera, materials, gbuffer, glossy_samples=1,
                         shading=gt.ShadingOptions(samples=1))
    sampled = lobe.mask & (lobe.shares.sum(axis=-1) > 0)  # pixels whose one lobe sample was valid
    assert sampled.sum() > 100
    assert np.isnan(lobe.reflection_stderr[sampled]).all() and np.isnan(lobe.radiance_stderr[sampled]).all()
    np.testing.assert_array_equal(truth.glossy[sampled], lobe.reflection[sampled])
    assert np.isnan(truth.glossy_stderr[sampled]).all() and np.isfinite(truth.glossy[sampled]).all()
    exr.save_truth(tmp_path / "truth.exr", truth, gbuffer.camera)  # NaN means "not estimated": it loads
    np.testing.assert_array_equal(exr.load_truth(tmp_path / "truth.exr")[0].glossy_stderr, truth.glossy_stderr)


# ------------------------------------------------------------------ memory (numpy only)
@pytest.mark.parametrize("command, size, measured_mib, mirror_mib", [
    # tools/measure_memory.py --glossy and the same cases by hand, 2026-12-17 15:00-15:40 (2-core machine):
    # peak RSS of `render`/`run glossy-strips --samples 16` with and without its rough strips.
    ("render", (320, 180), 237, 215), ("render", (640, 360), 309, 266), ("render", (1280, 720), 477, 433),
    ("render", (1920, 1080), 847, 716), ("run", (640, 360), 498, 471), ("run", (1280, 720), 1180, 1110),
    ("run", (1920, 1080), 2172, 2059),
])
def test_memory_estimate_counts_the_glossy_truth(command, size, measured_mib, mirror_mib):
    from ssrtruth import memory

    plain = memory.estimate_peak(command, *size)
    glossy = memory.estimate_peak(command, *size, glossy=True)
    term = (memory.GLOSSY_BASE + memory.COEFFICIENTS[command].glossy_pixel * size[0] * size[1])
    assert glossy - plain == pytest.approx(term * memory.SAFETY_MARGIN, abs=2)
    # The term alone bounds what the glossy truth added, and the estimate the glossy run's peak.
    assert term >= (measured_mib - mirror_mib) * 2**20
    assert glossy >= measured_mib * 2**20


# ------------------------------------------------------------------ camera paths
@pytest.mark.mitsuba
def test_camera_as_input_gives_the_same_glossy_truth_and_depth_layers_bit_for_bit(gt):
    # Camera paths pass the camera's numbers as kernel inputs (one compiled kernel for every pose): the
    # glossy truth's kernel and the depth peel take them too, with the literals' results.
    from ssrtruth.buffers import GBuffer, Truth
    from ssrtruth.gt.layers import add_layers

    scene = gt.load_scene("glossy-strips")
    for view in ("strips", "low"):
        baked = gt.render_views(scene, view=view, size=(80, 45), glossy_samples=4)
        opaque = gt.render_views(scene, view=view, size=(80, 45), glossy_samples=4, camera_as_input=True)
        assert baked[1].has_glossy
        for kind, a, b in ((GBuffer, baked[0], opaque[0]), (Truth, baked[1], opaque[1])):
            for layer in kind.LAYERS + tuple(layer for group in kind.OPTIONAL_GROUPS for layer in group):
                np.testing.assert_array_equal(getattr(a, layer.field), getattr(b, layer.field), layer.field)
        layered, layered_opaque = add_layers(scene, baked[0]), add_layers(scene, baked[0], camera_as_input=True)
        for field in ("back_depth", "second_depth", "second_normal", "second_color", "second_valid"):
            np.testing.assert_array_equal(getattr(layered, field), getattr(layered_opaque, field), field)
        assert np.isfinite(layered.second_depth).any()
