"""SSR in Dr.Jit: the one entry point :func:`trace` for every method of
:data:`ssrtruth.vocabulary.METHODS`.

:func:`trace` checks the G-buffer, resolves the parameters for its camera,
runs the method's kernel (:mod:`ssrtruth.kernels`) and returns a
:class:`~ssrtruth.buffers.Trace`. The algorithms are specified in
:mod:`ssrtruth.ssr_params`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .buffers import GBuffer, Trace
from .camera import Camera
from .exceptions import InputError
from .ssr_params import SSRParams
from .vocabulary import check_method

__all__ = ["Trace", "trace", "check_gbuffer"]


def check_gbuffer(gbuffer: GBuffer, camera: Camera | None = None, *, source: str = "G-buffer") -> None:
    """Refuse G-buffers SSR cannot trace: non-finite depth or normals, or
    positions that do not belong to the camera they claim.

    Raises
    ------
    InputError
    """
    camera = camera or gbuffer.camera
    if camera.size != gbuffer.camera.size:
        raise InputError(f"{source}: size {gbuffer.camera.size} does not match the camera's {camera.size}")
    for name in ("depth", "linear_depth", "normal", "position"):
        value = getattr(gbuffer, name)
        bad = ~np.isfinite(value)
        if bad.any():
            where = np.argwhere(bad)[0]
            raise InputError(f"{source}: {name} has {int(bad.sum())} NaN/Inf values (first at row {where[0]}, "
                             f"column {where[1]})")
    valid = gbuffer.valid
    if not valid.any():
        return
    # A sample of valid pixels must reproject onto their own pixel centres.
    rows, cols = np.nonzero(valid)
    pick = np.linspace(0, rows.size - 1, min(rows.size, 4096)).astype(np.int64)
    rows, cols = rows[pick], cols[pick]
    p = gbuffer.position[rows, cols].astype(np.float64)
    if np.any(p[:, 2] >= 0):
        raise InputError(f"{source}: positions behind the camera; is this a view-space position map?")
    projected = camera.view_to_pixel(p)
    error = np.max(np.abs(projected[:, :2] - np.stack([cols + 0.5, rows + 0.5], axis=1)))
    if error > 0.05:
        raise InputError(f"{source}: positions do not project to their pixels under the camera of the metadata "
                         f"(off by up to {error:.2f} px): G-buffer and camera do not belong together")
    depth_error = np.max(np.abs(projected[:, 2] - gbuffer.depth[rows, cols]))
    if depth_error > 1e-3:
        raise InputError(f"{source}: depth does not match the positions under the camera's near/far "
                         f"(off by up to {depth_error:.2e})")


def _release_cached_blocks() -> None:
    """Return Dr.Jit's cached blocks to the system: the kernel's inputs (uploaded depth, positions,
    normals, colours) and loop state are free once it returns, but Dr.Jit keeps freed blocks for
    re-use, so they would stay resident for the rest of the run (the outputs are numpy views and
    stay allocated)."""
    import sys

    drjit = sys.modules.get("drjit")
    if drjit is not None:
        drjit.flush_malloc_cache()


def trace(gbuffer: GBuffer, camera: Camera | None = None, *, method: str = "screen",
          params: SSRParams | None = None, checked: bool = False) -> Trace:
    """Trace the reflective pixels of a G-buffer with an SSR method.

    Parameters
    ----------
    gbuffer : GBuffer
    camera : Camera, optional
        Must be the G-buffer's camera (default).
    method : str
        A name of :data:`ssrtruth.vocabulary.METHODS`.
    params : SSRParams, optional
    checked : bool
        The G-buffer is known to be traceable (the renderer's own, made in
        this process): skip :func:`check_gbuffer` (about 30 ms at 1280x720,
        paid per method and frame on camera paths otherwise).

    Returns
    -------
    Trace
        ``seconds`` holds the kernel's wall time (upload, march, outputs).
    """
    import time

    kernel = check_method(method).load_kernel()
    camera = camera or gbuffer.camera
    if camera != gbuffer.camera:
        raise InputError("camera: differs from the G-buffer's camera")
    if not checked:
        check_gbuffer(gbuffer, camera)
    params = (params or SSRParams()).resolved(camera)
    start = time.perf_counter()
    if params.glossy == "stochastic":
        from .glossy_ssr import glossy_pixels, trace_stochastic

        traced, cut = glossy_pixels(gbuffer, params)
        mirror_only = dataclasses.replace(gbuffer, reflective=gbuffer.reflective & ~traced & ~cut)
        out = trace_stochastic(gbuffer, params, kernel, method=method,
                               mirror=kernel(mirror_only, params, method=method))
    else:
        out = kernel(gbuffer, params, method=method)
    seconds = time.perf_counter() - start
    _release_cached_blocks()
    h, w = camera.height, camera.width
    result = Trace(method=method, params=params, hit=out["hit"].reshape(h, w),
                 hit_pixel=out["hit_pixel"].reshape(h, w, 2), hit_position=out["hit_position"].reshape(h, w, 3),
                 march_steps=out["march_steps"].reshape(h, w), refine_steps=out["refine_steps"].reshape(h, w),
                 color=out["color"].reshape(h, w, 3), confidence=out["confidence"].reshape(h, w),
                 end_reason=out["end_reason"].reshape(h, w), seconds=seconds)
    if params.glossy == "mip":
        from .glossy_ssr import apply_mip

        start = time.perf_counter()
        result = apply_mip(gbuffer, result, params)
        result.seconds = seconds + time.perf_counter() - start
    elif params.glossy == "blur":  # the resolve blurs; the cut-off is the trace's
        from .glossy_ssr import cut_off, glossy_pixels

        cut_off(result, glossy_pixels(gbuffer, params)[1])
    return result
