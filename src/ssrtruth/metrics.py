"""The report's numbers as types: what :func:`ssrtruth.errors.compare` measures
for one SSR method (:class:`MethodMetrics`) and what a whole report holds
(:class:`Report`).

Every class is a frozen dataclass with keyword-only fields. ``to_dict`` gives
its part of ``report.json`` (dicts, lists, numbers, strings and None, in the
file's key order); ``from_dict`` reads that part back, so
``Report.from_dict(json.load(handle))`` rebuilds what a run wrote. The dicts
inside (keyed by category, outcome, variant or method name) are not frozen:
treat them as read-only.

Units, everywhere: reflection errors are linear radiance (the renderer's
units, per RGB channel) unless their name says ``display`` (then they are
values of the display transform, :class:`DisplayTransform`, in [0, 1]); PSNR
is in dB; shares are fractions in [0, 1]; pixel counts are pixels of the image
at the report's size; steps are depth-buffer samples per ray; seconds are
wall-clock seconds.

Names used as keys: categories are :data:`ssrtruth.classes.CATEGORY_NAMES`
(``escaped`` ... ``visible``); outcomes :data:`ssrtruth.classes.OUTCOME_NAMES`
(``correct``, ``wrong``, and the misses: ``none: budget``, ``none: offscreen``,
``none: end``, ``none: thickness``, and ``none`` for a miss whose trace records
no reason); :data:`NONE_TOTAL` (``none``) is the total of the misses,
only in :attr:`PixelCounts.outcome` and :attr:`PixelShares.outcome`; variants
are :data:`ssrtruth.vocabulary.VARIANTS` followed, in ``reflection_error``
only, by the oracles :data:`ssrtruth.errors.ORACLES` (``oracle``,
``oracle-3x3``); methods are :data:`ssrtruth.vocabulary.METHODS`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import ClassVar, Mapping

__all__ = ["NONE_TOTAL", "ErrorStats", "VariantError", "ImageMetrics", "NoiseFloor", "DisplayTransform",
           "StepStats", "PixelCounts", "PixelShares", "MethodMetrics", "ShapeRoughness", "RoughnessSummary",
           "SceneSummary", "CameraSummary", "ShadingSummary", "CubemapSummary", "BillboardSummary", "Report"]

#: Key of the total of SSR's misses (every ``none`` outcome, whatever the
#: reason) in :attr:`PixelCounts.outcome` and :attr:`PixelShares.outcome`.
#: Every miss together (the miss without a recorded reason is ``"none: unknown"``).
NONE_TOTAL = "none"


def _fields(data, keys: tuple[str, ...], what: str) -> Mapping:
    """``data`` itself once it is a mapping with every one of ``keys``; ValueError naming what is missing."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{what}: expected a mapping, got {type(data).__name__}")
    missing = [key for key in keys if key not in data]
    if missing:
        raise ValueError(f"{what}: missing {', '.join(repr(key) for key in missing)}")
    return data


@dataclass(frozen=True, kw_only=True)
class ErrorStats:
    """Reflection error over a set of reflective pixels.

    Every mean is over the pixels' three channels; every value is None
    without pixels.

    Attributes
    ----------
    pixels : int
        How many pixels the statistics are over.
    mae : float or None
        Mean of ``|reflection - truth|`` (linear radiance).
    rmse : float or None
        Root-mean-square of ``reflection - truth`` (linear radiance).
    psnr : float or None
        ``10 log10(data_range**2 / MSE)`` in dB (scikit-image's definition),
        ``data_range`` the largest truth reflection on the view's reflective
        pixels; None also where the error is exactly 0.
    fresnel_mae : float or None
        Mean of ``F |reflection - truth|`` (linear radiance), ``F`` the
        truth's Schlick Fresnel (:attr:`ssrtruth.buffers.Truth.fresnel`): the
        part of the error that reaches the screen, equal to the linear
        composite's mean absolute error.
    display_mae : float or None
        Mean of ``|D(reflection) - D(truth)|``, ``D`` the display transform
        (:class:`DisplayTransform`: exposure, clip to [0, 1], sRGB), in
        display values in [0, 1].
    display_composite_mae : float or None
        Mean of ``|D(composite) - D(truth composite)|``, the composites
        ``(1 - F) base + F reflection``, in display values in [0, 1].
    """

    pixels: int
    mae: float | None
    rmse: float | None
    psnr: float | None
    fresnel_mae: float | None
    display_mae: float | None
    display_composite_mae: float | None

    def to_dict(self) -> dict:
        return {"pixels": self.pixels, "mae": self.mae, "rmse": self.rmse, "psnr": self.psnr,
                "fresnel_mae": self.fresnel_mae, "display_mae": self.display_mae,
                "display_composite_mae": self.display_composite_mae}

    @classmethod
    def from_dict(cls, data: Mapping) -> ErrorStats:
        keys = ("pixels", "mae", "rmse", "psnr", "fresnel_mae", "display_mae", "display_composite_mae")
        _fields(data, keys, "error statistics")
        return cls(**{key: data[key] for key in keys})


@dataclass(frozen=True, kw_only=True)
class VariantError:
    """Reflection error of one variant (or oracle): overall, per truth category, per class.

    An oracle (:data:`ssrtruth.errors.ORACLES`) exists only on the pixels
    whose truth hit projects into the image: every statistic of an oracle is
    over those pixels, so its ``all`` counts fewer pixels than the reflective
    ones, and its ``escaped`` and ``offscreen`` statistics have no pixels
    (``pixels`` 0, values None: "no oracle").

    Attributes
    ----------
    all : ErrorStats
        Over every reflective pixel (an oracle: every pixel where it exists).
    category : dict of str to ErrorStats
        Per truth category, over its pixels (every outcome).
    cells : dict of str to dict of str to ErrorStats
        Per truth category, then per SSR outcome (every name of
        :data:`~ssrtruth.classes.OUTCOME_NAMES`): one class each.
    """

    all: ErrorStats
    category: dict[str, ErrorStats]
    cells: dict[str, dict[str, ErrorStats]]

    def to_dict(self) -> dict:
        return {"all": self.all.to_dict(),
                "category": {name: stats.to_dict() for name, stats in self.category.items()},
                "cells": {name: {outcome: stats.to_dict() for outcome, stats in row.items()}
                          for name, row in self.cells.items()}}

    @classmethod
    def from_dict(cls, data: Mapping) -> VariantError:
        _fields(data, ("all", "category", "cells"), "variant error")
        return cls(all=ErrorStats.from_dict(data["all"]),
                   category={name: ErrorStats.from_dict(stats) for name, stats in data["category"].items()},
                   cells={name: {outcome: ErrorStats.from_dict(stats) for outcome, stats in row.items()}
                          for name, row in data["cells"].items()})


@dataclass(frozen=True, kw_only=True)
class ImageMetrics:
    """A variant's composite against the truth's composite, on the reflective pixels.

    All three are computed on the composites as displayed
    (:class:`DisplayTransform`: exposure, clip to [0, 1], sRGB) and over the
    reflective pixels only: elsewhere every composite is the G-buffer colour,
    equal to the truth's, and would inflate whole-image scores.

    Attributes
    ----------
    psnr : float or None
        ``10 log10(1 / MSE)`` in dB, the MSE over the reflective pixels'
        three channels of the displayed composites (data range 1, so
        comparable across scenes); None where they are equal there or
        without reflective pixels.
    ssim : float or None
        Mean over the reflective pixels (and channels) of scikit-image's SSIM
        map (``structural_similarity(..., full=True)``, 7 x 7 window,
        ``data_range=1``) of the displayed composites; unitless, 1 for equal
        images; None when not computed (``perceptual`` off, an image side
        under 7 pixels, or no reflective pixels).
    flip : float or None
        Mean FLIP error (NVIDIA, LDR) over the reflective pixels of the
        displayed composites, in [0, 1], lower is better; None when not
        computed or without reflective pixels.
    """

    psnr: float | None
    ssim: float | None
    flip: float | None

    def to_dict(self) -> dict:
        return {"psnr": self.psnr, "ssim": self.ssim, "flip": self.flip}

    @classmethod
    def from_dict(cls, data: Mapping) -> ImageMetrics:
        _fields(data, ("psnr", "ssim", "flip"), "image metrics")
        return cls(psnr=data["psnr"], ssim=data["ssim"], flip=data["flip"])


@dataclass(frozen=True, kw_only=True)
class NoiseFloor:
    """The reflection error that Monte Carlo noise alone would leave, per truth category and class.

    The expected absolute error of an estimate that is exact but for the
    renderer's noise (linear radiance, per RGB channel, like
    :attr:`ErrorStats.mae`), from the per-pixel standard errors of the
    Monte Carlo radiance (:attr:`ssrtruth.buffers.Truth.reflection_stderr`,
    :attr:`ssrtruth.buffers.GBuffer.color_stderr`; 0 where shading is
    deterministic, i.e. point, spot and directional lights). Per pixel and
    channel it is the mean absolute value of a normal of that standard
    deviation, ``sqrt(2 / pi) * sigma``, with

    - ``sigma = sqrt(s_truth**2 + s_gbuffer**2)`` where the oracle exists
      (the truth against the G-buffer colour at the truth hit's own pixel,
      the two estimates independent);
    - ``sigma = s_truth`` elsewhere (escaped and off-screen truths: an exact
      estimate against the noisy truth; the cubemap's own noise is not
      counted).

    Every value is that mean over the pixels' channels; None without pixels,
    or where a standard error is unknown (NaN: one sample per pixel).

    Attributes
    ----------
    all : float or None
        Over every reflective pixel.
    category : dict of str to float or None
        Per truth category.
    cells : dict of str to dict of str to float or None
        Per truth category, then per SSR outcome.
    """

    all: float | None
    category: dict[str, float | None]
    cells: dict[str, dict[str, float | None]]

    def to_dict(self) -> dict:
        return {"all": self.all, "category": dict(self.category),
                "cells": {name: dict(row) for name, row in self.cells.items()}}

    @classmethod
    def from_dict(cls, data: Mapping) -> NoiseFloor:
        _fields(data, ("all", "category", "cells"), "noise floor")
        return cls(all=data["all"], category=dict(data["category"]),
                   cells={name: dict(row) for name, row in data["cells"].items()})


@dataclass(frozen=True, kw_only=True)
class DisplayTransform:
    """How linear radiance became the display values that ``display`` errors,
    PSNR, SSIM and FLIP are computed on: ``encoding(clip(exposure * radiance))``
    (:func:`ssrtruth.images.tonemap`).

    Attributes
    ----------
    exposure : float
        Scale applied to linear radiance (the render previews' exposure).
    encoding : str
        Transfer function after the clip: ``"sRGB"`` (IEC 61966-2-1).
    clip : tuple of float
        ``(low, high)`` the exposed radiance is clipped to: ``(0.0, 1.0)``.
    """

    exposure: float
    encoding: str = "sRGB"
    clip: tuple[float, float] = (0.0, 1.0)

    def to_dict(self) -> dict:
        return {"exposure": self.exposure, "encoding": self.encoding, "clip": list(self.clip)}

    @classmethod
    def from_dict(cls, data: Mapping) -> DisplayTransform:
        _fields(data, ("exposure", "encoding", "clip"), "display transform")
        return cls(exposure=data["exposure"], encoding=data["encoding"], clip=tuple(data["clip"]))


@dataclass(frozen=True, kw_only=True)
class StepStats:
    """SSR's march and refinement steps per ray, over the reflective pixels.

    Attributes
    ----------
    mean, p50, p99 : float
        Mean, median and 99th percentile of the steps per ray; 0 without
        reflective pixels.
    max : int
        Most steps any ray took; 0 without reflective pixels.
    """

    mean: float
    p50: float
    p99: float
    max: int

    def to_dict(self) -> dict:
        return {"mean": self.mean, "p50": self.p50, "p99": self.p99, "max": self.max}

    @classmethod
    def from_dict(cls, data: Mapping) -> StepStats:
        _fields(data, ("mean", "p50", "p99", "max"), "step statistics")
        return cls(mean=data["mean"], p50=data["p50"], p99=data["p99"], max=data["max"])


@dataclass(frozen=True, kw_only=True)
class PixelCounts:
    """Reflective pixels, in all and per truth category and per SSR outcome.

    Attributes
    ----------
    reflective : int
        Reflective pixels of the view.
    category : dict of str to int
        Pixels per truth category (they add up to ``reflective``).
    outcome : dict of str to int
        Reflective pixels per SSR outcome (those add up to ``reflective``),
        then :data:`NONE_TOTAL`: the pixels of every ``none`` outcome
        together (SSR found no hit, for whatever reason).
    """

    reflective: int
    category: dict[str, int]
    outcome: dict[str, int]

    def to_dict(self) -> dict:
        return {"reflective": self.reflective, "category": dict(self.category), "outcome": dict(self.outcome)}

    @classmethod
    def from_dict(cls, data: Mapping) -> PixelCounts:
        _fields(data, ("reflective", "category", "outcome"), "pixel counts")
        return cls(reflective=data["reflective"], category=dict(data["category"]), outcome=dict(data["outcome"]))


@dataclass(frozen=True, kw_only=True)
class PixelShares:
    """:class:`PixelCounts` as shares of the reflective pixels (0 without any).

    Attributes
    ----------
    category, outcome : dict of str to float
        Share per truth category and per SSR outcome, in [0, 1]; ``outcome``
        ends with :data:`NONE_TOTAL`, the share of every ``none`` together.
    """

    category: dict[str, float]
    outcome: dict[str, float]

    def to_dict(self) -> dict:
        return {"category": dict(self.category), "outcome": dict(self.outcome)}

    @classmethod
    def from_dict(cls, data: Mapping) -> PixelShares:
        _fields(data, ("category", "outcome"), "pixel shares")
        return cls(category=dict(data["category"]), outcome=dict(data["outcome"]))


@dataclass(frozen=True, kw_only=True)
class MethodMetrics:
    """Everything :func:`ssrtruth.errors.compare` measures for one SSR method.

    Attributes
    ----------
    method : str
        The SSR method's name.
    params : dict
        The SSR parameters the trace ran with (``SSRParams.to_dict()``;
        distances in view-space units, steps in pixels or samples as each
        parameter says).
    tolerance : dict
        When a hit counted as the truth's (``ErrorTolerance.to_dict()``:
        ``pixels``, ``depth_relative``, ``normal_cosine`` and ``category``).
    blend : str
        The blend mode of SSR and fallback (:data:`ssrtruth.vocabulary.BLENDS`).
    blur : float
        Blur of the fallback, as the trace's metadata gave it.
    fallback : str or None
        The fallback of the trace's written reflection layer
        (:data:`ssrtruth.vocabulary.FALLBACKS`), as its metadata gave it;
        None where it does not tell (``report.json`` then has no
        ``fallback``). Every variant is measured whatever it is.
    display_transform : DisplayTransform
        The transform of every ``display`` error and of ``composite``.
    counts : PixelCounts
    shares : PixelShares
    confusion : dict of str to dict of str to int
        Reflective pixels per truth category, then per SSR outcome (every
        name of :data:`~ssrtruth.classes.OUTCOME_NAMES`; each row adds up to
        its category's count).
    correct_share_of_visible : float or None
        Share of the pixels whose truth is visible on screen that SSR got
        right; None without such pixels.
    wrong_share : float
        Share of the reflective pixels where SSR reported a wrong hit.
    reflection_error : dict of str to VariantError
        Per variant, in :data:`~ssrtruth.vocabulary.VARIANTS` order, then per
        oracle (:data:`ssrtruth.errors.ORACLES`): ``oracle``, the G-buffer
        colour at the pixel the truth's hit projects to, and ``oracle-3x3``,
        of that pixel's 3 x 3 neighbourhood the one of the truth hit's shape
        whose colour is closest to the truth (the nearest pixel where none
        is): what a perfect screen-space tracer would still get. The 3 x 3
        choice looks at the truth, so it is optimistic: under Monte Carlo
        noise it can fall below :attr:`noise_floor`.
    noise_floor : NoiseFloor
        The error Monte Carlo noise alone leaves.
    recovered : dict of str to dict of str to float or None
        Per fallback variant (:data:`~ssrtruth.vocabulary.FALLBACK_VARIANTS`),
        then per truth category and ``all``: the share of SSR-alone's absolute
        reflection error the variant removes (negative: it adds error); None
        where SSR alone has no error there.
    composite : dict of str to ImageMetrics
        Per variant, in :data:`~ssrtruth.vocabulary.VARIANTS` order.
    steps : StepStats or None
        None for an imported result that brought no steps.
    seconds : float or None
        Wall-clock time of the trace's kernel; None for an imported result
        that brought no time.
    """

    method: str
    params: dict
    tolerance: dict
    blend: str
    blur: float
    display_transform: DisplayTransform
    counts: PixelCounts
    shares: PixelShares
    confusion: dict[str, dict[str, int]]
    correct_share_of_visible: float | None
    wrong_share: float
    reflection_error: dict[str, VariantError]
    noise_floor: NoiseFloor
    recovered: dict[str, dict[str, float | None]]
    composite: dict[str, ImageMetrics]
    steps: StepStats | None
    seconds: float | None
    fallback: str | None = None
    glossy: object = None  #: GlossyMetrics (ssrtruth.glossy_metrics) where the truth is glossy, else None

    def to_dict(self) -> dict:
        """The method's entry of ``report.json``'s ``methods`` (``fallback`` only where known)."""
        out = {
            "method": self.method,
            "params": copy.deepcopy(self.params),
            "tolerance": copy.deepcopy(self.tolerance),
            "blend": self.blend,
            "blur": self.blur,
        }
        if self.fallback is not None:
            out["fallback"] = self.fallback
        out.update({
            "display_transform": self.display_transform.to_dict(),
            "counts": self.counts.to_dict(),
            "shares": self.shares.to_dict(),
            "confusion": {name: dict(row) for name, row in self.confusion.items()},
            "correct_share_of_visible": self.correct_share_of_visible,
            "wrong_share": self.wrong_share,
            "reflection_error": {name: error.to_dict() for name, error in self.reflection_error.items()},
            "noise_floor": self.noise_floor.to_dict(),
            "recovered": {name: dict(row) for name, row in self.recovered.items()},
            "composite": {name: image.to_dict() for name, image in self.composite.items()},
            "steps": None if self.steps is None else self.steps.to_dict(),
            "seconds": self.seconds,
        })
        if self.glossy is not None:
            out["glossy"] = self.glossy.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> MethodMetrics:
        _fields(data, ("method", "params", "tolerance", "blend", "blur", "display_transform", "counts", "shares",
                       "confusion", "correct_share_of_visible", "wrong_share", "reflection_error", "noise_floor",
                       "recovered", "composite", "steps", "seconds"), "method metrics")
        return cls(
            method=data["method"],
            params=copy.deepcopy(dict(data["params"])),
            tolerance=copy.deepcopy(dict(data["tolerance"])),
            blend=data["blend"],
            blur=data["blur"],
            display_transform=DisplayTransform.from_dict(data["display_transform"]),
            counts=PixelCounts.from_dict(data["counts"]),
            shares=PixelShares.from_dict(data["shares"]),
            confusion={name: dict(row) for name, row in data["confusion"].items()},
            correct_share_of_visible=data["correct_share_of_visible"],
            wrong_share=data["wrong_share"],
            reflection_error={name: VariantError.from_dict(error) for name, error in data["reflection_error"].items()},
            noise_floor=NoiseFloor.from_dict(data["noise_floor"]),
            recovered={name: dict(row) for name, row in data["recovered"].items()},
            composite={name: ImageMetrics.from_dict(image) for name, image in data["composite"].items()},
            steps=None if data["steps"] is None else StepStats.from_dict(data["steps"]),
            seconds=data["seconds"],
            fallback=data.get("fallback"),
            glossy=_glossy_from_dict(data.get("glossy")),
        )


def _glossy_from_dict(data):
    if data is None:
        return None
    from .glossy_metrics import GlossyMetrics

    return GlossyMetrics.from_dict(data)


@dataclass(frozen=True, kw_only=True)
class ShapeRoughness:
    """A reflective shape in view.

    Attributes
    ----------
    shape : str
        The shape's name in the scene (its index where it has none).
    pixels : int
        Its reflective pixels.
    roughness : float
        Median roughness (the BSDF's alpha, unitless) over those pixels.
    """

    shape: str
    pixels: int
    roughness: float

    def to_dict(self) -> dict:
        return {"shape": self.shape, "pixels": self.pixels, "roughness": self.roughness}

    @classmethod
    def from_dict(cls, data: Mapping) -> ShapeRoughness:
        _fields(data, ("shape", "pixels", "roughness"), "shape roughness")
        return cls(shape=data["shape"], pixels=data["pixels"], roughness=data["roughness"])


@dataclass(frozen=True, kw_only=True)
class RoughnessSummary:
    """The roughness (the BSDF's alpha, unitless) of the view's reflective pixels.

    Attributes
    ----------
    reflective : int
        Reflective pixels.
    mirror, glossy : int
        Reflective pixels with roughness 0 and > 0.
    glossy_share : float or None
        ``glossy / reflective``; None without reflective pixels.
    min, median, max : float or None
        Roughness over the glossy pixels; None without any.
    shapes : list of ShapeRoughness
        The reflective shapes in view, most pixels first (at most 12).
    """

    reflective: int
    mirror: int
    glossy: int
    glossy_share: float | None
    min: float | None
    median: float | None
    max: float | None
    shapes: list[ShapeRoughness]

    def to_dict(self) -> dict:
        return {"reflective": self.reflective, "mirror": self.mirror, "glossy": self.glossy,
                "glossy_share": self.glossy_share, "min": self.min, "median": self.median, "max": self.max,
                "shapes": [shape.to_dict() for shape in self.shapes]}

    @classmethod
    def from_dict(cls, data: Mapping) -> RoughnessSummary:
        _fields(data, ("reflective", "mirror", "glossy", "glossy_share", "min", "median", "max", "shapes"),
                "roughness summary")
        return cls(reflective=data["reflective"], mirror=data["mirror"], glossy=data["glossy"],
                   glossy_share=data["glossy_share"], min=data["min"], median=data["median"], max=data["max"],
                   shapes=[ShapeRoughness.from_dict(shape) for shape in data["shapes"]])


@dataclass(frozen=True, kw_only=True)
class SceneSummary:
    """What a report says about the scene besides the metrics
    (:func:`ssrtruth.report.scene_summary`).

    Attributes
    ----------
    mirror : list of str
        Shapes made perfect mirrors by override (the user's and the loader's).
    roughness : RoughnessSummary
    defaults : list of str or None
        What the loader chose because the scene file did not say; None where
        the ground truth's metadata does not tell (then the report omits it).
    """

    mirror: list[str]
    roughness: RoughnessSummary
    defaults: list[str] | None = None

    def to_dict(self) -> dict:
        """The report's keys ``mirror``, ``roughness`` and (where set) ``defaults``."""
        out = {"mirror": list(self.mirror), "roughness": self.roughness.to_dict()}
        if self.defaults is not None:
            out["defaults"] = list(self.defaults)
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> SceneSummary:
        _fields(data, ("mirror", "roughness"), "scene summary")
        defaults = data.get("defaults")
        return cls(mirror=list(data["mirror"]), roughness=RoughnessSummary.from_dict(data["roughness"]),
                   defaults=None if defaults is None else list(defaults))


@dataclass(frozen=True, kw_only=True)
class CameraSummary:
    """The view's camera as the report records it.

    Attributes
    ----------
    fov_y : float
        Vertical field of view in degrees.
    near, far : float
        Clip distances in view-space units.
    view_matrix, projection_matrix : list of list of float
        4 x 4, row-major (OpenGL conventions, see :class:`ssrtruth.camera.Camera`).
    """

    fov_y: float
    near: float
    far: float
    view_matrix: list[list[float]]
    projection_matrix: list[list[float]]

    def to_dict(self) -> dict:
        return {"fov_y": self.fov_y, "near": self.near, "far": self.far,
                "view_matrix": [list(row) for row in self.view_matrix],
                "projection_matrix": [list(row) for row in self.projection_matrix]}

    @classmethod
    def from_dict(cls, data: Mapping) -> CameraSummary:
        _fields(data, ("fov_y", "near", "far", "view_matrix", "projection_matrix"), "camera")
        return cls(fov_y=data["fov_y"], near=data["near"], far=data["far"],
                   view_matrix=[list(row) for row in data["view_matrix"]],
                   projection_matrix=[list(row) for row in data["projection_matrix"]])


@dataclass(frozen=True, kw_only=True)
class ShadingSummary:
    """How the render's shading function sampled light (the ground truth's ``shading`` metadata).

    Attributes
    ----------
    samples : int
        Monte Carlo samples per pixel for each non-delta emitter (area lights
        and, with ``environment_lighting``, environments); point, spot and
        directional lights are exact.
    environment_lighting : bool
        Environments light surfaces (Monte Carlo, so noisy); otherwise they
        are only seen by the rays that escape.
    glossy_samples : int or None
        Lobe samples per rough reflective pixel of the glossy truth; None
        where the render has none (only the mirror truth).
    mode : {"direct", "path"}
        The one shading function: direct light only, or with Mitsuba's path
        tracer for the indirect light (``--shading``).
    path_depth : int or None
        With ``mode="path"``: the longest light path in segments from the
        viewer of the shaded point (``--path-depth``).
    """

    samples: int
    environment_lighting: bool
    glossy_samples: int | None = None
    mode: str = "direct"
    path_depth: int | None = None

    def to_dict(self) -> dict:
        out = {"samples": self.samples, "environment_lighting": self.environment_lighting}
        if self.glossy_samples is not None:
            out["glossy_samples"] = self.glossy_samples
        if self.mode != "direct":  # direct shading's summary stays what it was
            out.update(mode=self.mode, path_depth=self.path_depth)
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> ShadingSummary:
        _fields(data, ("samples", "environment_lighting"), "shading")
        glossy, depth = data.get("glossy_samples"), data.get("path_depth")
        return cls(samples=int(data["samples"]), environment_lighting=bool(data["environment_lighting"]),
                   glossy_samples=None if glossy is None else int(glossy), mode=str(data.get("mode", "direct")),
                   path_depth=None if depth is None else int(depth))


@dataclass(frozen=True, kw_only=True)
class CubemapSummary:
    """The fallback cubemap the render captured (``ssrtruth render --cubemap-size/--probe``).

    Attributes
    ----------
    size : int
        Face size in texels.
    probe : list of float
        World-space capture point.
    proxy_min, proxy_max : list of float
        World-space box proxy of the parallax correction (the scene's bounds
        unless the render chose another).
    """

    size: int
    probe: list[float]
    proxy_min: list[float]
    proxy_max: list[float]

    def to_dict(self) -> dict:
        return {"size": self.size, "probe": list(self.probe), "proxy_min": list(self.proxy_min),
                "proxy_max": list(self.proxy_max)}

    @classmethod
    def from_dict(cls, data: Mapping) -> CubemapSummary:
        _fields(data, ("size", "probe", "proxy_min", "proxy_max"), "cubemap")
        return cls(size=int(data["size"]), probe=[float(v) for v in data["probe"]],
                   proxy_min=[float(v) for v in data["proxy_min"]], proxy_max=[float(v) for v in data["proxy_max"]])


@dataclass(frozen=True)
class BillboardSummary:
    """The billboards the BBR variants looked up (``ssrtruth render/run --billboards``).

    Attributes
    ----------
    shapes : list of str
        The captured shapes; empty where the render has none (then ``ssr+bbr`` and ``bbr`` equal
        ``ssr+cm`` and ``cm``).
    resolution : int or None
        Texels along each side of every billboard.

    The capture's and the lookup's wall times are logged by ``run`` (not stored: ``compare`` of the
    directory gives the same report).
    """

    shapes: list[str]
    resolution: int | None = None

    NONE_NOTE: ClassVar[str] = "no billboards: the BBR variants equal the cubemap's (SSR + BBR = SSR + CM, BBR = CM)"

    def to_dict(self) -> dict:
        out = {"shapes": list(self.shapes), "resolution": self.resolution}
        if not self.shapes:
            out["note"] = self.NONE_NOTE
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> BillboardSummary:
        _fields(data, ("shapes",), "billboards")
        resolution = data.get("resolution")
        return cls(shapes=[str(v) for v in data["shapes"]], resolution=None if resolution is None else int(resolution))


@dataclass(frozen=True, kw_only=True)
class Report:
    """One view's report: the scene, the camera and every method's metrics (``report.json``).

    Attributes
    ----------
    scene, view : str or None
        The scene's and the view's names.
    scene_file : str or None
        Path of the scene file the ground truth was rendered from.
    size : tuple of int
        ``(width, height)`` in pixels.
    camera : CameraSummary
    mirror : list of str
        Shapes made perfect mirrors by override.
    versions : dict of str to str
        Versions of ssrtruth and its stack (:func:`ssrtruth.outputs.versions`).
    created : str
        When the report was computed, ISO 8601 in UTC.
    display_transform : DisplayTransform
        The one display transform of every method's ``display`` errors and
        composite metrics (each method's metrics repeat it).
    methods : dict of str to MethodMetrics
        Per SSR method, in the order they were compared.
    roughness : RoughnessSummary
    error_scale : float
        Top of the one colour scale of every error heatmap (linear radiance;
        the 99th percentile of all the maps, :func:`ssrtruth.figures.shared_error_scale`).
    files : list of str
        The files the report is written as, sorted
        (:func:`ssrtruth.outputs.report_files`).
    defaults : list of str or None
        What the scene loader chose because the file did not say; None where
        the ground truth's metadata does not tell (``report.json`` then has
        no ``defaults``).
    gbuffer_source : dict or None
        Set where SSR traced the rasterizer's G-buffer instead of Mitsuba's:
        ``renderer``, ``depth_bits`` and a ``note`` (``report.json`` has no
        ``gbuffer_source`` otherwise).
    shading : ShadingSummary or None
        Monte Carlo samples and environment lighting of the render; None
        where the ground truth's metadata does not tell (``report.json`` then
        has no ``shading``).
    cubemap : CubemapSummary or None
        Size, probe and box proxy of the fallback cubemap; None where unknown
        (``report.json`` then has no ``cubemap``).
    billboards : BillboardSummary or None
        The billboards of the BBR variants (an empty ``shapes`` where there
        are none, with a ``note``); None only in reports read back from
        before billboards existed.
    path : dict or None
        Set in the report of a frame folder of ``ssrtruth path``: where the
        frame lies on its path and its temporal metrics beside the path's
        (:func:`ssrtruth.temporal.files.frame_report_context`); ``report.json``
        has no ``path`` otherwise.
    warnings : list of str
        Settings that bind or make the numbers meaningless, one sentence each
        (:func:`ssrtruth.report.setting_warnings`); empty when none does.
        ``report.json`` always has the list.
    """

    scene: str | None
    view: str | None
    scene_file: str | None
    size: tuple[int, int]
    camera: CameraSummary
    mirror: list[str]
    versions: dict[str, str]
    created: str
    display_transform: DisplayTransform
    methods: dict[str, MethodMetrics]
    roughness: RoughnessSummary
    error_scale: float
    files: list[str]
    defaults: list[str] | None = None
    gbuffer_source: dict | None = None
    shading: ShadingSummary | None = None
    cubemap: CubemapSummary | None = None
    warnings: list[str] = field(default_factory=list)
    billboards: BillboardSummary | None = None
    path: dict | None = None

    def __post_init__(self):
        if len(self.size) != 2:
            raise ValueError(f"report size {self.size!r}: expected (width, height)")

    def to_dict(self) -> dict:
        """``report.json``: every key in the file's order, optional ones only where set."""
        out = {"scene": self.scene, "view": self.view, "scene_file": self.scene_file, "size": list(self.size),
               "camera": self.camera.to_dict(), "mirror": list(self.mirror), "versions": dict(self.versions),
               "created": self.created, "warnings": list(self.warnings)}
        if self.shading is not None:
            out["shading"] = self.shading.to_dict()
        if self.cubemap is not None:
            out["cubemap"] = self.cubemap.to_dict()
        if self.billboards is not None:
            out["billboards"] = self.billboards.to_dict()
        out["display_transform"] = self.display_transform.to_dict()
        out["methods"] = {name: metrics.to_dict() for name, metrics in self.methods.items()}
        out["roughness"] = self.roughness.to_dict()
        if self.defaults is not None:
            out["defaults"] = list(self.defaults)
        if self.gbuffer_source is not None:
            out["gbuffer_source"] = copy.deepcopy(self.gbuffer_source)
        if self.path is not None:
            out["path"] = copy.deepcopy(self.path)
        out["error_scale"] = self.error_scale
        out["files"] = list(self.files)
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> Report:
        """Read ``report.json`` back (ValueError naming the part that is missing or not a mapping)."""
        _fields(data, ("scene", "view", "scene_file", "size", "camera", "mirror", "versions", "created",
                       "display_transform", "methods", "roughness", "error_scale", "files"), "report")
        defaults, source, shading = data.get("defaults"), data.get("gbuffer_source"), data.get("shading")
        cubemap, billboards, path = data.get("cubemap"), data.get("billboards"), data.get("path")
        return cls(scene=data["scene"], view=data["view"], scene_file=data["scene_file"], size=tuple(data["size"]),
                   camera=CameraSummary.from_dict(data["camera"]), mirror=list(data["mirror"]),
                   versions=dict(data["versions"]), created=data["created"],
                   display_transform=DisplayTransform.from_dict(data["display_transform"]),
                   methods={name: MethodMetrics.from_dict(metrics) for name, metrics in data["methods"].items()},
                   roughness=RoughnessSummary.from_dict(data["roughness"]), error_scale=data["error_scale"],
                   files=list(data["files"]), defaults=None if defaults is None else list(defaults),
                   gbuffer_source=None if source is None else copy.deepcopy(dict(source)),
                   shading=None if shading is None else ShadingSummary.from_dict(shading),
                   cubemap=None if cubemap is None else CubemapSummary.from_dict(cubemap),
                   warnings=[str(line) for line in data.get("warnings") or []],
                   billboards=None if billboards is None else BillboardSummary.from_dict(billboards),
                   path=None if path is None else copy.deepcopy(dict(path)))
