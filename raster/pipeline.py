"""The real-time pipeline end to end: G-buffer, SSR and composite passes over N frames."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ssrtruth.buffers import Cubemap, GBuffer
from ssrtruth.exceptions import InputError

__all__ = ["RasterResult", "pipeline", "summarize_timings"]


@dataclass(eq=False)
class RasterResult:
    """What :func:`pipeline` rendered (the last frame) and how long each pass took.

    Attributes
    ----------
    gbuffer : GBuffer
        The rasterized G-buffer, read back (rows top to bottom).
    traces : dict of str -> ssrtruth.buffers.Trace
        The GLSL SSR result of each method, then of each user shader (by its name).
    composites, reflections : dict of str -> (H, W, 3) float32
        The composite and reflection layer of ``variant`` for each method.
    timings : dict of str -> list of float
        Milliseconds of every frame by pass: ``gbuffer``, ``resolve``,
        ``pyramid-<method>`` (the min-depth pyramid of methods that read one:
        ``hiz``), ``ssr-<method>`` (the march; with a glossy mode all its passes:
        the normal mask, for ``mip`` the colour pyramid and the fetch, for
        ``stochastic`` the K sample, march and accumulation passes and the
        resolve; a user shader's own pass alone), ``composite-<method>``; with
        the depth layers (``params.thickness_mode="backface"`` or
        ``layers=2``) ``back-depth`` (the back-face depth pass), ``layer2``
        (the second layer's depth peel) and ``resolve-layers``.
    renderer : str
        The GL renderer string (``llvmpipe ...`` or the GPU).
    clock : str
        How passes were timed (GL timer queries, or ``ctx.finish()`` and a wall clock).
    """

    gbuffer: GBuffer
    traces: dict
    composites: dict
    reflections: dict
    timings: dict
    renderer: str
    clock: str
    depth_bits: int
    frames: int
    variant: str
    warnings: list = field(default_factory=list)
    shadows: bool = True
    shadow_map_ms: float = 0.0  #: rendering the shadow atlas, once per scene (static lights)
    #: Each user shader's :meth:`~ssrtruth.raster.ssr.UserShader.describe` (file, SHA-256, outputs) by name.
    shaders: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """Median and p90 per pass, and frame time and frames per second per method."""
        summary = summarize_timings(self.timings, [*self.traces])
        summary["shadow_maps"] = {"enabled": self.shadows, "once_ms": self.shadow_map_ms}
        return summary


def summarize_timings(timings: dict, methods: Sequence[str]) -> dict:
    passes = {name: {"median_ms": float(np.median(values)), "p90_ms": float(np.percentile(values, 90)),
                     "frames": len(values)} for name, values in timings.items()}
    frame = {}
    for method in methods:
        # pyramid-<method>: the min-depth pyramid pass of methods that read one (hiz), timed apart;
        # back-depth, layer2, resolve-layers: the depth layers' passes (thickness_mode, layers), once a frame
        parts = ["gbuffer", "back-depth", "layer2", "resolve", "resolve-layers", f"pyramid-{method}",
                 f"ssr-{method}", f"composite-{method}"]
        total = sum(passes[p]["median_ms"] for p in parts if p in passes)
        frame[method] = {"frame_ms": total, "fps": 1000.0 / total if total > 0 else float("inf")}
    return {"passes": passes, "frames": frame}


def pipeline(scene, view: str | None = None, size: tuple[int, int] | None = None, *,
             methods: Sequence[str] = ("screen", "view"), params=None, depth_bits: int = 24, frames: int = 1,
             cubemap: Cubemap | None = None, cubemap_size: int = 128, variant: str = "ssr+pccm",
             blend_mode: str = "fade", blur: float = 0.0, mirror: Sequence[str] | None = None,
             shadows: bool = True, shaders: Sequence = (), ctx=None, billboards=None) -> RasterResult:
    """Render a view as a game would: G-buffer, SSR for each method, composite.

    Parameters
    ----------
    scene : ssrtruth.gt.Scene or str
        A loaded scene, a bundled name or a path.
    view, size
        As for :func:`ssrtruth.gt.render`.
    methods : sequence of str
        Names of :data:`ssrtruth.vocabulary.METHODS` with a GLSL pass (may be
        empty when ``shaders`` are given).
    params : SSRParams, optional
        Shared by every method and shader (defaults as the Dr.Jit kernels); its
        glossy mode (``glossy``) applies to the methods
        (:func:`ssrtruth.raster.ssr.glossy_pass`), not to user shaders.
        ``thickness_mode="backface"`` or ``layers=2`` render the G-buffer's
        back-face depth, ``layers=2`` also its second layer (as ``run`` renders
        them from Mitsuba), read back into ``RasterResult.gbuffer``.
    depth_bits : {16, 24, 32}
    frames : int
        Frames rendered and timed (the last one is read back).
    cubemap : Cubemap, optional
        The fallback (default: the ground truth's, rendered by Mitsuba at ``cubemap_size``).
    variant : str
        Which of :data:`ssrtruth.vocabulary.VARIANTS` the composite shows.
    billboards : ssrtruth.billboards.Billboards, optional
        The BBR variants' billboards (captured with Mitsuba facing the
        cubemap's probe, as an engine bakes its impostors); without them BBR
        is CM.
    shadows : bool
        Shade the G-buffer with shadow maps (rendered once; ``shadow_map_ms``).
    shaders : sequence of ssrtruth.raster.ssr.UserShader
        Users' SSR shaders (:func:`~ssrtruth.raster.ssr.load_user_shader`), run
        after the methods, timed and composited like them under their names.
        Compiled before the scene is loaded, so a broken one fails at once.
    ctx : moderngl.Context, optional
        Default: a new headless context, released on return.

    Raises
    ------
    InputError
        Bad parameters; a user shader that does not compile, breaks the
        interface, or claims hits it cannot have (one line naming the file);
        :class:`~ssrtruth.raster.RasterError` for GL problems.
    """
    from ssrtruth import gt
    from ssrtruth.ssr_params import SSRParams
    from ssrtruth.vocabulary import METHODS, check_methods, check_variant

    from .composite import CompositePass, read_composite, upload_billboards, upload_cubemap
    from .context import PassTimer, create_context, renderer
    from .gbuffer import GBufferPass, read_gbuffer
    from .pyramid import pyramid_pass, uses_pyramid
    from ssrtruth.gt.drawables import raster_scene
    from .ssr import check_user_trace, read_trace, ssr_pass, user_ssr_pass

    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or not 1 <= frames <= 10000:
        raise InputError.for_parameter("frames", frames, "must be an integer between 1 and 10000")
    shaders = list(shaders)
    methods = check_methods(methods) if (methods or not shaders) else []
    names = [shader.name for shader in shaders]
    for name in names:
        if name in methods or names.count(name) > 1:
            raise InputError.for_parameter("shaders", name, "two results of this name: give each shader its own")
    check_variant(variant)
    owned = ctx is None
    ctx = ctx or create_context()  # before the long work: no GL, no point
    try:
        from .ssr import compile_user_shader

        for shader in shaders:  # compile errors before the scene and the cubemap
            compile_user_shader(ctx, shader)
        loaded = scene if isinstance(scene, gt.Scene) else gt.load_scene(scene)
        camera = gt.camera_for(loaded, view, size)
        params = params or SSRParams()
        levels = params.resolved(camera).hiz_levels  # once, not per frame and method
        # The depth layers the options read (the rule of `run`: back-face depth for either, the peel for 2).
        back_depth = params.thickness_mode == "backface" or params.layers == 2
        second_layer = params.layers == 2
        drawn = raster_scene(loaded, mirror=mirror)
        if cubemap is None:
            cubemap = gt.render_cubemap(loaded, resolution=cubemap_size, mirror=mirror)
        gbuffer_pass = GBufferPass(ctx, drawn, depth_bits=depth_bits, shadows=shadows)
        composite_pass = CompositePass(ctx)
        cube_texture = upload_cubemap(ctx, cubemap)
        board_textures = None if billboards is None else upload_billboards(ctx, billboards)
        timer = PassTimer(ctx)
        try:
            # One untimed frame compiles every program and allocates every target.
            for frame in range(frames + 1):
                record = timer if frame > 0 else None
                textures = gbuffer_pass.render(camera, timer=record, back_depth=back_depth,
                                               second_layer=second_layer)
                outputs = {}
                for method in methods:
                    pyramid = None
                    if uses_pyramid(METHODS[method]):  # its own pass, timed apart from the march
                        if record:
                            with timer.measure(f"pyramid-{method}"):
                                pyramid = pyramid_pass(ctx, textures, levels=levels)
                        else:
                            pyramid = pyramid_pass(ctx, textures, levels=levels)
                    if record:
                        with timer.measure(f"ssr-{method}"):
                            traced = ssr_pass(ctx, textures, method=method, params=params, pyramid=pyramid)
                    else:
                        traced = ssr_pass(ctx, textures, method=method, params=params, pyramid=pyramid)
                    composite_textures = composite_pass.render(textures, traced, cube_texture, cubemap,
                                                               variant=variant, blend_mode=blend_mode, blur=blur,
                                                               blur_rough_only=params.glossy == "blur",
                                                               timer=record, timer_name=f"composite-{method}",
                                                               billboards=board_textures)
                    if frame == frames:  # the last frame is read back
                        outputs[method] = (read_trace(traced), *read_composite(composite_textures))
                for shader in shaders:
                    traced = user_ssr_pass(ctx, textures, shader, params=params, timer=record,
                                           timer_name=f"ssr-{shader.name}")
                    composite_textures = composite_pass.render(textures, traced, cube_texture, cubemap,
                                                               variant=variant, blend_mode=blend_mode, blur=blur,
                                                               timer=record, timer_name=f"composite-{shader.name}",
                                                               billboards=board_textures)
                    if frame == frames:  # the adapter pass cleared the pixels that are not reflective
                        user_trace = check_user_trace(read_trace(traced), shader)
                        outputs[shader.name] = (user_trace, *read_composite(composite_textures))
            result_gbuffer = read_gbuffer(textures, loaded.shape_names)
            return RasterResult(gbuffer=result_gbuffer, traces={m: o[0] for m, o in outputs.items()},
                                composites={m: o[1] for m, o in outputs.items()},
                                reflections={m: o[2] for m, o in outputs.items()}, timings=dict(timer.samples),
                                renderer=renderer(ctx), clock=timer.clock, depth_bits=depth_bits, frames=frames,
                                variant=variant, warnings=list(drawn.warnings), shadows=shadows,
                                shadow_map_ms=gbuffer_pass.shadow_milliseconds,
                                shaders={shader.name: shader.describe() for shader in shaders})
        finally:
            cube_texture.release()
            if board_textures is not None:
                board_textures.release()
            gbuffer_pass.release()
    finally:
        if owned:  # a context made here is released here, so the caller's stays current
            ctx.release()
