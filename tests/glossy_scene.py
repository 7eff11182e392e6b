"""The glossy truth's test scenes (tests only): the noise scene's room with a rough-conductor floor.

``write_glossy_scene(folder, alpha, lighting)``: the diffuse room, spheres and box of
:data:`material_scene.NOISE_XML` over a GGX ``roughconductor`` floor (gold, so the channels differ) of
roughness ``alpha``, lit by one point light (``"point"``: exact shading) or by the envmap sky of the noise
scene (``"envmap"``: Monte Carlo, with the environment lighting surfaces). Every other surface is diffuse,
so the light paths of the glossy truth are eye -> floor -> diffuse surface -> light (or sky), plus
eye -> floor -> sky: what Mitsuba's ``path`` integrator with ``max_depth`` 3 traces.
"""

from __future__ import annotations

from pathlib import Path

from material_scene import NOISE_LIGHTING, NOISE_XML, sky

MIRROR_FLOOR = '<bsdf type="conductor"><string name="material" value="none"/></bsdf>'
ROUGH_FLOOR = ('<bsdf type="roughconductor"><string name="material" value="Au"/>'
               '<string name="distribution" value="ggx"/><float name="alpha" value="{alpha}"/></bsdf>')
LIGHTING = {
    "point": '  <emitter type="point"><point name="position" x="1.2" y="2.6" z="1.8"/>'
             '<rgb name="intensity" value="9,8.5,8"/></emitter>',
    "envmap": NOISE_LIGHTING["envmap"],
}


def write_glossy_scene(folder: Path, alpha: float, lighting: str = "point") -> Path:
    """The room over a rough-gold floor of roughness ``alpha``, lit by ``LIGHTING[lighting]``; its path."""
    folder = Path(folder)
    assert NOISE_XML.count(MIRROR_FLOOR) == 1
    if lighting == "envmap":
        import mitsuba as mi

        mi.Bitmap(sky()).write(str(folder / "sky.exr"))
    path = folder / f"glossy-{lighting}-{alpha:g}.xml"
    text = NOISE_XML.replace(MIRROR_FLOOR, ROUGH_FLOOR.format(alpha=alpha))
    path.write_text(text.format(lighting=LIGHTING[lighting]))
    return path
