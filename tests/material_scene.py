"""Small Mitsuba XML scenes written into a test's tmp_path.

``write_material_scene``: the materials users' scenes have (a bitmap texture,
twosided, roughconductor, roughplastic, dielectric), two sensors and
``$param`` defaults. ``write_noise_scene``: diffuse objects over a mirror floor
lit by one non-delta emitter (an area light, a constant or an envmap), where
the shading is Monte Carlo. ``write_area_lit``: a bundled scene with its point
lights turned into small spherical area lights of the same power.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: Roughness (alpha) of the floor (roughconductor) and of the ball (roughplastic), via $params.
FLOOR_ALPHA = 0.15
BALL_ALPHA = 0.3

XML = """<scene version="3.0.0">
  <default name="floor_alpha" value="{floor_alpha}"/>
  <default name="ball_alpha" value="{ball_alpha}"/>
  <default name="texture" value="stripes.png"/>
  <default name="width" value="64"/>
  <sensor type="perspective" id="front">
    <float name="fov" value="45"/><string name="fov_axis" value="y"/>
    <transform name="to_world"><lookat origin="0,2.5,6" target="0,0.6,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="$width"/><integer name="height" value="36"/></film>
  </sensor>
  <sensor type="perspective" id="side">
    <float name="fov" value="50"/><string name="fov_axis" value="y"/>
    <transform name="to_world"><lookat origin="5,2,2" target="0,0.6,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="$width"/><integer name="height" value="36"/></film>
  </sensor>
  <shape type="rectangle" id="floor">
    <transform name="to_world"><rotate x="1" angle="-90"/><scale value="6"/></transform>
    <bsdf type="roughconductor"><float name="alpha" value="$floor_alpha"/><string name="material" value="Al"/></bsdf>
  </shape>
  <shape type="sphere" id="ball">
    <point name="center" x="-0.9" y="0.8" z="0"/><float name="radius" value="0.8"/>
    <bsdf type="twosided"><bsdf type="roughplastic"><float name="alpha" value="$ball_alpha"/>
      <texture type="bitmap" name="diffuse_reflectance"><string name="filename" value="$texture"/></texture>
    </bsdf></bsdf>
  </shape>
  <shape type="sphere" id="glass">
    <point name="center" x="1.0" y="0.6" z="0.4"/><float name="radius" value="0.6"/>
    <bsdf type="dielectric"><float name="int_ior" value="1.5"/></bsdf>
  </shape>
  <shape type="cube" id="block">
    <transform name="to_world"><scale value="0.4"/><translate x="0.2" y="0.4" z="-1.5"/></transform>
    <bsdf type="twosided"><bsdf type="diffuse"><rgb name="reflectance" value="0.2,0.6,0.3"/></bsdf></bsdf>
  </shape>
  <emitter type="point"><point name="position" x="2" y="5" z="4"/><rgb name="intensity" value="40"/></emitter>
  <emitter type="constant"><rgb name="radiance" value="0.3,0.4,0.6"/></emitter>
</scene>
"""


def stripes(width: int = 16, height: int = 8) -> np.ndarray:
    """(height, width, 3) uint8 vertical stripes, dark and light, four texels wide."""
    image = np.zeros((height, width, 3), np.uint8)
    image[:, (np.arange(width) // 4) % 2 == 0] = (230, 200, 40)
    image[:, (np.arange(width) // 4) % 2 == 1] = (20, 40, 200)
    return image


def write_material_scene(folder: Path) -> Path:
    from PIL import Image

    folder = Path(folder)
    Image.fromarray(stripes()).save(folder / "stripes.png")
    path = folder / "materials.xml"
    path.write_text(XML.format(floor_alpha=FLOOR_ALPHA, ball_alpha=BALL_ALPHA))
    return path


#: The noise scene: a diffuse room corner (back wall, left wall), two diffuse
#: spheres and a box over a perfect-mirror floor, so that mirror rays hit
#: diffuse surfaces. Every BSDF but the floor's is diffuse, whose shading is
#: exactly what Mitsuba's ``direct`` integrator computes.
NOISE_XML = """<scene version="3.0.0">
  <sensor type="perspective" id="front">
    <float name="fov" value="50"/><string name="fov_axis" value="y"/>
    <float name="near_clip" value="0.05"/><float name="far_clip" value="50"/>
    <transform name="to_world"><lookat origin="0.3,1.4,5" target="0,0.6,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="96"/><integer name="height" value="54"/></film>
  </sensor>
  <shape type="rectangle" id="floor">
    <transform name="to_world"><rotate x="1" angle="-90"/><scale value="3"/></transform>
    <bsdf type="conductor"><string name="material" value="none"/></bsdf>
  </shape>
  <shape type="rectangle" id="back">
    <transform name="to_world"><scale value="3"/><translate z="-2"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.7,0.7,0.6"/></bsdf>
  </shape>
  <shape type="rectangle" id="left">
    <transform name="to_world"><scale value="3"/><rotate y="1" angle="90"/><translate x="-2.2"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.7,0.2,0.15"/></bsdf>
  </shape>
  <shape type="sphere" id="ball">
    <point name="center" x="-0.6" y="0.6" z="0"/><float name="radius" value="0.6"/>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.2,0.5,0.8"/></bsdf>
  </shape>
  <shape type="sphere" id="small">
    <point name="center" x="0.9" y="0.35" z="0.6"/><float name="radius" value="0.35"/>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.8,0.8,0.8"/></bsdf>
  </shape>
  <shape type="cube" id="box">
    <transform name="to_world">
      <scale value="0.4"/><rotate y="1" angle="30"/><translate x="0.8" y="0.4" z="-1.2"/>
    </transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.3,0.7,0.3"/></bsdf>
  </shape>
{lighting}
</scene>
"""

#: The non-delta emitters of the noise scene. ``area``: a 2 m x 1.2 m
#: ceiling panel facing down (the shadows of the spheres have penumbras);
#: ``constant``: a uniform sky; ``envmap``: a sky with a bright patch
#: (``sky.exr``, written beside the scene), importance-sampled by Mitsuba.
NOISE_LIGHTING = {
    "area": """  <shape type="rectangle" id="panel">
    <transform name="to_world">
      <scale x="1.0" y="0.6"/><rotate x="1" angle="90"/><translate x="0.3" y="2.0" z="0"/>
    </transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
    <emitter type="area"><rgb name="radiance" value="6,5.5,5"/></emitter>
  </shape>""",
    "constant": """  <emitter type="constant"><rgb name="radiance" value="0.8,0.9,1.0"/></emitter>""",
    "envmap": """  <emitter type="envmap"><string name="filename" value="sky.exr"/></emitter>""",
}


def sky(width: int = 64, height: int = 32) -> np.ndarray:
    """(height, width, 3) float32 equirectangular sky: a blue gradient and a bright warm patch."""
    v = (np.arange(height) + 0.5) / height
    u = (np.arange(width) + 0.5) / width
    uu, vv = np.meshgrid(u, v)
    image = np.stack([0.3 + 0.4 * vv, 0.4 + 0.4 * vv, 0.9 - 0.2 * vv], axis=-1)
    patch = np.exp(-(((uu - 0.3) / 0.06) ** 2 + ((vv - 0.3) / 0.08) ** 2))
    image += patch[..., None] * np.array([20.0, 17.0, 12.0])
    return image.astype(np.float32)


def write_noise_scene(folder: Path, lighting: str = "area") -> Path:
    """The noise scene lit by ``NOISE_LIGHTING[lighting]``; its path."""
    folder = Path(folder)
    if lighting == "envmap":
        import mitsuba as mi

        mi.Bitmap(sky()).write(str(folder / "sky.exr"))
    path = folder / f"noise-{lighting}.xml"
    path.write_text(NOISE_XML.format(lighting=NOISE_LIGHTING[lighting]))
    return path


def write_area_lit(scene_file: Path, folder: Path, radius: float = 0.15) -> Path:
    """A copy of a Mitsuba XML scene whose point lights are spherical area lights.

    Each ``<emitter type="point">`` with intensity ``I`` (W/sr) becomes a sphere
    of ``radius`` at its position emitting ``L = I / (pi r^2)``: the same power
    (``4 pi I = L pi 4 pi r^2``) and, far from it, the same irradiance. The
    spheres are black (they reflect nothing). Other emitters (directional
    suns, the sky) stay; relative file names are made absolute.
    """
    import re

    scene_file = Path(scene_file)
    text = scene_file.read_text()
    pattern = re.compile(r'<emitter type="point"( id="[^"]*")?>\s*<point name="position" value="([^"]+)"/>\s*'
                         r'<rgb name="intensity" value="([^"]+)"/>\s*</emitter>')

    def sphere(match) -> str:
        position = [float(v) for v in match.group(2).split(",")]
        radiance = [float(v) / (np.pi * radius**2) for v in match.group(3).split(",")]
        name = match.group(1) or ""
        return (f'<shape type="sphere"{name}><point name="center" x="{position[0]}" y="{position[1]}" '
                f'z="{position[2]}"/><float name="radius" value="{radius}"/>'
                f'<bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>'
                f'<emitter type="area"><rgb name="radiance" value="{", ".join(f"{r:.6g}" for r in radiance)}"/>'
                f'</emitter></shape>')

    text, count = pattern.subn(sphere, text)
    if count == 0:
        raise ValueError(f"{scene_file}: no point emitter in the expected form")
    base = scene_file.parent
    text = re.sub(r'(name="filename" value=")([^"/][^"]*)"', lambda m: f'{m.group(1)}{base / m.group(2)}"', text)
    out = Path(folder) / f"{scene_file.stem}-area.xml"
    out.write_text(text)
    return out
