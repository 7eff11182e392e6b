"""An SSR result from elsewhere (the user's engine), brought in to be scored like ours.

``ssrtruth compare DIR --ssr NAME=FILE [--convention C]`` and
:func:`ssrtruth.score` take what another SSR found for every pixel of a render
directory's frame: which pixels hit, and where on the screen (texture
coordinates or pixels, in that engine's :mod:`~ssrtruth.conventions`);
optionally the ray's depth at the hit, the colour the engine fetched, its fade,
its steps, and the engine's own depth and normals of the frame. The result
becomes a :class:`~ssrtruth.buffers.Trace` in our conventions
(:func:`to_trace`), so it is classed, composited (our Fresnel and fallbacks,
unless it brings its colour), scored and reported exactly as the built-in
methods are, under its own name. :func:`self_checks` then says when the result
looks like it was written in another convention than the one stated (hits that
land on the truth's mirror image, reversed depth, normals in another space).

The file (:data:`RESULT_LAYERS`; the README's "Score your own SSR" lists them
too) is an EXR of the G-buffer's size. Where a layer has one channel, any one
channel name under it is taken (``hit.A``, ``hit.Y``, or ``hit`` itself); two-
and three-channel layers take ``U V``, ``X Y`` or ``R G``, and ``X Y Z`` or
``R G B``.

Pure numpy but the EXR reading (:func:`read_result`); the projection math is
the camera's and the conventions' (:mod:`ssrtruth.conventions`).
"""

from __future__ import annotations

import hashlib
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from . import conventions
from .buffers import Trace
from .exceptions import InputError
from .vocabulary import METHODS, VARIANTS, EndReason

__all__ = ["RESULT_LAYERS", "ImportedResult", "check_result_name", "parse_result_option", "result_from_arrays",
           "read_result", "load_result", "to_trace", "result_channels", "write_result", "self_checks"]

#: Layer -> (channels, required, what it holds) of an imported result's EXR.
RESULT_LAYERS = {
    "hit": (1, True, "hit mask: > 0.5 where the SSR found a hit"),
    "hit_uv": (2, False, "the hit's texture coordinates in [0, 1], the convention's v direction; texel centres at "
                         "(j + 0.5) / W, (i + 0.5) / H (one of hit_uv or hit_pixel is required)"),
    "hit_pixel": (2, False, "the hit's screen position in pixels, x right, y down from the top where the "
                            "convention's texture y points down (d3d, vulkan, reverse-z, unreal), up from the bottom "
                            "otherwise; pixel centres at + 0.5"),
    "hit_depth": (1, False, "the ray's depth at the hit, of the --ssr-depth kind (default the convention's)"),
    "color": (3, False, "the reflection colour the engine fetched, linear radiance (default: our G-buffer's colour "
                        "at the hit pixel)"),
    "confidence": (1, False, "the engine's fade in [0, 1] (default: the built-in methods' screen-edge fade)"),
    "steps": (1, False, "depth-buffer samples per ray, for the steps statistics (none without)"),
    "end_reason": (1, False, "why each miss ended, as ssrtruth's end_reason codes (2 budget, 3 offscreen, 4 end, "
                             "5 thickness; default: no reason, 'none: unknown')"),
    "depth": (1, False, "the engine's own depth buffer of the frame, for the self-checks"),
    "normal": (3, False, "the engine's own normals of the frame (--ssr-normals space), for the self-checks"),
}

#: Channel-name suffixes accepted for two- and three-channel layers, in order of preference.
_SUFFIXES = {2: (("U", "V"), ("X", "Y"), ("R", "G")), 3: (("X", "Y", "Z"), ("R", "G", "B"))}
#: An imported result's name: it becomes part of file names (``errors-NAME.exr``).
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_]{0,39}\Z")
#: A self-check warns when an alternative reading puts at least this share of the hits on the truth's
#: hit, and at least twice as many as the stated convention does.
SUSPECT_SHARE = 0.5
#: Median relative depth difference above which the engine's depth is said to disagree with ours.
DEPTH_DISAGREEMENT = 0.01
#: Median angle (degrees) above which the engine's normals are said to disagree with ours.
NORMAL_DISAGREEMENT_DEGREES = 15.0


@dataclass(eq=False)
class ImportedResult:
    """An external SSR result, in our conventions.

    Attributes
    ----------
    name : str
    hit : (H, W) bool
        Claimed hits on the G-buffer's reflective pixels (hits claimed elsewhere
        are dropped and counted in ``description["hits_outside_reflective"]``).
    hit_pixel : (H, W, 2) float64
        Our screen coordinates (pixels, y down) of the hit; NaN without one.
    hit_depth : (H, W) float64 or None
        Our linear depth ``-z_view`` (scene units) of the ray at the hit; NaN without one.
    color, confidence, steps, end_reason
        (H, W, 3) float32, (H, W) float32, (H, W) int32, (H, W) int32, or None where the result has none.
    depth : (H, W) float64 or None
        The engine's own depth buffer as our linear depth (scene units).
    normal : (H, W, 3) float64 or None
        The engine's own normals in our (OpenGL) view space.
    raw : dict
        The stated coordinates and depths as given (``hit_uv`` or ``hit_pixel``,
        ``hit_depth``, ``depth``), for the self-checks' other readings.
    description : dict
        Where it came from and how it was read: ``source``, ``sha256`` (files),
        ``convention``, ``coordinates``, ``depth``, ``normals``, ``layers``.
    seconds : float or None
        The engine's time for the pass, where the file's header says (``ssrtruth:seconds``
        or ``seconds``).
    """

    name: str
    hit: np.ndarray
    hit_pixel: np.ndarray
    hit_depth: np.ndarray | None = None
    color: np.ndarray | None = None
    confidence: np.ndarray | None = None
    steps: np.ndarray | None = None
    end_reason: np.ndarray | None = None
    depth: np.ndarray | None = None
    normal: np.ndarray | None = None
    raw: dict = field(default_factory=dict)
    description: dict = field(default_factory=dict)
    seconds: float | None = None


def check_result_name(name) -> str:
    """``name`` if it can name an imported result, else :class:`InputError`.

    Letters, digits and ``_`` (it becomes part of file names), at most 40,
    and not a built-in method's or variant's name.
    """
    if not isinstance(name, str) or not _NAME.match(name):
        raise InputError.for_parameter("ssr", name, "the name must be 1-40 letters, digits or _, starting with a "
                                                    "letter or digit")
    if name in METHODS or name in VARIANTS:
        raise InputError.for_parameter("ssr", name, "is a built-in method's or variant's name; choose another")
    return name


def parse_result_option(text: str) -> tuple[str, Path]:
    """``NAME=FILE`` of ``--ssr`` -> ``(name, path)``."""
    name, sep, path = str(text).partition("=")
    if not sep or not path:
        raise InputError.for_parameter("ssr", text, "expected NAME=FILE (a name for the result, then its EXR)")
    return check_result_name(name), Path(path)


# ------------------------------------------------------------------ reading
def _plane(values, source: str, layer: str, shape) -> np.ndarray:
    array = np.asarray(values)
    if array.shape[:2] != tuple(shape):
        raise InputError(f"{source}: {layer} is {array.shape[1] if array.ndim > 1 else '?'}x"
                         f"{array.shape[0] if array.ndim else '?'}, the G-buffer {shape[1]}x{shape[0]}")
    return array


def _find_layer(channels: Mapping, layer: str, count: int):
    """The channel names of ``layer`` in a file, or None where it is absent."""
    if count == 1:
        if layer in channels:
            return (layer,)
        under = sorted(name for name in channels if name.startswith(layer + ".") and "." not in name[len(layer) + 1:])
        if len(under) == 1:
            return (under[0],)
        return tuple(under) if under else None
    for suffixes in _SUFFIXES[count]:
        names = tuple(f"{layer}.{s}" for s in suffixes)
        if all(n in channels for n in names):
            return names
    return None


def _channels_of(channels: Mapping, path: Path) -> dict:
    """Layer -> array (H, W) or (H, W, k) of every layer of :data:`RESULT_LAYERS` the file holds."""
    found = {}
    for layer, (count, _required, _) in RESULT_LAYERS.items():
        names = _find_layer(channels, layer, count)
        if names is None:
            continue
        if count == 1 and len(names) != 1:
            raise InputError(f"{path}: layer {layer} has {len(names)} channels ({', '.join(names)}); expected one")
        planes = [np.asarray(channels[n]) for n in names]
        found[layer] = planes[0] if count == 1 else np.stack(planes, axis=-1)
    if "hit" not in found:
        raise InputError(f"{path}: missing layer hit (the hit mask: one channel, e.g. hit.A)")
    if "hit_uv" not in found and "hit_pixel" not in found:
        raise InputError(f"{path}: missing layer hit_uv (U, V) or hit_pixel (X, Y): where each hit is on the screen")
    if "hit_uv" in found and "hit_pixel" in found:
        raise InputError(f"{path}: holds both hit_uv and hit_pixel; keep one")
    return found


def _our_trace_layers(channels: Mapping, path: Path) -> dict:
    """The result layers of an ssrtruth trace EXR (:class:`~ssrtruth.buffers.Trace`'s layout), in opengl
    pixels with linear hit depth."""
    from .buffers import Trace

    fields = Trace.decode_channels(channels, source=str(path))
    hit = np.asarray(fields["hit"], dtype=bool)
    pixel = np.asarray(fields["hit_pixel"], dtype=np.float64)
    height = pixel.shape[0]
    return {"hit": hit, "hit_pixel": np.stack([pixel[..., 0], height - pixel[..., 1]], axis=-1),
            "hit_depth": np.where(hit, -np.asarray(fields["hit_position"], dtype=np.float64)[..., 2], 1.0),
            "color": fields["color"], "confidence": fields["confidence"],
            "steps": np.asarray(fields["march_steps"]) + np.asarray(fields["refine_steps"]),
            "end_reason": fields["end_reason"]}


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_result(path: str | os.PathLike, camera, *, name: str, convention: str = "opengl",
                depth_kind: str | None = None, normal_space: str | None = None,
                reflective: np.ndarray | None = None) -> ImportedResult:
    """Read an external SSR result's EXR (:data:`RESULT_LAYERS`) into our conventions.

    Parameters
    ----------
    path : path
    camera : Camera
        The render directory's camera (the G-buffer's).
    name : str
        Its name in the report (:func:`check_result_name`).
    convention : str
        One of :data:`ssrtruth.conventions.CONVENTIONS`: how its coordinates, depths and normals are written.
    depth_kind : str, optional
        Of ``hit_depth`` and ``depth``: ``device``, ``linear`` or ``radial``; default the convention's.
    normal_space : str, optional
        Of ``normal``: ``view`` or ``world``; default the convention's.
    reflective : (H, W) bool, optional
        The G-buffer's reflective pixels; hits claimed elsewhere are dropped.

    Raises
    ------
    InputError
        A missing file or layer, another size, NaN/Inf or coordinates off the
        screen where a hit is claimed: one line naming the file.
    """
    from . import exr

    path = Path(path)
    channels, attributes = exr.read_exr(path)
    if attributes.get("kind") == "ssr":
        # One of our own trace EXRs (ssr-<method>.exr, raster-ssr-<name>.exr): our conventions whatever
        # --convention says, our layers; its camera must be the render's.
        from .camera import Camera

        try:
            same = "camera" not in attributes or Camera.from_json(attributes["camera"]) == camera
        except (TypeError, ValueError, KeyError):
            same = False
        if not same:
            raise InputError(f"{path}: an ssrtruth trace of another camera (size, fov, near/far or pose) than "
                             "the render's")
        layers, convention, depth_kind = _our_trace_layers(channels, path), "opengl", "linear"
    else:
        layers = _channels_of(channels, path)
    seconds = attributes.get("seconds")
    try:
        seconds = float(seconds) if seconds is not None else None
    except (TypeError, ValueError):
        seconds = None
    if seconds is not None and not (math.isfinite(seconds) and seconds >= 0):
        seconds = None
    result = result_from_arrays(name, camera, convention=convention, depth_kind=depth_kind,
                                normal_space=normal_space, reflective=reflective, source=str(path),
                                seconds=seconds, **layers)
    result.description["sha256"] = _sha256(path)
    return result


def load_result(name: str, source, camera, *, convention: str = "opengl", depth_kind: str | None = None,
                normal_space: str | None = None, reflective=None) -> ImportedResult:
    """:func:`read_result` of a path, or :func:`result_from_arrays` of a mapping of arrays
    (``hit``, ``hit_pixel`` or ``hit_uv``, ...): what :func:`ssrtruth.jobs.compare_directory` takes."""
    options = dict(convention=convention, depth_kind=depth_kind, normal_space=normal_space, reflective=reflective)
    if isinstance(source, Mapping):
        unknown = sorted(set(source) - set(RESULT_LAYERS))
        if unknown:
            raise InputError.for_parameter(name, unknown[0], f"unknown result array; expected some of "
                                                             f"{', '.join(RESULT_LAYERS)}")
        return result_from_arrays(name, camera, source=f"{name} (arrays)", **options, **source)
    return read_result(source, camera, name=name, **options)


def _numbers(values, source: str, what: str) -> np.ndarray:
    """``values`` as float64, or one line naming the input where they are not numbers."""
    try:
        return np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{source}: {what} is not numeric (dtype {np.asarray(values).dtype})") from None


def _first_pixel(mask: np.ndarray) -> str:
    row, col = np.argwhere(mask)[0]
    return f"first at row {row}, column {col}"


def result_from_arrays(name: str, camera, *, hit, hit_pixel=None, hit_uv=None, hit_depth=None, color=None,
                       confidence=None, steps=None, end_reason=None, depth=None, normal=None,
                       convention: str = "opengl",
                       depth_kind: str | None = None, normal_space: str | None = None, reflective=None,
                       source: str = "result", seconds: float | None = None) -> ImportedResult:
    """An external SSR result from numpy arrays in ``convention``, checked and brought to ours.

    Parameters
    ----------
    name : str
    camera : Camera
        The G-buffer's camera; every array is of its size ``(H, W)``.
    hit : (H, W) array
        Bool, or numbers (> 0.5 is a hit).
    hit_pixel, hit_uv : (H, W, 2) array
        Exactly one: the hit in the convention's pixels or texture coordinates
        (:func:`ssrtruth.conventions.pixels_to_ours`, :func:`~ssrtruth.conventions.uv_to_pixels`).
    hit_depth, depth : (H, W) array, optional
        Of ``depth_kind`` (default the convention's), in its units.
    color : (H, W, 3) array, optional
    confidence : (H, W) array, optional
        In [0, 1].
    steps : (H, W) array, optional
        Non-negative integers.
    end_reason : (H, W) array, optional
        :class:`~ssrtruth.vocabulary.EndReason` codes of the misses (others are ignored).
    normal : (H, W, 3) array, optional
        In ``normal_space`` (default the convention's).
    reflective : (H, W) bool, optional
    source : str
        Names the input in error messages.
    """
    c = conventions.check_convention(convention)
    kind = conventions.check_depth_kind(depth_kind or c.depth)
    space = conventions.check_normal_space(normal_space or c.normals)
    name = check_result_name(name)
    shape = (camera.height, camera.width)
    hit = _plane(hit, source, "hit", shape)
    if hit.ndim != 2:
        raise InputError(f"{source}: hit must be one channel (H, W), got shape {hit.shape}")
    if hit.dtype != bool:
        hit = np.nan_to_num(_numbers(hit, source, "hit"), nan=0.0) > 0.5
    if (hit_pixel is None) == (hit_uv is None):
        raise InputError(f"{source}: give exactly one of hit_pixel and hit_uv")
    coordinates = "uv" if hit_uv is not None else "pixels"
    layer = "hit_uv" if coordinates == "uv" else "hit_pixel"
    given = _numbers(_plane(hit_uv if hit_uv is not None else hit_pixel, source, layer, shape), source, layer)
    if given.shape != shape + (2,):
        raise InputError(f"{source}: {layer} must be (H, W, 2), got shape {given.shape}")
    claimed = int(hit.sum())
    bad = hit & ~np.isfinite(given).all(axis=-1)
    if bad.any():
        raise InputError(f"{source}: {layer} is NaN or infinite on {int(bad.sum())} of {claimed} claimed hits "
                         f"({_first_pixel(bad)})")
    if coordinates == "uv":
        outside = hit & ((given < 0) | (given > 1)).any(axis=-1)
        bound = "[0, 1]"
    else:
        outside = hit & ((given[..., 0] < 0) | (given[..., 0] > camera.width)
                         | (given[..., 1] < 0) | (given[..., 1] > camera.height))
        bound = f"[0, {camera.width}] x [0, {camera.height}]"
    if outside.any():
        raise InputError(f"{source}: {layer} outside {bound} on {int(outside.sum())} of {claimed} claimed hits "
                         f"({_first_pixel(outside)})")
    if coordinates == "uv":
        x, y = conventions.uv_to_pixels(given[..., 0], given[..., 1], camera, c)
    else:
        x, y = conventions.pixels_to_ours(given[..., 0], given[..., 1], camera, c)
    outside_reflective = 0
    if reflective is not None:
        reflective = np.asarray(reflective, dtype=bool)
        outside_reflective = int((hit & ~reflective).sum())
        hit = hit & reflective
    ours = np.stack([x, y], axis=-1)
    ours[~hit] = np.nan
    raw = {layer: given}

    def depth_to_ours(values, what: str, px, py, where) -> np.ndarray:
        values = _numbers(_plane(values, source, what, shape), source, what)
        if values.shape != shape:
            raise InputError(f"{source}: {what} must be one channel (H, W), got shape {values.shape}")
        broken = where & ~np.isfinite(values)
        if broken.any():
            raise InputError(f"{source}: {what} is NaN or infinite on {int(broken.sum())} pixels "
                             f"({_first_pixel(broken)})")
        if kind == "device":
            outside = where & ((values < 0) | (values > 1))
            if outside.any():
                raise InputError(f"{source}: {what} is a device depth outside [0, 1] on {int(outside.sum())} "
                                 f"pixels ({_first_pixel(outside)}); check --ssr-depth")
        raw[what] = values
        with np.errstate(divide="ignore", invalid="ignore"):
            linear = conventions.linear_depth_to_ours(values, camera, c, kind=kind, px=px, py=py)
        negative = where & ~(linear > 0)
        if negative.any():
            raise InputError(f"{source}: {what} is not a {kind} depth in front of the camera on "
                             f"{int(negative.sum())} pixels ({_first_pixel(negative)}); check --ssr-depth and "
                             "--convention")
        return np.where(where, linear, np.nan)

    px, py = np.nan_to_num(x, nan=0.5), np.nan_to_num(y, nan=0.5)
    linear_hit = None if hit_depth is None else depth_to_ours(hit_depth, "hit_depth", px, py, hit)
    engine_depth = None
    if depth is not None:
        # The engine's own depth buffer, for the self-checks only: converted where it reads as a depth in
        # front of the camera (its background may hold anything), NaN elsewhere; never refused.
        values = _numbers(_plane(depth, source, "depth", shape), source, "depth")
        if values.shape != shape:
            raise InputError(f"{source}: depth must be one channel (H, W), got shape {values.shape}")
        raw["depth"] = values
        with np.errstate(divide="ignore", invalid="ignore"):
            linear = conventions.linear_depth_to_ours(values, camera, c, kind=kind)
        engine_depth = np.where(np.isfinite(linear) & (linear > 0), linear, np.nan)
    engine_normal = None
    if normal is not None:
        normal = _numbers(_plane(normal, source, "normal", shape), source, "normal")
        if normal.shape != shape + (3,):
            raise InputError(f"{source}: normal must be (H, W, 3), got shape {normal.shape}")
        engine_normal = conventions.normals_to_ours(normal, camera, c, space=space)
    if color is not None:
        color = _numbers(_plane(color, source, "color", shape), source, "color").astype(np.float32)
        if color.shape != shape + (3,):
            raise InputError(f"{source}: color must be (H, W, 3), got shape {color.shape}")
        broken = hit & ~np.isfinite(color).all(axis=-1)
        if broken.any():
            raise InputError(f"{source}: color is NaN or infinite on {int(broken.sum())} of {claimed} claimed hits "
                             f"({_first_pixel(broken)})")
        color = np.where(hit[..., None], color, np.float32(0))
    if confidence is not None:
        confidence = _numbers(_plane(confidence, source, "confidence", shape), source, "confidence").astype(np.float32)
        if confidence.shape != shape:
            raise InputError(f"{source}: confidence must be one channel (H, W), got shape {confidence.shape}")
        broken = hit & ~((confidence >= 0) & (confidence <= 1))
        if broken.any():
            raise InputError(f"{source}: confidence outside [0, 1] on {int(broken.sum())} claimed hits "
                             f"({_first_pixel(broken)})")
        confidence = np.where(hit, confidence, np.float32(0))
    if steps is not None:
        steps = _plane(steps, source, "steps", shape)
        numbers = _numbers(steps, source, "steps")
        if numbers.shape != shape:
            raise InputError(f"{source}: steps must be one channel (H, W), got shape {numbers.shape}")
        broken = ~(np.isfinite(numbers) & (numbers >= 0) & (numbers <= np.iinfo(np.int32).max))
        if broken.any():
            raise InputError(f"{source}: steps is not a count >= 0 on {int(broken.sum())} pixels "
                             f"({_first_pixel(broken)})")
        steps = np.rint(numbers).astype(np.int32)
    if end_reason is not None:
        codes = _numbers(_plane(end_reason, source, "end_reason", shape), source, "end_reason")
        if codes.shape != shape:
            raise InputError(f"{source}: end_reason must be one channel (H, W), got shape {codes.shape}")
        known = np.isin(codes, [int(r) for r in EndReason])
        if not known.all():
            raise InputError(f"{source}: end_reason holds codes other than ssrtruth's "
                             f"{min(int(r) for r in EndReason)}-{max(int(r) for r in EndReason)} on "
                             f"{int((~known).sum())} pixels ({_first_pixel(~known)})")
        end_reason = codes.astype(np.int32)
    description = {"source": source, "convention": c.name, "coordinates": coordinates,
                   "depth": kind if (hit_depth is not None or depth is not None) else None,
                   "normals": space if normal is not None else None,
                   "layers": sorted(k for k, v in {"hit": hit, "hit_uv": hit_uv, "hit_pixel": hit_pixel,
                                                   "hit_depth": hit_depth, "color": color,
                                                   "confidence": confidence, "steps": steps,
                                                   "end_reason": end_reason, "depth": depth,
                                                   "normal": normal}.items() if v is not None),
                   "claimed_hits": claimed, "hits_outside_reflective": outside_reflective}
    return ImportedResult(name=name, hit=hit, hit_pixel=ours, hit_depth=linear_hit, color=color,
                          confidence=confidence, steps=steps, end_reason=end_reason, depth=engine_depth, normal=engine_normal, raw=raw,
                          description=description, seconds=seconds)


# ------------------------------------------------------------------ to a Trace
@dataclass(eq=False)
class ImportedTrace(Trace):
    """A :class:`~ssrtruth.buffers.Trace` made from an :class:`ImportedResult`.

    ``description`` replaces the parameters in the report (an external SSR has
    none of ours); ``has_steps`` and ``has_seconds`` say whether its steps and
    time are known (they are reported as missing otherwise).
    """

    description: dict = field(default_factory=dict)
    has_steps: bool = False
    has_seconds: bool = False


def _view_points(camera, x, y, linear_depth) -> np.ndarray:
    """View-space points on the rays through screen ``(x, y)`` at linear depth ``L`` (``-z = L``)."""
    directions = camera.view_ray_directions(x, y)
    return directions * (linear_depth / -directions[..., 2])[..., None]


def to_trace(result: ImportedResult, gbuffer, *, params=None) -> ImportedTrace:
    """The result as a Trace in our conventions, to be scored like the built-in methods'.

    Where the result lacks them: the hit's view-space point is the ray
    through the hit pixel at ``hit_depth``, or the G-buffer's position at the
    hit pixel (a screen-space hit lies on the depth buffer); the colour is the
    G-buffer's at the hit pixel (``floor`` of its coordinates, as the
    kernels fetch); the confidence is the built-in methods' screen-edge fade
    (``params.edge_fade``), so that the composites differ by the march alone.
    Misses carry no end reason (``none: unknown`` in the classes) unless the
    result brings ``end_reason``.

    Parameters
    ----------
    result : ImportedResult
    gbuffer : GBuffer
    params : SSRParams, optional
        Default ``SSRParams()`` resolved for the camera: only ``edge_fade`` is used.
    """
    from .kernels import edge_confidence
    from .ssr_params import SSRParams

    camera = gbuffer.camera
    params = (params or SSRParams()).resolved(camera)
    hit = np.asarray(result.hit, dtype=bool)
    height, width = hit.shape
    x = result.hit_pixel[..., 0].astype(np.float32)
    y = result.hit_pixel[..., 1].astype(np.float32)
    rows = np.clip(np.floor(np.nan_to_num(y)), 0, height - 1).astype(np.int64)
    cols = np.clip(np.floor(np.nan_to_num(x)), 0, width - 1).astype(np.int64)
    if result.hit_depth is not None:
        position = _view_points(camera, np.nan_to_num(x, nan=0.5), np.nan_to_num(y, nan=0.5),
                                np.nan_to_num(result.hit_depth, nan=1.0))
    else:
        position = np.asarray(gbuffer.position, dtype=np.float64)[rows, cols]
    position = np.where(hit[..., None], position, 0.0).astype(np.float32)
    if result.color is not None:
        color = result.color.astype(np.float32)
    else:
        color = np.where(hit[..., None], np.asarray(gbuffer.color)[rows, cols], 0.0).astype(np.float32)
    if result.confidence is not None:
        confidence = result.confidence.astype(np.float32)
    else:
        fade = edge_confidence(np.nan_to_num(x), np.nan_to_num(y), width, height, params.edge_fade)
        confidence = np.where(hit, fade, 0.0).astype(np.float32)
    steps = np.zeros(hit.shape, dtype=np.int32) if result.steps is None else result.steps.astype(np.int32)
    given = np.int32(EndReason.NOT_TRACED) if result.end_reason is None else \
        np.where(result.end_reason > EndReason.HIT, result.end_reason, EndReason.NOT_TRACED)
    end_reason = np.where(hit, np.int32(EndReason.HIT), given).astype(np.int32)
    hit_pixel = np.where(hit[..., None], np.stack([x, y], axis=-1), np.float32(np.nan)).astype(np.float32)
    return ImportedTrace(method=result.name, params=params, hit=hit, hit_pixel=hit_pixel, hit_position=position,
                         march_steps=steps, refine_steps=np.zeros_like(steps), color=color, confidence=confidence,
                         end_reason=end_reason, seconds=float(result.seconds or 0.0),
                         description=dict(result.description), has_steps=result.steps is not None,
                         has_seconds=result.seconds is not None)


# ------------------------------------------------------------------ writing (round trips, examples)
def result_channels(trace, camera, convention: str = "opengl", *, coordinates: str = "uv",
                    depth_kind: str | None = None, with_color: bool = False, with_steps: bool = False,
                    with_end_reason: bool = False) -> dict:
    """A trace (ours or any) as the EXR channels of an external result in ``convention``: the inverse of
    :func:`read_result`, for round trips and as an example of the layout.

    Returns
    -------
    dict of str to (H, W) float32 arrays (and ``steps.Y`` float32 counts)
    """
    c = conventions.check_convention(convention)
    hit = np.asarray(trace.hit, dtype=bool)
    x = np.asarray(trace.hit_pixel[..., 0], dtype=np.float64)
    y = np.asarray(trace.hit_pixel[..., 1], dtype=np.float64)
    px, py = np.nan_to_num(x, nan=0.5), np.nan_to_num(y, nan=0.5)
    if coordinates == "uv":
        a, b = conventions.uv_from_pixels(px, py, camera, c)
        layer, names = "hit_uv", ("U", "V")
    elif coordinates == "pixels":
        a, b = conventions.pixels_from_ours(px, py, camera, c)
        layer, names = "hit_pixel", ("X", "Y")
    else:
        raise ValueError(f"coordinates must be 'uv' or 'pixels', not {coordinates!r}")
    zero = np.float32(0)
    channels = {"hit.A": hit.astype(np.float32),
                f"{layer}.{names[0]}": np.where(hit, a, 0).astype(np.float32),
                f"{layer}.{names[1]}": np.where(hit, b, 0).astype(np.float32)}
    linear = -np.asarray(trace.hit_position[..., 2], dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = conventions.depth_from_ours(np.where(hit, linear, 1.0), camera, c, kind=depth_kind, px=px, py=py)
    channels["hit_depth.Z"] = np.where(hit, depth, 0).astype(np.float32)
    if with_color:
        for i, channel in enumerate("RGB"):
            channels[f"color.{channel}"] = np.where(hit, trace.color[..., i], zero).astype(np.float32)
    if with_steps:
        channels["steps.Y"] = np.asarray(trace.steps, dtype=np.float32)
    if with_end_reason:
        channels["end_reason.Y"] = np.asarray(trace.end_reason, dtype=np.float32)
    return channels


def write_result(path: str | os.PathLike, trace, camera, convention: str = "opengl", **options) -> None:
    """Write :func:`result_channels` as an EXR at ``path`` (atomically)."""
    from .atomic import OutputSet
    from .exr import write_exr

    path = Path(path)
    with OutputSet(path.parent, command="write", manifest=False) as out:
        write_exr(out.path(path.name), result_channels(trace, camera, convention, **options),
                  {"convention": conventions.check_convention(convention).name})


# ------------------------------------------------------------------ self-checks
def _share_on_truth(hit_pixel, hit, target, candidates, pixels: float) -> tuple[float, int]:
    """Share of the claimed hits among ``candidates`` within ``pixels`` of ``target``, and their count."""
    chosen = hit & candidates
    count = int(chosen.sum())
    if count == 0:
        return 0.0, 0
    distance = np.linalg.norm(hit_pixel[chosen] - target[chosen], axis=-1)
    return float(np.mean(distance <= pixels)), count


def _conventions_where(**facts) -> list[str]:
    """Names of the conventions whose attributes equal ``facts``."""
    return [name for name, c in conventions.CONVENTIONS.items()
            if all(getattr(c, key) == value for key, value in facts.items())]


def self_checks(result: ImportedResult, gbuffer, truth, *, categories=None, tolerance=None) -> list[str]:
    """One-line warnings where an imported result looks written in another convention than stated.

    - **Hits**: of the claimed hits on pixels whose truth is *visible*, the share
      that lands within ``tolerance.pixels`` of the truth's hit, as stated and
      with y flipped, x flipped, or both; an other reading that puts at least
      :data:`SUSPECT_SHARE` of them there, and twice as many as stated, is named
      with the conventions it matches.
    - **Hit depth**: the ray's depth at a screen-space hit lies on the depth
      buffer there; where the median relative difference to our depth exceeds
      :data:`DEPTH_DISAGREEMENT`, the reversed (or not reversed) reading and
      the other depth kinds are tried.
    - **Depth buffer**: positions rebuilt from the engine's own depth, against ours.
    - **Normals**: the engine's normals against normals from the gradients of
      our depth buffer, as stated and as world-space or flipped.

    Parameters
    ----------
    result : ImportedResult
    gbuffer, truth
        Of the render directory.
    categories : (H, W) uint8, optional
        :func:`ssrtruth.categories.truth_categories` where computed already.
    tolerance : ErrorTolerance, optional

    Returns
    -------
    list of str
        Each names the result and what would fit better; empty when nothing looks wrong.
    """
    from .categories import Category, truth_categories
    from .classes import ErrorTolerance

    tolerance = tolerance or ErrorTolerance()
    camera = gbuffer.camera
    c = conventions.check_convention(result.description["convention"])
    label = f"{result.name} ({result.description['source']})"
    warnings = []
    if categories is None:
        categories = truth_categories(gbuffer, truth, tolerance=tolerance.category)
    visible = (np.asarray(categories) == Category.VISIBLE) & np.asarray(truth.hit, dtype=bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        target = camera.view_to_pixel(np.asarray(truth.hit_position, dtype=np.float64))[..., :2]
    stated, count = _share_on_truth(result.hit_pixel, result.hit, target, visible, tolerance.pixels)
    if count >= 10:
        w, h = camera.width, camera.height
        readings = {"y flipped": lambda p: np.stack([p[..., 0], h - p[..., 1]], axis=-1),
                    "x flipped": lambda p: np.stack([w - p[..., 0], p[..., 1]], axis=-1),
                    "x and y flipped": lambda p: np.stack([w - p[..., 0], h - p[..., 1]], axis=-1)}
        best = max(((name, _share_on_truth(flip(result.hit_pixel), result.hit, target, visible,
                                           tolerance.pixels)[0]) for name, flip in readings.items()),
                   key=lambda item: item[1])
        if best[1] >= SUSPECT_SHARE and best[1] >= 2 * stated:
            hint = ""
            if best[0] == "y flipped":
                others = _conventions_where(texture_y_down=not c.texture_y_down)
                hint = f"; texture y points {'up' if c.texture_y_down else 'down'} in " + ", ".join(others)
            warnings.append(f"{label}: its hits look {best[0]} for --convention {c.name}: {100 * stated:.0f} % of "
                            f"its hits on visible reflections land on the truth's hit as read, "
                            f"{100 * best[1]:.0f} % {best[0]}{hint}")
    depth_at = np.asarray(gbuffer.position, dtype=np.float64)[..., 2] * -1.0
    if result.hit_depth is not None and "hit_depth" in result.raw:
        chosen = result.hit & np.isfinite(result.hit_pixel).all(axis=-1)
        if chosen.sum() >= 10:
            rows = np.clip(np.floor(result.hit_pixel[chosen][:, 1]), 0, camera.height - 1).astype(np.int64)
            cols = np.clip(np.floor(result.hit_pixel[chosen][:, 0]), 0, camera.width - 1).astype(np.int64)
            ours = depth_at[rows, cols]
            warnings += _depth_warnings(f"{label}: hit_depth", result.raw["hit_depth"][chosen], ours, camera, c,
                                        result.description["depth"], px=result.hit_pixel[chosen][:, 0],
                                        py=result.hit_pixel[chosen][:, 1])
    valid = np.asarray(gbuffer.valid, dtype=bool)
    if result.depth is not None and "depth" in result.raw and valid.sum() >= 10:
        px, py = camera.pixel_centres()
        warnings += _depth_warnings(f"{label}: depth", result.raw["depth"][valid], depth_at[valid], camera, c,
                                    result.description["depth"], px=px[valid], py=py[valid])
    if result.normal is not None:
        warnings += _normal_warnings(label, result, gbuffer, c)
    return warnings


def _median_relative(linear, ours) -> float:
    with np.errstate(invalid="ignore", divide="ignore"):
        difference = np.abs(linear - ours) / ours
    difference = difference[np.isfinite(difference)]
    return float(np.median(difference)) if difference.size else math.inf


def _depth_warnings(what: str, raw, ours, camera, c, kind: str, *, px, py) -> list[str]:
    """A warning where ``raw`` depths, read as ``kind`` in ``c``, disagree with our linear depths ``ours``,
    naming the reading that agrees where one does."""
    def read(convention, depth_kind):
        with np.errstate(invalid="ignore", divide="ignore"):
            return conventions.linear_depth_to_ours(raw, camera, convention, kind=depth_kind, px=px, py=py)

    stated = _median_relative(read(c, kind), ours)
    if stated <= DEPTH_DISAGREEMENT:
        return []
    alternatives = {}
    flipped = _conventions_where(reverse_z=not c.reverse_z)
    if kind == "device" and flipped:
        alternatives[f"--convention {flipped[0]} ({'not ' if c.reverse_z else ''}reversed depth)"] = \
            _median_relative(read(flipped[0], "device"), ours)
    for other in conventions.DEPTH_KINDS:
        if other != kind:
            alternatives[f"--ssr-depth {other}"] = _median_relative(read(c, other), ours)
    better = min(alternatives.items(), key=lambda item: item[1]) if alternatives else None
    line = (f"{what} differs from our depth by a median {100 * stated:.1f} % as {kind} depth of "
            f"--convention {c.name}")
    if better is not None and better[1] <= DEPTH_DISAGREEMENT:
        line += f"; {better[0]} fits (median {100 * better[1]:.2f} %)"
    return [line]


def _gradient_normals(position: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """View-space normals from the cross product of the position's central differences, and where they are
    defined (every neighbour valid, the surface continuous)."""
    dx = np.zeros_like(position)
    dy = np.zeros_like(position)
    dx[:, 1:-1] = position[:, 2:] - position[:, :-2]
    dy[1:-1] = position[2:] - position[:-2]
    normal = np.cross(dy, dx)  # rows grow downwards: dy points down the image, so dy x dx faces the camera
    length = np.linalg.norm(normal, axis=-1)
    defined = np.zeros_like(valid)
    inner = valid[1:-1, 1:-1] & valid[:-2, 1:-1] & valid[2:, 1:-1] & valid[1:-1, :-2] & valid[1:-1, 2:]
    defined[1:-1, 1:-1] = inner
    # Depth discontinuities (silhouettes) give no surface normal.
    depth = -position[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        jump = np.zeros_like(valid)
        jump[1:-1, 1:-1] = (np.maximum(np.abs(depth[2:, 1:-1] - depth[:-2, 1:-1]),
                                       np.abs(depth[1:-1, 2:] - depth[1:-1, :-2])) > 0.05 * depth[1:-1, 1:-1])
    defined &= ~jump & (length > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = normal / length[..., None]
    return normal, defined


def _normal_warnings(label: str, result: ImportedResult, gbuffer, c) -> list[str]:
    gradient, defined = _gradient_normals(np.asarray(gbuffer.position, dtype=np.float64),
                                          np.asarray(gbuffer.valid, dtype=bool))
    defined &= np.isfinite(result.normal).all(axis=-1)
    if defined.sum() < 10:
        return []

    def median_angle(normals) -> float:
        lengths = np.linalg.norm(normals[defined], axis=-1)
        cosine = np.sum(normals[defined] * gradient[defined], axis=-1) / np.where(lengths > 0, lengths, 1.0)
        return float(np.degrees(np.median(np.arccos(np.clip(cosine, -1.0, 1.0)))))

    stated = median_angle(result.normal)
    if stated <= NORMAL_DISAGREEMENT_DEGREES:
        return []
    raw_space = result.description["normals"]
    alternatives = {"flipped (pointing away from the surface)": median_angle(-result.normal)}
    camera = gbuffer.camera
    # The same values read in the other space: undo our conversion, redo it the other way.
    given = conventions.normals_from_ours(result.normal, camera, c, space=raw_space)
    other = "world" if raw_space == "view" else "view"
    alternatives[f"--ssr-normals {other}"] = median_angle(conventions.normals_to_ours(given, camera, c, space=other))
    better = min(alternatives.items(), key=lambda item: item[1])
    line = (f"{label}: normal is a median {stated:.0f} degrees from the normals of our depth buffer's gradients "
            f"as {raw_space}-space normals of --convention {c.name}")
    if better[1] <= NORMAL_DISAGREEMENT_DEGREES:
        line += f"; {better[0]} fits (median {better[1]:.0f} degrees)"
    return [line]
