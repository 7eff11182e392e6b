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
from .ssr_params import METHODS, NEAR_CLIP_MARGIN, SSRParams

__all__ = ["Trace", "trace", "check_gbuffer", "reflection_directions"]

_MARCH, _REFINE, _DONE = 0, 1, 2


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
        Layer("color", "reflection", "RGB"),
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


def reflection_directions(gbuffer: GBuffer) -> np.ndarray:
    """Unit view-space mirror directions ``R = V - 2 (N.V) N`` of every pixel, (H, W, 3) float32."""
    from .optics import reflect

    p = gbuffer.position.astype(np.float64)
    v = p / np.maximum(np.linalg.norm(p, axis=-1, keepdims=True), 1e-30)
    r = reflect(v, gbuffer.normal.astype(np.float64))
    return (r / np.maximum(np.linalg.norm(r, axis=-1, keepdims=True), 1e-30)).astype(np.float32)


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

    h, w = camera.height, camera.width
    rows, cols = np.nonzero(gbuffer.reflective)
    count = rows.size
    start = time.perf_counter()
    if count == 0:
        outputs = {"hit": np.zeros(0, bool), "s": np.zeros(0, np.float32), "k": np.zeros(0, np.uint32),
                   "b": np.zeros(0, np.uint32)}
        setup = None
    else:
        origin = gbuffer.position[rows, cols].astype(np.float32)
        direction = reflection_directions(gbuffer)[rows, cols]
        scene_depth = gbuffer.linear_depth if params.depth == "linear" else gbuffer.depth
        setup, outputs = _march(xp, dr, camera, params, method, origin, direction,
                                np.ascontiguousarray(scene_depth, dtype=np.float32).ravel())
    seconds = time.perf_counter() - start

    hit = np.zeros((h, w), bool)
    hit_pixel = np.full((h, w, 2), np.nan, np.float32)
    hit_position = np.zeros((h, w, 3), np.float32)
    march_steps = np.zeros((h, w), np.int32)
    refine_steps = np.zeros((h, w), np.int32)
    if count:
        found = outputs["hit"]
        hit[rows, cols] = found
        march_steps[rows, cols] = outputs["k"]
        refine_steps[rows, cols] = outputs["b"]
        xy = np.where(found[:, None], outputs["pixel"], np.nan)
        hit_pixel[rows, cols] = xy
        hit_position[rows, cols] = np.where(found[:, None], outputs["position"], 0.0)
    color = np.zeros((h, w, 3), np.float32)
    confidence = np.zeros((h, w), np.float32)
    if hit.any():
        x, y = hit_pixel[hit][:, 0], hit_pixel[hit][:, 1]
        fetch_rows = np.clip(np.floor(y).astype(np.int64), 0, h - 1)
        fetch_cols = np.clip(np.floor(x).astype(np.int64), 0, w - 1)
        color[hit] = gbuffer.color[fetch_rows, fetch_cols]
        confidence[hit] = edge_confidence(x, y, w, h, params.edge_fade)
    return Trace(method=method, params=params, hit=hit, hit_pixel=hit_pixel, hit_position=hit_position,
                 march_steps=march_steps, refine_steps=refine_steps, color=color, confidence=confidence,
                 seconds=seconds)


def edge_confidence(x, y, width: int, height: int, edge_fade: float) -> np.ndarray:
    """The thesis's screen-edge fade: 1 inside, falling linearly to 0 at the border."""
    if edge_fade <= 0:
        return np.ones_like(np.asarray(x, dtype=np.float32))
    edge = np.minimum(np.minimum(x, width - x), np.minimum(y, height - y))
    return np.clip(edge / (edge_fade * min(width, height)), 0.0, 1.0).astype(np.float32)


def _march(xp, dr, camera: Camera, params: SSRParams, method: str, origin: np.ndarray, direction: np.ndarray,
           scene_depth: np.ndarray):
    """One symbolic loop over all rays; returns the set-up and numpy outputs."""
    Float, UInt32, Bool, Array3f = xp.Float, xp.UInt32, xp.Bool, xp.Array3f
    w, h = camera.width, camera.height
    depth_tex = Float(scene_depth)
    p = Array3f(*(Float(np.ascontiguousarray(origin[:, c])) for c in range(3)))
    r = Array3f(*(Float(np.ascontiguousarray(direction[:, c])) for c in range(3)))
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

        def point(s):
            k = k0 + s * (k1 - k0)
            z = -1.0 / k
            ray_depth = camera.window_depth(z) if ndc else -z
            return x0 + s * (x1 - x0), y0 + s * (y1 - y0), ray_depth

        def position(s):
            k = k0 + s * (k1 - k0)
            return (p * k0 + s * (end * k1 - p * k0)) / k
    else:
        ds = dr.opaque(Float, params.view_step) + Float(0.0) * p.x
        s_end = length

        def point(s):
            q = p + r * s
            x, y, depth = camera.project(q.x, q.y, q.z)
            return x, y, (depth if ndc else -q.z)

        def position(s):
            return p + r * s

    def sample(s, active):
        x, y, ray_depth = point(s)
        off = (x < 0) | (x >= w) | (y < 0) | (y >= h)
        index = UInt32(dr.floor(y)) * w + UInt32(dr.floor(x))
        scene = dr.gather(Float, depth_tex, index, active & ~off)
        delta = dr.select(off, dr.inf, ray_depth - scene)
        return off, delta

    n = dr.width(p.x)
    zero = dr.zeros(Float, n)
    state = (dr.select(usable, UInt32(_MARCH), UInt32(_DONE)), dr.zeros(UInt32, n), dr.zeros(UInt32, n),
             dr.zeros(UInt32, n), zero, zero, zero + dr.inf, zero, dr.zeros(Bool, n))

    def cond(mode, k, b, rounds, lo, hi, delta_hi, s_hit, hit):
        return mode != _DONE

    def body(mode, k, b, rounds, lo, hi, delta_hi, s_hit, hit):
        marching = mode == _MARCH
        refining = mode == _REFINE
        k = dr.select(marching, k + 1, k)
        s_march = Float(k) * ds
        exhausted = marching & ((k > max_steps) | (s_march > s_end))
        mid = (lo + hi) * 0.5
        s = dr.select(refining, mid, s_march)
        active = (marching & ~exhausted) | refining
        off, delta = sample(s, active)
        behind = delta >= 0
        stop = exhausted | (marching & off)
        enter = marching & ~exhausted & ~off & behind
        lo = dr.select(enter, s_march - ds, lo)
        hi = dr.select(enter, s_march, hi)
        delta_hi = dr.select(enter, delta, delta_hi)
        rounds = dr.select(enter, 0, rounds)
        # One bisection step for refining lanes (off-screen counts as behind).
        b = dr.select(refining, b + 1, b)
        rounds = dr.select(refining, rounds + 1, rounds)
        towards = refining & (off | behind)
        hi = dr.select(towards, mid, hi)
        delta_hi = dr.select(towards, delta, delta_hi)
        lo = dr.select(refining & ~(off | behind), mid, lo)
        deciding = (enter & (binary_steps == 0)) | (refining & (rounds >= binary_steps))
        accept = deciding & (delta_hi <= thickness)
        hit = hit | accept
        s_hit = dr.select(accept, hi, s_hit)
        mode = dr.select(stop, _DONE, mode)
        mode = dr.select(enter & ~deciding, _REFINE, mode)
        mode = dr.select(deciding, dr.select(accept, _DONE, _MARCH), mode)
        return mode, k, b, rounds, lo, hi, delta_hi, s_hit, hit

    mode, k, b, rounds, lo, hi, delta_hi, s_hit, hit = dr.while_loop(state, cond, body)
    x, y, _ = point(s_hit)
    q = position(s_hit)
    dr.eval(hit, k, b, x, y, q)
    outputs = {"hit": hit.numpy().astype(bool), "k": k.numpy().astype(np.int32), "b": b.numpy().astype(np.int32),
               "pixel": np.stack([x.numpy(), y.numpy()], axis=1).astype(np.float32),
               "position": np.stack([q.x.numpy(), q.y.numpy(), q.z.numpy()], axis=1).astype(np.float32)}
    return None, outputs
