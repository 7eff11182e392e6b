"""Dr.Jit SSR kernels, one module per family of marches.

The contract of a kernel (named by :attr:`ssrtruth.vocabulary.Method.kernel`):
``function(gbuffer, params, *, method) -> dict``, with ``params`` already
resolved for the G-buffer's camera (:meth:`ssrtruth.ssr_params.SSRParams.resolved`),
returning the flat full-size numpy arrays of :data:`OUTPUTS` (row-major over
the image; pixels that are not traced keep the fill values). The driver
:func:`ssrtruth.ssr.trace` checks the inputs, times the kernel and reshapes
the outputs into a :class:`~ssrtruth.buffers.Trace`. Kernels are pure: arrays
and a parameter object in, arrays out; the algorithm each implements is
specified in :mod:`ssrtruth.ssr_params` and mirrored by a numpy reference in
the tests.
"""

from __future__ import annotations

import numpy as np

from ssrtruth._array import clip, minimum

__all__ = ["OUTPUTS", "edge_confidence", "empty_outputs", "scatter_outputs"]

#: Output name -> (channels, dtype, value where the pixel has no hit).
OUTPUTS = {
    "hit": (1, np.bool_, False),
    "hit_pixel": (2, np.float32, np.nan),
    "hit_position": (3, np.float32, 0.0),
    "march_steps": (1, np.int32, 0),
    "refine_steps": (1, np.int32, 0),
    "color": (3, np.float32, 0.0),
    "confidence": (1, np.float32, 0.0),
    "end_reason": (1, np.int32, 0),  # ssrtruth.vocabulary.EndReason; 0: not traced
}


def edge_confidence(x, y, width: int, height: int, edge_fade, *, scale=None):
    """The thesis's screen-edge fade: 1 inside, falling linearly to 0 at the
    border over ``edge_fade * min(W, H)`` pixels (numpy or Dr.Jit arrays).

    ``scale`` may pass ``1 / (edge_fade * min(W, H))`` precomputed (an opaque
    kernel input, so that new values reuse the kernel).
    """
    if edge_fade <= 0:
        return x * 0.0 + 1.0
    if scale is None:
        scale = 1.0 / (edge_fade * min(width, height))
    edge = minimum(minimum(x, width - x), minimum(y, height - y))
    return clip(edge * scale, 0.0, 1.0)


def empty_outputs(pixels: int) -> dict:
    """:data:`OUTPUTS` for an image of ``pixels`` pixels none of which is traced."""
    return {name: np.full(pixels * channels, fill, dtype=dtype) for name, (channels, dtype, fill) in OUTPUTS.items()}


def scatter_outputs(xp, dr, index_of_ray, pixels: int, *, hit, x, y, position, march_steps, refine_steps, color,
                    confidence, end_reason) -> dict:
    """Scatter per-ray results (Dr.Jit arrays, one lane per ray) into full-size outputs.

    ``index_of_ray`` (UInt32) is each ray's pixel index; ``x, y`` the hit's
    screen point (NaN is written where there is no hit), ``position`` its
    view-space point (0 without a hit), ``end_reason`` an
    :class:`~ssrtruth.vocabulary.EndReason` code. Returns flat numpy arrays of
    :data:`OUTPUTS`.
    """
    Float, Int32, Bool = xp.Float, xp.Int32, xp.Bool
    nan = float("nan")
    values = {
        "hit": (Bool, hit),
        "hit_pixel": (Float, (dr.select(hit, x, nan), dr.select(hit, y, nan))),
        "hit_position": (Float, dr.select(hit, position, 0.0)),
        "march_steps": (Int32, Int32(march_steps)),
        "refine_steps": (Int32, Int32(refine_steps)),
        "color": (Float, color),
        "confidence": (Float, confidence),
        "end_reason": (Int32, Int32(end_reason)),
    }
    # Materialise every target before the first scatter.
    results = {key: dr.full(kind, OUTPUTS[key][2], pixels * OUTPUTS[key][0]) for key, (kind, _) in values.items()}
    dr.eval(*results.values())
    for key, (_, value) in values.items():
        channels = OUTPUTS[key][0]
        if channels == 1:
            dr.scatter(results[key], value, index_of_ray)
        else:
            for c in range(channels):
                dr.scatter(results[key], value[c], index_of_ray * channels + c)
    dr.eval(*results.values())
    return {key: value.numpy() for key, value in results.items()}
