"""The ``ssrtruth`` command line.

Every bad input ends in one line on stderr, ``ssrtruth: error: ...``, and exit
status 2; nothing is half-written.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

from .exceptions import BackendError, InputError

__all__ = ["main", "parse_size", "parse_vector"]


def parse_size(text: str) -> tuple[int, int]:
    """``"1280x720"`` -> ``(1280, 720)``."""
    from .camera import check_size

    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise InputError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 1280x720")
    return check_size(int(parts[0]), int(parts[1]), name="--size")


def parse_vector(text: str, *, name: str) -> tuple[float, float, float]:
    """``"1,2.5,-3"`` -> ``(1.0, 2.5, -3.0)``."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise InputError(f"{name} {text!r}: expected X,Y,Z")
    return values


def _max_steps(text: str):
    if text == "auto":
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or 'auto', got {text!r}") from None


def _announce_replacements(progress, directory, names) -> None:
    """Outputs replace earlier ones of the same name: say so, never silently."""
    from .outputs import existing_outputs

    existing = existing_outputs(directory, names)
    if existing:
        progress(f"replacing {len(existing)} earlier output(s) in {directory}: {', '.join(existing[:4])}"
                 + (" ..." if len(existing) > 4 else ""))


class _Progress:
    """Progress lines on stderr with the elapsed time."""

    def __init__(self, quiet: bool = False):
        self.start = time.perf_counter()
        self.quiet = quiet

    def __call__(self, message: str) -> None:
        if not self.quiet:
            print(f"[{time.perf_counter() - self.start:6.1f} s] {message}", file=sys.stderr, flush=True)


def _cmd_scenes(args) -> int:
    from .gt import bundled_scenes, default_scene_name, load_scene

    default = default_scene_name()
    for name, info in bundled_scenes().items():
        views = list(load_scene(name).views) if args.views else None
        marker = " (default)" if name == default else ""
        print(f"{name}{marker}: {info.description}")
        if views is not None:
            print(f"    views: {', '.join(views)} (default {info.default_view})")
    return 0


def _cmd_render(args) -> int:
    from . import backend
    from .gt import ShadingOptions, camera_for, load_scene, render
    from .outputs import GROUND_TRUTH_FILES, ground_truth_metadata, write_ground_truth

    progress = _Progress(args.quiet)
    size = parse_size(args.size) if args.size else None
    probe = parse_vector(args.probe, name="--probe") if args.probe else None
    from .atomic import prepare_output_dir

    prepare_output_dir(args.output, create=False)  # fail before the long work, not after
    if not 1 <= args.cubemap_size <= 4096:
        raise InputError(f"--cubemap-size {args.cubemap_size}: must be an integer between 1 and 4096")
    if args.scene is None:
        from .gt import default_scene_name

        args.scene = default_scene_name()
    progress(f"loading scene {args.scene}")
    scene = load_scene(args.scene, camera=_camera_choice(args), mirror_floor=args.mirror_floor)
    for line in scene.defaults:
        progress(f"default {line}")
    view = args.view or scene.default_view
    scene.sensor(view)
    camera = camera_for(scene, view, size)
    progress(f"variant {backend.variant()}, view {view!r}, {camera.width}x{camera.height}")
    shading = ShadingOptions(samples=args.samples)
    gbuffer, truth, cubemap = render(scene, view=view, size=size, mirror=args.mirror, probe=probe,
                                     cubemap_size=args.cubemap_size, shading=shading, progress=progress)
    progress(f"writing {args.output}")
    metadata = ground_truth_metadata(scene, view, mirror=args.mirror, truth=truth,
                                     shading={"samples": args.samples,
                                              "environment_lighting": scene.environment_lighting})
    _announce_replacements(progress, args.output, GROUND_TRUTH_FILES)
    written = write_ground_truth(args.output, gbuffer, truth, cubemap, metadata=metadata)
    reflective = int(gbuffer.reflective.sum())
    escaped = int((gbuffer.reflective & ~truth.hit).sum())
    progress(f"done: {reflective} reflective pixels, {escaped} escaped; wrote {len(written)} files")
    for path in written:
        print(path)
    return 0


def _cmd_trace(args) -> int:
    from pathlib import Path

    from . import exr
    from .fallback import resolve_variants
    from .outputs import trace_files, write_trace
    from .ssr import trace
    from .ssr_params import SSRParams

    progress = _Progress(args.quiet)
    directory = Path(args.directory)
    if not directory.is_dir():
        raise InputError(f"DIR {directory}: not a directory (expected the output of `ssrtruth render`)")
    params = SSRParams(max_steps=args.max_steps, binary_steps=args.binary_steps, thickness=args.thickness,
                       view_step=args.view_step, max_distance=args.max_distance, depth=args.depth,
                       edge_fade=args.edge_fade)
    if not (math.isfinite(args.blur) and args.blur >= 0):
        raise InputError(f"--blur {args.blur}: must be a finite number >= 0")
    progress(f"reading {directory}")
    gbuffer, meta = exr.load_gbuffer(directory / "gbuffer.exr")
    cubemap, cube_meta = exr.load_cubemap(directory / "cubemap.exr")
    for key in ("scene", "view"):
        if meta.get(key) != cube_meta.get(key):
            raise InputError(f"{directory / 'cubemap.exr'}: {key} {cube_meta.get(key)!r} differs from "
                             f"gbuffer.exr's {meta.get(key)!r}")
    progress(f"tracing {int(gbuffer.reflective.sum())} reflective pixels with method {args.method!r}")
    result = trace(gbuffer, method=args.method, params=params)
    progress(f"{int(result.hit.sum())} hits, {result.steps[gbuffer.reflective].mean():.1f} steps per ray, "
             f"{result.seconds:.2f} s")
    resolved = resolve_variants(gbuffer, result, cubemap, blend_mode=args.blend, blur=args.blur)
    metadata = {key: meta[key] for key in ("scene", "scene_file", "view", "mirror", "preview_exposure") if key in meta}
    metadata.update(blend=args.blend, blur=args.blur)
    _announce_replacements(progress, directory, trace_files(args.method))
    written = write_trace(directory, gbuffer, result, resolved, fallback=args.fallback, metadata=metadata)
    for path in written:
        print(path)
    return 0


def _methods(text: str) -> list[str]:
    from .ssr_params import METHODS

    methods = [m.strip() for m in text.split(",") if m.strip()]
    for method in methods:
        if method not in METHODS:
            raise InputError(f"--method {method!r}: unknown SSR method (choose {', '.join(METHODS)})")
    if not methods:
        raise InputError(f"--method {text!r}: give at least one method")
    return methods


def _cmd_compare(args) -> int:
    from .pipeline import compare_directory

    progress = _Progress(args.quiet)
    methods = _methods(args.method) if args.method else None
    html, report = compare_directory(args.directory, methods, progress=progress, perceptual=not args.fast)
    _print_summary(report)
    print(html)
    return 0


def _print_summary(report: dict) -> None:
    for method, metrics in report["methods"].items():
        correct = metrics["correct_share_of_visible"]
        print(f"{method}: correct on {correct:.1%} of visible pixels, wrong hits on {metrics['wrong_share']:.1%} "
              f"of reflective pixels, {metrics['steps']['mean']:.0f} steps per ray"
              if correct is not None else f"{method}: no visible pixels", file=sys.stderr)


def _cmd_run(args) -> int:
    from .pipeline import DEFAULT_OUTPUT, run

    progress = _Progress(args.quiet)
    size = parse_size(args.size) if args.size else None
    html, report = run(args.scene, view=args.view, size=size, methods=_methods(args.method), mirror=args.mirror,
                       output=args.output or DEFAULT_OUTPUT, progress=progress, perceptual=not args.fast,
                       camera=_camera_choice(args), mirror_floor=args.mirror_floor, gbuffer_source=args.gbuffer,
                       depth_bits=args.depth_bits)
    _print_summary(report)
    print(f"report: {html}")
    return 0


def _print_raster_timings(result) -> None:
    summary = result.summary()
    print(f"renderer: {result.renderer}; timed with {result.clock}; {result.frames} frames at "
          f"{result.gbuffer.camera.width}x{result.gbuffer.camera.height}, {result.depth_bits}-bit depth")
    print(f"{'pass':<20}{'median ms':>12}{'p90 ms':>12}")
    for name, figures in summary["passes"].items():
        print(f"{name:<20}{figures['median_ms']:>12.2f}{figures['p90_ms']:>12.2f}")
    for method, figures in summary["frames"].items():
        print(f"frame ({method}): {figures['frame_ms']:.2f} ms, {figures['fps']:.2f} frames per second")
    if result.shadows:
        print(f"shadow maps: {result.shadow_map_ms:.2f} ms, once per scene (static lights; not in the frame time)")


def _cmd_raster(args) -> int:
    from .atomic import prepare_output_dir
    from .gt import load_scene
    from .outputs import ground_truth_metadata, raster_files, write_raster
    from .raster.pipeline import pipeline
    from .ssr_params import SSRParams

    progress = _Progress(args.quiet)
    size = parse_size(args.size) if args.size else None
    methods = _methods(args.method)
    prepare_output_dir(args.output, create=False)
    if args.scene is None:
        from .gt import default_scene_name

        args.scene = default_scene_name()
    progress(f"loading scene {args.scene}")
    scene = load_scene(args.scene, camera=_camera_choice(args), mirror_floor=args.mirror_floor)
    view = args.view or scene.default_view
    scene.sensor(view)
    progress(f"rasterizing view {view!r}: {args.frames} frames, methods {', '.join(methods)}")
    result = pipeline(scene, view, size, methods=methods, params=SSRParams(), depth_bits=args.depth_bits,
                      frames=args.frames, variant=args.variant, mirror=args.mirror, cubemap_size=args.cubemap_size,
                      shadows=args.shadows)
    for line in result.warnings:
        progress(line)
    _announce_replacements(progress, args.output, raster_files(methods))
    written = write_raster(args.output, result, metadata=ground_truth_metadata(scene, view, mirror=args.mirror))
    _print_raster_timings(result)
    for path in written:
        print(path)
    return 0


def _cmd_bench(args) -> int:
    from . import bench

    args.size_default = args.size is None
    args.size = args.size or "1920x1080"
    if args.what == "gt":
        return bench.bench_gt(scene=args.scene, size=parse_size(args.size), cubemap_size=args.cubemap_size,
                              repeat=args.repeat)
    if args.what == "ssr":
        return bench.bench_ssr(scene=args.scene, size=parse_size(args.size), repeat=args.repeat)
    if args.what == "raster":
        scenes = ("atrium", "table-room") if args.scene == "atrium" else (args.scene,)
        return bench.bench_raster(scenes=scenes, size=parse_size(args.size), frames=args.repeat)
    if args.what == "scenes":
        return bench.bench_scenes(path=None if args.scene == "atrium" else args.scene, size=parse_size(args.size))
    return bench.bench_run(scene=None if args.scene == "atrium" and args.size_default else args.scene,
                           size=parse_size(args.size if not args.size_default else "1280x720"),
                           repeat=min(args.repeat, 3))


def _scene_options(p) -> None:
    """SCENE, view, size, methods, mirrors and the mesh-file options (run and raster)."""
    p.add_argument("scene", nargs="?",
                   help="bundled scene, Mitsuba XML or mesh file (default: the default bundled scene)")
    p.add_argument("--view")
    p.add_argument("--size", help="WIDTHxHEIGHT")
    p.add_argument("--method", default="screen,view", help="comma-separated SSR methods (default screen,view)")
    p.add_argument("--mirror", nargs="+", metavar="ID_OR_GLOB")
    _mesh_options(p)


def _mesh_options(p) -> None:
    p.add_argument("--mirror-floor", action="store_true",
                   help="mesh files: the largest floor becomes a perfect mirror (one is added if there is none)")
    p.add_argument("--look-from", metavar="X,Y,Z", help="mesh files: camera position (default: framing the bounds)")
    p.add_argument("--look-at", metavar="X,Y,Z", help="mesh files: camera target (default: the bounds' centre)")
    p.add_argument("--fov", type=float, help="mesh files: vertical field of view in degrees (default 45)")


def _camera_choice(args):
    from .gt.meshes import CameraChoice

    if not (args.look_from or args.look_at or args.fov is not None):
        return None
    if args.fov is not None and not 0 < args.fov < 180:
        raise InputError(f"--fov {args.fov}: must be between 0 and 180 degrees")
    return CameraChoice(look_from=parse_vector(args.look_from, name="--look-from") if args.look_from else None,
                        look_at=parse_vector(args.look_at, name="--look-at") if args.look_at else None,
                        fov=args.fov)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (``ssrtruth: error: ...``), exit status 2."""

    def error(self, message):
        command = self.prog.split()[-1] + ": " if " " in self.prog else ""
        self.exit(2, f"ssrtruth: error: {command}{message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ssrtruth", description="Ray-traced ground truth for screen-space "
                                     "reflections: where and why SSR fails.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("scenes", help="list the bundled scenes")
    p.add_argument("--no-views", dest="views", action="store_false", help="do not load scenes to list views")
    p.set_defaults(func=_cmd_scenes)

    p = sub.add_parser("render", help="render G-buffer, mirror truth and cubemap of a view")
    p.add_argument("scene", nargs="?", help="bundled scene name (see `ssrtruth scenes`) or Mitsuba XML file "
                   "(default: the default bundled scene)")
    p.add_argument("--view", help="sensor id (default: the scene's default view)")
    p.add_argument("--size", help="WIDTHxHEIGHT (default: the sensor's film size)")
    p.add_argument("--mirror", nargs="+", metavar="ID_OR_GLOB", help="make these shapes perfect mirrors")
    _mesh_options(p)
    p.add_argument("--cubemap-size", type=int, default=256, help="cubemap face size in texels (default 256)")
    p.add_argument("--probe", help="cubemap probe X,Y,Z in world space (default: above the reflective surfaces)")
    p.add_argument("--samples", type=int, default=16,
                   help="Monte Carlo samples for area lights and lighting environments (default 16)")
    p.add_argument("-o", "--output", required=True, help="output directory")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_cmd_render)

    from .ssr_params import SSRParams, METHODS, DEPTH_MODES

    defaults = SSRParams()
    p = sub.add_parser("trace", help="trace a render's G-buffer with an SSR method")
    p.add_argument("directory", help="output directory of `ssrtruth render`")
    p.add_argument("--method", choices=METHODS, default="screen")
    p.add_argument("--max-steps", type=_max_steps, default=defaults.max_steps,
                   help=f"march steps per ray (default {defaults.max_steps}; 'auto': max(W, H), the thesis's budget)")
    p.add_argument("--binary-steps", type=int, default=defaults.binary_steps, help="refinement steps")
    p.add_argument("--thickness", type=float, default=defaults.thickness,
                   help="accepted depth difference, metres (window depth with --depth ndc)")
    p.add_argument("--view-step", type=float, help="view-method step in metres (default far / 256)")
    p.add_argument("--max-distance", type=float, help="longest ray in metres (default: far)")
    p.add_argument("--depth", choices=DEPTH_MODES, default=defaults.depth, help="depth comparison")
    p.add_argument("--edge-fade", type=float, default=defaults.edge_fade,
                   help="screen-edge fade width, fraction of min(W, H)")
    p.add_argument("--fallback", choices=("none", "cm", "pccm"), default="pccm",
                   help="what the reflection layer falls back to (composites of every variant are written)")
    p.add_argument("--blend", choices=("add", "binary", "fade"), default="fade")
    p.add_argument("--blur", type=float, default=0.0, help="distance blur, pixels per metre of ray (0: off)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_cmd_trace)

    p = sub.add_parser("compare", help="classify SSR's failures against the truth and write the report")
    p.add_argument("directory", help="output directory of `ssrtruth render` and `ssrtruth trace`")
    p.add_argument("--method", help="comma-separated methods (default: every ssr-<method>.exr found)")
    p.add_argument("--fast", action="store_true", help="skip SSIM and FLIP, the slowest metrics")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("run", help="render, trace, compare and report in one go")
    _scene_options(p)
    p.add_argument("-o", "--output", help="output directory (default ./ssrtruth-out)")
    p.add_argument("--fast", action="store_true", help="skip SSIM and FLIP, the slowest metrics")
    p.add_argument("--gbuffer", choices=("mitsuba", "raster"), default="mitsuba",
                   help="G-buffer SSR traces: Mitsuba's exact one (default) or the moderngl rasterizer's")
    p.add_argument("--depth-bits", type=int, choices=(16, 24, 32), default=24,
                   help="with --gbuffer raster: depth-buffer precision (default 24)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("raster", help="run the moderngl pipeline (G-buffer, GLSL SSR, composite) and time its passes")
    _scene_options(p)
    p.add_argument("--frames", type=int, default=10, help="frames rendered and timed (default 10)")
    p.add_argument("--depth-bits", type=int, choices=(16, 24, 32), default=24,
                   help="depth-buffer precision: 16, 24 or 32 (float) bits (default 24)")
    p.add_argument("--variant", default="ssr+pccm", choices=("ssr", "ssr+cm", "ssr+pccm", "cm", "pccm"),
                   help="what the composite shows (default ssr+pccm)")
    p.add_argument("--cubemap-size", type=int, default=128, help="fallback cubemap face size (default 128)")
    p.add_argument("--no-shadows", dest="shadows", action="store_false",
                   help="shade the G-buffer without shadow maps")
    p.add_argument("-o", "--output", required=True, help="output directory")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=_cmd_raster)

    p = sub.add_parser("bench", help="print benchmark figures")
    p.add_argument("what", choices=["gt", "ssr", "run", "scenes", "raster"],
                   help="gt: G-buffer + truth + cubemap; ssr: the SSR kernels; run: the whole `ssrtruth run`; "
                        "scenes: a large mesh file (default the conference room of ../shared/assets)")
    p.add_argument("--scene", default="atrium", help="default atrium (run: the default bundled scene)")
    p.add_argument("--size", help="default 1920x1080 (run: 1280x720)")
    p.add_argument("--cubemap-size", type=int, default=256)
    p.add_argument("--repeat", type=int, default=5, help="warm runs (median reported)")
    p.set_defaults(func=_cmd_bench)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings (a missing texture, dropped faces) as one line, without source locations."""
    print(f"ssrtruth: warning: {message}", file=file or sys.stderr)


def main(argv: list[str] | None = None) -> int:
    import warnings

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage errors (one line, status 2) and --help (status 0)
        return int(exc.code or 0)
    shown = warnings.showwarning
    warnings.showwarning = _one_line_warning
    try:
        return int(args.func(args) or 0)
    except (InputError, BackendError) as exc:
        print(f"ssrtruth: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # disk full, permissions: still one line
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"ssrtruth: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ssrtruth: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = shown


if __name__ == "__main__":
    sys.exit(main())
