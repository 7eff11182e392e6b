"""Where each exact mirror ray lands, relative to what the camera sees.

Every reflective pixel gets exactly one ground-truth category
(``docs/ARCHITECTURE.md``, "Failure classes"); it depends on the truth and the G-buffer only, not on any
SSR method, so it is defined here once and the error module pairs it with SSR's
outcome.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from .buffers import GBuffer, Truth

__all__ = ["Category", "CategoryTolerance", "truth_categories", "CATEGORY_COLORS"]


class Category(IntEnum):
    """Stable integer codes (EXR ``class`` channel, JSON, legends)."""

    NOT_REFLECTIVE = 0
    ESCAPED = 1    #: the mirror ray leaves the scene (environment)
    OFFSCREEN = 2  #: it hits geometry outside the view frustum or behind the camera
    BACKFACE = 3   #: it hits a surface facing away from the camera: never in a G-buffer
    OCCLUDED = 4   #: front-facing, in the frustum, but the G-buffer holds something nearer there
    VISIBLE = 5    #: the hit point is what the G-buffer shows at its pixel


#: One colour per category (sRGB 0-255), shared by every picture and legend.
CATEGORY_COLORS = {
    Category.NOT_REFLECTIVE: (40, 40, 40),
    Category.ESCAPED: (86, 180, 233),
    Category.OFFSCREEN: (230, 159, 0),
    Category.BACKFACE: (204, 121, 167),
    Category.OCCLUDED: (213, 94, 0),
    Category.VISIBLE: (0, 158, 115),
}


@dataclass(frozen=True)
class CategoryTolerance:
    """How close a hit must be to the G-buffer to count as visible.

    Attributes
    ----------
    depth_relative : float
        The G-buffer's linear depth at the hit's pixel may be nearer than the
        hit by this fraction of the hit's depth before the hit counts as
        occluded (absorbs pixel snapping on sloped surfaces). Default 0.02.
    facing_cosine : float
        A hit is back-facing when ``n . (hit - eye) / |hit - eye| > facing_cosine``
        (``n`` turned towards the mirror point). Default 0: exactly edge-on
        surfaces count as front-facing.
    """

    depth_relative: float = 0.02
    facing_cosine: float = 0.0

    def __post_init__(self):
        if not 0.0 <= self.depth_relative < 1.0:
            raise ValueError(f"depth_relative {self.depth_relative}: must be in [0, 1)")


def truth_categories(gbuffer: GBuffer, truth: Truth, *, tolerance: CategoryTolerance | None = None) -> np.ndarray:
    """The ground-truth category of every pixel.

    Parameters
    ----------
    gbuffer : GBuffer
    truth : Truth
        Of the same view.
    tolerance : CategoryTolerance, optional

    Returns
    -------
    (H, W) uint8 array of :class:`Category` codes.
    """
    tolerance = tolerance or CategoryTolerance()
    camera = gbuffer.camera
    if truth.hit.shape != gbuffer.reflective.shape:
        raise ValueError(f"truth shape {truth.hit.shape} != G-buffer shape {gbuffer.reflective.shape}")
    out = np.full(gbuffer.reflective.shape, Category.NOT_REFLECTIVE, dtype=np.uint8)
    reflective = gbuffer.reflective
    out[reflective & ~truth.hit] = Category.ESCAPED

    hit = reflective & truth.hit
    p = truth.hit_position[hit].astype(np.float64)
    n = truth.hit_normal[hit].astype(np.float64)
    category = np.full(p.shape[0], Category.VISIBLE, dtype=np.uint8)
    with np.errstate(divide="ignore", invalid="ignore"):
        pixel = camera.view_to_pixel(p)
    in_front = p[:, 2] < -camera.near
    inside = in_front & (pixel[:, 0] >= 0) & (pixel[:, 0] < camera.width) & (pixel[:, 1] >= 0) & \
        (pixel[:, 1] < camera.height) & (-p[:, 2] <= camera.far)
    offscreen = ~inside
    distance = np.linalg.norm(p, axis=1)
    facing_away = np.sum(n * p, axis=1) > tolerance.facing_cosine * distance
    backface = inside & facing_away
    col = np.clip(np.floor(np.nan_to_num(pixel[:, 0])), 0, camera.width - 1).astype(np.int64)
    row = np.clip(np.floor(np.nan_to_num(pixel[:, 1])), 0, camera.height - 1).astype(np.int64)
    stored = np.where(gbuffer.valid[row, col], gbuffer.linear_depth[row, col], np.inf)
    occluded = inside & ~facing_away & (stored < -p[:, 2] * (1.0 - tolerance.depth_relative))
    category[occluded] = Category.OCCLUDED
    category[backface] = Category.BACKFACE
    category[offscreen] = Category.OFFSCREEN
    out[hit] = category
    return out
