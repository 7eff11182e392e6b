"""Tiny Mitsuba XML scenes written by tests (bad-input cases and quick checks)."""

from __future__ import annotations

from pathlib import Path

SENSOR = """
  <sensor type="perspective" id="{view}">
    <float name="fov" value="45"/><string name="fov_axis" value="y"/>
    <float name="near_clip" value="{near}"/><float name="far_clip" value="{far}"/>
    <transform name="to_world"><lookat origin="0,2,6" target="0,0.5,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="36"/></film>
  </sensor>"""

FLOOR_MIRROR = """
  <shape type="rectangle" id="floor"><transform name="to_world"><rotate x="1" angle="-90"/><scale value="10"/></transform>
    <bsdf type="conductor"><string name="material" value="none"/></bsdf></shape>"""

FLOOR_DIFFUSE = """
  <shape type="rectangle" id="floor"><transform name="to_world"><rotate x="1" angle="-90"/><scale value="10"/></transform>
    <bsdf type="diffuse"/></shape>"""

BALL = """
  <shape type="sphere" id="ball"><point name="center" x="0" y="1" z="0"/><float name="radius" value="0.8"/>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.8,0.2,0.2"/></bsdf></shape>
  <emitter type="point"><point name="position" x="2" y="4" z="3"/><rgb name="intensity" value="20"/></emitter>
  <emitter type="constant"><rgb name="radiance" value="0.3,0.5,0.9"/></emitter>"""


def write_scene(folder: Path, name: str = "scene.xml", *, floor: str = FLOOR_MIRROR, near: float = 0.1,
                far: float = 100.0, view: str = "front", sensor: bool = True) -> Path:
    body = (SENSOR.format(view=view, near=near, far=far) if sensor else "") + floor + BALL
    path = Path(folder) / name
    path.write_text(f'<scene version="3.0.0">{body}\n</scene>\n')
    return path


def write_cylinder_scene(folder: Path) -> Path:
    """A conductor cylinder (``pillar``): a shape Mitsuba intersects analytically
    and the rasterizer does not draw."""
    path = folder / "cylinder.xml"
    path.write_text("""<scene version="3.0.0">
      <sensor type="perspective" id="v"><transform name="to_world"><lookat origin="0,0,5" target="0,0,0" up="0,1,0"/></transform>
        <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="24"/></film></sensor>
      <shape type="cylinder" id="pillar"><bsdf type="conductor"/></shape>
      <emitter type="point"><point name="position" x="0" y="3" z="3"/></emitter>
    </scene>""")
    return path
