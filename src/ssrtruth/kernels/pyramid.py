"""The min-depth pyramid of the ``hiz`` march (a pure numpy function).

Each texel of a coarser level is the minimum (the nearest surface: depths are
positive, linear) of the 2x2 texels below it that exist, so at odd sizes the
last row or column of a level covers only what is left of the image and no
pixel is lost: level ``l`` has ``ceil(H / 2^l) x ceil(W / 2^l)`` texels and
texel ``(r, c)`` is the minimum over the pixels ``[r 2^l, (r+1) 2^l) x
[c 2^l, (c+1) 2^l)``. Cell edges therefore sit at multiples of ``2^l`` pixels
on every level, which the traversal relies on (FidelityFX SPD keeps the same
footprint by folding a 3x3 block at odd edges; padding with ``+inf`` is
equivalent and keeps the cells regular). Specified in :mod:`ssrtruth.ssr_params`.
"""

from __future__ import annotations

import numpy as np

from ssrtruth.exceptions import InputError
from ssrtruth.ssr_params import hiz_level_limit

__all__ = ["min_depth_pyramid", "flatten_pyramid"]


def min_depth_pyramid(depth: np.ndarray, *, levels: int) -> list[np.ndarray]:
    """The min-depth pyramid of a depth buffer.

    Parameters
    ----------
    depth : (H, W) array
        Positive depth (linear, scene units); ``+inf`` where nothing is
        (background never occludes). Converted to float32.
    levels : int
        Number of levels, level 0 being ``depth`` itself; between 1 and
        :func:`ssrtruth.ssr_params.hiz_level_limit` of the size.

    Returns
    -------
    list of (ceil(H / 2^l), ceil(W / 2^l)) float32 arrays
        Level ``l`` at index ``l``.

    Raises
    ------
    InputError
        For a depth that is not 2-D, has NaNs, or a level count the size does not allow.
    """
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2 or depth.size == 0:
        raise InputError.for_parameter("depth", f"shape {depth.shape}", "must be a non-empty (H, W) array")
    if np.isnan(depth).any():
        raise InputError.for_parameter("depth", None, "has NaN values")
    height, width = depth.shape
    limit = hiz_level_limit(width, height)
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or not 1 <= levels <= limit:
        raise InputError.for_parameter("levels", levels, f"must be an integer between 1 and {limit} for a "
                                       f"{width}x{height} image")
    pyramid = [depth]
    for _ in range(1, levels):
        finer = pyramid[-1]
        h, w = finer.shape
        # Pad to even sizes with +inf: a missing child never wins the minimum.
        padded = np.full((h + h % 2, w + w % 2), np.inf, dtype=np.float32)
        padded[:h, :w] = finer
        blocks = padded.reshape(padded.shape[0] // 2, 2, padded.shape[1] // 2, 2)
        pyramid.append(blocks.min(axis=(1, 3)))
    return pyramid


def flatten_pyramid(pyramid: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All levels in one flat float32 array (row-major, level after level) for a kernel's gathers.

    Returns
    -------
    values : (sum of texels,) float32
    offsets : (levels,) uint32
        Index of each level's texel (0, 0) in ``values``.
    widths : (levels,) uint32
        Texels per row of each level.
    """
    sizes = [level.size for level in pyramid]
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.uint32)
    widths = np.array([level.shape[1] for level in pyramid], dtype=np.uint32)
    values = np.concatenate([level.ravel() for level in pyramid]).astype(np.float32)
    return values, offsets, widths
