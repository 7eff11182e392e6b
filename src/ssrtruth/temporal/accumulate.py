"""Temporal accumulation of a stochastic SSR trace (HDRP's "PBR accumulation", issue 16 item 4).

An engine that traces a few lobe rays per pixel (``--glossy stochastic``) with a
new seed every frame averages the frames: it reprojects last frame's
accumulated SSR result with the motion vectors, rejects it where it cannot be
trusted and blends it with this frame's trace. Per frame ``t`` and reflective
pixel, with ``c`` the trace's confidence (0 without a hit) and ``s = (c rgb,
c)`` its premultiplied signal (HDRP's SSR RGBA: colour times confidence, and
the confidence):

1. **Reproject**: the previous frame's point ``p = centre - motion``
   (:func:`ssrtruth.temporal.motion.reproject_pixels`), the history ``h`` the
   bilinear interpolation of the previous accumulated signal at ``p``
   (:class:`~ssrtruth.temporal.motion.Footprint`; a point at a pixel centre
   takes that pixel exactly).
2. **Reject** the history (start over: ``n = 0``) where the pixel is
   disoccluded (:func:`ssrtruth.temporal.motion.motion_vectors`), where a
   neighbour with a non-zero bilinear weight is off screen or was not
   reflective, or where the previous frame's linear depth, bilinear at ``p``,
   differs from the point's depth in the previous view by more than
   ``depth_relative`` times the latter (the depth test engines use, which also
   catches a footprint straddling a depth edge).
3. **Clamp** (optional, ``clamp``): each channel of ``h`` into the range of
   the current signal over the pixel's 3 x 3 reflective neighbours
   (neighbourhood clamping, as TAA does, against ghosting).
4. **Blend**: ``n' = min(n + 1, N)``, ``w = max(alpha, 1 / n')``, ``acc = h +
   w (s - h)`` (a lerp), ``N = ceil(1 / alpha)`` the history length cap and
   ``n`` the smallest history length among the footprint's neighbours with a
   non-zero weight. So the first frames after a reset are their plain mean and
   later ones an exponential moving average of weight ``alpha``.

The accumulated trace has the colour ``acc_rgb / acc_c`` (the frame's own
colour where the history started over) and the confidence ``acc_c`` (a hit
where ``acc_c > 0``), so the ``fade`` blend gives
``acc_rgb + (1 - acc_c) fallback``, HDRP's resolve; its hit geometry and class
map are the frame's own trace's (accumulation moves colours, not hits).

The *age* of a pixel (:func:`advance_age`) counts the frames since its point
came into view (0 on the first frame and where disoccluded), whatever any
method does: the lag measures compare every method on the pixels younger than
:data:`FRESH_FRAMES`.

Layer 2: arrays and a parameter object in, arrays out (numpy, scipy.ndimage).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from numbers import Real

import numpy as np

from ..camera import Camera
from ..exceptions import InputError
from .motion import Footprint, Motion, reproject_pixels

__all__ = ["AccumulationParams", "History", "Accumulated", "accumulate", "advance_age", "signal_of",
           "FRESH_FRAMES", "ACCUMULATED_SUFFIX", "accumulated_name"]

#: Pixels whose point came into view fewer frames ago than this are *fresh*: the lag measures' pixels. Four
#: frames: at ``alpha = 0.1`` the history's running mean covers its first 10 frames, so a fresh pixel's
#: accumulated value rests on at most 4 samples.
FRESH_FRAMES = 4

#: The name of a method's accumulated variant in the path's table and files: ``screen-accumulated``.
ACCUMULATED_SUFFIX = "-accumulated"


def accumulated_name(method: str) -> str:
    """``"screen"`` -> ``"screen-accumulated"``."""
    return method + ACCUMULATED_SUFFIX


@dataclass(frozen=True, kw_only=True)
class AccumulationParams:
    """How the stochastic trace is accumulated over frames (see the module's docstring).

    Attributes
    ----------
    alpha : float
        The current frame's weight once the history is full, in (0, 1]
        (1: no accumulation). Default 0.1.
    depth_relative : float
        History is rejected where the previous frame's bilinear linear depth
        differs from the point's by more than this share of it; > 0.
        Default 0.05.
    clamp : bool
        Clamp the history into the current frame's 3 x 3 neighbourhood range.
        Default False (HDRP's PBR accumulation does not clamp).
    """

    alpha: float = 0.1
    depth_relative: float = 0.05
    clamp: bool = False

    def __post_init__(self):
        def number(value):
            return not isinstance(value, bool) and isinstance(value, Real) and math.isfinite(value)

        if not number(self.alpha) or not 0 < self.alpha <= 1:
            raise InputError.for_parameter("accumulate_alpha", self.alpha, "must be a number in (0, 1]")
        if not number(self.depth_relative) or self.depth_relative <= 0:
            raise InputError.for_parameter("accumulate_depth", self.depth_relative, "must be a finite number > 0")
        if not isinstance(self.clamp, bool):
            raise InputError.for_parameter("accumulate_clamp", self.clamp, "must be True or False")

    @property
    def max_history(self) -> int:
        """``N = ceil(1 / alpha)``: the history length cap (its weight ``1 / N`` is at most ``alpha``)."""
        return math.ceil(1.0 / self.alpha - 1e-9)

    def to_dict(self) -> dict:
        return dict(dataclasses.asdict(self), max_history=self.max_history)


@dataclass(eq=False)
class History:
    """One frame's accumulated signal: the next frame's history.

    Attributes
    ----------
    camera : Camera
        The frame's camera.
    color : (H, W, 3) float32
        Accumulated premultiplied colour (confidence times radiance, linear); 0 off reflective pixels.
    confidence : (H, W) float32
        Accumulated confidence.
    length : (H, W) int32
        Frames in the history (1 right after a reset; at most ``max_history``; 0 off reflective pixels).
    linear_depth : (H, W) float32
        The frame's G-buffer linear depth (the depth test's reference).
    reflective : (H, W) bool
        Where the history holds a signal.
    """

    camera: Camera
    color: np.ndarray
    confidence: np.ndarray
    length: np.ndarray
    linear_depth: np.ndarray
    reflective: np.ndarray


@dataclass(eq=False)
class Accumulated:
    """What :func:`accumulate` made of one frame.

    Attributes
    ----------
    trace : Trace
        The frame's trace with the accumulated colour and confidence (hit where the confidence is > 0).
    history : History
        For the next frame.
    reset : (H, W) bool
        Reflective pixels that started over (first frame, disoccluded, footprint off the history, depth).
    depth_rejected : (H, W) bool
        Of those, the ones the depth test alone rejected.
    clamped : (H, W) bool
        Reflective pixels whose history the neighbourhood clamp changed (False without ``clamp``).
    """

    trace: object
    history: History
    reset: np.ndarray
    depth_rejected: np.ndarray
    clamped: np.ndarray


def signal_of(trace) -> tuple[np.ndarray, np.ndarray]:
    """A trace's premultiplied signal: ``(c rgb, c)`` with ``c`` its confidence where it hit, else 0;
    (H, W, 3) and (H, W) float32."""
    confidence = np.where(trace.hit, trace.confidence, 0.0).astype(np.float32)
    color = np.where(trace.hit[..., None], trace.color, 0.0).astype(np.float32) * confidence[..., None]
    return color, confidence


def _neighbourhood_range(values: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel and channel, the min and max of ``values`` (H, W, C) over the 3 x 3 neighbours in ``mask``
    (the pixel itself included where it is in the mask)."""
    from scipy.ndimage import maximum_filter, minimum_filter

    inside = mask[..., None]
    low = minimum_filter(np.where(inside, values, np.inf), size=(3, 3, 1), mode="constant", cval=np.inf)
    high = maximum_filter(np.where(inside, values, -np.inf), size=(3, 3, 1), mode="constant", cval=-np.inf)
    return low, high


def accumulate(gbuffer, trace, motion: Motion | None, history: History | None, *,
               params: AccumulationParams | None = None) -> Accumulated:
    """Blend one frame's stochastic ``trace`` with the reprojected ``history`` (see the module's docstring).

    Parameters
    ----------
    gbuffer : GBuffer
        The current frame's.
    trace : Trace
        The current frame's trace (its own seed).
    motion : Motion or None
        The current frame's motion to the previous frame (None: the first frame).
    history : History or None
        The previous frame's :attr:`Accumulated.history` (None: the first frame; every pixel starts over).
    params : AccumulationParams, optional

    Returns
    -------
    Accumulated
    """
    params = params or AccumulationParams()
    camera = gbuffer.camera
    height, width = gbuffer.reflective.shape
    reflective = np.asarray(gbuffer.reflective, dtype=bool)
    current_color, current_confidence = signal_of(trace)
    signal = np.concatenate([current_color, current_confidence[..., None]], axis=-1).reshape(-1, 4)
    index = np.flatnonzero(reflective)
    accumulated = signal[index].copy()
    length = np.zeros(index.size, dtype=np.int32)  # frames in the history read (0: start over)
    depth_rejected = np.zeros(index.size, dtype=bool)
    clamped = np.zeros(index.size, dtype=bool)
    if history is not None and motion is not None:
        if history.camera.size != camera.size:
            raise ValueError(f"history: size {history.camera.size} differs from the frame's {camera.size}")
        points = reproject_pixels(motion).reshape(-1, 2)[index]
        usable = ~motion.disoccluded.ravel()[index] & np.isfinite(points).all(axis=1)
        usable &= (points[:, 0] >= 0) & (points[:, 0] < width) & (points[:, 1] >= 0) & (points[:, 1] < height)
        near = np.flatnonzero(usable)
        footprint = Footprint.of(points[near], width, height)
        complete = footprint.complete(history.reflective)
        # The depth test: the previous frame's depth where the point lands against the point's own depth
        # in the previous view (current view -> world -> previous view as one matrix; its z row alone).
        to_previous = history.camera.view_matrix @ camera.camera_to_world
        position = gbuffer.position.reshape(-1, 3)[index[near]].astype(np.float64)
        expected = -(position @ to_previous[2, :3] + to_previous[2, 3])
        stored = footprint.bilinear(history.linear_depth[..., None])[:, 0]
        with np.errstate(invalid="ignore"):
            agree = np.abs(stored - expected) <= params.depth_relative * expected
        depth_rejected[near[complete & ~agree]] = True
        keep = complete & agree
        near, footprint = near[keep], footprint.subset(keep)
        previous = np.concatenate([history.color, history.confidence[..., None]], axis=-1)
        reprojected = footprint.bilinear(previous)
        # The youngest neighbour with a weight decides how much the history is worth.
        flat_length = history.length.ravel()
        youngest = np.full(near.size, np.iinfo(np.int32).max, dtype=np.int64)
        for corner, weight in zip(footprint.corners, footprint.weights):
            youngest = np.where(weight > 0, np.minimum(youngest, flat_length[corner]), youngest)
        if params.clamp:
            low, high = _neighbourhood_range(signal.reshape(height, width, 4), reflective)
            pixels = index[near]
            bounded = np.clip(reprojected, low.reshape(-1, 4)[pixels], high.reshape(-1, 4)[pixels])
            clamped[near] = np.any(bounded != reprojected, axis=1)
            reprojected = bounded
        length[near] = youngest.astype(np.int32)
        current = signal[index[near]]
        new_length = np.minimum(length[near] + 1, params.max_history)
        weight = np.maximum(np.float32(params.alpha), 1.0 / new_length.astype(np.float32))[:, None]
        accumulated[near] = reprojected + weight * (current - reprojected)
    reset = length == 0
    new_length = np.minimum(length + 1, params.max_history).astype(np.int32)

    def spread(values, channels):
        out = np.zeros((height * width, channels) if channels else height * width, dtype=values.dtype)
        out[index] = values
        return out.reshape((height, width, channels) if channels else (height, width))

    acc = spread(accumulated.astype(np.float32), 4)
    acc_color, acc_confidence = acc[..., :3], acc[..., 3]
    found = acc_confidence > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        colour = np.where(found[..., None], acc_color / np.where(found, acc_confidence, 1.0)[..., None], 0.0)
    # A pixel that starts over is the frame's own trace, exactly (not c rgb / c rounded).
    fresh = spread(reset, 0) & found
    colour[fresh] = trace.color[fresh]
    out_trace = dataclasses.replace(trace, color=colour.astype(np.float32),
                                    confidence=acc_confidence.astype(np.float32), hit=found)
    new_history = History(camera=camera, color=np.ascontiguousarray(acc_color),
                          confidence=np.ascontiguousarray(acc_confidence), length=spread(new_length, 0),
                          linear_depth=np.asarray(gbuffer.linear_depth, dtype=np.float32), reflective=reflective)
    return Accumulated(trace=out_trace, history=new_history, reset=spread(reset, 0),
                       depth_rejected=spread(depth_rejected, 0), clamped=spread(clamped, 0))


def advance_age(age: np.ndarray | None, motion: Motion | None, valid: np.ndarray) -> np.ndarray:
    """Frames since each pixel's point came into view: 0 on the first frame (``age`` None) and where
    ``motion`` says disoccluded, else the previous frame's age at the nearest reprojected pixel plus 1;
    (H, W) int32 (0 off ``valid``)."""
    height, width = valid.shape
    if age is None or motion is None:
        return np.zeros((height, width), dtype=np.int32)
    points = reproject_pixels(motion).reshape(-1, 2)
    ok = valid.ravel() & ~motion.disoccluded.ravel() & np.isfinite(points).all(axis=1)
    ok &= (points[:, 0] >= 0) & (points[:, 0] < width) & (points[:, 1] >= 0) & (points[:, 1] < height)
    out = np.zeros(height * width, dtype=np.int32)
    where = np.flatnonzero(ok)
    col = np.floor(points[where, 0]).astype(np.int64)
    row = np.floor(points[where, 1]).astype(np.int64)
    out[where] = np.minimum(age.ravel()[row * width + col].astype(np.int64) + 1, np.iinfo(np.int32).max)
    return out.reshape(height, width)
