"""Checks that the SSR method tests share (test_ssr_kernels, test_ssr_dda,
test_ssr_hiz, test_ssr_linear, test_raster_ssr): kernel re-use, the GLSL pass
and the Dr.Jit kernel on the same G-buffer, and the module's uploaded G-buffers.
"""

from __future__ import annotations

import numpy as np

__all__ = ["assert_kernel_reused", "glsl_and_drjit", "reference_agreement", "upload_cache"]


def reference_agreement(ours, reference: dict, reflective: np.ndarray) -> dict:
    """How a kernel's :class:`~ssrtruth.buffers.Trace` agrees with a numpy reference
    (the dict of tests/ssr_reference*.py) on the ``reflective`` (H, W) pixels.

    Returns
    -------
    dict
        ``hit``, ``steps``, ``reason``: shares (float in [0, 1]) of reflective pixels
        with the same hit flag, the same march *and* refinement step counts, the
        same end reason; ``steps_differ``, ``reasons_differ``: (H, W) bool masks of
        the reflective pixels where they differ (for failure images); ``both``: (H, W)
        bool, hits of both; ``pixel``: (n,) float, the larger of the x and y
        differences of the hit points at each common hit (pixels).
    """
    same_steps = (ours.march_steps == reference["march_steps"]) & (ours.refine_steps == reference["refine_steps"])
    same_reason = ours.end_reason == reference["end_reason"]
    both = ours.hit & reference["hit"]
    return {
        "hit": float((ours.hit == reference["hit"])[reflective].mean()),
        "steps": float(same_steps[reflective].mean()),
        "reason": float(same_reason[reflective].mean()),
        "steps_differ": ~same_steps & reflective,
        "reasons_differ": ~same_reason & reflective,
        "both": both,
        "pixel": np.abs(ours.hit_pixel[both] - reference["hit_pixel"][both]).max(axis=-1),
    }


def assert_kernel_reused(gbuffer, method: str, params):
    """Trace ``gbuffer`` with ``method`` and ``params`` with Dr.Jit's kernel history
    on, and check that every kernel launched came from the cache (the test compiled
    the kernel with other parameter values before) and that the march kernel (over
    100 operations) ran. Returns the :class:`~ssrtruth.buffers.Trace`."""
    import drjit as dr

    from ssrtruth.ssr import trace

    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()  # clear
        result = trace(gbuffer, method=method, params=params)
        launched = [k for k in dr.kernel_history() if "cache_hit" in k]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert any(k["operation_count"] > 100 for k in launched), "the march kernel should have run"
    assert all(k["cache_hit"] for k in launched), [(k["cache_hit"], k["operation_count"], k["size"])
                                                   for k in launched]
    return result


def glsl_and_drjit(ctx, gbuffer, method: str, params):
    """``(glsl, drjit)``: the GLSL pass on ``gbuffer`` uploaded to ``ctx`` (released
    afterwards) and the Dr.Jit kernel, both :class:`~ssrtruth.buffers.Trace`."""
    from ssrtruth.raster.ssr import trace as glsl_trace
    from ssrtruth.raster.textures import upload_gbuffer
    from ssrtruth.ssr import trace

    textures = upload_gbuffer(ctx, gbuffer)
    try:
        glsl = glsl_trace(ctx, textures, method=method, params=params)
    finally:
        textures.release()
    return glsl, trace(gbuffer, method=method, params=params)


def upload_cache(gl_session, render_cache):
    """The body of a module-scoped ``uploaded`` fixture (``yield from``): yields
    ``get(scene) -> (gbuffer, GBufferTextures)``, the 320x180 Mitsuba G-buffer and
    its upload, each once; releases the textures at teardown."""
    from ssrtruth.raster.textures import upload_gbuffer

    cache = {}

    def get(scene: str):
        if scene not in cache:
            gbuffer = render_cache(scene)[1]
            cache[scene] = (gbuffer, upload_gbuffer(gl_session, gbuffer))
        return cache[scene]

    yield get
    with gl_session:  # current, as in gl_context (tests/conftest.py)
        for _, textures in cache.values():
            textures.release()


def trace_agreement(glsl, drjit, reflective) -> dict:
    """How two traces of one G-buffer agree (GLSL against Dr.Jit): shares of the reflective pixels with the
    same hit flag, step counts and end reason; over the common hits the largest hit-pixel (pixels),
    hit-position and confidence differences and the share of identical colours."""
    both = glsl.hit & drjit.hit
    distance = np.hypot(*(glsl.hit_pixel - drjit.hit_pixel)[both].T)
    same_steps = (glsl.march_steps == drjit.march_steps) & (glsl.refine_steps == drjit.refine_steps)
    return {
        "hit_mask_share": float((glsl.hit == drjit.hit)[reflective].mean()),
        "hit_pixel": float(distance.max(initial=0.0)),
        "step_share": float(same_steps[reflective].mean()),
        "end_reason_share": float((glsl.end_reason == drjit.end_reason)[reflective].mean()),
        "hit_position": float(np.linalg.norm(glsl.hit_position - drjit.hit_position, axis=-1)[both].max(initial=0.0)),
        "confidence": float(np.abs(glsl.confidence - drjit.confidence)[both].max(initial=0.0)),
        "color_share": float(np.all(glsl.color == drjit.color, axis=-1)[both].mean()) if both.any() else 1.0,
    }
