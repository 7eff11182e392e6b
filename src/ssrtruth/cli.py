"""The ``ssrtruth`` command line.

Every bad input ends in one line on stderr, ``ssrtruth: error: ...``, and exit
status 2; nothing is half-written.
"""

from __future__ import annotations

import argparse
import logging
import math
import re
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


def _size(args):
    return parse_size(args.size) if args.size else None


def parse_vector(text: str, *, name: str) -> tuple[float, float, float]:
    """``"1,2.5,-3"`` -> ``(1.0, 2.5, -3.0)``."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise InputError(f"{name} {text!r}: expected X,Y,Z, three finite numbers")
    return values


def _max_steps(text: str):
    if text == "auto":
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or 'auto', got {text!r}") from None


class _ElapsedFormatter(logging.Formatter):
    """Progress lines with the seconds since the command started."""

    def __init__(self):
        super().__init__()
        self.start = time.perf_counter()

    def format(self, record) -> str:
        if record.levelno >= logging.WARNING:  # a warning reads as the CLI's other warnings
            return f"ssrtruth: warning: {record.getMessage()}"
        return f"[{time.perf_counter() - self.start:6.1f} s] {record.getMessage()}"


def _log_progress(quiet: bool) -> logging.Handler:
    """Send the ``ssrtruth`` logger's progress lines to stderr (none with ``-q``)."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_ElapsedFormatter())
    logger = logging.getLogger("ssrtruth")
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING if quiet else logging.INFO)
    logger.propagate = False
    return handler


def _cmd_scenes(args) -> int:
    from .gt import bundled_scenes, default_scene_name, load_scene, scene_shapes

    if args.scene is None:
        if args.mirror or args.mirror_floor:
            raise InputError(f"{'--mirror' if args.mirror else '--mirror-floor'}: needs a SCENE to list the shapes of")
        default = default_scene_name()
        for name, info in bundled_scenes().items():
            views = list(load_scene(name).views) if args.views else None
            marker = " (default)" if name == default else ""
            print(f"{name}{marker}: {info.description}")
            if views is not None:
                print(f"    views: {', '.join(views)} (default {info.default_view})")
        return 0
    scene = load_scene(args.scene, mirror_floor=args.mirror_floor)
    rows = scene_shapes(scene, mirror=args.mirror)
    triangles = sum(row.triangles or 0 for row in rows)
    views = ", ".join(f"{v} (default)" if v == scene.default_view else v for v in scene.views)
    print(f"{scene.name} ({scene.source}): {len(rows)} shapes, {triangles:,} triangles; views: {views}")
    table = [("shape", "material", "triangles", "area", "reflective")]
    for row in rows:
        reflective = "no"
        if row.reflective:
            reflective = f"yes, roughness {row.roughness:.3g}"
            if row.source == "mirror override":
                reflective += " (mirror override)"
        table.append((row.name, row.material or f"({row.bsdf})",
                      f"{row.triangles:,}" if row.triangles is not None else row.kind, f"{row.area:.4g}", reflective))
    widths = [max(len(line[k]) for line in table) for k in range(4)]
    for line in table:
        print(f"{line[0]:<{widths[0]}}  {line[1]:<{widths[1]}}  {line[2]:>{widths[2]}}  {line[3]:>{widths[3]}}  "
              f"{line[4]}".rstrip())
    for line in scene.defaults:
        if line.startswith(("floor:", "mirror:")):
            print(line)
    return 0


def _print_paths(paths) -> int:
    for path in paths:
        print(path)
    return 0


def _cmd_render(args) -> int:
    from .jobs import render_directory

    rendered = render_directory(args.output, args.scene, view=args.view, size=_size(args), mirror=args.mirror,
                                probe=_probe(args), cubemap_size=args.cubemap_size, samples=args.samples,
                                camera=_camera_choice(args), mirror_floor=args.mirror_floor,
                                glossy_samples=args.glossy_samples, layers=args.layers,
                                billboards=args.billboards, billboard_resolution=args.billboard_resolution,
                                shading=args.shading, path_depth=args.path_depth)
    return _print_paths(rendered.written)


def _probe(args):
    return parse_vector(args.probe, name="--probe") if args.probe else None


def _ssr_params(args):
    """The SSRParams of the options :func:`_ssr_options` added (validated there: a bad one names its flag)."""
    from .ssr_params import SSRParams

    return SSRParams(max_steps=args.max_steps, binary_steps=args.binary_steps, thickness=args.thickness,
                     view_step=args.view_step, max_distance=args.max_distance, depth=args.depth,
                     edge_fade=args.edge_fade, stride=args.stride, jitter=args.jitter, hiz_levels=args.hiz_levels,
                     linear_steps=args.linear_steps, linear_exponent=args.linear_exponent,
                     bisection_steps=args.bisection_steps, use_secant=args.use_secant,
                     linear_jitter=args.linear_jitter, glossy=args.glossy, glossy_rays=args.rays,
                     roughness_cutoff=args.roughness_cutoff, glossy_seed=args.glossy_seed,
                     thickness_mode=args.thickness_mode, layers=args.layers)


def _cmd_export(args) -> int:
    from .export import export_directory

    return _print_paths(export_directory(args.directory, args.output, convention=args.convention, depth=args.depth,
                                         normals=args.normals))


def _cmd_trace(args) -> int:
    from .jobs import trace_directory

    return _print_paths(trace_directory(args.directory, method=args.method, params=_ssr_params(args),
                                        fallback=args.fallback, blend=args.blend, blur=args.blur))


def _cmd_compare(args) -> int:
    from .jobs import compare_directory

    imports = {}
    if args.ssr:
        from .external import parse_result_option

        for text in args.ssr:
            name, path = parse_result_option(text)
            if name in imports:
                raise InputError.for_parameter("ssr", text, f"the name {name} is given twice")
            imports[name] = path
    html, report = compare_directory(args.directory, args.method, imports=imports, convention=args.convention,
                                     depth_kind=args.ssr_depth, normal_space=args.ssr_normals,
                                     perceptual=not args.fast)
    _print_summary(report)
    _print_warnings(report)
    print(html)
    return 0


def _print_warnings(report) -> None:
    """The report's warnings (settings that bind), one ``ssrtruth: warning:`` line each on stderr."""
    for line in report.warnings:
        _one_line_warning(line, UserWarning, "", 0)


def _print_summary(report) -> None:
    for method, metrics in report.methods.items():
        correct = metrics.correct_share_of_visible
        print(f"{method}: correct on {correct:.1%} of visible pixels, wrong hits on {metrics.wrong_share:.1%} "
              f"of reflective pixels" + (f", {metrics.steps.mean:.0f} steps per ray" if metrics.steps else "")
              if correct is not None else f"{method}: no visible pixels", file=sys.stderr)


def _cmd_run(args) -> int:
    from .jobs import DEFAULT_OUTPUT, run

    output = DEFAULT_OUTPUT if args.output is None else args.output  # -o '' is refused, not the default
    html, report = run(args.scene, view=args.view, size=_size(args), methods=args.method, mirror=args.mirror,
                       output=output, perceptual=not args.fast, camera=_camera_choice(args),
                       mirror_floor=args.mirror_floor, gbuffer_source=args.gbuffer, depth_bits=args.depth_bits,
                       samples=args.samples, params=_ssr_params(args), fallback=args.fallback, blend=args.blend,
                       blur=args.blur, cubemap_size=args.cubemap_size, probe=_probe(args),
                       glossy_samples=args.glossy_samples, billboards=args.billboards,
                       billboard_resolution=args.billboard_resolution, shading=args.shading,
                       path_depth=args.path_depth)
    _print_summary(report)
    _print_warnings(report)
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
    from .jobs import raster

    params = _ssr_params(args)  # thickness_mode / layers: the pipeline renders the depth layers they read
    result, written = raster(args.output, args.scene, view=args.view, size=_size(args), methods=args.method,
                             depth_bits=args.depth_bits, frames=args.frames, variant=args.variant,
                             mirror=args.mirror, cubemap_size=args.cubemap_size, shadows=args.shadows,
                             camera=_camera_choice(args), mirror_floor=args.mirror_floor, shader=args.shader,
                             shader_name=args.shader_name, params=params, blur=args.blur,
                             billboards=args.billboards, billboard_resolution=args.billboard_resolution)
    _print_raster_timings(result)
    return _print_paths(written)


def _cmd_sweep(args) -> int:
    from .sweep import run_sweep

    result = run_sweep(args.spec, args.output, workers=args.workers, ray_address=args.ray, resume=args.resume,
                       quiet=args.quiet)
    summary = result.summary
    print(f"{summary['ok']} of {summary['cases']} cases ok ({summary['skipped']} kept from before), "
          f"{summary['failed']} failed; {summary['truths_rendered']} truths rendered, {summary['truths_cached']} "
          f"cached", file=sys.stderr)
    groups = {}
    for failure in summary["failures"]:  # one line per view and error, not per case
        groups.setdefault((failure["view"], failure["error"]), []).append(failure["method"])
    for (view, error), methods in groups.items():
        print(f"ssrtruth: warning: {len(methods)} case(s) of {view} failed ({', '.join(sorted(set(methods)))}): "
              f"{error}", file=sys.stderr)
    _print_paths(result.written)
    return 1 if summary["failed"] else 0


def _cmd_sweep_report(args) -> int:
    from .sweep import write_sweep_report

    return _print_paths([write_sweep_report(args.directory)])


def _accumulation(args):
    """``path``'s accumulation parameters (None without ``--accumulate``; its options alone are refused)."""
    from .temporal.accumulate import AccumulationParams

    given = {"alpha": args.accumulate_alpha, "depth_relative": args.accumulate_depth}
    if not args.accumulate:
        extra = [flag for flag, value in (("--accumulate-alpha", given["alpha"]),
                                          ("--accumulate-depth", given["depth_relative"]),
                                          ("--accumulate-clamp", args.accumulate_clamp or None)) if value is not None]
        if extra:
            raise InputError(f"{extra[0]}: applies with --accumulate only")
        return None
    return AccumulationParams(**{k: v for k, v in given.items() if v is not None}, clamp=args.accumulate_clamp)


def _cmd_path(args) -> int:
    from .temporal.job import run_path

    result = run_path(args.scene, frames=args.frames, orbit=args.orbit, dolly=args.dolly, pan=args.pan,
                      keys=args.keys, about=parse_vector(args.about, name="--about") if args.about else None,
                      view=args.view, size=_size(args), methods=args.method, params=_ssr_params(args),
                      mirror=args.mirror, fallback=args.fallback, blend=args.blend, blur=args.blur,
                      cubemap_size=args.cubemap_size, probe=_probe(args), samples=args.samples,
                      glossy_samples=args.glossy_samples, output=args.output,
                      jump_pixels=args.jump_pixels, video=args.video, camera=_camera_choice(args),
                      mirror_floor=args.mirror_floor, progress=not args.quiet,
                      accumulate=_accumulation(args), shading=args.shading, path_depth=args.path_depth,
                      billboards=args.billboards, billboard_resolution=args.billboard_resolution)
    for method, entry in result.summary.items():
        shown = {key: "-" if entry[key] is None else f"{entry[key]:.2%}"
                 for key in ("flip_rate", "steady_flip_rate", "hit_jump_rate")}
        print(f"{method}: outcome flip rate {shown['flip_rate']} ({shown['steady_flip_rate']} where the truth's "
              f"category stayed), hit jump rate {shown['hit_jump_rate']} over {len(result.path)} frames",
              file=sys.stderr)
        if entry.get("accumulated_of"):
            from .vocabulary import variant_with_fallback

            variant = variant_with_fallback(args.fallback).name
            ratio = entry["error_ratio"].get(variant)
            temporal = entry["temporal_error_ratio"].get(variant)
            print(f"{method}: reflection error {'-' if ratio is None else f'{ratio:.3f}'} and temporal error "
                  f"{'-' if temporal is None else f'{temporal:.3f}'} times {entry['accumulated_of']}'s ({variant}), "
                  f"history reset on {entry['history_reset_rate'] or 0:.2%} of the pixels", file=sys.stderr)
    print(result.directory / "path.html")
    return 0


def _cmd_bench(args) -> int:
    from .bench import bench

    return bench(args.what, scene=args.scene, size=_size(args), cubemap_size=args.cubemap_size, repeat=args.repeat)


def _scene_options(p) -> None:
    """SCENE, view, size, methods, mirrors and the mesh-file options (run and raster)."""
    from .vocabulary import METHOD_NAMES

    p.add_argument("scene", nargs="?",
                   help="bundled scene, Mitsuba XML or mesh file (default: the default bundled scene)")
    _view_options(p)
    p.add_argument("--method", default="screen,view",
                   help=f"comma-separated SSR methods of {', '.join(METHOD_NAMES)} (default screen,view)")
    _mirror_option(p)
    _mesh_options(p)


def _view_options(p) -> None:
    """--view and --size (render, run, raster)."""
    p.add_argument("--view", help="sensor id (default: the scene's default view)")
    p.add_argument("--size", metavar="WIDTHxHEIGHT", help="image size, e.g. 1280x720 (default: the sensor's film "
                                                          "size; the vertical field of view is kept)")


def _mirror_option(p) -> None:
    p.add_argument("--mirror", nargs="+", metavar="ID_OR_GLOB",
                   help="make these shapes (ids or fnmatch globs) perfect mirrors (default: none; reflective "
                        "surfaces come from the materials)")


def _cubemap_options(p, *, size: int = 256) -> None:
    """The fallback cubemap's size and probe (render and run; raster has only the size)."""
    p.add_argument("--cubemap-size", type=int, default=size, metavar="N",
                   help="cubemap face size in texels (default %(default)s)")
    p.add_argument("--probe", metavar="X,Y,Z",
                   help="cubemap probe in world space (default: above the reflective surfaces, halfway to the "
                        "scene's bounds)")


def _billboard_options(p) -> None:
    """The billboards of the BBR variants (render, run, path, and raster's --variant ssr+bbr|bbr)."""
    p.add_argument("--billboards", action="append", metavar="SHAPE_OR_GLOB",
                   help="shapes (ids or fnmatch globs, repeatable or comma-separated) captured as billboards for "
                        "the BBR variants; 'none' for none (default: up to 8 non-reflective, not room-sized shapes "
                        "near the reflective ones, the largest seen from the probe first)")
    p.add_argument("--billboard-resolution", type=int, metavar="N",
                   help="texels along each side of a billboard, 1-2048 (default 128, or the view's longer side "
                        "where smaller)")


def _ssr_options(p) -> None:
    """The SSR march's parameters (trace and run); :class:`SSRParams` owns the defaults."""
    from .ssr_params import DEPTH_MODES, SSRParams

    defaults = SSRParams()
    p.add_argument("--max-steps", type=_max_steps, default=defaults.max_steps, metavar="N|auto",
                   help="march steps per ray (default auto: max(W, H), the thesis's budget, which never ends a "
                        "screen-space ray on screen)")
    p.add_argument("--binary-steps", type=int, default=defaults.binary_steps, metavar="N",
                   help="refinement steps once the ray is behind the depth buffer (default %(default)s)")
    p.add_argument("--thickness", type=float, default=defaults.thickness, metavar="T",
                   help="accepted depth difference, metres (window depth with --depth ndc) (default %(default)s)")
    p.add_argument("--view-step", type=float, metavar="S", help="view-method step in metres (default far / 256)")
    p.add_argument("--max-distance", type=float, metavar="D", help="longest ray in metres (default: far)")
    p.add_argument("--depth", choices=DEPTH_MODES, default=defaults.depth,
                   help="depth comparison: linear depth or window depth (default %(default)s)")
    p.add_argument("--edge-fade", type=float, default=defaults.edge_fade, metavar="F",
                   help="screen-edge fade width, fraction of min(W, H) (default %(default)s)")
    p.add_argument("--stride", type=float, default=defaults.stride, metavar="PX",
                   help="dda: pixels per step along the ray's major screen axis, >= 1 (default %(default)s)")
    p.add_argument("--jitter", type=float, default=defaults.jitter, metavar="F",
                   help="dda: largest per-pixel sample offset, a fraction of a stride in [0, 1], on a 4x4 "
                        "ordered-dither pattern (default %(default)s)")
    p.add_argument("--hiz-levels", type=int, default=defaults.hiz_levels, metavar="N",
                   help="hiz: min-depth pyramid levels (default: all, 1 + ceil(log2(max(W, H))))")
    p.add_argument("--linear-steps", type=int, default=defaults.linear_steps, metavar="N",
                   help="linear: linear steps over the whole ray (default %(default)s, Bevy's)")
    p.add_argument("--linear-exponent", type=float, default=defaults.linear_exponent, metavar="E",
                   help="linear: step n at ((n + jitter) / N) ** E of the ray (default %(default)s)")
    p.add_argument("--bisection-steps", type=int, default=defaults.bisection_steps, metavar="N",
                   help="linear: bisection steps after the crossing (default %(default)s, Bevy's)")
    p.add_argument("--use-secant", action=argparse.BooleanOptionalAction, default=defaults.use_secant,
                   help="linear: one secant step after the bisection (default on)")
    p.add_argument("--linear-jitter", action=argparse.BooleanOptionalAction, default=defaults.linear_jitter,
                   help="linear: Bevy's per-pixel jitter of the first step, frame 0 (default on)")
    from .ssr_params import GLOSSY_MODES

    p.add_argument("--glossy", choices=GLOSSY_MODES, default=defaults.glossy,
                   help="on rough pixels (roughness > 0): none (the mirror ray), blur (the distance blur, "
                        "needs --blur), mip (colour from a pyramid at the cone's footprint) or stochastic "
                        "(--rays GGX visible-normal rays) (default %(default)s)")
    p.add_argument("--rays", type=int, default=defaults.glossy_rays, metavar="K",
                   help="--glossy stochastic: rays per rough pixel, 1-64 (default %(default)s)")
    p.add_argument("--roughness-cutoff", type=float, default=defaults.roughness_cutoff, metavar="A",
                   help="glossy modes: pixels rougher (GGX alpha) than A are not traced, the fallback alone, "
                        "in [0, 1] (default %(default)s: every pixel)")
    p.add_argument("--glossy-seed", type=int, default=defaults.glossy_seed, metavar="N",
                   help="--glossy stochastic: seed of the per-pixel sample rotation (default %(default)s)")
    # layers (issue 13: per-pixel thickness, second depth layer)
    from .ssr_params import DEPTH_LAYERS, THICKNESS_MODES

    p.add_argument("--thickness-mode", choices=THICKNESS_MODES, default=defaults.thickness_mode,
                   help="hit test's thickness: constant (--thickness) or backface (each pixel's back-face depth "
                        "minus its depth, --thickness where no back face lies behind; needs a render with "
                        "--layers 2, which run makes) (default %(default)s)")
    p.add_argument("--layers", type=int, choices=DEPTH_LAYERS, default=defaults.layers,
                   help="depth layers the march tests: 2 also tests the second layer behind the visible one "
                        "(needs a render with --layers 2, which run makes) (default %(default)s)")


def _resolve_options(p) -> None:
    """What the written reflection layer falls back to, and how (trace and run)."""
    from .vocabulary import BLEND_NAMES, FALLBACK_NAMES

    p.add_argument("--fallback", choices=FALLBACK_NAMES, default="pccm",
                   help="what the reflection layer falls back to (composites of every variant are written; "
                        "default %(default)s)")
    p.add_argument("--blend", choices=BLEND_NAMES, default="fade",
                   help="how SSR and the fallback combine (default %(default)s)")
    p.add_argument("--blur", type=float, default=0.0, metavar="PX_PER_M",
                   help="distance blur, pixels per metre of ray (default 0: off)")


def _quiet_option(p) -> None:
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines (default: off; warnings and "
                                                              "errors are still printed)")


def _mesh_options(p) -> None:
    p.add_argument("--mirror-floor", action="store_true",
                   help="the largest floor becomes a perfect mirror: a flat shape, or the floor faces split out "
                        "of the mesh holding them; mesh files get a plane where they have none (default: off)")
    p.add_argument("--look-from", metavar="X,Y,Z", help="mesh files: camera position (default: framing the bounds)")
    p.add_argument("--look-at", metavar="X,Y,Z", help="mesh files: camera target (default: the bounds' centre)")
    p.add_argument("--fov", type=float, metavar="DEG",
                   help="mesh files: vertical field of view in degrees (default 45)")


def _samples_option(p) -> None:
    """--samples of render and run; the library validates it (1-4096) and owns the default."""
    from .gt import DEFAULT_SAMPLES

    p.add_argument("--samples", type=int, default=None,
                   help="Monte Carlo samples per shaded point for area lights and lighting environments, each an "
                        "emitter and a BSDF direction combined by MIS; point, spot and directional lights are exact "
                        f"(default {DEFAULT_SAMPLES}; the standard error is stored beside every Monte Carlo "
                        "radiance)")


def _glossy_option(p) -> None:
    """--glossy-samples of render and run; the library validates it (1-4096) and owns the default."""
    from .gt.glossy import DEFAULT_GLOSSY_SAMPLES

    p.add_argument("--glossy-samples", type=int, default=None, metavar="N",
                   help="lobe samples per rough reflective pixel of the glossy truth, 1-4096 (default "
                        f"{DEFAULT_GLOSSY_SAMPLES} where the view has rough reflective surfaces, which the log says; "
                        "mirrors keep the exact ray)")


def _shading_option(p) -> None:
    """--shading and --path-depth of render and run; the library validates them and owns the defaults."""
    from .gt.render import DEFAULT_PATH_DEPTH, MAX_PATH_DEPTH

    # No argparse choices: the library's one-line error names the flag and the modes, exit 2.
    p.add_argument("--shading", default="direct", metavar="direct|path",
                   help="the one shading function of every buffer: direct (emission + direct light through the "
                        "non-specular part, default) or path (plus indirect light: Mitsuba's path tracer, "
                        "--samples paths per shaded point, every emitter lighting)")
    p.add_argument("--path-depth", type=int, default=None, metavar="D",
                   help=f"--shading path: longest light path in segments from the viewer of the shaded point, "
                        f"2 (direct only) to {MAX_PATH_DEPTH} (default {DEFAULT_PATH_DEPTH})")


def _fast_option(p) -> None:
    p.add_argument("--fast", action="store_true", help="skip SSIM and FLIP, the slowest metrics (default: off)")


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
    from . import __version__
    from .jobs import DEFAULT_OUTPUT

    parser = _Parser(prog="ssrtruth", description="Ray-traced ground truth for screen-space "
                                     "reflections: where and why SSR fails.")
    parser.add_argument("--version", action="version", version=f"ssrtruth {__version__}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True)
    from .conventions import CONVENTIONS, DEPTH_KINDS, NORMAL_SPACES

    p = sub.add_parser("scenes", help="list the bundled scenes, or the shapes of one scene")
    p.add_argument("scene", nargs="?", metavar="SCENE",
                   help="bundled scene, Mitsuba XML or mesh file: list its shapes (name, material, triangles, area, "
                        "reflective and roughness) (default: list the bundled scenes)")
    p.add_argument("--no-views", dest="views", action="store_false",
                   help="without SCENE: do not load the bundled scenes to list their views (default: listed)")
    p.add_argument("--mirror", nargs="+", metavar="ID_OR_GLOB",
                   help="with SCENE: show these shapes or materials (BSDF ids; globs) as perfect mirrors "
                        "(default: none)")
    p.add_argument("--mirror-floor", action="store_true",
                   help="with SCENE: show the largest floor as a perfect mirror, as render and run would make it "
                        "(default: off)")
    p.set_defaults(func=_cmd_scenes)

    p = sub.add_parser("render", help="render G-buffer, mirror truth and cubemap of a view")
    p.add_argument("scene", nargs="?", help="bundled scene name (see `ssrtruth scenes`) or Mitsuba XML file "
                   "(default: the default bundled scene)")
    _view_options(p)
    _mirror_option(p)
    _mesh_options(p)
    _cubemap_options(p)
    _billboard_options(p)
    _samples_option(p)
    _shading_option(p)
    _glossy_option(p)
    p.add_argument("--layers", type=int, choices=(1, 2), default=1,
                   help="G-buffer depth layers: 2 adds the back-face depth (per-pixel thickness, back_depth.Z) and "
                        "the second layer behind the visible surface (layer2_*) (default %(default)s)")
    p.add_argument("-o", "--output", required=True, help="output directory (required)")
    _quiet_option(p)
    p.set_defaults(func=_cmd_render)

    from .vocabulary import METHOD_NAMES, VARIANT_NAMES

    p = sub.add_parser("trace", help="trace a render's G-buffer with an SSR method")
    p.add_argument("directory", help="output directory of `ssrtruth render`")
    p.add_argument("--method", choices=METHOD_NAMES, default="screen", help="SSR method (default %(default)s)")
    _ssr_options(p)
    _resolve_options(p)
    _quiet_option(p)
    p.set_defaults(func=_cmd_trace)

    p = sub.add_parser("compare", help="classify SSR's failures against the truth and write the report")
    p.add_argument("directory", help="output directory of `ssrtruth render` and `ssrtruth trace`")
    p.add_argument("--method", help=f"comma-separated methods of {', '.join(METHOD_NAMES)} "
                                    "(default: every ssr-<method>.exr found)")
    p.add_argument("--ssr", action="append", metavar="NAME=FILE",
                   help="also score an external SSR result: an EXR with layers hit and hit_uv (or hit_pixel), "
                        "optionally hit_depth, color, confidence, steps, depth, normal (README, 'Score your own "
                        "SSR'); repeatable (default: none)")
    p.add_argument("--convention", choices=list(CONVENTIONS), default="opengl",
                   help="the conventions the --ssr results are written in (default %(default)s)")
    p.add_argument("--ssr-depth", choices=DEPTH_KINDS, default=None,
                   help="kind of the --ssr results' hit_depth and depth (default: the convention's)")
    p.add_argument("--ssr-normals", choices=NORMAL_SPACES, default=None,
                   help="space of the --ssr results' normal (default: the convention's)")
    _fast_option(p)
    _quiet_option(p)
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("run", help="render, trace, compare and report in one go")
    _scene_options(p)
    _cubemap_options(p)
    _billboard_options(p)
    _samples_option(p)
    _shading_option(p)
    _glossy_option(p)
    _ssr_options(p)
    _resolve_options(p)
    p.add_argument("-o", "--output", help=f"output directory (default ./{DEFAULT_OUTPUT})")
    _fast_option(p)
    p.add_argument("--gbuffer", choices=("mitsuba", "raster"), default="mitsuba",
                   help="G-buffer SSR traces: Mitsuba's exact one or the moderngl rasterizer's (default %(default)s)")
    p.add_argument("--depth-bits", type=int, choices=(16, 24, 32), default=24,
                   help="with --gbuffer raster: depth-buffer precision (default %(default)s)")
    _quiet_option(p)
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("export", help="write a render's G-buffer, camera and scene in an engine's conventions")
    p.add_argument("directory", help="output directory of `ssrtruth render` (or run)")
    p.add_argument("--convention", required=True, choices=list(CONVENTIONS),
                   help="the engine's conventions (see the README's table; required)")
    p.add_argument("--depth", choices=DEPTH_KINDS, default=None,
                   help="depth as device (window), linear (planar) or radial distance (default: the convention's)")
    p.add_argument("--normals", choices=NORMAL_SPACES, default=None,
                   help="positions and normals in view or world space (default: the convention's)")
    p.add_argument("-o", "--output", required=True, help="output directory (required)")
    _quiet_option(p)
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("raster", help="run the moderngl pipeline (G-buffer, GLSL SSR, composite) and time its passes")
    _scene_options(p)
    p.add_argument("--frames", type=int, default=10, help="frames rendered and timed (default %(default)s)")
    p.add_argument("--depth-bits", type=int, choices=(16, 24, 32), default=24,
                   help="depth-buffer precision: 16, 24 or 32 (float) bits (default %(default)s)")
    p.add_argument("--variant", default="ssr+pccm", choices=VARIANT_NAMES,
                   help="what the composite shows (default %(default)s)")
    p.add_argument("--cubemap-size", type=int, default=128, metavar="N",
                   help="fallback cubemap face size in texels (default %(default)s)")
    p.add_argument("--no-shadows", dest="shadows", action="store_false",
                   help="shade the G-buffer without shadow maps (default: with shadow maps)")
    _ssr_options(p)  # the GLSL passes take the march's and the glossy modes' parameters
    p.add_argument("--blur", type=float, default=0.0, metavar="PX_PER_M",
                   help="the composite's distance blur, pixels per metre of ray (default 0: off; --glossy blur "
                        "needs it)")
    p.add_argument("--shader", metavar="FILE.glsl",
                   help="your own SSR fragment shader, run, timed and composited beside --method (its interface: "
                        "the README and the package's raster/shaders/user_ssr_template.glsl; default: none)")
    p.add_argument("--shader-name", metavar="NAME",
                   help="the shader's name in the outputs and timings (default: the file's stem)")
    p.add_argument("-o", "--output", required=True, help="output directory (required)")
    _quiet_option(p)
    _billboard_options(p)
    p.set_defaults(func=_cmd_raster)

    p = sub.add_parser("sweep", help="run scenes x views x methods x SSR parameters as one job (truths cached); "
                                     "write one table")
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep's spec (see examples/sweep.toml)")
    p.add_argument("-o", "--output", required=True, help="sweep directory (required)")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="1: in this process; N > 1: a pool of N processes; with --ray local: Ray's CPUs "
                        "(default %(default)s)")
    p.add_argument("--ray", metavar="ADDRESS", help="run the tasks on a Ray cluster: HOST:PORT, ray://HOST:PORT, "
                                                    "auto, or local (a Ray instance here) (default: no Ray)")
    p.add_argument("--resume", action="store_true",
                   help="finish the sweep of -o made by the same spec: finished cases are kept (default: off; a "
                        "directory holding a sweep is refused without it)")
    _quiet_option(p)
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("sweep-report", help="write a sweep's HTML page: Pareto plots, best settings, sensitivity")
    p.add_argument("directory", help="output directory of `ssrtruth sweep`")
    _quiet_option(p)
    p.set_defaults(func=_cmd_sweep_report)

    p = sub.add_parser("path", help="a camera path: the truth of every frame, motion vectors, and SSR's flicker, "
                                    "hit jumps and distance dependence against it")
    _scene_options(p)
    moves = p.add_mutually_exclusive_group(required=True)
    moves.add_argument("--orbit", type=float, metavar="DEG", help="orbit DEG degrees about the vertical axis through "
                                                                  "--about (default: none)")
    moves.add_argument("--dolly", type=float, metavar="M", help="move M metres along the view direction "
                                                                "(negative: backwards) (default: none)")
    moves.add_argument("--pan", type=float, metavar="DEG", help="turn DEG degrees about the vertical axis through "
                                                                "the eye (positive: to the left) (default: none)")
    moves.add_argument("--keys", metavar="FILE", help="keyframes, FILE.json: {\"up\": [0,1,0], \"keys\": [{\"time\": "
                       "s, \"position\": [x,y,z], \"target\": [x,y,z], \"fov\": deg}]}; or FILE.gltf/.glb: its camera "
                       "animation (default: none; one of --orbit, --dolly, --pan, --keys is required)")
    p.add_argument("--frames", type=int, required=True, metavar="N", help="frames of the path (required)")
    p.add_argument("--about", metavar="X,Y,Z", help="--orbit: the orbit centre in world space (default: the point "
                                                    "the view's centre ray hits)")
    p.add_argument("--jump-pixels", type=float, default=None, metavar="PX",
                   help="hit jump threshold in pixels (default 2, the class map's hit tolerance)")
    p.add_argument("--no-video", dest="video", action="store_false",
                   help="no MP4/GIF of truth, SSR and class map (default: written)")
    p.add_argument("--accumulate", action="store_true",
                   help="with --glossy stochastic: a new seed every frame and an accumulated variant of each "
                        "method (reprojected history, depth rejection, blend), scored like the methods "
                        "(default: off)")
    p.add_argument("--accumulate-alpha", type=float, default=None, metavar="A",
                   help="--accumulate: the current frame's weight once the history is full, (0, 1] (default 0.1)")
    p.add_argument("--accumulate-depth", type=float, default=None, metavar="R",
                   help="--accumulate: reject history whose reprojected depth differs by more than R of the "
                        "point's (default 0.05)")
    p.add_argument("--accumulate-clamp", action="store_true",
                   help="--accumulate: clamp the history into the current 3x3 neighbourhood (default: off)")
    _billboard_options(p)
    _cubemap_options(p)
    _samples_option(p)
    _shading_option(p)
    _glossy_option(p)
    _ssr_options(p)
    _resolve_options(p)
    p.add_argument("-o", "--output", required=True, help="output directory (required)")
    _quiet_option(p)
    p.set_defaults(func=_cmd_path)

    from .bench import BENCHES

    p = sub.add_parser("bench", help="print benchmark figures")
    p.add_argument("what", choices=list(BENCHES), help="; ".join(f"{k}: {v}" for k, v in BENCHES.items()))
    p.add_argument("--scene", help="default atrium (raster: atrium and table-room; run: the default bundled scene; "
                                   "scenes: the conference room of ../shared/assets)")
    p.add_argument("--size", metavar="WIDTHxHEIGHT", help="default 1920x1080 (run: 1280x720)")
    p.add_argument("--cubemap-size", type=int, default=256, metavar="N",
                   help="cubemap face size in texels (default %(default)s)")
    p.add_argument("--repeat", type=int, default=5, help="warm runs, the median reported (default %(default)s)")
    p.set_defaults(func=_cmd_bench)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings (a missing texture, dropped faces) as one line, without source locations."""
    print(f"ssrtruth: warning: {message}", file=file or sys.stderr)


#: Library parameter names whose CLI spelling is not ``--`` + the name with dashes.
_FLAG_NAMES = {"output": "-o", "directory": "DIR", "gbuffer_source": "--gbuffer", "methods": "--method",
               "blend_mode": "--blend", "pixels_per_metre": "--blur", "scene": "SCENE",
               "camera": "--look-from/--look-at/--fov", "spec": "SPEC", "glossy_rays": "--rays"}


def flag_name(parameter: str) -> str:
    """The command-line spelling of a library parameter (``"max_steps"`` -> ``"--max-steps"``)."""
    return _FLAG_NAMES.get(parameter, "--" + parameter.replace("_", "-"))


def error_line(exc: Exception) -> str:
    """The one line the CLI prints for an input or backend error, naming the flag."""
    if isinstance(exc, InputError) and exc.parameter and not exc.parameter.startswith("-"):
        return exc.named(flag_name(exc.parameter))
    return str(exc)


#: Options whose value may start with a minus sign that argparse would read as an option ("-5x3", "-1,2,3").
_SIGNED_VALUE_OPTIONS = ("--size", "--probe", "--look-from", "--look-at", "--about")
_SIGNED_VALUE = re.compile(r"-[0-9.]")


def _join_signed_values(argv: list[str]) -> list[str]:
    """``--size -5x3`` -> ``--size=-5x3``, so that the value reaches its own check (one line naming the flag)."""
    out, i = [], 0
    while i < len(argv):
        arg = argv[i]
        if arg == "--":
            return out + argv[i:]
        if arg in _SIGNED_VALUE_OPTIONS and i + 1 < len(argv) and _SIGNED_VALUE.match(argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    import warnings

    parser = build_parser()
    argv = _join_signed_values([str(a) for a in (sys.argv[1:] if argv is None else argv)])
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage errors (one line, status 2) and --help (status 0)
        return int(exc.code or 0)
    shown = warnings.showwarning
    warnings.showwarning = _one_line_warning
    handler = _log_progress(getattr(args, "quiet", False))
    try:
        return int(args.func(args) or 0)
    except (InputError, BackendError) as exc:
        print(f"ssrtruth: error: {error_line(exc)}", file=sys.stderr)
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
        logging.getLogger("ssrtruth").removeHandler(handler)


if __name__ == "__main__":
    sys.exit(main())
