"""Plain-numpy reference of the ``hiz`` march and its min-depth pyramid.

Written from the specification in :mod:`ssrtruth.ssr_params` only (never from
:mod:`ssrtruth.kernels.hiz`), one Python loop per ray, in float64, so that the
tests can check the Dr.Jit kernel pixel for pixel. The pyramid here is the
brute-force minimum over each texel's footprint, not the 2x2 recursion of
:func:`ssrtruth.kernels.pyramid.min_depth_pyramid`, so it checks that too.
Where the specification leaves a choice open, the choice is marked ``# reading:``.
"""

from __future__ import annotations

import math

import numpy as np
from ssr_reference import empty_result, record_hit, record_second, reference_rays, reference_second, reference_thickness

from ssrtruth.ssr_params import HIZ_CROSS_EPSILON
from ssrtruth.vocabulary import EndReason

__all__ = ["brute_force_pyramid", "reference_trace_hiz"]


def brute_force_pyramid(depth: np.ndarray, levels: int) -> list[np.ndarray]:
    """Level ``l`` texel ``(r, c)``: the minimum of ``depth`` over rows
    ``[r 2^l, (r+1) 2^l)`` and columns ``[c 2^l, (c+1) 2^l)`` (clipped to the image)."""
    height, width = depth.shape
    pyramid = []
    for level in range(levels):
        cell = 1 << level
        rows, cols = -(-height // cell), -(-width // cell)
        texels = np.empty((rows, cols), dtype=np.float64)
        for r in range(rows):
            for c in range(cols):
                texels[r, c] = depth[r * cell:(r + 1) * cell, c * cell:(c + 1) * cell].min()
        pyramid.append(texels)
    return pyramid


def _march(pyramid, window, thickness_at, second, camera, params, x0, y0, dx, dy, k0, dk, width, height):
    """The specification's traversal for one ray (``thickness_at``, ``second``: as
    :func:`ssr_reference.reference_thickness`, :func:`~ssr_reference.reference_second`).
    Returns ``(k, s_hit, reason, on_second)``."""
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
    s = cell_exit(0.0, 0)  # leave the origin's own pixel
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
            front = True  # too near the origin to start a hit: cross the pixel
            s = cell_exit(s, 0)
        elif behind:
            if level > 0:
                level -= 1
                moved = False
            else:
                # reading: the ray's window depth is that of view z = -1/k, as `screen`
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
                        # in the overshoot band past the pixel's edge, off the screen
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


def reference_trace_hiz(gbuffer, *, params) -> dict:
    """Run the ``hiz`` march of the specification on every reflective pixel.

    Parameters
    ----------
    gbuffer : ssrtruth.buffers.GBuffer
    params : ssrtruth.ssr_params.SSRParams
        ``None`` fields are resolved from ``gbuffer.camera``.

    Returns
    -------
    dict of numpy arrays
        As :func:`ssr_reference.reference_trace`: ``hit``, ``hit_pixel``
        (H, W, 2), ``hit_position`` (H, W, 3), ``march_steps`` (depth reads),
        ``refine_steps`` (0), ``color``, ``confidence``, ``end_reason``, ``second``.
    """
    camera = gbuffer.camera
    p = params.resolved(camera)
    height, width = gbuffer.height, gbuffer.width
    valid = np.asarray(gbuffer.valid, dtype=bool)
    linear = np.where(valid, np.asarray(gbuffer.linear_depth, dtype=np.float64), np.inf)
    # reading: the pyramid holds the float32 depths the G-buffer stores (exactly representable in float64)
    pyramid = [level.tolist() for level in brute_force_pyramid(linear, p.hiz_levels)]
    window = np.where(valid, np.asarray(gbuffer.depth, dtype=np.float64), np.inf).tolist()
    thickness_at = reference_thickness(gbuffer, p)
    second = reference_second(gbuffer, p)
    out = empty_result(height, width)
    for i, j, ray in reference_rays(gbuffer, p, out["end_reason"]):
        P, E, x0, y0, x1, y1, k0, k1 = ray.P, ray.E, ray.x0, ray.y0, ray.x1, ray.y1, ray.k0, ray.k1
        k, s_hit, reason, on_second = _march(pyramid, window, thickness_at, second, camera, p, x0, y0, x1 - x0,
                                             y1 - y0, k0, k1 - k0, width, height)
        out["march_steps"][i, j] = k
        out["end_reason"][i, j] = reason
        if s_hit is None:
            continue
        x, y = x0 + s_hit * (x1 - x0), y0 + s_hit * (y1 - y0)
        assert 0 <= x < width and 0 <= y < height, f"hit off the screen at pixel {(i, j)}: {(x, y)}"
        kk = k0 + s_hit * (k1 - k0)
        record_hit(out, i, j, x, y, (P * k0 + s_hit * (E * k1 - P * k0)) / kk, gbuffer, p)
        if on_second:
            record_second(out, i, j, (math.floor(y), math.floor(x)), gbuffer)
    return out
