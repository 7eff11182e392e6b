"""Glossy SSR: what engines trace on rough surfaces (``SSRParams.glossy``).

The marches find mirror hits; on a pixel whose ``roughness`` (GGX alpha) is
above 0 an engine reflects a lobe, not a ray. Three modes, as engines ship
them (specification in :mod:`ssrtruth.ssr_params`, "Glossy modes"):

- ``blur``: the thesis's distance blur of the fetched colour (the resolve's
  ``blur``, pixels per metre of ray length; :func:`ssrtruth.fallback.blur_along_screen_y`), on the
  rough pixels only.
- ``mip``: the mirror march, then the colour fetched from a mean-colour
  pyramid at the level of the reflection cone's footprint (Godot, HDRP's
  "approximation", Unreal; Uludag's cone, GPU Pro 5).
- ``stochastic``: ``glossy_rays`` rays per pixel, their directions mirrored
  about GGX visible normals (Heitz 2018) from a stratified, seeded sequence,
  each marched with the chosen method and resolved with the sample weights
  (HDRP's "PBR accumulation", FidelityFX SSSR, Bevy), one frame, no
  temporal accumulation.

Pixels whose roughness is above ``roughness_cutoff`` are not traced at all
(SSR gives up to the fallback: no hit, end reason ``not traced``, which the
classes show as ``none: unknown``, the miss without a march's reason).

The lobe rays are weighted by ``G1(wi)`` (the visible-normal sample's weight
without Fresnel), as engines resolve them; the glossy truth's samples carry
the BSDF's own weight, Fresnel included, so the two differ by the variation of
Fresnel over the lobe.

The result is a :class:`~ssrtruth.buffers.Trace` like the mirror march's,
so it is composited and scored unchanged. Its ``color`` and ``confidence``
on glossy pixels are the lobe's resolve: ``color = sum(w f c) / sum(w f)``
over the rays that hit and ``confidence = sum(w f) / sum(w)`` over all
(``w`` the sample weight, ``f`` the ray's screen-edge fade), so that the
``fade`` blend gives every ray that missed the fallback's colour. Its hit
geometry on glossy pixels is that of the lobe ray with the largest ``w f``
among those that hit (the class map of a stochastic trace judges that ray
against the mirror truth; the glossy truth scores the colour), and its steps
are all the rays' steps together.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .ssr_params import GLOSSY_MODES, hiz_level_limit
from .vocabulary import EndReason

__all__ = ["GLOSSY_MODES", "glossy_pixels", "cut_off", "cone_levels", "apply_mip", "trace_stochastic"]


def glossy_pixels(gbuffer, params) -> tuple[np.ndarray, np.ndarray]:
    """``(traced, cut)``: the reflective pixels with roughness above 0 that the glossy mode traces, and
    those above ``params.roughness_cutoff`` that it does not trace; (H, W) bool each."""
    roughness = np.asarray(gbuffer.roughness)
    glossy = np.asarray(gbuffer.reflective, dtype=bool) & (roughness > 0)
    cut = glossy & (roughness > params.roughness_cutoff)
    return glossy & ~cut, cut


def cone_levels(gbuffer, trace, pixels: np.ndarray, *, levels: int) -> np.ndarray:
    """The ``mip`` level of each hit at flat ``pixels``: ``log2`` of the cone's footprint diameter in pixels
    (:func:`ssrtruth.kernels.glossy.footprint_diameter` of ``l``, the screen distance from the pixel's
    centre to its hit, and :func:`~ssrtruth.kernels.glossy.cone_angle` of its roughness), clamped to
    ``[0, levels - 1]``."""
    from .kernels.glossy import cone_angle, footprint_diameter

    width = gbuffer.camera.width
    rows, cols = np.divmod(pixels.astype(np.int64), width)
    hit_pixel = np.asarray(trace.hit_pixel).reshape(-1, 2)[pixels].astype(np.float64)
    length = np.hypot(hit_pixel[:, 0] - (cols + 0.5), hit_pixel[:, 1] - (rows + 0.5))
    alpha = np.asarray(gbuffer.roughness).ravel()[pixels]
    diameter = footprint_diameter(length, cone_angle(alpha))
    return np.clip(np.log2(np.maximum(diameter, 1.0)), 0.0, levels - 1).astype(np.float32)


def cut_off(trace, cut: np.ndarray) -> None:
    """Make the pixels of ``cut`` (those above the roughness cut-off) not traced, in place: no hit, no
    steps, reason ``not traced``, colour and confidence 0."""
    if not cut.any():
        return
    trace.hit[cut] = False
    trace.hit_pixel[cut] = np.nan
    trace.hit_position[cut] = 0.0
    trace.color[cut] = 0.0
    trace.confidence[cut] = 0.0
    trace.march_steps[cut] = 0
    trace.refine_steps[cut] = 0
    trace.end_reason[cut] = EndReason.NOT_TRACED


def apply_mip(gbuffer, trace, params):
    """The ``mip`` mode on a mirror march's trace: glossy hits fetch from the colour pyramid (a new Trace)."""
    from .kernels.glossy import colour_pyramid, mip_fetch

    camera = gbuffer.camera
    traced, cut = glossy_pixels(gbuffer, params)
    out = dataclasses.replace(trace, hit=trace.hit.copy(), hit_pixel=trace.hit_pixel.copy(),
                              hit_position=trace.hit_position.copy(), color=trace.color.copy(),
                              confidence=trace.confidence.copy(), march_steps=trace.march_steps.copy(),
                              refine_steps=trace.refine_steps.copy(), end_reason=trace.end_reason.copy())
    cut_off(out, cut)
    pixels = np.flatnonzero(traced & out.hit)
    if pixels.size:
        levels = hiz_level_limit(camera.width, camera.height)
        pyramid = colour_pyramid(gbuffer.color, levels=levels)
        level = cone_levels(gbuffer, out, pixels, levels=levels)
        hit_pixel = out.hit_pixel.reshape(-1, 2)[pixels]
        out.color.reshape(-1, 3)[pixels] = mip_fetch(pyramid, hit_pixel[:, 0], hit_pixel[:, 1], level)
    return out


def trace_stochastic(gbuffer, params, kernel, *, method: str, mirror: dict):
    """The ``stochastic`` mode: ``params.glossy_rays`` lobe rays per glossy pixel, marched by ``kernel``
    (a :mod:`ssrtruth.kernels` function), resolved into one Trace; the mirror pixels keep ``mirror``
    (the kernel's trace of them, as full-size outputs) unchanged.

    Parameters
    ----------
    gbuffer : GBuffer
    params : SSRParams
        Resolved.
    kernel : callable
        ``kernel(gbuffer, params, method=method) -> dict`` of flat outputs.
    mirror : dict
        The kernel's outputs for the mirror pixels (the glossy ones not traced).

    Returns
    -------
    dict
        Flat full-size outputs like a kernel's (:data:`ssrtruth.kernels.OUTPUTS`).
    """
    from .kernels.glossy import visible_normals

    traced, cut = glossy_pixels(gbuffer, params)
    pixels = np.flatnonzero(traced)
    out = {name: np.array(values, copy=True) for name, values in mirror.items()}
    flat_cut = np.flatnonzero(cut)
    out["hit"][flat_cut] = False
    out["hit_pixel"].reshape(-1, 2)[flat_cut] = np.nan
    out["end_reason"][flat_cut] = EndReason.NOT_TRACED
    if pixels.size == 0:
        return out
    count = params.glossy_rays
    n = pixels.size
    colour_sum = np.zeros((n, 3))
    hit_weight = np.zeros(n)
    total_weight = np.zeros(n)
    best = np.full(n, -1.0)
    march = np.zeros(n, dtype=np.int64)
    refine = np.zeros(n, dtype=np.int64)
    hit_pixel = np.full((n, 2), np.nan, dtype=np.float32)
    hit_position = np.zeros((n, 3), dtype=np.float32)
    miss_reason = np.full(n, int(EndReason.END), dtype=np.int32)
    miss_weight = np.full(n, -1.0)
    only = np.zeros(gbuffer.reflective.shape, dtype=bool)
    only.ravel()[pixels] = True
    # One G-buffer for every sample: its normals on the traced pixels are overwritten each time (the
    # kernel reads them on those pixels only).
    sampled = np.array(gbuffer.normal, dtype=np.float32, copy=True)
    lobe = dataclasses.replace(gbuffer, normal=sampled, reflective=only)
    for sample in range(count):
        normal, weight = visible_normals(gbuffer, pixels, sample=sample, count=count, seed=params.glossy_seed)
        sampled.reshape(-1, 3)[pixels] = normal
        ray = kernel(lobe, params, method=method)
        hit = ray["hit"][pixels]
        fade = ray["confidence"][pixels].astype(np.float64)
        strength = np.where(hit, weight * fade, 0.0)
        colour_sum += strength[:, None] * ray["color"].reshape(-1, 3)[pixels]
        hit_weight += strength
        total_weight += weight
        march += ray["march_steps"][pixels]
        refine += ray["refine_steps"][pixels]
        stronger = hit & (strength > best)
        best = np.where(stronger, strength, best)
        hit_pixel[stronger] = ray["hit_pixel"].reshape(-1, 2)[pixels][stronger]
        hit_position[stronger] = ray["hit_position"].reshape(-1, 3)[pixels][stronger]
        # The reason of the heaviest ray that found nothing usable: a miss, or a hit of no strength (its
        # fade 0 at the screen's edge: reason offscreen).
        useless = ~hit | (strength <= 0)
        reason = np.where(hit, int(EndReason.OFFSCREEN), ray["end_reason"][pixels])
        heavier = useless & (weight > miss_weight)
        miss_weight = np.where(heavier, weight, miss_weight)
        miss_reason = np.where(heavier, reason, miss_reason)
    found = hit_weight > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        colour = np.where(found[:, None], colour_sum / hit_weight[:, None], 0.0)
        confidence = np.where(total_weight > 0, hit_weight / total_weight, 0.0)
    out["hit"][pixels] = found
    out["hit_pixel"].reshape(-1, 2)[pixels] = np.where(found[:, None], hit_pixel, np.nan)
    out["hit_position"].reshape(-1, 3)[pixels] = np.where(found[:, None], hit_position, 0.0)
    out["color"].reshape(-1, 3)[pixels] = colour.astype(np.float32)
    out["confidence"][pixels] = confidence.astype(np.float32)
    out["march_steps"][pixels] = np.minimum(march, np.iinfo(np.int32).max).astype(np.int32)
    out["refine_steps"][pixels] = np.minimum(refine, np.iinfo(np.int32).max).astype(np.int32)
    out["end_reason"][pixels] = np.where(found, int(EndReason.HIT), miss_reason).astype(np.int32)
    return out
