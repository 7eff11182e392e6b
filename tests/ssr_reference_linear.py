"""Plain-numpy reference of the ``linear`` march (Bevy's depth raymarch).

Written from the specification in :mod:`ssrtruth.ssr_params` only (never from
:mod:`ssrtruth.kernels.linear`), one Python loop per ray, in float64, so that
the tests can check the Dr.Jit kernel and the GLSL pass pixel for pixel. Where
the specification leaves a choice open, the choice taken is marked
``# reading:``.
"""

from __future__ import annotations

import math

import numpy as np

from ssrtruth.ssr_params import NEAR_CLIP_MARGIN
from ssrtruth.vocabulary import EndReason

__all__ = ["reference_trace_linear", "reference_jitter"]


def _rand_f(state: int) -> tuple[int, float]:
    """One PCG ``rand_f`` draw of Bevy's ``utils.wgsl``: (new state, float32 value as a float)."""
    mask = 0xFFFFFFFF
    state = (state * 747796405 + 2891336453) & mask
    word = (((state >> ((state >> 28) + 4)) ^ state) * 277803737) & mask
    scale = np.frombuffer(np.uint32(0x2F800004).tobytes(), dtype=np.float32)[0]
    return state, float(np.float32(np.float32((word >> 22) ^ word) * scale))


def reference_jitter(row: int, col: int) -> float:
    """Bevy's frame-0 jitter of pixel ``(row, col)``: the third draw from the pixel's seed."""
    state = ((col * 2131358057) & 0xFFFFFFFF) ^ ((row * 3416869721) & 0xFFFFFFFF)
    value = 0.0
    for _ in range(3):
        state, value = _rand_f(state)
    return value


def reference_trace_linear(gbuffer, *, params) -> dict:
    """Run the ``linear`` march of the specification on every reflective pixel.

    Parameters
    ----------
    gbuffer : ssrtruth.buffers.GBuffer
    params : ssrtruth.ssr_params.SSRParams
        ``None`` fields are resolved from ``gbuffer.camera``.

    Returns
    -------
    dict of numpy arrays, (H, W) or (H, W, C), as ``tests/ssr_reference.py``'s
    ``reference_trace``: ``hit``, ``hit_pixel`` (NaN without a hit),
    ``hit_position``, ``march_steps`` (linear samples), ``refine_steps``
    (bisection and secant samples), ``color``, ``confidence``, ``end_reason``.
    """
    camera = gbuffer.camera
    p = params.resolved(camera)
    height, width = gbuffer.height, gbuffer.width
    near = float(camera.near)
    ndc = p.depth == "ndc"

    position = np.asarray(gbuffer.position, dtype=np.float64)
    normal = np.asarray(gbuffer.normal, dtype=np.float64)
    colour = np.asarray(gbuffer.color, dtype=np.float64)
    valid = np.asarray(gbuffer.valid, dtype=bool)
    if ndc:
        texture = np.where(valid, np.asarray(gbuffer.depth, dtype=np.float64), 1.0)
    else:
        with np.errstate(divide="ignore"):
            texture = np.where(valid, 1.0 / np.asarray(gbuffer.linear_depth, dtype=np.float64), 0.0)
    texture = texture.tolist()

    def fetch(row, col):
        return texture[min(max(row, 0), height - 1)][min(max(col, 0), width - 1)]

    def scene_depth(value):
        if ndc:
            return value
        return math.inf if value == 0.0 else 1.0 / value

    hit = np.zeros((height, width), dtype=bool)
    hit_pixel = np.full((height, width, 2), np.nan)
    hit_position = np.zeros((height, width, 3))
    march_steps = np.zeros((height, width), dtype=np.int64)
    refine_steps = np.zeros((height, width), dtype=np.int64)
    hit_colour = np.zeros((height, width, 3))
    confidence = np.zeros((height, width))
    end_reason = np.full((height, width), int(EndReason.NOT_TRACED), dtype=np.int64)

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
        dx, dy = x1 - x0, y1 - y0
        cx = ((width - x0) / dx if dx > 0 else math.inf) if dx >= 0 else -x0 / dx
        cy = ((height - y0) / dy if dy > 0 else math.inf) if dy >= 0 else -y0 / dy
        c = min(1.0, cx, cy)
        seg_x, seg_y, seg_k = c * dx, c * dy, c * (k1 - k0)
        steps = max(2, min(p.linear_steps, math.floor(math.hypot(seg_x, seg_y))))

        def point(t):
            k = k0 + t * seg_k
            ray = camera.window_depth(-1.0 / k) if ndc else 1.0 / k
            return x0 + t * seg_x, y0 + t * seg_y, ray

        def sample(t):
            """(distance, penetration) at t."""
            x, y, ray = point(t)
            u, v = x - 0.5, y - 0.5
            c0, r0 = math.floor(u), math.floor(v)
            fu, fv = u - c0, v - r0
            top = fetch(r0, c0) + fu * (fetch(r0, c0 + 1) - fetch(r0, c0))
            bottom = fetch(r0 + 1, c0) + fu * (fetch(r0 + 1, c0 + 1) - fetch(r0 + 1, c0))
            bilinear = scene_depth(top + fv * (bottom - top))
            nearest = scene_depth(fetch(math.floor(y), math.floor(x)))
            return max(bilinear, nearest) * (1.0 + 2e-6) - ray, ray - min(bilinear, nearest)

        jitter = reference_jitter(int(i), int(j)) if p.linear_jitter else 1.0
        lo_t, hi_t, lo, hi = 0.0, 1.0, (0.0, 0.0), (0.0, 0.0)
        found = False
        k = b = 0
        for n in range(steps):
            base = (n + jitter) / steps
            t = base if p.linear_exponent == 1 else base ** p.linear_exponent
            k += 1
            d = sample(t)
            if d[0] < 0.0:
                hi_t, hi, found = t, d, True
                break
            lo_t, lo = t, d
        hit_t, best = hi_t, hi
        if found:
            for _ in range(p.bisection_steps):
                b += 1
                mid = (lo_t + hi_t) / 2.0
                d = sample(mid)
                if d[0] < 0.0:
                    hi_t, hi = mid, d
                else:
                    lo_t, lo = mid, d
            hit_t, best = hi_t, hi
            # reading: lo.distance = +inf (background only) gives w = inf / inf, not a number: skipped.
            if p.use_secant and math.isfinite(lo[0]):
                b += 1
                weight = lo[0] / (lo[0] - hi[0])
                t = lo_t * (1.0 - weight) + hi_t * weight
                d = sample(t)
                if abs(d[0]) < 0.9 * lo[0]:
                    hit_t, best = t, d
        march_steps[i, j] = k
        refine_steps[i, j] = b
        accepted = found and best[1] < p.thickness and best[0] < p.thickness
        if not accepted:
            end_reason[i, j] = (EndReason.THICKNESS if found else
                                EndReason.OFFSCREEN if c < 1.0 else EndReason.END)
            continue
        end_reason[i, j] = EndReason.HIT
        hx, hy, _ = point(hit_t)
        kk = k0 + hit_t * seg_k
        hit[i, j] = True
        hit_pixel[i, j] = (hx, hy)
        hit_position[i, j] = (P * k0 + hit_t * c * (E * k1 - P * k0)) / kk
        hit_colour[i, j] = colour[min(max(math.floor(hy), 0), height - 1), min(max(math.floor(hx), 0), width - 1)]
        if p.edge_fade == 0:
            confidence[i, j] = 1.0
        else:
            e = min(hx, width - hx, hy, height - hy)
            confidence[i, j] = min(1.0, max(0.0, e / (p.edge_fade * min(width, height))))

    return {"hit": hit, "hit_pixel": hit_pixel, "hit_position": hit_position, "march_steps": march_steps,
            "refine_steps": refine_steps, "color": hit_colour, "confidence": confidence, "end_reason": end_reason}
