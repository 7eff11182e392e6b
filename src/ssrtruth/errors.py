"""Where SSR fails and why: failure classes against the truth, and metrics.

Every reflective pixel gets the truth's category (:mod:`ssrtruth.categories`:
escaped, offscreen, backface, occluded, visible) and SSR's outcome (correct,
wrong, none); the class is the pair. :func:`compare` measures, per class and
per reflection variant (:data:`ssrtruth.vocabulary.VARIANTS`), how wrong
the reflection is and how much of SSR's error each fallback recovers.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import IntEnum

import numpy as np

from .buffers import Cubemap, GBuffer, Trace, Truth
from .categories import CATEGORY_COLORS, Category, CategoryTolerance, truth_categories
from .exceptions import InputError
from .metrics import ErrorStats, ImageMetrics, MethodMetrics, PixelCounts, PixelShares, StepStats, VariantError
from .vocabulary import FALLBACK_VARIANTS, VARIANTS

__all__ = ["Outcome", "ErrorTolerance", "ClassMap", "classify", "compare", "class_code", "CLASS_CODES",
           "class_color", "OUTCOME_NAMES", "CATEGORY_NAMES", "pixel_error"]


class Outcome(IntEnum):
    """SSR's outcome on a reflective pixel (stable codes)."""

    NONE = 0     #: no hit
    CORRECT = 1  #: its hit agrees with the truth's hit (pixels, depth, and the surface faces the same way)
    WRONG = 2    #: it reports a hit that does not agree: thickness / false intersection


CATEGORY_NAMES = {c: c.name.lower() for c in Category if c != Category.NOT_REFLECTIVE}
OUTCOME_NAMES = {o: o.name.lower() for o in Outcome}


def class_code(category, outcome):
    """Stable class code ``10 * category + outcome`` (0 for non-reflective pixels).

    11 escaped/correct is impossible; e.g. 41 = occluded & correct, 52 = visible & wrong.
    """
    return np.where(np.asarray(category) == Category.NOT_REFLECTIVE, 0,
                    10 * np.asarray(category, dtype=np.int32) + np.asarray(outcome, dtype=np.int32))


#: Every class code with its (category, outcome) names.
CLASS_CODES = {int(10 * c + o): (CATEGORY_NAMES[c], OUTCOME_NAMES[o]) for c in CATEGORY_NAMES for o in Outcome}


def class_color(code: int) -> tuple[int, int, int]:
    """One sRGB colour per class: the category's colour, full for correct, darkened
    for none, mixed with red for wrong; grey for non-reflective pixels."""
    if code == 0:
        return CATEGORY_COLORS[Category.NOT_REFLECTIVE]
    base = np.array(CATEGORY_COLORS[Category(code // 10)], dtype=np.float64)
    outcome = Outcome(code % 10)
    if outcome == Outcome.NONE:
        base = base * 0.45
    elif outcome == Outcome.WRONG:
        base = base * 0.4 + np.array([255.0, 0.0, 40.0]) * 0.6
    return tuple(int(round(v)) for v in base)


@dataclass(frozen=True)
class ErrorTolerance:
    """When an SSR hit counts as the truth's hit.

    Attributes
    ----------
    pixels : float
        Largest screen distance in pixels between SSR's hit point and the
        projection of the truth's hit. Default 2 (a one-pixel march lands
        within a pixel of the true crossing; one more for the bisection's
        last interval and silhouettes).
    depth_relative : float
        Largest difference of linear depth between the two hits, as a fraction
        of the truth's. Default 0.05.
    normal_cosine : float
        Smallest cosine between the G-buffer normal at SSR's hit pixel and the
        truth's hit normal: the surface SSR fetched must face the same way
        (on a thin slab the near side lies within the depth tolerance of the
        far side, or an edge face next to the hit). Default 0.5 (60 degrees).
    category : CategoryTolerance
        How the truth's categories are decided.
    """

    pixels: float = 2.0
    depth_relative: float = 0.05
    normal_cosine: float = 0.5
    category: CategoryTolerance = field(default_factory=CategoryTolerance)

    def __post_init__(self):
        if not self.pixels > 0:
            raise InputError(f"tolerance pixels {self.pixels}: must be > 0")
        if not 0 < self.depth_relative < 1:
            raise InputError(f"tolerance depth_relative {self.depth_relative}: must be in (0, 1)")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(eq=False)
class ClassMap:
    """Per-pixel classes. All (H, W) uint8; ``code`` as :func:`class_code`."""

    category: np.ndarray
    outcome: np.ndarray
    code: np.ndarray


def _check_same_view(gbuffer: GBuffer, truth: Truth, trace: Trace) -> None:
    shape = gbuffer.reflective.shape
    for name, value in (("truth", truth.hit), ("trace", trace.hit)):
        if value.shape != shape:
            raise InputError(f"{name}: size {value.shape[::-1]} differs from the G-buffer's {shape[::-1]}")


def classify(gbuffer: GBuffer, truth: Truth, trace: Trace, camera=None, *,
             tolerance: ErrorTolerance | None = None) -> ClassMap:
    """The class of every pixel: the truth's category and SSR's outcome.

    Parameters
    ----------
    gbuffer, truth, trace
        Of the same view.
    camera : Camera, optional
        Default: the G-buffer's.
    tolerance : ErrorTolerance, optional
    """
    tolerance = tolerance or ErrorTolerance()
    camera = camera or gbuffer.camera
    _check_same_view(gbuffer, truth, trace)
    category = truth_categories(gbuffer, truth, tolerance=tolerance.category)
    reflective = gbuffer.reflective
    outcome = np.full(category.shape, Outcome.NONE, dtype=np.uint8)
    ssr_hit = trace.hit & reflective
    # Where the truth's hit is on screen, SSR must land on its projection at its depth.
    with np.errstate(invalid="ignore", divide="ignore"):
        projected = camera.view_to_pixel(truth.hit_position.astype(np.float64))
    distance = np.linalg.norm(trace.hit_pixel.astype(np.float64) - projected[..., :2], axis=-1)
    truth_depth = -truth.hit_position[..., 2].astype(np.float64)
    ssr_depth = -trace.hit_position[..., 2].astype(np.float64)
    on_screen = (category != Category.ESCAPED) & (category != Category.OFFSCREEN) & truth.hit
    # The surface SSR fetched must face the same way as the one the truth hit:
    # on a thin slab (a table top) the near side sits within the depth
    # tolerance of the far side, but it is another surface with another colour.
    h, w = reflective.shape
    fetch_row = np.clip(np.floor(np.nan_to_num(trace.hit_pixel[..., 1])), 0, h - 1).astype(np.int64)
    fetch_col = np.clip(np.floor(np.nan_to_num(trace.hit_pixel[..., 0])), 0, w - 1).astype(np.int64)
    same_side = np.sum(gbuffer.normal[fetch_row, fetch_col] * truth.hit_normal, axis=-1) >= tolerance.normal_cosine
    agrees = on_screen & same_side & (distance <= tolerance.pixels) & \
        (np.abs(ssr_depth - truth_depth) <= tolerance.depth_relative * truth_depth)
    outcome[ssr_hit] = Outcome.WRONG
    outcome[ssr_hit & agrees] = Outcome.CORRECT
    outcome[~reflective] = Outcome.NONE
    return ClassMap(category=category, outcome=outcome, code=class_code(category, outcome).astype(np.uint8))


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
