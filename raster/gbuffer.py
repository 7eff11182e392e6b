"""The rasterized G-buffer: geometry pass, background pass and depth resolve."""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np

from ssrtruth.buffers import GBuffer
from ssrtruth.camera import Camera

from .context import RasterError, check_errors, release_framebuffers
from .programs import fullscreen_pass, program, set_uniforms
from ssrtruth.gt.drawables import RasterScene, environment_faces
from .shadows import TILE_SIZE, ShadowAtlas
from .textures import DEPTH_BITS, GBufferTextures, depth_texture, read_image

__all__ = ["GBufferPass", "read_gbuffer"]

#: Resolution of the environment cubemap the background is drawn from.
ENVIRONMENT_SIZE = 128
MAX_LIGHTS = 32


@dataclass(eq=False)
class _Geometry:
    vbo: object
    vao: object
    texture: object | None
    item: object
    depth_only: object


@dataclass(eq=False)
class GBufferPass:
    """A scene uploaded once, rendered into G-buffer textures for a camera.

    Parameters
    ----------
    ctx : moderngl.Context
    scene : RasterScene
    depth_bits : {16, 24, 32}
        Precision of the depth buffer (32: float).
    shadows : bool
        Shade with shadow maps (:mod:`ssrtruth.raster.shadows`), rendered once
        here; ``shadow_milliseconds`` says how long that took.
    """

    ctx: object
    scene: RasterScene
    depth_bits: int = 24
    shadows: bool = True
    _geometry: list = field(default_factory=list, repr=False)
    _targets: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        import moderngl

        if self.depth_bits not in DEPTH_BITS:
            raise RasterError.for_parameter("depth_bits", self.depth_bits, "must be one of 16, 24, 32")
        if len(self.scene.lights) > MAX_LIGHTS:
            raise RasterError(f"scene: {len(self.scene.lights)} lights; the rasterizer shades with at most {MAX_LIGHTS}")
        ctx = self.ctx
        self.program = program(ctx, "gbuffer_vertex", "gbuffer_fragment")
        self.background = program(ctx, "background_vertex", "background_fragment")
        self.resolve = program(ctx, "fullscreen_vertex", "resolve_fragment")
        for item in self.scene.items:
            vbo = ctx.buffer(item.corners.tobytes())
            vao = ctx.vertex_array(self.program, [(vbo, "3f 3f 2f", "in_position", "in_normal", "in_uv")])
            depth_only = ctx.vertex_array(program(ctx, "shadow_vertex", "shadow_fragment"),
                                          [(vbo, "3f 20x", "in_position")])
            texture = None
            if item.texture is not None:
                h, w = item.texture.shape[:2]
                rgba = np.concatenate([item.texture, np.ones((h, w, 1), np.float32)], axis=-1)
                texture = ctx.texture((w, h), 4, np.ascontiguousarray(rgba).tobytes(), dtype="f4")
                texture.filter = (moderngl.LINEAR, moderngl.LINEAR)  # Mitsuba's bitmaps filter bilinearly
            self._geometry.append(_Geometry(vbo, vao, texture, item, depth_only))
        faces = environment_faces(self.scene.environment, ENVIRONMENT_SIZE)
        rgba = np.concatenate([faces, np.ones(faces.shape[:3] + (1,), np.float32)], axis=-1)
        self.environment = ctx.texture_cube((ENVIRONMENT_SIZE,) * 2, 4, np.ascontiguousarray(rgba).tobytes(),
                                            dtype="f4")
        self.environment.filter = (moderngl.LINEAR, moderngl.LINEAR)
        check_errors(ctx, "uploading the scene")
        self.shadow_atlas = None
        self.shadow_milliseconds = 0.0
        if self.shadows and self.scene.lights:
            self.shadow_atlas = ShadowAtlas(ctx, self.scene, [g.depth_only for g in self._geometry])
            self.shadow_milliseconds = self.shadow_atlas.milliseconds

    def _framebuffers(self, size):
        targets = self._targets.get(size)
        if targets is None:
            ctx = self.ctx
            color = [ctx.texture(size, 4, dtype="f4") for _ in range(4)] + [ctx.texture(size, 1, dtype="i4")]
            depth = depth_texture(ctx, size, bits=self.depth_bits)
            position = ctx.texture(size, 4, dtype="f4")
            linear_depth = ctx.texture(size, 1, dtype="f4")
            targets = {
                "color": color, "depth": depth, "position": position, "linear_depth": linear_depth,
                "geometry": ctx.framebuffer(color_attachments=color, depth_attachment=depth),
                "resolve": ctx.framebuffer(color_attachments=[position, linear_depth]),
            }
            self._targets[size] = targets
        return targets

    def render(self, camera: Camera, *, timer=None) -> GBufferTextures:
        """Render the G-buffer of ``camera``; the textures are reused by the next call of the same size.

        ``timer`` (a :class:`~ssrtruth.raster.context.PassTimer`) records
        ``gbuffer`` (background and geometry) and ``resolve``.
        """
        import moderngl

        ctx = self.ctx
        targets = self._framebuffers(camera.size)
        view = camera.view_matrix
        projection = camera.projection_matrix
        with timer.measure("gbuffer") if timer else nullcontext():
            fbo = targets["geometry"]
            fbo.use()
            ctx.viewport = (0, 0, *camera.size)
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            # The environment first, without touching depth; geometry covers it.
            ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
            fbo.depth_mask = False
            set_uniforms(self.background, size=camera.size, tan_half_fov_y=camera.tan_half_fov_y,
                      aspect=camera.aspect, view_to_world=camera.camera_to_world[:3, :3], environment=0)
            self.environment.use(0)
            fullscreen_pass(ctx, self.background, fbo)
            fbo.depth_mask = True
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.depth_func = "<"
            self._set_lights(camera)
            self._set_shadows(camera)
            set_uniforms(self.program, view_matrix=view, projection_matrix=projection)
            for geometry in self._geometry:
                item = geometry.item
                set_uniforms(self.program, base_color=item.base_color, has_texture=geometry.texture is not None,
                          emission=item.emission, twosided=item.twosided, reflective=item.reflective,
                          roughness=item.roughness, r0=item.r0, shape_id=item.shape_index, base_texture=1)
                if geometry.texture is not None:
                    geometry.texture.use(1)
                geometry.vao.render(moderngl.TRIANGLES)
            ctx.disable(moderngl.DEPTH_TEST)
        with timer.measure("resolve") if timer else nullcontext():
            set_uniforms(self.resolve, depth_buffer=0, albedo=1, size=camera.size,
                      tan_half_fov_y=camera.tan_half_fov_y, aspect=camera.aspect, near=camera.near, far=camera.far)
            targets["depth"].use(0)
            targets["color"][3].use(1)
            fullscreen_pass(ctx, self.resolve, targets["resolve"])
        check_errors(ctx, "the G-buffer pass")
        color, normal, material, albedo, shape = targets["color"]
        textures = GBufferTextures(camera=camera, color=color, position=targets["position"], normal=normal,
                                   material=material, linear_depth=targets["linear_depth"], depth=targets["depth"])
        textures.albedo = albedo
        textures.shape_id = shape
        return textures

    def _set_shadows(self, camera: Camera) -> None:
        atlas = self.shadow_atlas
        set_uniforms(self.program, shadows=atlas is not None, view_to_world=camera.camera_to_world[:3, :3],
                     shadow_atlas=2)
        if atlas is None:
            return
        count = len(self.scene.lights)
        first = np.zeros(MAX_LIGHTS, np.int32)
        first[:count] = atlas.first_tile
        texel = np.zeros(MAX_LIGHTS)
        texel[:count] = atlas.texel
        world = np.zeros((MAX_LIGHTS, 3))
        world[:count] = [light.position for light in self.scene.lights]
        set_uniforms(self.program, shadow_columns=atlas.columns, shadow_tile_size=float(TILE_SIZE),
                     light_texel=texel, light_world_position=world)
        if "light_first_tile" in self.program:
            self.program["light_first_tile"].write(first.tobytes())
        atlas.texture.use(2)
        atlas.tiles.bind_to_storage_buffer(0)

    def _set_lights(self, camera: Camera) -> None:
        kinds = {"point": 0.0, "spot": 1.0, "directional": 2.0}
        count = len(self.scene.lights)
        position = np.zeros((MAX_LIGHTS, 4))
        direction = np.zeros((MAX_LIGHTS, 4))
        intensity = np.zeros((MAX_LIGHTS, 4))
        beam = np.zeros(MAX_LIGHTS)
        for i, light in enumerate(self.scene.lights):
            position[i, :3] = camera.world_to_view(np.asarray(light.position))
            position[i, 3] = kinds[light.kind]
            direction[i, :3] = camera.world_to_view_directions(np.asarray(light.direction))
            direction[i, 3] = np.cos(light.cutoff)
            intensity[i, :3] = light.intensity
            intensity[i, 3] = light.cutoff
            beam[i] = light.beam
        set_uniforms(self.program, light_count=count, light_position=position, light_direction=direction,
                  light_intensity=intensity, light_beam=beam)

    def release(self) -> None:
        if self.shadow_atlas is not None:
            self.shadow_atlas.release()
        for geometry in self._geometry:
            geometry.depth_only.release()
            geometry.vao.release()
            geometry.vbo.release()
            if geometry.texture is not None:
                geometry.texture.release()
        for targets in self._targets.values():
            release_framebuffers(self.ctx, targets["geometry"], targets["resolve"])
            for key in ("depth", "position", "linear_depth"):
                targets[key].release()
            for texture in targets["color"]:
                texture.release()
        self.environment.release()


def read_gbuffer(textures: GBufferTextures, shape_names) -> GBuffer:
    """Read a rasterized G-buffer back into a :class:`GBuffer` (rows top to bottom)."""
    camera = textures.camera
    position = read_image(textures.position)
    normal = read_image(textures.normal)
    material = read_image(textures.material)
    albedo = read_image(textures.albedo)
    valid = albedo[..., 3] > 0.5
    depth = read_image(textures.depth)
    depth = np.where(valid, depth, 1.0).astype(np.float32)
    return GBuffer(camera=camera, color=read_image(textures.color, components=3), position=position[..., :3],
                   normal=np.where(valid[..., None], normal[..., :3], 0.0).astype(np.float32), depth=depth,
                   linear_depth=read_image(textures.linear_depth), albedo=albedo[..., :3],
                   reflective=(normal[..., 3] > 0.5) & valid, roughness=material[..., 3], r0=material[..., :3],
                   shape_id=read_image(textures.shape_id, dtype=np.int32), valid=valid,
                   shape_names=tuple(shape_names))
