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

__all__ = ["GBufferPass", "read_gbuffer", "read_layers", "peel_epsilon", "PEEL_EPSILON_QUANTA"]

#: Resolution of the environment cubemap the background is drawn from.
ENVIRONMENT_SIZE = 128
MAX_LIGHTS = 32
#: The depth layers' peel drops fragments within this many quanta of the depth buffer (2^-bits window depth;
#: 2^-24 for 32-bit float, its spacing near 1) behind layer 1: the same triangle drawn again lands within one
#: quantum of the stored value (rounding), and the passes' vertex stages are separate programs.
PEEL_EPSILON_QUANTA = 4


def peel_epsilon(depth_bits: int) -> float:
    """The window-depth margin of the depth peel (:data:`PEEL_EPSILON_QUANTA` quanta of ``depth_bits``)."""
    return PEEL_EPSILON_QUANTA * 2.0 ** -min(int(depth_bits), 24)


@dataclass(eq=False)
class _Geometry:
    vbo: object
    vao: object
    texture: object | None
    item: object
    depth_only: object
    peel: object | None = None        # the second layer's pass (made on first use)
    back_face: object | None = None   # the back-face depth pass (made on first use)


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

    def render(self, camera: Camera, *, timer=None, back_depth: bool = False,
               second_layer: bool = False) -> GBufferTextures:
        """Render the G-buffer of ``camera``; the textures are reused by the next call of the same size.

        ``timer`` (a :class:`~ssrtruth.raster.context.PassTimer`) records
        ``gbuffer`` (background and geometry) and ``resolve``; with the depth
        layers also ``back-depth``, ``layer2`` and ``resolve-layers``.

        ``back_depth``: a back-face depth pass (front faces culled, depth test
        LESS) keeping the nearest back face behind layer 1 (a depth peel,
        :func:`peel_epsilon`), linearised into ``GBufferTextures.back_depth``
        (+inf where none), as ``ssrtruth.gt.layers`` finds it along the pixel
        ray. ``second_layer``: a second geometry pass (back faces culled) peeled
        the same way, shaded as layer 1: the nearest front face behind it
        (``second_depth``, +inf where none; ``second_color``, ``second_normal``).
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
        layers = self._render_layers(camera, targets, timer, back_depth, second_layer)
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
        if layers:
            with timer.measure("resolve-layers") if timer else nullcontext():
                self._resolve_layers(camera, layers, textures)
            check_errors(ctx, "the depth layers' passes")
        return textures

    # ------------------------------------------------------------ depth layers
    def _layer_targets(self, size, back_depth: bool, second_layer: bool) -> dict:
        """The layers' depth buffers, the peel's colour targets and the linear depths (per size, on first use)."""
        ctx = self.ctx
        targets = self._targets[size]
        if back_depth and "back" not in targets:
            depth = depth_texture(ctx, size, bits=self.depth_bits)
            linear = ctx.texture(size, 1, dtype="f4")
            targets["back"] = {"depth": depth, "linear": linear, "framebuffer": ctx.framebuffer(depth_attachment=depth),
                               "resolve": ctx.framebuffer(color_attachments=[linear])}
        if second_layer and "second" not in targets:
            color = [ctx.texture(size, 4, dtype="f4") for _ in range(4)] + [ctx.texture(size, 1, dtype="i4")]
            depth = depth_texture(ctx, size, bits=self.depth_bits)
            linear = ctx.texture(size, 1, dtype="f4")
            targets["second"] = {"color": color, "depth": depth, "linear": linear,
                                 "framebuffer": ctx.framebuffer(color_attachments=color, depth_attachment=depth),
                                 "resolve": ctx.framebuffer(color_attachments=[linear])}
        if back_depth and second_layer and "both" not in targets:  # one resolve pass writes both
            targets["both"] = ctx.framebuffer(color_attachments=[targets["back"]["linear"],
                                                                 targets["second"]["linear"]])
        return targets

    def _layer_program(self, kind: str):
        """``"peel"``: the G-buffer shading with the peel's discard; ``"back"``: depth only with it. Their
        vertex arrays are made with them (the compiler may drop attributes the depth-only pass does not read)."""
        ctx = self.ctx
        if kind == "peel":
            prog = program(ctx, "gbuffer_vertex", "gbuffer_fragment", defines={"GBUFFER_PEEL": 1})
        else:
            prog = program(ctx, "gbuffer_vertex", "layer_depth_fragment")
        attribute = "peel" if kind == "peel" else "back_face"
        for geometry in self._geometry:
            if getattr(geometry, attribute) is None:
                setattr(geometry, attribute, ctx.vertex_array(
                    prog, [(geometry.vbo, "3f 3f 2f", "in_position", "in_normal", "in_uv")], skip_errors=True))
        return prog

    def _render_layers(self, camera: Camera, targets, timer, back_depth: bool, second_layer: bool) -> dict:
        """The back-face depth pass and the second layer's pass, after layer 1 (they read its depth)."""
        import moderngl

        if not (back_depth or second_layer):
            return {}
        ctx = self.ctx
        layers = self._layer_targets(camera.size, back_depth, second_layer)
        first_depth, epsilon = targets["depth"], peel_epsilon(self.depth_bits)
        view, projection = camera.view_matrix, camera.projection_matrix
        out = {}
        if back_depth:
            with timer.measure("back-depth") if timer else nullcontext():
                prog = self._layer_program("back")
                back = layers["back"]
                back["framebuffer"].use()
                ctx.viewport = (0, 0, *camera.size)
                back["framebuffer"].clear(depth=1.0)
                ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
                ctx.depth_func = "<"
                ctx.cull_face = "front"
                set_uniforms(prog, view_matrix=view, projection_matrix=projection, peel_epsilon=epsilon)
                prog["first_depth"].value = 3
                first_depth.use(3)
                for geometry in self._geometry:
                    geometry.back_face.render(moderngl.TRIANGLES)
                ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
                ctx.cull_face = "back"  # GL's default, for whatever enables culling next
            out["back"] = back
        if second_layer:
            with timer.measure("layer2") if timer else nullcontext():
                prog = self._layer_program("peel")
                second = layers["second"]
                second["framebuffer"].use()
                ctx.viewport = (0, 0, *camera.size)
                second["framebuffer"].clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
                ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
                ctx.depth_func = "<"
                ctx.cull_face = "back"
                self._set_lights(camera, prog)
                self._set_shadows(camera, prog)
                set_uniforms(prog, view_matrix=view, projection_matrix=projection, peel_epsilon=epsilon)
                prog["first_depth"].value = 3
                first_depth.use(3)
                for geometry in self._geometry:
                    item = geometry.item
                    set_uniforms(prog, base_color=item.base_color, has_texture=geometry.texture is not None,
                                 emission=item.emission, twosided=item.twosided, reflective=item.reflective,
                                 roughness=item.roughness, r0=item.r0, shape_id=item.shape_index, base_texture=1)
                    if geometry.texture is not None:
                        geometry.texture.use(1)
                    geometry.peel.render(moderngl.TRIANGLES)
                ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
            out["second"] = second
        check_errors(ctx, "the depth layers' geometry passes")
        return out

    def _resolve_layers(self, camera: Camera, layers: dict, textures: GBufferTextures) -> None:
        """Linear depth of each layer (+inf where none) into ``textures``."""
        back, second = layers.get("back"), layers.get("second")
        defines = {}
        if back is not None:
            defines["LAYERS_BACK"] = 1
        if second is not None:
            defines.update(LAYERS_SECOND=1, SECOND_LOCATION=1 if back is not None else 0)
        prog = program(self.ctx, "fullscreen_vertex", "layers_resolve_fragment", defines=defines)
        set_uniforms(prog, near=camera.near, far=camera.far)
        bindings = []
        if back is not None:
            bindings.append(("back_buffer", back["depth"]))
        if second is not None:
            bindings += [("second_buffer", second["depth"]), ("second_albedo", second["color"][3])]
        for unit, (name, texture) in enumerate(bindings):
            texture.use(unit)
            prog[name].value = unit
        if back is not None and second is not None:
            framebuffer = self._targets[camera.size]["both"]
        else:
            framebuffer = (back or second)["resolve"]
        fullscreen_pass(self.ctx, prog, framebuffer)
        if back is not None:
            textures.back_depth = back["linear"]
        if second is not None:
            color, normal = second["color"][0], second["color"][1]
            textures.second_depth, textures.second_color, textures.second_normal = second["linear"], color, normal

    def _set_shadows(self, camera: Camera, prog=None) -> None:
        prog = self.program if prog is None else prog
        atlas = self.shadow_atlas
        set_uniforms(prog, shadows=atlas is not None, view_to_world=camera.camera_to_world[:3, :3],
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
        set_uniforms(prog, shadow_columns=atlas.columns, shadow_tile_size=float(TILE_SIZE),
                     light_texel=texel, light_world_position=world)
        if "light_first_tile" in prog:
            prog["light_first_tile"].write(first.tobytes())
        atlas.texture.use(2)
        atlas.tiles.bind_to_storage_buffer(0)

    def _set_lights(self, camera: Camera, prog=None) -> None:
        prog = self.program if prog is None else prog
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
        set_uniforms(prog, light_count=count, light_position=position, light_direction=direction,
                  light_intensity=intensity, light_beam=beam)

    def release(self) -> None:
        if self.shadow_atlas is not None:
            self.shadow_atlas.release()
        for geometry in self._geometry:
            for layer_vao in (geometry.peel, geometry.back_face):
                if layer_vao is not None:
                    layer_vao.release()
            geometry.depth_only.release()
            geometry.vao.release()
            geometry.vbo.release()
            if geometry.texture is not None:
                geometry.texture.release()
        for targets in self._targets.values():
            if "both" in targets:
                release_framebuffers(self.ctx, targets["both"])
            for key in ("back", "second"):
                if key in targets:
                    layer = targets[key]
                    release_framebuffers(self.ctx, layer["framebuffer"], layer["resolve"])
                    for texture in (layer["depth"], layer["linear"], *layer.get("color", ())):
                        texture.release()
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
                   shape_names=tuple(shape_names), **read_layers(textures, valid))


def read_layers(textures: GBufferTextures, valid: np.ndarray) -> dict:
    """The depth layers ``textures`` hold as :class:`GBuffer` fields (``back_depth``; ``second_depth``,
    ``second_normal``, ``second_color``, ``second_valid``), none on pixels that are not ``valid``; ``{}``
    without layers."""
    fields = {}
    inf = np.float32(np.inf)
    if textures.back_depth is not None:
        fields["back_depth"] = np.where(valid, read_image(textures.back_depth), inf).astype(np.float32)
    if textures.second_depth is not None:
        second = read_image(textures.second_depth)
        found = valid & np.isfinite(second)
        mask = found[..., None]
        fields.update(second_depth=np.where(found, second, inf).astype(np.float32),
                      second_normal=np.where(mask, read_image(textures.second_normal, components=3), 0.0)
                      .astype(np.float32),
                      second_color=np.where(mask, read_image(textures.second_color, components=3), 0.0)
                      .astype(np.float32),
                      second_valid=found)
    return fields
