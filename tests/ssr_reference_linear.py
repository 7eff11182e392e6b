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
from ssr_reference import empty_result, record_hit, record_second, reference_rays, reference_second, reference_thickness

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
    (bisection and secant samples), ``color``, ``confidence``, ``end_reason``,
    ``second``. The final point's clamped nearest texel gives the thickness
    ``T`` and, for a crossing rejected for thickness, the second layer's slab test.
    """
    camera = gbuffer.camera
    p = params.resolved(camera)
    height, width = gbuffer.height, gbuffer.width
    ndc = p.depth == "ndc"
    valid = np.asarray(gbuffer.valid, dtype=bool)
    if ndc:
        texture = np.where(valid, np.asarray(gbuffer.depth, dtype=np.float64), 1.0)
    else:
        with np.errstate(divide="ignore"):
            texture = np.where(valid, 1.0 / np.asarray(gbuffer.linear_depth, dtype=np.float64), 0.0)
    texture = texture.tolist()
    thickness_at = reference_thickness(gbuffer, p)
    second = reference_second(gbuffer, p)

    def fetch(row, col):
        return texture[min(max(row, 0), height - 1)][min(max(col, 0), width - 1)]

    def scene_depth(value):
        if ndc:
            return value
        return math.inf if value == 0.0 else 1.0 / value

    out = empty_result(height, width)
    for i, j, ray in reference_rays(gbuffer, p, out["end_reason"]):
        P, E, x0, y0, x1, y1, k0, k1 = ray.P, ray.E, ray.x0, ray.y0, ray.x1, ray.y1, ray.k0, ray.k1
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
        out["march_steps"][i, j] = k
        out["refine_steps"][i, j] = b
        hx, hy, hit_depth = point(hit_t)
        # The colour's pixel, clamped into the image.
        pixel = (min(max(math.floor(hy), 0), height - 1), min(max(math.floor(hx), 0), width - 1))
        thickness = thickness_at[pixel[0]][pixel[1]]
        accepted = found and best[1] < thickness and best[0] < thickness
        on_second = (found and not accepted and second is not None
                     and 0.0 <= hit_depth - second[pixel[0]][pixel[1]] <= p.thickness)
        if not (accepted or on_second):
            out["end_reason"][i, j] = (EndReason.THICKNESS if found else
                                       EndReason.OFFSCREEN if c < 1.0 else EndReason.END)
            continue
        out["end_reason"][i, j] = EndReason.HIT
        kk = k0 + hit_t * seg_k
        record_hit(out, i, j, hx, hy, (P * k0 + hit_t * c * (E * k1 - P * k0)) / kk, gbuffer, p, pixel=pixel)
        if on_second:
            record_second(out, i, j, pixel, gbuffer)
    return out
