"""The thesis's two marches in Dr.Jit: ``screen`` (screen-space sampling, one
pixel a step) and ``view`` (view-space sampling, a fixed metric step).

Both run one state machine, specified step by step in
:mod:`ssrtruth.ssr_params`; they differ only in how a march parameter ``s``
maps to a screen point and a ray depth. Each call is one symbolic
``dr.while_loop`` over the reflective pixels; parameters that change between
calls enter through ``dr.opaque``, so the kernel is compiled once per camera
and re-used for other parameter values.
"""

from __future__ import annotations

from ssrtruth.buffers import GBuffer
from ssrtruth.ssr_params import SCREEN_PHASE, SSRParams
from ssrtruth.vocabulary import EndReason

from . import DepthLayers, empty_outputs, hit_outputs, occluding_depth, ray_setup

__all__ = ["march"]


def march(gbuffer: GBuffer, params: SSRParams, *, method: str) -> dict:
    """Trace the reflective pixels with ``method`` (``"screen"`` or ``"view"``).

    Set-up (view direction, mirror direction), the march, the colour fetch and
    the confidence all run in one Dr.Jit kernel; the per-ray results are
    scattered into full-size outputs (see :func:`ssrtruth.kernels.scatter_outputs`).

    Parameters
    ----------
    gbuffer : GBuffer
    params : SSRParams
        Resolved for the G-buffer's camera.
    method : {"screen", "view"}

    Returns
    -------
    dict
        Flat numpy arrays of :data:`ssrtruth.kernels.OUTPUTS`.
    """
    import drjit as dr

    from ssrtruth import backend

    xp = backend.array_module()
    Float, UInt32, Bool = xp.Float, xp.UInt32, xp.Bool
    camera = gbuffer.camera
    w, h = camera.width, camera.height
    depth_tex = occluding_depth(xp, gbuffer, params.depth)
    layers = DepthLayers.of(xp, dr, gbuffer, params)
    ray = ray_setup(xp, dr, gbuffer, params)
    if ray is None:
        return empty_outputs(w * h)
    p, r, end, usable = ray.origin, ray.direction, ray.end, ray.usable
    ndc = params.depth == "ndc"
    max_steps = dr.opaque(UInt32, params.max_steps)
    binary_steps = dr.opaque(UInt32, params.binary_steps)
    thickness = dr.opaque(Float, params.thickness)

    if method == "screen":
        x0, y0, x1, y1, k0, k1 = ray.x0, ray.y0, ray.x1, ray.y1, ray.k0, ray.k1
        span = dr.maximum(dr.maximum(dr.abs(x1 - x0), dr.abs(y1 - y0)), 1e-6)
        ds = 1.0 / span
        s_end = Float(1.0)
        phase = SCREEN_PHASE

        dx, dy, dk = x1 - x0, y1 - y0, k1 - k0
        dr.eval(x0, y0, k0, dx, dy, dk, ds)  # loop inputs, not recomputed per step

        def point(s):
            k = dr.fma(s, dk, k0)
            ray_depth = camera.window_depth(-1.0 / k) if ndc else 1.0 / k
            return dr.fma(s, dx, x0), dr.fma(s, dy, y0), ray_depth

        def position(s):
            k = k0 + s * (k1 - k0)
            return (p * k0 + s * (end * k1 - p * k0)) / k
    else:
        ds = dr.opaque(Float, params.view_step) + Float(0.0) * p.x
        s_end = ray.length
        phase = 0.0

        def point(s):
            q = p + r * s
            x, y, depth = camera.project(q.x, q.y, q.z)
            return x, y, (depth if ndc else -q.z)

        def position(s):
            return p + r * s

    origin_x, origin_y = ray.x0, ray.y0
    min_distance2 = dr.opaque(Float, params.min_hit_distance ** 2)

    def pixel(x, y):
        off = (x < 0) | (x >= w) | (y < 0) | (y >= h)
        return off, UInt32(y) * w + UInt32(x)  # truncation is floor for on-screen (non-negative) points

    def sample(s, active):
        x, y, ray_depth = point(s)
        off, index = pixel(x, y)
        scene = dr.gather(Float, depth_tex, index, active & ~off)
        delta = dr.select(off, dr.inf, ray_depth - scene)
        near_origin = dr.square(x - origin_x) + dr.square(y - origin_y) < min_distance2
        return off, delta, near_origin

    n = dr.width(p.x)
    zero = dr.zeros(Float, n)

    def refine(enter, s, delta, b):
        """Bisection between the last sample in front and the first behind (lanes in ``enter``)."""
        def cond(lo, hi, delta_hi, rounds, b):
            return enter & (rounds < binary_steps)

        def body(lo, hi, delta_hi, rounds, b):
            mid = (lo + hi) * 0.5
            off, delta_mid, _ = sample(mid, enter)
            towards = off | (delta_mid >= 0)  # off-screen counts as behind, delta = +inf
            return (dr.select(towards, lo, mid), dr.select(towards, mid, hi),
                    dr.select(towards, delta_mid, delta_hi), rounds + 1, b + 1)

        lo, hi, delta_hi, _, b = dr.while_loop((s - ds, s, delta, dr.zeros(UInt32, n), b), cond, body)
        return hi, delta_hi, b

    reasons = {reason: UInt32(int(reason)) for reason in EndReason}

    def cond(k, b, front, hit, s_hit, reason, on_second, done):
        return ~done

    def body(k, b, front, hit, s_hit, reason, on_second, done):
        k = k + 1
        s = (Float(k) + phase) * ds
        budget = k > max_steps
        exhausted = budget | (s > s_end)
        off, delta, near_origin = sample(s, ~exhausted)
        on_screen = ~exhausted & ~off
        # Refine only where the ray goes from in front of the depth buffer to behind it.
        crossing = (delta >= 0) & ~near_origin
        enter = on_screen & crossing & front
        front = dr.select(on_screen, ~crossing, front)
        hi, delta_hi, b = refine(enter, s, delta, b)
        if layers.per_pixel is None:
            accept = enter & (delta_hi <= thickness)
        else:  # the refined sample's own pixel's thickness (an off-screen hi has delta +inf: rejected)
            hi_off, hi_index = pixel(*point(hi)[:2])
            accept = enter & (delta_hi <= layers.thickness(xp, dr, hi_index, enter & ~hi_off))
        s_hit = dr.select(accept, hi, s_hit)
        if layers.two:  # behind layer 1 without a layer-1 hit: layer 2's slab at the sample itself
            x, y, ray_depth = point(s)
            _, index = pixel(x, y)
            second = layers.second_hit(xp, dr, ray_depth, index, on_screen & crossing & ~accept)
            s_hit = dr.select(second, s, s_hit)
            on_second = on_second | second
            accept = accept | second
        ended = dr.select(budget, reasons[EndReason.BUDGET],
                          dr.select(exhausted, reasons[EndReason.END], reasons[EndReason.OFFSCREEN]))
        reason = dr.select(accept, reasons[EndReason.HIT], dr.select(exhausted | off, ended, reason))
        return k, b, front, hit | accept, s_hit, reason, on_second, exhausted | off | accept

    initial_reason = dr.select(usable, reasons[EndReason.NOT_TRACED], reasons[EndReason.END])
    state = (dr.zeros(UInt32, n), dr.zeros(UInt32, n), dr.full(Bool, True, n), dr.zeros(Bool, n), zero,
             initial_reason, dr.zeros(Bool, n), ~usable)
    k, b, front, hit, s_hit, reason, on_second, done = dr.while_loop(state, cond, body)
    # Still behind the surface a rejected refinement found: it passed behind everything.
    reason = dr.select(~hit & ~front, reasons[EndReason.THICKNESS], reason)
    # A miss's last step only detected the end (budget, s_end, off-screen) and read no depth.
    k = dr.select(hit, k, dr.maximum(k, 1) - 1)
    x, y, _ = point(s_hit)
    return hit_outputs(xp, dr, gbuffer, params, ray, hit=hit, x=x, y=y, position=position(s_hit), march_steps=k,
                       refine_steps=b, end_reason=reason, second_hit=on_second if layers.two else None)
