"""Shadow maps for the G-buffer pass: one depth atlas for every light.

Point and spot lights get six 90-degree tiles (a cube map laid out in 2D, the
face chosen in the shader by the major axis, in +X -X +Y -Y +Z -Z order);
directional lights one orthographic tile fitted to the scene's bounds. The
scene and its lights are static, so the atlas is rendered once per scene and
reused by every frame, as engines cache static shadow maps.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ssrtruth.camera import farthest_corner_distance, look_at_matrix, orthographic_matrix, perspective_matrix

from .context import RasterError, check_errors, release_framebuffers
from .programs import program, set_uniforms
from .textures import depth_texture

__all__ = ["ShadowAtlas", "TILE_SIZE", "tile_matrices"]

#: Texels per tile side. 1024 keeps nave's 49 tiles in a 8192 x 7168 atlas.
TILE_SIZE = 1024
COLUMNS = 8
#: Depth-slope bias of the shadow render (glPolygonOffset factor, units).
POLYGON_OFFSET = (2.0, 4.0)
_FACE_AXES = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))


def tile_matrices(lights, bounds_min, bounds_max) -> tuple[list, list, list]:
    """World -> clip matrices of every tile, each light's first tile and its texel size.

    Returns
    -------
    matrices : list of (4, 4) float64
    first_tile : list of int, one per light
    texel : list of float, per light: world size of a texel (directional) or of a
        texel at unit distance (point, spot)
    """
    lo, hi = np.asarray(bounds_min, np.float64), np.asarray(bounds_max, np.float64)
    centre, radius = (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)) / 2, 1e-3)
    matrices, first_tile, texel = [], [], []
    for light in lights:
        first_tile.append(len(matrices))
        if light.kind == "directional":
            direction = np.asarray(light.direction, np.float64)
            up = (0, 1, 0) if abs(direction[1]) < 0.9 else (1, 0, 0)
            view = look_at_matrix(eye=centre - direction * radius * 1.01, forward=direction, up=up)
            projection = orthographic_matrix(half_width=radius * 1.01, half_height=radius * 1.01, near=0.0,
                                             far=radius * 2.02)
            matrices.append(projection @ view)
            texel.append(2.02 * radius / TILE_SIZE)
        else:
            position = np.asarray(light.position, np.float64)
            far = max(farthest_corner_distance(position, bounds_min=lo, bounds_max=hi) * 1.01, 1e-2)
            near = max(far * 1e-4, 1e-4)
            # 90 degrees, square: each tile is one face of a cube map.
            projection = perspective_matrix(fov_y=90.0, aspect=1.0, near=near, far=far)
            for axis in _FACE_AXES:
                up = (0, 0, 1) if axis[1] != 0 else (0, 1, 0)
                matrices.append(projection @ look_at_matrix(eye=position, forward=axis, up=up))
            texel.append(2.0 / TILE_SIZE)
    return matrices, first_tile, texel


@dataclass(eq=False)
class ShadowAtlas:
    """The depth atlas of a scene's lights (rendered on creation).

    Attributes
    ----------
    texture : moderngl.Texture
        Depth, compare mode on (``sampler2DShadow``), linear filtering (2x2 PCF).
    tiles : moderngl.Buffer
        The tiles' world -> clip matrices (std430 ``mat4[]``).
    first_tile, texel : lists, one entry per light
    milliseconds : float
        Time taken to render the atlas.
    """

    ctx: object
    scene: object
    vertex_arrays: list
    texture: object = None
    tiles: object = None
    first_tile: list = field(default_factory=list)
    texel: list = field(default_factory=list)
    columns: int = 1
    milliseconds: float = 0.0

    def __post_init__(self):
        import moderngl

        ctx = self.ctx
        corners = np.concatenate([item.corners[:, :3] for item in self.scene.items]) if self.scene.items \
            else np.zeros((1, 3), np.float32)
        matrices, self.first_tile, self.texel = tile_matrices(self.scene.lights, corners.min(0), corners.max(0))
        count = max(len(matrices), 1)
        self.columns = min(count, COLUMNS)
        rows = math.ceil(count / self.columns)
        size = (self.columns * TILE_SIZE, rows * TILE_SIZE)
        if max(size) > ctx.info["GL_MAX_TEXTURE_SIZE"]:
            raise RasterError(f"scene: {len(self.scene.lights)} lights need a {size[0]}x{size[1]} shadow atlas, "
                              f"above this GL's {ctx.info['GL_MAX_TEXTURE_SIZE']}")
        try:
            self.texture = depth_texture(ctx, size, bits=32)
        except RasterError:  # no libOpenGL: moderngl's 24-bit depth
            self.texture = depth_texture(ctx, size, bits=24)
        packed = np.stack([m.T for m in matrices]) if matrices else np.eye(4)[None]
        self.tiles = ctx.buffer(np.ascontiguousarray(packed, dtype=np.float32).tobytes())
        framebuffer = ctx.framebuffer(depth_attachment=self.texture)
        prog = program(ctx, "shadow_vertex", "shadow_fragment")
        start = time.perf_counter()
        framebuffer.use()
        framebuffer.clear(depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        ctx.depth_func = "<"
        ctx.polygon_offset = POLYGON_OFFSET
        for tile, matrix in enumerate(matrices):
            ctx.viewport = ((tile % self.columns) * TILE_SIZE, (tile // self.columns) * TILE_SIZE,
                            TILE_SIZE, TILE_SIZE)
            set_uniforms(prog, tile_matrix=matrix)
            for vao in self.vertex_arrays:
                vao.render(moderngl.TRIANGLES)
        ctx.polygon_offset = (0.0, 0.0)
        ctx.disable(moderngl.DEPTH_TEST)
        ctx.finish()
        self.milliseconds = (time.perf_counter() - start) * 1e3
        release_framebuffers(ctx, framebuffer)
        self.texture.compare_func = "<="
        self.texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
        check_errors(ctx, "rendering the shadow maps")

    def release(self) -> None:
        self.texture.release()
        self.tiles.release()
