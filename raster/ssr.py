"""The SSR pass in GLSL: the ``screen`` and ``view`` marches of
:mod:`ssrtruth.ssr_params` as one fragment pass over a G-buffer on the GPU.

The shader (``raster/shaders/ssr_fragment.glsl``) is the twin of the Dr.Jit
kernel :func:`ssrtruth.ssr.trace`: the same set-up, projection, sample
positions, state machine and outputs, in float32 as Dr.Jit computes them. The
method and the depth mode are compile-time variants; every numeric parameter
is a uniform, so new parameter values reuse the compiled program.

``thickness_mode="backface"`` and ``layers=2`` are compile-time variants too
(``SSR_THICKNESS_BACKFACE``, ``SSR_LAYERS_2``; the "depth layers" part of
``ssr_common.glsl``), reading ``GBufferTextures.back_depth`` and the second
layer; without them the programs are today's.

The glossy modes (``SSRParams.glossy``: ``blur``, ``mip``, ``stochastic``, and
the roughness cut-off) are passes around the same marches (:func:`glossy_pass`,
which :func:`ssr_pass` runs for them), the twins of :mod:`ssrtruth.glossy_ssr`.

A user's own SSR fragment shader runs in the same place (:func:`load_user_shader`,
:func:`user_ssr_pass`), written against the interface documented in
``raster/shaders/user_ssr_template.glsl``; an adapter pass turns its outputs into
the built-in passes' layout, so the composite and :func:`read_trace` serve both.
"""

from __future__ import annotations

import hashlib
import re
import time
from contextlib import contextmanager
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

__all__ = ["SSRTextures", "fused_fma", "read_trace", "ssr_pass", "glossy_pass", "read_lobe_sample", "trace",
           "check_layer_textures",
           "USER_OUTPUTS", "USER_UNIFORMS",
           "UserShader", "load_user_shader", "compile_user_shader", "user_ssr_pass", "check_user_trace"]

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
    # thickness_mode and layers (ssr_common.glsl, "depth layers"); the defaults compile today's passes
    if params.thickness_mode == "backface":
        defines["SSR_THICKNESS_BACKFACE"] = 1
    if params.layers == 2:
        defines["SSR_LAYERS_2"] = 1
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


def _targets(ctx, size: tuple[int, int], method: str, reuse: bool, slot: str = ""):
    """Result textures and their framebuffer; kept in ``ctx.extra`` per size,
    method and ``slot`` (the glossy modes' intermediate marches) when ``reuse``."""
    cache = ctx.extra.setdefault(_TARGETS_KEY, {})
    key = (size, method, slot) if slot else (size, method)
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

    Notes
    -----
    With ``params.glossy`` other than ``none`` the pass is the glossy mode's
    passes together (:func:`glossy_pass`): the normal mask, the march (K lobe
    marches, their accumulation and the resolve for ``stochastic``; the colour
    pyramid and the fetch for ``mip``).
    """
    entry = _glsl_method(method)
    camera = textures.camera
    params = (params or SSRParams()).resolved(camera)
    check_layer_textures(textures, params)  # before any pass
    if params.glossy != "none":
        return glossy_pass(ctx, textures, method=method, params=params, reuse=reuse, pyramid=pyramid)
    return _march(ctx, textures, entry, params, reuse=reuse, pyramid=pyramid)


def _march(ctx, textures: GBufferTextures, entry: Method, params: SSRParams, *, reuse: bool = True, pyramid=None,
           normal=None, slot: str = "") -> SSRTextures:
    """The method's march (``params`` resolved); ``normal`` replaces the G-buffer's normal texture (xyz the
    normal, w != 0 where traced), ``slot`` names a separate set of reused targets."""
    method = entry.name
    camera = textures.camera
    prog = program(ctx, VERTEX_SHADER, entry.glsl_shader, defines=_defines(ctx, entry, params))
    uniforms = {**_camera_uniforms(camera), **_parameter_uniforms(params, camera)}
    for name, value in uniforms.items():
        if name in prog:  # unused uniforms are optimised away by the compiler
            prog[name].value = value
    depth = textures.linear_depth if params.depth == "linear" else textures.depth
    normal = textures.normal if normal is None else normal
    bindings = (("position_texture", textures.position), ("normal_texture", normal),
                ("depth_texture", depth), ("color_texture", textures.color)) + _layer_bindings(textures, params)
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
    with _depth_as_values(depth):
        _bind(prog, bindings)
        (result, hit_position, steps, color, framebuffer), cache, key = _targets(ctx, camera.size, method, reuse,
                                                                                 slot)
        fullscreen_pass(ctx, prog, framebuffer)
    check_errors(ctx, f"the SSR pass ({method})")
    return SSRTextures(camera=camera, method=method, params=params, result=result, hit_position=hit_position,
                       steps=steps, color=color, framebuffer=framebuffer, _cache=cache, _cache_key=key)


def check_layer_textures(textures: GBufferTextures, params: SSRParams) -> None:
    """:class:`InputError` naming the parameter where ``params`` asks for a depth layer ``textures`` lack:
    :func:`ssrtruth.kernels.check_layers`, the rule of the Dr.Jit kernels."""
    from ssrtruth.kernels import check_layers

    check_layers(textures, params, remedy="the raster pipeline renders it for this option")


def _layer_bindings(textures: GBufferTextures, params: SSRParams) -> tuple:
    """The samplers of ``thickness_mode`` and ``layers`` (none with the defaults)."""
    check_layer_textures(textures, params)
    bindings = ()
    if params.thickness_mode == "backface":
        bindings += (("back_depth_texture", textures.back_depth),)
    if params.layers == 2:
        bindings += (("second_depth_texture", textures.second_depth), ("second_color_texture",
                                                                        textures.second_color))
    return bindings


# ------------------------------------------------------------ glossy modes
# SSRParams.glossy as ssrtruth.glossy_ssr runs it, in passes an engine would run:
# a normal pass (raster/shaders/glossy_normal_fragment.glsl) decides which pixels
# a march traces and on which normal; the method's own fragment shader marches
# (its normal texture replaced, nothing else changed); `mip` then builds the
# mean-colour pyramid (glossy_pyramid_compute.glsl) and fetches from it
# (glossy_fetch_fragment.glsl); `stochastic` runs K lobe samples, each a normal
# pass, a march and an accumulation (glossy_accumulate_fragment.glsl, ping-pong
# between two sets of float targets), then a resolve into the SSR pass's layout.
_GLOSSY_KEY = "ssrtruth.ssr.glossy"
#: The stochastic mode's running sums: (components, dtype) of each target (glossy_accumulate_fragment.glsl).
_SUM_FORMATS = ((4, "f4"), (4, "f4"), (4, "f4"), (4, "f4"), (4, "i4"))


def _glossy_targets(ctx, size: tuple[int, int], name: str, formats) -> tuple[list, object]:
    """Textures of ``formats`` ((components, dtype) each, nearest-filtered) and their framebuffer, kept in
    ``ctx.extra`` per size and name across frames."""
    import moderngl

    cache = ctx.extra.setdefault(_GLOSSY_KEY, {})
    key = (size, name)
    if key not in cache:
        made = [ctx.texture(size, components, dtype=dtype) for components, dtype in formats]
        for texture in made:
            texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        cache[key] = (made, ctx.framebuffer(color_attachments=made))
    return cache[key]


def _glossy_program(ctx, fragment: str, defines: dict | None = None):
    defines = {**{f"END_REASON_{reason.name}": int(reason) for reason in EndReason}, **(defines or {})}
    return program(ctx, VERTEX_SHADER, fragment, defines=defines)


def _glossy_programs(ctx, params: SSRParams) -> None:
    """Compile the programs of ``params.glossy`` (so that a timed pass does not)."""
    if params.glossy in ("blur", "mip"):
        _glossy_program(ctx, "glossy_normal_fragment", {"GLOSSY_MASK": 1, "GLOSSY_KEEP": 1})
    if params.glossy == "mip":
        _glossy_program(ctx, "glossy_fetch_fragment")
    if params.glossy == "stochastic":
        _glossy_program(ctx, "glossy_normal_fragment", {"GLOSSY_MASK": 1})
        _glossy_program(ctx, "glossy_normal_fragment", {"GLOSSY_SAMPLE": 1})
        _glossy_program(ctx, "glossy_accumulate_fragment", {"GLOSSY_ACCUMULATE": 1})
        _glossy_program(ctx, "glossy_accumulate_fragment", {"GLOSSY_RESOLVE": 1})


def _bind(prog, bindings) -> None:
    """Bind ``bindings`` ((sampler name, texture) pairs) to texture units in order; names the compiler
    dropped are skipped."""
    for unit, (name, texture) in enumerate(bindings):
        texture.use(location=unit)
        if name in prog:
            prog[name].value = unit


@contextmanager
def _depth_as_values(depth):
    """A depth attachment read with texelFetch must not be in compare mode: off inside, restored after."""
    compare = depth.compare_func if getattr(depth, "depth", False) else ""
    if compare:
        depth.compare_func = ""
    try:
        yield
    finally:
        if compare:
            depth.compare_func = compare


def _run(ctx, prog, framebuffer, textures: dict, uniforms: dict) -> None:
    """One full-screen pass of ``prog``: ``textures`` (sampler name -> texture) bound to units in order,
    ``uniforms`` set (names the compiler dropped skipped)."""
    _bind(prog, textures.items())
    for name, value in uniforms.items():
        if name in prog:
            prog[name].value = value
    fullscreen_pass(ctx, prog, framebuffer)


def _nearest(*textures) -> None:
    """Integer textures are incomplete (read as 0) with linear filtering: read every target nearest."""
    import moderngl

    for texture in textures:
        texture.filter = (moderngl.NEAREST, moderngl.NEAREST)


def _lattice(sample: int, count: int, generator: int) -> tuple[float, float]:
    """Lattice point ``sample`` of ``count`` before its per-pixel shift (rounded to float32 as a uniform, as
    Dr.Jit rounds the constants it adds)."""
    return (sample + 0.5) / count, ((sample * generator) % count) / count


def read_lobe_sample(ctx, textures: GBufferTextures, *, params: SSRParams,
                     sample: int) -> tuple[np.ndarray, np.ndarray]:
    """Run the stochastic mode's normal pass for lobe sample ``sample`` of ``params.glossy_rays`` and read it
    back: the GLSL twin of :func:`ssrtruth.kernels.glossy.visible_normals` (for checks and pictures).

    Returns
    -------
    normal : (H, W, 3) float32
        The sampled microfacet normal (view space) on the glossy pixels the mode traces, 0 elsewhere.
    weight : (H, W) float32
        Its weight ``G1(wi)``, 0 elsewhere and where the reflected direction is below the surface.
    """
    from ssrtruth.kernels.glossy import lattice_generator, pcg_hash_int

    params = params.resolved(textures.camera)
    count = int(params.glossy_rays)
    if isinstance(sample, bool) or not isinstance(sample, (int, np.integer)) or not 0 <= sample < count:
        raise InputError.for_parameter("sample", sample, f"must be an integer between 0 and {count - 1}")
    (normal, weight), framebuffer = _glossy_targets(ctx, textures.camera.size, "sample", ((4, "f4"), (4, "f4")))
    _run(ctx, _glossy_program(ctx, "glossy_normal_fragment", {"GLOSSY_SAMPLE": 1}), framebuffer,
         {"position_texture": textures.position, "normal_texture": textures.normal,
          "material_texture": textures.material},
         {"size": textures.camera.size, "roughness_cutoff": float(params.roughness_cutoff),
          "seed_hash": pcg_hash_int(int(params.glossy_seed) & 0xFFFFFFFF),
          "lattice": _lattice(int(sample), count, lattice_generator(count))})
    check_errors(ctx, "the glossy sample pass")
    return read_image(normal, components=3), read_image(weight, components=1)


def glossy_pass(ctx, textures: GBufferTextures, *, method: str = "screen", params: SSRParams | None = None,
                reuse: bool = True, pyramid=None) -> SSRTextures:
    """Run an SSR method with its glossy mode (``params.glossy``) over a G-buffer on the GPU.

    The GLSL twin of :func:`ssrtruth.ssr.trace` with a glossy mode (specified in
    :mod:`ssrtruth.ssr_params`, "Glossy modes"; driver :mod:`ssrtruth.glossy_ssr`):

    - pixels rougher than ``roughness_cutoff`` are not traced (no hit, reason
      ``not traced``) in every mode;
    - ``blur``: the mirror march (the composite's ``blur`` blurs);
    - ``mip``: the mirror march, then each glossy hit's colour fetched
      trilinearly from the mean-colour pyramid
      (:func:`~ssrtruth.raster.pyramid.colour_pyramid_pass`, all
      :func:`~ssrtruth.ssr_params.hiz_level_limit` levels) at the cone's level;
    - ``stochastic``: the mirror pixels marched once, then ``glossy_rays``
      passes of (sampled normals and weights, the method's march on them,
      accumulation), then the resolve.

    Parameters and result as :func:`ssr_pass` (``glossy`` ``none``: the mirror
    march alone; ``reuse`` applies to the result, the intermediate targets are
    always the context's, kept across frames). Roughness is the G-buffer's
    ``material`` alpha (GGX).
    """
    from ssrtruth.ssr_params import hiz_level_limit

    from .pyramid import colour_pyramid_pass, pyramid_pass, uses_pyramid

    entry = _glsl_method(method)
    camera = textures.camera
    params = (params or SSRParams()).resolved(camera)
    if params.glossy == "none":
        return _march(ctx, textures, entry, params, reuse=reuse, pyramid=pyramid)
    if uses_pyramid(entry) and pyramid is None:  # once for every march of the frame
        pyramid = pyramid_pass(ctx, textures, levels=params.hiz_levels)
    size = camera.size
    cutoff = {"size": size, "roughness_cutoff": float(params.roughness_cutoff)}
    gbuffer = {"position_texture": textures.position, "normal_texture": textures.normal,
               "material_texture": textures.material}
    keep = params.glossy in ("blur", "mip")  # the mirror march traces the glossy pixels too
    (mask,), mask_framebuffer = _glossy_targets(ctx, size, "mask", ((4, "f4"),))
    mask_defines = {"GLOSSY_MASK": 1, **({"GLOSSY_KEEP": 1} if keep else {})}
    _run(ctx, _glossy_program(ctx, "glossy_normal_fragment", mask_defines), mask_framebuffer, gbuffer, cutoff)
    if params.glossy == "blur":
        return _march(ctx, textures, entry, params, reuse=reuse, pyramid=pyramid, normal=mask)
    march = _march(ctx, textures, entry, params, pyramid=pyramid, normal=mask, slot=f"glossy-{params.glossy}")
    _nearest(march.result, march.hit_position, march.steps, march.color)
    (result, hit_position, steps, color, framebuffer), cache, key = _targets(ctx, size, method, reuse)
    if params.glossy == "mip":
        levels = hiz_level_limit(*size)
        colours = colour_pyramid_pass(ctx, textures, levels=levels)
        _run(ctx, _glossy_program(ctx, "glossy_fetch_fragment"), framebuffer,
             {"march_result": march.result, "march_position": march.hit_position, "march_steps": march.steps,
              "march_color": march.color, "normal_texture": textures.normal, "material_texture": textures.material,
              "pyramid_texture": colours}, {**cutoff, "levels": levels})
    else:
        from ssrtruth.kernels.glossy import lattice_generator, pcg_hash_int

        count = int(params.glossy_rays)
        generator = lattice_generator(count)
        sample_targets, sample_framebuffer = _glossy_targets(ctx, size, "sample", ((4, "f4"), (4, "f4")))
        sums = [_glossy_targets(ctx, size, f"sums-{n}", _SUM_FORMATS) for n in (0, 1)]
        sample_program = _glossy_program(ctx, "glossy_normal_fragment", {"GLOSSY_SAMPLE": 1})
        accumulate = _glossy_program(ctx, "glossy_accumulate_fragment", {"GLOSSY_ACCUMULATE": 1})
        seed = {**cutoff, "seed_hash": pcg_hash_int(int(params.glossy_seed) & 0xFFFFFFFF)}
        for sample in range(count):
            _run(ctx, sample_program, sample_framebuffer, gbuffer,
                 {**seed, "lattice": _lattice(sample, count, generator)})
            ray = _march(ctx, textures, entry, params, pyramid=pyramid, normal=sample_targets[0], slot="glossy-lobe")
            _nearest(ray.result, ray.hit_position, ray.steps, ray.color)
            previous, (_, into) = sums[(sample + 1) % 2][0], sums[sample % 2]
            _run(ctx, accumulate, into,
                 {"previous_color": previous[0], "previous_weight": previous[1], "previous_hit": previous[2],
                  "previous_position": previous[3], "previous_steps": previous[4], "ray_result": ray.result,
                  "ray_position": ray.hit_position, "ray_steps": ray.steps, "ray_color": ray.color,
                  "ray_weight": sample_targets[1]}, {"size": size, "first": int(sample == 0)})
        last = sums[(count - 1) % 2][0]
        _run(ctx, _glossy_program(ctx, "glossy_accumulate_fragment", {"GLOSSY_RESOLVE": 1}), framebuffer,
             {"normal_texture": textures.normal, "material_texture": textures.material, "sum_color": last[0],
              "sum_weight": last[1], "sum_hit": last[2], "sum_position": last[3], "sum_steps": last[4],
              "mirror_result": march.result, "mirror_position": march.hit_position, "mirror_steps": march.steps,
              "mirror_color": march.color}, cutoff)
    check_errors(ctx, f"the glossy SSR passes ({method}, {params.glossy})")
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
    _glossy_programs(ctx, resolved)
    ctx.finish()
    start = time.perf_counter()
    ssr = ssr_pass(ctx, textures, method=method, params=params)
    ctx.finish()
    seconds = time.perf_counter() - start
    return read_trace(ssr, seconds=seconds)


# ------------------------------------------------------------ a user's shader
#: Outputs of a user's SSR shader (raster/shaders/user_ssr_template.glsl): name -> (location, GLSL type).
USER_OUTPUTS = {"ssr_hit": (0, "vec4"), "ssr_hit_position": (1, "vec4"), "ssr_steps": (2, "ivec4"),
                "ssr_color": (3, "vec4")}
#: The one output a user's shader must declare.
REQUIRED_OUTPUT = "ssr_hit"
#: Uniforms the pipeline sets in a user's shader: name -> GLSL type (the template documents each).
USER_UNIFORMS = {
    "gbuffer_position": "sampler2D", "gbuffer_normal": "sampler2D", "gbuffer_color": "sampler2D",
    "gbuffer_material": "sampler2D", "gbuffer_depth": "sampler2D", "gbuffer_linear_depth": "sampler2D",
    "resolution": "vec2", "projection": "mat4", "inverse_projection": "mat4", "view_to_world": "mat4",
    "world_to_view": "mat4", "near": "float", "far": "float",
    "max_steps": "int", "binary_steps": "int", "thickness": "float", "max_distance": "float",
    # The depth layers, rendered where the SSR parameters read them (thickness_mode "backface", layers 2).
    "gbuffer_back_depth": "sampler2D", "gbuffer_second_depth": "sampler2D", "gbuffer_second_color": "sampler2D",
    "gbuffer_second_normal": "sampler2D", "thickness_mode": "int", "layers": "int",
}
#: The depth-layer samplers of :data:`USER_UNIFORMS`: GBufferTextures attribute, and the option that renders it.
USER_LAYER_SAMPLERS = {
    "gbuffer_back_depth": ("back_depth", "--thickness-mode backface or --layers 2"),
    "gbuffer_second_depth": ("second_depth", "--layers 2"),
    "gbuffer_second_color": ("second_color", "--layers 2"),
    "gbuffer_second_normal": ("second_normal", "--layers 2"),
}
#: ``thickness_mode`` as the user's shader reads it.
THICKNESS_MODE_CODES = {"constant": 0, "backface": 1}
#: GL type enums (moderngl's ``Uniform.gl_type``) of the interface's GLSL types.
_GL_TYPES = {"float": 0x1406, "int": 0x1404, "vec2": 0x8B50, "mat4": 0x8B5C, "sampler2D": 0x8B5E}
#: A user shader's method name: it becomes file names (``raster-ssr-<name>.exr``) and report keys. The rule
#: of :func:`ssrtruth.external.check_result_name`, so that ``compare --ssr`` can take the result by that name.
_SHADER_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_]{0,39}")
_COMMENT = re.compile(r"//[^\n]*|/\*.*?\*/", re.DOTALL)
#: ``[layout(...)] out TYPE NAME;`` at global scope (function parameters end with ``,`` or ``)``).
# Interpolation qualifiers may sit between the layout and `out` (`layout(location = 2) flat out ivec4 ...`).
_OUTPUT_DECLARATION = re.compile(r"(?:\blayout\s*\(([^)]*)\)\s*)?(?:(?:flat|smooth|noperspective)\s+)?"
                                 r"\bout\s+(?:(?:highp|mediump|lowp)\s+)?(\w+)\s+(\w+)\s*;")
_LOCATION = re.compile(r"\blocation\s*=\s*(\d+)")
_USER_TARGETS_KEY = "ssrtruth.ssr.user_targets"


@dataclass(frozen=True, eq=False)
class UserShader:
    """A user's SSR fragment shader, read and checked against the interface.

    Attributes
    ----------
    name : str
        Its method name in the outputs and timings (default: the file's stem).
    path : str
        The file, as given.
    source : str
        The GLSL text, compiled as it is.
    outputs : frozenset of str
        The names of :data:`USER_OUTPUTS` it declares (``ssr_hit`` always).
    """

    name: str
    path: str
    source: str
    outputs: frozenset

    @property
    def sha256(self) -> str:
        """Hex digest of the source (recorded with the results)."""
        return hashlib.sha256(self.source.encode()).hexdigest()

    def describe(self) -> dict:
        """``{"file", "sha256", "outputs"}`` for the raster's metadata."""
        return {"file": self.path, "sha256": self.sha256, "outputs": sorted(self.outputs)}


def _shader_outputs(source: str, path: str) -> frozenset:
    """The interface outputs ``source`` declares; :class:`InputError` (parameter ``shader``) for a
    missing ``ssr_hit``, an output not in the interface, or one at another location or type."""
    declared = {}
    for match in _OUTPUT_DECLARATION.finditer(source):
        layout, glsl_type, name = match.groups()
        if name not in USER_OUTPUTS:
            raise InputError.for_parameter("shader", path, f"declares the output {name!r}, not one of the "
                                           f"interface's ({', '.join(USER_OUTPUTS)}; see user_ssr_template.glsl)")
        location, wanted = USER_OUTPUTS[name]
        found = _LOCATION.search(layout or "")
        if found is None or int(found.group(1)) != location or glsl_type != wanted:
            raise InputError.for_parameter("shader", path, f"output {name!r} must be declared "
                                           f"'layout(location = {location}) out {wanted} {name};'")
        declared[name] = location
    if REQUIRED_OUTPUT not in declared:
        raise InputError.for_parameter("shader", path, "declares no output 'layout(location = 0) out vec4 ssr_hit;' "
                                       "(the hit's UV, hit flag and confidence; see user_ssr_template.glsl)")
    return frozenset(declared)


def load_user_shader(path, *, name: str | None = None) -> UserShader:
    """Read a user's SSR fragment shader and check it against the interface.

    The interface (``raster/shaders/user_ssr_template.glsl``, loaded by
    :func:`ssrtruth.raster.programs.shader_source` as ``user_ssr_template``):
    the uniforms of :data:`USER_UNIFORMS`, the outputs of :data:`USER_OUTPUTS`.
    Compiling needs a GL context: :func:`compile_user_shader` (or the first
    :func:`user_ssr_pass`).

    Parameters
    ----------
    path : str or os.PathLike
        A GLSL fragment shader file (UTF-8), starting with a ``#version`` line.
    name : str, optional
        Its method name (1-40 letters, digits or ``_``, not starting with
        ``_``; not a built-in method's or variant's name). Default: the file's stem.

    Raises
    ------
    InputError
        One line naming the file (parameter ``shader``) or the name
        (``shader_name``): no such file, not text, no ``#version``, no
        ``ssr_hit`` output, an output outside the interface, a bad name.
    """
    from pathlib import Path

    from ssrtruth.vocabulary import METHODS, VARIANTS

    shown = str(path)
    file = Path(path)
    if not file.is_file():
        raise InputError.for_parameter("shader", shown, "no such file" if not file.exists() else "not a file")
    try:
        source = file.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError.for_parameter("shader", shown, "not a text file (UTF-8 expected)") from None
    except OSError as exc:
        raise InputError.for_parameter("shader", shown, f"cannot be read ({exc.strerror or exc})") from None
    code = _COMMENT.sub(" ", source)
    if not code.lstrip().startswith("#version"):
        raise InputError.for_parameter("shader", shown, "must begin with a #version line (e.g. '#version 430')")
    outputs = _shader_outputs(code, shown)
    from_stem = name is None
    if from_stem:
        if not _SHADER_NAME.fullmatch(file.stem):
            raise InputError.for_parameter("shader_name", None, f"needed: the stem {file.stem!r} of {shown!r} cannot "
                                           "name a result (1-40 letters, digits or '_', not starting with '_')")
        name = file.stem
    elif not isinstance(name, str) or not _SHADER_NAME.fullmatch(name):
        raise InputError.for_parameter("shader_name", name, "must be 1-40 letters, digits or '_', not starting "
                                       "with '_'")
    if name in METHODS or name in VARIANTS:
        if from_stem:
            raise InputError.for_parameter("shader_name", None, f"needed: the stem {name!r} of {shown!r} is a "
                                           "built-in method's or variant's name")
        raise InputError.for_parameter("shader_name", name, "is a built-in method's or variant's name; choose another")
    return UserShader(name=name, path=shown, source=source, outputs=outputs)


def compile_user_shader(ctx, shader: UserShader):
    """The shader linked with ``fullscreen_vertex`` (cached per context), its active uniforms checked
    against :data:`USER_UNIFORMS`.

    Raises
    ------
    InputError
        One line naming the file (parameter ``shader``): the compiler log's
        first error, or a uniform outside the interface or of another type.
    """
    import moderngl

    from .programs import source_program

    prog = source_program(ctx, VERTEX_SHADER, shader.source, parameter="shader", value=shader.path)
    for name in prog:
        member = prog[name]
        if isinstance(member, moderngl.UniformBlock) or (isinstance(member, moderngl.Uniform)
                                                          and not name.startswith("gl_")):
            wanted = USER_UNIFORMS.get(name)
            if wanted is None:
                raise InputError.for_parameter("shader", shader.path, f"uses the uniform {name!r}, which the "
                                               "interface does not set (see user_ssr_template.glsl)")
            if member.gl_type != _GL_TYPES[wanted] or member.array_length != 1:
                raise InputError.for_parameter("shader", shader.path, f"uniform {name!r} must be declared "
                                               f"'uniform {wanted} {name};'")
    return prog


def _user_uniforms(camera: Camera, params: SSRParams) -> dict:
    """The interface's non-sampler uniforms (float32 once set)."""
    return {
        "resolution": (float(camera.width), float(camera.height)),
        "projection": camera.projection_matrix,
        "inverse_projection": np.linalg.inv(camera.projection_matrix),
        "view_to_world": camera.camera_to_world,
        "world_to_view": camera.view_matrix,
        "near": float(camera.near), "far": float(camera.far),
        "max_steps": int(params.max_steps), "binary_steps": int(params.binary_steps),
        "thickness": float(params.thickness), "max_distance": float(params.max_distance),
        "thickness_mode": THICKNESS_MODE_CODES[params.thickness_mode], "layers": int(params.layers),
    }


def _user_targets(ctx, size: tuple[int, int], name: str):
    """Where the user's shader writes (the layout of :data:`USER_OUTPUTS`), kept per size and name."""
    cache = ctx.extra.setdefault(_USER_TARGETS_KEY, {})
    key = (size, name)
    if key not in cache:
        textures = [ctx.texture(size, 4, dtype="f4"), ctx.texture(size, 4, dtype="f4"),
                    ctx.texture(size, 4, dtype="i4"), ctx.texture(size, 4, dtype="f4")]
        cache[key] = (textures, ctx.framebuffer(color_attachments=textures))
    return cache[key]


def user_ssr_pass(ctx, textures: GBufferTextures, shader: UserShader, *, params: SSRParams | None = None,
                  reuse: bool = True, timer=None, timer_name: str | None = None) -> SSRTextures:
    """Run a user's SSR shader over a G-buffer, its result in the built-in passes' layout.

    Two passes: the user's (into its own targets, :data:`USER_OUTPUTS`), then
    ``user_ssr_adapter_fragment``, which writes what :func:`read_trace` and the
    composite read: the hit's UV as project pixels, the optional outputs the
    shader lacks from the G-buffer at the hit's pixel, non-reflective pixels
    cleared.

    Parameters
    ----------
    ctx : moderngl.Context
    textures : GBufferTextures
    shader : UserShader
        From :func:`load_user_shader`.
    params : SSRParams, optional
        Resolved for ``textures.camera``; the shader reads ``max_steps``,
        ``binary_steps``, ``thickness`` and ``max_distance``.
    reuse : bool
        As for :func:`ssr_pass`.
    timer : ssrtruth.raster.context.PassTimer, optional
        Times the user's pass alone (not the adapter) as ``timer_name``
        (default ``ssr-<name>``).

    Returns
    -------
    SSRTextures
        ``method`` is ``shader.name``.

    Raises
    ------
    InputError
        One line naming the file: it does not compile (the log's first
        error), or it uses a uniform outside the interface or of another type.
    RasterError
        If GL records an error.
    """
    from contextlib import nullcontext

    from .programs import set_uniforms

    camera = textures.camera
    params = (params or SSRParams()).resolved(camera)
    prog = compile_user_shader(ctx, shader)
    set_uniforms(prog, **_user_uniforms(camera, params))
    bindings = (("gbuffer_position", textures.position), ("gbuffer_normal", textures.normal),
                ("gbuffer_color", textures.color), ("gbuffer_material", textures.material),
                ("gbuffer_depth", textures.depth), ("gbuffer_linear_depth", textures.linear_depth))
    for name, (attribute, option) in USER_LAYER_SAMPLERS.items():
        if name not in prog:
            continue
        layer = getattr(textures, attribute)
        if layer is None:
            raise InputError.for_parameter("shader", shader.path, f"reads {name}, which this G-buffer lacks: "
                                           f"give {option} so that the pipeline renders it")
        bindings += ((name, layer),)
    user_outputs, user_framebuffer = _user_targets(ctx, camera.size, shader.name)
    adapter = program(ctx, VERTEX_SHADER, "user_ssr_adapter_fragment")
    with _depth_as_values(textures.depth):
        _bind(prog, bindings)
        with timer.measure(timer_name or f"ssr-{shader.name}") if timer else nullcontext():
            fullscreen_pass(ctx, prog, user_framebuffer)
    check_errors(ctx, f"the SSR pass of shader {shader.path!r}")
    adapter_inputs = (("user_hit", user_outputs[0]), ("user_hit_position", user_outputs[1]),
                      ("user_steps", user_outputs[2]), ("user_color", user_outputs[3]),
                      ("gbuffer_position", textures.position), ("gbuffer_normal", textures.normal),
                      ("gbuffer_color", textures.color))
    for unit, (name, texture) in enumerate(adapter_inputs):
        texture.use(location=unit)
        if name in adapter:
            adapter[name].value = unit
    adapter["size"].value = camera.size  # ivec2: set_uniforms would write floats
    set_uniforms(adapter, has_hit_position=int("ssr_hit_position" in shader.outputs),
                 has_steps=int("ssr_steps" in shader.outputs), has_color=int("ssr_color" in shader.outputs))
    (result, hit_position, steps, color, framebuffer), cache, key = _targets(ctx, camera.size, shader.name, reuse)
    fullscreen_pass(ctx, adapter, framebuffer)
    check_errors(ctx, f"adapting the result of shader {shader.path!r}")
    return SSRTextures(camera=camera, method=shader.name, params=params, result=result, hit_position=hit_position,
                       steps=steps, color=color, framebuffer=framebuffer, _cache=cache, _cache_key=key)


def check_user_trace(trace: Trace, shader: UserShader, reflective: np.ndarray | None = None) -> Trace:
    """Refuse a user shader's result whose hits are not usable: a UV that is not
    finite or outside [0, 1], or a hit position or colour that is not finite.

    Parameters
    ----------
    trace : Trace
        From :func:`read_trace` of :func:`user_ssr_pass` (non-reflective pixels are cleared already).
    reflective : (H, W) bool array, optional
        Only these pixels are checked (default: all).

    Returns
    -------
    Trace
        ``trace`` itself.

    Raises
    ------
    InputError
        One line (parameter ``shader``): how many pixels, and the first (row, column).
    """
    height, width = trace.hit.shape
    claimed = trace.hit if reflective is None else trace.hit & reflective
    x, y = trace.hit_pixel[..., 0], trace.hit_pixel[..., 1]
    with np.errstate(invalid="ignore"):
        bad_uv = ~(np.isfinite(x) & np.isfinite(y) & (x >= 0) & (x <= width) & (y >= 0) & (y <= height))
    problems = (("a UV that is not finite or outside [0, 1]", bad_uv),
                ("a hit position that is not finite", ~np.isfinite(trace.hit_position).all(axis=-1)),
                ("a colour that is not finite", ~np.isfinite(trace.color).all(axis=-1)))
    for what, mask in problems:
        bad = claimed & mask
        if bad.any():
            row, col = (int(v) for v in np.argwhere(bad)[0])
            raise InputError.for_parameter("shader", shader.path, f"{int(bad.sum())} reflective pixels claim a hit "
                                           f"at {what} (the first at row {row}, column {col})")
    return trace
