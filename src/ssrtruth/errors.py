"""How wrong SSR's reflection is, per failure class and reflection variant.

:func:`compare` takes the classes of :mod:`ssrtruth.classes` (the truth's
category and SSR's outcome on every reflective pixel) and measures, per class
and per reflection variant (:data:`ssrtruth.vocabulary.VARIANTS`), how wrong
the reflection is and how much of SSR's error each fallback recovers.
"""

from __future__ import annotations

import numpy as np

from .buffers import Cubemap, GBuffer, Trace, Truth
from .classes import CATEGORY_NAMES, OUTCOME_NAMES, ClassMap, ErrorTolerance, Outcome, classify
from .metrics import ErrorStats, ImageMetrics, MethodMetrics, PixelCounts, PixelShares, StepStats, VariantError
from .vocabulary import FALLBACK_VARIANTS, VARIANTS

__all__ = ["compare", "pixel_error"]


def pixel_error(reflection: np.ndarray, truth_reflection: np.ndarray) -> np.ndarray:
    """Per-pixel reflection error: mean absolute difference over RGB, (H, W) float32."""
    return np.mean(np.abs(reflection - truth_reflection), axis=-1).astype(np.float32)


def _stats_from_sums(pixels: int, absolute_sum: float, squared_sum: float, data_range: float) -> ErrorStats:
    """Mean absolute error, RMSE and PSNR over ``pixels`` RGB pixels from their error sums.

    PSNR is ``10 log10(data_range**2 / MSE)``, the definition of
    ``skimage.metrics.peak_signal_noise_ratio``; None where undefined.
    """
    if pixels == 0:
        return ErrorStats(pixels=0, mae=None, rmse=None, psnr=None)
    mse = squared_sum / (3 * pixels)
    psnr = None if mse == 0 else float(10.0 * np.log10(data_range**2 / mse))
    return ErrorStats(pixels=int(pixels), mae=float(absolute_sum / (3 * pixels)), rmse=float(np.sqrt(mse)),
                      psnr=psnr)


def _flip_crop(reflective: np.ndarray, margin: int = 8) -> tuple[slice, slice]:
    rows, cols = np.nonzero(reflective)
    h, w = reflective.shape
    return (slice(max(rows.min() - margin, 0), min(rows.max() + margin + 1, h)),
            slice(max(cols.min() - margin, 0), min(cols.max() + margin + 1, w)))


def _image_metrics(reference: np.ndarray, test: np.ndarray, reflective: np.ndarray, exposure: float,
                   perceptual: bool = True) -> ImageMetrics:
    """PSNR and SSIM (scikit-image) of the linear composites; mean FLIP (NVIDIA,
    LDR) over the reflective pixels of the composites as displayed (the
    previews' exposure and sRGB), computed on the reflective pixels' bounding
    box plus a margin for FLIP's filters (outside it the composites are equal)."""
    import flip_evaluator
    from skimage.metrics import peak_signal_noise_ratio, structural_similarity

    from .images import tonemap

    data_range = float(max(reference.max(), 1e-6))
    reference = np.ascontiguousarray(np.clip(reference, 0.0, None), dtype=np.float32)
    test = np.ascontiguousarray(np.clip(test, 0.0, None), dtype=np.float32)
    equal = np.array_equal(reference, test)
    psnr = None if equal else float(peak_signal_noise_ratio(reference, test, data_range=data_range))
    if not perceptual:
        return ImageMetrics(psnr=psnr, ssim=None, flip=None)
    small = min(reference.shape[:2]) < 7
    ssim = None if small else float(structural_similarity(reference, test, data_range=data_range,
                                                          channel_axis=-1))
    flip = None
    if reflective.any():
        rows, cols = _flip_crop(reflective)
        ldr_reference = np.ascontiguousarray(tonemap(reference[rows, cols], exposure=exposure), dtype=np.float32)
        ldr_test = np.ascontiguousarray(tonemap(test[rows, cols], exposure=exposure), dtype=np.float32)
        # flip_evaluator calls sys.exit on bad arguments: these are HxWx3 float32 in [0, 1].
        error_map, _, _ = flip_evaluator.evaluate(ldr_reference, ldr_test, "LDR", inputsRGB=True,
                                                  applyMagma=False, computeMeanError=False)
        flip = float(np.asarray(error_map).reshape(ldr_reference.shape[:2])[reflective[rows, cols]].mean())
    return ImageMetrics(psnr=psnr, ssim=ssim, flip=flip)


def compare(gbuffer: GBuffer, truth: Truth, trace: Trace, cubemap: Cubemap, *,
            tolerance: ErrorTolerance | None = None, blend_mode: str = "fade", blur: float = 0.0,
            classes: ClassMap | None = None, exposure: float | None = None,
            shared: dict | None = None, perceptual: bool = True) -> tuple[MethodMetrics, ClassMap, dict]:
    """Metrics of one SSR method against the truth.

    Returns
    -------
    metrics : MethodMetrics
        ``counts`` (pixels per category and outcome), ``shares`` (of
        reflective pixels), ``confusion`` (category x outcome counts),
        ``reflection_error`` (per variant: overall, per category and per
        category x outcome cell, mean absolute error / RMSE / PSNR of the
        reflection layer), ``recovered`` (per fallback variant and category:
        the share of SSR-alone's absolute reflection error it removes),
        ``composite`` (per variant: PSNR, SSIM, FLIP of the composite against
        the truth's), ``correct_share_of_visible``, ``wrong_share``,
        ``method``, ``params``, ``tolerance``, ``steps`` (mean, p50, p99, max);
        ``to_dict()`` is its entry of ``report.json``.
    classes : ClassMap
    layers : dict
        ``reflection`` and ``composite`` per variant and ``error`` per variant
        ((H, W) mean absolute reflection error), for pictures and EXR layers.
    """
    from .fallback import fallback_layers, resolve_variants

    tolerance = tolerance or ErrorTolerance()
    classes = classes or classify(gbuffer, truth, trace, tolerance=tolerance)
    # CM and PCCM alone do not depend on the SSR method: callers comparing
    # several methods pass one `shared` dict so they are computed once.
    shared = {} if shared is None else shared
    if "fallbacks" not in shared:
        shared["fallbacks"] = fallback_layers(gbuffer, cubemap)
    resolved = resolve_variants(gbuffer, trace, cubemap, blend_mode=blend_mode, blur=blur,
                                fallbacks=shared["fallbacks"])
    reflective = gbuffer.reflective
    category, outcome = classes.category, classes.outcome
    total = int(reflective.sum())

    counts = {"reflective": total,
              "category": {name: int(np.sum(category == c)) for c, name in CATEGORY_NAMES.items()},
              "outcome": {name: int(np.sum(reflective & (outcome == o))) for o, name in OUTCOME_NAMES.items()}}
    confusion = {cname: {oname: int(np.sum((category == c) & (outcome == o) & reflective))
                         for o, oname in OUTCOME_NAMES.items()} for c, cname in CATEGORY_NAMES.items()}
    shares = {"category": {k: (v / total if total else 0.0) for k, v in counts["category"].items()},
              "outcome": {k: (v / total if total else 0.0) for k, v in counts["outcome"].items()}}

    reference = truth.reflection
    data_range = float(max(reference[reflective].max() if total else 1.0, 1e-6))
    # Sums of absolute and squared error per class code in one pass
    # (np.bincount), instead of a mask per cell.
    codes = classes.code.ravel().astype(np.int64)
    pixels_per_code = np.bincount(codes, minlength=60)
    reflection_error, errors, absolute_sums = {}, {}, {}
    for variant in VARIANTS:
        difference = (resolved.reflection[variant] - reference).reshape(-1, 3).astype(np.float64)
        absolute = np.abs(difference).sum(axis=1)
        squared = np.square(difference).sum(axis=1)
        errors[variant] = np.where(reflective, (absolute / 3.0).reshape(reflective.shape), 0.0).astype(np.float32)
        abs_per_code = np.bincount(codes, weights=absolute, minlength=60)
        sq_per_code = np.bincount(codes, weights=squared, minlength=60)
        absolute_sums[variant] = abs_per_code

        def stats(code_list):
            n = int(pixels_per_code[code_list].sum())
            return _stats_from_sums(n, abs_per_code[code_list].sum(), sq_per_code[code_list].sum(), data_range)

        cells = {cname: {oname: stats([10 * c + o]) for o, oname in OUTCOME_NAMES.items()}
                 for c, cname in CATEGORY_NAMES.items()}
        by_category = {cname: stats([10 * c + o for o in Outcome]) for c, cname in CATEGORY_NAMES.items()}
        every = [10 * c + o for c in CATEGORY_NAMES for o in Outcome]
        reflection_error[variant] = VariantError(all=stats(every), category=by_category, cells=cells)

    recovered = {}
    for variant in FALLBACK_VARIANTS:
        per_category = {}
        for c, cname in CATEGORY_NAMES.items():
            cell = [10 * c + o for o in Outcome]
            base = float(absolute_sums["ssr"][cell].sum())
            per_category[cname] = None if base == 0 else float((base - absolute_sums[variant][cell].sum()) / base)
        base = float(absolute_sums["ssr"][1:].sum())
        per_category["all"] = None if base == 0 else float((base - absolute_sums[variant][1:].sum()) / base)
        recovered[variant] = per_category

    from concurrent.futures import ThreadPoolExecutor

    from .images import auto_exposure

    exposure = exposure or auto_exposure(truth.composite)
    todo = [v for v in VARIANTS if not (v in ("cm", "pccm") and v in shared)]
    with ThreadPoolExecutor(max_workers=2) as pool:  # FLIP and SSIM release the GIL for most of their time
        futures = {v: pool.submit(_image_metrics, truth.composite, resolved.composite[v], reflective, exposure,
                                  perceptual) for v in todo}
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
        counts=PixelCounts(**counts),
        shares=PixelShares(**shares),
        confusion=confusion,
        correct_share_of_visible=(confusion["visible"]["correct"] / visible) if visible else None,
        wrong_share=shares["outcome"]["wrong"],
        reflection_error=reflection_error,
        recovered=recovered,
        composite=composite,
        steps=StepStats(mean=float(steps.mean()) if total else 0.0,
                        p50=float(np.percentile(steps, 50)) if total else 0.0,
                        p99=float(np.percentile(steps, 99)) if total else 0.0,
                        max=int(steps.max()) if total else 0),
        seconds=float(trace.seconds),
    )
    layers = {"reflection": resolved.reflection, "composite": resolved.composite, "error": errors}
    return metrics, classes, layers
