"""How wrong SSR's reflection is, per failure class and reflection variant.

:func:`compare` takes the classes of :mod:`ssrtruth.classes` (the truth's
category and SSR's outcome on every reflective pixel) and measures, per class
and per reflection variant (:data:`ssrtruth.vocabulary.VARIANTS`), how wrong
the reflection is and how much of SSR's error each fallback recovers; beside
them, the floors no screen-space method can go below: the oracles
(:func:`oracle_reflection`, what a perfect screen-space tracer would still
get) and the Monte Carlo noise (:func:`noise_floor`).

Pure numpy (scikit-image and FLIP for the perceptual metrics); no IO.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .buffers import Cubemap, GBuffer, Trace, Truth
from .categories import Category
from .classes import CATEGORY_NAMES, MISSES, OUTCOME_NAMES, ClassMap, ErrorTolerance, Outcome, classify
from .metrics import (NONE_TOTAL, DisplayTransform, ErrorStats, ImageMetrics, MethodMetrics, NoiseFloor, PixelCounts,
                      PixelShares, StepStats, VariantError)
from .optics import composite as composite_of
from .vocabulary import FALLBACK_VARIANTS, VARIANTS

__all__ = ["compare", "pixel_error", "oracle_reflection", "noise_floor", "Oracle", "ORACLES"]

#: The oracles of every report, name -> side of the neighbourhood searched
#: around the truth hit's pixel (:func:`oracle_reflection`).
ORACLES = {"oracle": 1, "oracle-3x3": 3}

#: Class codes ``10 * category + outcome`` are below this (``np.bincount`` length).
_CODES = 10 * (max(CATEGORY_NAMES) + 1)


def pixel_error(reflection: np.ndarray, truth_reflection: np.ndarray) -> np.ndarray:
    """Per-pixel reflection error: mean absolute difference over RGB, (H, W) float32."""
    return np.mean(np.abs(reflection - truth_reflection), axis=-1).astype(np.float32)


class Oracle(NamedTuple):
    """What :func:`oracle_reflection` fetched.

    Attributes
    ----------
    reflection : (H, W, 3) float32
        The G-buffer colour it fetched (linear radiance); 0 where undefined.
    defined : (H, W) bool
        The pixels it exists on.
    row, col : (H, W) int64
        The G-buffer pixel it fetched; 0 where undefined.
    """

    reflection: np.ndarray
    defined: np.ndarray
    row: np.ndarray
    col: np.ndarray


def _check_image(name: str, value: np.ndarray, shape: tuple[int, ...]) -> None:
    if np.shape(value) != shape:
        raise ValueError(f"{name}: shape {np.shape(value)}, expected {shape}")


def oracle_reflection(gbuffer: GBuffer, truth: Truth, *, neighbourhood: int = 1,
                      mask: np.ndarray | None = None) -> Oracle:
    """The reflection a perfect screen-space tracer would still get: the
    G-buffer colour at the truth hit's own pixel.

    Parameters
    ----------
    gbuffer : GBuffer
    truth : Truth
        Of the same view.
    neighbourhood : {1, 3}, keyword-only
        1: the pixel the truth's ``hit_position`` projects to
        (:meth:`ssrtruth.camera.Camera.view_to_pixel`, the pixel containing
        it). 3: of that pixel's 3 x 3 neighbourhood (inside the image), the
        pixel whose ``shape_id`` is the truth's ``hit_shape`` and whose colour
        is closest to ``truth.reflection`` (mean absolute difference over
        RGB; the centre wins ties); the nearest pixel where no neighbour shows
        that shape.
    mask : (H, W) bool array, optional, keyword-only
        Pixels to compute it on; default: the reflective pixels.

    Returns
    -------
    Oracle
        Defined on the pixels of ``mask`` whose mirror ray hit geometry that
        projects into the image, in front of the camera.

    Raises
    ------
    ValueError
        ``neighbourhood`` not 1 or 3, or the truth's or ``mask``'s shape not the G-buffer's.
    """
    if neighbourhood not in (1, 3):
        raise ValueError(f"neighbourhood {neighbourhood!r}: must be 1 or 3")
    shape = gbuffer.reflective.shape
    height, width = shape
    _check_image("truth.hit_position", truth.hit_position, shape + (3,))
    mask = gbuffer.reflective if mask is None else np.asarray(mask, dtype=bool)
    _check_image("mask", mask, shape)
    position = truth.hit_position.astype(np.float64)
    projected = gbuffer.camera.view_to_pixel(position)
    x, y = projected[..., 0], projected[..., 1]
    with np.errstate(invalid="ignore"):
        inside = (position[..., 2] < 0) & (x >= 0) & (x < width) & (y >= 0) & (y < height)
    defined = mask & truth.hit & inside
    col = np.where(defined, np.floor(np.where(defined, x, 0.0)), 0).astype(np.int64)
    row = np.where(defined, np.floor(np.where(defined, y, 0.0)), 0).astype(np.int64)
    if neighbourhood == 3:
        best_row, best_col = row.copy(), col.copy()
        best = np.full(shape, np.inf)
        offsets = [(0, 0)] + [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
        for dr, dc in offsets:
            r, c = row + dr, col + dc
            on_image = defined & (r >= 0) & (r < height) & (c >= 0) & (c < width)
            r, c = np.clip(r, 0, height - 1), np.clip(c, 0, width - 1)
            same_shape = on_image & (gbuffer.shape_id[r, c] == truth.hit_shape)
            distance = np.mean(np.abs(gbuffer.color[r, c].astype(np.float64) - truth.reflection), axis=-1)
            closer = same_shape & (distance < best)
            best = np.where(closer, distance, best)
            best_row, best_col = np.where(closer, r, best_row), np.where(closer, c, best_col)
        row, col = best_row, best_col
    reflection = np.where(defined[..., None], gbuffer.color[row, col], 0.0).astype(np.float32)
    return Oracle(reflection=reflection, defined=defined, row=row, col=col)


def noise_floor(gbuffer: GBuffer, truth: Truth, oracle: Oracle) -> np.ndarray:
    """Per-pixel expected absolute reflection error from Monte Carlo noise alone.

    ``sqrt(2 / pi) * sigma``, the mean absolute value of a normal with
    standard deviation ``sigma``, averaged over RGB: ``sigma = sqrt(s_t**2 +
    s_g**2)`` where ``oracle`` is defined (``s_t`` the truth's
    ``reflection_stderr`` at the pixel, ``s_g`` the G-buffer's
    ``color_stderr`` at the oracle's pixel: two independent estimates), and
    ``sigma = s_t`` elsewhere (an exact estimate against the noisy truth).

    Parameters
    ----------
    gbuffer : GBuffer
    truth : Truth
        Of the same view, with their standard errors.
    oracle : Oracle
        Of :func:`oracle_reflection` with ``neighbourhood=1``.

    Returns
    -------
    (H, W) float64 array
        Linear radiance; 0 on non-reflective pixels and where shading is
        deterministic; NaN where a standard error is (one sample per pixel:
        it cannot be estimated).
    """
    truth_stderr = np.asarray(truth.reflection_stderr, dtype=np.float64)
    gbuffer_stderr = np.asarray(gbuffer.color_stderr, dtype=np.float64)
    shape = gbuffer.reflective.shape + (3,)
    _check_image("truth.reflection_stderr", truth_stderr, shape)
    _check_image("gbuffer.color_stderr", gbuffer_stderr, shape)
    at_hit = np.where(oracle.defined[..., None], gbuffer_stderr[oracle.row, oracle.col], 0.0)
    sigma = np.sqrt(np.square(truth_stderr) + np.square(at_hit))
    return np.where(gbuffer.reflective, math.sqrt(2.0 / math.pi) * sigma.mean(axis=-1), 0.0)


class _Sums(NamedTuple):
    """Per class code: pixels and sums over their channels of each kind of error."""

    pixels: np.ndarray
    absolute: np.ndarray
    squared: np.ndarray
    fresnel: np.ndarray
    display: np.ndarray
    display_composite: np.ndarray


def _error_sums(codes: np.ndarray, difference: np.ndarray, fresnel: np.ndarray, display_difference: np.ndarray,
                display_composite_difference: np.ndarray) -> _Sums:
    """Sums per class code in one pass (np.bincount) instead of a mask per cell."""
    def per_code(values):
        return np.bincount(codes, weights=values.reshape(-1, 3).sum(axis=1), minlength=_CODES)

    absolute = np.abs(difference)
    return _Sums(pixels=np.bincount(codes, minlength=_CODES).astype(np.float64), absolute=per_code(absolute),
                 squared=per_code(np.square(difference)), fresnel=per_code(fresnel * absolute),
                 display=per_code(np.abs(display_difference)),
                 display_composite=per_code(np.abs(display_composite_difference)))


def _stats(sums: _Sums, codes: list[int], data_range: float) -> ErrorStats:
    """The statistics over the pixels of ``codes``: means over their three channels.

    PSNR is ``10 log10(data_range**2 / MSE)``, the definition of
    ``skimage.metrics.peak_signal_noise_ratio``; None where undefined.
    """
    pixels = int(sums.pixels[codes].sum())
    if pixels == 0:
        return ErrorStats(pixels=0, mae=None, rmse=None, psnr=None, fresnel_mae=None, display_mae=None,
                          display_composite_mae=None)
    values = 3 * pixels
    mse = float(sums.squared[codes].sum()) / values
    return ErrorStats(pixels=pixels, mae=float(sums.absolute[codes].sum()) / values, rmse=math.sqrt(mse),
                      psnr=None if mse == 0 else float(10.0 * np.log10(data_range**2 / mse)),
                      fresnel_mae=float(sums.fresnel[codes].sum()) / values,
                      display_mae=float(sums.display[codes].sum()) / values,
                      display_composite_mae=float(sums.display_composite[codes].sum()) / values)


def _class_codes() -> tuple[dict, dict, list]:
    """Class codes of every cell, of every category and of every reflective class."""
    cells = {cname: {oname: [10 * c + o] for o, oname in OUTCOME_NAMES.items()} for c, cname in CATEGORY_NAMES.items()}
    categories = {cname: [10 * c + o for o in Outcome] for c, cname in CATEGORY_NAMES.items()}
    return cells, categories, [code for codes in categories.values() for code in codes]


#: Class codes per cell (category -> outcome), per category, and of every reflective class.
_CELL_CODES, _CATEGORY_CODES, _EVERY_CODE = _class_codes()


def _variant_error(sums: _Sums, data_range: float) -> VariantError:
    cells, categories, every = _CELL_CODES, _CATEGORY_CODES, _EVERY_CODE
    return VariantError(all=_stats(sums, every, data_range),
                        category={name: _stats(sums, codes, data_range) for name, codes in categories.items()},
                        cells={name: {outcome: _stats(sums, codes, data_range) for outcome, codes in row.items()}
                               for name, row in cells.items()})


def _noise_floor(per_pixel: np.ndarray, codes: np.ndarray) -> NoiseFloor:
    """Means of :func:`noise_floor` per class; None without pixels or where one is NaN (unknown)."""
    pixels = np.bincount(codes, minlength=_CODES)
    sums = np.bincount(codes, weights=per_pixel.ravel(), minlength=_CODES)

    def mean(code_list):
        n = int(pixels[code_list].sum())
        value = float(sums[code_list].sum()) / n if n else math.nan
        return value if math.isfinite(value) else None

    cells, categories, every = _CELL_CODES, _CATEGORY_CODES, _EVERY_CODE
    return NoiseFloor(all=mean(every), category={name: mean(codes) for name, codes in categories.items()},
                      cells={name: {outcome: mean(codes) for outcome, codes in row.items()}
                             for name, row in cells.items()})


def _reflective_crop(reflective: np.ndarray, margin: int = 8) -> tuple[slice, slice]:
    """The reflective pixels' bounding box plus ``margin``: beyond it the composites are equal, and
    FLIP's filters and SSIM's 7 x 7 window see the same values as on the whole image."""
    rows, cols = np.nonzero(reflective)
    h, w = reflective.shape
    return (slice(max(rows.min() - margin, 0), min(rows.max() + margin + 1, h)),
            slice(max(cols.min() - margin, 0), min(cols.max() + margin + 1, w)))


def _image_metrics(reference: np.ndarray, test: np.ndarray, reflective: np.ndarray,
                   perceptual: bool = True) -> ImageMetrics:
    """PSNR, SSIM and FLIP of two displayed composites ((H, W, 3) in [0, 1]) over the reflective pixels.

    PSNR: scikit-image's definition on the reflective pixels' values, data
    range 1. SSIM: the mean over the reflective pixels of scikit-image's SSIM
    map (data range 1). FLIP: NVIDIA's LDR FLIP, mean over the reflective
    pixels. SSIM and FLIP run on the reflective pixels' bounding box plus a
    margin (:func:`_reflective_crop`).
    """
    if not reflective.any():
        return ImageMetrics(psnr=None, ssim=None, flip=None)
    mse = float(np.mean(np.square(reference[reflective] - test[reflective])))
    psnr = None if mse == 0 else float(10.0 * np.log10(1.0 / mse))
    if not perceptual:
        return ImageMetrics(psnr=psnr, ssim=None, flip=None)
    import flip_evaluator
    from skimage.metrics import structural_similarity

    rows, cols = _reflective_crop(reflective)
    mask = reflective[rows, cols]
    reference = np.ascontiguousarray(reference[rows, cols], dtype=np.float32)
    test = np.ascontiguousarray(test[rows, cols], dtype=np.float32)
    ssim = None
    if min(reflective.shape) >= 7:
        _, ssim_map = structural_similarity(reference, test, data_range=1.0, channel_axis=-1, full=True)
        ssim = float(ssim_map[mask].mean())
    # flip_evaluator calls sys.exit on bad arguments: these are HxWx3 float32 in [0, 1].
    error_map, _, _ = flip_evaluator.evaluate(reference, test, "LDR", inputsRGB=True, applyMagma=False,
                                              computeMeanError=False)
    flip = float(np.asarray(error_map).reshape(reference.shape[:2])[mask].mean())
    return ImageMetrics(psnr=psnr, ssim=ssim, flip=flip)


def compare(gbuffer: GBuffer, truth: Truth, trace: Trace, cubemap: Cubemap, *,
            tolerance: ErrorTolerance | None = None, blend_mode: str = "fade", blur: float = 0.0,
            classes: ClassMap | None = None, exposure: float | None = None,
            shared: dict | None = None, perceptual: bool = True) -> tuple[MethodMetrics, ClassMap, dict]:
    """Metrics of one SSR method against the truth.

    Parameters
    ----------
    gbuffer, truth, trace, cubemap
        Of the same view.
    tolerance : ErrorTolerance, optional
    blend_mode : str
        How SSR and the fallbacks blend (:data:`ssrtruth.vocabulary.BLENDS`).
    blur : float
        Blur of SSR's colour (:func:`ssrtruth.fallback.resolve_variants`).
    classes : ClassMap, optional
        Default: :func:`ssrtruth.classes.classify` with ``tolerance``.
    exposure : float, optional
        Exposure of the display transform (:class:`~ssrtruth.metrics.DisplayTransform`);
        default :func:`ssrtruth.images.auto_exposure` of the truth's composite.
    shared : dict, optional
        One dict passed to every call on the same view: what does not depend
        on the SSR method (the fallbacks, their composite metrics and the
        oracles; so pass one ``tolerance`` to every call sharing it) is
        computed once.
    perceptual : bool
        Compute SSIM and FLIP (the slowest metrics).

    Returns
    -------
    metrics : MethodMetrics
        ``counts`` (pixels per category and outcome, plus the ``none``
        total), ``shares`` (of reflective pixels), ``confusion`` (category x
        outcome counts), ``reflection_error`` (per variant and oracle:
        overall, per category and per category x outcome cell: linear MAE,
        RMSE, PSNR, Fresnel-weighted MAE, displayed reflection and composite
        MAE), ``noise_floor``, ``recovered`` (per fallback variant and
        category: the share of SSR-alone's absolute reflection error it
        removes), ``composite`` (per variant: PSNR, SSIM, FLIP of the
        displayed composite on the reflective pixels),
        ``display_transform``, ``correct_share_of_visible``,
        ``wrong_share``, ``method``, ``params``, ``tolerance``, ``steps``
        (mean, p50, p99, max); ``to_dict()`` is its entry of ``report.json``.
    classes : ClassMap
    layers : dict
        ``reflection`` and ``composite`` per variant, ``oracle`` (reflection
        per oracle) and ``error`` per variant and oracle ((H, W) mean
        absolute reflection error, 0 where undefined), for pictures and EXR
        layers.
    """
    from .fallback import fallback_layers, resolve_variants
    from .images import auto_exposure, tonemap

    tolerance = tolerance or ErrorTolerance()
    classes = classes or classify(gbuffer, truth, trace, tolerance=tolerance)
    shared = {} if shared is None else shared
    if "fallbacks" not in shared:
        shared["fallbacks"] = fallback_layers(gbuffer, cubemap)
    resolved = resolve_variants(gbuffer, trace, cubemap, blend_mode=blend_mode, blur=blur,
                                fallbacks=shared["fallbacks"])
    reflective = gbuffer.reflective
    category = classes.category
    total = int(reflective.sum())

    # Every count from one histogram of the class codes (0 off the reflective pixels).
    pixels_per_code = np.bincount(classes.code.ravel().astype(np.int64), minlength=_CODES)
    confusion = {cname: {oname: int(pixels_per_code[10 * c + o]) for o, oname in OUTCOME_NAMES.items()}
                 for c, cname in CATEGORY_NAMES.items()}
    outcome_counts = {name: sum(row[name] for row in confusion.values()) for name in OUTCOME_NAMES.values()}
    outcome_counts[NONE_TOTAL] = sum(outcome_counts[OUTCOME_NAMES[o]] for o in MISSES)
    counts = {"reflective": total,
              "category": {cname: sum(row.values()) for cname, row in confusion.items()},
              "outcome": outcome_counts}
    shares = {"category": {k: (v / total if total else 0.0) for k, v in counts["category"].items()},
              "outcome": {k: (v / total if total else 0.0) for k, v in counts["outcome"].items()}}

    exposure = exposure or auto_exposure(truth.composite)
    reference = truth.reflection
    data_range = float(max(reference[reflective].max() if total else 1.0, 1e-6))
    fresnel = truth.fresnel.astype(np.float64)
    reference_display, composite_display = tonemap(reference, exposure=exposure), tonemap(truth.composite,
                                                                                          exposure=exposure)
    codes = classes.code.ravel().astype(np.int64)

    def measure(reflection, composite, defined):
        """VariantError, per-code sums, error map and displayed composite of one estimate."""
        difference = reflection.astype(np.float64) - reference
        shown = tonemap(composite, exposure=exposure)
        where = codes if defined is None else np.where(defined.ravel(), codes, 0)
        sums = _error_sums(where, difference, fresnel, tonemap(reflection, exposure=exposure) - reference_display,
                           shown - composite_display)
        mask = reflective if defined is None else defined
        error = np.where(mask, np.abs(difference).mean(axis=-1), 0.0).astype(np.float32)
        return _variant_error(sums, data_range), sums, error, shown

    reflection_error, errors, absolute_sums, shown = {}, {}, {}, {}
    for variant in VARIANTS:
        reflection_error[variant], sums, errors[variant], shown[variant] = measure(
            resolved.reflection[variant], resolved.composite[variant], None)
        absolute_sums[variant] = sums.absolute
    # No oracle where the truth's hit is not on screen (like SSR, it has nothing there). The
    # categories, hence the oracles, do not depend on the SSR method: computed once per `shared`.
    if "oracles" not in shared:
        on_screen = reflective & (category != Category.ESCAPED) & (category != Category.OFFSCREEN)
        shared["oracles"] = {name: oracle_reflection(gbuffer, truth, neighbourhood=side, mask=on_screen)
                             for name, side in ORACLES.items()}
    oracles = shared["oracles"]
    for name, oracle in oracles.items():
        oracle_composite = composite_of(gbuffer.color, oracle.reflection, truth.fresnel, reflective)
        reflection_error[name], _, errors[name], _ = measure(oracle.reflection, oracle_composite, oracle.defined)

    floor = _noise_floor(noise_floor(gbuffer, truth, oracles["oracle"]), codes)

    recovered = {}
    for variant in FALLBACK_VARIANTS:
        per_category = {}
        # "all": every code above 0 (the reflective ones), summed as one slice.
        for cname, cell in (*_CATEGORY_CODES.items(), ("all", slice(1, None))):
            base = float(absolute_sums["ssr"][cell].sum())
            per_category[cname] = None if base == 0 else float((base - absolute_sums[variant][cell].sum()) / base)
        recovered[variant] = per_category

    from concurrent.futures import ThreadPoolExecutor

    # CM and PCCM alone do not depend on the SSR method.
    todo = [v for v in VARIANTS if not (v in ("cm", "pccm") and v in shared)]
    with ThreadPoolExecutor(max_workers=2) as pool:  # FLIP and SSIM release the GIL for most of their time
        futures = {v: pool.submit(_image_metrics, composite_display, shown[v], reflective, perceptual)
                   for v in todo}
        composite = {v: f.result() for v, f in futures.items()}
    for v in ("cm", "pccm"):
        composite[v] = shared.setdefault(v, composite.get(v))
    composite = {v: composite[v] for v in VARIANTS}
    visible = counts["category"]["visible"]
    steps = trace.steps[reflective]
    metrics = MethodMetrics(
        method=trace.method,
        params=trace.params.to_dict(),
        tolerance=tolerance.to_dict(),
        blend=blend_mode,
        blur=blur,
        display_transform=DisplayTransform(exposure=float(exposure)),
        counts=PixelCounts(**counts),
        shares=PixelShares(**shares),
        confusion=confusion,
        correct_share_of_visible=(confusion["visible"]["correct"] / visible) if visible else None,
        wrong_share=shares["outcome"]["wrong"],
        reflection_error=reflection_error,
        noise_floor=floor,
        recovered=recovered,
        composite=composite,
        steps=StepStats(mean=float(steps.mean()) if total else 0.0,
                        p50=float(np.percentile(steps, 50)) if total else 0.0,
                        p99=float(np.percentile(steps, 99)) if total else 0.0,
                        max=int(steps.max()) if total else 0),
        seconds=float(trace.seconds),
    )
    layers = {"reflection": resolved.reflection, "composite": resolved.composite,
              "oracle": {name: oracle.reflection for name, oracle in oracles.items()}, "error": errors}
    return metrics, classes, layers
