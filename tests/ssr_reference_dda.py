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

from ssrtruth.ssr_params import DDA_JITTER_PATTERN, NEAR_CLIP_MARGIN, SCREEN_PHASE
from ssrtruth.vocabulary import EndReason

__all__ = ["reference_dda_trace"]


def _march(D, stride, offset, sample, ray_depth, scene_at, params, origin):
    """The specification's state machine for one ray.

    ``sample(u)`` returns ``(x, y)``; ``ray_depth(u)`` the ray's depth;
    ``scene_at(x, y)`` the scene depth there, or None off-screen. Returns
    ``(k, b, u_hit, reason)`` (``u_hit`` None without a hit).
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
        scene = scene_at(x, y)
        if scene is None:
            reason = EndReason.OFFSCREEN
            break
        z_next = ray_depth(min(u + stride / 2.0, D))
        lo, hi = min(z_prev, z_next), max(z_prev, z_next)
        z_prev = z_next
        near_origin = math.hypot(x - origin[0], y - origin[1]) < params.min_hit_distance
        if near_origin or hi < scene:
            front = True
            continue
        if lo > scene + params.thickness:
            front = False
            continue
        u_hit = u
        if stride > 1.0:
            lo_u, hi_u, found = u - stride, min(u + stride / 2.0, D), False
            for _ in range(params.binary_steps):
                b += 1
                mid = (lo_u + hi_u) / 2.0
                scene_mid = scene_at(*sample(mid))
                if scene_mid is None or ray_depth(mid) >= scene_mid:
                    hi_u = mid
                    found = found or scene_mid is not None
                else:
                    lo_u = mid
            if found:
                u_hit = hi_u
        return k, b, u_hit, EndReason.HIT
    if not front:
        reason = EndReason.THICKNESS
    return k - 1, b, None, reason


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
        ``end_reason``.
    """
    camera = gbuffer.camera
    p = params.resolved(camera)
    height, width = gbuffer.height, gbuffer.width
    near = float(camera.near)
    ndc = p.depth == "ndc"
    stride = float(p.stride)
    # reading: the kernels take jitter and stride as float32 (opaque inputs);
    # the reference uses the same rounded values, in float64 from there on.
    stride = float(np.float32(stride))
    jitter = float(np.float32(p.jitter))
    pattern = np.asarray(DDA_JITTER_PATTERN, dtype=np.float64) / 16.0

    position = np.asarray(gbuffer.position, dtype=np.float64)
    normal = np.asarray(gbuffer.normal, dtype=np.float64)
    colour = np.asarray(gbuffer.color, dtype=np.float64)
    scene = np.asarray(gbuffer.depth if ndc else gbuffer.linear_depth, dtype=np.float64)
    scene = np.where(np.asarray(gbuffer.valid, dtype=bool), scene, np.inf).tolist()  # background never occludes

    hit = np.zeros((height, width), dtype=bool)
    hit_pixel = np.full((height, width, 2), np.nan)
    hit_position = np.zeros((height, width, 3))
    march_steps = np.zeros((height, width), dtype=np.int64)
    refine_steps = np.zeros((height, width), dtype=np.int64)
    hit_colour = np.zeros((height, width, 3))
    confidence = np.zeros((height, width))
    end_reason = np.full((height, width), int(EndReason.NOT_TRACED), dtype=np.int64)

    def scene_at(x, y):
        if not (0.0 <= x < width and 0.0 <= y < height):
            return None
        return scene[math.floor(y)][math.floor(x)]

    for i, j in zip(*np.nonzero(np.asarray(gbuffer.reflective, dtype=bool))):
        P = position[i, j]
        N = normal[i, j]
        V = P / np.linalg.norm(P)
        R = V - 2.0 * np.dot(N, V) * N
        R = R / np.linalg.norm(R)
        L = float(p.max_distance)
        if R[2] > 0.0:
            L = min(L, (-NEAR_CLIP_MARGIN * near - P[2]) / R[2])
        if not L > 0.0:
            end_reason[i, j] = EndReason.END
            continue
        E = P + L * R
        x0, y0, _ = camera.project(*P)
        x1, y1, _ = camera.project(*E)
        k0, k1 = 1.0 / -P[2], 1.0 / -E[2]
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
        k, b, u_hit, reason = _march(D, stride, offset, sample, ray_depth, scene_at, p, (x0, y0))
        march_steps[i, j] = k
        refine_steps[i, j] = b
        end_reason[i, j] = reason
        if u_hit is None:
            continue
        hx, hy = sample(u_hit)
        hit[i, j] = True
        hit_pixel[i, j] = (hx, hy)
        hit_position[i, j] = point(u_hit)
        hit_colour[i, j] = colour[math.floor(hy), math.floor(hx)]
        if p.edge_fade == 0:
            confidence[i, j] = 1.0
        else:
            e = min(hx, width - hx, hy, height - hy)
            confidence[i, j] = min(1.0, e / (p.edge_fade * min(width, height)))

    return {
        "hit": hit,
        "hit_pixel": hit_pixel,
        "hit_position": hit_position,
        "march_steps": march_steps,
        "refine_steps": refine_steps,
        "color": hit_colour,
        "confidence": confidence,
        "end_reason": end_reason,
    }
