"""The whole job, as the CLI runs it: render, trace, compare, report.

IO lives here and in :mod:`ssrtruth.outputs`; the math lives in the modules
these functions call.
"""

from __future__ import annotations

import datetime
import json
import os
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .atomic import OutputSet, prepare_output_dir
from .exceptions import InputError

__all__ = ["compare_directory", "run", "report_files", "DEFAULT_OUTPUT"]

DEFAULT_OUTPUT = "ssrtruth-out"
Progress = Callable[[str], None]


def _variant_file(variant: str) -> str:
    return variant.replace("+", "-")


def report_files(methods: Sequence[str]) -> dict:
    """What ``ssrtruth compare`` writes, file -> what it holds."""
    from .fallback import VARIANTS

    files = {"report.json": "every metric, machine-readable, with scene, view, camera, methods, parameters "
                            "and versions",
             "report.html": "one self-contained page: tables, class bar chart and every picture"}
    for method in methods:
        files[f"classes-{method}.png"] = f"class map (truth category x SSR outcome) of {method}, with legend"
        files[f"panels-{method}.png"] = "truth | SSR | SSR+CM | SSR+PCCM | error"
        files[f"errors-{method}.exr"] = "layers class.I, category.I, outcome.I and error-<variant>.Y"
        for variant in VARIANTS:
            files[f"error-{method}-{_variant_file(variant)}.png"] = (
                f"reflection error of {variant}, colour bar, one scale for the whole report")
    return files


def _load_inputs(directory: Path, methods: Sequence[str] | None):
    from . import exr

    if not directory.is_dir():
        raise InputError(f"DIR {directory}: not a directory (expected the output of `ssrtruth render`)")
    gbuffer, meta = exr.load_gbuffer(directory / "gbuffer.exr")
    truth, truth_meta = exr.load_truth(directory / "truth.exr")
    cubemap, cube_meta = exr.load_cubemap(directory / "cubemap.exr")
    if methods is None:
        from .ssr_params import METHODS as known

        methods = [m for m in known if (directory / f"ssr-{m}.exr").is_file()]
        if not methods:
            raise InputError(f"DIR {directory}: no ssr-<method>.exr (run `ssrtruth trace {directory}` first)")
    from .ssr_params import METHODS

    for method in methods:
        if method not in METHODS:
            raise InputError(f"--method {method!r}: unknown SSR method (choose {', '.join(METHODS)})")
    traces = {}
    for method in methods:
        path = directory / f"ssr-{method}.exr"
        if not path.is_file():
            raise InputError(f"{path}: file not found (run `ssrtruth trace {directory} --method {method}`)")
        trace, trace_meta, _ = exr.load_trace(path)
        if trace.method != method:
            raise InputError(f"{path}: holds a trace of method {trace.method!r}, not {method!r}")
        traces[method] = (trace, trace_meta)
    for name, other in (("truth.exr", truth_meta), ("cubemap.exr", cube_meta),
                        *((f"ssr-{m}.exr", t[1]) for m, t in traces.items())):
        for key in ("scene", "view"):
            if other.get(key) != meta.get(key):
                raise InputError(f"{directory / name}: {key} {other.get(key)!r} differs from gbuffer.exr's "
                                 f"{meta.get(key)!r}")
        if "camera" in other and other["camera"] != meta.get("camera"):
            raise InputError(f"{directory / name}: camera (size, fov, near/far or pose) differs from gbuffer.exr's")
    if truth.hit.shape != gbuffer.reflective.shape:
        raise InputError(f"{directory / 'truth.exr'}: size differs from gbuffer.exr's")
    return gbuffer, meta, truth, cubemap, traces


def compare_directory(directory: str | os.PathLike, methods: Sequence[str] | None = None, *,
                      tolerance=None, progress: Progress | None = None, perceptual: bool = True) -> tuple[Path, dict]:
    """Compare every traced method of a render directory with the truth; write the report.

    Returns
    -------
    (path of report.html, the report dict)
    """
    from . import report as pictures
    from .errors import CLASS_CODES, ErrorTolerance, compare
    from .exr import write_exr
    from .fallback import VARIANTS
    from .outputs import existing_outputs, versions

    say = progress or (lambda message: None)
    directory = Path(directory)
    tolerance = tolerance or ErrorTolerance()
    gbuffer, meta, truth, cubemap, traces = _load_inputs(directory, methods)
    methods = list(traces)
    exposure = float(meta.get("preview_exposure") or 1.0)
    camera = gbuffer.camera
    results, shared = {}, {}
    for method, (trace, trace_meta) in traces.items():
        say(f"comparing {method} with the truth")
        metrics, classes, layers = compare(gbuffer, truth, trace, cubemap, tolerance=tolerance,
                                           blend_mode=trace_meta.get("blend", "fade"),
                                           blur=float(trace_meta.get("blur", 0.0)), exposure=exposure,
                                           shared=shared, perceptual=perceptual)
        results[method] = (metrics, classes, layers)
    report = {
        "scene": meta.get("scene"), "view": meta.get("view"), "scene_file": meta.get("scene_file"),
        "size": [camera.width, camera.height],
        "camera": {"fov_y": camera.fov_y, "near": camera.near, "far": camera.far,
                   "view_matrix": camera.view_matrix.tolist(), "projection_matrix": camera.projection_matrix.tolist()},
        "mirror": meta.get("mirror", []),
        "versions": versions(),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "methods": {m: r[0] for m, r in results.items()},
    }
    report.update(pictures.scene_summary(gbuffer, meta))
    if "gbuffer_source" in meta:
        report["gbuffer_source"] = meta["gbuffer_source"]
    reflective = gbuffer.reflective
    vmax = pictures.shared_error_scale({f"{m}/{v}": r[2]["error"][v] for m, r in results.items() for v in VARIANTS},
                                       reflective)
    report["error_scale"] = vmax
    existing = existing_outputs(directory, report_files(methods))
    say(f"writing the report into {directory}" + (f" (replacing {len(existing)} earlier files)" if existing else ""))
    with OutputSet(prepare_output_dir(directory, name="DIR")) as out:
        images = {}
        for method, (_, classes, layers) in results.items():
            path = out.path(f"classes-{method}.png")
            pictures.save_class_map(path, classes, title=f"{report['scene']} / {report['view']}: {method}")
            images[f"classes ({method})"] = path
            path = out.path(f"panels-{method}.png")
            pictures.save_panels(path, truth=truth.composite,
                                 variants={"SSR": layers["composite"]["ssr"], "SSR+CM": layers["composite"]["ssr+cm"],
                                           "SSR+PCCM": layers["composite"]["ssr+pccm"]},
                                 error=layers["error"]["ssr"], reflective=reflective, exposure=exposure, vmax=vmax)
            images[f"panels ({method})"] = path
            for variant in VARIANTS:
                path = out.path(f"error-{method}-{_variant_file(variant)}.png")
                pictures.save_error_heatmap(path, layers["error"][variant], reflective, vmax=vmax,
                                            title=f"{method}: {variant}")
                images[f"error of {variant} ({method})"] = path
            channels = {"class.I": classes.code.astype(np.uint32), "category.I": classes.category.astype(np.uint32),
                        "outcome.I": classes.outcome.astype(np.uint32)}
            channels.update({f"error-{_variant_file(v)}.Y": layers["error"][v] for v in VARIANTS})
            write_exr(out.path(f"errors-{method}.exr"), channels,
                      {"kind": "errors", "scene": str(report["scene"]), "view": str(report["view"]),
                       "method": method, "camera": camera.to_json(),
                       "class_codes": json.dumps({str(k): list(v) for k, v in CLASS_CODES.items()})})
        report["files"] = sorted(report_files(methods))
        with open(out.path("report.json"), "w") as f:
            json.dump(report, f, indent=1, allow_nan=False, default=_json_default)
        html_path = out.path("report.html")
        pictures.write_html(html_path, report, images)
    return directory / "report.html", report


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _raster_gbuffer(loaded, view, size, exact, cubemap, *, mirror, depth_bits, say):
    """The rasterizer's G-buffer of the view, restricted to pixels Mitsuba also calls reflective."""
    from .raster.pipeline import pipeline

    say(f"rasterizing the G-buffer ({depth_bits}-bit depth)")
    result = pipeline(loaded, view, size, methods=["screen"], depth_bits=depth_bits, frames=1, cubemap=cubemap,
                      mirror=mirror)
    for line in result.warnings:
        say(line)
    raster = result.gbuffer
    dropped = int(np.count_nonzero(raster.reflective & ~exact.reflective))
    raster.reflective = raster.reflective & exact.reflective
    source = {"kind": "raster", "renderer": result.renderer, "depth_bits": depth_bits,
              "reflective_pixels_dropped": dropped,
              "note": "rasterized with shadow maps; SSR traces it, the truth is Mitsuba's exact mirror ray"}
    say(f"raster G-buffer: {result.renderer}; {dropped} reflective pixels not reflective in the truth dropped")
    return raster, source


def run(scene: str | None = None, *, view: str | None = None, size=None, methods: Sequence[str] = ("screen", "view"),
        mirror: Sequence[str] | None = None, output: str | os.PathLike = DEFAULT_OUTPUT,
        progress: Progress | None = None, params=None, perceptual: bool = True, camera=None,
        mirror_floor: bool = False, gbuffer_source: str = "mitsuba", depth_bits: int = 24) -> tuple[Path, dict]:
    """Render, trace every method, compare and write the report (``ssrtruth run``).

    ``gbuffer_source="raster"`` traces the moderngl rasterizer's G-buffer
    (quantized to ``depth_bits``, positions reconstructed from depth) instead
    of Mitsuba's exact one; the truth stays Mitsuba's. The comparison covers
    the pixels both call reflective (silhouette pixels may differ).
    """
    from .fallback import fallback_layers, resolve_variants
    from .gt import camera_for, default_scene_name, load_scene, render
    from .outputs import ground_truth_metadata, write_ground_truth, write_trace
    from .ssr import trace
    from .ssr_params import METHODS, SSRParams

    say = progress or (lambda message: None)
    for method in methods:
        if method not in METHODS:
            raise InputError(f"--method {method!r}: unknown SSR method (choose {', '.join(METHODS)})")
    if not methods:
        raise InputError("--method: give at least one method")
    prepare_output_dir(output, create=False)
    scene_name = scene or default_scene_name()
    say(f"loading scene {scene_name}")
    loaded = load_scene(scene_name, camera=camera, mirror_floor=mirror_floor)
    for line in loaded.defaults:
        say(f"default {line}")
    view = view or loaded.default_view
    loaded.sensor(view)
    camera = camera_for(loaded, view, size)
    say(f"rendering the ground truth of view {view!r} ({camera.width}x{camera.height})")
    if gbuffer_source not in ("mitsuba", "raster"):
        raise InputError(f"--gbuffer {gbuffer_source!r}: must be mitsuba or raster")
    gbuffer, truth, cubemap = render(loaded, view=view, size=size, mirror=mirror)
    metadata = ground_truth_metadata(loaded, view, mirror=mirror, truth=truth)
    if gbuffer_source == "raster":
        gbuffer, source = _raster_gbuffer(loaded, view, size, gbuffer, cubemap, mirror=mirror,
                                          depth_bits=depth_bits, say=say)
        metadata["gbuffer_source"] = source
    write_ground_truth(output, gbuffer, truth, cubemap, metadata=metadata)
    fallbacks = fallback_layers(gbuffer, cubemap)
    for method in methods:
        say(f"tracing with {method}")
        result = trace(gbuffer, method=method, params=params or SSRParams())
        resolved = resolve_variants(gbuffer, result, cubemap, fallbacks=fallbacks)
        write_trace(output, gbuffer, result, resolved, fallback="pccm",
                    metadata=dict(metadata, blend="fade", blur=0.0))
    return compare_directory(output, list(methods), progress=progress, perceptual=perceptual)
