"""The min-depth pyramid pass of the ``hiz`` method: one compute dispatch per
mip level of a mipmapped R32F texture (``raster/shaders/hiz_pyramid_compute.glsl``).

The GPU twin of :func:`ssrtruth.kernels.pyramid.min_depth_pyramid`: linear
depth, ``+inf`` on the background, each coarser texel the minimum of the 2x2
below. The texture's rows are top-down and its size is padded to a multiple of
``2^(levels - 1)`` with ``+inf``, so level ``l`` texel ``(c, r)`` is exactly
the numpy pyramid's ``[r, c]`` (and ``+inf`` past it).

The ``mip`` glossy mode's mean-colour pyramid (:func:`colour_pyramid_pass`,
``raster/shaders/glossy_pyramid_compute.glsl``) is built the same way: the GPU
twin of :func:`ssrtruth.kernels.glossy.colour_pyramid`, RGBA32F, rgb the mean of
the pixels of each block that exist and a their count (0 in the padding).
"""

from __future__ import annotations

import numpy as np

from .context import RasterError, check_errors
from .programs import _with_defines, shader_source

__all__ = ["uses_pyramid", "pyramid_size", "pyramid_pass", "read_pyramid", "colour_pyramid_pass",
           "read_colour_pyramid"]

SHADER = "hiz_pyramid_compute"
COLOUR_SHADER = "glossy_pyramid_compute"
_PROGRAMS_KEY = "ssrtruth.hiz.programs"
_TEXTURES_KEY = "ssrtruth.hiz.pyramids"
_COLOUR_TEXTURES_KEY = "ssrtruth.glossy.pyramids"
_GROUP = 8  # local_size_x, local_size_y of the shader


def uses_pyramid(method) -> bool:
    """Whether a :class:`~ssrtruth.vocabulary.Method`'s GLSL pass reads the min-depth pyramid."""
    return dict(method.glsl_defines).get("SSR_METHOD_HIZ") == 1


def pyramid_size(width: int, height: int, levels: int) -> tuple[int, int]:
    """Level 0 texels ``(W', H')``: the image size rounded up to a multiple of ``2^(levels - 1)``."""
    cell = 1 << (levels - 1)
    return -(-width // cell) * cell, -(-height // cell) * cell


def _compute(ctx, level0: bool, shader: str = SHADER):
    programs = ctx.extra.setdefault(_PROGRAMS_KEY, {})
    key = level0 if shader == SHADER else (shader, level0)
    if key not in programs:
        define = "HIZ_LEVEL0" if shader == SHADER else "GLOSSY_LEVEL0"
        source = _with_defines(shader_source(shader), {define: 1} if level0 else {})
        try:
            programs[key] = ctx.compute_shader(source)
        except Exception as exc:  # moderngl.Error carries the compiler log
            raise RasterError(f"shader {shader}: does not compile: {str(exc).strip().splitlines()[-1]}") from None
    return programs[key]


def _texture(ctx, size: tuple[int, int], levels: int, *, components: int = 1, key: str = _TEXTURES_KEY):
    """The pyramid texture for this size and level count, kept in ``ctx.extra`` across frames."""
    import moderngl

    cache = ctx.extra.setdefault(key, {})
    key = (size, levels)
    if key not in cache:
        texture = ctx.texture(pyramid_size(*size, levels), components, dtype="f4")
        texture.build_mipmaps(0, levels - 1)  # allocates levels 0 .. levels - 1 (their values are overwritten)
        texture.filter = (moderngl.NEAREST_MIPMAP_NEAREST, moderngl.NEAREST)
        texture.repeat_x = texture.repeat_y = False
        cache[key] = texture
    return cache[key]


def pyramid_pass(ctx, textures, *, levels: int):
    """Build the min-depth pyramid of a G-buffer on the GPU.

    Parameters
    ----------
    ctx : moderngl.Context
    textures : ssrtruth.raster.textures.GBufferTextures
        Reads ``position`` (w: valid) and ``linear_depth``.
    levels : int
        Mip levels, between 1 and :func:`ssrtruth.ssr_params.hiz_level_limit`
        of the size (``SSRParams.hiz_levels``, resolved).

    Returns
    -------
    moderngl.Texture
        R32F, ``levels`` mip levels, top-down rows, padded (:func:`pyramid_size`);
        owned by the context (reused by the next pass of the same size and levels).
    """
    width, height = textures.camera.size
    levels = _check_levels(levels, width, height, parameter="hiz_levels")
    texture = _texture(ctx, (width, height), levels)
    textures.position.use(location=0)
    textures.linear_depth.use(location=1)
    _build_levels(ctx, texture, levels, SHADER, (("position_texture", 0), ("depth_texture", 1),
                                                 ("size", (width, height))))
    check_errors(ctx, "the hiz pyramid pass")
    return texture


def _build_levels(ctx, texture, levels: int, shader: str, level0_uniforms) -> None:
    """Run ``shader``'s compute passes level by level: level 0 from the bound G-buffer textures (its
    ``level0_uniforms`` set), each next level from the one before, with a barrier after each (the next
    level, and the passes after, read it)."""
    first = _compute(ctx, True, shader)
    for name, value in level0_uniforms:
        if name in first:
            first[name].value = value
    level_width, level_height = texture.size
    for level in range(levels):
        if level:
            texture.bind_to_image(1, read=True, write=False, level=level - 1)
        texture.bind_to_image(0, read=False, write=True, level=level)
        program = first if level == 0 else _compute(ctx, False, shader)
        program.run(-(-level_width // _GROUP), -(-level_height // _GROUP))
        ctx.memory_barrier()
        level_width, level_height = max(1, level_width // 2), max(1, level_height // 2)


def read_pyramid(texture, levels: int) -> list[np.ndarray]:
    """The pyramid's levels as (H'/2^l, W'/2^l) float32 arrays (top-down rows, padding included)."""
    width, height = texture.size
    out = []
    for level in range(levels):
        w, h = max(1, width >> level), max(1, height >> level)
        out.append(np.frombuffer(texture.read(level=level), dtype=np.float32).reshape(h, w).copy())
    return out


def _check_levels(levels, width: int, height: int, *, parameter: str = "levels") -> int:
    """``levels`` as an int between 1 and :func:`ssrtruth.ssr_params.hiz_level_limit`, else one line naming
    ``parameter``."""
    from ssrtruth.exceptions import InputError
    from ssrtruth.ssr_params import hiz_level_limit

    limit = hiz_level_limit(width, height)
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or not 1 <= levels <= limit:
        raise InputError.for_parameter(parameter, levels, f"must be an integer between 1 and {limit} for a "
                                       f"{width}x{height} image")
    return int(levels)


def colour_pyramid_pass(ctx, textures, *, levels: int):
    """Build the mean-colour pyramid of a G-buffer's colour on the GPU (the ``mip`` glossy mode).

    Parameters
    ----------
    ctx : moderngl.Context
    textures : ssrtruth.raster.textures.GBufferTextures
        Reads ``color``.
    levels : int
        Mip levels, 1 to :func:`ssrtruth.ssr_params.hiz_level_limit` of the size
        (the ``mip`` mode uses them all).

    Returns
    -------
    moderngl.Texture
        RGBA32F, ``levels`` mip levels, top-down rows, padded (:func:`pyramid_size`):
        rgb the mean colour of each block's pixels that exist, a their count;
        owned by the context (reused by the next pass of the same size and levels).
    """
    width, height = textures.camera.size
    levels = _check_levels(levels, width, height)
    texture = _texture(ctx, (width, height), levels, components=4, key=_COLOUR_TEXTURES_KEY)
    textures.color.use(location=0)
    _build_levels(ctx, texture, levels, COLOUR_SHADER, (("color_texture", 0), ("size", (width, height))))
    check_errors(ctx, "the colour pyramid pass")
    return texture


def read_colour_pyramid(texture, levels: int, size: tuple[int, int]) -> list[np.ndarray]:
    """The colour pyramid's levels as :func:`ssrtruth.kernels.glossy.colour_pyramid` returns them:
    (ceil(H / 2^l), ceil(W / 2^l), 3) float32 arrays, top-down rows, the padding cut off."""
    padded_width, padded_height = texture.size
    width, height = size
    out = []
    for level in range(levels):
        w, h = max(1, padded_width >> level), max(1, padded_height >> level)
        data = np.frombuffer(texture.read(level=level), dtype=np.float32).reshape(h, w, 4)
        out.append(data[:-(-height // (1 << level)), :-(-width // (1 << level)), :3].copy())
    return out
