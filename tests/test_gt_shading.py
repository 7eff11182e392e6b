"""``--shading direct|path`` (issue 14 item 5): the one shading function with indirect light.

The scene is a closed diffuse room lit only by a sun through a window in its left wall, with a
perfect-mirror panel on the floor: direct light reaches a small sunlit patch only, so nearly every
pixel is black under ``direct`` shading and lit by indirect light under ``path``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mitsuba_reference import integrator_estimates
from tolerances import SHADING

SIZE = (48, 36)

_ROOM = """<scene version="3.0.0">
  <sensor type="perspective" id="inside">
    <float name="fov" value="70"/><string name="fov_axis" value="y"/>
    <float name="near_clip" value="0.05"/><float name="far_clip" value="50"/>
    <transform name="to_world"><lookat origin="1.6,1.7,1.9" target="-0.6,0.7,-1.5" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="36"/></film>
  </sensor>
  {walls}
  <shape type="rectangle" id="mirror">
    <transform name="to_world"><scale x="0.8" y="1.3"/><rotate x="1" angle="-90"/>
      <translate x="0.8" y="0.002" z="-0.3"/></transform>
    {mirror}
  </shape>
  <emitter type="directional"><vector name="direction" x="1" y="-2" z="0.15"/>
    <rgb name="irradiance" value="8,7.5,7"/></emitter>
{extra}
</scene>
"""


def _wall(name, centre, half, rotation, colour) -> str:
    x, y, z = centre
    return (f'<shape type="rectangle" id="{name}"><transform name="to_world"><scale x="{half[0]}" y="{half[1]}"/>'
            f'{rotation}<translate x="{x}" y="{y}" z="{z}"/></transform><bsdf type="twosided"><bsdf '
            f'type="diffuse"><rgb name="reflectance" value="{colour}"/></bsdf></bsdf></shape>')


MIRROR = '<bsdf type="conductor"><string name="material" value="none"/></bsdf>'
ROUGH_MIRROR = ('<bsdf type="roughconductor"><string name="material" value="none"/>'
                '<float name="alpha" value="0.2"/></bsdf>')


def write_room(folder: Path, extra: str = "", mirror: str = MIRROR) -> Path:
    """The 4 x 3 x 4 m room (x, z in [-2, 2], y in [0, 3]) with a 2 x 1.6 m window in its left wall, a
    panel of ``mirror`` (a BSDF) on its floor and ``extra`` (emitters) added."""
    level = '<rotate x="1" angle="-90"/>'
    side = '<rotate y="1" angle="90"/>'
    red = "0.7,0.3,0.25"
    walls = [
        _wall("floor", (0, 0, 0), (2, 2), level, "0.6,0.55,0.5"),
        _wall("ceiling", (0, 3, 0), (2, 2), level, "0.8,0.8,0.8"),
        _wall("back", (0, 1.5, -2), (2, 1.5), "", "0.7,0.7,0.6"),
        _wall("front", (0, 1.5, 2), (2, 1.5), "", "0.5,0.6,0.7"),
        _wall("right", (2, 1.5, 0), (2, 1.5), side, "0.3,0.6,0.3"),
        # The left wall (x = -2) around the window: y 1-2.6, z -1-1.
        _wall("left-low", (-2, 0.5, 0), (2, 0.5), side, red),
        _wall("left-high", (-2, 2.8, 0), (2, 0.2), side, red),
        _wall("left-back", (-2, 1.8, -1.5), (0.5, 0.8), side, red),
        _wall("left-front", (-2, 1.8, 1.5), (0.5, 0.8), side, red),
    ]
    path = Path(folder) / "room.xml"
    path.write_text(_ROOM.format(walls="\n  ".join(walls), extra=extra, mirror=mirror))
    return path


def _render(gt, folder, *, extra="", **shading):
    scene = gt.load_scene(write_room(folder, extra))
    return scene, gt.render_views(scene, size=SIZE, shading=gt.ShadingOptions(**shading))


# ------------------------------------------------------------------ options (numpy only)
@pytest.mark.parametrize("options, parameter", [
    ({"shading": "global"}, "shading"), ({"shading": None}, "shading"),
    ({"shading": "path", "path_depth": 0}, "path_depth"), ({"shading": "path", "path_depth": 1}, "path_depth"),
    ({"path_depth": 65}, "path_depth"), ({"path_depth": True}, "path_depth"), ({"path_depth": 3.0}, "path_depth"),
    ({"shading": "path", "environment_lighting": False}, "environment_lighting"),
])
def test_bad_shading_options_are_refused_naming_the_parameter(options, parameter):
    from ssrtruth.exceptions import InputError
    from ssrtruth.gt import ShadingOptions

    with pytest.raises(InputError) as caught:
        ShadingOptions(**options)
    assert caught.value.parameter == parameter and "\n" not in str(caught.value)


# ------------------------------------------------------------------ renders
@pytest.mark.mitsuba
def test_direct_is_the_default_and_path_depth_two_is_direct_light_exactly(gt, tmp_path):
    # Under a sky that lights (Monte Carlo) as path shading always lets it: depth 2 adds no indirect ray
    # and draws the same random numbers, so it is the direct shading bit for bit.
    import mitsuba as mi

    from material_scene import sky

    mi.Bitmap(sky()).write(str(tmp_path / "sky.exr"))
    extra = '  <emitter type="envmap"><string name="filename" value="sky.exr"/></emitter>'
    _, (default_gbuffer, default_truth) = _render(gt, tmp_path, extra=extra, samples=8, environment_lighting=True)
    _, (direct_gbuffer, direct_truth) = _render(gt, tmp_path, extra=extra, samples=8, environment_lighting=True,
                                                shading="direct")
    _, (path_gbuffer, path_truth) = _render(gt, tmp_path, extra=extra, samples=8, shading="path", path_depth=2)
    assert np.count_nonzero(direct_gbuffer.color_stderr) > 0  # Monte Carlo: the comparison means something
    for other_gbuffer, other_truth in ((default_gbuffer, default_truth), (path_gbuffer, path_truth)):
        for field in ("color", "color_stderr"):
            np.testing.assert_array_equal(getattr(other_gbuffer, field), getattr(direct_gbuffer, field))
        for field in ("reflection", "reflection_stderr", "composite"):
            np.testing.assert_array_equal(getattr(other_truth, field), getattr(direct_truth, field))


@pytest.mark.mitsuba
def test_path_lights_a_closed_room_through_its_window(gt, tmp_path):
    _, (direct, direct_truth) = _render(gt, tmp_path, samples=SHADING.lit_samples)
    _, (path, path_truth) = _render(gt, tmp_path, samples=SHADING.lit_samples, shading="path",
                                    path_depth=SHADING.lit_depth)
    surfaces = direct.valid & ~direct.reflective
    dark = surfaces & (direct.color.max(axis=-1) == 0)
    assert dark.sum() > 0.9 * surfaces.sum()  # the sun reaches a small patch only
    np.testing.assert_array_equal(direct.color_stderr, 0.0)  # a delta light: direct shading is exact
    lit = path.color.max(axis=-1) > 0
    assert np.mean(lit[dark]) >= SHADING.lit_share
    assert np.all(path.color_stderr[lit] > 0)  # Monte Carlo now, with its standard error
    # The mirror reflects the lit room too: the truth's reflections are the same shading.
    hit = direct.reflective & direct_truth.hit
    assert np.mean(path_truth.reflection[hit].max(axis=-1) > 0) >= SHADING.lit_share
    assert np.all(path_truth.reflection_stderr[hit & (path_truth.reflection.max(axis=-1) > 0)] > 0)
    # And its noise is in the report's noise floor (errors.noise_floor reads those standard errors).
    from ssrtruth.errors import noise_floor, oracle_reflection

    np.testing.assert_array_equal(noise_floor(direct, direct_truth, oracle_reflection(direct, direct_truth)), 0.0)
    floor = noise_floor(path, path_truth, oracle_reflection(path, path_truth))
    assert np.mean(floor[hit] > 0) >= SHADING.lit_share


#: A ceiling lamp (an area light, one-sided, facing down) under the ceiling: the area light's samples and its
#: emission met by indirect rays (the direct term's, subtracted) against Mitsuba's own estimate.
LAMP = ('<shape type="rectangle" id="lamp"><transform name="to_world"><scale x="0.4" y="0.4"/>'
        '<rotate x="1" angle="90"/><translate x="0" y="2.9" z="0"/></transform>'
        '<emitter type="area"><rgb name="radiance" value="6,6,6"/></emitter></shape>')


@pytest.mark.mitsuba
@pytest.mark.parametrize("depth, extra", [(3, ""), (4, ""), (3, LAMP)], ids=["3", "4", "3-lamp"])
def test_path_shading_agrees_with_mitsubas_path_integrator(gt, tmp_path, depth, extra):
    # At a diffuse surface our shading (exact sunlight + indirect through the diffuse lobe) covers the
    # light paths Mitsuba's `path` with the same max_depth traces from the eye, with an area light too.
    scene, (gbuffer, _) = _render(gt, tmp_path, extra=extra, samples=SHADING.reference_samples, shading="path",
                                  path_depth=depth)
    camera = gbuffer.camera
    chosen = (gbuffer.valid & ~gbuffer.reflective).ravel()
    directions = camera.view_to_world_directions(camera.view_ray_directions().reshape(-1, 3))[chosen]
    origins = np.broadcast_to(camera.eye, directions.shape)
    reference, reference_se = integrator_estimates(scene.mitsuba, origins, directions,
                                                   {"type": "path", "max_depth": depth},
                                                   repeats=SHADING.reference_samples, seed=7)
    ours = gbuffer.color.reshape(-1, 3)[chosen].astype(np.float64)
    ours_se = gbuffer.color_stderr.reshape(-1, 3)[chosen].astype(np.float64)
    assert np.mean(ours.max(axis=-1) > 0) > 0.6  # lit (measured 0.74 at depth 3): a comparison of light, not of zeros
    # Where neither has noise (sunlight alone, no indirect sample found light) they differ by rounding:
    # Mitsuba's float32 sun term against ours, a relative 1e-6 (float32's 2^-23 a few operations over).
    combined = np.sqrt(ours_se**2 + reference_se**2) + 1e-6 * np.abs(reference)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(combined > 0, (ours - reference) / combined, 0.0)
    assert np.all((combined > 0) | (ours == reference))
    assert np.mean(np.all(np.abs(z) <= SHADING.reference_z, axis=-1)) >= SHADING.reference_share
    assert abs(float(np.mean(z))) <= SHADING.reference_mean_z  # no bias beside the noise


@pytest.mark.mitsuba
def test_gbuffer_colour_and_reflected_colour_of_a_point_agree_within_the_noise(gt, tmp_path):
    # The mirror ray of a floor pixel hits a wall point that the G-buffer also shows, at the pixel the hit
    # projects to: the same shading there, up to the noise of both and the offset between the hit and
    # that pixel's centre (bounded by the colour's change to the neighbouring pixels).
    from ssrtruth.categories import Category, truth_categories

    _, (gbuffer, truth) = _render(gt, tmp_path, samples=SHADING.consistency_samples, shading="path",
                                  path_depth=3)
    visible = truth_categories(gbuffer, truth) == Category.VISIBLE
    assert visible.sum() >= 100
    camera = gbuffer.camera
    pixel = camera.view_to_pixel(truth.hit_position[visible].astype(np.float64))
    col = np.clip(np.floor(pixel[:, 0]).astype(int), 1, camera.width - 2)
    row = np.clip(np.floor(pixel[:, 1]).astype(int), 1, camera.height - 2)
    seen = gbuffer.color[row, col].astype(np.float64)
    seen_se = gbuffer.color_stderr[row, col].astype(np.float64)
    reflected = truth.reflection[visible].astype(np.float64)
    reflected_se = truth.reflection_stderr[visible].astype(np.float64)
    neighbours = np.stack([gbuffer.color[row + dr, col + dc] for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))])
    # Neighbours across a silhouette or onto the mirror do not bound the change along a wall: take the
    # closest of the four.
    step = np.min(np.abs(neighbours - seen[None]), axis=0)
    bound = SHADING.consistency_z * np.sqrt(seen_se**2 + reflected_se**2) + step
    assert np.mean(np.all(np.abs(reflected - seen) <= bound, axis=-1)) >= SHADING.consistency_share


@pytest.mark.mitsuba
def test_the_glossy_truth_and_the_cubemap_shade_with_path_light_too(gt, tmp_path):
    from ssrtruth.gt.glossy import lobe_integral

    scene = gt.load_scene(write_room(tmp_path, mirror=ROUGH_MIRROR))
    results = {}
    for mode in ("direct", "path"):
        shading = gt.ShadingOptions(samples=SHADING.lit_samples, shading=mode, path_depth=SHADING.lit_depth)
        gbuffer, _ = gt.render_views(scene, size=SIZE, shading=shading, glossy=False)
        materials = gt.shape_materials(scene.mitsuba.shapes(), scene.shape_names, [])
        lobe = lobe_integral(scene, gbuffer.camera, materials, gbuffer, glossy_samples=16, shading=shading)
        cubemap = gt.render_cubemap(scene, resolution=16, shading=shading)
        results[mode] = lobe, cubemap
    (direct, direct_cube), (path, path_cube) = results["direct"], results["path"]
    assert direct.mask.sum() > 100
    lit_direct = np.mean(direct.reflection[direct.mask].max(axis=-1) > 0)
    lit_path = np.mean(path.reflection[path.mask].max(axis=-1) > 0)
    assert lit_path >= SHADING.lit_share > lit_direct
    assert np.mean(path_cube.faces.max(axis=-1) > 0) > 2 * np.mean(direct_cube.faces.max(axis=-1) > 0)


# ------------------------------------------------------------------ command line and files
@pytest.mark.parametrize("command", ["render", "run"])
@pytest.mark.parametrize("flags, line", [
    (["--shading", "global"], "--shading 'global': must be one of direct, path"),
    (["--shading", "path", "--path-depth", "0"], "--path-depth 0: must be an integer between 2 (direct light only) "
                                                 "and 64"),
    (["--shading", "path", "--path-depth", "-3"], "--path-depth -3: must be an integer between 2 (direct light "
                                                  "only) and 64"),
    (["--path-depth", "3"], "--path-depth 3: applies with shading path only"),
])
def test_cli_rejects_bad_shading_before_any_work(capsys, tmp_path, command, flags, line):
    from ssrtruth.cli import main

    assert main([command, "glossy-strips", *flags, "-o", str(tmp_path / "out"), "-q"]) == 2
    assert capsys.readouterr().err.strip() == f"ssrtruth: error: {line}"
    assert not (tmp_path / "out").exists()


@pytest.mark.mitsuba
def test_render_directory_writes_path_shading_and_direct_metadata_is_unchanged(gt, tmp_path):
    from ssrtruth import exr
    from ssrtruth.jobs import render_directory

    scene = write_room(tmp_path)
    render_directory(tmp_path / "direct", scene, size=(32, 24), cubemap_size=4, samples=4)
    assert exr.load_truth(tmp_path / "direct" / "truth.exr")[1]["shading"] == \
        {"samples": 4, "environment_lighting": True}  # an XML file's default; no shading mode recorded
    rendered = render_directory(tmp_path / "path", scene, size=(32, 24), cubemap_size=4, samples=4,
                                shading="path", path_depth=3)
    gbuffer, meta = exr.load_gbuffer(tmp_path / "path" / "gbuffer.exr")
    assert meta["shading"] == {"samples": 4, "environment_lighting": True, "mode": "path", "path_depth": 3}
    np.testing.assert_array_equal(gbuffer.color_stderr, rendered.gbuffer.color_stderr)
    assert np.count_nonzero(gbuffer.color_stderr) > 0  # the path-traced noise reaches the files


_LAMP_ROOM = """<scene version="3.0.0">
  <sensor type="perspective" id="side">
    <float name="fov" value="60"/><string name="fov_axis" value="y"/>
    <float name="near_clip" value="0.05"/><float name="far_clip" value="20"/>
    <transform name="to_world"><lookat origin="2.2,0.7,0" target="0,0,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="24"/></film>
  </sensor>
  <shape type="rectangle" id="floor"><transform name="to_world"><scale x="2" y="2"/><rotate x="1" angle="-90"/>
    </transform><bsdf type="diffuse"><rgb name="reflectance" value="0.6"/></bsdf></shape>
  <shape type="rectangle" id="mirror"><transform name="to_world"><scale x="0.3" y="0.3"/><rotate x="1" angle="-90"/>
    <translate x="1.2" y="0.001" z="0.9"/></transform>
    <bsdf type="conductor"><string name="material" value="none"/></bsdf></shape>
  <shape type="rectangle" id="lamp"><transform name="to_world"><scale x="0.6" y="0.6"/><rotate x="1" angle="90"/>
    <translate x="0" y="1" z="0"/></transform><bsdf type="diffuse"><rgb name="reflectance" value="0.5"/></bsdf>
    <emitter type="area"><rgb name="radiance" value="0.5,0.5,0.5"/></emitter></shape>
  <shape type="rectangle" id="panel"><transform name="to_world"><scale x="0.8" y="0.8"/><rotate x="1" angle="90"/>
    <translate x="0" y="1.6" z="0"/></transform><bsdf type="diffuse"><rgb name="reflectance" value="0.9"/></bsdf></shape>
  <emitter type="point"><point name="position" x="0" y="1.3" z="0"/><rgb name="intensity" value="80,80,80"/></emitter>
</scene>
"""


@pytest.mark.mitsuba
def test_indirect_rays_stop_at_area_lights(gt, tmp_path):
    """A floor under a one-sided ceiling lamp, above which a point light brightly lights a panel's underside:
    the floor's indirect rays that meet the lamp stop there (their first hit's emission is the direct term's),
    as in Mitsuba's `path`; they must not see the bright panel through the lamp (Mitsuba 3.9's
    `hide_emitters` does that: found by review, and this case told the two apart)."""
    path = tmp_path / "lamp.xml"
    path.write_text(_LAMP_ROOM)
    scene = gt.load_scene(path)
    gbuffer, _ = gt.render_views(scene, size=(32, 24), shading=gt.ShadingOptions(
        samples=SHADING.reference_samples, shading="path", path_depth=3))
    camera = gbuffer.camera
    chosen = (gbuffer.valid & ~gbuffer.reflective).ravel()
    directions = camera.view_to_world_directions(camera.view_ray_directions().reshape(-1, 3))[chosen]
    origins = np.broadcast_to(camera.eye, directions.shape)
    reference, reference_se = integrator_estimates(scene.mitsuba, origins, directions,
                                                   {"type": "path", "max_depth": 3},
                                                   repeats=SHADING.reference_samples, seed=11)
    ours = gbuffer.color.reshape(-1, 3)[chosen].astype(np.float64)
    ours_se = gbuffer.color_stderr.reshape(-1, 3)[chosen].astype(np.float64)
    combined = np.sqrt(ours_se**2 + reference_se**2) + 1e-6 * np.abs(reference)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(combined > 0, (ours - reference) / combined, 0.0)
    # Measured 2026-12-17 (32x24, 768 pixels): 100 % within 4 combined standard errors, mean z 0.07; with
    # hide_emitters (the code before the review) 97.8 %, failing the bar.
    assert np.mean(np.all(np.abs(z) <= SHADING.reference_z, axis=-1)) >= SHADING.reference_share
    assert abs(float(np.mean(z))) <= SHADING.reference_mean_z
