"""Writing a render's outputs: named-layer EXRs and preview PNGs, all or nothing."""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import images
from .atomic import OutputSet, prepare_output_dir
from .buffers import Cubemap, GBuffer, Truth
from .exceptions import InputError
from .exr import save_cubemap, save_gbuffer, save_truth
from .vocabulary import VARIANTS, variant_with_fallback

__all__ = ["write_ground_truth", "write_billboards", "BILLBOARD_FILES",
           "write_trace", "write_raster", "write_report", "ground_truth_metadata",
           "render_metadata", "existing_outputs", "stale_outputs", "publication", "versions", "GROUND_TRUTH_FILES",
           "trace_files", "raster_files", "report_files"]

#: What ``ssrtruth render`` writes, file -> what it holds.
GROUND_TRUTH_FILES = {
    "gbuffer.exr": "G-buffer layers color, color_stderr (its Monte Carlo standard error), position, normal, "
                   "depth, linear_depth, albedo, reflective, roughness, r0, shape, valid; camera, scene and "
                   "shading (samples, environment_lighting) metadata",
    "truth.exr": "mirror-ray truth layers truth (reflected radiance), truth_stderr (its Monte Carlo standard "
                 "error), hit, hit_position, hit_normal, hit_geometric_normal, hit_distance, hit_shape, fresnel, "
                 "composite; with rough reflective surfaces in view also the glossy truth: glossy (the lobe's "
                 "mean incoming radiance, the reference reflection), glossy_stderr, lobe.escaped ... lobe.visible "
                 "(share of lobe samples per category)",
    "cubemap.exr": "six cubemap faces px nx py ny pz nz (OpenGL order), probe and proxy box; the view's camera",
    "color.png": "G-buffer colour (base shading), tone-mapped",
    "normal.png": "view-space normals as n * 0.5 + 0.5",
    "depth.png": "linear depth, near white",
    "reflective.png": "reflective-pixel mask",
    "truth.png": "exact reflection on reflective pixels (the glossy truth on rough ones)",
    "composite.png": "ground-truth composite (1 - F) base + F reflection",
    "cubemap.png": "cubemap unfolded as a cross",
}


#: What ``render`` and ``run`` write beside the ground truth when billboards are captured (``--billboards``).
BILLBOARD_FILES = {
    "billboards.exr": "billboard reflections' impostors: per captured shape one N x N texture (stacked top to "
                      "bottom) with layers color (linear radiance), alpha.A (coverage) and offset.Z (signed distance "
                      "from the quad's plane, metres, positive towards the probe); header: each quad's shape, "
                      "centre, u, v, normal, half_size, depth and the probe they face",
    "billboards.png": "the billboards' textures side by side, tone-mapped; uncovered texels dark grey",
}


def versions() -> dict:
    """Versions of ssrtruth and of the stack, for metadata and reports."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for package in ("ssrtruth", "mitsuba", "drjit", "numpy", "OpenEXR"):
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            out[package] = "unknown"
    from . import backend

    out["variant"] = backend.variant() or "none"
    return out


def ground_truth_metadata(scene, view: str, *, mirror=None, truth: Truth | None = None, shading: dict | None = None,
                          **extra) -> dict:
    """The metadata every output of a render carries: scene, view, mirrors (the
    user's and the loader's), the loader's defaults, the preview exposure and
    the shading.

    Parameters
    ----------
    shading : dict, optional
        ``{"samples": int, "environment_lighting": bool}``: Monte Carlo samples
        per shaded point (area lights, lighting environments) and whether the
        environment lit surfaces (or only escaped rays saw it), and with the
        glossy truth ``"glossy_samples"`` (lobe samples per rough pixel). Stored
        under ``"shading"``; omitted when None (e.g. the rasterizer's outputs).
    """
    meta = {"scene": scene.name, "scene_file": str(scene.source), "view": view,
            "mirror": list(mirror or []) + list(getattr(scene, "mirror", ())),
            "defaults": list(getattr(scene, "defaults", ()))}
    if shading is not None:
        meta["shading"] = {"samples": int(shading["samples"]),
                           "environment_lighting": bool(shading["environment_lighting"])}
        if shading.get("glossy_samples") is not None:  # the glossy truth's lobe samples per rough pixel
            meta["shading"]["glossy_samples"] = int(shading["glossy_samples"])
        if shading.get("mode", "direct") != "direct":  # path shading: its mode and depth (direct: as before)
            meta["shading"]["mode"] = str(shading["mode"])
            meta["shading"]["path_depth"] = int(shading["path_depth"])
    if truth is not None:
        meta["preview_exposure"] = images.auto_exposure(truth.composite)  # write_ground_truth refines it
    meta.update(extra)
    return meta


def existing_outputs(directory, names) -> list[str]:
    """Which of ``names`` already exist in ``directory`` (outputs replace them; callers say so)."""
    return [name for name in names if (Path(directory) / name).exists()]


def render_metadata(gbuffer: GBuffer, truth: Truth, metadata: dict | None = None) -> dict:
    """The header every file of a render carries: ``metadata`` with the versions and the
    previews' one exposure (from the ground-truth composite on the G-buffer's valid pixels,
    emitters left out: :func:`images.auto_exposure`; it replaces any ``preview_exposure``)."""
    meta = dict(metadata or {})
    meta.setdefault("versions", versions())
    meta["preview_exposure"] = images.auto_exposure(truth.composite, valid=gbuffer.valid)
    return meta


def stale_outputs(command: str) -> list[str]:
    """The outputs an earlier command wrote that a new ``command`` makes stale (removed when it publishes).

    A render (``render``, ``run``) invalidates every trace and report of the
    earlier render; a trace of one method, every report (it scored the old
    trace); a compare, the report files of methods it does not score; a
    raster, the earlier raster files. Only names ssrtruth writes are listed,
    so a user's own files are never touched.
    """
    from .vocabulary import METHODS

    every_trace = [name for method in METHODS for name in trace_files(method)]
    every_report = list(report_files(METHODS))
    if command in ("render", "run"):
        from .export import EXPORT_NAMES

        # A render without billboards makes an earlier render's billboards.exr stale too.
        return every_trace + every_report + list(EXPORT_NAMES) + list(BILLBOARD_FILES)
    if command in ("trace", "compare"):
        return every_report
    if command == "raster":
        return list(raster_files(METHODS))
    raise ValueError(f"unknown command {command!r}")


def _outputs_of_other_names(directory: Path, command: str) -> list[str]:
    """Files an earlier command wrote for methods that are not built-in, as the directory's manifest lists
    them: the reports of imported results (``compare --ssr``) for every command but ``raster``, a user
    shader's raster files (``raster --shader``) for ``raster``; stale like the built-in methods' files."""
    import re

    from .atomic import read_manifest
    from .vocabulary import METHODS

    try:
        manifest = read_manifest(directory)
    except InputError:
        return []  # prepare_output_dir has refused a foreign manifest already
    pattern, files = ((r"raster-ssr-(\w+)\.exr", raster_files) if command == "raster"
                      else (r"errors-(\w+)\.exr", report_files))
    names = [m.group(1) for name in (manifest or {}).get("files", {})
             if (m := re.fullmatch(pattern, name)) and m.group(1) not in METHODS]
    return list(files(names)) if names else []


def publication(directory: str | os.PathLike, command: str) -> "OutputSet":
    """The :class:`~ssrtruth.atomic.OutputSet` of one command's outputs in ``directory`` (created),
    removing on success what :func:`stale_outputs` lists (and the files of imported results and user
    shaders that earlier commands wrote: :func:`_outputs_of_other_names`)."""
    folder = prepare_output_dir(directory)
    stale = stale_outputs(command)
    stale += [name for name in _outputs_of_other_names(folder, command) if name not in stale]
    return OutputSet(folder, command=command, stale=stale)


@contextmanager
def _into(out, directory, command: str):
    """Write into the caller's publication ``out``, or publish on our own."""
    if out is not None:
        yield out
        return
    with publication(directory, command) as own:
        yield own


def write_ground_truth(directory: str | os.PathLike, gbuffer: GBuffer, truth: Truth, cubemap: Cubemap, *,
                       metadata: dict | None = None, out: OutputSet | None = None, ready: bool = False) -> list[Path]:
    """Write ``gbuffer.exr``, ``truth.exr``, ``cubemap.exr`` and previews into ``directory``.

    Files appear only once all of them were written (see :class:`OutputSet`),
    together with the rest of ``out`` when given (one publish per command);
    on their own they make the directory's earlier traces and reports stale
    (:func:`stale_outputs`). Preview PNGs share one exposure; the headers are
    :func:`render_metadata` of ``metadata`` (``metadata`` itself with ``ready``:
    the caller made them with :func:`render_metadata` already). Every EXR header carries the
    camera and the shape names; nothing in them changes from one run to the
    next.

    Returns
    -------
    list of Path
        The files written (or to be written with ``out``), in order.
    """
    meta = metadata if ready else render_metadata(gbuffer, truth, metadata)
    exposure = meta["preview_exposure"]
    with _into(out, directory, "render") as into:
        first = len(into.planned)
        save_gbuffer(into.path("gbuffer.exr"), gbuffer, metadata=meta)
        save_truth(into.path("truth.exr"), truth, gbuffer.camera, metadata=meta, shape_names=gbuffer.shape_names)
        save_cubemap(into.path("cubemap.exr"), cubemap, metadata=meta, camera=gbuffer.camera,
                     shape_names=gbuffer.shape_names)
        previews = {  # made one at a time: a full-size float image each (the render's memory peak)
            "color.png": lambda: images.tonemap(gbuffer.color, exposure=exposure),
            "normal.png": lambda: images.normal_image(gbuffer.normal, gbuffer.valid),
            "depth.png": lambda: images.depth_image(gbuffer.linear_depth, gbuffer.valid),
            "reflective.png": lambda: images.mask_image(gbuffer.reflective),
            "truth.png": lambda: images.tonemap(truth.reference, exposure=exposure),
            "composite.png": lambda: images.tonemap(truth.composite, exposure=exposure),
            "cubemap.png": lambda: images.tonemap(images.cube_cross(cubemap), exposure=exposure),
        }
        for name, picture in previews.items():
            images.save_png(into.path(name), np.asarray(picture()))
        planned = into.planned[first:]
    return planned


def write_billboards(directory: str | os.PathLike, billboards, *, metadata: dict | None = None, camera=None,
                     shape_names=None, out: OutputSet | None = None) -> list[Path]:
    """Write ``billboards.exr`` and ``billboards.png`` (:data:`BILLBOARD_FILES`) into ``directory``, all or
    nothing (with the rest of ``out`` when given: the render's publication). ``metadata``: the render's
    (:func:`render_metadata`); ``camera`` and ``shape_names``: the view's and the G-buffer's, for the header."""
    from .exr import save_billboards

    meta = dict(metadata or {})
    exposure = float(meta.get("preview_exposure") or images.auto_exposure(billboards.color))
    with _into(out, directory, "render") as into:
        first = len(into.planned)
        save_billboards(into.path("billboards.exr"), billboards, metadata=meta, camera=camera, shape_names=shape_names)
        shown = images.tonemap(billboards.color, exposure=exposure)
        shown = np.where(billboards.alpha[..., None] > 0, shown, 0.2)
        images.save_png(into.path("billboards.png"), np.concatenate(list(shown), axis=1))
        planned = into.planned[first:]
    return planned


def _variant_layer_name(variant: str) -> str:
    return "composite-" + VARIANTS[variant].file_suffix


def trace_files(method: str) -> dict:
    """What ``ssrtruth trace`` writes for a method, file -> what it holds."""
    return {
        f"ssr-{method}.exr": "layers ssr (colour SSR fetched), hit, hit_pixel (x, y), hit_position, steps, "
                             "refine_steps, confidence, reflection (SSR with the chosen fallback and blend) and "
                             "one composite-<variant> per variant ("
                             + ", ".join(v.file_suffix for v in VARIANTS.values()) + ")",
        f"ssr-{method}-reflection.png": "the reflection layer, tone-mapped like the render previews",
        f"ssr-{method}-composite.png": "the composite with the chosen fallback",
        f"ssr-{method}-steps.png": "march + refinement steps per pixel, black 0 to white at the most",
        f"ssr-{method}-timing.json": "wall-clock seconds of the trace (for the report; the one file that "
                                     "differs between reruns)",
    }


def write_trace(directory: str | os.PathLike, gbuffer: GBuffer, trace, resolved, *, fallback: str,
                metadata: dict | None = None, out: OutputSet | None = None) -> list[Path]:
    """Write ``ssr-<method>.exr``, its previews and ``ssr-<method>-timing.json`` into ``directory``,
    all or nothing (with the rest of ``out`` when given; on their own they make the directory's
    reports stale). The trace's wall time goes to the JSON file, not the EXR header, so that a
    rerun gives the same EXR byte for byte."""
    import json

    from .exr import save_trace, trace_timing_path

    variant = variant_with_fallback(fallback).name
    meta = dict(metadata or {})
    meta.setdefault("versions", versions())
    meta["fallback"] = fallback
    exposure = float(meta.get("preview_exposure")
                     or images.auto_exposure(resolved.composite["ssr+cm"], valid=gbuffer.valid))
    extra = {"reflection": resolved.reflection[variant]}
    extra.update({_variant_layer_name(k): v for k, v in resolved.composite.items()})
    steps = trace.steps.astype(np.float64)
    method = trace.method
    with _into(out, directory, "trace") as into:
        first = len(into.planned)
        save_trace(into.path(f"ssr-{method}.exr"), trace, gbuffer.camera, extra_layers=extra, metadata=meta,
                   shape_names=gbuffer.shape_names)
        into.path(trace_timing_path(f"ssr-{method}.exr").name).write_text(
            json.dumps({"method": method, "seconds": float(trace.seconds)}) + "\n")
        images.save_png(into.path(f"ssr-{method}-reflection.png"),
                        images.tonemap(resolved.reflection[variant], exposure=exposure))
        images.save_png(into.path(f"ssr-{method}-composite.png"),
                        images.tonemap(resolved.composite[variant], exposure=exposure))
        images.save_png(into.path(f"ssr-{method}-steps.png"), steps / max(steps.max(), 1.0))
        planned = into.planned[first:]
    return planned


def raster_files(methods) -> dict:
    """What ``ssrtruth raster`` writes, file -> what it holds."""
    files = {
        "raster-gbuffer.exr": "the rasterized G-buffer, same layers as gbuffer.exr (depth at the chosen precision); "
                              "renderer and depth bits in the metadata",
        "raster-color.png": "rasterized G-buffer colour, tone-mapped",
        "raster-normal.png": "rasterized view-space normals as n * 0.5 + 0.5",
        "raster-depth.png": "rasterized linear depth, near white",
        "raster-timings.json": "milliseconds of every pass and frame, median and p90, frames per second, "
                               "renderer string and clock",
    }
    for method in methods:
        files[f"raster-ssr-{method}.exr"] = ("GLSL SSR layers as in ssr-<method>.exr (ssr, hit, hit_pixel, ...), "
                                             "plus reflection and composite of the chosen variant (a user "
                                             "shader's: its file and SHA-256 in the metadata)")
        files[f"raster-composite-{method}.png"] = "the composite of the chosen variant, tone-mapped"
    return files


def write_raster(directory: str | os.PathLike, result, *, metadata: dict | None = None) -> list[Path]:
    """Write what :func:`ssrtruth.raster.pipeline` produced into ``directory``, all or nothing."""
    import json

    from .exr import save_gbuffer, save_trace

    gbuffer = result.gbuffer
    meta = dict(metadata or {})
    meta.setdefault("versions", versions())
    meta.update(renderer=result.renderer, clock=result.clock, depth_bits=result.depth_bits, variant=result.variant)
    exposure = float(meta.get("preview_exposure")
                     or images.auto_exposure(next(iter(result.composites.values())), valid=gbuffer.valid))
    timings = {"renderer": result.renderer, "clock": result.clock, "frames": result.frames,
               "size": list(gbuffer.camera.size), "depth_bits": result.depth_bits, **result.summary(),
               "samples_ms": result.timings}
    shaders = getattr(result, "shaders", {})  # users' shaders (raster --shader): file, SHA-256, outputs
    if shaders:
        timings["shaders"] = shaders
    with publication(directory, "raster") as out:
        save_gbuffer(out.path("raster-gbuffer.exr"), gbuffer, metadata=meta)
        images.save_png(out.path("raster-color.png"), images.tonemap(gbuffer.color, exposure=exposure))
        images.save_png(out.path("raster-normal.png"), images.normal_image(gbuffer.normal, gbuffer.valid))
        images.save_png(out.path("raster-depth.png"), images.depth_image(gbuffer.linear_depth, gbuffer.valid))
        for method, trace in result.traces.items():
            extra = {"reflection": result.reflections[method],
                     _variant_layer_name(result.variant): result.composites[method]}
            save_trace(out.path(f"raster-ssr-{method}.exr"), trace, gbuffer.camera, extra_layers=extra,
                       metadata={**meta, "shader": shaders[method]} if method in shaders else meta,
                       shape_names=gbuffer.shape_names)
            images.save_png(out.path(f"raster-composite-{method}.png"),
                            images.tonemap(result.composites[method], exposure=exposure))
        out.path("raster-timings.json").write_text(json.dumps(timings, indent=2) + "\n")
    return out.written


def report_files(methods) -> dict:
    """What ``ssrtruth compare`` writes, file -> what it holds."""
    files = {"report.json": "every metric, machine-readable, with scene, view, camera, methods, parameters "
                            "and versions",
             "report.html": "one self-contained page: the answer per method, a pixel viewer (flip between truth, "
                            "SSR and each variant, hover a pixel for its class, hits, steps and errors), class "
                            "maps, panels, tables, classes per method and every error heatmap; no network"}
    for method in methods:
        files[f"classes-{method}.png"] = (f"class map (truth category x SSR outcome) of {method} over the dimmed "
                                          "composite, at the render's resolution; the legend is in report.html")
        files[f"panels-{method}.png"] = (" | ".join(["truth", *(v.label for v in VARIANTS.values())])
                                         + ", composites at the render's resolution, 8 white pixels apart")
        files[f"errors-{method}.exr"] = ("layers class.I, category.I, outcome.I, error-<variant>.Y and "
                                         "error-oracle.Y, error-oracle-3x3.Y (mean absolute reflection error, "
                                         "linear radiance; the oracles' 0 where they have nothing)")
        for variant in VARIANTS.values():
            files[f"error-{method}-{variant.file_suffix}.png"] = (
                f"reflection error of {variant.name} at the render's resolution, magma from 0 to the report's "
                "error_scale (99th percentile of all its maps; brighter saturates; grey: not reflective)")
    return files


def write_report(directory: str | os.PathLike, scored, *, out: OutputSet | None = None) -> Path:
    """Write the report of :func:`ssrtruth.report.build_report` into ``directory``, all or nothing:
    ``report.json`` (``scored.report.to_dict()``), ``report.html`` and the pictures and EXRs of
    :func:`report_files`.

    Returns
    -------
    Path of ``report.html``.
    """
    import json

    from .classes import CLASS_CODES
    from .errors import ORACLES
    from .exr import common_attributes, write_exr
    from .report import write_pages

    report, gbuffer = scored.report, scored.gbuffer
    camera = gbuffer.camera
    existing = existing_outputs(directory, report_files(scored.methods))
    if existing:
        import logging

        logging.getLogger("ssrtruth").info(f"replacing {len(existing)} earlier files in {directory}")
    with _into(out, directory, "compare") as out:
        for method, (_, classes, layers) in scored.results.items():
            channels = {"class.I": classes.code.astype(np.uint32), "category.I": classes.category.astype(np.uint32),
                        "outcome.I": classes.outcome.astype(np.uint32)}
            channels.update({f"error-{v.file_suffix}.Y": layers["error"][name] for name, v in VARIANTS.items()})
            channels.update({f"error-{name}.Y": layers["error"][name] for name in ORACLES})
            write_exr(out.path(f"errors-{method}.exr"), channels,
                      common_attributes(camera, "errors", {
                          "scene": str(report.scene), "view": str(report.view), "method": method,
                          "shape_names": list(gbuffer.shape_names), "versions": dict(report.versions),
                          "class_codes": {str(k): list(v) for k, v in CLASS_CODES.items()}}))
        data = report.to_dict()  # serialised once, for the JSON and the page
        with open(out.path("report.json"), "w") as f:
            json.dump(data, f, indent=1, allow_nan=False, default=_json_default)
        write_pages(out.path, scored, data)  # the pictures and report.html
    return Path(directory) / "report.html"


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
