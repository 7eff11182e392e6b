"""Extra G-buffer depth layers from Mitsuba: the back-face depth and a second layer.

Both continue each pixel's primary ray (the G-buffer's own, from the near
plane through the pixel centre) past its first hit, one intersection at a time:

- ``back_depth``: the linear depth of the first *back-facing* hit behind the
  visible surface (geometric normal along the ray), what a back-face depth
  pass holds (Babylon.js PR #12728, three.js PR #21539); per-pixel thickness is
  ``back_depth - linear_depth``;
- the second layer: the first *front-facing* hit behind the visible surface
  (a depth peel with back faces culled, so that the far side of a closed
  object is skipped: McGuire & Mara 2014's second layer), its linear depth,
  view-space shading normal, and colour from the project's one shading
  function (:meth:`ssrtruth.gt.render._Shader.radiance`, base part only on
  reflective surfaces, as ``GBuffer.color``).

Hits beyond the camera's far plane count as none (+inf), as in a depth buffer.
After :data:`MAX_PEELS` intersections a pixel stops looking (none found).
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import Sequence

import numpy as np

from ssrtruth.buffers import GBuffer

from .materials import shape_materials
from .render import ShadingOptions, _as_scene, _facing, _KernelCamera, _ray_flags, _Shader

_log = logging.getLogger("ssrtruth")

__all__ = ["add_layers", "MAX_PEELS", "LAYER_CHOICES"]

#: Most intersections past the first hit per pixel (each a front or back face of what the ray crosses).
MAX_PEELS = 16
#: ``layers`` values of :func:`add_layers` (and ``--layers`` of render/run): 1 adds nothing, 2 adds both layers.
LAYER_CHOICES = (1, 2)


def add_layers(scene, gbuffer: GBuffer, *, back_depth: bool = True, second_layer: bool = True,
               mirror: Sequence[str] | None = None, shading: ShadingOptions | None = None,
               camera_as_input: bool = False) -> GBuffer:
    """``gbuffer`` with its back-face depth and/or second layer rendered (Mitsuba).

    Parameters
    ----------
    scene : Scene or str
        The scene ``gbuffer`` was rendered from (same view and size: its camera is used).
    gbuffer : GBuffer
        From :func:`ssrtruth.gt.render` of ``scene``.
    back_depth : bool
        Fill ``GBuffer.back_depth`` ((H, W) float32, +inf where no back face lies behind).
    second_layer : bool
        Fill ``second_depth`` (+inf where none), ``second_normal``, ``second_color`` and ``second_valid``.
    mirror, shading
        As given to :func:`ssrtruth.gt.render` (the second layer's colour uses the same shading).
    camera_as_input : bool
        The camera's numbers as kernel inputs (``dr.opaque``), as
        :func:`ssrtruth.gt.render_views` takes them for camera paths: the peel's
        kernels compile once for every pose. The outputs are the same bit for bit.

    Returns
    -------
    GBuffer
        A copy with the layers asked for; ``gbuffer`` itself where neither is.
    """
    import drjit as dr
    import mitsuba as mi

    if not (back_depth or second_layer):
        return gbuffer
    scene = _as_scene(scene)
    shading = shading or ShadingOptions()
    camera = gbuffer.camera
    h, w = camera.height, camera.width
    n = w * h
    t0 = time.perf_counter()

    # A camera path's poses as kernel inputs (one compiled kernel per peel step), a single view's as literals.
    kernel = _KernelCamera(dr, mi.Float, camera) if camera_as_input else camera
    # The G-buffer's pixel rays (gt/render.py render_views), from the near plane.
    pixel = dr.arange(mi.UInt32, n)
    dir_view = mi.Vector3f(*kernel.ray_direction(mi.Float(pixel % w) + 0.5, mi.Float(pixel // w) + 0.5))
    world_dir = mi.Vector3f(*kernel.rotate_to_world(dir_view.x, dir_view.y, dir_view.z))
    eye = mi.Point3f(*(kernel.eye if camera_as_input else (float(v) for v in camera.eye)))
    ray = mi.Ray3f(eye + world_dir * (kernel.near / -dir_view.z), world_dir)
    valid = mi.Bool(np.ascontiguousarray(gbuffer.valid.ravel()))
    first = scene.mitsuba.ray_intersect(ray, ray_flags=mi.RayFlags.Minimal, coherent=True, active=valid)
    active = valid & first.is_valid()
    origin = first.spawn_ray(world_dir).o

    inf = float("inf")
    back = dr.full(mi.Float, inf, n)
    back_done = ~active | (not back_depth)
    second_done = ~active | (not second_layer)
    second_found = dr.zeros(mi.Bool, n)
    second_origin = mi.Point3f(origin)
    dr.eval(origin, back, back_done, second_done, active)
    for _ in range(MAX_PEELS):
        need = active & ~(back_done & second_done)
        if not dr.any(need):
            break
        step = mi.Ray3f(origin, world_dir)
        si = scene.mitsuba.ray_intersect(step, ray_flags=mi.RayFlags.Minimal, coherent=True, active=need)
        hit = need & si.is_valid()
        z = kernel.point_to_view(si.p.x, si.p.y, si.p.z)[2]
        hit &= -z <= kernel.far  # beyond the far plane: not in a depth buffer
        faces_away = dr.dot(si.n, world_dir) > 0
        new_back = hit & faces_away & ~back_done
        back = dr.select(new_back, -z, back)
        new_second = hit & ~faces_away & ~second_done
        second_origin = dr.select(new_second, step.o, second_origin)
        second_found |= new_second
        back_done |= new_back | ~hit
        second_done |= new_second | ~hit
        active &= hit
        origin = dr.select(hit, si.spawn_ray(world_dir).o, origin)
        dr.eval(origin, back, back_done, second_done, second_found, second_origin, active)

    fields = {}
    if back_depth:
        fields["back_depth"] = back.numpy().astype(np.float32).reshape(h, w)
    if second_layer:
        fields.update(_second_layer(scene, kernel, gbuffer, second_origin, world_dir, second_found, mirror,
                                    shading))
    _log.info(f"depth layers ({', '.join(fields)}) in {time.perf_counter() - t0:.2f} s")
    del ray, first, origin, second_origin, world_dir, valid
    dr.flush_malloc_cache()
    return replace(gbuffer, **fields)


def _second_layer(scene, camera, gbuffer, origin, direction, found, mirror, shading) -> dict:
    """Depth, normal, colour and mask of the second layer: the hit of the ray from ``origin`` (the segment
    that found it) along ``direction``, shaded by the one shading function. ``camera``: a
    :class:`~ssrtruth.camera.Camera` or its kernel-input form (``_KernelCamera``)."""
    import drjit as dr
    import mitsuba as mi

    h, w = camera.height, camera.width
    mirror = list(mirror or ()) + list(scene.mirror)
    materials = shape_materials(scene.mitsuba.shapes(), scene.shape_names, mirror)
    shader = _Shader(scene, materials, shading, w * h)
    ray = mi.Ray3f(origin, direction)
    si = scene.mitsuba.ray_intersect(ray, ray_flags=_ray_flags(mi), coherent=True, active=found)
    found = found & si.is_valid()
    zero3 = mi.Color3f(0.0)
    p_view = mi.Vector3f(*camera.point_to_view(si.p.x, si.p.y, si.p.z))
    n_world = _facing(dr, si, -direction)
    normal = dr.select(found, mi.Vector3f(*camera.rotate_to_view(n_world.x, n_world.y, n_world.z)), zero3)
    color, _ = shader.radiance(si, found)
    color = dr.select(found, color, zero3)
    depth = dr.select(found, -p_view.z, dr.inf)
    flat = {"second_normal": dr.ravel(normal, order="F"), "second_color": dr.ravel(color, order="F")}
    dr.eval(*flat.values(), depth, found)
    out = {key: np.array(value.numpy(), dtype=np.float32).reshape(h, w, 3) for key, value in flat.items()}
    out["second_depth"] = np.array(depth.numpy(), dtype=np.float32).reshape(h, w)
    out["second_valid"] = np.array(found.numpy(), dtype=bool).reshape(h, w)
    return out
