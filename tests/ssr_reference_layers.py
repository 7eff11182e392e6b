"""Plain-numpy reference of the thesis's marches (``screen``, ``view``) with per-pixel
thickness and a second depth layer (``SSRParams.thickness_mode``, ``layers``).

Written from the specification in :mod:`ssrtruth.ssr_params` ("Per-pixel thickness
and a second depth layer") on top of :mod:`ssr_reference` (its set-up and hit
record), one Python loop per ray in float64. With ``thickness_mode="constant"``
and ``layers=1`` it is :func:`ssr_reference.reference_trace` step for step.
"""

from __future__ import annotations

import math

import numpy as np

from ssr_reference import METHODS, empty_result, occluding_depth, record_hit, reference_rays
from ssr_reference_hiz import brute_force_pyramid
from ssr_reference_linear import reference_jitter
from ssrtruth.ssr_params import DDA_JITTER_PATTERN, HIZ_CROSS_EPSILON, SCREEN_PHASE
from ssrtruth.vocabulary import EndReason

__all__ = ["reference_trace_layers", "reference_dda_layers", "reference_hiz_layers", "reference_linear_layers",
           "reference_thickness", "reference_second"]


def _compared(camera, linear, depth):
    linear = np.asarray(linear, dtype=np.float64)
    if depth == "linear":
        return linear
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        window = np.asarray(camera.window_depth(-linear), dtype=np.float64)
    return np.where(np.isfinite(linear), window, np.inf)


def reference_thickness(gbuffer, params) -> list:
    """Each pixel's thickness ``T`` [row][column] (float64 nested lists)."""
    if params.thickness_mode == "constant":
        return np.full(gbuffer.valid.shape, float(params.thickness)).tolist()
    scene = np.asarray(gbuffer.linear_depth if params.depth == "linear" else gbuffer.depth, dtype=np.float64)
    back = _compared(gbuffer.camera, gbuffer.back_depth, params.depth)
    usable = np.asarray(gbuffer.valid, dtype=bool) & np.isfinite(gbuffer.back_depth)
    with np.errstate(invalid="ignore"):
        own = np.maximum(back - scene, 0.0)
    return np.where(usable, own, float(params.thickness)).tolist()


def reference_second(gbuffer, params) -> list | None:
    """The second layer's compared depth [row][column] (+inf where none), None with ``layers=1``."""
    if params.layers == 1:
        return None
    second = np.where(gbuffer.second_valid, gbuffer.second_depth, np.inf)
    return _compared(gbuffer.camera, second, params.depth).tolist()


def _march(sample, ds, s_end, scene, thickness_at, second, width, height, params, origin, phase):
    """The thesis's state machine with the layers' rules. Returns ``(k, b, s_hit, reason, on_second)``."""
    max_steps, binary_steps = params.max_steps, params.binary_steps

    def pixel(s):
        x, y, ray = sample(s)
        if not (0.0 <= x < width and 0.0 <= y < height):
            return None
        return math.floor(y), math.floor(x), ray

    def probe(s):
        at = pixel(s)
        return None if at is None else at[2] - scene[at[0]][at[1]]

    def second_hit(s):
        if second is None:
            return False
        r, c, ray = pixel(s)
        delta2 = ray - second[r][c]
        return 0.0 <= delta2 <= params.thickness

    k = b = 0
    front = True
    while True:
        k += 1
        s = (k + phase) * ds
        if k > max_steps:
            reason = EndReason.BUDGET
            break
        if s > s_end:
            reason = EndReason.END
            break
        delta = probe(s)
        if delta is None:
            reason = EndReason.OFFSCREEN
            break
        x, y, _ = sample(s)
        near_origin = math.hypot(x - origin[0], y - origin[1]) < params.min_hit_distance
        if delta < 0.0 or near_origin:
            front = True
            continue
        if not front:
            if second_hit(s):  # behind layer 1 (still behind): layer 2's slab at the sample
                return k, b, s, EndReason.HIT, True
            continue
        front = False
        lo, hi, delta_hi = s - ds, s, delta
        for _ in range(binary_steps):
            b += 1
            mid = (lo + hi) / 2.0
            delta_mid = probe(mid)
            if delta_mid is None:
                hi, delta_hi = mid, math.inf
            elif delta_mid >= 0.0:
                hi, delta_hi = mid, delta_mid
            else:
                lo = mid
        at = pixel(hi)
        # reading: an off-screen hi (delta +inf) is rejected whatever the thickness.
        if at is not None and delta_hi <= thickness_at[at[0]][at[1]]:
            return k, b, hi, EndReason.HIT, False
        if second_hit(s):  # the refinement rejected layer 1: layer 2's slab at the sample
            return k, b, s, EndReason.HIT, True
    if not front:
        reason = EndReason.THICKNESS
    return k - 1, b, None, reason, False


def reference_trace_layers(gbuffer, *, method, params) -> dict:
    """:func:`ssr_reference.reference_trace` with ``thickness_mode`` and ``layers`` (same outputs; a hit on
    the second layer fetches ``second_color``). Also returns ``"second"``: (H, W) bool, the layer-2 hits."""
    if method not in METHODS:
        raise ValueError(f"method {method!r}: expected one of {METHODS}")
    camera = gbuffer.camera
    p = params.resolved(camera)
    height, width = gbuffer.height, gbuffer.width
    ndc = p.depth == "ndc"
    scene = occluding_depth(gbuffer, p.depth)
    thickness_at = reference_thickness(gbuffer, p)
    second = reference_second(gbuffer, p)
    out = empty_result(height, width)
    out["second"] = np.zeros((height, width), dtype=bool)

    for i, j, ray in reference_rays(gbuffer, p, out["end_reason"]):
        px, py, pz = (float(v) for v in ray.P)
        rx, ry, rz = (float(v) for v in ray.R)
        if method == "screen":
            ex, ey, ez = (float(v) for v in ray.E)
            x0, y0, x1, y1, k0, k1 = ray.x0, ray.y0, ray.x1, ray.y1, ray.k0, ray.k1
            D = max(abs(x1 - x0), abs(y1 - y0), 1e-6)
            ds, s_end = 1.0 / D, 1.0

            def screen_point(s, x0=x0, y0=y0, x1=x1, y1=y1, k0=k0, k1=k1):
                return x0 + s * (x1 - x0), y0 + s * (y1 - y0), k0 + s * (k1 - k0)

            def sample(s, screen_point=screen_point):
                x, y, kk = screen_point(s)
                return x, y, (camera.window_depth(-1.0 / kk) if ndc else 1.0 / kk)

            def point(s, screen_point=screen_point, k0=k0, k1=k1, ends=((px, ex), (py, ey), (pz, ez))):
                _, _, kk = screen_point(s)
                return tuple((a * k0 + s * (e * k1 - a * k0)) / kk for a, e in ends)
        else:
            ds, s_end = float(p.view_step), ray.L

            def point(s, o=(px, py, pz), r=(rx, ry, rz)):
                return o[0] + s * r[0], o[1] + s * r[1], o[2] + s * r[2]

            def sample(s, point=point):
                x, y, z = point(s)
                sx, sy, _ = camera.project(x, y, z)
                return sx, sy, (camera.window_depth(z) if ndc else -z)

        phase = SCREEN_PHASE if method == "screen" else 0.0
        k, b, s_hit, reason, on_second = _march(sample, ds, s_end, scene, thickness_at, second, width, height, p,
                                                (ray.x0, ray.y0), phase)
        out["march_steps"][i, j] = k
        out["refine_steps"][i, j] = b
        out["end_reason"][i, j] = reason
        if s_hit is None:
            continue
        hx, hy, _ = sample(s_hit)
        record_hit(out, i, j, hx, hy, point(s_hit), gbuffer, p)
        if on_second:
            out["second"][i, j] = True
            out["color"][i, j] = np.asarray(gbuffer.second_color[math.floor(hy), math.floor(hx)], dtype=np.float64)
    return out


def _dda_march(D, stride, offset, sample, ray_depth, at, params, origin):
    """tests/ssr_reference_dda.py's state machine with the layers' rules. ``at(x, y)`` returns
    ``(scene, T, second)`` at the sample's pixel (second None with one layer), or None off-screen.
    Returns ``(k, b, u_hit, reason, on_second)``."""
    k = b = 0
    front = True
    z_prev = ray_depth((1 + offset) * stride + SCREEN_PHASE - stride / 2.0)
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


def reference_dda_layers(gbuffer, *, params) -> dict:
    """tests/ssr_reference_dda.py's ``reference_dda_trace`` with ``thickness_mode`` and ``layers`` (the outputs
    of :func:`reference_trace_layers`, ``"second"`` included)."""
    camera = gbuffer.camera
    p = params.resolved(camera)
    height, width = gbuffer.height, gbuffer.width
    ndc = p.depth == "ndc"
    stride = float(np.float32(p.stride))
    jitter = float(np.float32(p.jitter))
    pattern = np.asarray(DDA_JITTER_PATTERN, dtype=np.float64) / 16.0
    scene = occluding_depth(gbuffer, p.depth)
    thickness_at = reference_thickness(gbuffer, p)
    second = reference_second(gbuffer, p)
    out = empty_result(height, width)
    out["second"] = np.zeros((height, width), dtype=bool)

    def at(x, y):
        if not (0.0 <= x < width and 0.0 <= y < height):
            return None
        r, c = math.floor(y), math.floor(x)
        return scene[r][c], thickness_at[r][c], (None if second is None else second[r][c])

    for i, j, ray in reference_rays(gbuffer, p, out["end_reason"]):
        P, E, x0, y0, x1, y1, k0, k1 = ray.P, ray.E, ray.x0, ray.y0, ray.x1, ray.y1, ray.k0, ray.k1
        D = max(abs(x1 - x0), abs(y1 - y0), 1e-6)
        dx, dy, dk = (x1 - x0) / D, (y1 - y0) / D, (k1 - k0) / D

        def sample(u, x0=x0, y0=y0, dx=dx, dy=dy):
            return x0 + u * dx, y0 + u * dy

        def ray_depth(u, k0=k0, dk=dk):
            kk = k0 + u * dk
            return camera.window_depth(-1.0 / kk) if ndc else 1.0 / kk

        def point(u, P=P, E=E, k0=k0, k1=k1, dk=dk, D=D):
            kk = k0 + u * dk
            return (P * k0 + (u / D) * (E * k1 - P * k0)) / kk

        offset = jitter * pattern[i % 4, j % 4]
        k, b, u_hit, reason, on_second = _dda_march(D, stride, offset, sample, ray_depth, at, p, (x0, y0))
        out["march_steps"][i, j] = k
        out["refine_steps"][i, j] = b
        out["end_reason"][i, j] = reason
        if u_hit is None:
            continue
        hx, hy = sample(u_hit)
        record_hit(out, i, j, hx, hy, point(u_hit), gbuffer, p)
        if on_second:
            out["second"][i, j] = True
            out["color"][i, j] = np.asarray(gbuffer.second_color[math.floor(hy), math.floor(hx)], dtype=np.float64)
    return out


def _hiz_march(pyramid, window, thickness_at, second, camera, params, x0, y0, dx, dy, k0, dk, width, height):
    """tests/ssr_reference_hiz.py's traversal with the layers' rules. Returns ``(k, s_hit, reason, on_second)``."""
    top = params.hiz_levels - 1
    ndc = params.depth == "ndc"
    eps = HIZ_CROSS_EPSILON

    def point(s):
        return x0 + s * dx, y0 + s * dy, k0 + s * dk

    def off(x, y):
        return not (0.0 <= x < width and 0.0 <= y < height)

    def cell_exit(s, level):
        size = float(1 << level)
        x, y, _ = point(s)
        cx, cy = math.floor(x / size), math.floor(y / size)
        tx = ((cx + (1 if dx >= 0 else 0)) * size + (eps if dx >= 0 else -eps) - x0) / dx if dx != 0 else math.inf
        ty = ((cy + (1 if dy >= 0 else 0)) * size + (eps if dy >= 0 else -eps) - y0) / dy if dy != 0 else math.inf
        return min(tx, ty)

    def plane(zmin):
        return (1.0 / zmin - k0) / dk if dk < 0 else math.inf

    k, level, front = 0, 0, True
    s = cell_exit(0.0, 0)
    if s > 1.0:
        return 0, None, EndReason.END, False
    if off(*point(s)[:2]):
        return 0, None, EndReason.OFFSCREEN, False
    reason = None
    while True:
        k += 1
        x, y, kk = point(s)
        size = 1 << level
        row, col = math.floor(y) // size, math.floor(x) // size
        zmin = pyramid[level][row][col]
        ray = 1.0 / kk
        behind = ray >= zmin
        moved = True
        if level == 0 and math.hypot(x - x0, y - y0) < params.min_hit_distance:
            front = True
            s = cell_exit(s, 0)
        elif behind:
            if level > 0:
                level -= 1
                moved = False
            else:
                compared = camera.window_depth(-1.0 / kk) if ndc else ray
                delta = compared - (window[row][col] if ndc else zmin)
                if front and delta <= thickness_at[row][col]:
                    return k, s, EndReason.HIT, False
                if second is not None and 0.0 <= compared - second[row][col] <= params.thickness:
                    return k, s, EndReason.HIT, True  # a wall read without a layer-1 hit meets layer 2's slab
                front = False
                s = cell_exit(s, 0)
        else:
            front = True
            s_plane, s_exit = plane(zmin), cell_exit(s, level)
            if min(s_plane, s_exit) > 1.0:
                reason = EndReason.END
                break
            if s_plane < s_exit:
                if level == 0:
                    if off(*point(s_plane)[:2]):
                        reason = EndReason.OFFSCREEN
                        break
                    return k, s_plane, EndReason.HIT, False
                s = s_plane
                level -= 1
            else:
                s = s_exit
                level = min(level + 1, top)
        if moved:
            if s > 1.0:
                reason = EndReason.END
                break
            if off(*point(s)[:2]):
                reason = EndReason.OFFSCREEN
                break
        if k >= params.max_steps:
            reason = EndReason.BUDGET
            break
    return k, None, (reason if front else EndReason.THICKNESS), False


def reference_hiz_layers(gbuffer, *, params) -> dict:
    """tests/ssr_reference_hiz.py's ``reference_trace_hiz`` with ``thickness_mode`` and ``layers`` (the outputs
    of :func:`reference_trace_layers`, ``"second"`` included)."""
    camera = gbuffer.camera
    p = params.resolved(camera)
    height, width = gbuffer.height, gbuffer.width
    valid = np.asarray(gbuffer.valid, dtype=bool)
    linear = np.where(valid, np.asarray(gbuffer.linear_depth, dtype=np.float64), np.inf)
    pyramid = [level.tolist() for level in brute_force_pyramid(linear, p.hiz_levels)]
    window = np.where(valid, np.asarray(gbuffer.depth, dtype=np.float64), np.inf).tolist()
    thickness_at = reference_thickness(gbuffer, p)
    second = reference_second(gbuffer, p)
    out = empty_result(height, width)
    out["second"] = np.zeros((height, width), dtype=bool)
    for i, j, ray in reference_rays(gbuffer, p, out["end_reason"]):
        P, E, x0, y0, x1, y1, k0, k1 = ray.P, ray.E, ray.x0, ray.y0, ray.x1, ray.y1, ray.k0, ray.k1
        k, s_hit, reason, on_second = _hiz_march(pyramid, window, thickness_at, second, camera, p, x0, y0, x1 - x0,
                                                 y1 - y0, k0, k1 - k0, width, height)
        out["march_steps"][i, j] = k
        out["end_reason"][i, j] = reason
        if s_hit is None:
            continue
        x, y = x0 + s_hit * (x1 - x0), y0 + s_hit * (y1 - y0)
        kk = k0 + s_hit * (k1 - k0)
        record_hit(out, i, j, x, y, (P * k0 + s_hit * (E * k1 - P * k0)) / kk, gbuffer, p)
        if on_second:
            out["second"][i, j] = True
            out["color"][i, j] = np.asarray(gbuffer.second_color[math.floor(y), math.floor(x)], dtype=np.float64)
    return out


def reference_linear_layers(gbuffer, *, params) -> dict:
    """tests/ssr_reference_linear.py's ``reference_trace_linear`` with ``thickness_mode`` and ``layers`` (the
    outputs of :func:`reference_trace_layers`, ``"second"`` included): the final point's clamped nearest texel
    gives ``T`` and, for a crossing rejected for thickness, the second layer's slab test."""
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
    out["second"] = np.zeros((height, width), dtype=bool)
    for i, j, ray in reference_rays(gbuffer, p, out["end_reason"]):
        P, E, x0, y0, x1, y1, k0, k1 = ray.P, ray.E, ray.x0, ray.y0, ray.x1, ray.y1, ray.k0, ray.k1
        dx, dy = x1 - x0, y1 - y0
        cx = ((width - x0) / dx if dx > 0 else math.inf) if dx >= 0 else -x0 / dx
        cy = ((height - y0) / dy if dy > 0 else math.inf) if dy >= 0 else -y0 / dy
        c = min(1.0, cx, cy)
        seg_x, seg_y, seg_k = c * dx, c * dy, c * (k1 - k0)
        steps = max(2, min(p.linear_steps, math.floor(math.hypot(seg_x, seg_y))))

        def point(t, seg_x=seg_x, seg_y=seg_y, seg_k=seg_k, x0=x0, y0=y0, k0=k0):
            k = k0 + t * seg_k
            ray = camera.window_depth(-1.0 / k) if ndc else 1.0 / k
            return x0 + t * seg_x, y0 + t * seg_y, ray

        def sample(t, point=point):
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
            out["second"][i, j] = True
            out["color"][i, j] = np.asarray(gbuffer.second_color[pixel], dtype=np.float64)
    return out
