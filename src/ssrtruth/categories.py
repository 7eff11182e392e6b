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

__all__ = ["Category", "CategoryTolerance", "tangent_plane_depth", "truth_categories", "CATEGORY_COLORS"]


class Category(IntEnum):
    """Stable integer codes (EXR ``class`` channel, JSON, legends)."""

    NOT_REFLECTIVE = 0
    ESCAPED = 1    #: the mirror ray leaves the scene (environment)
    OFFSCREEN = 2  #: it hits geometry outside the view frustum or behind the camera
    BACKFACE = 3   #: it hits a surface whose hit side faces away from the camera: never in a G-buffer
    OCCLUDED = 4   #: front-facing, in the frustum, but the G-buffer holds something nearer there
    VISIBLE = 5    #: nothing nearer at its pixel: the G-buffer shows the hit's surface there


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
    """How a truth hit is compared with the G-buffer (the one depth rule).

    Attributes
    ----------
    depth_relative : float
        A depth agrees with the truth hit's when it lies within this fraction
        of the hit's *tangent-plane depth along the same pixel ray*
        (:func:`tangent_plane_depth`): the plane through the hit with its
        geometric normal, met by the ray through the centre of the pixel the
        hit projects to. Pixel rounding moves that sample along the plane,
        not off it, so sloped surfaces need no extra slack; 0.02 absorbs
        curvature within half a pixel and float32 depth. The same fraction
        bounds the depth difference between SSR's hit and the truth's
        (:class:`ssrtruth.classes.ErrorTolerance`). Default 0.02.
    facing_cosine : float
        A hit is back-facing when ``n_g . (hit - eye) / |hit - eye| > facing_cosine``,
        ``n_g`` the hit's geometric normal turned towards the reflecting point.
        Default 0: exactly edge-on surfaces count as front-facing.
    """

    depth_relative: float = 0.02
    facing_cosine: float = 0.0

    def __post_init__(self):
        if not 0.0 <= self.depth_relative < 1.0:
            raise ValueError(f"depth_relative {self.depth_relative}: must be in [0, 1)")


def tangent_plane_depth(camera, point: np.ndarray, normal: np.ndarray, px, py) -> np.ndarray:
    """Linear depth at which the ray through screen point ``(px, py)`` meets the
    plane through ``point`` with ``normal``.

    Parameters
    ----------
    camera : Camera
    point, normal : (..., 3) float array
        View-space point and (any-length) plane normal.
    px, py : (...) float array
        Screen coordinates in pixels (pixel centres at ``j + 0.5``).

    Returns
    -------
    (...) float64 array: ``-z`` of the intersection (scene units); ``inf``
    where the ray is parallel to the plane or meets it behind the eye.
    """
    direction = camera.view_ray_directions(px, py)
    point = np.asarray(point, dtype=np.float64)
    normal = np.asarray(normal, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.sum(normal * point, axis=-1) / np.sum(normal * direction, axis=-1)
        depth = -t * direction[..., 2]
    return np.where(np.isfinite(depth) & (t > 0), depth, np.inf)


def truth_categories(gbuffer: GBuffer, truth: Truth, *, tolerance: CategoryTolerance | None = None) -> np.ndarray:
    """The ground-truth category of every pixel.

    A reflective pixel's truth hit is ``escaped`` (no hit), ``offscreen``
    (outside the frustum, or behind the camera), ``backface`` (its geometric
    normal, on the side the mirror ray arrived, faces away from the camera),
    ``occluded`` (the G-buffer's depth at the hit's pixel is nearer than the
    hit's tangent-plane depth along that pixel's centre ray, by more than
    ``tolerance.depth_relative``), else ``visible``.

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
    n = truth.hit_geometric_normal[hit].astype(np.float64)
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
    plane = tangent_plane_depth(camera, p, n, col + 0.5, row + 0.5)
    # Edge-on planes never meet the pixel's ray: compare with the hit's own depth there.
    plane = np.where(np.isfinite(plane), plane, -p[:, 2])
    occluded = inside & ~facing_away & (stored < plane * (1.0 - tolerance.depth_relative))
    category[occluded] = Category.OCCLUDED
    category[backface] = Category.BACKFACE
    category[offscreen] = Category.OFFSCREEN
    out[hit] = category
    return out
