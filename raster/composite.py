"""The composite pass: SSR plus a cubemap fallback, Fresnel, as a game resolves it."""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np

from ssrtruth.buffers import Cubemap
from ssrtruth.exceptions import InputError
from ssrtruth.vocabulary import FALLBACKS, check_blend, check_variant

from .context import check_errors
from .programs import fullscreen_pass, program, set_uniforms
from .textures import GBufferTextures, read_image, upload_image

__all__ = ["CompositePass", "upload_cubemap", "upload_trace"]


def upload_cubemap(ctx, cubemap: Cubemap):
    """The cubemap as a ``samplerCube`` with nearest filtering (faces are in GL layout already)."""
    import moderngl

    faces = cubemap.faces.astype(np.float32)
    rgba = np.concatenate([faces, np.ones(faces.shape[:3] + (1,), np.float32)], axis=-1)
    texture = ctx.texture_cube((cubemap.resolution,) * 2, 4, np.ascontiguousarray(rgba).tobytes(), dtype="f4")
    texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
    return texture


@dataclass(eq=False)
class BillboardTextures:
    """:class:`ssrtruth.billboards.Billboards` as the composite reads them (:func:`upload_billboards`)."""

    color: object
    coverage: object
    quads: object
    count: int
    resolution: int
    alpha_threshold: float

    def release(self) -> None:
        for texture in (self.color, self.coverage, self.quads):
            texture.release()


def upload_billboards(ctx, billboards, *, params=None) -> BillboardTextures:
    """The billboards' textures as two ``sampler2DArray`` (nearest texels, one layer per quad: colour, and
    alpha with the depth offset) and their quads as a K x 4 float texture, for the BBR variants."""
    import moderngl

    from ssrtruth.billboards import BillboardParams

    params = params or BillboardParams()
    k, n = len(billboards), billboards.resolution
    color = np.concatenate([billboards.color, np.ones((k, n, n, 1), np.float32)], axis=-1).astype(np.float32)
    coverage = np.stack([billboards.alpha, billboards.offset], axis=-1).astype(np.float32)
    textures = [ctx.texture_array((n, n, k), 4, np.ascontiguousarray(color).tobytes(), dtype="f4"),
                ctx.texture_array((n, n, k), 2, np.ascontiguousarray(coverage).tobytes(), dtype="f4")]
    for texture in textures:
        texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
    quads = np.zeros((k, 4, 4), np.float32)
    quads[:, 0, :3], quads[:, 0, 3] = billboards.centre, billboards.half_size[:, 0]
    quads[:, 1, :3], quads[:, 1, 3] = billboards.u, billboards.half_size[:, 1]
    quads[:, 2, :3], quads[:, 3, :3] = billboards.v, billboards.normal
    table = ctx.texture((4, k), 4, np.ascontiguousarray(quads).tobytes(), dtype="f4")
    table.filter = (moderngl.NEAREST, moderngl.NEAREST)
    return BillboardTextures(color=textures[0], coverage=textures[1], quads=table, count=k, resolution=n,
                             alpha_threshold=float(params.alpha_threshold))


@dataclass(eq=False)
class TraceTextures:
    """An SSR result in the layout the composite reads (see ``ssrtruth.raster.ssr``)."""

    result: object
    color: object
    hit_position: object

    def release(self) -> None:
        for texture in (self.result, self.color, self.hit_position):
            texture.release()


def upload_trace(ctx, trace) -> TraceTextures:
    """Upload a :class:`ssrtruth.buffers.Trace` (e.g. from the Dr.Jit kernel) for the composite."""
    hit = trace.hit.astype(np.float32)
    pixel = np.where(trace.hit[..., None], trace.hit_pixel, 0.0)
    result = np.concatenate([pixel, hit[..., None], trace.confidence[..., None]], axis=-1)
    return TraceTextures(result=upload_image(ctx, result), color=upload_image(ctx, trace.color),
                         hit_position=upload_image(ctx, trace.hit_position))


@dataclass(eq=False)
class CompositePass:
    """Full-screen composite of one variant into reusable float targets."""

    ctx: object
    _targets: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        self.program = program(self.ctx, "fullscreen_vertex", "composite_fragment")

    def render(self, gbuffer: GBufferTextures, trace, cubemap_texture, cubemap: Cubemap, *, variant: str = "ssr+cm",
               blend_mode: str = "fade", blur: float = 0.0, blur_rough_only: bool = False, timer=None,
               timer_name: str = "composite", billboards: BillboardTextures | None = None):
        """Composite ``variant``; returns the (composite, reflection) textures, reused by the next call.

        ``trace`` has ``result``, ``color`` and ``hit_position`` textures (an
        :class:`~ssrtruth.raster.ssr.SSRTextures` or :class:`TraceTextures`);
        it may be ``None`` for the fallback-only variants. ``billboards``
        (:func:`upload_billboards`) feed the BBR variants; without them BBR
        is CM, as in :func:`ssrtruth.fallback.bbr_fallback`.
        """
        chosen = check_variant(variant)
        blend = check_blend(blend_mode)
        if not (np.isfinite(blur) and blur >= 0):
            raise InputError.for_parameter("blur", blur, "must be a finite number >= 0")
        use_ssr = chosen.uses_ssr
        if use_ssr and trace is None:
            raise InputError(f"variant {variant!r}: needs an SSR result")
        ctx = self.ctx
        camera = gbuffer.camera
        size = camera.size
        if size not in self._targets:
            outputs = [ctx.texture(size, 4, dtype="f4"), ctx.texture(size, 4, dtype="f4")]
            self._targets[size] = (outputs, ctx.framebuffer(color_attachments=outputs))
        outputs, fbo = self._targets[size]
        set_uniforms(self.program, gbuffer_color=0, gbuffer_position=1, gbuffer_normal=2, gbuffer_material=3,
                     ssr_result=4, ssr_color=5, ssr_hit_position=6, cubemap=7, fallback=FALLBACKS[chosen.fallback].code,
                     blend_mode=blend.code, ssr_enabled=use_ssr, blur_pixels_per_metre=float(blur),
                     blur_rough_only=bool(blur_rough_only),
                     height=camera.height, view_to_world=camera.camera_to_world[:3, :3],
                     view_origin_world=camera.eye, probe=cubemap.probe, proxy_min=cubemap.proxy_min,
                     proxy_max=cubemap.proxy_max, billboard_color=8, billboard_coverage=9, billboard_quads=10,
                     billboard_count=0 if billboards is None else billboards.count,
                     billboard_resolution=1 if billboards is None else billboards.resolution,
                     billboard_alpha_threshold=0.5 if billboards is None else billboards.alpha_threshold)
        with timer.measure(timer_name) if timer else nullcontext():
            for unit, texture in enumerate((gbuffer.color, gbuffer.position, gbuffer.normal, gbuffer.material)):
                texture.use(unit)
            if trace is not None:
                trace.result.use(4)
                trace.color.use(5)
                trace.hit_position.use(6)
            cubemap_texture.use(7)
            if billboards is not None:
                billboards.color.use(8)
                billboards.coverage.use(9)
                billboards.quads.use(10)
            ctx.viewport = (0, 0, *size)
            fullscreen_pass(ctx, self.program, fbo)
        check_errors(ctx, f"the composite pass ({variant})")
        return outputs[0], outputs[1]


def read_composite(textures) -> tuple[np.ndarray, np.ndarray]:
    """(composite, reflection) as (H, W, 3) float32 images."""
    return read_image(textures[0], components=3), read_image(textures[1], components=3)
