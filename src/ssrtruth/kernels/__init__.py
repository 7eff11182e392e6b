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

from dataclasses import dataclass

import numpy as np

from ssrtruth._array import clip, minimum

__all__ = ["OUTPUTS", "Ray", "edge_confidence", "empty_outputs", "hit_outputs", "occluding_depth", "ray_setup",
           "scatter_outputs", "DepthLayers", "check_layers", "pixel_thickness", "second_layer_depth"]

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


@dataclass(frozen=True, eq=False)
class Ray:
    """The mirror rays of a G-buffer's reflective pixels, one Dr.Jit lane per ray
    (:func:`ray_setup`).

    Attributes
    ----------
    pixels : (n,) uint32 numpy array
        Row-major pixel index of each ray (``row * W + column``).
    index : UInt32
        ``pixels`` on the device (the gather and scatter index).
    origin, direction : Array3f
        View-space point P of the pixel and unit mirror direction R.
    length : Float
        Ray length L (scene units): ``max_distance``, shortened for rays towards
        the camera so that the end stays in front of the near plane.
    usable : Bool
        ``L > 0``; the other rays end at once (no hit, 0 steps, reason ``END``).
    end : Array3f
        ``P + R L``.
    x0, y0, x1, y1 : Float
        Screen points (pixels) of P and of the end, as :meth:`Camera.project`.
    k0, k1 : Float
        ``1 / -z`` of P and of the end.
    """

    pixels: np.ndarray
    index: object
    origin: object
    direction: object
    length: object
    usable: object
    end: object
    x0: object
    y0: object
    x1: object
    y1: object
    k0: object
    k1: object

    @property
    def count(self) -> int:
        """The number of rays."""
        return int(self.pixels.size)


def ray_setup(xp, dr, gbuffer, params) -> Ray | None:
    """The common set-up of every march (Dr.Jit): gather the position and normal
    of the reflective pixels, mirror the view direction, shorten the ray before
    the near plane, and project both ends.

    Parameters
    ----------
    xp : module
        The Dr.Jit array module (:func:`ssrtruth.backend.array_module`).
    dr : module
        ``drjit``.
    gbuffer : GBuffer
    params : SSRParams
        Resolved; ``max_distance`` enters through ``dr.opaque`` (new values reuse the kernel).

    Returns
    -------
    Ray or None
        None where no pixel is reflective.
    """
    from ssrtruth.optics import reflect
    from ssrtruth.ssr_params import NEAR_CLIP_MARGIN

    Float, UInt32, Array3f = xp.Float, xp.UInt32, xp.Array3f
    camera = gbuffer.camera
    pixels = np.flatnonzero(gbuffer.reflective).astype(np.uint32)
    if pixels.size == 0:
        return None
    index = UInt32(pixels)
    p = dr.gather(Array3f, Float(gbuffer.position.ravel()), index)
    normal = dr.gather(Array3f, Float(gbuffer.normal.ravel()), index)
    r = dr.normalize(reflect(dr.normalize(p), normal))
    max_distance = dr.opaque(Float, params.max_distance)
    towards_camera = r.z > 0
    length = dr.select(towards_camera,
                       dr.minimum(max_distance, (-NEAR_CLIP_MARGIN * camera.near - p.z) / r.z), max_distance)
    end = p + r * length
    x0, y0, _ = camera.project(p.x, p.y, p.z)
    x1, y1, _ = camera.project(end.x, end.y, end.z)
    return Ray(pixels=pixels, index=index, origin=p, direction=r, length=length, usable=length > 0, end=end,
               x0=x0, y0=y0, x1=x1, y1=y1, k0=1.0 / -p.z, k1=1.0 / -end.z)


def occluding_depth(xp, gbuffer, depth: str):
    """The depth a march compares with, flat (Float): ``linear_depth`` (``depth="linear"``)
    or window ``depth`` (``"ndc"``), +inf on background (it never occludes and is never hit)."""
    scene_depth = gbuffer.linear_depth if depth == "linear" else gbuffer.depth
    return xp.Float(np.where(gbuffer.valid, scene_depth, np.inf).astype(np.float32).ravel())


# --- layers (per-pixel thickness, second depth layer) ---
def check_layers(gbuffer, params, *, remedy: str = "render with --layers 2") -> None:
    """:class:`InputError` naming the parameter where ``params`` asks for a depth layer the G-buffer lacks
    (``thickness_mode="backface"`` needs ``back_depth``, ``layers=2`` the second layer). ``gbuffer`` is a
    :class:`~ssrtruth.buffers.GBuffer` or the raster pipeline's ``GBufferTextures`` (the same attribute
    names); ``remedy`` says how to get the layer."""
    from ssrtruth.exceptions import InputError

    if params.thickness_mode == "backface" and gbuffer.back_depth is None:
        raise InputError.for_parameter("thickness_mode", "backface", "needs a G-buffer with a back-face depth "
                                       f"layer (back_depth; {remedy})")
    if params.layers == 2 and gbuffer.second_depth is None:
        raise InputError.for_parameter("layers", 2, f"needs a G-buffer with a second depth layer (layer2_*; {remedy})")


def _compared(camera, linear: np.ndarray, depth: str) -> np.ndarray:
    """Linear depths (+inf allowed) in the units a march compares: themselves, or window depth (``"ndc"``)."""
    if depth == "linear":
        return linear.astype(np.float32)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        window = camera.window_depth(-linear.astype(np.float32))
    return np.where(np.isfinite(linear), window, np.inf).astype(np.float32)


def pixel_thickness(gbuffer, params) -> np.ndarray:
    """(H, W) float32: each pixel's thickness for ``thickness_mode="backface"`` (the specification's ``T``):
    ``back - scene`` in the compared units (clamped at 0), ``params.thickness`` where ``back_depth`` is +inf
    or the pixel is background."""
    scene_depth = gbuffer.linear_depth if params.depth == "linear" else gbuffer.depth
    back = _compared(gbuffer.camera, np.asarray(gbuffer.back_depth), params.depth)
    with np.errstate(invalid="ignore"):
        own = np.maximum(back - scene_depth.astype(np.float32), np.float32(0.0))
    usable = gbuffer.valid & np.isfinite(gbuffer.back_depth)
    return np.where(usable, own, np.float32(params.thickness)).astype(np.float32)


def second_layer_depth(gbuffer, depth: str) -> np.ndarray:
    """(H, W) float32: the second layer's depth in the compared units (the specification's ``second``),
    +inf where the pixel has no second layer."""
    second = np.where(gbuffer.second_valid, gbuffer.second_depth, np.inf).astype(np.float32)
    return _compared(gbuffer.camera, second, depth)


@dataclass(frozen=True, eq=False)
class DepthLayers:
    """What a march reads for ``thickness_mode`` and ``layers`` (Dr.Jit; :meth:`of`).

    ``thickness(index, active)`` is the thickness a test at pixel ``index`` uses: the opaque constant
    (``"constant"``, the kernel as before) or the pixel's :func:`pixel_thickness`; ``second(index,
    active)`` the second layer's depth there (+inf where none), only with ``layers == 2`` (``two``).
    """

    constant: object
    per_pixel: object
    second_texture: object
    two: bool

    @classmethod
    def of(cls, xp, dr, gbuffer, params) -> "DepthLayers":
        check_layers(gbuffer, params)
        Float = xp.Float
        per_pixel = second = None
        if params.thickness_mode == "backface":
            per_pixel = Float(pixel_thickness(gbuffer, params).ravel())
        if params.layers == 2:
            second = Float(second_layer_depth(gbuffer, params.depth).ravel())
        return cls(constant=dr.opaque(Float, params.thickness), per_pixel=per_pixel, second_texture=second,
                   two=params.layers == 2)

    def thickness(self, xp, dr, index, active):
        if self.per_pixel is None:
            return self.constant
        return dr.gather(xp.Float, self.per_pixel, index, active)

    def second(self, xp, dr, index, active):
        return dr.gather(xp.Float, self.second_texture, index, active)

    def second_hit(self, xp, dr, ray_depth, index, active):
        """Lanes in ``active`` whose ray depth is within ``[second, second + thickness]`` at pixel ``index``."""
        delta2 = ray_depth - self.second(xp, dr, index, active)
        return active & (delta2 >= 0) & (delta2 <= self.constant)


def hit_outputs(xp, dr, gbuffer, params, ray: Ray, *, hit, x, y, position, march_steps, refine_steps, end_reason,
                fetch=None, second_hit=None) -> dict:
    """The common tail of every march: the colour at the hit pixel, the edge-fade
    confidence, one evaluation of the per-ray results, and the scatter into full-size
    outputs (:func:`scatter_outputs`).

    ``fetch`` (UInt32) is the flat index of the pixel whose colour is fetched;
    default: ``floor(y) * W + floor(x)`` (the hit is on screen). ``second_hit`` (Bool, ``layers=2``):
    the hits on the second layer, whose colour is ``GBuffer.second_color``.
    """
    Float, UInt32 = xp.Float, xp.UInt32
    w, h = gbuffer.camera.width, gbuffer.camera.height
    if fetch is None:
        fetch = UInt32(dr.floor(y)) * w + UInt32(dr.floor(x))
    if second_hit is None:
        color = dr.gather(xp.Array3f, Float(gbuffer.color.ravel()), fetch, hit)
    else:
        color = dr.select(second_hit,
                          dr.gather(xp.Array3f, Float(gbuffer.second_color.ravel()), fetch, hit & second_hit),
                          dr.gather(xp.Array3f, Float(gbuffer.color.ravel()), fetch, hit & ~second_hit))
    fade_scale = dr.opaque(Float, 1.0 / (params.edge_fade * min(w, h))) if params.edge_fade > 0 else None
    confidence = dr.select(hit, edge_confidence(x, y, w, h, params.edge_fade, scale=fade_scale), 0.0)
    # The march runs in one kernel; the scatters only copy its results.
    dr.eval(hit, march_steps, refine_steps, x, y, position, color, confidence, end_reason)
    return scatter_outputs(xp, dr, ray.index, w * h, hit=hit, x=x, y=y, position=position,
                           march_steps=march_steps, refine_steps=refine_steps, color=color, confidence=confidence,
                           end_reason=end_reason)
