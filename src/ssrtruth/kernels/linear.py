"""Bevy's depth raymarch in Dr.Jit: ``linear`` (``bevy_pbr`` ``ssr/raymarch.wgsl``,
a port of h3r2tic's ``raymarch.hlsl``).

Linear steps over the whole screen-space ray, then bisection, then one secant
step, against the depth buffer sampled bilinearly and by nearest texel; the
algorithm is specified step by step in :mod:`ssrtruth.ssr_params`. The three
phases run in one symbolic ``dr.while_loop`` that takes one depth sample an
iteration (a lane's phase says where the sample goes), so that lanes in
different phases stay in step. Parameters enter through ``dr.opaque`` and the
per-pixel jitter as an array, so new values reuse the compiled kernel (an
exponent of 1, Bevy's default, is a variant of its own that skips the power).
"""

from __future__ import annotations

import numpy as np

from ssrtruth.buffers import GBuffer
from ssrtruth.ssr_params import SSRParams
from ssrtruth.vocabulary import EndReason

from . import DepthLayers, empty_outputs, hit_outputs, ray_setup

__all__ = ["march", "bevy_jitter", "depth_texture", "BEVY_DEPTH_BIAS", "SECANT_IMPROVEMENT"]

#: Bevy's relative bias on the scene depth (``bias = 0.000002`` in ``raymarch.wgsl``).
BEVY_DEPTH_BIAS = 2e-6
#: A secant sample is kept where ``|distance| < SECANT_IMPROVEMENT * lo.distance`` (Bevy's 0.9).
SECANT_IMPROVEMENT = 0.9

_LINEAR, _BISECT, _SECANT = 0, 1, 2


def bevy_jitter(rows, cols) -> np.ndarray:
    """Bevy's procedural ray-march jitter at frame 0 for pixels ``(rows, cols)``.

    The third PCG ``rand_f`` draw from the seed ``(col * 2131358057) ^ (row *
    3416869721)`` (``ssr.wgsl`` without the blue-noise texture; the first two
    sample the GGX lobe). Integer arrays in; float32 array of the same shape out,
    in [0, 1].
    """
    with np.errstate(over="ignore"):
        state = (np.asarray(cols, dtype=np.uint32) * np.uint32(2131358057)) ^ \
                (np.asarray(rows, dtype=np.uint32) * np.uint32(3416869721))
        value = None
        for _ in range(3):
            state = state * np.uint32(747796405) + np.uint32(2891336453)
            word = ((state >> ((state >> np.uint32(28)) + np.uint32(4))) ^ state) * np.uint32(277803737)
            value = ((word >> np.uint32(22)) ^ word).astype(np.float32) * np.uint32(0x2F800004).view(np.float32)
    return value.astype(np.float32)


def depth_texture(gbuffer: GBuffer, depth: str) -> np.ndarray:
    """The texture ``T`` the ``linear`` march samples, (H, W) float32.

    ``"linear"``: inverse linear depth ``1 / linear_depth`` (0 on background),
    what Bevy's reverse-Z infinite-far depth buffer holds up to the factor
    ``near``; ``"ndc"``: window depth (1 on background, the cleared far plane).
    """
    if depth == "linear":
        with np.errstate(divide="ignore"):
            inverse = np.float32(1.0) / gbuffer.linear_depth.astype(np.float32)
        return np.where(gbuffer.valid, inverse, np.float32(0.0)).astype(np.float32)
    return np.where(gbuffer.valid, gbuffer.depth, np.float32(1.0)).astype(np.float32)


def march(gbuffer: GBuffer, params: SSRParams, *, method: str = "linear") -> dict:
    """Trace the reflective pixels with Bevy's linear / bisection / secant march.

    Parameters
    ----------
    gbuffer : GBuffer
    params : SSRParams
        Resolved for the G-buffer's camera; uses ``linear_steps``,
        ``linear_exponent``, ``bisection_steps``, ``use_secant``,
        ``linear_jitter``, ``thickness``, ``max_distance``, ``depth`` and
        ``edge_fade``.
    method : {"linear"}

    Returns
    -------
    dict
        Flat numpy arrays of :data:`ssrtruth.kernels.OUTPUTS`; ``march_steps``
        counts the linear samples, ``refine_steps`` the bisection and secant ones.
    """
    import drjit as dr

    from ssrtruth import backend

    if method != "linear":
        raise ValueError(f"method {method!r}: this kernel runs 'linear' only")
    xp = backend.array_module()
    Float, UInt32, Int32, Bool = xp.Float, xp.UInt32, xp.Int32, xp.Bool
    camera = gbuffer.camera
    w, h = camera.width, camera.height
    layers = DepthLayers.of(xp, dr, gbuffer, params)
    ray = ray_setup(xp, dr, gbuffer, params)
    if ray is None:
        return empty_outputs(w * h)
    texture = Float(depth_texture(gbuffer, params.depth).ravel())
    if params.linear_jitter:
        jitter_host = bevy_jitter(ray.pixels // w, ray.pixels % w)
    else:
        jitter_host = np.ones(ray.count, dtype=np.float32)  # Bevy's jitter = 1: no jitter
    jitter = Float(jitter_host)  # an array, not a literal: either choice runs the same kernel
    p, end, usable = ray.origin, ray.end, ray.usable
    ndc = params.depth == "ndc"
    linear_steps = dr.opaque(UInt32, params.linear_steps)
    bisection_steps = dr.opaque(UInt32, params.bisection_steps)
    use_secant = dr.opaque(Bool, params.use_secant)
    exponent = dr.opaque(Float, params.linear_exponent)
    thickness = dr.opaque(Float, params.thickness)

    x0, y0, x1, y1, k0, k1 = ray.x0, ray.y0, ray.x1, ray.y1, ray.k0, ray.k1
    dx, dy = x1 - x0, y1 - y0
    # Clip to the screen as Bevy clips its NDC ray to |x|, |y| <= 1 (dx = 0: +inf).
    cx = dr.select(dx >= 0, (w - x0) / dx, -x0 / dx)
    cy = dr.select(dy >= 0, (h - y0) / dy, -y0 / dy)
    clip = dr.minimum(1.0, dr.minimum(cx, cy))
    clipped = clip < 1.0
    seg_x, seg_y, seg_k = clip * dx, clip * dy, clip * (k1 - k0)
    steps = UInt32(dr.maximum(2.0, dr.minimum(Float(linear_steps), dr.floor(dr.sqrt(seg_x * seg_x + seg_y * seg_y)))))
    steps_float = Float(steps)
    dr.eval(x0, y0, k0, seg_x, seg_y, seg_k, steps, clip)  # loop inputs, not recomputed per step

    def point(t):
        k = k0 + t * seg_k
        ray_depth = camera.window_depth(-1.0 / k) if ndc else 1.0 / k
        return x0 + t * seg_x, y0 + t * seg_y, ray_depth

    def texel(row, col, active):
        row = dr.clip(row, 0, h - 1)
        col = dr.clip(col, 0, w - 1)
        return dr.gather(Float, texture, UInt32(row) * w + UInt32(col), active)

    def scene_depth(value):
        return 1.0 / value if not ndc else value  # "linear": 1 / 0 = +inf on background

    def sample(t, active):
        """Bevy's distance function at ``t``: (distance, penetration)."""
        x, y, ray_depth = point(t)
        u, v = x - 0.5, y - 0.5
        fu_floor, fv_floor = dr.floor(u), dr.floor(v)
        fu, fv = u - fu_floor, v - fv_floor
        c0, r0 = Int32(fu_floor), Int32(fv_floor)
        t00, t01 = texel(r0, c0, active), texel(r0, c0 + 1, active)
        t10, t11 = texel(r0 + 1, c0, active), texel(r0 + 1, c0 + 1, active)
        top = t00 + fu * (t01 - t00)
        bottom = t10 + fu * (t11 - t10)
        bilinear = scene_depth(top + fv * (bottom - top))
        nearest = scene_depth(texel(Int32(dr.floor(y)), Int32(dr.floor(x)), active))
        distance = dr.maximum(bilinear, nearest) * (1.0 + BEVY_DEPTH_BIAS) - ray_depth
        penetration = ray_depth - dr.minimum(bilinear, nearest)
        return distance, penetration

    n_rays = dr.width(p.x)
    zero = dr.zeros(Float, n_rays)
    # ``** e`` is the identity for e = 1 (Bevy's default): that case compiles without the
    # power (a third of the loop's cost); every other exponent shares one kernel.
    even_steps = params.linear_exponent == 1

    def cond(phase, n, b, lo_t, hi_t, lo_d, hi_d, hi_pen, found, sec_ok, sec_t, sec_d, sec_pen, done):
        return ~done

    def body(phase, n, b, lo_t, hi_t, lo_d, hi_d, hi_pen, found, sec_ok, sec_t, sec_d, sec_pen, done):
        linear, bisect, secant = phase == _LINEAR, phase == _BISECT, phase == _SECANT
        base = (Float(n) + jitter) / steps_float
        t_linear = base if even_steps else dr.power(base, exponent)
        weight = lo_d / (lo_d - hi_d)
        t_secant = lo_t * (1.0 - weight) + hi_t * weight
        t = dr.select(linear, t_linear, dr.select(bisect, (lo_t + hi_t) * 0.5, t_secant))
        distance, penetration = sample(t, ~done)
        behind = distance < 0
        bracket = linear | bisect
        to_hi, to_lo = bracket & behind, bracket & ~behind
        hi_t, hi_d, hi_pen = (dr.select(to_hi, t, hi_t), dr.select(to_hi, distance, hi_d),
                              dr.select(to_hi, penetration, hi_pen))
        lo_t, lo_d = dr.select(to_lo, t, lo_t), dr.select(to_lo, distance, lo_d)
        accept = secant & (dr.abs(distance) < lo_d * SECANT_IMPROVEMENT)
        sec_ok = sec_ok | accept
        sec_t, sec_d, sec_pen = (dr.select(accept, t, sec_t), dr.select(accept, distance, sec_d),
                                 dr.select(accept, penetration, sec_pen))
        found = found | (linear & behind)
        n = dr.select(linear, n + 1, n)
        b = dr.select(linear, b, b + 1)
        # Transitions: after the crossing, bisection; after the last halving, the secant
        # (where its weight is a number) or the end; after the secant, the end.
        secant_next = use_secant & ~dr.isnan(lo_d / (lo_d - hi_d))
        refined = (linear & behind & (bisection_steps == 0)) | (bisect & (b == bisection_steps))
        phase = dr.select(linear & behind & (bisection_steps > 0), UInt32(_BISECT), phase)
        phase = dr.select(refined & secant_next, UInt32(_SECANT), phase)
        finished = secant | (refined & ~secant_next) | (linear & ~behind & (n >= steps))
        return phase, n, b, lo_t, hi_t, lo_d, hi_d, hi_pen, found, sec_ok, sec_t, sec_d, sec_pen, done | finished

    u32 = dr.zeros(UInt32, n_rays)
    state = (u32, u32, u32, zero, zero + 1.0, zero, zero, zero, dr.zeros(Bool, n_rays), dr.zeros(Bool, n_rays),
             zero, zero, zero, ~usable)
    (_, n, b, _, hi_t, _, hi_d, hi_pen, found, sec_ok, sec_t, sec_d, sec_pen, _) = dr.while_loop(state, cond, body)
    hit_t = dr.select(sec_ok, sec_t, hi_t)
    x, y, hit_depth = point(hit_t)
    # The colour's pixel, clamped into the image.
    fetch = UInt32(dr.clip(Int32(dr.floor(y)), 0, h - 1)) * w + UInt32(dr.clip(Int32(dr.floor(x)), 0, w - 1))
    if layers.per_pixel is not None:  # the final point's nearest texel's own thickness
        thickness = layers.thickness(xp, dr, fetch, found)
    hit = found & (dr.select(sec_ok, sec_pen, hi_pen) < thickness) & (dr.select(sec_ok, sec_d, hi_d) < thickness)
    second = None
    if layers.two:  # a crossing rejected for thickness: layer 2's slab at the final point, once
        second = layers.second_hit(xp, dr, hit_depth, fetch, found & ~hit)
        hit = hit | second
    reasons = {reason: UInt32(int(reason)) for reason in EndReason}
    reason = dr.select(clipped, reasons[EndReason.OFFSCREEN], reasons[EndReason.END])
    reason = dr.select(found, reasons[EndReason.THICKNESS], reason)
    reason = dr.select(hit, reasons[EndReason.HIT], reason)
    reason = dr.select(usable, reason, reasons[EndReason.END])

    k = k0 + hit_t * seg_k
    q = (p * k0 + (hit_t * clip) * (end * k1 - p * k0)) / k
    return hit_outputs(xp, dr, gbuffer, params, ray, hit=hit, x=x, y=y, position=q, march_steps=n, refine_steps=b,
                       end_reason=reason, fetch=fetch, second_hit=second)
