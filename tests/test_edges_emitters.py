"""``ssrtruth raster`` on every kind of emitter a Mitsuba scene can hold (issue 12, item 8).

Each scene either rasterizes (exit 0, the expected files) or, for what the
rasterizer only shows and does not light with, says so in one warning line;
never a traceback.
"""

from __future__ import annotations

import numpy as np
import pytest

from test_cli_errors import run_cli

SENSOR = """
  <sensor type="perspective" id="front">
    <float name="fov" value="45"/><string name="fov_axis" value="y"/>
    <transform name="to_world"><lookat origin="0,2,6" target="0,0.5,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="18"/></film>
  </sensor>
  <shape type="rectangle" id="floor"><transform name="to_world"><rotate x="1" angle="-90"/><scale value="10"/></transform>
    <bsdf type="conductor"><string name="material" value="none"/></bsdf></shape>
  <shape type="sphere" id="ball"><point name="center" x="0" y="1" z="0"/><float name="radius" value="0.8"/>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.8,0.2,0.2"/></bsdf></shape>"""

EMITTERS = {
    "point": '<emitter type="point"><point name="position" x="2" y="4" z="3"/><rgb name="intensity" value="20"/></emitter>',
    "spot": '<emitter type="spot"><transform name="to_world"><lookat origin="0,4,3" target="0,0,0"/></transform>'
            '<rgb name="intensity" value="30"/></emitter>',
    "directional": '<emitter type="directional"><vector name="direction" x="0" y="-1" z="-0.5"/>'
                   '<rgb name="irradiance" value="2"/></emitter>',
    "area": '<shape type="sphere" id="lamp"><point name="center" x="2" y="3" z="1"/><float name="radius" value="0.3"/>'
            '<emitter type="area"><rgb name="radiance" value="10"/></emitter></shape>',
    "constant": '<emitter type="constant"><rgb name="radiance" value="0.3,0.5,0.9"/></emitter>',
    "envmap": '<emitter type="envmap"><string name="filename" value="{envmap}"/></emitter>',
    "none": "",
}

#: What the rasterizer says about emitters it shows but does not light with.
WARNINGS = {"area": "area light", "constant": "environment", "envmap": "environment"}


def _envmap(folder):
    from ssrtruth.exr import write_exr

    path = folder / "sky.exr"
    h, w = 16, 32
    sky = np.zeros((h, w), np.float32) + np.linspace(0.2, 1.0, h, dtype=np.float32)[:, None]
    write_exr(path, {"R": sky, "G": sky, "B": sky * 1.5})
    return path


@pytest.mark.slow  # one raster pipeline per emitter kind
@pytest.mark.mitsuba
@pytest.mark.parametrize("kind", list(EMITTERS))
def test_raster_on_every_emitter_kind(kind, gl_context, capsys, tmp_path):
    from ssrtruth import exr
    from ssrtruth.outputs import raster_files

    emitter = EMITTERS[kind].format(envmap=_envmap(tmp_path).as_posix()) if kind == "envmap" else EMITTERS[kind]
    scene = tmp_path / f"{kind}.xml"
    scene.write_text(f'<scene version="3.0.0">{SENSOR}\n  {emitter}\n</scene>\n')
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "raster", scene, "--size", "32x18", "--frames", "1", "--method", "screen",
                           "-o", out)
    assert "Traceback" not in err
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == sorted([*raster_files(["screen"]), "manifest.json"])
    gbuffer, _ = exr.load_gbuffer(out / "raster-gbuffer.exr")
    assert gbuffer.valid.any()
    if kind in WARNINGS:
        lines = [ln for ln in err.splitlines() if WARNINGS[kind] in ln]
        assert lines, err


@pytest.mark.mitsuba
def test_environment_faces_of_a_constant_emitter_is_its_radiance_everywhere(tmp_path):
    from ssrtruth.gt import load_scene
    from ssrtruth.gt.drawables import environment_faces

    path = tmp_path / "c.xml"
    path.write_text(f'<scene version="3.0.0">{SENSOR}\n  {EMITTERS["constant"]}\n</scene>\n')
    faces = environment_faces(load_scene(path).mitsuba.environment(), 8)
    assert faces.shape == (6, 8, 8, 3)
    np.testing.assert_allclose(faces.reshape(-1, 3), np.broadcast_to([0.3, 0.5, 0.9], (6 * 64, 3)), rtol=1e-5)
