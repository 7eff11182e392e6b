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
units, per RGB channel); PSNR is in dB; shares are fractions in [0, 1]; pixel
counts are pixels of the image at the report's size; steps are depth-buffer
samples per ray; seconds are wall-clock seconds.

Names used as keys: categories are :data:`ssrtruth.classes.CATEGORY_NAMES`
(``escaped`` ... ``visible``), outcomes :data:`ssrtruth.classes.OUTCOME_NAMES`
(``none``, ``correct``, ``wrong``), variants :data:`ssrtruth.vocabulary.VARIANTS`
and methods :data:`ssrtruth.vocabulary.METHODS`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Mapping

__all__ = ["ErrorStats", "VariantError", "ImageMetrics", "StepStats", "PixelCounts", "PixelShares",
           "MethodMetrics", "ShapeRoughness", "RoughnessSummary", "SceneSummary", "CameraSummary", "Report"]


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

    Attributes
    ----------
    pixels : int
        How many pixels the statistics are over.
    mae : float or None
        Mean absolute error over the pixels' three channels (linear radiance);
        None without pixels.
    rmse : float or None
        Root-mean-square error over the pixels' three channels (linear
        radiance); None without pixels.
    psnr : float or None
        ``10 log10(data_range**2 / MSE)`` in dB (scikit-image's definition),
        ``data_range`` the largest truth reflection on the view's reflective
        pixels; None without pixels or where the error is exactly 0.
    """

    pixels: int
    mae: float | None
    rmse: float | None
    psnr: float | None

    def to_dict(self) -> dict:
        return {"pixels": self.pixels, "mae": self.mae, "rmse": self.rmse, "psnr": self.psnr}

    @classmethod
    def from_dict(cls, data: Mapping) -> ErrorStats:
        _fields(data, ("pixels", "mae", "rmse", "psnr"), "error statistics")
        return cls(pixels=data["pixels"], mae=data["mae"], rmse=data["rmse"], psnr=data["psnr"])


@dataclass(frozen=True, kw_only=True)
class VariantError:
    """Reflection error of one variant: overall, per truth category, per class.

    Attributes
    ----------
    all : ErrorStats
        Over every reflective pixel.
    category : dict of str to ErrorStats
        Per truth category, over its pixels (every outcome).
    cells : dict of str to dict of str to ErrorStats
        Per truth category, then per SSR outcome: one class each.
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
    """A variant's composite against the truth's composite, whole image.

    Attributes
    ----------
    psnr : float or None
        PSNR of the linear composites in dB, the truth composite's largest
        value as the data range; None where the two are equal.
    ssim : float or None
        SSIM of the linear composites (scikit-image, channels averaged),
        unitless, 1 for equal images; None when not computed (``perceptual``
        off, or an image side under 7 pixels).
    flip : float or None
        Mean FLIP error (NVIDIA, LDR) over the reflective pixels of the
        composites as displayed (the previews' exposure, sRGB), in [0, 1],
        lower is better; None when not computed or without reflective pixels.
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
        Reflective pixels per SSR outcome (they add up to ``reflective``).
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
        Share per truth category and per SSR outcome, in [0, 1].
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
    counts : PixelCounts
    shares : PixelShares
    confusion : dict of str to dict of str to int
        Reflective pixels per truth category, then per SSR outcome.
    correct_share_of_visible : float or None
        Share of the pixels whose truth is visible on screen that SSR got
        right; None without such pixels.
    wrong_share : float
        Share of the reflective pixels where SSR reported a wrong hit.
    reflection_error : dict of str to VariantError
        Per variant, in :data:`~ssrtruth.vocabulary.VARIANTS` order.
    recovered : dict of str to dict of str to float or None
        Per fallback variant (:data:`~ssrtruth.vocabulary.FALLBACK_VARIANTS`),
        then per truth category and ``all``: the share of SSR-alone's absolute
        reflection error the variant removes (negative: it adds error); None
        where SSR alone has no error there.
    composite : dict of str to ImageMetrics
        Per variant, in :data:`~ssrtruth.vocabulary.VARIANTS` order.
    steps : StepStats
    seconds : float
        Wall-clock time of the trace's kernel.
    """

    method: str
    params: dict
    tolerance: dict
    blend: str
    blur: float
    counts: PixelCounts
    shares: PixelShares
    confusion: dict[str, dict[str, int]]
    correct_share_of_visible: float | None
    wrong_share: float
    reflection_error: dict[str, VariantError]
    recovered: dict[str, dict[str, float | None]]
    composite: dict[str, ImageMetrics]
    steps: StepStats
    seconds: float

    def to_dict(self) -> dict:
        """The method's entry of ``report.json``'s ``methods``."""
        return {
            "method": self.method,
            "params": copy.deepcopy(self.params),
            "tolerance": copy.deepcopy(self.tolerance),
            "blend": self.blend,
            "blur": self.blur,
            "counts": self.counts.to_dict(),
            "shares": self.shares.to_dict(),
            "confusion": {name: dict(row) for name, row in self.confusion.items()},
            "correct_share_of_visible": self.correct_share_of_visible,
            "wrong_share": self.wrong_share,
            "reflection_error": {name: error.to_dict() for name, error in self.reflection_error.items()},
            "recovered": {name: dict(row) for name, row in self.recovered.items()},
            "composite": {name: image.to_dict() for name, image in self.composite.items()},
            "steps": self.steps.to_dict(),
            "seconds": self.seconds,
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> MethodMetrics:
        _fields(data, ("method", "params", "tolerance", "blend", "blur", "counts", "shares", "confusion",
                       "correct_share_of_visible", "wrong_share", "reflection_error", "recovered", "composite",
                       "steps", "seconds"), "method metrics")
        return cls(
            method=data["method"],
            params=copy.deepcopy(dict(data["params"])),
            tolerance=copy.deepcopy(dict(data["tolerance"])),
            blend=data["blend"],
            blur=data["blur"],
            counts=PixelCounts.from_dict(data["counts"]),
            shares=PixelShares.from_dict(data["shares"]),
            confusion={name: dict(row) for name, row in data["confusion"].items()},
            correct_share_of_visible=data["correct_share_of_visible"],
            wrong_share=data["wrong_share"],
            reflection_error={name: VariantError.from_dict(error) for name, error in data["reflection_error"].items()},
            recovered={name: dict(row) for name, row in data["recovered"].items()},
            composite={name: ImageMetrics.from_dict(image) for name, image in data["composite"].items()},
            steps=StepStats.from_dict(data["steps"]),
            seconds=data["seconds"],
        )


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
    methods : dict of str to MethodMetrics
        Per SSR method, in the order they were compared.
    roughness : RoughnessSummary
    error_scale : float
        Top of the one colour scale of every error heatmap (linear radiance;
        :func:`ssrtruth.figures.shared_error_scale`).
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
    """

    scene: str | None
    view: str | None
    scene_file: str | None
    size: tuple[int, int]
    camera: CameraSummary
    mirror: list[str]
    versions: dict[str, str]
    created: str
    methods: dict[str, MethodMetrics]
    roughness: RoughnessSummary
    error_scale: float
    files: list[str]
    defaults: list[str] | None = None
    gbuffer_source: dict | None = None

    def __post_init__(self):
        if len(self.size) != 2:
            raise ValueError(f"report size {self.size!r}: expected (width, height)")

    def to_dict(self) -> dict:
        """``report.json``: every key in the file's order, optional ones only where set."""
        out = {"scene": self.scene, "view": self.view, "scene_file": self.scene_file, "size": list(self.size),
               "camera": self.camera.to_dict(), "mirror": list(self.mirror), "versions": dict(self.versions),
               "created": self.created,
               "methods": {name: metrics.to_dict() for name, metrics in self.methods.items()},
               "roughness": self.roughness.to_dict()}
        if self.defaults is not None:
            out["defaults"] = list(self.defaults)
        if self.gbuffer_source is not None:
            out["gbuffer_source"] = copy.deepcopy(self.gbuffer_source)
        out["error_scale"] = self.error_scale
        out["files"] = list(self.files)
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> Report:
        """Read ``report.json`` back (ValueError naming the part that is missing or not a mapping)."""
        _fields(data, ("scene", "view", "scene_file", "size", "camera", "mirror", "versions", "created", "methods",
                       "roughness", "error_scale", "files"), "report")
        defaults, source = data.get("defaults"), data.get("gbuffer_source")
        return cls(scene=data["scene"], view=data["view"], scene_file=data["scene_file"], size=tuple(data["size"]),
                   camera=CameraSummary.from_dict(data["camera"]), mirror=list(data["mirror"]),
                   versions=dict(data["versions"]), created=data["created"],
                   methods={name: MethodMetrics.from_dict(metrics) for name, metrics in data["methods"].items()},
                   roughness=RoughnessSummary.from_dict(data["roughness"]), error_scale=data["error_scale"],
                   files=list(data["files"]), defaults=None if defaults is None else list(defaults),
                   gbuffer_source=None if source is None else copy.deepcopy(dict(source)))
