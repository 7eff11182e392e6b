"""G-buffers as GL textures, images in and out of them, and depth textures.

This module is the raster boundary: numpy images (row 0 at the top) are
flipped into GL's bottom-up texel rows on upload and back on read-back.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from dataclasses import dataclass

import numpy as np

from ssrtruth.buffers import GBuffer
from ssrtruth.camera import Camera

from .context import RasterError, check_errors

__all__ = ["DEPTH_BITS", "GBufferTextures", "depth_texture", "upload_image", "read_image", "upload_gbuffer"]

#: Depth-buffer formats: bits -> GL internal format.
DEPTH_BITS = {16: 0x81A5, 24: 0x81A6, 32: 0x8CAC}  # DEPTH_COMPONENT16, 24, 32F


@functools.cache  # one library lookup per process, not one per depth texture
def _gl_library():
    for name in ("libOpenGL.so.0", "libGL.so.1", ctypes.util.find_library("OpenGL"), ctypes.util.find_library("GL")):
        if not name:
            continue
        try:
            return ctypes.CDLL(name)
        except OSError:
            continue
    return None


def depth_texture(ctx, size: tuple[int, int], *, bits: int):
    """A depth texture of the requested precision.

    moderngl's depth textures are 24-bit; the storage of one is re-specified
    through libOpenGL (``glTexImage2D``, allowed for mutable textures) before
    it is attached, so the depth test and the stored values use that format.

    Parameters
    ----------
    ctx : moderngl.Context
    size : (int, int)
        ``(width, height)`` in texels.
    bits : {16, 24, 32}
        A key of :data:`DEPTH_BITS` (32: float).

    Returns
    -------
    moderngl.Texture
        Compare mode off: read as values (``texelFetch``).

    Raises
    ------
    RasterError
        Without libOpenGL for 16 or 32 bits, or when the driver gives another precision.
    """
    texture = ctx.depth_texture(size)
    texture.compare_func = ""  # read as values by texelFetch, not as shadow-map comparisons
    if bits == 24:
        return texture
    gl = _gl_library()
    if gl is None:
        raise RasterError.for_parameter("depth_bits", bits,
                                        "needs libOpenGL (Debian package libopengl0); only 24 works without")
    gl_texture_2d, gl_depth_component, gl_float = 0x0DE1, 0x1902, 0x1406
    gl.glBindTexture(gl_texture_2d, texture.glo)
    gl.glTexImage2D(gl_texture_2d, 0, DEPTH_BITS[bits], size[0], size[1], 0, gl_depth_component, gl_float, None)
    stored = ctypes.c_int()
    gl.glGetTexLevelParameteriv(gl_texture_2d, 0, 0x884A, ctypes.byref(stored))  # GL_TEXTURE_DEPTH_SIZE
    gl.glBindTexture(gl_texture_2d, 0)
    check_errors(ctx, f"creating a {bits}-bit depth buffer")
    if stored.value != bits:
        raise RasterError.for_parameter("depth_bits", bits,
                                        f"the GL driver gave a {stored.value}-bit depth buffer")
    return texture


def upload_image(ctx, image: np.ndarray, *, dtype: str = "f4"):
    """A texture holding ``image`` (H, W) or (H, W, C), C <= 4, flipped to GL rows.

    Float images become 32-bit float textures (nearest filtering: texelFetch
    reads them exactly); ``dtype="i4"`` gives an integer texture.
    """
    import moderngl

    array = np.asarray(image)
    height, width = array.shape[:2]
    components = 1 if array.ndim == 2 else array.shape[2]
    if components == 3:  # RGB32F is not colour-renderable everywhere; keep 4 channels
        array = np.concatenate([array, np.ones((height, width, 1), array.dtype)], axis=-1)
        components = 4
    numpy_type = np.int32 if dtype == "i4" else np.float32
    data = np.ascontiguousarray(np.flipud(array), dtype=numpy_type)
    texture = ctx.texture((width, height), components, data.tobytes(), dtype=dtype)
    texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
    texture.repeat_x = texture.repeat_y = False
    return texture


def read_image(texture, *, components: int | None = None, dtype=np.float32) -> np.ndarray:
    """Read a texture back as a numpy image (row 0 at the top).

    ``components`` keeps the first channels only (e.g. 3 of an RGBA texture);
    one-channel results are (H, W).
    """
    width, height = texture.size
    stored = texture.components
    raw = np.frombuffer(texture.read(), dtype=np.int32 if texture.dtype == "i4" else np.float32)
    image = np.flipud(raw.reshape(height, width, stored))
    if components is not None:
        image = image[..., :components]
    if image.shape[-1] == 1:
        image = image[..., 0]
    return np.ascontiguousarray(image, dtype=dtype)


@dataclass(eq=False)
class GBufferTextures:
    """A G-buffer on the GPU, in the layout every raster pass reads.

    All textures are W x H, nearest-filtered, GL row order (row 0 at the bottom).

    Attributes
    ----------
    camera : Camera
    color : RGBA32F
        rgb: linear colour (the base, non-specular part on reflective surfaces).
    position : RGBA32F
        xyz: view-space position; w: 1 where the primary ray hit geometry (``valid``).
    normal : RGBA32F
        xyz: view-space unit normal, towards the camera; w: 1 on reflective surfaces.
    material : RGBA32F
        rgb: Fresnel R0; a: roughness.
    linear_depth : R32F
        ``-z_view`` in scene units.
    depth : texture
        Window depth in [0, 1]: an R32F copy, or the depth attachment itself
        (16, 24 or 32-bit float) for rasterized G-buffers.
    back_depth : R32F, optional
        Linear depth of the nearest back face behind the visible surface
        (``GBuffer.back_depth``), +inf where there is none. None: not rendered.
    second_depth : R32F, optional
        Linear depth of the second layer (``GBuffer.second_depth``), +inf where
        the pixel has none; with ``second_color`` and ``second_normal``.
    second_color : RGBA32F, optional
        rgb: the second layer's colour (the same shading as ``color``).
    second_normal : RGBA32F, optional
        xyz: its view-space unit normal, towards the camera (w: not read). A
        pixel has a second layer (``GBuffer.second_valid``) where
        ``second_depth`` is finite.
    """

    camera: Camera
    color: object
    position: object
    normal: object
    material: object
    linear_depth: object
    depth: object
    # depth layers (thickness_mode="backface", layers=2)
    back_depth: object | None = None
    second_depth: object | None = None
    second_color: object | None = None
    second_normal: object | None = None

    def release(self) -> None:
        for texture in (self.color, self.position, self.normal, self.material, self.linear_depth, self.depth,
                        self.back_depth, self.second_depth, self.second_color, self.second_normal):
            if texture is not None:
                texture.release()


def upload_gbuffer(ctx, gbuffer: GBuffer) -> GBufferTextures:
    """Upload a (Mitsuba or any other) :class:`GBuffer` in the raster layout, its depth layers included
    where it has them (``back_depth``; the second layer, +inf depth where ``second_valid`` is False)."""
    valid = gbuffer.valid.astype(np.float32)[..., None]
    reflective = gbuffer.reflective.astype(np.float32)[..., None]
    layers = {}
    if gbuffer.back_depth is not None:
        layers["back_depth"] = upload_image(ctx, gbuffer.back_depth.astype(np.float32))
    if gbuffer.second_depth is not None:
        second = gbuffer.second_valid
        layers.update(
            second_depth=upload_image(ctx, np.where(second, gbuffer.second_depth, np.inf).astype(np.float32)),
            second_color=upload_image(ctx, gbuffer.second_color),
            second_normal=upload_image(ctx, gbuffer.second_normal))
    return GBufferTextures(
        camera=gbuffer.camera,
        color=upload_image(ctx, gbuffer.color),
        position=upload_image(ctx, np.concatenate([gbuffer.position, valid], axis=-1)),
        normal=upload_image(ctx, np.concatenate([gbuffer.normal, reflective], axis=-1)),
        material=upload_image(ctx, np.concatenate([gbuffer.r0, gbuffer.roughness[..., None]], axis=-1)),
        linear_depth=upload_image(ctx, gbuffer.linear_depth),
        depth=upload_image(ctx, gbuffer.depth),
        **layers,
    )
