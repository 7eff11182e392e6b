"""Plain-numpy reference of the ``dda`` march (McGuire & Mara 2014).

Written from the specification in :mod:`ssrtruth.ssr_params` only (never from
:mod:`ssrtruth.kernels.dda`), one Python loop per ray, in float64, so that the
tests can check the Dr.Jit kernel and the GLSL pass pixel for pixel. Where the
specification leaves a choice open, the choice taken is marked ``# reading:``.
The result has the layout of :func:`ssr_reference.reference_trace`.
"""

from __future__ import annotations

import math

import numpy as np
from ssr_reference import (empty_result, occluding_depth, record_hit, record_second, reference_rays,
                           reference_second, reference_thickness)

from ssrtruth.ssr_params import DDA_JITTER_PATTERN, SCREEN_PHASE
from ssrtruth.vocabulary import EndReason

__all__ = ["reference_dda_trace"]


def _march(D, stride, offset, sample, ray_depth, at, params, origin):
    """The specification's state machine for one ray.

    ``sample(u)`` returns ``(x, y)``; ``ray_depth(u)`` the ray's depth;
    ``at(x, y)`` the scene depth, the thickness ``T`` and the second layer's
    depth there (None with one layer), or None off-screen. Returns ``(k, b,
    u_hit, reason, on_second)`` (``u_hit`` None without a hit).
    """
    k = b = 0
    front = True
    z_prev = ray_depth((1 + offset) * stride + SCREEN_PHASE - stride / 2.0)  # the first sample's lower end
    while True:
        k += 1
        u = (k + offset) * stride + SCREEN_PHASE
        if k > params.max_steps:
            reason = EndReason.BUDGET
            break
        if u > D:
            reason = EndReason.END
            break
        x, y = sample(u)
        here = at(x, y)
        if here is None:
            reason = EndReason.OFFSCREEN
            break
        scene, thickness, second = here
        z_next = ray_depth(min(u + stride / 2.0, D))
        lo, hi = min(z_prev, z_next), max(z_prev, z_next)
        z_prev = z_next
        near_origin = math.hypot(x - origin[0], y - origin[1]) < params.min_hit_distance
        if near_origin or hi < scene:
            front = True
            continue
        if lo > scene + thickness:
            front = False
            if second is not None and not hi < second and not lo > second + params.thickness:
                return k, b, u, EndReason.HIT, True  # the step's range meets layer 2's slab
            continue
        u_hit = u
        if stride > 1.0:
            lo_u, hi_u, found = u - stride, min(u + stride / 2.0, D), False
            for _ in range(params.binary_steps):
                b += 1
                mid = (lo_u + hi_u) / 2.0
                mid_at = at(*sample(mid))
                if mid_at is None or ray_depth(mid) >= mid_at[0]:
                    hi_u = mid
                    found = found or mid_at is not None
                else:
                    lo_u = mid
            if found:
                u_hit = hi_u
        return k, b, u_hit, EndReason.HIT, False
    if not front:
        reason = EndReason.THICKNESS
    return k - 1, b, None, reason, False


def reference_dda_trace(gbuffer, *, params) -> dict:
    """Run the ``dda`` march of the specification on every reflective pixel.

    Parameters
    ----------
    gbuffer : ssrtruth.buffers.GBuffer
    params : ssrtruth.ssr_params.SSRParams
        ``None`` fields are resolved from ``gbuffer.camera``.

    Returns
    -------
    dict of numpy arrays, (H, W) or (H, W, C)
        As :func:`ssr_reference.reference_trace`: ``hit``, ``hit_pixel``
        (float64 screen x, y; NaN without a hit), ``hit_position``,
        ``march_steps``, ``refine_steps``, ``color``, ``confidence``,
        ``end_reason``, ``second``.
    """
    camera = gbuffer.camera
    p = params.resolved(camera)
    height, width = gbuffer.height, gbuffer.width
    ndc = p.depth == "ndc"
    # reading: the kernels take jitter and stride as float32 (opaque inputs);
    # the reference uses the same rounded values, in float64 from there on.
    stride = float(np.float32(p.stride))
    jitter = float(np.float32(p.jitter))
    pattern = np.asarray(DDA_JITTER_PATTERN, dtype=np.float64) / 16.0
    scene = occluding_depth(gbuffer, p.depth)
    thickness_at = reference_thickness(gbuffer, p)
    second = reference_second(gbuffer, p)
    out = empty_result(height, width)

    def at(x, y):
        if not (0.0 <= x < width and 0.0 <= y < height):
            return None
        r, c = math.floor(y), math.floor(x)
        return scene[r][c], thickness_at[r][c], (None if second is None else second[r][c])

    for i, j, ray in reference_rays(gbuffer, p, out["end_reason"]):
        P, E, x0, y0, x1, y1, k0, k1 = ray.P, ray.E, ray.x0, ray.y0, ray.x1, ray.y1, ray.k0, ray.k1
        D = max(abs(x1 - x0), abs(y1 - y0), 1e-6)
        dx, dy, dk = (x1 - x0) / D, (y1 - y0) / D, (k1 - k0) / D

        def sample(u):
            return x0 + u * dx, y0 + u * dy

        def ray_depth(u):
            kk = k0 + u * dk
            return camera.window_depth(-1.0 / kk) if ndc else 1.0 / kk

        def point(u):
            kk = k0 + u * dk
            return (P * k0 + (u / D) * (E * k1 - P * k0)) / kk

        offset = jitter * pattern[i % 4, j % 4]
        k, b, u_hit, reason, on_second = _march(D, stride, offset, sample, ray_depth, at, p, (x0, y0))
        out["march_steps"][i, j] = k
        out["refine_steps"][i, j] = b
        out["end_reason"][i, j] = reason
        if u_hit is None:
            continue
        hx, hy = sample(u_hit)
        record_hit(out, i, j, hx, hy, point(u_hit), gbuffer, p)
        if on_second:
            record_second(out, i, j, (math.floor(hy), math.floor(hx)), gbuffer)
    return out
