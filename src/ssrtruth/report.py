"""A view's report: every method's metrics in one :class:`~ssrtruth.metrics.Report`
(:func:`build_report`), and its self-contained HTML page (:func:`write_html`,
from the package's ``templates/report.html.j2``).

The pictures the page embeds are drawn by :mod:`ssrtruth.figures`; the files
are written by :func:`ssrtruth.outputs.write_report`. Jinja2 is imported
inside :func:`write_html`, so importing this module stays cheap.
"""

from __future__ import annotations

import base64
import copy
import dataclasses
import functools
import math
from dataclasses import dataclass
from numbers import Real
from typing import NamedTuple

import numpy as np

from .buffers import GBuffer, Truth
from .categories import Category
from .classes import CATEGORY_NAMES, CLASS_CODES, MISSES, OUTCOME_NAMES, Outcome
from .figures import OUTCOME_ORDER, format_share, outcome_label, shared_error_scale
from .metrics import (NONE_TOTAL, BillboardSummary, CameraSummary, CubemapSummary, DisplayTransform, Report,
                      RoughnessSummary, SceneSummary, ShadingSummary, ShapeRoughness)
from .vocabulary import FALLBACK_VARIANTS, METHODS, VARIANTS, variant_label, variant_with_fallback

__all__ = ["ScoredView", "ReportPictures", "build_report", "scene_summary", "setting_warnings", "trace_warnings",
           "cubemap_summary", "billboard_summary", "lead_sentence", "write_pages", "write_html",
           "MISSING", "BUDGET_WARNING_SHARE", "NO_LIGHT_WARNING", "GLOSSY_TRUTH_NOTE", "MIRROR_TRUTH_NOTE",
           "ORACLE_NOTE", "NOISE_FLOOR_NOTE", "SHADING_NOTE", "DISPLAY_NOTE", "ORACLE_LABELS"]

#: What a missing value (None, NaN) renders as.
MISSING = "\u2013"
#: What the truth is on glossy surfaces when the render holds the glossy truth (the default where rough
#: reflective surfaces are in view), said in the page's scene section.
GLOSSY_TRUTH_NOTE = ("On glossy pixels (roughness > 0) the truth is the glossy truth: the mean incoming radiance "
                     "over the BSDF's specular lobe, sampled through Mitsuba with the one shading function at "
                     "every lobe hit, with its standard error; mirrors keep the exact mirror ray "
                     "r = d \u2212 2 (n\u00b7d) n. SSR is judged against it there (see each method's glossy "
                     "section).")
#: The same note for a render without the glossy truth.
MIRROR_TRUTH_NOTE = ("The truth is the exact mirror ray r = d \u2212 2 (n\u00b7d) n on every reflective pixel, "
                     "glossy ones included: this render has no glossy truth (rendered without it, or before it "
                     "existed), so a glossy surface's blur is integrated neither in the truth nor in SSR, and "
                     "both are compared as perfect mirrors there.")
#: What the glossy section of a method measures.
GLOSSY_SECTION_NOTE = ("Rough reflective pixels (roughness = GGX alpha > 0) by roughness: each variant's reflection "
                       "against the glossy truth (the lobe's mean incoming radiance, BSDF-sampled), the truth's own "
                       "standard error there, where the lobe's samples went (their truth categories), and FLIP of "
                       "the composite over the bin's pixels. SSR's class map on these pixels judges one ray "
                       "against the mirror truth; these numbers judge the colour.")
#: What the oracle rows are, said beside every error table.
ORACLE_NOTE = ("The oracle rows are the floor of any screen-space method, what a perfect tracer would still get: "
               "the G-buffer colour at the pixel the truth's mirror hit projects to (nearest pixel), or, of that "
               "pixel's 3\u00d73 neighbourhood, the pixel of the hit's shape whose colour is closest to the truth; "
               "the oracle exists only where the hit is on screen, so escaped and off-screen pixels have no oracle "
               "and its \u2018all\u2019 is over the other pixels (the 3\u00d73 choice looks at the truth, so under "
               "Monte Carlo noise it can fall below the noise floor).")
#: What the noise floor is.
NOISE_FLOOR_NOTE = ("The noise floor is the mean absolute error Monte Carlo noise alone would leave: per pixel and "
                    "channel \u221a(2/\u03c0)\u00b7\u221a(s_truth\u00b2 + s_G-buffer\u00b2), the mean |x| of a "
                    "normal whose standard deviation combines the standard errors of the truth and of the G-buffer "
                    "colour at the hit's pixel (the truth's alone where there is no oracle); it is 0 where only "
                    "point, spot and directional lights shine.")
#: What the samples and the environment switch mean.
SHADING_NOTE = ("Area lights, and lighting environments when environment lighting is on, are sampled by Monte "
                "Carlo with this many samples per pixel, so their radiance carries noise (the noise floor); with "
                "environment lighting off the environment is only seen by escaped rays, and point, spot and "
                "directional lights are always exact.")
#: What the display transform is (the exposure is written beside it).
DISPLAY_NOTE = ("Displayed errors, PSNR, SSIM and FLIP compare the images as shown: linear radiance times the "
                "exposure, clipped to [0, 1], sRGB-encoded; PSNR and SSIM are over the reflective pixels only "
                "(elsewhere every composite equals the truth's), with data range 1, so they compare across scenes.")
#: Row labels of the oracles (:data:`ssrtruth.errors.ORACLES`).
ORACLE_LABELS = {"oracle": "oracle (nearest pixel)", "oracle-3x3": "oracle (3\u00d73, same shape)"}
#: Truth categories where no oracle exists.
_NO_ORACLE = ("escaped", "offscreen")
#: At most this many shapes are listed in the reflective-surfaces table.
_SHAPES_LISTED = 12
#: The step budget "binds" when it ends more than this share of the reflective pixels' rays on screen.
BUDGET_WARNING_SHARE = 0.01
#: Radiance below this on every valid pixel: the scene has no light reaching the camera.
NO_LIGHT_RADIANCE = 1e-6
#: The warning of a scene without light (every radiance 0).
NO_LIGHT_WARNING = "the scene has no light reaching the camera: every radiance is 0, errors read 0"


@dataclass(frozen=True, kw_only=True)
class ScoredView:
    """What :func:`build_report` computed for a render directory.

    Attributes
    ----------
    report : Report
    results : dict
        Method -> ``(MethodMetrics, ClassMap, layers)`` of
        :func:`ssrtruth.errors.compare`: what the pictures and EXRs need.
    gbuffer : GBuffer
    truth : Truth
    exposure : float
        Tone-map exposure of the render's previews, shared by the pictures
        and the report's display transform.
    traces : dict
        Method -> its :class:`~ssrtruth.buffers.Trace` (SSR's hit pixel and
        steps, for the page's pixel viewer); may lack methods (the viewer
        then shows no SSR hit or steps for them).
    """

    report: Report
    results: dict
    gbuffer: GBuffer
    truth: Truth
    exposure: float
    traces: dict = dataclasses.field(default_factory=dict)

    @property
    def methods(self) -> list:
        return list(self.results)


def build_report(inputs, *, tolerance=None, perceptual: bool = True, fallbacks=None, warnings=(),
                 path: dict | None = None) -> ScoredView:
    """Score every trace of a read-back render directory against its truth.

    Parameters
    ----------
    inputs : ssrtruth.jobs.RenderDirectory
    tolerance : ErrorTolerance, optional
    perceptual : bool
        Compute SSIM and FLIP (the slowest metrics).
    fallbacks : dict, optional
        :func:`ssrtruth.fallback.fallback_layers` of the view, when the caller
        has them already (``run`` does); computed here otherwise.
    warnings : sequence of str
        More warnings for the report (the self-checks of imported results),
        after those of :func:`setting_warnings`.
    path : dict, optional
        The report's ``path`` section where the directory is a frame folder
        of ``ssrtruth path`` (:func:`ssrtruth.temporal.files.frame_report_context`).

    ``inputs.billboards`` (where the render directory has ``billboards.exr``)
    feeds the BBR variants; without it they equal the cubemap's and
    ``report.billboards`` says "no billboards".

    Returns
    -------
    ScoredView
        Its ``report`` names the files :func:`ssrtruth.outputs.write_report`
        writes it as (``files``), the one colour scale of their error
        heatmaps (``error_scale``), the display transform of every method
        (the previews' exposure) and the render's ``shading`` metadata.
    """
    import datetime

    from .classes import ErrorTolerance
    from .errors import compare
    from .outputs import report_files, versions

    tolerance = tolerance or ErrorTolerance()
    gbuffer, meta, truth, cubemap = inputs.gbuffer, inputs.metadata, inputs.truth, inputs.cubemap
    exposure = float(meta.get("preview_exposure") or 1.0)
    camera = gbuffer.camera
    results, shared = {}, ({} if fallbacks is None else {"fallbacks": fallbacks})
    billboards = getattr(inputs, "billboards", None)
    for method, (trace, trace_meta) in inputs.traces.items():
        metrics, class_map, layers = compare(gbuffer, truth, trace, cubemap, tolerance=tolerance,
                                             blend_mode=trace_meta.get("blend", "fade"),
                                             blur=float(trace_meta.get("blur", 0.0)), exposure=exposure,
                                             shared=shared, perceptual=perceptual, billboards=billboards)
        if trace_meta.get("fallback") is not None:
            metrics = dataclasses.replace(metrics, fallback=str(trace_meta["fallback"]))
        if getattr(truth, "has_glossy", False):
            metrics = dataclasses.replace(metrics, glossy=_glossy_section(
                gbuffer, truth, cubemap, trace, trace_meta, layers, exposure=exposure, perceptual=perceptual,
                shared=shared))
        description = getattr(trace, "description", None)
        if description is not None:  # an imported result (ssrtruth.external): none of our parameters
            metrics = dataclasses.replace(
                metrics, params={"imported": copy.deepcopy(description)},
                steps=metrics.steps if trace.has_steps else None,
                seconds=metrics.seconds if trace.has_seconds else None)
        # The report needs the composites and the error maps; the reflection and oracle layers
        # (a full-size RGB image per variant) go now, not after the last method (memory).
        results[method] = (metrics, class_map, {k: layers[k] for k in ("composite", "error")})
        del layers  # this method's reflection layers go now, not when the next compare returns (memory)
    summary = scene_summary(gbuffer, meta)
    shading = meta.get("shading")
    methods = {m: r[0] for m, r in results.items()}
    report = Report(
        scene=meta.get("scene"), view=meta.get("view"), scene_file=meta.get("scene_file"),
        size=(camera.width, camera.height),
        camera=CameraSummary(fov_y=camera.fov_y, near=camera.near, far=camera.far,
                             view_matrix=camera.view_matrix.tolist(),
                             projection_matrix=camera.projection_matrix.tolist()),
        mirror=summary.mirror,
        versions=versions(),
        created=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        display_transform=DisplayTransform(exposure=exposure),
        methods=methods,
        roughness=summary.roughness,
        defaults=summary.defaults,
        gbuffer_source=meta.get("gbuffer_source"),
        error_scale=shared_error_scale(
            {f"{m}/{v}": r[2]["error"][v] for m, r in results.items() for v in VARIANTS}, gbuffer.reflective),
        files=sorted(report_files(results)),
        shading=None if shading is None else ShadingSummary.from_dict(shading),
        cubemap=cubemap_summary(cubemap),
        warnings=setting_warnings(gbuffer, cubemap, methods) + list(warnings),
        billboards=billboard_summary(billboards),
        path=path,
    )
    return ScoredView(report=report, results=results, gbuffer=gbuffer, truth=truth, exposure=exposure,
                      traces={method: trace for method, (trace, _) in inputs.traces.items()})


def _glossy_section(gbuffer, truth, cubemap, trace, trace_meta: dict, layers: dict, *, exposure: float,
                    perceptual: bool, shared: dict):
    """:func:`ssrtruth.glossy_metrics.glossy_metrics` of one method: its reflection layers against the
    glossy truth by roughness bin; FLIP of the chosen variant's composite with the perceptual metrics; the
    noise split of a stochastic trace over :data:`~ssrtruth.glossy_metrics.NOISE_SEEDS` seeds (traced again
    here, with the trace's own blend and blur)."""
    from .glossy_metrics import NOISE_SEEDS, glossy_metrics, noise_split

    rough = np.asarray(gbuffer.reflective, dtype=bool) & (np.asarray(gbuffer.roughness) > 0)
    if not rough.any():
        return None
    chosen = _COMPARED_VARIANT  # as the methods' comparison (the page labels it so)
    flip_map = _flip_map(truth.composite, layers["composite"][chosen], rough, exposure) if perceptual else None
    params = getattr(trace, "params", None)
    mode = getattr(params, "glossy", "none") if getattr(trace, "description", None) is None else "imported"
    noise = None
    if mode == "stochastic":
        from .fallback import resolve_variants
        from .ssr import trace as trace_again

        seeded = [layers["reflection"][chosen]]
        for offset in range(1, NOISE_SEEDS):
            seed = (params.glossy_seed + offset) % 2 ** 32
            again = trace_again(gbuffer, method=trace.method, params=dataclasses.replace(params, glossy_seed=seed))
            resolved = resolve_variants(gbuffer, again, cubemap, blend_mode=trace_meta.get("blend", "fade"),
                                        blur=float(trace_meta.get("blur", 0.0)), fallbacks=shared.get("fallbacks"))
            seeded.append(resolved.reflection[chosen])
        noise = noise_split(gbuffer, truth, seeded, variant=chosen)
    return glossy_metrics(gbuffer, truth, layers["reflection"], mode=mode, flip_map=flip_map, noise=noise)


def _flip_map(reference: np.ndarray, test: np.ndarray, mask: np.ndarray, exposure: float) -> np.ndarray:
    """FLIP's map of two composites as displayed, (H, W) float32, over ``mask``'s bounding box plus FLIP's
    reach (:func:`ssrtruth.errors.flip_error_map` on the crop ``compare`` uses: whole-image values there;
    0 elsewhere, where it is not read)."""
    from .errors import _reflective_crop, flip_error_map
    from .images import tonemap

    crop = _reflective_crop(mask)
    shown = [np.ascontiguousarray(tonemap(np.asarray(image)[crop], exposure=exposure), dtype=np.float32)
             for image in (reference, test)]
    out = np.zeros(mask.shape, dtype=np.float32)
    out[crop] = flip_error_map(*shown)
    return out


def cubemap_summary(cubemap) -> CubemapSummary | None:
    """Size, probe and box proxy of a :class:`~ssrtruth.buffers.Cubemap` (None for None)."""
    if cubemap is None:
        return None
    return CubemapSummary(size=cubemap.resolution, probe=[float(v) for v in cubemap.probe],
                          proxy_min=[float(v) for v in cubemap.proxy_min],
                          proxy_max=[float(v) for v in cubemap.proxy_max])


def billboard_summary(billboards) -> BillboardSummary:
    """What the report states of the view's billboards (an empty ``shapes`` without any)."""
    if billboards is None:
        return BillboardSummary(shapes=[])
    return BillboardSummary(shapes=list(billboards.shapes), resolution=billboards.resolution)


def setting_warnings(gbuffer, cubemap, methods) -> list[str]:
    """The settings that bind, or that make the numbers meaningless, one sentence each.

    Parameters
    ----------
    gbuffer : GBuffer
        Its ``valid``, ``color``, ``reflective``, ``position``, ``normal``,
        ``shape_id``/``shape_names`` and ``camera``.
    cubemap : Cubemap or None
        Its ``probe`` and ``proxy_min``/``proxy_max`` (no probe checks without one).
    methods : dict of str to MethodMetrics
        Each method's ``params`` (the resolved ``max_steps``), ``fallback``
        and ``shares``.

    Returns
    -------
    list of str
        In this order, each only where it applies:

        * no light: the G-buffer colour is below :data:`NO_LIGHT_RADIANCE` on
          every valid pixel (:data:`NO_LIGHT_WARNING`);
        * the cubemap probe outside the box proxy (the scene's bounds), or
          behind a planar reflective surface in view (under the floor);
        * per method, the step budget ending more than
          :data:`BUDGET_WARNING_SHARE` of the reflective pixels' rays on
          screen (outcome ``none: budget``);
        * per method, ``fallback`` ``none`` while some reflected rays escape
          the scene (truth category ``escaped``): nothing fills them.

    Flags are named as ``ssrtruth run`` spells them (``--max-steps``,
    ``--fallback``, ``--probe``).
    """
    out = []
    valid = np.asarray(gbuffer.valid, dtype=bool)
    color = np.asarray(gbuffer.color)
    if valid.any() and not np.any(np.abs(color[valid]) >= NO_LIGHT_RADIANCE):
        out.append(NO_LIGHT_WARNING)
    if cubemap is not None:
        out += _probe_warnings(gbuffer, cubemap)
    camera = gbuffer.camera
    auto_budget = max(camera.width, camera.height)
    budget_name = OUTCOME_NAMES[Outcome.BUDGET]
    for method, metrics in methods.items():
        share = float((metrics.shares.outcome or {}).get(budget_name) or 0.0)
        line = _budget_warning(method, share, (metrics.params or {}).get("max_steps"), auto_budget)
        if line:
            out.append(line)
        out += _glossy_warnings(gbuffer, method, (metrics.params or {}).get("glossy"))
        escaped = float((metrics.shares.category or {}).get(CATEGORY_NAMES[Category.ESCAPED]) or 0.0)
        if metrics.fallback == "none" and escaped > 0:
            out.append(f"{method}: --fallback none while {format_share(escaped)} of rays escape the scene: their "
                       "reflection is black; use --fallback pccm or cm")
    return out


def trace_warnings(gbuffer, trace) -> list[str]:
    """What :func:`setting_warnings` can tell from a trace alone (``ssrtruth trace``): the step budget
    ending more than :data:`BUDGET_WARNING_SHARE` of the reflective pixels' rays on screen."""
    from .vocabulary import EndReason

    reflective = np.asarray(gbuffer.reflective, dtype=bool)
    total = int(np.count_nonzero(reflective))
    if not total:
        return []
    ended = np.count_nonzero(reflective & ~np.asarray(trace.hit, bool)
                             & (np.asarray(trace.end_reason) == int(EndReason.BUDGET)))
    camera = gbuffer.camera
    line = _budget_warning(trace.method, ended / total, trace.params.max_steps, max(camera.width, camera.height))
    return ([line] if line else []) + _glossy_warnings(gbuffer, trace.method, trace.params.glossy)


def _glossy_warnings(gbuffer, method: str, glossy) -> list[str]:
    """A glossy mode on a view without rough reflective pixels changes nothing: say so."""
    if glossy in (None, "none"):
        return []
    rough = np.asarray(gbuffer.reflective, dtype=bool) & (np.asarray(gbuffer.roughness) > 0)
    if rough.any():
        return []
    return [f"{method}: --glossy {glossy} on a view without rough reflective pixels (roughness > 0): every "
            "reflective pixel is a mirror, traced as without it"]


def _budget_warning(method: str, share: float, steps, auto_budget: int) -> str | None:
    """The budget warning of one method (None at or under :data:`BUDGET_WARNING_SHARE`)."""
    if not share > BUDGET_WARNING_SHARE:
        return None
    if steps is None or steps == auto_budget:
        return (f"{method}: the step budget (--max-steps auto: {auto_budget}, max(W, H)) ended "
                f"{format_share(share)} of rays on screen; raise it with --max-steps N")
    return (f"{method}: the step budget (--max-steps {steps}) ended {format_share(share)} of rays on screen; "
            "raise it or use auto")


def _vector(values) -> str:
    return "(" + ", ".join(f"{float(v) if abs(float(v)) > 1e-9 else 0.0:.3g}" for v in values) + ")"


def _probe_warnings(gbuffer, cubemap) -> list[str]:
    """The probe outside the box proxy, or behind a planar reflective surface in view."""
    probe = np.asarray(cubemap.probe, dtype=np.float64)
    lo, hi = np.asarray(cubemap.proxy_min, np.float64), np.asarray(cubemap.proxy_max, np.float64)
    extent = float(np.linalg.norm(hi - lo)) or 1.0
    out = []
    if np.any(probe < lo - 1e-6 * extent) or np.any(probe > hi + 1e-6 * extent):
        out.append(f"the cubemap probe {_vector(probe)} is outside the scene's bounds {_vector(lo)} .. "
                   f"{_vector(hi)}: the cubemap sees the scene from outside; move it with --probe X,Y,Z")
    reflective = np.asarray(gbuffer.reflective, dtype=bool)
    if not reflective.any():
        return out
    probe_view = (np.asarray(gbuffer.camera.view_matrix, np.float64) @ np.append(probe, 1.0))[:3]
    shape_id = np.asarray(gbuffer.shape_id)
    names = list(gbuffer.shape_names or ())
    for shape in np.unique(shape_id[reflective]).tolist():
        mask = reflective & (shape_id == shape)
        if np.count_nonzero(mask) < 3:
            continue
        normals = np.asarray(gbuffer.normal, np.float64)[mask]
        points = np.asarray(gbuffer.position, np.float64)[mask]
        mean = normals.mean(axis=0)
        if np.linalg.norm(mean) < 1e-9:
            continue
        mean /= np.linalg.norm(mean)
        centre = points.mean(axis=0)
        planar = (normals @ mean).min() > 0.999 and np.abs((points - centre) @ mean).max() < 1e-3 * extent
        behind = float((probe_view - centre) @ mean)
        if planar and behind < -1e-4 * extent:
            name = names[shape] if 0 <= shape < len(names) else str(shape)
            out.append(f"the cubemap probe {_vector(probe)} is under the reflective surface {name!r} "
                       f"({-behind:.3g} behind its plane, away from the camera): the cubemap sees it from below; "
                       "move it with --probe X,Y,Z")
    return out


def scene_summary(gbuffer, metadata: dict | None = None) -> SceneSummary:
    """What a report says about the scene besides the metrics.

    Parameters
    ----------
    gbuffer : GBuffer
        Its ``reflective``, ``roughness``, ``shape_id`` and ``shape_names``.
    metadata : dict, optional
        The ground truth's metadata (:func:`ssrtruth.outputs.ground_truth_metadata`):
        its ``defaults`` (what the loader chose because the file did not say)
        and ``mirror`` are passed on.

    Returns
    -------
    SceneSummary
        ``mirror``, ``defaults`` (None when the metadata has none) and
        ``roughness``: reflective, mirror (roughness 0) and glossy (> 0)
        pixels, the glossy share, the glossy pixels' roughness range and the
        reflective shapes in view by pixels (at most 12).
    """
    reflective = np.asarray(gbuffer.reflective, dtype=bool)
    roughness = np.asarray(gbuffer.roughness, dtype=np.float64)
    glossy = reflective & (roughness > 0)
    values = roughness[glossy]
    total = int(np.count_nonzero(reflective))
    ids, counts = np.unique(np.asarray(gbuffer.shape_id)[reflective], return_counts=True)
    names = list(gbuffer.shape_names or ())
    shapes = []
    for shape, count in sorted(zip(ids.tolist(), counts.tolist()), key=lambda item: -item[1])[:_SHAPES_LISTED]:
        mask = reflective & (np.asarray(gbuffer.shape_id) == shape)
        shapes.append(ShapeRoughness(shape=names[shape] if 0 <= shape < len(names) else str(shape),
                                     pixels=int(count), roughness=float(np.median(roughness[mask]))))
    defaults = None
    if metadata is not None and "defaults" in metadata:
        defaults = [str(line) for line in metadata.get("defaults") or []]
    return SceneSummary(
        mirror=list((metadata or {}).get("mirror") or []),
        roughness=RoughnessSummary(
            reflective=total, mirror=total - int(values.size), glossy=int(values.size),
            glossy_share=values.size / total if total else None,
            min=float(values.min()) if values.size else None,
            median=float(np.median(values)) if values.size else None,
            max=float(values.max()) if values.size else None,
            shapes=shapes),
        defaults=defaults)


# ---------------------------------------------------------------- HTML

class _Measure(NamedTuple):
    """A row of the methods' comparison: a value of each method's metrics."""

    label: str
    path: tuple[str, ...]  #: keys into a method's ``report.json`` entry
    kind: str              #: how it is written: share, seconds, steps, psnr or flip
    better: str            #: "higher" or "lower"


#: The variant whose composites the thesis compares its methods with: SSR
#: falling back to its parallax-corrected cubemap.
_COMPARED_VARIANT = variant_with_fallback("pccm").name

#: The rows of the thesis's comparison of the SSR methods.
_COMPARISON = (
    _Measure("correct share of visible", ("correct_share_of_visible",), "share", "higher"),
    _Measure("wrong share", ("wrong_share",), "share", "lower"),
    _Measure("steps mean", ("steps", "mean"), "steps", "lower"),
    _Measure("steps p99", ("steps", "p99"), "steps", "lower"),
    _Measure("seconds (trace)", ("seconds",), "seconds", "lower"),
    _Measure(f"composite PSNR on reflective pixels, displayed, {variant_label(_COMPARED_VARIANT)}",
             ("composite", _COMPARED_VARIANT, "psnr"), "psnr", "higher"),
    _Measure(f"composite FLIP, {variant_label(_COMPARED_VARIANT)}", ("composite", _COMPARED_VARIANT, "flip"),
             "flip", "lower"),
)

#: Number formats of the comparison's kinds of values, and of their differences.
_MEASURE_FORMATS = {"steps": ".1f", "psnr": ".2f", "flip": ".4f"}
_CHANGE_FORMATS = {"steps": "+.1f", "psnr": "+.2f", "flip": "+.4f"}
#: Units written after the values (and differences) of the comparison's kinds.
_MEASURE_UNITS = {"psnr": " dB"}

_MIME_SIGNATURES = ((b"\x89PNG\r\n\x1a\n", "image/png"), (b"\xff\xd8\xff", "image/jpeg"),
                    (b"GIF87a", "image/gif"), (b"GIF89a", "image/gif"))


def write_pages(path_of, scored: ScoredView, data: dict) -> None:
    """Write the report's pictures and ``report.html`` (the files of
    :func:`ssrtruth.outputs.report_files` but the EXRs and the JSON).

    Every picture is at the render's resolution, made as an array
    (:mod:`ssrtruth.figures`: a look-up-table tone map, a colour-mapped error,
    the class map over the dimmed composite) and encoded by
    :func:`~ssrtruth.figures.png_bytes` on two threads; no matplotlib figure.
    The page embeds the very same PNG bytes, and its viewer's per-pixel data
    (:func:`ssrtruth.viewer.pack_viewer`).

    Parameters
    ----------
    path_of : callable
        File name -> the path to write it at (``OutputSet.path``: a
        temporary published with the command's other outputs).
    scored : ScoredView
    data : dict
        ``scored.report.to_dict()`` (serialised once by the caller).
    """
    from concurrent.futures import ThreadPoolExecutor

    from . import figures
    from .viewer import pack_viewer

    gbuffer, truth, exposure = scored.gbuffer, scored.truth, scored.exposure
    reflective, vmax = gbuffer.reflective, scored.report.error_scale
    shown = {}  # variant -> [(radiance, display image)]: the fallbacks alone are the same under every method

    def display(radiance, name):
        radiance = np.asarray(radiance)
        for earlier, image in shown.get(name, ()):
            if earlier is radiance or np.array_equal(earlier, radiance):
                return image
        image = figures.display_image(radiance, exposure=exposure)
        shown.setdefault(name, []).append((radiance, image))
        return image

    def panels(layers):
        return figures.png_bytes(figures.panel_row([display(truth.composite, "truth"),
                                                    *(display(layers["composite"][v], v) for v in VARIANTS)]))

    def errors(layers, name):
        return figures.png_bytes(figures.error_image(layers["error"][name], reflective, vmax=vmax))

    background = figures.dimmed_image(display(truth.composite, "truth"))
    with ThreadPoolExecutor(max_workers=2) as pool:  # numpy and zlib let go of the GIL
        jobs = {}
        for method, (_, classes, layers) in scored.results.items():
            jobs[f"panels-{method}.png"] = pool.submit(panels, layers)
            jobs[f"classes-{method}.png"] = pool.submit(
                lambda classes=classes: figures.png_bytes(figures.class_overlay_image(classes, background)))
            for name, variant in VARIANTS.items():
                jobs[f"error-{method}-{variant.file_suffix}.png"] = pool.submit(errors, layers, name)
        packed = pack_viewer(scored)
        files = {name: job.result() for name, job in jobs.items()}
    for name, content in files.items():
        with open(path_of(name), "wb") as handle:
            handle.write(content)
    pictures = {method: ReportPictures(
        panels=files[f"panels-{method}.png"], classes=files[f"classes-{method}.png"],
        errors={name: files[f"error-{method}-{v.file_suffix}.png"] for name, v in VARIANTS.items()})
        for method in scored.results}
    write_html(path_of("report.html"), data, {}, pictures=pictures, viewer=packed)


@dataclass(frozen=True)
class ReportPictures:
    """One method's pictures on the page, as PNG bytes (what :func:`write_pages` writes).

    Attributes
    ----------
    panels : bytes
        ``panels-<method>.png``: truth | each variant of
        :data:`~ssrtruth.vocabulary.VARIANTS`, at the render's resolution,
        :data:`~ssrtruth.figures.PANEL_GAP` apart.
    classes : bytes
        ``classes-<method>.png``: the class map over the dimmed composite.
    errors : dict
        Variant -> ``error-<method>-<suffix>.png``, one colour scale.
    """

    panels: bytes
    classes: bytes
    errors: dict


def lead_sentence(method: str, metrics) -> str:
    """The answer for one method, in one sentence, from its metrics.

    Parameters
    ----------
    method : str
    metrics : MethodMetrics or dict
        Or its ``to_dict()`` (report.json's entry): uses
        ``correct_share_of_visible``, ``shares.category`` (escaped,
        offscreen), ``recovered["ssr+pccm"]`` and ``wrong_share``.

    Returns
    -------
    str
        ``"screen finds 99.7 % of visible reflections; 76.5 % of reflective
        pixels are off-screen or escaped, and SSR + PCCM recovers 70.9 % of
        the escaped error and 36.2 % of the off-screen error; 3.1 % of
        reflective pixels get a wrong hit."``, shares as
        :func:`~ssrtruth.figures.format_share` writes them; a clause whose
        value is missing is left out, and so is the recovered error of a
        category without pixels.
    """
    data = metrics.to_dict() if hasattr(metrics, "to_dict") else (metrics or {})
    parts = []
    found = data.get("correct_share_of_visible")
    if _present(found):
        parts.append(f"{method} finds {format_share(found)} of visible reflections")
    else:
        parts.append(f"{method} has no visible reflection to find")
    shares = _lookup(data, ("shares", "category")) or {}
    escaped, offscreen = shares.get(CATEGORY_NAMES[Category.ESCAPED]), shares.get(CATEGORY_NAMES[Category.OFFSCREEN])
    if _present(escaped) and _present(offscreen):
        clause = f"{format_share(escaped + offscreen)} of reflective pixels are off-screen or escaped"
        recovered = _lookup(data, ("recovered", _COMPARED_VARIANT)) or {}
        pieces = [f"{format_share(recovered[name])} of the {label} error"
                  for name, share, label in ((CATEGORY_NAMES[Category.ESCAPED], escaped, "escaped"),
                                             (CATEGORY_NAMES[Category.OFFSCREEN], offscreen, "off-screen"))
                  if share > 0 and _present(recovered.get(name))]
        if pieces:
            clause += f", and {variant_label(_COMPARED_VARIANT)} recovers " + " and ".join(pieces)
        parts.append(clause)
    wrong = data.get("wrong_share")
    if _present(wrong):
        parts.append(f"{format_share(wrong)} of reflective pixels get a wrong hit")
    return "; ".join(parts) + "."


def _present(value) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)


def write_html(path, report: Report | dict, images: dict, *, pictures: dict | None = None,
               viewer: dict | None = None) -> None:
    """Write one self-contained HTML page of a report (opens offline).

    Parameters
    ----------
    path : str or os.PathLike
        Written exactly there (UTF-8).
    report : Report or dict
        A :class:`~ssrtruth.metrics.Report` or its ``to_dict()`` (what
        ``report.json`` holds). Of a dict, any value may be None or missing
        and renders as an en dash; a method whose metrics are None says so.
    images : dict
        Caption -> path of a PNG (or JPEG/GIF) file; each is embedded as a
        base64 data URI, in the given order, under "More pictures".
    pictures : dict, optional
        Method -> :class:`ReportPictures`: the lead's class maps and panels,
        the viewer's layers and the error heatmaps (each embedded once).
    viewer : dict, optional
        :func:`ssrtruth.viewer.pack_viewer` of the view: the pixel readout's
        data (without it the viewer still flips between pictures).

    Notes
    -----
    The page is ``templates/report.html.j2``, autoescaped: every text from
    ``report`` and ``images`` is escaped; it has no external CSS, script,
    font or image: its one script is the package's ``templates/viewer.js``,
    inlined. It leads with the answer: one sentence per method
    (:func:`lead_sentence`), the viewer (the truth's composite first; flip
    with the buttons or the arrow keys, slide the truth over the shown
    layer, hover a pixel to read its class, hits, steps and errors), each
    method's class map with its legend and its panels at the render's
    resolution. Below: the report's ``warnings`` come first, in a box under
    the title; the header's table (cubemap, shading :data:`SHADING_NOTE`,
    display transform :data:`DISPLAY_NOTE`); the "Scene" section (with
    :data:`GLOSSY_TRUTH_NOTE` or :data:`MIRROR_TRUTH_NOTE`) when the report has ``defaults``,
    ``roughness`` or ``gbuffer_source``; each method's tables with oracle
    rows (:data:`ORACLE_NOTE`) and a noise-floor row
    (:data:`NOISE_FLOOR_NOTE`); the classes per method as stacked bars; the
    table comparing the SSR methods when at least two have metrics; the
    error heatmaps under one colour bar. Every share is of the reflective
    pixels.
    """
    import markupsafe

    from . import figures
    from .classes import class_color

    data = report.to_dict() if isinstance(report, Report) else report
    methods = data.get("methods") or {}
    extra = []
    for caption, image_path in images.items():
        with open(image_path, "rb") as handle:
            extra.append((str(caption), _data_uri(handle.read(), str(caption))))
    size = data.get("size")
    width, height = (int(size[0]), int(size[1])) if _is_size(size) else (0, 0)
    zoom = max(1, 640 // width) if width else 1
    shown, config = [], None
    if pictures and width and height:
        config = {"width": width, "height": height, "zoom": zoom, "methods": [],
                  "classes": {str(code): [figures.class_name(code), _hex(class_color(code))]
                              for code in (0, *CLASS_CODES)},
                  "variants": [[name, v.label] for name, v in VARIANTS.items()]}
        for number, (method, picture) in enumerate(pictures.items()):
            ids = {"panels": f"picture-{number}-panels", "classes": f"picture-{number}-classes"}
            layers = [{"key": "truth", "label": "truth", "image": ids["panels"], "x": 0}]
            layers += [{"key": name, "label": v.label, "image": ids["panels"],
                        "x": (k + 1) * (width + figures.PANEL_GAP)} for k, (name, v) in enumerate(VARIANTS.items())]
            layers.append({"key": "classes", "label": "classes", "image": ids["classes"], "x": 0})
            errors = []
            for k, (name, content) in enumerate(picture.errors.items()):
                ids[f"error-{name}"] = f"picture-{number}-error-{k}"
                layers.append({"key": f"error:{name}", "label": f"error of {variant_label(name)}",
                               "image": ids[f"error-{name}"], "x": 0})
                errors.append((variant_label(name), ids[f"error-{name}"], _data_uri(content, f"error {name}")))
            config["methods"].append({"name": method, "label": _method_label(method), "layers": layers})
            classes = methods.get(method) if isinstance(methods.get(method), dict) else {}
            shown.append({"method": method, "label": _method_label(method),
                          "panels": (ids["panels"], _data_uri(picture.panels, "panels")),
                          "classes": (ids["classes"], _data_uri(picture.classes, "classes")),
                          "legend": _legend(classes), "errors": errors})
    sentences = [(name, lead_sentence(name, metrics)) for name, metrics in methods.items()
                 if isinstance(metrics, dict)]
    page = _environment().get_template("report.html.j2").render(
        report=data, methods=methods, compared=_compared(methods), measures=_COMPARISON, bars=_class_bars(methods),
        images=extra, categories=list(CATEGORY_NAMES.values()), no_oracle=_NO_ORACLE, missing=MISSING,
        sentences=sentences, shown=shown, width=width, height=height, zoom=zoom,
        panel_labels=["truth", *(v.label for v in VARIANTS.values())], panel_gap=figures.PANEL_GAP,
        error_colors=figures.error_scale_colors(9), error_scale=data.get("error_scale"),
        viewer_config=markupsafe.Markup(_script_json(config)) if config else None,
        viewer_data=markupsafe.Markup(_script_json(viewer)) if (config and viewer) else None,
        viewer_script=markupsafe.Markup(_viewer_script()) if config else None,
        variant_rows=[(name, v.label) for name, v in VARIANTS.items()],
        notes={"glossy": GLOSSY_TRUTH_NOTE if _has_glossy_truth(data) else MIRROR_TRUTH_NOTE,
               "oracle": ORACLE_NOTE, "noise": NOISE_FLOOR_NOTE,
               "shading": SHADING_NOTE, "display": DISPLAY_NOTE, "glossy_section": GLOSSY_SECTION_NOTE},
        chosen_variant=_COMPARED_VARIANT)
    with open(path, "w", encoding="utf-8") as handle:
        handle.write(page)


def _has_glossy_truth(data) -> bool:
    """The report's render holds the glossy truth (its shading says how many lobe samples)."""
    shading = data.get("shading") if isinstance(data, dict) else None
    return isinstance(shading, dict) and shading.get("glossy_samples") is not None


def _is_size(size) -> bool:
    return (isinstance(size, (list, tuple)) and len(size) == 2
            and all(isinstance(v, Real) and not isinstance(v, bool) and v >= 1 for v in size))


def _hex(rgb) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def _script_json(value) -> str:
    """JSON for a ``<script type="application/json">`` block: ``<``, ``>`` and ``&`` escaped, so no text
    in it can close the block or open a comment."""
    import json

    text = json.dumps(value, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


@functools.lru_cache(maxsize=1)
def _viewer_script() -> str:
    """The viewer's script, ``templates/viewer.js`` of the package (read once per process)."""
    from importlib.resources import files

    text = files("ssrtruth").joinpath("templates", "viewer.js").read_text(encoding="utf-8")
    if "</script" in text.lower():
        raise ValueError("templates/viewer.js: must not contain '</script'")
    return text


def _legend(metrics: dict) -> list[tuple[str, str, int, float | None]]:
    """(colour, label, pixels, share of reflective) of the classes a method's confusion has, in legend order."""
    from .classes import class_color

    total = _lookup(metrics, ("counts", "reflective"))
    out = []
    codes = {names: code for code, names in CLASS_CODES.items()}
    for label, category, outcome, count in _classes_present(metrics.get("confusion")):
        out.append((_hex(class_color(codes[(category, outcome)])), label, count,
                    count / total if isinstance(total, Real) and total else None))
    return out


def _class_bars(methods: dict) -> list[tuple[str, list[tuple[str, str, float]]]]:
    """(method, [(colour, label, share of reflective)]) of the stacked bars of classes per method."""
    bars = []
    for name, metrics in methods.items():
        entries = _legend(metrics) if isinstance(metrics, dict) else []
        bars.append((name, [(colour, label, share) for colour, label, _, share in entries if share]))
    return bars


@functools.lru_cache(maxsize=1)
def _environment():
    import jinja2

    # Chainable: a report dict may lack any part, and a lookup into a missing
    # part is itself missing (an en dash) instead of an error. The compiled
    # template is kept in Jinja's cache in the temporary directory: compiling
    # it takes a third of a second, loading it a few milliseconds.
    environment = jinja2.Environment(loader=jinja2.PackageLoader("ssrtruth", "templates"), autoescape=True,
                                     undefined=jinja2.ChainableUndefined, trim_blocks=True, lstrip_blocks=True,
                                     keep_trailing_newline=True, bytecode_cache=_bytecode_cache())
    environment.filters.update(text=_text, number=_number, percent=_percent, seconds=_seconds, steps=_steps,
                               share_of=_share_of, measure=_measure, change=_change, method_label=_method_label,
                               variant_label=_estimate_label, parameters=_parameters, vector=_vector_text,
                               lobe_label=lambda category: f"lobe {category}")
    environment.globals.update(lookup=_lookup, variants=_variants, oracles=_oracles,
                               fallback_variants=_fallback_variants, confusion_table=_confusion_table,
                               classes_present=_classes_present)
    return environment


def _bytecode_cache():
    """Jinja's file cache of compiled templates (``$TMPDIR/_jinja2-cache-<uid>``), None where it cannot be made."""
    import jinja2

    try:
        return jinja2.FileSystemBytecodeCache()
    except (OSError, RuntimeError):
        return None


def _data_uri(data: bytes, what: str) -> str:
    """A data URI of image bytes; marked safe (base64 and a known MIME type: nothing to escape), so the
    template does not scan megabytes of it."""
    import markupsafe

    for signature, mime in _MIME_SIGNATURES:
        if data.startswith(signature):
            return markupsafe.Markup(f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}")
    raise ValueError(f"image {what!r}: not a PNG, JPEG or GIF file")


# Filters. They return plain text; the template's autoescape escapes it.

def _missing(value) -> bool:
    """None, NaN or infinity, or what the template looked up in a report that lacks it."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return True
    import jinja2  # already imported: only a template being rendered calls the filters

    return isinstance(value, jinja2.Undefined)


def _text(value) -> str:
    """Any value as text; floats with 6 significant digits; missing -> an en dash."""
    if _missing(value):
        return MISSING
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _number(value, fmt: str, suffix: str = "") -> str:
    """A number in ``fmt`` (format-spec mini-language) with ``suffix``; other values as text."""
    if _missing(value) or not isinstance(value, Real):
        return _text(value)
    return format(value, fmt) + suffix


def _percent(value) -> str:
    """A share in [0, 1] as :func:`ssrtruth.figures.format_share` writes it."""
    if _missing(value) or not isinstance(value, Real):
        return _text(value)
    return format_share(float(value))


def _seconds(value) -> str:
    """Seconds, as milliseconds under one second."""
    if _missing(value) or not isinstance(value, Real):
        return _text(value)
    value = float(value)
    return f"{value * 1e3:.3g} ms" if abs(value) < 1 else f"{value:.3g} s"


def _steps(value) -> str:
    """Steps: an integer as an integer (a p99 of whole steps), a mean with one decimal."""
    if _missing(value) or not isinstance(value, Real):
        return _text(value)
    return str(int(value)) if float(value).is_integer() else f"{float(value):.1f}"


def _share_of(count, total):
    """``count / total``, or None where either is not a number or ``total`` is 0."""
    if _missing(count) or _missing(total) or not isinstance(count, Real) or not isinstance(total, Real):
        return None
    return count / total if total else None


def _measure(value, kind: str) -> str:
    """A value of the methods' comparison, by its kind."""
    if kind == "share":
        return _percent(value)
    if kind == "seconds":
        return _seconds(value)
    if kind == "steps":
        return _steps(value)
    return _number(value, _MEASURE_FORMATS[kind], _MEASURE_UNITS.get(kind, ""))


def _change(first, second, kind: str) -> str:
    """``second - first`` of the comparison with its sign: percentage points for shares."""
    if _missing(first) or _missing(second) or not isinstance(first, Real) or not isinstance(second, Real):
        return MISSING
    difference = second - first
    if kind == "share":
        return f"{100.0 * difference:+.1f} pp"
    if kind == "seconds":
        return f"{difference * 1e3:+.3g} ms" if abs(difference) < 1 else f"{difference:+.3g} s"
    if kind == "steps" and float(difference).is_integer():
        return f"{int(difference):+d}"  # integers as integers
    return format(difference, _CHANGE_FORMATS[kind]) + _MEASURE_UNITS.get(kind, "")


def _vector_text(values) -> str:
    """``(x, y, z)`` of a list of numbers; anything else as text."""
    if isinstance(values, (list, tuple)) and values and all(isinstance(v, Real) for v in values):
        return _vector(values)
    return _text(values)


def _estimate_label(name: str) -> str:
    """Row label of a variant or an oracle."""
    return ORACLE_LABELS.get(name) or variant_label(name)


def _method_label(name: str) -> str:
    method = METHODS.get(name)
    return method.label if method else str(name)


def _parameters(metrics: dict) -> list[str]:
    """``name = value`` of a method's SSR parameters, fallback, blend, blur and (flattened) tolerance."""
    parts = []
    params = metrics.get("params")
    if isinstance(params, dict):
        parts.append(", ".join(f"{k} = {_text(v)}" for k, v in params.items()))
    for key in ("fallback", "blend", "blur"):
        if key in metrics:
            parts.append(f"{key} = {_text(metrics[key])}")
    tolerance = metrics.get("tolerance")
    if isinstance(tolerance, dict):
        flat = []
        for k, v in tolerance.items():
            if isinstance(v, dict):
                flat += [f"{k}.{k2} = {_text(v2)}" for k2, v2 in v.items()]
            else:
                flat.append(f"{k} = {_text(v)}")
        parts.append("tolerance: " + ", ".join(flat))
    return parts


# Globals: what the template asks of a report's parts.

def _lookup(mapping, path):
    """``mapping[k0][k1]...`` for the keys of ``path``, or None where anything on the way is missing."""
    for key in path:
        if not isinstance(mapping, dict):
            return None
        mapping = mapping.get(key)
    return mapping


def _variants(metrics: dict) -> list[str]:
    """The variants a method's metrics have, in vocabulary order (unknown ones after, sorted); no oracle."""
    present = (set(metrics.get("reflection_error") or {}) | set(metrics.get("composite") or {})) - set(ORACLE_LABELS)
    return [v for v in VARIANTS if v in present] + sorted(present - set(VARIANTS))


def _oracles(metrics: dict) -> list[str]:
    """The oracles a method's ``reflection_error`` has, in :data:`ORACLE_LABELS` order."""
    present = metrics.get("reflection_error") or {}
    return [name for name in ORACLE_LABELS if name in present]


def _fallback_variants(recovered) -> list[str]:
    """The fallback variants of a ``recovered`` dict, in vocabulary order (unknown ones after, sorted)."""
    recovered = recovered if isinstance(recovered, dict) else {}
    return [v for v in FALLBACK_VARIANTS if v in recovered] + sorted(set(recovered) - set(FALLBACK_VARIANTS))


def _confusion_table(confusion) -> dict:
    """The confusion table's cells: ``columns`` (header labels), ``rows`` ((category, counts, total); counts
    and total None for a missing row) and ``totals`` (per column).

    Columns: correct, wrong, each reason of ``none``, ``none`` without a
    recorded reason only where some pixel has it, and :data:`NONE_TOTAL`
    (every ``none`` together).
    """
    confusion = confusion if isinstance(confusion, dict) else {}
    misses = [OUTCOME_NAMES[o] for o in MISSES]
    unrecorded = OUTCOME_NAMES[Outcome.NONE]
    shown = [o for o in OUTCOME_ORDER
             if o != Outcome.NONE or any(_count((confusion.get(c) or {}).get(unrecorded)) for c in confusion)]
    columns = [(outcome_label(o), [OUTCOME_NAMES[o]]) for o in shown] + [(NONE_TOTAL, misses)]
    rows = []
    for category in CATEGORY_NAMES.values():
        row = confusion.get(category)
        if isinstance(row, dict) and row:
            rows.append((category, [sum(_count(row.get(k)) for k in keys) for _, keys in columns],
                         sum(_count(row.get(o)) for o in OUTCOME_NAMES.values())))
        else:
            rows.append((category, [None] * len(columns), None))
    totals = [sum(counts[i] or 0 for _, counts, _ in rows) for i in range(len(columns))]
    return {"columns": [label for label, _ in columns], "rows": rows, "totals": totals}


def _count(value) -> int:
    return int(value) if isinstance(value, Real) and not _missing(value) else 0


def _classes_present(confusion) -> list[tuple[str, str, str, int]]:
    """(label, category, outcome, pixels) of the classes with pixels, by category, outcomes in display order."""
    confusion = confusion if isinstance(confusion, dict) else {}
    out = []
    for category in CATEGORY_NAMES.values():
        row = confusion.get(category) if isinstance(confusion.get(category), dict) else {}
        for outcome in OUTCOME_ORDER:
            count = _count(row.get(OUTCOME_NAMES[outcome]))
            if count:
                out.append((f"{category} / {outcome_label(outcome)}", category, OUTCOME_NAMES[outcome], count))
    return out


def _compared(methods: dict) -> list[tuple[str, dict]]:
    """(label, metrics) of the methods with metrics, in vocabulary order (unknown ones after):
    the columns of the methods' comparison."""
    measured = {name: metrics for name, metrics in methods.items() if isinstance(metrics, dict)}
    order = [name for name in METHODS if name in measured] + [name for name in measured if name not in METHODS]
    return [(_method_label(name), measured[name]) for name in order]
