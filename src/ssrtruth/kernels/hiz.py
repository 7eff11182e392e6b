"""The ``hiz`` march in Dr.Jit: hierarchical traversal of a min-depth pyramid
(AMD FidelityFX SSSR's ``FFX_SSSR_HierarchicalRaymarch``, Uludag 2014).

The ray is the ``screen`` method's screen segment with ``1 / z`` linear along
it. Each iteration reads one texel of the pyramid at the current level: in
front of the cell's minimum, the ray skips to the cell's exit (or to where it
reaches that minimum) and ascends; behind it, it descends; at mip 0 the
thickness test decides a hit. Specified step by step in
:mod:`ssrtruth.ssr_params`; the pyramid is
:func:`ssrtruth.kernels.pyramid.min_depth_pyramid`. One symbolic
``dr.while_loop``; parameters enter through ``dr.opaque`` (and the pyramid as
data), so new values reuse the compiled kernel.
"""

from __future__ import annotations

import numpy as np

from ssrtruth.buffers import GBuffer
from ssrtruth.ssr_params import HIZ_CROSS_EPSILON, SSRParams
from ssrtruth.vocabulary import EndReason

from . import DepthLayers, empty_outputs, hit_outputs, occluding_depth, ray_setup
from .pyramid import flatten_pyramid, min_depth_pyramid

__all__ = ["march"]


def march(gbuffer: GBuffer, params: SSRParams, *, method: str = "hiz") -> dict:
    """Trace the reflective pixels with the ``hiz`` march.

    Parameters
    ----------
    gbuffer : GBuffer
    params : SSRParams
        Resolved for the G-buffer's camera (``hiz_levels``, ``max_steps`` set).
    method : {"hiz"}

    Returns
    -------
    dict
        Flat numpy arrays of :data:`ssrtruth.kernels.OUTPUTS`; ``march_steps``
        counts depth reads at any level, ``refine_steps`` is 0.
    """
    import drjit as dr

    from ssrtruth import backend

    if method != "hiz":
        raise ValueError(f"method {method!r}: this kernel runs 'hiz' only")
    xp = backend.array_module()
    Float, UInt32, Bool = xp.Float, xp.UInt32, xp.Bool
    camera = gbuffer.camera
    w, h = camera.width, camera.height
    layers = DepthLayers.of(xp, dr, gbuffer, params)
    ray = ray_setup(xp, dr, gbuffer, params)
    if ray is None:
        return empty_outputs(w * h)
    levels = int(params.hiz_levels)
    # Linear depth for the traversal whatever `depth` says (see the specification).
    linear = np.where(gbuffer.valid, gbuffer.linear_depth, np.inf).astype(np.float32)
    values, offsets, widths = flatten_pyramid(min_depth_pyramid(linear, levels=levels))
    pyramid = Float(values)
    level_offset, level_width = UInt32(offsets), UInt32(widths)
    cell_size = Float(np.exp2(np.arange(levels)).astype(np.float32))
    cell_inverse = Float(np.exp2(-np.arange(levels)).astype(np.float32))
    ndc = params.depth == "ndc"
    if ndc:
        window = occluding_depth(xp, gbuffer, "ndc")

    p, end, usable = ray.origin, ray.end, ray.usable
    max_steps = dr.opaque(UInt32, params.max_steps)
    top_level = dr.opaque(UInt32, levels - 1)
    epsilon = dr.opaque(Float, HIZ_CROSS_EPSILON)
    min_distance2 = dr.opaque(Float, params.min_hit_distance ** 2)

    # The screen method's segment.
    x0, y0, x1, y1, k0, k1 = ray.x0, ray.y0, ray.x1, ray.y1, ray.k0, ray.k1
    dx, dy, dk = x1 - x0, y1 - y0, k1 - k0
    # Which far edge of a cell the ray leaves by, and the overshoot past it.
    step_x, step_y = dr.select(dx >= 0, 1.0, 0.0), dr.select(dy >= 0, 1.0, 0.0)
    push_x, push_y = dr.select(dx >= 0, epsilon, -epsilon), dr.select(dy >= 0, epsilon, -epsilon)
    dr.eval(x0, y0, k0, dx, dy, dk, step_x, step_y, push_x, push_y)  # loop inputs, not recomputed per step
    inf = float("inf")

    def point(s):
        return dr.fma(s, dx, x0), dr.fma(s, dy, y0), dr.fma(s, dk, k0)

    def position(s):
        k = k0 + s * (k1 - k0)
        return (p * k0 + s * (end * k1 - p * k0)) / k

    def offscreen(x, y):
        return ~((x >= 0) & (x < w) & (y >= 0) & (y < h))  # NaN counts as off-screen

    def cell_exit(cx, cy, size):
        """Just past the far edges of cell (cx, cy) of ``size`` pixels: the smaller parameter."""
        tx = dr.select(dx != 0, ((cx + step_x) * size + push_x - x0) / dx, inf)
        ty = dr.select(dy != 0, ((cy + step_y) * size + push_y - y0) / dy, inf)
        return dr.minimum(tx, ty)

    # FidelityFX's InitialAdvanceRay: out of the origin's own pixel.
    s_start = cell_exit(dr.floor(x0), dr.floor(y0), Float(1.0))
    start_x, start_y, _ = point(s_start)
    start_end = ~usable | (s_start > 1)
    start_off = ~start_end & offscreen(start_x, start_y)
    reasons = {reason: UInt32(int(reason)) for reason in EndReason}
    initial_reason = dr.select(start_end, reasons[EndReason.END],
                               dr.select(start_off, reasons[EndReason.OFFSCREEN], reasons[EndReason.NOT_TRACED]))

    def cond(s, level, k, front, hit, reason, on_second, done):
        return ~done

    def body(s, level, k, front, hit, reason, on_second, done):
        active = ~done
        k = k + 1
        x, y, kk = point(s)
        size = dr.gather(Float, cell_size, level, active)
        inverse = dr.gather(Float, cell_inverse, level, active)
        cx, cy = dr.floor(x * inverse), dr.floor(y * inverse)
        index = (dr.gather(UInt32, level_offset, level, active) + UInt32(cy) * dr.gather(UInt32, level_width, level, active)
                 + UInt32(cx))
        zmin = dr.gather(Float, pyramid, index, active)
        ray_depth = 1.0 / kk
        behind = ray_depth >= zmin
        at_mip0 = level == 0
        near = at_mip0 & (dr.square(x - x0) + dr.square(y - y0) < min_distance2)
        s_exit = cell_exit(cx, cy, size)
        s_plane = dr.select(dk < 0, (1.0 / zmin - k0) / dk, inf)

        descend = ~near & behind & ~at_mip0
        wall = ~near & behind & at_mip0            # entered the pixel behind its surface
        in_front = ~near & ~behind
        if ndc:
            scene = dr.gather(Float, window, index, active & wall)
            delta = camera.window_depth(-1.0 / kk) - scene
        else:
            delta = ray_depth - zmin
        # At mip 0 the texel index is the pixel's.
        wall_hit = wall & front & (delta <= layers.thickness(xp, dr, index, active & wall))
        if layers.two:  # a wall read without a layer-1 hit: layer 2's slab at s
            compared = camera.window_depth(-1.0 / kk) if ndc else ray_depth
            second = layers.second_hit(xp, dr, compared, index, wall & ~wall_hit)
            on_second = on_second | second
            wall_hit = wall_hit | second
        ends_inside = in_front & (dr.minimum(s_plane, s_exit) > 1)
        plane_first = in_front & ~ends_inside & (s_plane < s_exit)
        plane_hit = plane_first & at_mip0
        # A depth-plane hit may lie in the overshoot band past the pixel's edge: off-screen there is a miss.
        plane_x, plane_y, _ = point(s_plane)
        plane_off = plane_hit & offscreen(plane_x, plane_y)
        plane_hit = plane_hit & ~plane_off
        hit_now = wall_hit | plane_hit
        skip = in_front & ~ends_inside & ~plane_first

        s_new = dr.select(plane_first, s_plane, dr.select(descend | wall_hit, s, s_exit))  # a wall hit stays at s
        moved = ~descend & ~hit_now & ~ends_inside & ~plane_off
        level = dr.select(descend | (plane_first & ~at_mip0), level - 1,
                          dr.select(skip, dr.minimum(level + 1, top_level), level))
        front = dr.select(near | in_front, True, dr.select(wall, False, front))
        x_new, y_new, _ = point(s_new)
        past_end = moved & (s_new > 1)
        off = (moved & ~past_end & offscreen(x_new, y_new)) | plane_off
        budget = k >= max_steps
        reason = dr.select(hit_now, reasons[EndReason.HIT],
                           dr.select(ends_inside | past_end, reasons[EndReason.END],
                                     dr.select(off, reasons[EndReason.OFFSCREEN],
                                               dr.select(budget, reasons[EndReason.BUDGET], reason))))
        s = dr.select(hit_now | moved, s_new, s)
        return s, level, k, front, hit | hit_now, reason, on_second, hit_now | ends_inside | past_end | off | budget

    n = dr.width(p.x)
    state = (s_start, dr.zeros(UInt32, n), dr.zeros(UInt32, n), dr.full(Bool, True, n), dr.zeros(Bool, n),
             initial_reason, dr.zeros(Bool, n), start_end | start_off)
    s_hit, _, k, front, hit, reason, on_second, _ = dr.while_loop(state, cond, body)
    # Ended behind a surface thicker than `thickness`: it passed behind everything it met since.
    reason = dr.select(~hit & ~front, reasons[EndReason.THICKNESS], reason)
    x, y, _ = point(s_hit)
    return hit_outputs(xp, dr, gbuffer, params, ray, hit=hit, x=x, y=y, position=position(s_hit), march_steps=k,
                       refine_steps=dr.zeros(UInt32, n), end_reason=reason,
                       second_hit=on_second if layers.two else None)
