"""A small Mitsuba XML scene with the materials users' scenes have: a bitmap
texture, twosided, roughconductor, roughplastic, dielectric, two sensors and
``$param`` defaults. Written into a test's tmp_path."""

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
