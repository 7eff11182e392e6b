"""The jobs the CLI runs, as plain functions: render a directory, trace it,
compare it, rasterize a view, and all of it in one ``run``.

Each job validates its inputs before the long work, logs progress through
:mod:`logging` (logger ``"ssrtruth"``), and publishes its files all or nothing
(:mod:`ssrtruth.outputs`). The math lives in the modules these functions call;
the command line (:mod:`ssrtruth.cli`) only parses arguments, calls one job
and prints what it returns.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from numbers import Real
from pathlib import Path
from typing import Sequence

from . import memory
from .exceptions import InputError

__all__ = ["DEFAULT_OUTPUT", "LoadedView", "RenderedView", "load_view", "render_directory", "trace_directory",
           "load_render_directory", "compare_directory", "raster", "run"]

log = logging.getLogger("ssrtruth")

DEFAULT_OUTPUT = "ssrtruth-out"
#: G-buffer sources ``run`` can trace: Mitsuba's exact G-buffer or the rasterizer's.
GBUFFER_SOURCES = ("mitsuba", "raster")


@dataclass(eq=False)
class LoadedView:
    """A loaded scene, the view chosen in it and that view's camera."""

    scene: object  # ssrtruth.gt.Scene
    view: str
    camera: object  # ssrtruth.camera.Camera


@dataclass(eq=False)
class RenderedView:
    """What :func:`render_directory` rendered and wrote."""

    gbuffer: object
    truth: object
    cubemap: object
    written: list
    billboards: object = None  #: ssrtruth.billboards.Billboards, or None without billboards


def load_view(scene: str | os.PathLike | None = None, *, view: str | None = None, size=None, camera=None,
              mirror_floor: bool = False) -> LoadedView:
    """Load a scene (default: the default bundled one) and pick a view (default: the scene's).

    ``camera`` applies to mesh files (:class:`ssrtruth.gt.meshes.CameraChoice`),
    ``mirror_floor`` to every scene. The loader's defaults are logged.
    """
    from .gt import camera_for, default_scene_name, load_scene

    name = scene or default_scene_name()
    log.info(f"loading scene {name}")
    loaded = load_scene(name, camera=camera, mirror_floor=mirror_floor)
    for line in loaded.defaults:
        log.info(f"default {line}")
    view = view or loaded.default_view
    loaded.sensor(view)  # an unknown view fails here, before any work
    return LoadedView(scene=loaded, view=view, camera=camera_for(loaded, view, size))


def has_rough_surfaces(chosen: LoadedView, mirror=None) -> bool:
    """Whether the scene has rough reflective materials (then the glossy truth's memory counts)."""
    from .gt import shape_materials

    scene = chosen.scene
    materials = shape_materials(scene.mitsuba.shapes(), scene.shape_names, list(mirror or ()) + list(scene.mirror))
    return any(m.reflective and m.roughness > 0 for m in materials)


def _shading_options(samples: int | None, shading: str = "direct", path_depth: int | None = None):
    """Shading with ``samples`` Monte Carlo samples (None: the default), ``shading`` direct or path and
    ``path_depth`` (None: the default), validated before any work."""
    from .gt import DEFAULT_SAMPLES, ShadingOptions, check_samples
    from .gt.render import DEFAULT_PATH_DEPTH

    if path_depth is not None and shading != "path":
        raise InputError.for_parameter("path_depth", path_depth, "applies with shading path only")
    return ShadingOptions(samples=DEFAULT_SAMPLES if samples is None else check_samples(samples), shading=shading,
                          path_depth=DEFAULT_PATH_DEPTH if path_depth is None else path_depth)


def _check_glossy_samples(glossy_samples):
    """None (the glossy truth where rough reflective surfaces are in view) or a count 1-4096, before any work."""
    from .gt.glossy import check_glossy_samples

    return None if glossy_samples is None else check_glossy_samples(glossy_samples)


def _render_ground_truth(chosen: LoadedView, *, size, mirror, probe, cubemap_size: int, options,
                         glossy_samples: int | None = None, back_depth: bool = False, second_layer: bool = False):
    """G-buffer, truth and cubemap of the chosen view, and the metadata every output of the render carries.

    With the glossy truth (rough reflective pixels in view), ``shading`` also records
    ``glossy_samples`` (lobe samples per rough pixel); without it the metadata is as before.
    """
    from .gt import render
    from .gt.glossy import DEFAULT_GLOSSY_SAMPLES
    from .outputs import ground_truth_metadata

    gbuffer, truth, cubemap = render(chosen.scene, view=chosen.view, size=size, mirror=mirror,
                                     probe=probe, cubemap_size=cubemap_size, shading=options,
                                     glossy_samples=glossy_samples)
    if back_depth or second_layer:  # the G-buffer's depth layers (gt/layers.py)
        from .gt.layers import add_layers

        gbuffer = add_layers(chosen.scene, gbuffer, back_depth=back_depth, second_layer=second_layer,
                             mirror=mirror, shading=options)
    shading = {"samples": options.samples, "environment_lighting": chosen.scene.environment_lighting}
    if options.shading == "path":  # direct shading's metadata stays as it was
        shading.update(mode="path", path_depth=options.path_depth, environment_lighting=True)
    if truth.has_glossy:
        shading["glossy_samples"] = DEFAULT_GLOSSY_SAMPLES if glossy_samples is None else glossy_samples
    metadata = ground_truth_metadata(chosen.scene, chosen.view, mirror=mirror, truth=truth, shading=shading)
    return gbuffer, truth, cubemap, metadata


def _check_cubemap_size(cubemap_size: int) -> None:
    if isinstance(cubemap_size, bool) or not isinstance(cubemap_size, int) or not 1 <= cubemap_size <= 4096:
        raise InputError.for_parameter("cubemap_size", cubemap_size, "must be an integer between 1 and 4096")


def _check_probe(probe):
    """None (the default probe) or a finite world-space point, as a tuple of 3 floats."""
    if probe is None:
        return None
    try:
        values = tuple(float(v) for v in probe)
    except (TypeError, ValueError):
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise InputError.for_parameter("probe", probe, "must be 3 finite numbers X,Y,Z (world space)")
    return values


def _check_billboards(chosen: LoadedView, billboards, billboard_resolution: int | None, *, mirror):
    """The shapes ``billboards`` names (None: the default rule, chosen after the render, which
    needs the probe), validated before the long work: a pattern that matches no shape fails here."""
    from .gt.billboards import check_resolution, choose_billboards

    if billboard_resolution is not None:
        check_resolution(billboard_resolution)
    if billboards is None:
        return None
    return choose_billboards(chosen.scene, billboards, mirror=mirror)


def _capture_billboards(chosen: LoadedView, names, cubemap, *, billboard_resolution: int | None, mirror, options):
    """The billboards of ``names`` (None: the default selection around ``cubemap.probe``) facing the
    cubemap's probe, or None where none is selected (logged). ``billboard_resolution`` None: 128
    texels, or the view's longer side where it is smaller (a reflected object never covers more)."""
    from .billboards import DEFAULT_RESOLUTION
    from .gt.billboards import capture_billboards, choose_billboards

    if billboard_resolution is None:
        billboard_resolution = min(DEFAULT_RESOLUTION, max(chosen.camera.width, chosen.camera.height))

    if names is None:
        names = choose_billboards(chosen.scene, None, mirror=mirror, probe=cubemap.probe)
        log.info(f"default billboards (the {len(names)} objects nearest the reflective surfaces, largest seen "
                 f"from the probe first): {', '.join(names) or 'none'}")
    if not names:
        log.info("no billboards: the BBR variants equal CM's")
        return None
    return capture_billboards(chosen.scene, names, probe=cubemap.probe, resolution=billboard_resolution,
                              mirror=mirror, shading=options)


def _billboard_metadata(billboards) -> dict:
    """What the render's metadata records of its billboards (``billboards``: shapes and texels; an
    empty list of shapes without any)."""
    if billboards is None:
        return {"shapes": [], "resolution": None}
    return {"shapes": list(billboards.shapes), "resolution": billboards.resolution}


def _load_billboards(directory: Path, reference: dict):
    """``billboards.exr`` of a render directory (in a path's frame folder without one, the path's:
    ``../billboards.exr``, as :func:`cubemap_file`), checked against ``gbuffer.exr``'s header; None where
    absent."""
    from . import exr
    from .atomic import check_published

    path = shared_file(directory, "billboards.exr")
    if not path.is_file():
        return None
    check_published(path.parent, [path.name], interrupted_only=True)
    billboards, meta = exr.load_billboards(path)
    name = _relative_name(directory, path)
    _check_path_frame(directory, reference, path, meta)
    _check_same_render(directory, {k: reference.get(k) for k in ("scene", "view", "camera")}, {name: meta},
                       shared={name} if path.parent != directory else ())
    check_published(path.parent, [path.name])
    return billboards


def _announce_replacements(directory, names) -> None:
    """Outputs replace earlier ones of the same name: say so, never silently."""
    from .outputs import existing_outputs

    existing = existing_outputs(directory, names)
    if existing:
        log.info(f"replacing {len(existing)} earlier output(s) in {directory}: {', '.join(existing[:4])}"
                 + (" ..." if len(existing) > 4 else ""))


def render_directory(output: str | os.PathLike, scene: str | os.PathLike | None = None, *,
                     view: str | None = None, size=None, mirror: Sequence[str] | None = None, probe=None,
                     cubemap_size: int = 256, samples: int | None = None, camera=None,
                     mirror_floor: bool = False, glossy_samples: int | None = None, layers: int = 1,
                     billboards=None, billboard_resolution: int | None = None, shading: str = "direct",
                     path_depth: int | None = None) -> RenderedView:
    """Render a view's G-buffer, mirror truth and cubemap into ``output`` (``ssrtruth render``).

    Parameters are those of :func:`load_view` and :func:`ssrtruth.gt.render`
    (``scene`` may also be a :class:`LoadedView`: then ``view``, ``size``,
    ``camera`` and ``mirror_floor`` are its own); ``samples`` is the Monte
    Carlo sample count of area lights and lighting environments (1-4096;
    default :data:`ssrtruth.gt.render.DEFAULT_SAMPLES`). The outputs'
    metadata records ``shading = {"samples": N, "environment_lighting":
    bool}`` (whether the environment lit surfaces or only escaped rays saw it).
    ``glossy_samples`` (1-4096) is the lobe sample count of the glossy truth
    on rough reflective pixels; default: 64 where the view has such pixels
    (logged), none otherwise (:func:`ssrtruth.gt.render`); ``shading`` then
    records it as ``glossy_samples``. ``layers=2`` adds the G-buffer's depth
    layers (:func:`ssrtruth.gt.layers.add_layers`: ``back_depth`` and the second layer).
    ``shading="path"`` shades every buffer with path-traced light (direct and indirect, ``path_depth``
    segments at most; :class:`ssrtruth.gt.ShadingOptions`); ``shading`` then records ``mode`` and
    ``path_depth``, and ``environment_lighting`` true (every emitter lights).
    ``billboards``: the shapes captured as billboard impostors for the BBR variants
    (:func:`ssrtruth.billboards.select_billboards`: None the default rule, ``"none"`` none, or
    names/globs, a comma list or a sequence), ``billboard_resolution`` texels along each side (1-2048;
    default 128, or the view's longer side where smaller);
    written as ``billboards.exr`` (:data:`~ssrtruth.outputs.BILLBOARD_FILES`) in the same publish.

    Returns
    -------
    RenderedView
        The buffers and the files written (``GROUND_TRUTH_FILES``, and ``BILLBOARD_FILES`` with billboards).
    """
    from . import backend
    from .atomic import prepare_output_dir
    from .outputs import (BILLBOARD_FILES, GROUND_TRUTH_FILES, publication, render_metadata, write_billboards,
                          write_ground_truth)

    options = _shading_options(samples, shading, path_depth)
    glossy_samples = _check_glossy_samples(glossy_samples)
    if isinstance(layers, bool) or layers not in (1, 2):
        raise InputError.for_parameter("layers", layers, "must be 1 or 2")
    prepare_output_dir(output, create=False)  # fail before the long work, not after
    _check_cubemap_size(cubemap_size)
    probe = _check_probe(probe)
    if isinstance(scene, LoadedView):  # already loaded, its view chosen (a sweep's path frames)
        chosen, size = scene, scene.camera.size
    else:
        chosen = load_view(scene, view=view, size=size, camera=camera, mirror_floor=mirror_floor)
    billboard_names = _check_billboards(chosen, billboards, billboard_resolution, mirror=mirror)
    memory.check_memory("render", chosen.camera.width, chosen.camera.height, cubemap_size=cubemap_size,
                        glossy=has_rough_surfaces(chosen, mirror))
    log.info(f"variant {backend.variant()}, view {chosen.view!r}, {chosen.camera.width}x{chosen.camera.height}")
    gbuffer, truth, cubemap, metadata = _render_ground_truth(chosen, size=size, mirror=mirror, probe=probe,
                                                             cubemap_size=cubemap_size, options=options,
                                                             glossy_samples=glossy_samples, back_depth=layers == 2,
                                                             second_layer=layers == 2)
    captured = _capture_billboards(chosen, billboard_names, cubemap, billboard_resolution=billboard_resolution,
                                   mirror=mirror, options=options)
    metadata["billboards"] = _billboard_metadata(captured)
    log.info(f"writing {output}")
    _announce_replacements(output, [*GROUND_TRUTH_FILES, *(BILLBOARD_FILES if captured is not None else ())])
    metadata = render_metadata(gbuffer, truth, metadata)
    with publication(output, "render") as out:
        written = write_ground_truth(output, gbuffer, truth, cubemap, metadata=metadata, out=out, ready=True)
        if captured is not None:
            written += write_billboards(output, captured, metadata=metadata, camera=gbuffer.camera,
                                        shape_names=gbuffer.shape_names, out=out)
    reflective = int(gbuffer.reflective.sum())
    escaped = int((gbuffer.reflective & ~truth.hit).sum())
    log.info(f"done: {reflective} reflective pixels, {escaped} escaped; wrote {len(written)} files")
    return RenderedView(gbuffer=gbuffer, truth=truth, cubemap=cubemap, written=written, billboards=captured)


def _check_directory(directory: str | os.PathLike) -> Path:
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError.for_parameter("directory", directory,
                                       "not a directory (expected the output of `ssrtruth render`)")
    return directory


def shared_file(directory: Path, name: str) -> Path:
    """``directory / name`` or, in a frame folder of ``ssrtruth path`` (``frame.json`` beside the EXRs)
    without it, the path's (``../name``: the cubemap and the billboards, made once for every frame, as they
    do not depend on the camera)."""
    own = directory / name
    shared = directory.absolute().parent / name  # absolute: the parent of "." is not "."
    if not own.is_file() and (directory / "frame.json").is_file() and shared.is_file():
        return shared
    return own


def cubemap_file(directory: Path) -> Path:
    """The cubemap of a render directory (:func:`shared_file`)."""
    return shared_file(directory, "cubemap.exr")


def _relative_name(directory: Path, path: Path) -> str:
    """``cubemap.exr``, or ``../cubemap.exr`` for a path's shared one (as the errors name it)."""
    return path.name if path.parent == directory else f"../{path.name}"


def _check_path_frame(directory: Path, reference: dict, path: Path, other: dict) -> None:
    """A path's shared file (``path`` outside ``directory``) must belong to the path of the frame whose
    ``gbuffer.exr`` header is ``reference``: same kind and frame count in both headers' ``path``."""
    if path.parent == directory:
        return
    mine = reference.get("path")
    if not isinstance(mine, dict):
        raise InputError(f"{directory}: holds frame.json, but its gbuffer.exr is not a path frame's; give it its own "
                         f"{path.name}")
    theirs = other.get("path")
    if not isinstance(theirs, dict):
        raise InputError(f"{path}: is not a path's (its header has no path entry), yet {directory} holds a path frame")
    if (theirs.get("kind"), theirs.get("frames")) != (mine.get("kind"), mine.get("frames")):
        raise InputError(f"{path}: belongs to another path ({theirs.get('kind')}, {theirs.get('frames')} frames) "
                         f"than {directory / 'gbuffer.exr'} ({mine.get('kind')}, {mine.get('frames')} frames)")


def _read_cubemap(directory: Path, reference: dict):
    """The view's cubemap, its own or a path frame's shared one (:func:`cubemap_file`), its publish and
    header checked against ``gbuffer.exr``'s header ``reference``: ``(cubemap, header, file)``."""
    from . import exr
    from .atomic import check_published

    path = cubemap_file(directory)
    check_published(path.parent, [path.name], interrupted_only=True)
    cubemap, header = exr.load_cubemap(path)
    _check_path_frame(directory, reference, path, header)
    return cubemap, header, path


def _check_same_render(directory: Path, reference: dict, others: dict, *, shared=()) -> None:
    """Every file of a directory must come from the same scene, view and camera as gbuffer.exr; the files
    named in ``shared`` (a path's, shared by its frames: their headers hold frame 1's camera) from the same
    scene and view."""
    for name, other in others.items():
        for key in ("scene", "view"):
            if other.get(key) != reference.get(key):
                raise InputError(f"{directory / name}: {key} {other.get(key)!r} differs from gbuffer.exr's "
                                 f"{reference.get(key)!r}")
        if "camera" in other and other["camera"] != reference.get("camera") and name not in shared:
            raise InputError(f"{directory / name}: camera (size, fov, near/far or pose) differs from gbuffer.exr's")


def _check_resolve_options(fallback: str, blend: str, blur: float) -> None:
    """The fallback, blend and blur of the written reflection layer, validated before any work."""
    from .vocabulary import check_blend, check_fallback

    check_fallback(fallback)
    check_blend(blend)
    if isinstance(blur, bool) or not isinstance(blur, Real) or not (math.isfinite(blur) and blur >= 0):
        raise InputError.for_parameter("blur", blur, "must be a finite number >= 0")


def _check_glossy_options(params, blur: float) -> None:
    """``--glossy blur`` is the resolve's distance blur: it needs one."""
    if params.glossy == "blur" and not blur > 0:
        raise InputError.for_parameter("pixels_per_metre", blur, "must be > 0 with --glossy blur (that mode is "
                                                                 "the distance blur of the fetched colour)")


def _trace_and_write(directory, gbuffer, cubemap, metadata: dict, *, method: str, params, fallback: str,
                     blend: str, blur: float, fallbacks=None, warn: bool = False, out=None, billboards=None):
    """Trace one method, resolve every variant and write ``ssr-<method>.exr`` with its previews
    (into the publication ``out`` when given; with ``warn``, the settings that bind are logged at
    WARNING: :func:`ssrtruth.report.trace_warnings`).

    Returns
    -------
    trace : Trace
    metadata : dict
        What the trace's EXR header says of how it was resolved (``blend``, ``blur``, ``fallback``).
    written : list of Path
    """
    from .fallback import resolve_variants
    from .outputs import trace_files, write_trace
    from .ssr import trace

    log.info(f"tracing {int(gbuffer.reflective.sum())} reflective pixels with method {method!r}")
    result = trace(gbuffer, method=method, params=params)
    log.info(f"{int(result.hit.sum())} hits, {result.steps[gbuffer.reflective].mean():.1f} steps per ray, "
             f"{result.seconds:.2f} s")
    if warn:
        from .report import trace_warnings

        for line in trace_warnings(gbuffer, result):
            log.warning(line)
    resolved = resolve_variants(gbuffer, result, cubemap, blend_mode=blend, blur=blur, fallbacks=fallbacks,
                                billboards=billboards)
    _announce_replacements(directory, trace_files(method))
    trace_metadata = dict(metadata, blend=blend, blur=blur)
    written = write_trace(directory, gbuffer, result, resolved, fallback=fallback, metadata=trace_metadata, out=out)
    return result, dict(trace_metadata, fallback=fallback), written


def trace_directory(directory: str | os.PathLike, *, method: str = "screen", params=None, fallback: str = "pccm",
                    blend: str = "fade", blur: float = 0.0) -> list[Path]:
    """Trace a render directory's G-buffer with one SSR method (``ssrtruth trace``).

    Parameters
    ----------
    directory : path
        Output of :func:`render_directory`.
    method : str
        A name of :data:`ssrtruth.vocabulary.METHODS`.
    params : SSRParams, optional
    fallback, blend : str
        Names of :data:`ssrtruth.vocabulary.FALLBACKS` and ``BLENDS``: what the
        written reflection layer falls back to, and how (composites of every
        variant are written too).
    blur : float
        The thesis's distance blur, pixels per metre of ray (0: off).

    Returns
    -------
    list of Path
        The files written (``trace_files(method)``).

    A step budget that ends more than 1 % of the rays on screen is logged at
    WARNING (:func:`ssrtruth.report.trace_warnings`); ``compare`` and ``run``
    put it, and the warnings that need the truth, in the report.
    """
    from . import exr
    from .atomic import check_published
    from .ssr_params import SSRParams
    from .vocabulary import check_method

    check_method(method)
    _check_resolve_options(fallback, blend, blur)
    params = params or SSRParams()
    _check_glossy_options(params, blur)
    directory = _check_directory(directory)
    cube_file = cubemap_file(directory)
    memory.check_memory("trace", *exr.image_size(directory / "gbuffer.exr"),
                        cubemap_size=exr.image_size(cube_file)[0])
    log.info(f"reading {directory}")
    check_published(directory, ["gbuffer.exr"], interrupted_only=True)
    gbuffer, meta = exr.load_gbuffer(directory / "gbuffer.exr")
    cubemap, cube_meta, cube_file = _read_cubemap(directory, meta)
    cube_name = _relative_name(directory, cube_file)
    _check_same_render(directory, {k: meta.get(k) for k in ("scene", "view", "camera")}, {cube_name: cube_meta},
                       shared={cube_name} if cube_file.parent != directory else ())
    # After the headers' checks, which say more where the files disagree.
    check_published(directory, ["gbuffer.exr"])
    check_published(cube_file.parent, [cube_file.name])
    billboards = _load_billboards(directory, meta)
    metadata = {key: meta[key] for key in ("scene", "scene_file", "view", "mirror", "preview_exposure", "shading")
                if key in meta}
    return _trace_and_write(directory, gbuffer, cubemap, metadata, method=method, params=params, fallback=fallback,
                            blend=blend, blur=blur, warn=True, billboards=billboards)[2]


@dataclass(eq=False)
class RenderDirectory:
    """A render directory read back: G-buffer, truth, cubemap and the traces to score."""

    directory: Path
    gbuffer: object
    metadata: dict
    truth: object
    cubemap: object
    traces: dict  #: method -> (Trace, its EXR metadata)
    billboards: object = None  #: ssrtruth.billboards.Billboards of ``billboards.exr``, None where absent


def load_render_directory(directory: str | os.PathLike, methods: Sequence[str] | None = None, *,
                          require_trace: bool = True) -> RenderDirectory:
    """Read ``gbuffer.exr``, ``truth.exr``, ``cubemap.exr`` and the ``ssr-<method>.exr`` of ``methods``
    (default: every method traced there; with ``require_trace`` at least one), checking that they
    belong together."""
    from . import exr
    from .atomic import check_published
    from .vocabulary import METHODS, check_methods

    directory = _check_directory(directory)
    if methods is not None:
        methods = check_methods(methods)
    named = [f"ssr-{m}.exr" for m in (methods or METHODS)]
    check_published(directory, ["gbuffer.exr", "truth.exr", *named], interrupted_only=True)
    gbuffer, meta = exr.load_gbuffer(directory / "gbuffer.exr")
    truth, truth_meta = exr.load_truth(directory / "truth.exr")
    cubemap, cube_meta, cube_file = _read_cubemap(directory, meta)
    if methods is None:
        methods = [m for m in METHODS if (directory / f"ssr-{m}.exr").is_file()]
        if not methods and require_trace:
            raise InputError.for_parameter("directory", directory,
                                           f"no ssr-<method>.exr (run `ssrtruth trace {directory}` first)")
    traces = {}
    for method in methods:
        path = directory / f"ssr-{method}.exr"
        if not path.is_file():
            raise InputError(f"{path}: file not found (run `ssrtruth trace {directory} --method {method}`)")
        trace, trace_meta, _ = exr.load_trace(path)
        if trace.method != method:
            raise InputError(f"{path}: holds a trace of method {trace.method!r}, not {method!r}")
        traces[method] = (trace, trace_meta)
    cube_name = _relative_name(directory, cube_file)
    _check_same_render(directory, meta, {"truth.exr": truth_meta, cube_name: cube_meta,
                                         **{f"ssr-{m}.exr": t[1] for m, t in traces.items()}},
                       shared={cube_name} if cube_file.parent != directory else ())
    if truth.hit.shape != gbuffer.reflective.shape:
        raise InputError(f"{directory / 'truth.exr'}: size differs from gbuffer.exr's")
    # After the headers' checks, which say more where the files disagree.
    check_published(directory, ["gbuffer.exr", "truth.exr", *(f"ssr-{m}.exr" for m in traces)])
    check_published(cube_file.parent, [cube_file.name])
    billboards = _load_billboards(directory, meta)
    return RenderDirectory(directory=directory, gbuffer=gbuffer, metadata=meta, truth=truth, cubemap=cubemap,
                           traces=traces, billboards=billboards)


def compare_directory(directory: str | os.PathLike, methods: Sequence[str] | None = None, *, imports=None,
                      convention: str = "opengl", depth_kind: str | None = None, normal_space: str | None = None,
                      tolerance=None, perceptual: bool = True):
    """Score every traced method of a render directory against the truth and write the report
    (``ssrtruth compare``): load, compute, write.

    Parameters
    ----------
    directory : path
        Of ``ssrtruth render`` (and ``trace``).
    methods : sequence of str, optional
        Built-in methods to score; default every ``ssr-<method>.exr`` there.
    imports : mapping of str to path or mapping, optional
        External SSR results to score beside them (``compare --ssr NAME=FILE``):
        name -> the path of its EXR, or a mapping of its arrays; see
        :mod:`ssrtruth.external`. They are read in ``convention`` (its
        ``depth_kind`` and ``normal_space`` unless given), checked before
        anything is written, and self-checked (the report's warnings say
        when another convention fits them better).

    Returns
    -------
    html : Path
        The written ``report.html``.
    report : ssrtruth.metrics.Report
        The report; ``report.to_dict()`` is what ``report.json`` holds.
    """
    from . import exr
    from .outputs import write_report
    from .report import build_report
    from .vocabulary import METHODS, check_methods

    folder = _check_directory(directory)
    # The memory check reads the sizes from the headers alone, before any pixel is loaded.
    if methods is not None:
        counted = check_methods(methods)
    else:
        counted = [m for m in METHODS if (folder / f"ssr-{m}.exr").is_file()]
    imports = dict(imports or {})
    if imports:
        from . import conventions, external

        for name in imports:
            external.check_result_name(name)
        conventions.check_convention(convention)
    memory.check_memory("compare", *exr.image_size(folder / "gbuffer.exr"),
                        cubemap_size=exr.image_size(cubemap_file(folder))[0],
                        methods=max(len(counted) + len(imports), 1), perceptual=perceptual)
    inputs = load_render_directory(directory, methods, require_trace=not imports)
    checks = _import_results(inputs, imports, convention=convention, depth_kind=depth_kind,
                             normal_space=normal_space, tolerance=tolerance)
    for method in inputs.traces:
        log.info(f"comparing {method} with the truth")
    path = None
    if isinstance(inputs.metadata.get("path"), dict) and (inputs.directory / "frame.json").is_file():
        from .temporal.files import frame_report_context

        path = frame_report_context(inputs.directory, inputs.metadata["path"], scene=inputs.metadata.get("scene"),
                                    view=inputs.metadata.get("view"))
    scored = build_report(inputs, tolerance=tolerance, perceptual=perceptual, warnings=checks, path=path)
    memory.release_memory()  # the compare's freed temporaries, before the pictures' peak
    log.info(f"writing the report into {inputs.directory}")
    return write_report(inputs.directory, scored), scored.report


def _import_results(inputs: RenderDirectory, imports: dict, *, convention: str, depth_kind, normal_space,
                    tolerance) -> list[str]:
    """Read, check and add the external results ``imports`` to ``inputs.traces``; their self-checks' warnings."""
    if not imports:
        return []
    from . import external
    from .categories import truth_categories
    from .classes import ErrorTolerance

    gbuffer, truth = inputs.gbuffer, inputs.truth
    categories = truth_categories(gbuffer, truth, tolerance=(tolerance or ErrorTolerance()).category)
    warnings = []
    for name, source in imports.items():
        log.info(f"reading {name} from {source if not isinstance(source, dict) else 'arrays'}")
        result = external.load_result(name, source, gbuffer.camera, convention=convention, depth_kind=depth_kind,
                                      normal_space=normal_space, reflective=gbuffer.reflective)
        warnings += external.self_checks(result, gbuffer, truth, categories=categories, tolerance=tolerance)
        trace = external.to_trace(result, gbuffer)
        # Our fallbacks and blend: the composites differ from the built-in methods' by the hits alone.
        inputs.traces[name] = (trace, {"fallback": "pccm", "blend": "fade", "blur": 0.0})
    return warnings


def raster(output: str | os.PathLike, scene: str | os.PathLike | None = None, *, view: str | None = None,
           size=None, methods: Sequence[str] = ("screen",), params=None, depth_bits: int = 24, frames: int = 10,
           variant: str = "ssr+pccm", mirror: Sequence[str] | None = None, cubemap_size: int = 128,
           shadows: bool = True, camera=None, mirror_floor: bool = False, shader: str | os.PathLike | None = None,
           shader_name: str | None = None, blur: float = 0.0, billboards=None, billboard_resolution: int | None = None):
    """Run the moderngl pipeline on a view and write its buffers and timings (``ssrtruth raster``).

    The BBR variants (``variant`` ``ssr+bbr`` or ``bbr``) read billboards captured with Mitsuba facing
    the cubemap's probe (``billboards``, ``billboard_resolution``: as :func:`render_directory`), as an
    engine bakes its impostors; the GLSL composite looks them up as
    :func:`ssrtruth.billboards.lookup` does.

    ``params`` (:class:`SSRParams`) reach every GLSL pass, the glossy modes
    included (``params.glossy``; :func:`ssrtruth.raster.ssr.glossy_pass`);
    ``blur`` is the composite's distance blur, pixels per metre of ray, which
    ``glossy="blur"`` needs. A glossy mode on a view without rough reflective
    pixels is traced as mirrors, with a one-line warning.

    ``shader`` is a user's SSR fragment shader (``raster --shader``; the
    interface is ``raster/shaders/user_ssr_template.glsl``), run beside
    ``methods`` under ``shader_name`` (default: the file's stem). It is read,
    checked and compiled before the scene is loaded; a shader that fails any
    of it, or claims hits it cannot have, writes nothing.

    Returns
    -------
    (RasterResult, list of Path written)
    """
    from .atomic import prepare_output_dir
    from .outputs import ground_truth_metadata, raster_files, write_raster
    from .raster.pipeline import pipeline
    from .vocabulary import check_methods, check_variant

    methods = check_methods(methods)
    uses_billboards = check_variant(variant).fallback == "bbr"
    if not uses_billboards and (billboards is not None or billboard_resolution is not None):
        name, value = ("billboards", billboards) if billboards is not None else ("billboard_resolution",
                                                                                   billboard_resolution)
        if isinstance(value, (list, tuple)):
            value = ",".join(map(str, value))
        raise InputError.for_parameter(name, value, f"applies to the BBR variants (ssr+bbr, bbr), not {variant}")
    if isinstance(blur, bool) or not isinstance(blur, Real) or not (math.isfinite(blur) and blur >= 0):
        raise InputError.for_parameter("pixels_per_metre", blur, "must be a finite number >= 0")
    if params is not None:
        _check_glossy_options(params, blur)
    shaders, ctx = [], None
    if shader is not None:
        from .raster.ssr import load_user_shader

        shaders.append(load_user_shader(shader, name=shader_name))
    elif shader_name is not None:
        raise InputError.for_parameter("shader_name", shader_name, "names a shader: give the shader too")
    prepare_output_dir(output, create=False)
    if shaders:  # its compile errors before the scene is loaded
        from .raster import create_context
        from .raster.ssr import compile_user_shader

        ctx = create_context()
    try:
        for user in shaders:
            compile_user_shader(ctx, user)
        chosen = load_view(scene, view=view, size=size, camera=camera, mirror_floor=mirror_floor)
        memory.check_memory("raster", chosen.camera.width, chosen.camera.height, cubemap_size=cubemap_size,
                            methods=len(methods) + len(shaders))
        if params is not None:
            params.resolved(chosen.camera)  # what depends on the size (hiz_levels) fails now, before the work
        cubemap = captured = None
        if uses_billboards:
            from .gt import render_cubemap

            board_names = _check_billboards(chosen, billboards, billboard_resolution, mirror=mirror)
            cubemap = render_cubemap(chosen.scene, resolution=cubemap_size, mirror=mirror)
            captured = _capture_billboards(chosen, board_names, cubemap, billboard_resolution=billboard_resolution,
                                           mirror=mirror, options=None)
        names = [*methods, *(user.name for user in shaders)]
        log.info(f"rasterizing view {chosen.view!r}: {frames} frames, methods {', '.join(names)}")
        result = pipeline(chosen.scene, chosen.view, size, methods=methods, params=params, depth_bits=depth_bits,
                          frames=frames, variant=variant, mirror=mirror, cubemap=cubemap, cubemap_size=cubemap_size,
                          shadows=shadows, shaders=shaders, ctx=ctx, blur=blur, billboards=captured)
    finally:
        if ctx is not None:
            ctx.release()
    for line in result.warnings:
        log.warning(line)
    if params is not None and params.glossy != "none" and not (result.gbuffer.reflective
                                                               & (result.gbuffer.roughness > 0)).any():
        log.warning(f"--glossy {params.glossy}: the view has no rough reflective pixels; traced as mirrors")
    _announce_replacements(output, raster_files(names))
    written = write_raster(output, result, metadata=ground_truth_metadata(chosen.scene, chosen.view, mirror=mirror))
    return result, written


def _raster_gbuffer(loaded: LoadedView, size, exact, cubemap, *, mirror, depth_bits, params=None):
    """The rasterizer's G-buffer of the view, restricted to pixels Mitsuba also calls reflective; with the
    depth layers ``params`` reads (``thickness_mode``, ``layers``: the pipeline renders them)."""
    import numpy as np

    from .raster.pipeline import pipeline
    from .ssr_params import SSRParams

    log.info(f"rasterizing the G-buffer ({depth_bits}-bit depth)")
    layers = None if params is None else SSRParams(thickness_mode=params.thickness_mode, layers=params.layers)
    result = pipeline(loaded.scene, loaded.view, size, methods=["screen"], depth_bits=depth_bits, frames=1,
                      cubemap=cubemap, mirror=mirror, params=layers)
    for line in result.warnings:
        log.warning(line)
    raster_gbuffer = result.gbuffer
    dropped = int(np.count_nonzero(raster_gbuffer.reflective & ~exact.reflective))
    raster_gbuffer.reflective = raster_gbuffer.reflective & exact.reflective
    source = {"kind": "raster", "renderer": result.renderer, "depth_bits": depth_bits,
              "reflective_pixels_dropped": dropped,
              "note": "rasterized with shadow maps; SSR traces it, the truth is Mitsuba's exact mirror ray"}
    log.info(f"raster G-buffer: {result.renderer}; {dropped} reflective pixels not reflective in the truth dropped")
    return raster_gbuffer, source


def run(scene: str | os.PathLike | None = None, *, view: str | None = None, size=None,
        methods: Sequence[str] = ("screen", "view"), mirror: Sequence[str] | None = None,
        output: str | os.PathLike = DEFAULT_OUTPUT, params=None, perceptual: bool = True, camera=None,
        mirror_floor: bool = False, gbuffer_source: str = "mitsuba", depth_bits: int = 24,
        samples: int | None = None, fallback: str = "pccm", blend: str = "fade", blur: float = 0.0,
        cubemap_size: int = 256, probe=None, glossy_samples: int | None = None, billboards=None,
        billboard_resolution: int | None = None, shading: str = "direct", path_depth: int | None = None):
    """Render, trace every method, compare and write the report (``ssrtruth run``).

    Every option of :func:`render_directory` and :func:`trace_directory`
    applies, with the same defaults: ``samples`` (the Monte Carlo sample
    count of area lights and lighting environments, recorded in the metadata
    under ``shading``), ``cubemap_size`` and ``probe`` (the fallback cubemap:
    face size in texels, 1-4096, and world-space capture point, default
    above the reflective surfaces), ``params`` (:class:`SSRParams` of every
    method), ``fallback``, ``blend`` and ``blur`` (what each trace's written
    reflection layer falls back to and how; the report measures every variant
    whatever they are). All of them are validated before the long work and
    stated in the report (``methods[*].params``/``fallback``/``blend``/``blur``
    and ``cubemap``), which also lists the settings that bind
    (``Report.warnings``, :func:`ssrtruth.report.setting_warnings`).

    ``gbuffer_source="raster"`` traces the moderngl rasterizer's G-buffer
    (quantized to ``depth_bits``, positions reconstructed from depth) instead
    of Mitsuba's exact one; the truth stays Mitsuba's. The comparison covers
    the pixels both call reflective (silhouette pixels may differ).

    ``glossy_samples``: as :func:`render_directory`; the glossy truth is
    picked where the view has rough reflective surfaces, and the log says so.
    ``billboards`` and ``billboard_resolution``: as :func:`render_directory`
    (the BBR variants; the capture's and the lookup's times are logged).

    Returns
    -------
    (Path of report.html, Report)
    """
    from .atomic import prepare_output_dir
    from .fallback import bbr_fallback, fallback_layers
    from .outputs import publication, render_metadata, write_billboards, write_ground_truth, write_report
    from .report import build_report
    from .ssr_params import SSRParams
    from .vocabulary import check_methods

    methods = check_methods(methods)
    if gbuffer_source not in GBUFFER_SOURCES:
        raise InputError.for_parameter("gbuffer_source", gbuffer_source, f"must be {' or '.join(GBUFFER_SOURCES)}")
    options = _shading_options(samples, shading, path_depth)
    glossy_samples = _check_glossy_samples(glossy_samples)
    _check_cubemap_size(cubemap_size)
    probe = _check_probe(probe)
    _check_resolve_options(fallback, blend, blur)
    params = params or SSRParams()
    if not isinstance(params, SSRParams):
        raise InputError.for_parameter("params", params, "must be an SSRParams")
    _check_glossy_options(params, blur)
    prepare_output_dir(output, create=False)
    chosen = load_view(scene, view=view, size=size, camera=camera, mirror_floor=mirror_floor)
    billboard_names = _check_billboards(chosen, billboards, billboard_resolution, mirror=mirror)
    memory.check_memory("run", chosen.camera.width, chosen.camera.height, cubemap_size=cubemap_size,
                        methods=len(methods), perceptual=perceptual, gbuffer_source=gbuffer_source,
                        glossy=has_rough_surfaces(chosen, mirror))
    params.resolved(chosen.camera)  # what depends on the size (hiz_levels) fails now, before the render
    # The depth layers the trace options need are rendered with the G-buffer: Mitsuba's (gt.layers), or the
    # rasterizer's own passes (back-face depth, depth peel) with --gbuffer raster.
    back_depth, second_layer = params.thickness_mode == "backface" or params.layers == 2, params.layers == 2
    if gbuffer_source == "raster":
        back_depth = second_layer = False
    log.info(f"rendering the ground truth of view {chosen.view!r} ({chosen.camera.width}x{chosen.camera.height})")
    gbuffer, truth, cubemap, metadata = _render_ground_truth(chosen, size=size, mirror=mirror, probe=probe,
                                                             cubemap_size=cubemap_size, options=options,
                                                             glossy_samples=glossy_samples, back_depth=back_depth,
                                                             second_layer=second_layer)
    import time

    started = time.perf_counter()
    captured = _capture_billboards(chosen, billboard_names, cubemap, billboard_resolution=billboard_resolution,
                                   mirror=mirror, options=options)
    capture_seconds = time.perf_counter() - started
    metadata["billboards"] = _billboard_metadata(captured)
    if gbuffer_source == "raster":
        gbuffer, source = _raster_gbuffer(chosen, size, gbuffer, cubemap, mirror=mirror, depth_bits=depth_bits,
                                          params=params)
        metadata["gbuffer_source"] = source
    metadata = render_metadata(gbuffer, truth, metadata)
    # One publish for the whole command: a run killed at any stage leaves the directory as it was.
    with publication(output, "run") as out:
        write_ground_truth(output, gbuffer, truth, cubemap, metadata=metadata, out=out, ready=True)
        if captured is not None:
            write_billboards(output, captured, metadata=metadata, camera=gbuffer.camera,
                             shape_names=gbuffer.shape_names, out=out)
        fallbacks = fallback_layers(gbuffer, cubemap)
        started = time.perf_counter()
        fallbacks = (*fallbacks, bbr_fallback(gbuffer, fallbacks[0], captured)[0])  # once for every method
        lookup_seconds = time.perf_counter() - started
        if captured is not None:
            log.info(f"billboards: capture {capture_seconds:.2f} s, lookup {lookup_seconds:.3f} s "
                     f"({int(gbuffer.reflective.sum())} rays x {len(captured)} quads)")
        traces = {}
        for method in methods:
            trace, trace_metadata, _ = _trace_and_write(output, gbuffer, cubemap, metadata, method=method,
                                                        params=params, fallback=fallback, blend=blend, blur=blur,
                                                        fallbacks=fallbacks, out=out)
            traces[method] = (trace, trace_metadata)
        memory.release_memory()  # the kernels' Dr.Jit buffers, before the compare's peak
        # Scored from memory: the arrays are those just written (float32 round-trips exactly).
        inputs = RenderDirectory(directory=Path(output), gbuffer=gbuffer, metadata=metadata, truth=truth,
                                 cubemap=cubemap, traces=traces, billboards=captured)
        for method in methods:
            log.info(f"comparing {method} with the truth")
        scored = build_report(inputs, perceptual=perceptual, fallbacks=fallbacks)
        memory.release_memory()  # the compare's freed temporaries, before the pictures' peak
        log.info(f"writing the report into {output}")
        html = write_report(output, scored, out=out)
        log.info(f"publishing {len(out.planned)} files into {output}")
    return html, scored.report
