"""Plain-numpy port of ``examples/ssr_linear.glsl``, the example user shader.

Written from the shader's text and the user-shader interface
(``raster/shaders/user_ssr_template.glsl``) only, in float64 and vectorised
over the rays (one numpy step per march step), so that the tests can check the
raster pipeline's user-shader path (compile, uniforms, G-buffer samplers, the
UV convention, the adapter pass, the read-back) against it pixel for pixel.
"""

from __future__ import annotations

import numpy as np

from ssrtruth.vocabulary import EndReason

__all__ = ["reference_trace_user_linear"]


def reference_trace_user_linear(gbuffer, *, params) -> dict:
    """Run ``examples/ssr_linear.glsl`` on every reflective pixel of ``gbuffer``.

    Parameters
    ----------
    gbuffer : ssrtruth.buffers.GBuffer
    params : ssrtruth.ssr_params.SSRParams
        ``None`` fields are resolved from ``gbuffer.camera`` (the shader reads
        ``max_steps``, ``thickness`` and ``max_distance``).

    Returns
    -------
    dict of numpy arrays, as ``tests/ssr_reference.py``'s ``reference_trace``:
    ``hit`` (H, W) bool; ``hit_pixel`` (H, W, 2) project pixels (x right, y down),
    NaN without a hit; ``hit_position`` (H, W, 3) view space, 0 without;
    ``march_steps``, ``refine_steps`` (H, W) int32; ``color`` (H, W, 3): the
    G-buffer colour at the hit pixel (the shader writes none); ``confidence``
    (H, W), 1 on hits; ``end_reason`` (H, W) int32.
    """
    camera = gbuffer.camera
    p = params.resolved(camera)
    height, width = gbuffer.height, gbuffer.width
    projection = np.asarray(camera.projection_matrix, dtype=np.float64)
    valid = np.asarray(gbuffer.valid, dtype=bool)
    linear_depth = np.asarray(gbuffer.linear_depth, dtype=np.float64)

    rows, cols = np.nonzero(gbuffer.reflective)
    origin = np.asarray(gbuffer.position, dtype=np.float64)[rows, cols]
    normal = np.asarray(gbuffer.normal, dtype=np.float64)[rows, cols]
    incident = origin / np.linalg.norm(origin, axis=-1, keepdims=True)
    # GLSL reflect(I, N) = I - 2 dot(N, I) N
    direction = incident - 2.0 * np.sum(normal * incident, axis=-1, keepdims=True) * normal
    step_length = p.max_distance / p.max_steps

    count = rows.size
    active = np.ones(count, dtype=bool)
    reason = np.full(count, int(EndReason.END), dtype=np.int32)
    taken = np.zeros(count, dtype=np.int32)
    hit = np.zeros(count, dtype=bool)
    hit_uv = np.zeros((count, 2))
    hit_point = np.zeros((count, 3))
    for i in range(1, p.max_steps + 1):
        if not active.any():
            break
        point = origin + direction * (step_length * i)
        active &= ~(point[:, 2] > -camera.near)  # in front of the near plane: the ray's end (reason END)
        clip = point @ projection[:3, :3].T + projection[:3, 3]
        w = point @ projection[3, :3] + projection[3, 3]
        with np.errstate(invalid="ignore", divide="ignore"):
            uv = clip[:, :2] / w[:, None] * 0.5 + 0.5
        outside = np.any((uv < 0.0) | (uv >= 1.0), axis=-1)
        offscreen = active & outside
        reason[offscreen] = EndReason.OFFSCREEN
        active &= ~offscreen
        taken[active] = i
        # The sample's texel (GL: column, row from the bottom) as a numpy (row, column).
        safe = np.where(active[:, None], uv, 0.0)
        column = np.clip(np.floor(safe[:, 0] * width).astype(np.int64), 0, width - 1)
        row = height - 1 - np.clip(np.floor(safe[:, 1] * height).astype(np.int64), 0, height - 1)
        behind = -point[:, 2] - linear_depth[row, column]
        found = active & valid[row, column] & (behind > 0.0) & (behind < p.thickness)
        hit[found] = True
        hit_uv[found] = uv[found]
        hit_point[found] = point[found]
        reason[found] = EndReason.HIT
        active &= ~found

    out = {
        "hit": np.zeros((height, width), dtype=bool),
        "hit_pixel": np.full((height, width, 2), np.nan),
        "hit_position": np.zeros((height, width, 3)),
        "march_steps": np.zeros((height, width), dtype=np.int32),
        "refine_steps": np.zeros((height, width), dtype=np.int32),
        "color": np.zeros((height, width, 3)),
        "confidence": np.zeros((height, width)),
        "end_reason": np.zeros((height, width), dtype=np.int32),
    }
    out["hit"][rows, cols] = hit
    out["march_steps"][rows, cols] = taken
    out["end_reason"][rows, cols] = reason
    # UV (origin bottom-left corner) -> project pixels (x right, y down from the top).
    x = hit_uv[:, 0] * width
    y = (1.0 - hit_uv[:, 1]) * height
    hr, hc = rows[hit], cols[hit]
    out["hit_pixel"][hr, hc] = np.stack([x[hit], y[hit]], axis=-1)
    out["hit_position"][hr, hc] = hit_point[hit]
    out["confidence"][hr, hc] = 1.0
    pixel_row = np.clip(np.floor(y[hit]).astype(np.int64), 0, height - 1)
    pixel_col = np.clip(np.floor(x[hit]).astype(np.int64), 0, width - 1)
    out["color"][hr, hc] = np.asarray(gbuffer.color, dtype=np.float64)[pixel_row, pixel_col]
    return out
