"""Billboard capture (the thesis's BBR impostors) with Mitsuba: each selected object rendered once
onto a quad that faces the cubemap probe.

For every texel of a quad (:func:`ssrtruth.billboards.quad_facing`), one ray starts in front of
the object's box on the probe's side and runs along ``-normal``; it is intersected with that
object alone (nothing else hides it, as an impostor is rendered on its own), and the hit is shaded
by the one shading function (:meth:`_Shader.radiance`, shadow rays into the whole scene, as the
cubemap's texels are). The texel keeps the radiance, the coverage and the hit's signed distance
from the quad's plane.

"Alone" is a Mitsuba scene of a group of the selected objects (:func:`_disjoint_groups`): none of
them reaches into the box another one's rays sweep (the quad times its depth), so within that box
a ray can meet its own object only, as if it were alone; a hit beyond it, on another object, is a
miss. One scene and one compiled kernel serve every object of a group, the target shape and the
quad's direction being kernel inputs (``dr.opaque``): a scene of one shape per billboard, as
before, compiled a kernel per billboard and capture (up to 3.5-4 s for the 8 billboards of nave and
table-room). Objects that touch (a table's legs and its top) fall in different groups: the whole
scene, or one holding both, would meet the top at the very distance of a leg's flush end.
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
from .render import ShadingOptions, _as_scene, _numpy3, _ray_flags, _Shader, shape_registry_ids
from .scene import Scene

_log = logging.getLogger("ssrtruth")

__all__ = ["choose_billboards", "capture_billboards", "MAX_RESOLUTION"]

#: Largest texel count per billboard side.
MAX_RESOLUTION = 2048


def _ray_margin(quad) -> float:
    """How far in front of the box (beyond its half-depth) a billboard's rays start."""
    return quad.depth + 1e-3 * max(quad.half_u, quad.half_v, 1e-3)


def _swept_bounds(quad) -> tuple[np.ndarray, np.ndarray]:
    """World bounds of the box a billboard's rays sweep: the quad times [-depth, margin] along its normal."""
    corners = np.array([quad.centre + a * quad.half_u * quad.u + b * quad.half_v * quad.v + c * quad.normal
                        for a in (-1, 1) for b in (-1, 1) for c in (-quad.depth, _ray_margin(quad))])
    pad = 1e-4 * max(1.0, float(np.abs(corners).max()))  # float32 rays: a little room either way
    return corners.min(axis=0) - pad, corners.max(axis=0) + pad


def _disjoint_groups(quads, lo, hi) -> list[list[int]]:
    """Indices of ``quads`` (boxes ``lo``/``hi``, (K, 3)) in groups within which no object's box meets another's
    swept box (:func:`_swept_bounds`); greedy, in order: usually one or two groups."""
    swept = [_swept_bounds(q) for q in quads]

    def meets(a_lo, a_hi, b_lo, b_hi):
        return bool(np.all(a_lo <= b_hi) and np.all(b_lo <= a_hi))

    groups: list[list[int]] = []
    for i in range(len(quads)):
        for group in groups:
            if not any(meets(lo[i], hi[i], *swept[j]) or meets(lo[j], hi[j], *swept[i]) for j in group):
                group.append(i)
                break
        else:
            groups.append([i])
    return groups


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
    indices = [where[name] for name in names]
    quads = [quad_facing(lo[k], hi[k], probe) for k in indices]
    groups = _disjoint_groups(quads, lo[indices], hi[indices])
    registry = shape_registry_ids([shapes[k] for k in indices])
    captured = {}
    for group in groups:
        # The group's objects alone: the same shape objects (their BSDFs and registry ids, so the shader's
        # tables apply). Meshes cannot be intersected outside a scene.
        alone = mi.load_dict({"type": "scene", **{f"billboard_{j}": shapes[indices[j]] for j in group}})
        for j in group:
            quad = quads[j]
            centres = texel_centres(quad, resolution).reshape(-1, 3)
            # Start in front of the box (its half-depth plus a margin) and look back along -normal.
            margin = _ray_margin(quad)
            origins = centres + quad.normal * margin
            origin = mi.Point3f(*(mi.Float(np.ascontiguousarray(origins[:, i], dtype=np.float32)) for i in range(3)))
            ray = mi.Ray3f(origin, mi.Vector3f(*(dr.opaque(mi.Float, float(-c)) for c in quad.normal)))
            si = alone.ray_intersect(ray, ray_flags=_ray_flags(mi), coherent=True)
            # Another object of the group can only be met beyond this one's swept box: a miss.
            valid = si.is_valid() & (dr.reinterpret_array(mi.UInt32, si.shape) == dr.opaque(mi.UInt32, registry[j]))
            shader = _Shader(scene, materials, shading, origins.shape[0])
            radiance, _ = shader.radiance(si, valid)
            radiance = dr.select(valid, radiance, mi.Color3f(0.0))
            dr.eval(radiance, si.t, valid)
            hit = valid.numpy().astype(bool)
            # Signed distance from the plane, positive towards the probe: margin minus the distance travelled.
            offset = np.where(hit, margin - si.t.numpy().astype(np.float64), 0.0)
            captured[j] = (_numpy3(radiance).reshape(resolution, resolution, 3),
                           hit.reshape(resolution, resolution).astype(np.float32),
                           offset.reshape(resolution, resolution).astype(np.float32))
            del origin, ray, si, valid, radiance, shader
        del alone
    frames = quads
    colors, alphas, offsets = ([captured[j][part] for j in range(len(names))] for part in range(3))
    dr.flush_malloc_cache()
    result = Billboards(shapes=tuple(names), centre=[q.centre for q in frames], u=[q.u for q in frames],
                        v=[q.v for q in frames], normal=[q.normal for q in frames],
                        half_size=[(q.half_u, q.half_v) for q in frames], depth=[q.depth for q in frames],
                        color=np.stack(colors), alpha=np.stack(alphas), offset=np.stack(offsets), probe=probe)
    _log.info(f"captured {len(names)} billboard(s) at {resolution}x{resolution} texels in "
              f"{time.perf_counter() - t0:.2f} s ({len(groups)} group(s) of objects apart): {', '.join(names)}")
    return result
