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
from .vocabulary import FALLBACK_VARIANTS, VARIANTS

__all__ = ["compare", "pixel_error", "oracle_reflection", "noise_floor", "Oracle", "ORACLES"]

#: The oracles of every report, name -> side of the neighbourhood searched
#: around the truth hit's pixel (:func:`oracle_reflection`).
ORACLES = {"oracle": 1, "oracle-3x3": 3}

#: Class codes ``10 * category + outcome`` are below this (``np.bincount`` length).
_CODES = 10 * (max(CATEGORY_NAMES) + 1)


def _reference(truth) -> np.ndarray:
    """What SSR is judged against: :attr:`Truth.reference` (the glossy truth on rough pixels where the
    render has it, else the mirror ray)."""
    return getattr(truth, "reference", truth.reflection)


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
    row, col : (H, W) int32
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
    # Per pixel of the mask only (compact): the same operations on the same values as on the whole image.
    candidates = np.flatnonzero(mask & truth.hit)
    position = truth.hit_position.reshape(-1, 3)[candidates].astype(np.float64)
    projected = gbuffer.camera.view_to_pixel(position)
    x, y = projected[:, 0], projected[:, 1]
    with np.errstate(invalid="ignore"):
        inside = (position[:, 2] < 0) & (x >= 0) & (x < width) & (y >= 0) & (y < height)
    where = candidates[inside]
    col = np.floor(x[inside]).astype(np.int64)
    row = np.floor(y[inside]).astype(np.int64)
    if neighbourhood == 3:
        best_row, best_col = row.copy(), col.copy()
        best = np.full(where.size, np.inf)
        hit_shape = truth.hit_shape.ravel()[where]
        truth_reflection = _reference(truth).reshape(-1, 3)[where]
        offsets = [(0, 0)] + [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
        for dr, dc in offsets:
            r, c = row + dr, col + dc
            on_image = (r >= 0) & (r < height) & (c >= 0) & (c < width)
            r, c = np.clip(r, 0, height - 1), np.clip(c, 0, width - 1)
            same_shape = on_image & (gbuffer.shape_id[r, c] == hit_shape)
            distance = _rgb_sum(np.abs(gbuffer.color[r, c].astype(np.float64) - truth_reflection)) / 3  # the mean
            closer = same_shape & (distance < best)
            best = np.where(closer, distance, best)
            best_row, best_col = np.where(closer, r, best_row), np.where(closer, c, best_col)
        row, col = best_row, best_col
    defined = np.zeros(shape, dtype=bool)
    defined.ravel()[where] = True
    # int32: an image has at most 8192 rows and columns; half the memory of int64 at full size.
    full_row, full_col = np.zeros(height * width, dtype=np.int32), np.zeros(height * width, dtype=np.int32)
    full_row[where], full_col[where] = row, col
    reflection = np.zeros((height * width, 3), dtype=np.float32)
    reflection[where] = gbuffer.color[row, col]
    reflection, row, col = reflection.reshape(shape + (3,)), full_row.reshape(shape), full_col.reshape(shape)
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
    reflective = gbuffer.reflective
    index = np.flatnonzero(reflective)
    floor = np.zeros(reflective.size, dtype=np.float64)
    floor[index] = _noise_floor_at(gbuffer, truth, oracle, lambda image: _take(image, index))
    return floor.reshape(reflective.shape)


def _take(image, index: np.ndarray) -> np.ndarray:
    """The pixels ``index`` (flat, row-major) of an (H, W, C) or (H, W) image: (N, C) or (N,)."""
    image = np.asarray(image)
    height, width = image.shape[:2]
    if image.ndim == 3:
        return np.take(image.reshape(height * width, -1), index, axis=0)
    return np.take(image.ravel(), index)


def _noise_floor_at(gbuffer: GBuffer, truth: Truth, oracle: Oracle, take) -> np.ndarray:
    """:func:`noise_floor` on the pixels ``take`` picks, (N,) float64."""
    shape = gbuffer.reflective.shape + (3,)
    reference_stderr = getattr(truth, "reference_stderr", truth.reflection_stderr)  # the glossy truth's, if any
    _check_image("truth.reference_stderr", reference_stderr, shape)
    _check_image("gbuffer.color_stderr", gbuffer.color_stderr, shape)
    truth_stderr = take(reference_stderr).astype(np.float64)
    gbuffer_stderr = np.asarray(gbuffer.color_stderr, dtype=np.float64)
    row, col = take(oracle.row), take(oracle.col)
    at_hit = np.where(take(oracle.defined)[:, None], gbuffer_stderr[row, col], 0.0)
    sigma = np.sqrt(np.square(truth_stderr) + np.square(at_hit))
    return math.sqrt(2.0 / math.pi) * sigma.mean(axis=-1)


class _Sums(NamedTuple):
    """Per class code: pixels and sums over their channels of each kind of error."""

    pixels: np.ndarray
    absolute: np.ndarray
    squared: np.ndarray
    fresnel: np.ndarray
    display: np.ndarray
    display_composite: np.ndarray


class _PixelErrors(NamedTuple):
    """One estimate's errors on the reflective pixels (compact, in row-major order): the sums over
    RGB of each kind of error (N,) float64, the (N,) error map values, and the displayed composite
    of the reflective pixels (N, 3) float64."""

    absolute: np.ndarray
    squared: np.ndarray
    fresnel: np.ndarray
    display: np.ndarray
    display_composite: np.ndarray
    error: np.ndarray
    shown: np.ndarray


class _Estimate(NamedTuple):
    """What :func:`compare` keeps of one estimate: its :class:`_Sums` by this method's class codes,
    its per-pixel weights (:class:`_PixelErrors` without ``error`` and ``shown``; kept only where
    the next method needs them; an oracle's on the pixels where it is defined only), its (H, W) float32 error map and, of a composite, its PSNR and,
    with the perceptual metrics, the digest of its displayed pixels and those pixels in float32
    ((N, 3): what FLIP and SSIM see, :meth:`_View.crop_of`)."""

    sums: _Sums | None
    weights: _PixelErrors | None
    error: np.ndarray
    psnr: float | None = None
    digest: bytes | None = None
    shown: np.ndarray | None = None


#: The fields of :class:`_PixelErrors` that :func:`_error_sums` adds up.
_WEIGHTS = ("absolute", "squared", "fresnel", "display", "display_composite")

#: Pixels per block of :func:`_pixel_errors`: its float64 temporaries are a few MB whatever the image
#: size (they stay in the C heap's free lists and are reused, instead of growing the heap per image).
_BLOCK = 1 << 16


def _pixel_errors(reflection: np.ndarray, composite: np.ndarray, view: "_View") -> _PixelErrors:
    """What :func:`_error_sums` adds up, per reflective pixel, of one estimate ((N, 3) float32 each).

    Every value is of one pixel alone, so the pixels are taken in blocks of :data:`_BLOCK`: the same
    operations on the same values as on all of them at once, with temporaries of one block.
    """
    from .images import tonemap

    count = reflection.shape[0]
    out = _PixelErrors(*(np.empty(count) for _ in range(6)), shown=np.empty((count, 3)))
    for start in range(0, count, _BLOCK):
        part = slice(start, start + _BLOCK)
        difference = reflection[part].astype(np.float64) - view.reference[part]
        out.squared[part] = _rgb_sum(np.square(difference))
        absolute = np.abs(difference, out=difference)
        total = out.absolute[part] = _rgb_sum(absolute)
        out.fresnel[part] = _rgb_sum(view.fresnel[part] * absolute)
        np.divide(total, 3, out=out.error[part])
        displayed = tonemap(reflection[part], exposure=view.exposure)
        out.display[part] = _rgb_sum(np.abs(np.subtract(displayed, view.reference_display[part], out=displayed),
                                            out=displayed))
        shown = out.shown[part] = tonemap(composite[part], exposure=view.exposure)
        out.display_composite[part] = _rgb_sum(np.abs(shown - view.composite_display[part]))
    return out


def _rgb_sum(values: np.ndarray) -> np.ndarray:
    """``values.sum(axis=1)`` of (N, 3) values, in its order ((r + g) + b), several times faster.

    ``/ 3`` of it is ``values.mean(axis=-1)``, the error map's value.
    """
    return (values[:, 0] + values[:, 1]) + values[:, 2]


def _error_sums(codes: np.ndarray, pixel: _PixelErrors) -> _Sums:
    """Sums per class code in one pass each (np.bincount) instead of a mask per cell.

    ``codes`` (N,) int64 holds the class code of each pixel of ``pixel`` (0: not counted).
    ``np.bincount`` adds the weights of a code in index order, so dropping the pixels of code 0
    leaves every other sum bit for bit the same as over the whole image.
    """
    def per_code(weights):
        return np.bincount(codes, weights=weights, minlength=_CODES)

    return _Sums(pixels=np.bincount(codes, minlength=_CODES).astype(np.float64), absolute=per_code(pixel.absolute),
                 squared=per_code(pixel.squared), fresnel=per_code(pixel.fresnel), display=per_code(pixel.display),
                 display_composite=per_code(pixel.display_composite))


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


#: How far FLIP's error at a pixel reaches, in pixels, at its default 67 pixels per degree: a
#: one-pixel change moves the error map within 10 pixels of it, no further (measured with
#: flip-evaluator 1.7 on random 160 x 120 images); a crop with this margin gives, on the pixels it
#: was grown from, FLIP's values on the whole image bit for bit (8, the margin used until
#: 2026-12-17, left them off by up to 0.005 near the crop's edges inside the image).
FLIP_REACH = 10


def _reflective_crop(reflective: np.ndarray, margin: int = FLIP_REACH) -> tuple[slice, slice]:
    """The reflective pixels' bounding box plus ``margin``: beyond it the composites are equal, and
    FLIP's filters (:data:`FLIP_REACH`) and SSIM's 7 x 7 window see the same values as on the whole
    image (tests/test_speed_equivalence.py)."""
    rows, cols = np.nonzero(reflective)
    h, w = reflective.shape
    return (slice(max(rows.min() - margin, 0), min(rows.max() + margin + 1, h)),
            slice(max(cols.min() - margin, 0), min(cols.max() + margin + 1, w)))


def flip_error_map(reference: np.ndarray, test: np.ndarray) -> np.ndarray:
    """NVIDIA's LDR FLIP error map of two displayed images ((h, w, 3) float32 in [0, 1]), (h, w)."""
    import flip_evaluator

    # flip_evaluator calls sys.exit on bad arguments: these are HxWx3 float32 in [0, 1].
    error_map, _, _ = flip_evaluator.evaluate(reference, test, "LDR", inputsRGB=True, applyMagma=False,
                                              computeMeanError=False)
    return np.asarray(error_map).reshape(reference.shape[:2])


def _perceptual_metrics(reference: np.ndarray, test: np.ndarray, mask: np.ndarray) -> tuple[float | None, float]:
    """SSIM and FLIP of two displayed crops ((h, w, 3) float32 in [0, 1]), means over ``mask``.

    SSIM: the mean over ``mask`` of scikit-image's SSIM map (data range 1;
    None where the crop is under its 7 x 7 window). FLIP: NVIDIA's LDR FLIP,
    mean over ``mask``.
    """
    from skimage.metrics import structural_similarity

    ssim = None
    if min(mask.shape) >= 7:
        _, ssim_map = structural_similarity(reference, test, data_range=1.0, channel_axis=-1, full=True)
        ssim = float(ssim_map[mask].mean())
    return ssim, float(flip_error_map(reference, test)[mask].mean())


def _psnr(reference: np.ndarray, test: np.ndarray) -> float | None:
    """scikit-image's PSNR (data range 1) of two displayed pixel lists ((N, 3) float64)."""
    mse = float(np.mean(np.square(reference - test)))
    return None if mse == 0 else float(10.0 * np.log10(1.0 / mse))


class _View:
    """What every :func:`compare` of one view and exposure shares: the reflective pixels (compact,
    row-major), the truth there (linear and displayed), the crop the perceptual metrics see, and
    caches of what does not depend on the SSR method (keyed by name) and of the image metrics of
    every displayed composite met so far (keyed by a digest of its pixels).

    The crop (:func:`_reflective_crop`) is displayed once: off the reflective pixels every
    variant's composite is the G-buffer colour (:func:`ssrtruth.optics.composite`), so each
    variant's displayed crop is that base with its reflective pixels set.
    """

    def __init__(self, gbuffer: GBuffer, truth: Truth, exposure: float):
        from .images import tonemap

        reflective = gbuffer.reflective
        self.exposure = exposure
        self.index = np.flatnonzero(reflective)
        reference = self.take(_reference(truth))
        self.reference = reference.astype(np.float64)
        self.reference_display = tonemap(reference, exposure=exposure)
        self.fresnel32 = self.take(truth.fresnel)
        self.fresnel = self.fresnel32.astype(np.float64)
        self.color = self.take(gbuffer.color)
        self.estimates: dict = {}
        self.digests: dict = {}
        self.image_metrics: dict = {}
        if self.index.size == 0:
            self.crop = self.crop_mask = self.crop_reference = self.crop_base = None
            self.composite_display = tonemap(self.take(truth.composite), exposure=exposure)
            return
        self.crop = _reflective_crop(reflective)
        self.crop_mask = reflective[self.crop]
        crop_reference = tonemap(truth.composite[self.crop], exposure=exposure)
        self.composite_display = crop_reference[self.crop_mask]
        self.crop_reference = np.ascontiguousarray(crop_reference, dtype=np.float32)
        # float32, as FLIP and SSIM see it (each value rounded once, as in a float32 copy of the crop).
        self.crop_base = tonemap(gbuffer.color[self.crop], exposure=exposure).astype(np.float32)

    def take(self, image: np.ndarray) -> np.ndarray:
        """The reflective pixels of an (H, W, C) or (H, W) image, (N, C) or (N,)."""
        return _take(image, self.index)  # np.take: several times faster than fancy indexing

    def spread(self, values: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """(N,) values on the reflective pixels -> (H, W) float32, 0 elsewhere."""
        out = np.zeros(shape[0] * shape[1], dtype=np.float32)
        np.put(out, self.index, values)
        return out.reshape(shape)

    def crop_of(self, shown: np.ndarray) -> np.ndarray:
        """The displayed crop, (h, w, 3) float32, of a composite displayed on the reflective pixels
        ((N, 3); float64 values are rounded to float32 as a float32 crop of them would be)."""
        crop = self.crop_base.copy()
        crop[self.crop_mask] = shown
        return crop


def _displayed(view: _View, composite: np.ndarray) -> np.ndarray:
    """The displayed composite on the reflective pixels, (N, 3) float64 (as :func:`_pixel_errors`)."""
    from .images import tonemap

    return tonemap(view.take(composite), exposure=view.exposure)


def _digest(values: np.ndarray) -> bytes:
    import hashlib

    return hashlib.blake2b(np.ascontiguousarray(values).data, digest_size=16).digest()


def _composite_metrics(view: _View, displayed: dict, perceptual: bool) -> dict:
    """ImageMetrics of every variant's displayed composite (``displayed``: variant -> (key, PSNR,
    (N, 3) float32 displayed reflective pixels or None)), each distinct composite measured once per
    view: a composite met before (the fallbacks alone for every method, or two variants that agree)
    is looked up by its key (the digest of its displayed pixels with the perceptual metrics)."""
    if view.index.size == 0:
        return {v: ImageMetrics(psnr=None, ssim=None, flip=None) for v in displayed}
    todo = {}
    for key, psnr, shown in displayed.values():
        key = (key, perceptual)
        if key not in view.image_metrics and key not in todo:
            todo[key] = (psnr, shown)
    if todo and perceptual:
        from concurrent.futures import ThreadPoolExecutor

        # FLIP (OpenMP) and SSIM release the GIL for most of their time; each crop is made in its
        # worker, so that two are alive at a time, not one per composite.
        with ThreadPoolExecutor(max_workers=2) as pool:
            futures = {key: pool.submit(_crop_metrics, view, shown) for key, (_, shown) in todo.items()}
            perceptual_values = {key: future.result() for key, future in futures.items()}
    for key, (psnr, _) in todo.items():
        ssim, flip = perceptual_values[key] if perceptual else (None, None)
        view.image_metrics[key] = ImageMetrics(psnr=psnr, ssim=ssim, flip=flip)
    return {v: view.image_metrics[(key, perceptual)] for v, (key, _, _) in displayed.items()}


def _crop_metrics(view: _View, shown: np.ndarray) -> tuple[float | None, float]:
    """:func:`_perceptual_metrics` of a composite displayed on the reflective pixels, on the view's crop."""
    return _perceptual_metrics(view.crop_reference, view.crop_of(shown), view.crop_mask)


def compare(gbuffer: GBuffer, truth: Truth, trace: Trace, cubemap: Cubemap, *,
            tolerance: ErrorTolerance | None = None, blend_mode: str = "fade", blur: float = 0.0,
            classes: ClassMap | None = None, exposure: float | None = None,
            shared: dict | None = None, perceptual: bool = True,
            billboards=None) -> tuple[MethodMetrics, ClassMap, dict]:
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
        on the SSR method (the truth's categories, the fallbacks and their
        errors, the oracles, the noise floor, the displayed truth; so pass
        one ``tolerance`` to every call sharing it) is computed once, and
        each distinct displayed composite gets its PSNR, SSIM and FLIP once
        (looked up by a digest of its pixels: the fallbacks alone for every
        method, or SSR+CM where it equals CM).
    perceptual : bool
        Compute SSIM and FLIP (the slowest metrics: about 2.3 s of CPU for
        FLIP and 0.2 s for SSIM per distinct composite of a 1280x720 view,
        on its reflective pixels' bounding box, on a 2-core EPYC).
    billboards : ssrtruth.billboards.Billboards, optional
        The view's billboards (the ``ssr+bbr`` and ``bbr`` variants); None:
        those variants equal ``ssr+cm`` and ``cm``. Read once per ``shared``.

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
    from .fallback import Resolved, bbr_fallback, fallback_layers, resolve_variants
    from .images import auto_exposure

    from .categories import truth_categories

    tolerance = tolerance or ErrorTolerance()
    shared = {} if shared is None else shared
    if classes is None:
        # The truth's categories do not depend on the SSR method: once per view and tolerance.
        key = ("categories", tolerance.category)
        if key not in shared:
            shared[key] = truth_categories(gbuffer, truth, tolerance=tolerance.category)
        classes = classify(gbuffer, truth, trace, tolerance=tolerance, categories=shared[key])
    if "fallbacks" not in shared:
        shared["fallbacks"] = fallback_layers(gbuffer, cubemap)
    if len(shared["fallbacks"]) == 2:  # the billboards' layer (BBR, then CM) beside them, once per view
        cm, pccm = shared["fallbacks"]
        shared["fallbacks"] = (cm, pccm, bbr_fallback(gbuffer, cm, billboards)[0])
    # The fallbacks alone do not depend on the trace: made for the first method, then reused.
    resolved = resolve_variants(gbuffer, trace, cubemap, blend_mode=blend_mode, blur=blur,
                                fallbacks=shared["fallbacks"], alone=shared.get("alone"))
    if "alone" not in shared:
        kept = [v for v, spec in VARIANTS.items() if not spec.uses_ssr]
        shared["alone"] = Resolved(reflection={v: resolved.reflection[v] for v in kept},
                                   composite={v: resolved.composite[v] for v in kept}, fresnel=resolved.fresnel)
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
    # Everything below works on the reflective pixels only (compact, row-major): off them every
    # error is 0 and every class code is 0, which no statistic reads.
    view = shared.get(("view", exposure))
    if view is None:
        view = shared[("view", exposure)] = _View(gbuffer, truth, exposure)
    shape = reflective.shape
    data_range = float(max(view.reference.max() if total else 1.0, 1e-6))
    codes = view.take(classes.code).astype(np.int64)

    def estimate(reflection, composite, defined=None, keep=False):
        """One estimate ((H, W, 3) or, for the oracles, already compact): its sums per class code
        (an oracle's over the pixels where it is defined), its error map spread over the image (0
        off ``defined``) and, of a composite, what its image metrics need (:class:`_Estimate`).
        With ``keep``, its per-pixel weights too: the estimates that do not depend on the SSR
        method are summed again by the next method's class codes. The pixels' values go here,
        in the worker, as soon as they are summed (memory)."""
        if reflection.ndim == 3:
            reflection, composite = view.take(reflection), view.take(composite)
        pixel = _pixel_errors(reflection, composite, view)
        error = view.spread(pixel.error if defined is None else np.where(defined, pixel.error, 0.0), shape)
        weights = pixel._replace(error=None, shown=None)
        if defined is not None:  # an oracle's: summed and kept where it is defined only (see _error_sums)
            weights = weights._replace(**{name: getattr(weights, name)[defined] for name in _WEIGHTS})
        result = _Estimate(sums=_error_sums(codes if defined is None else codes[defined], weights),
                           weights=weights if keep else None, error=error)
        if defined is None and view.index.size:
            result = result._replace(psnr=_psnr(view.composite_display, pixel.shown))
            if perceptual:
                result = result._replace(digest=_digest(pixel.shown), shown=pixel.shown.astype(np.float32))
        return result

    def oracle_estimate(oracle):
        # (1 - F) base + F reflection on the reflective pixels, as optics.composite.
        fresnel, reflection = view.fresnel32, view.take(oracle.reflection)
        return estimate(reflection, (1.0 - fresnel) * view.color + fresnel * reflection, view.take(oracle.defined),
                        keep=True)

    from concurrent.futures import ThreadPoolExecutor

    from .memory import trim_heap

    # The estimates are independent and numpy releases the GIL in its loops: two at a time. The
    # fallbacks alone and the oracles do not depend on the SSR method: computed once per view.
    fallbacks_alone = [v for v, spec in VARIANTS.items() if not spec.uses_ssr]
    own = [v for v in VARIANTS if v not in fallbacks_alone]
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {v: pool.submit(estimate, resolved.reflection[v], resolved.composite[v]) for v in own}
        futures.update({("variant", v): pool.submit(estimate, resolved.reflection[v], resolved.composite[v],
                                                    keep=True)
                        for v in fallbacks_alone if ("variant", v) not in view.estimates})
        # No oracle where the truth's hit is not on screen (like SSR, it has nothing there). The
        # categories, hence the oracles, do not depend on the SSR method: computed once per `shared`.
        if "oracles" not in shared:
            on_screen = reflective & (category != Category.ESCAPED) & (category != Category.OFFSCREEN)
            shared["oracles"] = {name: oracle_reflection(gbuffer, truth, neighbourhood=side, mask=on_screen)
                                 for name, side in ORACLES.items()}
        oracles = shared["oracles"]
        futures.update({("oracle", name): pool.submit(oracle_estimate, oracle) for name, oracle in oracles.items()
                        if ("oracle", name) not in view.estimates})
        done = {key: future.result() for key, future in futures.items()}
    for key, result in done.items():
        if isinstance(key, tuple):  # for the next method: the weights, not this method's sums or pixels
            view.estimates[key] = result._replace(sums=None, shown=None)
    trim_heap()  # the workers' temporaries, freed in their own heaps

    # Perceptual metrics cost about a second per image: the digest of each displayed composite
    # finds one met before (SSR+CM equals CM where SSR has no hit), measured once. PSNR alone is
    # not worth it: then only the fallbacks alone are looked up, by name.
    reflection_error, errors, absolute_sums, displayed = {}, {}, {}, {}
    for variant in VARIANTS:
        if variant in own:
            result = done.pop(variant)
            sums, shown, key = result.sums, result.shown, result.digest if perceptual else object()
        else:
            computed, result = done.get(("variant", variant)), view.estimates[("variant", variant)]
            sums = computed.sums if computed else _error_sums(codes, result.weights)
            shown, digest = (computed.shown if computed else None), result.digest
            if perceptual and digest is None:  # first met without the perceptual metrics
                if variant not in view.digests:
                    view.digests[variant] = _digest(_displayed(view, resolved.composite[variant]))
                digest = view.digests[variant]
            key = digest if perceptual else ("variant", variant)
            if perceptual and shown is None and (key, perceptual) not in view.image_metrics:
                shown = _displayed(view, resolved.composite[variant]).astype(np.float32)
        errors[variant] = result.error
        reflection_error[variant] = _variant_error(sums, data_range)
        absolute_sums[variant] = sums.absolute
        displayed[variant] = (key, result.psnr, shown)
    for name, oracle in oracles.items():
        computed, result = done.get(("oracle", name)), view.estimates[("oracle", name)]
        errors[name] = result.error
        sums = computed.sums if computed else _error_sums(codes[view.take(oracle.defined)], result.weights)
        reflection_error[name] = _variant_error(sums, data_range)
    del done

    if "noise" not in view.estimates:
        view.estimates["noise"] = _noise_floor_at(gbuffer, truth, oracles["oracle"], view.take)
    floor = _noise_floor(view.estimates["noise"], codes)

    recovered = {}
    for variant in FALLBACK_VARIANTS:
        per_category = {}
        # "all": every code above 0 (the reflective ones), summed as one slice.
        for cname, cell in (*_CATEGORY_CODES.items(), ("all", slice(1, None))):
            base = float(absolute_sums["ssr"][cell].sum())
            per_category[cname] = None if base == 0 else float((base - absolute_sums[variant][cell].sum()) / base)
        recovered[variant] = per_category

    composite = _composite_metrics(view, displayed, perceptual)
    del displayed
    trim_heap()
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
