"""The ``ssrtruth path`` job: a camera path's truth, traces and temporal metrics, frame after frame.

The scene is loaded once and the cubemap rendered once (it depends on the
probe, not on the camera). Each frame is then a sensor of its own
(:func:`frame_scene`) rendered by :func:`ssrtruth.gt.render_views`, traced by
:func:`ssrtruth.ssr.trace` for every method, resolved
(:func:`ssrtruth.fallback.resolve_variants`), classified
(:func:`ssrtruth.classes.classify`) and compared with the previous frame
through exact motion vectors (:mod:`ssrtruth.temporal.motion`,
:mod:`ssrtruth.temporal.metrics`). Only the previous frame is kept in memory.
With ``accumulate`` (``--glossy stochastic`` only), frame ``t`` traces with
the seed ``glossy_seed + t - 1`` and each method gets an accumulated variant,
``<method>-accumulated`` (:mod:`ssrtruth.temporal.accumulate`), scored like
the methods against every frame's truth.

Publishing: every frame is written into a hidden staging folder inside the
output directory as it is done; the path's own files (``path.json``,
``metrics.csv`` ...) are published with :class:`ssrtruth.atomic.OutputSet`
once the last frame is scored, the frame folders moved in just before and
moved back out (the earlier path's restored) if the publish fails; an earlier,
longer path's extra frames are removed only once the publish has succeeded. A
failure or bad input at any point leaves the directory as it was (the staging
folder is removed; an output folder this run created is removed again). The
video is encoded frame by frame into the staging folder as the frames are
made, so memory does not grow with the path's length.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from numbers import Real
from pathlib import Path
from typing import Sequence

import numpy as np

from ..exceptions import InputError
from .camera_path import CameraPath, check_frames, dolly_path, keyframe_path, load_keyframes, orbit_path, pan_path
from .gltf_camera import GLTF_SUFFIXES, gltf_camera_path

__all__ = ["PathResult", "run_path", "frame_scene", "centre_hit", "inside_geometry", "bench_path", "PATH_FILES",
           "FRAME_VIEW"]

log = logging.getLogger("ssrtruth")

#: The sensor id of every frame's camera (the EXR metadata's view is the view the path starts from).
FRAME_VIEW = "path-frame"

#: What ``ssrtruth path`` writes at the top of its directory, file -> what it holds.
PATH_FILES = {
    "path.json": "the path (kind, parameters, every frame's camera), the settings and the metrics over the path",
    "metrics.csv": "one row per frame and method: every temporal and single-frame metric",
    "metrics.parquet": "the same table as Parquet (where pyarrow is installed)",
    "metrics.png": "the metrics over time, one line per method",
    "distance.png": "dolly paths: correct share of visible pixels against the camera distance",
    "path.mp4": "truth | SSR composite | class map side by side, one row per method (where imageio-ffmpeg is "
                "installed)",
    "path.gif": "the same where no MP4 encoder is installed",
    "path.html": "the page: the summary, definitions, plots, the video and the per-frame table",
    "cubemap.exr": "the fallback cubemap of every frame (rendered once: it does not depend on the camera)",
    "billboards.exr": "the billboards of the BBR variants of every frame, captured once facing the cubemap's probe "
                      "(with the frames, where any are selected; as render's billboards.exr)",
}


@dataclass(eq=False)
class PathResult:
    """What :func:`run_path` produced."""

    path: CameraPath
    rows: list       #: FrameMetrics of every frame and method
    summary: dict    #: method -> the path's totals (:func:`ssrtruth.temporal.metrics.path_summary`)
    directory: Path
    written: list    #: top-level files and frame folders
    seconds: dict    #: wall seconds per stage, summed over the frames


def frame_scene(scene, camera, *, size):
    """A shallow copy of a loaded :class:`ssrtruth.gt.Scene` whose only view is a sensor with ``camera``'s pose
    and vertical fov (near and far: the camera's; the renderer clips far to the scene's extent seen from this
    camera's eye, so give it the view's unclipped far: :func:`_path_base_camera`).

    Only the sensor is new: meshes, materials and emitters are the loaded scene's.
    """
    import mitsuba as mi

    from ..gt.sensor import sensor_to_world

    width, height = size
    sensor = mi.load_dict({"type": "perspective", "id": FRAME_VIEW, "fov_axis": "y", "fov": float(camera.fov_y),
                           "near_clip": float(camera.near), "far_clip": float(camera.far),
                           "to_world": sensor_to_world(camera.camera_to_world),
                           "film": {"type": "hdrfilm", "width": int(width), "height": int(height),
                                    "rfilter": {"type": "box"}}})
    return dataclasses.replace(scene, views={FRAME_VIEW: sensor}, default_view=FRAME_VIEW)


def _path_base_camera(chosen):
    """The chosen view's camera with the view's own far plane, not the one clipped to the scene's extent from
    the view's eye: every frame's renderer clips it again from that frame's eye (a camera moving away from
    the scene would otherwise lose its far geometry to frame 0's clip)."""
    from ..camera import Camera
    from ..gt.sensor import camera_from_sensor

    camera = chosen.camera
    far = camera_from_sensor(chosen.scene.sensor(chosen.view), size=camera.size).far
    return Camera(camera.width, camera.height, camera.fov_y, camera.near, max(far, camera.far),
                  camera.camera_to_world)


def centre_hit(scene, camera) -> np.ndarray | None:
    """The world point the view's centre ray hits first (None where it escapes)."""
    import mitsuba as mi

    forward = -camera.camera_to_world[:3, 2]
    ray = mi.Ray3f(mi.Point3f(*(float(v) for v in camera.eye)), mi.Vector3f(*(float(v) for v in forward)))
    si = scene.mitsuba.ray_intersect(ray)
    if not bool(si.is_valid()[0]):
        return None
    return np.array([float(si.p.x[0]), float(si.p.y[0]), float(si.p.z[0])])


def inside_geometry(scene, point, *, rays: int = 64) -> float:
    """Share of ``rays`` directions (a Fibonacci sphere) from ``point`` whose first hit is a back face
    (geometric normal along the ray); rays that escape count as outside. Inside a closed shape it is 1."""
    import drjit as dr
    import mitsuba as mi

    k = np.arange(rays) + 0.5
    z = 1.0 - 2.0 * k / rays
    phi = math.pi * (1.0 + 5.0 ** 0.5) * k
    r = np.sqrt(1.0 - z * z)
    directions = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1).astype(np.float32)
    origin = mi.Point3f(*(float(v) for v in np.asarray(point, dtype=np.float64)))
    ray = mi.Ray3f(origin, mi.Vector3f(directions[:, 0], directions[:, 1], directions[:, 2]))
    si = scene.mitsuba.ray_intersect(ray)
    back = si.is_valid() & (dr.dot(si.n, ray.d) > 0)
    return float(np.count_nonzero(back.numpy())) / rays


def _check_number(parameter: str, value, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value) or (positive and value <= 0):
        raise InputError.for_parameter(parameter, value, "must be a finite number" + (" > 0" if positive else ""))
    return float(value)


def _check_point(parameter: str, value) -> np.ndarray:
    try:
        point = np.array([float(v) for v in value], dtype=np.float64)
    except (TypeError, ValueError):
        point = np.zeros(0)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise InputError.for_parameter(parameter, value, "must be 3 finite numbers X,Y,Z (world space)")
    return point


def _choose_motion(orbit, dolly, pan, keys) -> str:
    given = [name for name, value in (("orbit", orbit), ("dolly", dolly), ("pan", pan), ("keys", keys))
             if value is not None]
    if len(given) != 1:
        raise InputError.for_parameter("path", None if not given else ", ".join(given),
                                       "give exactly one of orbit, dolly, pan or keys")
    return given[0]


def _build_path(kind: str, chosen, *, frames: int, orbit, dolly, pan, keys, about) -> CameraPath:
    """The camera path about the chosen view (``about``: the orbit centre; default the centre ray's hit)."""
    camera = chosen.camera
    pivot = np.asarray(about, dtype=np.float64) if about is not None else None
    if kind == "keys":
        if isinstance(keys, CameraPath):
            return keys
        found, up = keys if isinstance(keys, tuple) else load_keyframes(keys)
        return keyframe_path(found, frames=frames, fov_y=camera.fov_y, up=up,
                             source=keys if not isinstance(keys, tuple) else "keys")
    if pivot is None:
        pivot = centre_hit(chosen.scene, camera)
    if kind == "orbit":
        if pivot is None:
            raise InputError.for_parameter("about", None, "the view's centre ray hits nothing: give the orbit "
                                                          "centre X,Y,Z")
        if about is not None:
            share = inside_geometry(chosen.scene, pivot)
            if share > 0.5:
                log.warning(f"orbit centre {', '.join(f'{v:g}' for v in pivot)} is inside geometry "
                            f"({share:.0%} of the rays from it hit back faces)")
        return orbit_path(camera, degrees=orbit, frames=frames, pivot=pivot)
    if kind == "dolly":
        if pivot is not None:
            reach = float(np.linalg.norm(pivot - camera.eye))
            if dolly >= reach:
                raise InputError.for_parameter("dolly", dolly, f"moves the camera through the point the view "
                                                               f"looks at ({reach:.3g} m ahead)")
        return dolly_path(camera, metres=dolly, frames=frames, pivot=pivot)
    return pan_path(camera, degrees=pan, frames=frames, pivot=pivot)


class _Timer:
    """Wall seconds per stage, summed over the frames."""

    def __init__(self):
        self.seconds: dict[str, float] = {}

    def add(self, name: str, start: float) -> float:
        now = time.perf_counter()
        self.seconds[name] = self.seconds.get(name, 0.0) + now - start
        return now


def run_path(scene: str | os.PathLike | None = None, *, frames: int, orbit: float | None = None,
             dolly: float | None = None, pan: float | None = None, keys=None, about=None, view: str | None = None,
             size=None, methods: Sequence[str] = ("screen", "view"), params=None, mirror: Sequence[str] | None = None,
             fallback: str = "pccm", blend: str = "fade", blur: float = 0.0, cubemap_size: int = 256, probe=None,
             samples: int | None = None, output: str | os.PathLike = "ssrtruth-path",
             jump_pixels: float | None = None, video: bool = True, write_frames: bool = True, camera=None,
             mirror_floor: bool = False, glossy_samples: int | None = None, progress: bool = True,
             accumulate=None, shading: str = "direct", path_depth: int | None = None, billboards=None,
             billboard_resolution: int | None = None) -> PathResult:
    """Render, trace and score every frame of a camera path; write the frames and the path's files
    (``ssrtruth path``).

    Parameters
    ----------
    scene, view, size, camera, mirror_floor
        As :func:`ssrtruth.jobs.load_view`; the path starts at (orbit, dolly,
        pan) or ignores (keys) the view's camera.
    frames : int
        Frames of the path, 1 to :data:`~ssrtruth.temporal.camera_path.MAX_FRAMES`.
    orbit, dolly, pan, keys
        Exactly one: degrees about the vertical axis through ``about``
        (default: the centre ray's hit), metres forwards, degrees turned about
        the eye, or a keyframe file (:func:`~ssrtruth.temporal.camera_path.load_keyframes`; a
        ``.gltf``/``.glb`` file: its camera animation, :func:`~ssrtruth.temporal.gltf_camera.gltf_camera_path`).
    about : (3,) array_like, optional
        Orbit centre, world space; a centre inside geometry is warned about.
    methods, params, fallback, blend, blur, cubemap_size, probe, samples, mirror, shading, path_depth
        As :func:`ssrtruth.jobs.run` (the step budget ``params.max_steps`` is
        the distance dependence's parameter).
    glossy_samples : int, optional
        Lobe samples per rough reflective pixel of every frame's glossy truth,
        as :func:`ssrtruth.jobs.run` (1-4096; default where rough pixels are in view:
        :data:`ssrtruth.gt.glossy.DEFAULT_GLOSSY_SAMPLES`).
    jump_pixels : float, optional
        Hit jump threshold (default :data:`~ssrtruth.temporal.metrics.DEFAULT_JUMP_PIXELS`).
    video : bool
        Write the MP4 (GIF without an encoder).
    write_frames : bool
        Write each frame's EXRs (``bench path`` times without them).
    progress : bool
        A progress bar over the frames on stderr (tqdm, on terminals only).
    accumulate : AccumulationParams, optional
        Accumulate each method's stochastic trace over the frames
        (:mod:`ssrtruth.temporal.accumulate`; needs ``params.glossy ==
        "stochastic"``): frame ``t`` traces with the seed ``glossy_seed + t - 1``
        and the rows, summary, files and page get a ``<method>-accumulated``
        variant of every method. Default None: none.
    billboards, billboard_resolution
        As :func:`ssrtruth.jobs.render_directory`: the billboards of the BBR
        variants, captured once for the whole path after the cubemap (they face
        its probe, which the camera does not move) and written as the path's
        ``billboards.exr``.

    Returns
    -------
    PathResult
    """
    from .. import memory
    from ..atomic import OutputSet, prepare_output_dir
    from ..jobs import (_billboard_metadata, _check_billboards, _check_cubemap_size, _check_glossy_samples, _check_probe,
                        _check_resolve_options, _shading_options, has_rough_surfaces, load_view)
    from ..ssr_params import SSRParams
    from ..vocabulary import check_methods
    from .metrics import DEFAULT_JUMP_PIXELS

    # Every input is checked before the scene loads and before anything is written.
    kind = _choose_motion(orbit, dolly, pan, keys)
    frames = check_frames(frames)
    if kind == "orbit":
        orbit = _check_number("orbit", orbit)
    elif kind == "dolly":
        dolly = _check_number("dolly", dolly)
    elif kind == "pan":
        pan = _check_number("pan", pan)
    elif isinstance(keys, (str, os.PathLike)) and Path(keys).suffix.lower() in GLTF_SUFFIXES:
        keys = gltf_camera_path(keys, frames=frames)  # the file's camera animation, read before any work
    elif not isinstance(keys, tuple):
        keys = load_keyframes(keys)
    if about is not None:
        about = _check_point("about", about)
        if kind != "orbit":
            raise InputError.for_parameter("about", None, "applies to orbit paths only")
    methods = check_methods(methods)
    options = _shading_options(samples, shading, path_depth)
    glossy_samples = _check_glossy_samples(glossy_samples)
    _check_cubemap_size(cubemap_size)
    probe = _check_probe(probe)
    _check_resolve_options(fallback, blend, blur)
    jump_pixels = DEFAULT_JUMP_PIXELS if jump_pixels is None else _check_number("jump_pixels", jump_pixels,
                                                                                  positive=True)
    params = params or SSRParams()
    if not isinstance(params, SSRParams):
        raise InputError.for_parameter("params", params, "must be an SSRParams")
    if accumulate is not None:
        from .accumulate import AccumulationParams

        if not isinstance(accumulate, AccumulationParams):
            raise InputError.for_parameter("accumulate", accumulate, "must be an AccumulationParams")
        if params.glossy != "stochastic":
            raise InputError.for_parameter("accumulate", None, f"accumulates the stochastic glossy trace: give "
                                                               f"glossy stochastic (not {params.glossy!r})")
    prepare_output_dir(output, create=False)
    chosen = load_view(scene, view=view, size=size, camera=camera, mirror_floor=mirror_floor)
    billboard_names = _check_billboards(chosen, billboards, billboard_resolution, mirror=mirror)
    memory.check_memory("run", chosen.camera.width, chosen.camera.height, cubemap_size=cubemap_size,
                        methods=len(methods), perceptual=False, glossy=has_rough_surfaces(chosen, mirror))
    params.resolved(chosen.camera)
    camera_path = _build_path(kind, chosen, frames=frames, orbit=orbit, dolly=dolly, pan=pan, keys=keys,
                              about=about)
    base = _path_base_camera(chosen)
    # The SSR parameters that default from the far plane (max_distance, view_step) are fixed at frame 1's
    # values for the whole path, so a frame's far (its own clip to the scene) does not change the trace.
    from ..gt import camera_for

    first = camera_for(frame_scene(chosen.scene, camera_path.camera(0, base), size=chosen.camera.size), FRAME_VIEW,
                       chosen.camera.size)
    params = params.resolved(first)
    created = not Path(output).exists()
    directory = prepare_output_dir(output)
    try:
        count = len(camera_path) if write_frames else 0
        _check_frame_folders(directory, count)  # before any work: a folder in the way refuses the run now
        _remove_dead_staging(directory)
        staging = Path(tempfile.mkdtemp(prefix=f".path-staging.{os.getpid()}.", dir=directory))
        try:
            rows, timer, exposure, video_file, captured = _frames(
                chosen, camera_path, base, staging, methods=methods, params=params, mirror=mirror, fallback=fallback,
                blend=blend, blur=blur, cubemap_size=cubemap_size, probe=probe, options=options,
                glossy_samples=glossy_samples, jump_pixels=jump_pixels, video=video, write_frames=write_frames,
                progress=progress, accumulate=accumulate, billboards=billboard_names,
                billboard_resolution=billboard_resolution)
            from . import files
            from .accumulate import FRESH_FRAMES
            from .metrics import path_summary

            summary = path_summary(rows, distances_matter=camera_path.kind == "dolly")
            settings = {"scene": chosen.scene.name, "view": chosen.view, "size": list(chosen.camera.size),
                        "methods": methods, "params": params.to_dict(),
                        "params_note": "max_distance and view_step: frame 1's (its far plane), for every frame",
                        "fallback": fallback, "blend": blend, "blur": blur, "cubemap_size": cubemap_size,
                        "jump_pixels": jump_pixels, "glossy_samples": glossy_samples, "preview_exposure": exposure,
                        "fresh_frames": FRESH_FRAMES, "billboards": _billboard_metadata(captured),
                        "accumulate": None if accumulate is None else accumulate.to_dict()}
            if accumulate is not None:
                settings["accumulate"]["seeds"] = "glossy_seed + frame - 1"

            frames_in = _FrameMove(staging, directory, count)
            try:
                with OutputSet(directory, command="path", stale=list(PATH_FILES)) as out:
                    written = files.write_path_files(out, camera_path, rows, summary, settings, video=video_file,
                                                     cubemap=staging / "cubemap.exr",
                                                     billboards=staging / "billboards.exr",
                                                     frames_written=write_frames)
                    written += frames_in.move_in()
            except BaseException:
                frames_in.undo()  # the publish failed: the earlier path's frames back in place
                raise
            frames_in.remove_earlier()
            log.info(f"published {len(written)} outputs into {directory}")
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    except BaseException:
        if created and directory.is_dir() and not any(directory.iterdir()):
            directory.rmdir()  # this run made the folder and leaves nothing in it
        raise
    return PathResult(path=camera_path, rows=rows, summary=summary, directory=directory, written=written,
                      seconds=timer.seconds)


def _remove_dead_staging(directory: Path) -> None:
    """Remove the staging folders that killed ``path`` commands left (``.path-staging.<pid>.*`` of a pid
    that no longer runs)."""
    for folder in directory.glob(".path-staging.*"):
        parts = folder.name.split(".")
        pid = int(parts[2]) if len(parts) > 3 and parts[2].isdigit() else None
        if pid is None or pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
            log.info(f"removed {folder.name}, left by an interrupted path")
        except PermissionError:  # another user's live process
            pass


def _frame_name(index: int) -> str:
    return f"frame-{index + 1:04d}"


def _check_frame_folders(directory: Path, count: int) -> None:
    """Refuse a ``frame-NNNN`` among the first ``count`` that is not a frame of an earlier path (no
    ``frame.json``): it would block the frames' move at the end."""
    for index in range(count):
        final = directory / _frame_name(index)
        if final.exists() and not (final / "frame.json").is_file():
            raise InputError(f"{final}: exists and is not a frame of an earlier path; nothing was written")


class _FrameMove:
    """Move the staged frame folders into ``directory`` (an earlier path's set aside in the staging folder),
    undo it, or, once published, remove an earlier, longer path's frames past ``count`` (folders holding a
    ``frame.json``: ssrtruth's only)."""

    def __init__(self, staging: Path, directory: Path, count: int):
        self.staging, self.directory, self.count = staging, directory, count
        self.replaced = staging / "replaced"
        self.moved: list[Path] = []

    def move_in(self) -> list[Path]:
        _check_frame_folders(self.directory, self.count)  # again: something may have appeared since
        self.replaced.mkdir()
        for index in range(self.count):
            name = _frame_name(index)
            final = self.directory / name
            if final.exists():
                os.replace(final, self.replaced / name)
            os.replace(self.staging / name, final)
            self.moved.append(final)
        return list(self.moved)

    def undo(self) -> None:
        for final in reversed(self.moved):
            os.replace(final, self.staging / final.name)
            if (self.replaced / final.name).exists():
                os.replace(self.replaced / final.name, final)
        self.moved.clear()

    def remove_earlier(self) -> None:
        for earlier in sorted(self.directory.glob("frame-[0-9][0-9][0-9][0-9]")):
            if earlier not in self.moved and (earlier / "frame.json").is_file():
                shutil.rmtree(earlier)
                log.info(f"removed {earlier.name} of an earlier, longer path")


def _frames(chosen, camera_path: CameraPath, base, staging: Path, *, methods, params, mirror, fallback, blend, blur,
            cubemap_size, probe, options, glossy_samples, jump_pixels, video, write_frames, progress,
            accumulate=None, billboards=None, billboard_resolution=None):
    """Render, trace, score and stage every frame (cameras: ``base``'s size, near and far with the path's
    poses); returns (rows, timer, exposure, the staged video file or None, the billboards or None)."""
    from ..categories import truth_categories
    from ..classes import classify
    from ..exr import save_billboards, save_cubemap
    from ..fallback import bbr_fallback, fallback_layers, resolve_variants
    from ..gt import render_cubemap, render_views
    from ..jobs import _billboard_metadata, _capture_billboards
    from ..outputs import ground_truth_metadata
    from ..ssr import trace
    from . import files
    from .accumulate import accumulate as accumulate_frame
    from .accumulate import accumulated_name, advance_age
    from .metrics import FrameState, MethodFrame, first_frame_metrics, frame_metrics
    from .motion import Motion, motion_vectors

    timer = _Timer()
    size = chosen.camera.size
    log.info(f"rendering the cubemap ({cubemap_size}x{cubemap_size} x 6) once for the path")
    cubemap = render_cubemap(chosen.scene, probe=probe, resolution=cubemap_size, mirror=mirror, shading=options)
    # The billboards face the cubemap's probe, which the camera does not move: captured once, like the cubemap.
    # Their capture and each frame's lookup are a stage of their own ("billboards"), not the scoring's.
    began = time.perf_counter()
    captured = _capture_billboards(chosen, billboards, cubemap, billboard_resolution=billboard_resolution,
                                   mirror=mirror, options=options)
    timer.add("billboards", began)
    distances = camera_path.distances()
    rows = []
    writer = files.VideoWriter(staging) if video else None
    previous, exposure = None, None
    histories, age = {}, None  # accumulate: each method's History; every pixel's age
    frame_iter = range(len(camera_path))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(frame_iter, desc="path", unit="frame", disable=None, leave=False)
        frame_iter = bar
    log.info(f"{camera_path.kind} path: {len(camera_path)} frames at {size[0]}x{size[1]}, methods "
             f"{', '.join(methods)}")
    try:
        for index in frame_iter:
            start = time.perf_counter()
            frame_camera = camera_path.camera(index, base)
            scene = frame_scene(chosen.scene, frame_camera, size=size)
            try:
                gbuffer, truth = render_views(scene, view=FRAME_VIEW, size=size, mirror=mirror, shading=options,
                                              glossy_samples=glossy_samples, camera_as_input=True)
            except InputError as exc:
                raise InputError(f"frame {index + 1} of the path: {exc}") from None
            if params.thickness_mode == "backface" or params.layers == 2:  # the depth layers the trace reads
                from ..gt.layers import add_layers

                gbuffer = add_layers(scene, gbuffer, back_depth=params.thickness_mode == "backface",
                                     second_layer=params.layers == 2, mirror=mirror, shading=options,
                                     camera_as_input=True)
            start = timer.add("truth + G-buffer", start)
            # Accumulation needs a new seed every frame (a fixed one repeats the same noise).
            frame_params = params if accumulate is None else dataclasses.replace(
                params, glossy_seed=(params.glossy_seed + index) & 0xFFFFFFFF)
            # The renderer's own G-buffers, made just now: nothing for check_gbuffer to find.
            traces = {method: trace(gbuffer, method=method, params=frame_params, checked=True) for method in methods}
            start = timer.add("trace", start)
            motion = (Motion.none(*gbuffer.reflective.shape) if previous is None
                      else motion_vectors(gbuffer, previous.gbuffer))
            age = advance_age(age, None if previous is None else motion, gbuffer.valid)
            category = truth_categories(gbuffer, truth)
            state = FrameState.of(gbuffer, truth, category, age=age)
            cm, pccm = fallback_layers(gbuffer, cubemap)
            began = time.perf_counter()
            layers = (cm, pccm, bbr_fallback(gbuffer, cm, captured)[0])
            start += timer.add("billboards", began) - began
            resolved_all, alone, accumulated_traces = {}, None, {}
            for method, result in traces.items():
                resolved = resolve_variants(gbuffer, result, cubemap, blend_mode=blend, blur=blur, fallbacks=layers,
                                            alone=alone)
                alone = alone or resolved
                resolved_all[method] = resolved
                classes = classify(gbuffer, truth, result, categories=category)
                hit_world = gbuffer.camera.view_to_world(result.hit_position.astype(np.float64))
                hit_world[~result.hit] = 0.0
                state.methods[method] = MethodFrame(outcome=classes.outcome, code=classes.code, hit=result.hit,
                                                    hit_world=hit_world, composites=resolved.composite,
                                                    reflections=resolved.reflection)
                if accumulate is not None:
                    # The same trace's colours over the frames; its hits and classes are the frame's own.
                    began = time.perf_counter()
                    name = accumulated_name(method)
                    done = accumulate_frame(gbuffer, result, None if previous is None else motion,
                                            histories.get(method), params=accumulate)
                    histories[method] = done.history
                    accumulated_traces[name] = done.trace
                    mixed = resolve_variants(gbuffer, done.trace, cubemap, blend_mode=blend, blur=blur,
                                             fallbacks=layers, alone=alone)
                    resolved_all[name] = mixed
                    state.methods[name] = MethodFrame(outcome=classes.outcome, code=classes.code, hit=result.hit,
                                                      hit_world=hit_world, composites=mixed.composite,
                                                      reflections=mixed.reflection, accumulated_of=method,
                                                      accumulation=done)
                    spent = time.perf_counter() - began
                    timer.seconds["accumulate"] = timer.seconds.get("accumulate", 0.0) + spent
                    start += spent  # its own stage, not the scoring's
            distance = None if not np.isfinite(distances[index]) else float(distances[index])
            frame_time = float(camera_path.times[index])
            if previous is None:
                metrics = first_frame_metrics(state, frame=index + 1, time=frame_time, distance=distance)
            else:
                metrics = frame_metrics(state, previous, motion, frame=index + 1, time=frame_time,
                                        distance=distance, jump_pixels=jump_pixels)
            rows.extend(metrics.values())
            start = timer.add("score", start)
            if exposure is None:
                from ..images import auto_exposure

                exposure = float(auto_exposure(truth.composite, valid=gbuffer.valid))
            if write_frames:
                shading = {"samples": options.samples, "environment_lighting": chosen.scene.environment_lighting}
                if truth.has_glossy:  # as ssrtruth.jobs records it
                    from ..gt.glossy import DEFAULT_GLOSSY_SAMPLES

                    shading["glossy_samples"] = DEFAULT_GLOSSY_SAMPLES if glossy_samples is None else glossy_samples
                metadata = ground_truth_metadata(chosen.scene, chosen.view, mirror=mirror, truth=truth,
                                                 shading=shading)
                metadata["path"] = {"kind": camera_path.kind, "frame": index + 1, "frames": len(camera_path),
                                    "time": frame_time}
                metadata["billboards"] = _billboard_metadata(captured)
                files.write_frame(staging / _frame_name(index), gbuffer, truth, motion, traces, resolved_all,
                                  metadata=metadata, exposure=exposure, fallback=fallback,
                                  accumulated={name: (state.methods[name].accumulation, resolved_all[name])
                                               for name in accumulated_traces})
                if index == 0:
                    save_cubemap(staging / "cubemap.exr", cubemap, metadata=metadata, camera=gbuffer.camera,
                                 shape_names=gbuffer.shape_names)
                    if captured is not None:
                        save_billboards(staging / "billboards.exr", captured, metadata=metadata,
                                        camera=gbuffer.camera, shape_names=gbuffer.shape_names)
                start = timer.add("write frames", start)
            if video:
                writer.append(files.video_panel(truth, state, resolved_all, exposure=exposure, fallback=fallback))
                timer.add("video", start)
            previous = state
    finally:
        if bar is not None:
            bar.close()
        video_file = writer.close() if writer is not None else None
    return rows, timer, exposure, video_file, captured


def bench_path(*, scene: str = "atrium", size=(1280, 720), frames: int = 6) -> int:
    """Print seconds per frame of a warm path (scene loaded, imports and camera-independent kernels done):
    truth + G-buffer + trace of ``screen`` and ``view``, and the scoring, on an orbit of ``frames`` frames,
    against the target of 1 s per frame; nothing written.

    Two passes over one orbit: the first meets new cameras (an angle that changes from call to call), the
    second the same cameras again, so the difference is what compiling the kernels for each camera costs
    (the renderer and the marches bake the camera into their kernels; Dr.Jit caches them per camera).
    """
    from ..bench import _load_average, _machine

    degrees = 5.0 + (time.time_ns() // 1000 % 997) / 1e4  # new cameras on every call: no cached kernel fits
    with tempfile.TemporaryDirectory() as folder:
        common = dict(size=size, methods=("screen", "view"), video=False, write_frames=False, progress=False,
                      output=folder)
        run_path(scene, frames=2, orbit=degrees / 2, **common)  # warm-up: imports, kernels that keep no camera
        passes = {}
        for label in ("new cameras", "same cameras"):
            start = time.perf_counter()
            result = run_path(scene, frames=frames, orbit=degrees, **common)
            passes[label] = (time.perf_counter() - start, result.seconds)
    print(f"ssrtruth bench path: scene {scene}, {size[0]}x{size[1]}, an orbit of {frames} frames "
          f"({degrees:.4f} degrees), methods screen and view, warm process")
    print(f"machine              {_machine()}, load average {_load_average()}")
    for label, (total, seconds) in passes.items():
        compute = (seconds.get("truth + G-buffer", 0.0) + seconds.get("trace", 0.0)) / frames
        print(f"{label}: truth + G-buffer + trace {compute:.3f} s per frame   target <= 1 s: "
              f"{'met' if compute <= 1.0 else 'MISSED'}")
        for name, spent in seconds.items():
            print(f"  {name:<20s} {spent / frames:6.3f} s per frame")
        print(f"  whole path (scene load, cubemap, billboards, scoring; no files) {total:.2f} s")
    return 0
