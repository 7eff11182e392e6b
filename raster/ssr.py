"""The SSR pass in GLSL: the ``screen`` and ``view`` marches of
:mod:`ssrtruth.ssr_params` as one fragment pass over a G-buffer on the GPU.

The shader (``raster/shaders/ssr_fragment.glsl``) is the twin of the Dr.Jit
kernel :func:`ssrtruth.ssr.trace`: the same set-up, projection, sample
positions, state machine and outputs, in float32 as Dr.Jit computes them. The
method and the depth mode are compile-time variants; every numeric parameter
is a uniform, so new parameter values reuse the compiled program.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ssrtruth.buffers import Trace
from ssrtruth.camera import Camera
from ssrtruth.exceptions import InputError
from ssrtruth.ssr_params import NEAR_CLIP_MARGIN, SCREEN_PHASE, SSRParams
from ssrtruth.vocabulary import EndReason, Method, check_method

from .context import check_errors, release_framebuffers
from .programs import fullscreen_pass, program
from .textures import GBufferTextures, read_image

__all__ = ["SSRTextures", "fused_fma", "read_trace", "ssr_pass", "trace"]

VERTEX_SHADER = "fullscreen_vertex"
_TARGETS_KEY = "ssrtruth.ssr.targets"
_FUSED_FMA_KEY = "ssrtruth.ssr.fused_fma"


@dataclass(eq=False)
class SSRTextures:
    """What the SSR pass wrote, one texel per pixel, W x H, GL row order.

    Attributes
    ----------
    camera : Camera
    method : str
        A name of :data:`ssrtruth.vocabulary.METHODS`.
    params : SSRParams
        Resolved for the camera.
    result : RGBA32F texture
        r, g: screen coordinates of the hit (pixels; x right, y down from the
        top, as :meth:`Camera.project`); b: 1 with a hit, else 0; a: the
        edge-fade confidence in [0, 1]. All 0 without a hit.
    hit_position : RGBA32F texture
        xyz: view-space point of the ray at the hit (scene units); 0 without one.
    steps : RGBA32I texture
        March steps, refinement steps (as :class:`~ssrtruth.buffers.Trace`
        counts them), the :class:`~ssrtruth.vocabulary.EndReason`, 0.
    color : RGBA32F texture
        rgb: G-buffer colour at the hit pixel ``(floor(y), floor(x))``; 0 without a hit.
    framebuffer : moderngl.Framebuffer
        The four textures as colour attachments 0-3.
    """

    camera: Camera
    method: str
    params: SSRParams
    result: object
    hit_position: object
    steps: object
    color: object
    framebuffer: object
    _cache: dict | None = None
    _cache_key: tuple | None = None

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return self.camera.size

    def release(self) -> None:
        """Free the textures (and drop them from the context's reusable targets)."""
        cached = self._cache.get(self._cache_key) if self._cache is not None else None
        if cached is not None and cached[0] is self.result:
            del self._cache[self._cache_key]
        release_framebuffers(self.framebuffer.ctx, self.framebuffer)
        for texture in (self.result, self.hit_position, self.steps, self.color):
            texture.release()
        self._cache = None


def _glsl_method(name: str) -> Method:
    """The method's registry entry; :class:`InputError` where it has no GLSL pass."""
    method = check_method(name)
    if method.glsl_shader is None:
        raise InputError.for_parameter("method", name, "has no GLSL pass in the raster pipeline")
    return method


def fused_fma(ctx) -> bool:
    """Whether the driver's GLSL ``fma()`` on floats is fused (one rounding).

    Mesa's llvmpipe lowers it to a multiply and an add; the SSR shader then
    emulates the fma in double precision (``SSR_EXACT_FMA``) to round as
    Dr.Jit does. Probed once per context with a 1-pixel pass.
    """
    extra = ctx.extra
    if _FUSED_FMA_KEY not in extra:
        probe = program(ctx, VERTEX_SHADER, "ssr_fragment", defines={"SSR_FMA_PROBE": 1})
        target = ctx.texture((1, 1), 4, dtype="f4")
        framebuffer = ctx.framebuffer(color_attachments=[target])
        try:
            # (1 + 2^-12)^2 = 1 + 2^-11 + 2^-24: the last term is lost unless fused.
            a = 1.0 + 2.0**-12
            probe["probe"].value = (a, a, -(1.0 + 2.0**-11))
            fullscreen_pass(ctx, probe, framebuffer)
            value = float(np.frombuffer(target.read(), dtype=np.float32)[0])
        finally:
            release_framebuffers(ctx, framebuffer)
            target.release()
        check_errors(ctx, "the fma probe")
        extra[_FUSED_FMA_KEY] = value == 2.0**-24
    return extra[_FUSED_FMA_KEY]


def _defines(ctx, method: Method, params: SSRParams) -> dict:
    defines = dict(method.glsl_defines)
    defines.update({f"END_REASON_{reason.name}": int(reason) for reason in EndReason})
    if params.depth == "ndc":
        defines["SSR_DEPTH_NDC"] = 1
    if not fused_fma(ctx):
        defines["SSR_EXACT_FMA"] = 1
    return defines


def _camera_uniforms(camera: Camera) -> dict:
    """The constants of :meth:`Camera.project` and :meth:`Camera.window_depth`,
    rounded to float32 as Dr.Jit rounds them when they enter a kernel.

    They are read off the camera's projection matrix, whose entries are the same
    doubles (``P[2, 2] = -(f + n) / (f - n)`` and ``P[2, 3] = -2 f n / (f - n)``
    exactly, IEEE negation being exact).
    """
    matrix = camera.projection_matrix
    return {
        "size": (camera.width, camera.height),
        "size_float": (float(camera.width), float(camera.height)),
        "projection_scale": (float(matrix[0, 0]), float(matrix[1, 1])),
        "window_depth_terms": (-float(matrix[2, 2]), -float(matrix[2, 3])),
        "near_limit": -NEAR_CLIP_MARGIN * camera.near,
    }


def _parameter_uniforms(params: SSRParams, camera: Camera) -> dict:
    """Resolved parameters as the shader's uniforms (derived values computed in
    double, as the Dr.Jit kernel computes them before rounding to float32)."""
    fade = 1.0 / (params.edge_fade * min(camera.width, camera.height)) if params.edge_fade > 0 else 0.0
    return {
        "phase": SCREEN_PHASE,
        "max_steps": int(params.max_steps),
        "binary_steps": int(params.binary_steps),
        "thickness": float(params.thickness),
        "view_step": float(params.view_step),
        "max_distance": float(params.max_distance),
        "min_hit_distance_squared": float(params.min_hit_distance) ** 2,
        "edge_fade_scale": fade,
        # dda (McGuire & Mara 2014)
        "stride": float(params.stride),
        "jitter": float(params.jitter),
        # linear (Bevy, h3r2tic)
        "linear_steps": int(params.linear_steps),
        "linear_exponent": float(params.linear_exponent),
        "bisection_steps": int(params.bisection_steps),
        "use_secant": int(params.use_secant),
        "linear_jitter": int(params.linear_jitter),
    }


def _targets(ctx, size: tuple[int, int], method: str, reuse: bool):
    """Result textures and their framebuffer; kept in ``ctx.extra`` per size
    and method when ``reuse``."""
    cache = ctx.extra.setdefault(_TARGETS_KEY, {})
    key = (size, method)
    if reuse and key in cache:
        return cache[key], cache, key
    result = ctx.texture(size, 4, dtype="f4")
    hit_position = ctx.texture(size, 4, dtype="f4")
    steps = ctx.texture(size, 4, dtype="i4")
    color = ctx.texture(size, 4, dtype="f4")
    framebuffer = ctx.framebuffer(color_attachments=[result, hit_position, steps, color])
    targets = (result, hit_position, steps, color, framebuffer)
    if reuse:
        cache[key] = targets
        return targets, cache, key
    return targets, None, None


def ssr_pass(ctx, textures: GBufferTextures, *, method: str = "screen", params: SSRParams | None = None,
             reuse: bool = True, pyramid=None) -> SSRTextures:
    """Run an SSR method over a G-buffer on the GPU.

    Parameters
    ----------
    ctx : moderngl.Context
        From :func:`ssrtruth.raster.create_context`.
    textures : GBufferTextures
        The G-buffer (position, normal, colour and the depth the mode compares).
    method : str
        A name of :data:`ssrtruth.vocabulary.METHODS` with a GLSL pass.
    params : SSRParams, optional
        Resolved for ``textures.camera``; default :class:`SSRParams()`.
    reuse : bool
        Draw into the context's render targets for this size and method (kept
        across frames; the next pass of the same size and method overwrites
        them, so read them first). ``False``: new textures owned by the result.
    pyramid : moderngl.Texture, optional
        Methods that read a min-depth pyramid (``hiz``): one already built for
        ``textures`` by :func:`ssrtruth.raster.pyramid.pyramid_pass` (so that a
        caller can time it apart); default: built here, before the march.

    Returns
    -------
    SSRTextures
        Nothing is read back; see :func:`read_trace`.

    Raises
    ------
    InputError
        For an unknown method (one line).
    RasterError
        If the shader does not compile or GL records an error.
    """
    entry = _glsl_method(method)
    camera = textures.camera
    params = (params or SSRParams()).resolved(camera)
    prog = program(ctx, VERTEX_SHADER, entry.glsl_shader, defines=_defines(ctx, entry, params))
    uniforms = {**_camera_uniforms(camera), **_parameter_uniforms(params, camera)}
    for name, value in uniforms.items():
        if name in prog:  # unused uniforms are optimised away by the compiler
            prog[name].value = value
    depth = textures.linear_depth if params.depth == "linear" else textures.depth
    bindings = (("position_texture", textures.position), ("normal_texture", textures.normal),
                ("depth_texture", depth), ("color_texture", textures.color))
    # hiz (FidelityFX SSSR, Uludag 2014): the min-depth pyramid pass, then the march
    from .pyramid import pyramid_pass, uses_pyramid

    if uses_pyramid(entry):
        from ssrtruth.ssr_params import HIZ_CROSS_EPSILON

        if pyramid is None:
            pyramid = pyramid_pass(ctx, textures, levels=params.hiz_levels)
        bindings += (("pyramid_texture", pyramid),)
        for name, value in (("top_level", int(params.hiz_levels) - 1), ("cross_epsilon", HIZ_CROSS_EPSILON)):
            if name in prog:
                prog[name].value = value
    # A depth attachment read with texelFetch must not be in compare mode.
    compare = depth.compare_func if getattr(depth, "depth", False) else ""
    if compare:
        depth.compare_func = ""
    try:
        for unit, (name, texture) in enumerate(bindings):
            texture.use(location=unit)
            if name in prog:
                prog[name].value = unit
        (result, hit_position, steps, color, framebuffer), cache, key = _targets(ctx, camera.size, method, reuse)
        fullscreen_pass(ctx, prog, framebuffer)
    finally:
        if compare:
            depth.compare_func = compare
    check_errors(ctx, f"the SSR pass ({method})")
    return SSRTextures(camera=camera, method=method, params=params, result=result, hit_position=hit_position,
                       steps=steps, color=color, framebuffer=framebuffer, _cache=cache, _cache_key=key)


def read_trace(ssr: SSRTextures, *, seconds: float = 0.0) -> Trace:
    """Read an SSR pass back as the :class:`~ssrtruth.buffers.Trace` the Dr.Jit kernel returns.

    Parameters
    ----------
    ssr : SSRTextures
    seconds : float
        Stored in ``Trace.seconds``.

    Returns
    -------
    Trace
        ``hit`` (H, W) bool; ``hit_pixel`` (H, W, 2) float32, NaN without a
        hit; ``hit_position`` (H, W, 3) float32, 0 without; ``march_steps``,
        ``refine_steps`` (H, W) int32; ``color`` (H, W, 3) float32, 0 without;
        ``confidence`` (H, W) float32, 0 without; ``end_reason`` (H, W) int32,
        an :class:`~ssrtruth.vocabulary.EndReason` code (0 where not traced).
        Rows top-down.
    """
    result = read_image(ssr.result)
    hit = result[..., 2] > 0.5
    steps = read_image(ssr.steps, dtype=np.int32)
    check_errors(ssr.framebuffer.ctx, "reading the SSR pass back")
    where = hit[..., None]
    return Trace(
        method=ssr.method, params=ssr.params, hit=hit,
        hit_pixel=np.where(where, result[..., :2], np.float32(np.nan)).astype(np.float32),
        hit_position=np.where(where, read_image(ssr.hit_position, components=3), 0).astype(np.float32),
        march_steps=np.ascontiguousarray(steps[..., 0]), refine_steps=np.ascontiguousarray(steps[..., 1]),
        end_reason=np.ascontiguousarray(steps[..., 2]),
        color=np.where(where, read_image(ssr.color, components=3), 0).astype(np.float32),
        confidence=np.where(hit, result[..., 3], 0).astype(np.float32), seconds=float(seconds))


def trace(ctx, textures: GBufferTextures, *, method: str = "screen", params: SSRParams | None = None) -> Trace:
    """:func:`ssr_pass` and :func:`read_trace` in one call.

    ``Trace.seconds`` is the wall time of the pass alone (``ctx.finish()``
    before and after), without compiling the program or reading back.
    """
    entry = _glsl_method(method)
    resolved = (params or SSRParams()).resolved(textures.camera)
    program(ctx, VERTEX_SHADER, entry.glsl_shader, defines=_defines(ctx, entry, resolved))  # compiled untimed
    ctx.finish()
    start = time.perf_counter()
    ssr = ssr_pass(ctx, textures, method=method, params=params)
    ctx.finish()
    seconds = time.perf_counter() - start
    return read_trace(ssr, seconds=seconds)
