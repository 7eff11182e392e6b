"""SSR kernels in Dr.Jit: the thesis's screen-space and view-space marches.

The algorithm is specified in :mod:`ssrtruth.ssr_params`; each method is one
symbolic ``dr.while_loop`` over the reflective pixels, a state machine that
marches and refines by bisection. Parameters that change between calls enter
the kernel through ``dr.opaque``, so the kernel is compiled once per camera and
re-used for other parameter values.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from .buffers import GBuffer, Layer, _Layered
from .camera import Camera
from .exceptions import InputError
from ._array import clip, minimum
from .optics import reflect
from .ssr_params import METHODS, NEAR_CLIP_MARGIN, SCREEN_PHASE, SSRParams

__all__ = ["Trace", "trace", "check_gbuffer", "edge_confidence"]


@dataclass(eq=False)
class Trace(_Layered):
    """What an SSR method found for every pixel.

    Attributes
    ----------
    method : str
    params : SSRParams
        With ``None`` defaults resolved for the camera.
    hit : (H, W) bool
    hit_pixel : (H, W, 2) float32
        Screen coordinates (pixels, x then y) of the hit; NaN without a hit.
    hit_position : (H, W, 3) float32
        View-space point of the ray at the hit; 0 without one.
    march_steps, refine_steps : (H, W) int32
        Steps taken (the step that stopped the march included).
    color : (H, W, 3) float32
        G-buffer colour at the hit pixel (the reflection SSR sees); 0 without a hit.
    confidence : (H, W) float32
        Screen-edge fade in [0, 1]; 0 without a hit.
    """

    method: str
    params: SSRParams
    hit: np.ndarray
    hit_pixel: np.ndarray
    hit_position: np.ndarray
    march_steps: np.ndarray
    refine_steps: np.ndarray
    color: np.ndarray
    confidence: np.ndarray
    seconds: float = field(default=0.0)

    KIND: ClassVar[str] = "ssr"
    LAYERS: ClassVar[tuple[Layer, ...]] = (
        Layer("color", "ssr", "RGB"),
        Layer("hit", "hit", "A", "mask"),
        Layer("hit_pixel", "hit_pixel", "XY"),
        Layer("hit_position", "hit_position", "XYZ"),
        Layer("march_steps", "steps", "I", "id"),
        Layer("refine_steps", "refine_steps", "I", "id"),
        Layer("confidence", "confidence", "Y"),
    )

    def __post_init__(self):
        self._check_shapes(*self.hit.shape)

    @property
    def steps(self) -> np.ndarray:
        """March plus refinement steps per pixel."""
        return self.march_steps + self.refine_steps


def check_gbuffer(gbuffer: GBuffer, camera: Camera | None = None, *, source: str = "G-buffer") -> None:
    """Refuse G-buffers SSR cannot trace: non-finite depth or normals, or
    positions that do not belong to the camera they claim.

    Raises
    ------
    InputError
    """
    camera = camera or gbuffer.camera
    if camera.size != gbuffer.camera.size:
        raise InputError(f"{source}: size {gbuffer.camera.size} does not match the camera's {camera.size}")
    for name in ("depth", "linear_depth", "normal", "position"):
        value = getattr(gbuffer, name)
        bad = ~np.isfinite(value)
        if bad.any():
            where = np.argwhere(bad)[0]
            raise InputError(f"{source}: {name} has {int(bad.sum())} NaN/Inf values (first at row {where[0]}, "
                             f"column {where[1]})")
    valid = gbuffer.valid
    if not valid.any():
        return
    # A sample of valid pixels must reproject onto their own pixel centres.
    rows, cols = np.nonzero(valid)
    pick = np.linspace(0, rows.size - 1, min(rows.size, 4096)).astype(np.int64)
    rows, cols = rows[pick], cols[pick]
    p = gbuffer.position[rows, cols].astype(np.float64)
    if np.any(p[:, 2] >= 0):
        raise InputError(f"{source}: positions behind the camera; is this a view-space position map?")
    projected = camera.view_to_pixel(p)
    error = np.max(np.abs(projected[:, :2] - np.stack([cols + 0.5, rows + 0.5], axis=1)))
    if error > 0.05:
        raise InputError(f"{source}: positions do not project to their pixels under the camera of the metadata "
                         f"(off by up to {error:.2f} px): G-buffer and camera do not belong together")
    depth_error = np.max(np.abs(projected[:, 2] - gbuffer.depth[rows, cols]))
    if depth_error > 1e-3:
        raise InputError(f"{source}: depth does not match the positions under the camera's near/far "
                         f"(off by up to {depth_error:.2e})")


def trace(gbuffer: GBuffer, camera: Camera | None = None, *, method: str = "screen",
          params: SSRParams | None = None) -> Trace:
    """Trace the reflective pixels of a G-buffer with an SSR method.

    Parameters
    ----------
    gbuffer : GBuffer
    camera : Camera, optional
        Must be the G-buffer's camera (default).
    method : {"screen", "view"}
    params : SSRParams, optional

    Returns
    -------
    Trace
        ``seconds`` holds the kernel's wall time (upload, march, outputs).
    """
    import time

    from . import backend

    if method not in METHODS:
        raise InputError(f"--method {method!r}: unknown SSR method (choose {', '.join(METHODS)})")
    camera = camera or gbuffer.camera
    if camera != gbuffer.camera:
        raise InputError("camera: differs from the G-buffer's camera")
    check_gbuffer(gbuffer, camera)
    params = (params or SSRParams()).resolved(camera)
    xp = backend.array_module()
    import drjit as dr

    start = time.perf_counter()
    out = _march(xp, dr, gbuffer, params, method)
    seconds = time.perf_counter() - start
    h, w = camera.height, camera.width
    return Trace(method=method, params=params, hit=out["hit"].reshape(h, w),
                 hit_pixel=out["hit_pixel"].reshape(h, w, 2), hit_position=out["hit_position"].reshape(h, w, 3),
                 march_steps=out["march_steps"].reshape(h, w), refine_steps=out["refine_steps"].reshape(h, w),
                 color=out["color"].reshape(h, w, 3), confidence=out["confidence"].reshape(h, w), seconds=seconds)


def edge_confidence(x, y, width: int, height: int, edge_fade, *, scale=None):
    """The thesis's screen-edge fade: 1 inside, falling linearly to 0 at the
    border over ``edge_fade * min(W, H)`` pixels (numpy or Dr.Jit arrays).

    ``scale`` may pass ``1 / (edge_fade * min(W, H))`` precomputed (an opaque
    kernel input, so that new values reuse the kernel).
    """
    if edge_fade <= 0:
        return x * 0.0 + 1.0
    if scale is None:
        scale = 1.0 / (edge_fade * min(width, height))
    edge = minimum(minimum(x, width - x), minimum(y, height - y))
    return clip(edge * scale, 0.0, 1.0)


def _march(xp, dr, gbuffer: GBuffer, params: SSRParams, method: str) -> dict:
    """One symbolic loop over the reflective pixels; full-size numpy outputs.

    Set-up (view direction, mirror direction), the march, the colour fetch and
    the confidence all run in one Dr.Jit kernel; results are scattered to
    full-size buffers whose numpy views are returned.
    """
    Float, Int32, UInt32, Bool, Array3f = xp.Float, xp.Int32, xp.UInt32, xp.Bool, xp.Array3f
    camera = gbuffer.camera
    w, h = camera.width, camera.height
    pixels = w * h
    scene_depth = gbuffer.linear_depth if params.depth == "linear" else gbuffer.depth
    # Background never occludes and is never hit.
    scene_depth = np.where(gbuffer.valid, scene_depth, np.inf).astype(np.float32)
    depth_tex = Float(scene_depth.ravel())
    reflective = np.flatnonzero(gbuffer.reflective).astype(np.uint32)
    if reflective.size == 0:
        return _empty_outputs(pixels)
    index_of_ray = UInt32(reflective)
    p = dr.gather(Array3f, Float(gbuffer.position.ravel()), index_of_ray)
    normal = dr.gather(Array3f, Float(gbuffer.normal.ravel()), index_of_ray)
    r = dr.normalize(reflect(dr.normalize(p), normal))
    ndc = params.depth == "ndc"
    max_steps = dr.opaque(UInt32, params.max_steps)
    binary_steps = dr.opaque(UInt32, params.binary_steps)
    thickness = dr.opaque(Float, params.thickness)
    max_distance = dr.opaque(Float, params.max_distance)

    # Ray length, shortened so that the end stays in front of the near plane.
    towards_camera = r.z > 0
    length = dr.select(towards_camera,
                       dr.minimum(max_distance, (-NEAR_CLIP_MARGIN * camera.near - p.z) / r.z), max_distance)
    usable = length > 0
    end = p + r * length

    if method == "screen":
        x0, y0, _ = camera.project(p.x, p.y, p.z)
        x1, y1, _ = camera.project(end.x, end.y, end.z)
        k0, k1 = 1.0 / -p.z, 1.0 / -end.z
        span = dr.maximum(dr.maximum(dr.abs(x1 - x0), dr.abs(y1 - y0)), 1e-6)
        ds = 1.0 / span
        s_end = Float(1.0)
        phase = SCREEN_PHASE

        dx, dy, dk = x1 - x0, y1 - y0, k1 - k0
        dr.eval(x0, y0, k0, dx, dy, dk, ds)  # loop inputs, not recomputed per step

        def point(s):
            k = dr.fma(s, dk, k0)
            ray_depth = camera.window_depth(-1.0 / k) if ndc else 1.0 / k
            return dr.fma(s, dx, x0), dr.fma(s, dy, y0), ray_depth

        def position(s):
            k = k0 + s * (k1 - k0)
            return (p * k0 + s * (end * k1 - p * k0)) / k
    else:
        ds = dr.opaque(Float, params.view_step) + Float(0.0) * p.x
        s_end = length
        phase = 0.0

        def point(s):
            q = p + r * s
            x, y, depth = camera.project(q.x, q.y, q.z)
            return x, y, (depth if ndc else -q.z)

        def position(s):
            return p + r * s

    origin_x, origin_y, _ = camera.project(p.x, p.y, p.z)
    min_distance2 = dr.opaque(Float, params.min_hit_distance ** 2)

    def sample(s, active):
        x, y, ray_depth = point(s)
        off = (x < 0) | (x >= w) | (y < 0) | (y >= h)
        index = UInt32(y) * w + UInt32(x)  # truncation is floor for on-screen (non-negative) points
        scene = dr.gather(Float, depth_tex, index, active & ~off)
        delta = dr.select(off, dr.inf, ray_depth - scene)
        near_origin = dr.square(x - origin_x) + dr.square(y - origin_y) < min_distance2
        return off, delta, near_origin

    n = dr.width(p.x)
    zero = dr.zeros(Float, n)

    def refine(enter, s, delta, b):
        """Bisection between the last sample in front and the first behind (lanes in ``enter``)."""
        def cond(lo, hi, delta_hi, rounds, b):
            return enter & (rounds < binary_steps)

        def body(lo, hi, delta_hi, rounds, b):
            mid = (lo + hi) * 0.5
            off, delta_mid, _ = sample(mid, enter)
            towards = off | (delta_mid >= 0)  # off-screen counts as behind, delta = +inf
            return (dr.select(towards, lo, mid), dr.select(towards, mid, hi),
                    dr.select(towards, delta_mid, delta_hi), rounds + 1, b + 1)

        lo, hi, delta_hi, _, b = dr.while_loop((s - ds, s, delta, dr.zeros(UInt32, n), b), cond, body)
        return hi, delta_hi, b

    def cond(k, b, front, hit, s_hit, done):
        return ~done

    def body(k, b, front, hit, s_hit, done):
        k = k + 1
        s = (Float(k) + phase) * ds
        exhausted = (k > max_steps) | (s > s_end)
        off, delta, near_origin = sample(s, ~exhausted)
        on_screen = ~exhausted & ~off
        # Refine only where the ray goes from in front of the depth buffer to behind it.
        crossing = (delta >= 0) & ~near_origin
        enter = on_screen & crossing & front
        front = dr.select(on_screen, ~crossing, front)
        hi, delta_hi, b = refine(enter, s, delta, b)
        accept = enter & (delta_hi <= thickness)
        return k, b, front, hit | accept, dr.select(accept, hi, s_hit), exhausted | off | accept

    state = (dr.zeros(UInt32, n), dr.zeros(UInt32, n), dr.full(Bool, True, n), dr.zeros(Bool, n), zero, ~usable)
    k, b, front, hit, s_hit, done = dr.while_loop(state, cond, body)
    x, y, _ = point(s_hit)
    q = position(s_hit)
    fetch = UInt32(dr.floor(y)) * w + UInt32(dr.floor(x))
    color = dr.gather(Array3f, Float(gbuffer.color.ravel()), fetch, hit)
    fade_scale = dr.opaque(Float, 1.0 / (params.edge_fade * min(w, h))) if params.edge_fade > 0 else None
    confidence = dr.select(hit, edge_confidence(x, y, w, h, params.edge_fade, scale=fade_scale), 0.0)
    # The loop runs in one kernel; the scatters below only copy its results.
    dr.eval(hit, k, b, x, y, q, color, confidence)

    nan = float("nan")
    values = {
        "hit": (Bool, hit, 1, False),
        "hit_pixel": (Float, (dr.select(hit, x, nan), dr.select(hit, y, nan)), 2, nan),
        "hit_position": (Float, dr.select(hit, q, 0.0), 3, 0.0),
        "march_steps": (Int32, Int32(k), 1, 0),
        "refine_steps": (Int32, Int32(b), 1, 0),
        "color": (Float, color, 3, 0.0),
        "confidence": (Float, confidence, 1, 0.0),
    }
    # Materialise every target before the first scatter.
    results = {key: dr.full(kind, fill, pixels * channels) for key, (kind, _, channels, fill) in values.items()}
    dr.eval(*results.values())
    for key, (_, value, channels, _) in values.items():
        if channels == 1:
            dr.scatter(results[key], value, index_of_ray)
        else:
            for c in range(channels):
                dr.scatter(results[key], value[c], index_of_ray * channels + c)
    dr.eval(*results.values())
    return {key: value.numpy() for key, value in results.items()}


def _empty_outputs(pixels: int) -> dict:
    return {"hit": np.zeros(pixels, bool), "hit_pixel": np.full(pixels * 2, np.nan, np.float32),
            "hit_position": np.zeros(pixels * 3, np.float32), "march_steps": np.zeros(pixels, np.int32),
            "refine_steps": np.zeros(pixels, np.int32), "color": np.zeros(pixels * 3, np.float32),
            "confidence": np.zeros(pixels, np.float32)}
