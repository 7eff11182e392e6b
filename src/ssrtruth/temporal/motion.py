"""Exact screen-space motion vectors and disocclusion from the truth's positions; reprojection.

A frame's motion vector at pixel ``(i, j)`` is where the surface point seen
there projects now minus where it projected in the previous frame, in pixels
(``x`` right, ``y`` down, as screen coordinates): **current minus previous**,
the sign TAA implementations write (Unreal's velocity, Unity's motion
vectors, in pixels rather than UV or NDC units). The previous frame's screen
point of a pixel is therefore ``centre - motion``. The scene is static, so
the point is the G-buffer's view-space position taken to world space by the
current camera and projected by both cameras with the same arithmetic; two
identical cameras give exactly zero motion. Background pixels move as points
at infinity (their direction), as a sky does.

A pixel is *disoccluded* where the previous frame did not see its point: the
point was behind the previous camera or off its screen, the previous pixel
was background (or, for background now, held geometry), or the previous
G-buffer's depth at the reprojected pixel disagrees with the point's
tangent plane along that pixel's centre ray by more than
:attr:`ssrtruth.categories.CategoryTolerance.depth_relative` (the one depth
rule of the truth's categories, so a sloped floor is not called disoccluded
for pixel rounding).

Layer 2: arrays in, arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..buffers import GBuffer, Layer, _Layered
from ..camera import Camera
from ..categories import CategoryTolerance, tangent_plane_depth

__all__ = ["Motion", "motion_vectors", "reproject_pixels", "nearest_index", "sample_nearest", "sample_bilinear",
           "Footprint", "screen_points"]


@dataclass(eq=False)
class Motion(_Layered):
    """Motion to the previous frame.

    Attributes
    ----------
    vector : (H, W, 2) float32
        Current minus previous screen position of each pixel's point, pixels (x, y).
    disoccluded : (H, W) bool
        The previous frame did not see the point (see the module's docstring).
    """

    vector: np.ndarray
    disoccluded: np.ndarray

    KIND: ClassVar[str] = "motion"
    LAYERS: ClassVar[tuple[Layer, ...]] = (
        Layer("vector", "motion", "XY"),
        Layer("disoccluded", "disoccluded", "A", "mask"),
    )

    def __post_init__(self):
        self._check_shapes(*self.disoccluded.shape)

    @classmethod
    def none(cls, height: int, width: int) -> "Motion":
        """The first frame's: no motion, nothing disoccluded (there is no previous frame to compare)."""
        return cls(np.zeros((height, width, 2), np.float32), np.zeros((height, width), bool))


def screen_points(camera: Camera, world: np.ndarray, *, at_infinity: np.ndarray | None = None) -> np.ndarray:
    """(..., 3) world points (or directions where ``at_infinity``) -> (..., 3) ``(px, py, z_view)`` under ``camera``.

    ``z_view`` is negative in front of the camera; directions are projected as
    the points at infinity they point to.
    """
    world = np.asarray(world, dtype=np.float64)
    view = camera.world_to_view(world)
    if at_infinity is not None and at_infinity.any():
        view[at_infinity] = camera.world_to_view_directions(world[at_infinity])
    with np.errstate(divide="ignore", invalid="ignore"):
        px, py, _ = camera.project(view[..., 0], view[..., 1], view[..., 2])
    return np.stack([px, py, view[..., 2]], axis=-1)


def nearest_index(points: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row and column of the pixel holding each screen point ``(..., 2)``, and whether it is on screen."""
    x, y = points[..., 0], points[..., 1]
    inside = np.isfinite(x) & np.isfinite(y) & (x >= 0) & (x < width) & (y >= 0) & (y < height)
    col = np.clip(np.floor(np.nan_to_num(x)), 0, width - 1).astype(np.int64)
    row = np.clip(np.floor(np.nan_to_num(y)), 0, height - 1).astype(np.int64)
    return row, col, inside


def motion_vectors(gbuffer: GBuffer, previous: GBuffer, *, tolerance: CategoryTolerance | None = None) -> Motion:
    """The motion of every pixel of ``gbuffer`` to the ``previous`` frame's G-buffer, and its disocclusion.

    Parameters
    ----------
    gbuffer, previous : GBuffer
        The current and previous frames, same size, static scene.
    tolerance : CategoryTolerance, optional
        Its ``depth_relative`` decides disocclusion.

    Returns
    -------
    Motion
    """
    tolerance = tolerance or CategoryTolerance()
    camera, before = gbuffer.camera, previous.camera
    if camera.size != before.size:
        raise ValueError(f"previous: size {before.size} differs from the current frame's {camera.size}")
    height, width = camera.height, camera.width
    background = ~gbuffer.valid
    position = gbuffer.position.astype(np.float64)
    world = camera.view_to_world(position)
    if background.any():
        world[background] = camera.view_to_world_directions(position[background])
    now = screen_points(camera, world, at_infinity=background)
    then = screen_points(before, world, at_infinity=background)
    vector = (now[..., :2] - then[..., :2]).astype(np.float32)
    row, col, inside = nearest_index(then[..., :2], width, height)
    in_front = then[..., 2] < 0
    seen_valid = previous.valid[row, col]
    disoccluded = ~(inside & in_front)
    disoccluded |= background & seen_valid
    disoccluded |= ~background & ~seen_valid
    # The one depth rule: the point's tangent plane, in the previous view, along the previous pixel's centre ray.
    normal = before.world_to_view_directions(camera.view_to_world_directions(gbuffer.normal.astype(np.float64)))
    point = before.world_to_view(world)
    check = ~disoccluded & ~background
    plane = tangent_plane_depth(before, point[check], normal[check], col[check] + 0.5, row[check] + 0.5)
    # A plane seen edge-on or behind the eye has no finite depth (+inf would make every stored depth agree):
    # the point's own depth instead, as ssrtruth.categories does.
    plane = np.where(np.isfinite(plane), plane, -point[check][:, 2])
    stored = previous.linear_depth[row[check], col[check]].astype(np.float64)
    with np.errstate(invalid="ignore"):
        disagree = ~(np.abs(stored - plane) <= tolerance.depth_relative * plane)
    disoccluded[check] = disagree
    vector[~np.isfinite(vector)] = np.nan
    return Motion(vector=vector, disoccluded=disoccluded)


def reproject_pixels(motion: Motion) -> np.ndarray:
    """(H, W, 2) float64: the previous frame's screen point of every pixel, ``centre - motion``."""
    height, width = motion.disoccluded.shape
    x = np.arange(width, dtype=np.float64) + 0.5
    y = np.arange(height, dtype=np.float64) + 0.5
    centres = np.stack(np.meshgrid(x, y), axis=-1)
    return centres - motion.vector.astype(np.float64)


def sample_nearest(image: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``image`` at the pixels holding screen ``points`` (H, W, 2), and whether they are on screen."""
    height, width = image.shape[:2]
    row, col, inside = nearest_index(points, width, height)
    return image[row, col], inside


def sample_bilinear(image: np.ndarray, points: np.ndarray, mask: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear interpolation of ``image`` (H, W) or (H, W, C) at screen ``points`` (H, W, 2).

    Pixel centres are at ``j + 0.5``, so a point at a centre takes that pixel
    alone (weight exactly 1). ``complete`` is False where a neighbour with a
    non-zero weight is off screen or outside ``mask``.

    Returns
    -------
    values : float64 array like ``image``
    complete : (H, W) bool
    """
    height, width = image.shape[:2]
    x = np.nan_to_num(points[..., 0], nan=-1e9) - 0.5
    y = np.nan_to_num(points[..., 1], nan=-1e9) - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    values = np.zeros(image.shape, dtype=np.float64)
    complete = np.isfinite(points[..., 0]) & np.isfinite(points[..., 1])
    for dy, wy in ((0, 1.0 - fy), (1, fy)):
        for dx, wx in ((0, 1.0 - fx), (1, fx)):
            weight = wx * wy
            r, c = y0 + dy, x0 + dx
            on = (r >= 0) & (r < height) & (c >= 0) & (c < width)
            rc, cc = np.clip(r, 0, height - 1), np.clip(c, 0, width - 1)
            needed = weight > 0
            ok = on if mask is None else on & mask[rc, cc]
            complete &= ~needed | ok
            sample = image[rc, cc].astype(np.float64)
            values += (weight[..., None] if image.ndim == 3 else weight) * sample
    return values, complete


@dataclass(eq=False)
class Footprint:
    """Where chosen pixels of the current frame read the previous one: the nearest pixel and the bilinear
    footprint of their reprojected points, as flat indices, computed once for every image of a frame.

    Attributes
    ----------
    nearest : (N,) int64
        Flat index of the previous frame's pixel holding each point.
    corners : (4, N) int64
        Flat indices of the bilinear neighbours (clamped to the image).
    weights : (4, N) float64
        Their weights (sum 1; a point at a pixel centre has weight exactly 1 on that pixel).
    needed_inside : (N,) bool
        Every neighbour with a non-zero weight is on screen.
    """

    nearest: np.ndarray
    corners: np.ndarray
    weights: np.ndarray
    needed_inside: np.ndarray

    @classmethod
    def of(cls, points: np.ndarray, width: int, height: int) -> "Footprint":
        """The footprint of (N, 2) screen points (finite) on a ``width`` x ``height`` image."""
        x, y = points[:, 0] - 0.5, points[:, 1] - 0.5
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = x - x0, y - y0
        x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
        corners, weights, inside = [], [], np.ones(x.shape, bool)
        for dy, wy in ((0, 1.0 - fy), (1, fy)):
            for dx, wx in ((0, 1.0 - fx), (1, fx)):
                r, c = y0 + dy, x0 + dx
                weight = wx * wy
                inside &= (weight == 0) | ((r >= 0) & (r < height) & (c >= 0) & (c < width))
                corners.append(np.clip(r, 0, height - 1) * width + np.clip(c, 0, width - 1))
                weights.append(weight)
        col = np.clip(np.floor(points[:, 0]), 0, width - 1).astype(np.int64)
        row = np.clip(np.floor(points[:, 1]), 0, height - 1).astype(np.int64)
        return cls(nearest=row * width + col, corners=np.array(corners), weights=np.array(weights),
                   needed_inside=inside)

    def nearest_of(self, image: np.ndarray) -> np.ndarray:
        """``image`` (H, W[, C]) at the nearest pixels, (N[, C])."""
        flat = image.reshape(-1, image.shape[2]) if image.ndim == 3 else image.ravel()
        return flat[self.nearest]

    def complete(self, mask: np.ndarray) -> np.ndarray:
        """(N,) bool: every neighbour with a non-zero weight is on screen and in ``mask`` (H, W)."""
        flat = mask.ravel()
        ok = self.needed_inside.copy()
        for corner, weight in zip(self.corners, self.weights):
            ok &= (weight == 0) | flat[corner]
        return ok

    def subset(self, keep: np.ndarray) -> "Footprint":
        """The footprint of the points where ``keep`` (N,) is True."""
        return Footprint(self.nearest[keep], self.corners[:, keep], self.weights[:, keep], self.needed_inside[keep])

    def bilinear(self, image: np.ndarray) -> np.ndarray:
        """``image`` (H, W, C) bilinearly interpolated at the points, (N, C) float32 (a point at a pixel
        centre gives that pixel's value exactly)."""
        flat = image.reshape(-1, image.shape[2])
        weights = self.weights.astype(np.float32)
        out = np.zeros((self.nearest.size, image.shape[2]), np.float32)
        for corner, weight in zip(self.corners, weights):
            out += weight[:, None] * np.take(flat, corner, axis=0)
        return out
