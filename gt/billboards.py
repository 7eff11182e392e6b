"""Billboard capture (the thesis's BBR impostors) with Mitsuba: each selected object rendered once
onto a quad that faces the cubemap probe.

For every texel of a quad (:func:`ssrtruth.billboards.quad_facing`), one ray starts in front of
the object's box on the probe's side and runs along ``-normal``; it is intersected with that
object alone (a Mitsuba scene holding that one shape: nothing else hides it, as an impostor is
rendered on its own), and the hit is shaded by the one shading function (:meth:`_Shader.radiance`,
shadow rays into the whole scene, as the cubemap's texels are). The texel keeps the radiance, the
coverage and the hit's signed distance from the quad's plane.
"""

from __future__ import annotations

import logging
import time
from typing import Sequence

import numpy as np

from ssrtruth.billboards import (DEFAULT_COUNT, DEFAULT_RESOLUTION, Billboards, quad_facing, select_billboards,
                                 texel_centres)
from ssrtruth.exceptions import InputError

from .materials import shape_materials
from .render import ShadingOptions, _as_scene, _numpy3, _ray_flags, _Shader
from .scene import Scene

_log = logging.getLogger("ssrtruth")

__all__ = ["choose_billboards", "capture_billboards", "MAX_RESOLUTION"]

#: Largest texel count per billboard side.
MAX_RESOLUTION = 2048


def _boxes(scene: Scene):
    shapes = scene.mitsuba.shapes()
    lo = np.array([np.array(s.bbox().min, dtype=np.float64) for s in shapes]).reshape(-1, 3)
    hi = np.array([np.array(s.bbox().max, dtype=np.float64) for s in shapes]).reshape(-1, 3)
    return shapes, lo, hi


def choose_billboards(scene: Scene | str, billboards=None, *, mirror: Sequence[str] | None = None, probe=None,
                      count: int = DEFAULT_COUNT) -> list[str]:
    """The shape names :func:`ssrtruth.billboards.select_billboards` picks in ``scene``.

    ``billboards``: None (the default rule), ``"none"``, or shape names / globs. ``mirror`` as
    :func:`ssrtruth.gt.render`: shapes made mirrors are reflective, so never billboards. ``probe``:
    the cubemap's probe (default :func:`ssrtruth.gt.default_probe`).
    """
    scene = _as_scene(scene)
    shapes, lo, hi = _boxes(scene)
    materials = shape_materials(shapes, scene.shape_names, list(mirror or ()) + list(scene.mirror))
    if probe is None and billboards is None:
        from .render import default_probe

        probe = default_probe(scene, materials)[0]
    return select_billboards(billboards, list(scene.shape_names), lo, hi, [m.reflective for m in materials],
                             probe=probe, count=count)


def check_resolution(resolution) -> int:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) \
            or not 1 <= int(resolution) <= MAX_RESOLUTION:
        raise InputError.for_parameter("billboard_resolution", resolution,
                                       f"must be an integer between 1 and {MAX_RESOLUTION}")
    return int(resolution)


def capture_billboards(scene: Scene | str, names: Sequence[str], *, probe, resolution: int = DEFAULT_RESOLUTION,
                       mirror: Sequence[str] | None = None, shading: ShadingOptions | None = None) -> Billboards | None:
    """Capture the shapes ``names`` (from :func:`choose_billboards`) as billboards facing ``probe``.

    Parameters
    ----------
    scene : Scene or str
    names : sequence of str
        Shape names; empty: no billboards (returns None).
    probe : (3,) array_like
        The cubemap's probe (``Cubemap.probe``), world space.
    resolution : int
        Texels along each side of every billboard, 1-2048.
    mirror, shading
        As :func:`ssrtruth.gt.render`.

    Returns
    -------
    Billboards or None
    """
    import drjit as dr
    import mitsuba as mi

    resolution = check_resolution(resolution)
    if not names:
        return None
    scene = _as_scene(scene)
    shading = shading or ShadingOptions()
    shapes, lo, hi = _boxes(scene)
    materials = shape_materials(shapes, scene.shape_names, list(mirror or ()) + list(scene.mirror))
    where = {name: k for k, name in enumerate(scene.shape_names)}
    unknown = [n for n in names if n not in where]
    if unknown:
        raise InputError.for_parameter("billboards", unknown[0], "is not a shape of the scene")
    probe = np.asarray(probe, dtype=np.float64).reshape(3)
    t0 = time.perf_counter()
    frames, colors, alphas, offsets = [], [], [], []
    for name in names:
        k = where[name]
        # The object on its own: a scene holding that one shape (the same object: its BSDF and
        # registry id, so the shader's tables apply). Meshes cannot be intersected outside a scene.
        alone = mi.load_dict({"type": "scene", "target": shapes[k]})
        quad = quad_facing(lo[k], hi[k], probe)
        centres = texel_centres(quad, resolution).reshape(-1, 3)
        # Start in front of the box (its half-depth plus a margin) and look back along -normal.
        margin = quad.depth + 1e-3 * max(quad.half_u, quad.half_v, 1e-3)
        origins = centres + quad.normal * margin
        ray = mi.Ray3f(mi.Point3f(*(mi.Float(np.ascontiguousarray(origins[:, i], dtype=np.float32)) for i in range(3))),
                       mi.Vector3f(*(float(-c) for c in quad.normal)))
        si = alone.ray_intersect(ray, ray_flags=_ray_flags(mi), coherent=True)
        valid = si.is_valid()
        shader = _Shader(scene, materials, shading, origins.shape[0])
        radiance, _ = shader.radiance(si, valid)
        radiance = dr.select(valid, radiance, mi.Color3f(0.0))
        dr.eval(radiance, si.t, valid)
        hit = valid.numpy().astype(bool)
        # Signed distance from the plane, positive towards the probe: margin minus the distance travelled.
        offset = np.where(hit, margin - si.t.numpy().astype(np.float64), 0.0)
        frames.append(quad)
        colors.append(_numpy3(radiance).reshape(resolution, resolution, 3))
        alphas.append(hit.reshape(resolution, resolution).astype(np.float32))
        offsets.append(offset.reshape(resolution, resolution).astype(np.float32))
        del ray, si, valid, radiance, shader, alone
    dr.flush_malloc_cache()
    result = Billboards(shapes=tuple(names), centre=[q.centre for q in frames], u=[q.u for q in frames],
                        v=[q.v for q in frames], normal=[q.normal for q in frames],
                        half_size=[(q.half_u, q.half_v) for q in frames], depth=[q.depth for q in frames],
                        color=np.stack(colors), alpha=np.stack(alphas), offset=np.stack(offsets), probe=probe)
    _log.info(f"captured {len(names)} billboard(s) at {resolution}x{resolution} texels in "
              f"{time.perf_counter() - t0:.2f} s: {', '.join(names)}")
    return result
