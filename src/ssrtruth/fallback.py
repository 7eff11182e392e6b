"""What a renderer shows where SSR finds nothing: cubemap (CM),
parallax-corrected cubemap (PCCM) and billboard (BBR, then CM) lookups, the
thesis's blend modes, blur, Fresnel and the composites of every variant.

All functions are pure numpy: arrays and parameters in, arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .buffers import Cubemap, GBuffer, Trace
from .cube import direction_to_texel
from .exceptions import InputError
from .optics import reflect, schlick_fresnel
from .vocabulary import VARIANTS, check_blend

__all__ = ["Resolved", "cubemap_lookup", "pccm_directions", "fallback_layers", "bbr_fallback", "reflection_world",
           "blur_along_screen_y", "blend", "fresnel", "resolve_variants"]


def cubemap_lookup(cubemap: Cubemap, directions: np.ndarray) -> np.ndarray:
    """Radiance of the nearest texel in world-space ``directions`` (..., 3), as ``samplerCube``."""
    face, row, col = direction_to_texel(directions, cubemap.resolution)
    return cubemap.faces[face, row, col]


def pccm_directions(positions: np.ndarray, directions: np.ndarray, probe, box_min, box_max) -> np.ndarray:
    """Parallax-corrected lookup directions (Lagarde and Zanuttini 2012).

    The ray ``positions + t directions`` (world space) leaves the box proxy at
    its exit point; the cubemap is looked up from ``probe`` towards that point.
    Rays that start outside the box (beyond a relative tolerance of 1e-4 of its
    size) keep their own direction.

    Returns
    -------
    (..., 3) float64 array of unit directions.
    """
    x = np.asarray(positions, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    lo, hi = np.asarray(box_min, dtype=np.float64), np.asarray(box_max, dtype=np.float64)
    # Reflective floors usually *are* the proxy's bottom face; their positions
    # come back from float32 view space a hair outside it. Points within a
    # relative 1e-4 of the box count as inside and are clamped onto it.
    slack = 1e-4 * float(np.max(hi - lo))
    near = (x >= lo - slack) & (x <= hi + slack)
    near_box = near[..., 0] & near[..., 1] & near[..., 2]
    x = np.clip(x, lo, hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        far_plane = np.where(d > 0, hi, lo)
        t_axes = np.where(d != 0, (far_plane - x) / d, np.inf)
    t_exit = np.minimum(np.minimum(t_axes[..., 0], t_axes[..., 1]), t_axes[..., 2])
    inside = near_box & np.isfinite(t_exit) & (t_exit >= 0)
    exit_point = x + d * np.where(inside, t_exit, 0.0)[..., None]
    corrected = exit_point - np.asarray(probe, dtype=np.float64)
    length = _length(corrected)
    corrected = np.where(length > 1e-12, corrected / np.maximum(length, 1e-12), d)
    return np.where(inside[..., None], corrected, d / _length(d))


def _length(v: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(v, axis=-1, keepdims=True)`` of (..., 3) float64 vectors, in its order of
    operations (``sqrt((x x + y y) + z z)``), several times faster than its reduction."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.sqrt((x * x + y * y) + z * z)[..., None]


def _view_directions(gbuffer: GBuffer) -> np.ndarray:
    """Unit directions from the eye to every pixel's surface point, (H, W, 3) float64."""
    p = gbuffer.position.astype(np.float64)
    return p / np.maximum(np.linalg.norm(p, axis=-1, keepdims=True), 1e-30)


def reflection_world(gbuffer: GBuffer) -> tuple[np.ndarray, np.ndarray]:
    """World-space positions and unit mirror directions of every pixel, (H, W, 3) float64 each."""
    camera = gbuffer.camera
    p = gbuffer.position.astype(np.float64)
    r = reflect(_view_directions(gbuffer), gbuffer.normal.astype(np.float64))
    r /= np.maximum(np.linalg.norm(r, axis=-1, keepdims=True), 1e-30)
    return camera.view_to_world(p), camera.view_to_world_directions(r)


def fresnel(gbuffer: GBuffer) -> np.ndarray:
    """Schlick F of every pixel from the G-buffer (the truth's F, computed as a renderer would)."""
    cos_theta = -np.sum(gbuffer.normal * _view_directions(gbuffer), axis=-1)
    return np.where(gbuffer.reflective[..., None], schlick_fresnel(gbuffer.r0, cos_theta), 0.0).astype(np.float32)


def _fresnel_of(normal: np.ndarray, position: np.ndarray, r0: np.ndarray) -> np.ndarray:
    """:func:`fresnel` of some pixels: their (N, 3) normals, view-space positions and R0; (N, 3) float32."""
    p = position.astype(np.float64)
    view = p / np.maximum(_length(p), 1e-30)
    product = normal * view
    cos_theta = -((product[:, 0] + product[:, 1]) + product[:, 2])  # -np.sum(axis=-1), in its order
    return np.asarray(schlick_fresnel(r0, cos_theta), dtype=np.float32)


def blur_along_screen_y(gbuffer: GBuffer, trace: Trace, *, pixels_per_metre: float) -> np.ndarray:
    """The thesis's distance-dependent blur (its listing 8), as an option.

    Each SSR hit's colour becomes the mean of the G-buffer colour over a
    vertical window centred on the hit pixel, ``pixels_per_metre`` times the
    reflected ray's length tall (at least one pixel): farther reflected objects
    blur more.

    Returns
    -------
    (H, W, 3) float32: the blurred SSR colour (0 without a hit).
    """
    if not (np.isfinite(pixels_per_metre) and pixels_per_metre >= 0):
        raise InputError.for_parameter("blur", pixels_per_metre, "must be a finite number >= 0")
    out = trace.color.copy()
    if pixels_per_metre == 0 or not trace.hit.any():
        return out
    h, w = trace.hit.shape
    cumulative = np.zeros((h + 1, w, 3))
    np.cumsum(gbuffer.color, axis=0, out=cumulative[1:])
    rows, cols = np.nonzero(trace.hit)
    x, y = trace.hit_pixel[rows, cols, 0], trace.hit_pixel[rows, cols, 1]
    length = np.linalg.norm(trace.hit_position[rows, cols] - gbuffer.position[rows, cols], axis=-1)
    half = np.maximum(0.5 * pixels_per_metre * length, 0.5)
    column = np.clip(np.floor(x).astype(np.int64), 0, w - 1)
    top = np.clip(np.floor(y - half).astype(np.int64), 0, h - 1)
    bottom = np.clip(np.floor(y + half).astype(np.int64) + 1, 1, h)
    bottom = np.maximum(bottom, top + 1)
    total = cumulative[bottom, column] - cumulative[top, column]
    out[rows, cols] = (total / (bottom - top)[:, None]).astype(np.float32)
    return out


def blend(ssr_color: np.ndarray, hit: np.ndarray, confidence: np.ndarray, fallback: np.ndarray,
          mode: str) -> np.ndarray:
    """Combine SSR with a fallback, as the thesis discusses (``mode``: a name of
    :data:`ssrtruth.vocabulary.BLENDS`).

    ``add``: SSR plus fallback (too bright where both contribute); ``binary``:
    SSR where it hit, the fallback elsewhere; ``fade``: ``c SSR + (1 - c)
    fallback`` with the screen-edge confidence ``c`` (0 without a hit).
    """
    check_blend(mode)
    hit3 = hit[..., None]
    if mode == "add":
        return np.where(hit3, ssr_color, 0.0) + fallback
    if mode == "binary":
        return np.where(hit3, ssr_color, fallback)
    c = np.where(hit, confidence, 0.0)[..., None]
    return c * ssr_color + (1.0 - c) * fallback


def put_rows(out: np.ndarray, index: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``out[index] = values`` for (M, C) ``out`` and (N, C) ``values`` of its dtype; returns ``out``.

    Each row moves as one opaque item (a void view): a few times faster than
    numpy's row-wise fancy assignment, the same bytes.
    """
    values = np.ascontiguousarray(values, dtype=out.dtype)
    if out.ndim == 2 and out.flags.c_contiguous and values.ndim == 2 and values.shape[1] == out.shape[1]:
        row = np.dtype((np.void, out.dtype.itemsize * out.shape[1]))
        out.view(row).reshape(-1)[index] = values.view(row).reshape(-1)
    else:
        out[index] = values
    return out


@dataclass(eq=False)
class Resolved:
    """Reflection layer and composite of every variant, (H, W, 3) float32 each."""

    reflection: dict
    composite: dict
    fresnel: np.ndarray


def _reflective_rays_world(gbuffer: GBuffer) -> tuple[np.ndarray, np.ndarray]:
    """:func:`reflection_world` on the reflective pixels only (the same per-pixel operations): (n, 3) float64
    world-space origins and unit mirror directions, in row-major order of the reflective pixels."""
    camera = gbuffer.camera
    p = gbuffer.position[gbuffer.reflective].astype(np.float64)
    view = p / np.maximum(_length(p), 1e-30)
    r = reflect(view, gbuffer.normal[gbuffer.reflective].astype(np.float64))
    r /= np.maximum(_length(r), 1e-30)
    return camera.view_to_world(p), camera.view_to_world_directions(r)


def fallback_layers(gbuffer: GBuffer, cubemap: Cubemap) -> tuple[np.ndarray, np.ndarray]:
    """The CM and PCCM reflection layers of every reflective pixel, (H, W, 3) float32 each.

    They do not depend on the SSR method: compute them once per view and pass
    them to :func:`resolve_variants` for each method.
    """
    reflective = gbuffer.reflective
    positions, directions = _reflective_rays_world(gbuffer)
    cm = np.zeros_like(gbuffer.color)
    pccm = np.zeros_like(gbuffer.color)
    cm[reflective] = cubemap_lookup(cubemap, directions)
    corrected = pccm_directions(positions, directions, cubemap.probe, cubemap.proxy_min, cubemap.proxy_max)
    pccm[reflective] = cubemap_lookup(cubemap, corrected)
    return cm, pccm


def bbr_fallback(gbuffer: GBuffer, cm: np.ndarray, billboards=None, *, params=None) -> tuple[np.ndarray, np.ndarray]:
    """The BBR reflection layer (billboards, then the cubemap ``cm`` where no billboard is hit) of every
    reflective pixel, (H, W, 3) float32, and where a billboard was hit, (H, W) bool.

    ``cm`` is :func:`fallback_layers`' first layer; ``billboards`` a
    :class:`ssrtruth.billboards.Billboards` (None: the layer is ``cm`` itself, the very array, and
    nothing is hit); ``params`` a :class:`ssrtruth.billboards.BillboardParams`. Independent of the
    SSR method, like :func:`fallback_layers`.
    """
    hit = np.zeros(gbuffer.reflective.shape, dtype=bool)
    if billboards is None:
        return cm, hit
    from .billboards import bbr_layer

    reflective = gbuffer.reflective
    colour, hit[reflective] = bbr_layer(*_reflective_rays_world(gbuffer), cm[reflective], billboards, params=params)
    out = np.zeros_like(gbuffer.color)
    out[reflective] = colour
    return out, hit


def resolve_variants(gbuffer: GBuffer, trace: Trace, cubemap: Cubemap, *, blend_mode: str = "fade",
                     blur: float = 0.0, fallbacks: tuple | None = None,
                     alone: Resolved | None = None, billboards=None) -> Resolved:
    """Reflection layers and composites of every variant of :data:`ssrtruth.vocabulary.VARIANTS`.

    ``ssr`` is SSR alone (black without a hit); ``ssr+cm`` and ``ssr+pccm``
    blend SSR with the cubemap or the parallax-corrected cubemap by
    ``blend_mode``; ``cm`` and ``pccm`` are the fallbacks alone; ``ssr+bbr``
    and ``bbr`` the same with :func:`bbr_fallback` of ``billboards`` (a
    :class:`ssrtruth.billboards.Billboards`; None: they equal ``ssr+cm`` and
    ``cm``). Every composite uses the same Schlick F, so composite errors
    come from the reflection term alone. ``fallbacks`` may pass
    :func:`fallback_layers` computed once for several methods, or those two
    layers and :func:`bbr_fallback`'s layer (then ``billboards`` is not
    read); ``alone`` an earlier result of the
    same view, whose fallback-alone variants and Fresnel (they depend on no
    trace) are reused, the very arrays, instead of made again. ``blur`` (the
    thesis's distance blur) blurs every hit's colour, or only the rough
    pixels' where the trace's glossy mode is ``blur``.
    """
    check_blend(blend_mode)
    reflective = gbuffer.reflective
    cm, pccm = fallbacks[:2] if fallbacks is not None else fallback_layers(gbuffer, cubemap)
    bbr = fallbacks[2] if fallbacks is not None and len(fallbacks) > 2 else None
    if bbr is None and (alone is None or "bbr" not in alone.reflection):
        bbr = bbr_fallback(gbuffer, cm, billboards)[0]
    ssr_color = blur_along_screen_y(gbuffer, trace, pixels_per_metre=blur) if blur else trace.color
    if blur and getattr(trace.params, "glossy", "none") == "blur":
        # The glossy mode "blur" blurs rough pixels only: mirrors keep the sharp fetch.
        ssr_color = np.where((np.asarray(gbuffer.roughness) > 0)[..., None], ssr_color, trace.color)
    # Every layer is 0 and every composite the G-buffer colour off the reflective pixels: compute
    # on those only (compact, row-major; the same operations on the same values), then spread.
    height, width = reflective.shape
    index = np.flatnonzero(reflective)

    def take(image):
        image = np.asarray(image)
        return np.take(image.reshape(height * width, -1) if image.ndim == 3 else image.ravel(), index, axis=0)

    hit = take(trace.hit)
    ssr_color = take(ssr_color)
    color = take(gbuffer.color)
    fallback_color = {"none": np.zeros_like(color), "cm": take(cm), "pccm": take(pccm)}
    if bbr is None:  # reused from ``alone``: its layer holds the same values, spread
        bbr = alone.reflection["bbr"]
    fallback_color["bbr"] = fallback_color["cm"] if bbr is cm else take(bbr)
    f = _fresnel_of(take(gbuffer.normal), take(gbuffer.position), take(gbuffer.r0))

    def spread(values, base=None):
        out = np.zeros((height * width, 3), dtype=np.float32) if base is None else \
            np.array(base, dtype=np.float32).reshape(height * width, 3)
        return put_rows(out, index, values).reshape(height, width, 3)

    layers, composites = {}, {}
    for name, variant in VARIANTS.items():
        if alone is not None and not variant.uses_ssr:
            layers[name], composites[name] = alone.reflection[name], alone.composite[name]
            continue
        behind = fallback_color[variant.fallback]
        if not variant.uses_ssr:
            layer = behind
        elif variant.fallback == "none":
            layer = np.where(hit[..., None], ssr_color, 0.0)
        else:
            layer = blend(ssr_color, hit, take(trace.confidence), behind, blend_mode)
        layer = layer.astype(np.float32)
        layers[name] = spread(layer)
        # optics.composite on the reflective pixels.
        composites[name] = spread(((1.0 - f) * color + f * layer).astype(np.float32), base=gbuffer.color)
    f = alone.fresnel if alone is not None else spread(f)
    return Resolved(reflection=layers, composite=composites, fresnel=f)
