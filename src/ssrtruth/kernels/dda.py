"""McGuire & Mara's screen-space DDA (JCGT 3(4), 2014) in Dr.Jit: the ``dda`` method.

A perspective-correct march over the contiguous pixels of the ray's clipped
screen segment, ``stride`` pixels a step along its major axis, each sample
covering the ray's depth range over its step and hitting where that range meets
the pixel's ``[depth, depth + thickness]`` slab; bisection refines a hit above
one pixel a step. Specified step by step in :mod:`ssrtruth.ssr_params`. One
symbolic ``dr.while_loop`` over the reflective pixels; the numeric parameters
enter through ``dr.opaque``, so new values reuse the compiled kernel.
"""

from __future__ import annotations

import numpy as np

from ssrtruth.buffers import GBuffer
from ssrtruth.ssr_params import DDA_JITTER_PATTERN, SCREEN_PHASE, SSRParams
from ssrtruth.vocabulary import EndReason

from . import DepthLayers, empty_outputs, hit_outputs, occluding_depth, ray_setup

__all__ = ["march", "jitter_offsets"]


def jitter_offsets(rows, cols) -> np.ndarray:
    """The ``dda`` jitter pattern at pixels ``(rows, cols)``: ``DDA_JITTER_PATTERN[r % 4][c % 4] / 16``.

    Returns
    -------
    float32 array, the shape of ``rows``
        In [0, 15/16]; the sample offset is ``jitter`` times it, in strides.
    """
    pattern = np.asarray(DDA_JITTER_PATTERN, dtype=np.float32) / np.float32(16.0)
    return pattern[np.asarray(rows) % 4, np.asarray(cols) % 4]


def march(gbuffer: GBuffer, params: SSRParams, *, method: str = "dda") -> dict:
    """Trace the reflective pixels with the ``dda`` march.

    Parameters
    ----------
    gbuffer : GBuffer
    params : SSRParams
        Resolved for the G-buffer's camera (``stride``, ``jitter``,
        ``thickness``, ``max_steps``, ``binary_steps``, ``max_distance``,
        ``depth``, ``min_hit_distance``, ``edge_fade``).
    method : {"dda"}

    Returns
    -------
    dict
        Flat numpy arrays of :data:`ssrtruth.kernels.OUTPUTS`.
    """
    import drjit as dr

    from ssrtruth import backend

    if method != "dda":
        raise ValueError(f"method {method!r}: this kernel runs 'dda' only")
    xp = backend.array_module()
    Float, UInt32, Bool = xp.Float, xp.UInt32, xp.Bool
    camera = gbuffer.camera
    w, h = camera.width, camera.height
    depth_tex = occluding_depth(xp, gbuffer, params.depth)
    layers = DepthLayers.of(xp, dr, gbuffer, params)
    ray = ray_setup(xp, dr, gbuffer, params)
    if ray is None:
        return empty_outputs(w * h)
    pattern = Float(jitter_offsets(ray.pixels // w, ray.pixels % w))
    p, end, usable = ray.origin, ray.end, ray.usable
    ndc = params.depth == "ndc"
    max_steps = dr.opaque(UInt32, params.max_steps)
    binary_steps = dr.opaque(UInt32, params.binary_steps)
    thickness = dr.opaque(Float, params.thickness)
    stride = dr.opaque(Float, params.stride)
    offset = dr.opaque(Float, params.jitter) * pattern
    refines = stride > 1.0

    # The clipped segment in screen space, per pixel of its major axis.
    x0, y0, x1, y1, k0, k1 = ray.x0, ray.y0, ray.x1, ray.y1, ray.k0, ray.k1
    span = dr.maximum(dr.maximum(dr.abs(x1 - x0), dr.abs(y1 - y0)), 1e-6)
    dx, dy, dk = (x1 - x0) / span, (y1 - y0) / span, (k1 - k0) / span
    dr.eval(x0, y0, k0, dx, dy, dk, span, offset)  # loop inputs, not recomputed per step

    def ray_depth(u):
        k = dr.fma(u, dk, k0)
        return camera.window_depth(-1.0 / k) if ndc else 1.0 / k

    def position(u):
        k = dr.fma(u, dk, k0)
        return (p * k0 + (u / span) * (end * k1 - p * k0)) / k

    min_distance2 = dr.opaque(Float, params.min_hit_distance ** 2)

    def sample(u, active):
        """Off-screen flag at ``u``, scene depth there (+inf off-screen), near-origin flag, pixel index."""
        x, y = dr.fma(u, dx, x0), dr.fma(u, dy, y0)
        off = (x < 0) | (x >= w) | (y < 0) | (y >= h)
        index = UInt32(y) * w + UInt32(x)  # truncation is floor for on-screen (non-negative) points
        scene = dr.select(off, dr.inf, dr.gather(Float, depth_tex, index, active & ~off))
        near_origin = dr.square(x - x0) + dr.square(y - y0) < min_distance2
        return off, scene, near_origin, index

    n = dr.width(p.x)

    def refine(enter, u, b):
        """Bisection from the step before to the end of this one's range (lanes in ``enter``): the first
        point behind the depth buffer."""
        def cond(lo, hi, found, rounds, b):
            return enter & (rounds < binary_steps)

        def body(lo, hi, found, rounds, b):
            mid = (lo + hi) * 0.5
            off, scene, _, _ = sample(mid, enter)
            behind = off | (ray_depth(mid) >= scene)  # off-screen counts as behind (but is never the hit)
            return (dr.select(behind, lo, mid), dr.select(behind, mid, hi), found | (behind & ~off), rounds + 1,
                    b + 1)

        state = (u - stride, dr.minimum(u + stride * 0.5, span), dr.zeros(Bool, n), dr.zeros(UInt32, n), b)
        lo, hi, found, _, b = dr.while_loop(state, cond, body)
        return dr.select(found, hi, u), b

    reasons = {reason: UInt32(int(reason)) for reason in EndReason}

    def cond(k, b, front, z_prev, hit, u_hit, reason, on_second, done):
        return ~done

    def body(k, b, front, z_prev, hit, u_hit, reason, on_second, done):
        k = k + 1
        u = dr.fma(Float(k) + offset, stride, SCREEN_PHASE)
        budget = k > max_steps
        exhausted = budget | (u > span)
        off, scene, near_origin, index = sample(u, ~exhausted)
        on_screen = ~exhausted & ~off
        z_next = ray_depth(dr.minimum(u + stride * 0.5, span))
        lo, hi = dr.minimum(z_prev, z_next), dr.maximum(z_prev, z_next)
        in_front = near_origin | (hi < scene)
        behind = ~in_front & (lo > scene + layers.thickness(xp, dr, index, on_screen))
        meets = on_screen & ~in_front & ~behind
        front = dr.select(on_screen, ~behind, front)
        refined, b = refine(meets & refines, u, b)
        u_hit = dr.select(meets, dr.select(refines, refined, u), u_hit)
        if layers.two:  # behind layer 1: does the step's depth range meet layer 2's slab? (no refinement)
            second_depth = layers.second(xp, dr, index, on_screen & behind)
            second = on_screen & behind & ~(hi < second_depth) & ~(lo > second_depth + thickness)
            u_hit = dr.select(second, u, u_hit)
            on_second = on_second | second
            meets = meets | second
        ended = dr.select(budget, reasons[EndReason.BUDGET],
                          dr.select(exhausted, reasons[EndReason.END], reasons[EndReason.OFFSCREEN]))
        reason = dr.select(meets, reasons[EndReason.HIT], dr.select(exhausted | off, ended, reason))
        return (k, b, front, dr.select(on_screen, z_next, z_prev), hit | meets, u_hit, reason, on_second,
                exhausted | off | meets)

    zero = dr.zeros(Float, n)
    initial_reason = dr.select(usable, reasons[EndReason.NOT_TRACED], reasons[EndReason.END])
    first_low = ray_depth(dr.fma(1.0 + offset, stride, SCREEN_PHASE) - stride * 0.5)  # the first step's lower end
    state = (dr.zeros(UInt32, n), dr.zeros(UInt32, n), dr.full(Bool, True, n), first_low, dr.zeros(Bool, n),
             zero, initial_reason, dr.zeros(Bool, n), ~usable)
    k, b, front, _, hit, u_hit, reason, on_second, done = dr.while_loop(state, cond, body)
    # Ended behind a surface thicker than `thickness`.
    reason = dr.select(~hit & ~front, reasons[EndReason.THICKNESS], reason)
    # A miss's last step only detected the end (budget, segment end, off-screen) and read no depth.
    k = dr.select(hit, k, dr.maximum(k, 1) - 1)
    x, y = dr.fma(u_hit, dx, x0), dr.fma(u_hit, dy, y0)
    return hit_outputs(xp, dr, gbuffer, params, ray, hit=hit, x=x, y=y, position=position(u_hit), march_steps=k,
                       refine_steps=b, end_reason=reason, second_hit=on_second if layers.two else None)
