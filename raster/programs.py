"""GLSL programs: sources are package data, loaded by name, compiled once per context."""

from __future__ import annotations

import hashlib
import re
from functools import lru_cache
from importlib import resources

import numpy as np

from .context import RasterError

__all__ = ["shader_source", "program", "source_program", "compiler_error_line", "set_uniforms", "fullscreen_pass"]


_INCLUDE = re.compile(r'^[ \t]*#include[ \t]+"([^"]+)\.glsl"[ \t]*$', re.MULTILINE)


def _read_shader(name: str):
    resource = resources.files("ssrtruth.raster").joinpath("shaders", f"{name}.glsl")
    return resource.read_text() if resource.is_file() else None


@lru_cache(maxsize=None)
def shader_source(name: str) -> str:
    """The text of ``raster/shaders/<name>.glsl``, its ``#include "other.glsl"``
    lines replaced by those files (from the same folder; each at most once,
    later includes of it dropped, as an include guard would)."""
    source = _read_shader(name)
    if source is None:
        raise RasterError(f"shader {name!r}: no such file in ssrtruth.raster/shaders")
    included: set[str] = set()

    def expand(text: str) -> str:
        def replace(match) -> str:
            other = match.group(1)
            if other in included:
                return ""
            included.add(other)
            body = _read_shader(other)
            if body is None:
                raise RasterError(f"shader {name!r}: includes {other + '.glsl'!r}, no such file in "
                                  "ssrtruth.raster/shaders")
            return expand(body).rstrip("\n")

        return _INCLUDE.sub(replace, text)

    return expand(source)


def _with_defines(source: str, defines: dict) -> str:
    if not defines:
        return source
    lines = source.splitlines(keepends=True)
    # #version must stay the first line.
    head = lines[0] if lines and lines[0].startswith("#version") else ""
    body = lines[1:] if head else lines
    block = "".join(f"#define {key} {value}\n" for key, value in sorted(defines.items()))
    return head + block + "".join(body)


def _first_error_line(log: str) -> str:
    for line in str(log).splitlines():
        line = line.strip()
        if line and ("error" in line.lower()):
            return line
    lines = [ln.strip() for ln in str(log).splitlines() if ln.strip()]
    return lines[0] if lines else "no log"


#: Where a compiler message starts with its position: Mesa's ``0:12(5): `` and NVIDIA's ``0(12) : ``.
_MESA_POSITION = re.compile(r"^\d+:(\d+)\((\d+)\):\s*")
_NVIDIA_POSITION = re.compile(r"^\d+\((\d+)\)\s*:\s*")


def compiler_error_line(log) -> str:
    """The first error of a GLSL compiler or linker log, in one line, its position
    written ``line L, column C: `` (Mesa) or ``line L: `` (NVIDIA) instead of the
    driver's source-string prefix."""
    line = _first_error_line(log)
    line = _MESA_POSITION.sub(lambda m: f"line {m.group(1)}, column {m.group(2)}: ", line, count=1)
    line = _NVIDIA_POSITION.sub(lambda m: f"line {m.group(1)}: ", line, count=1)
    return " ".join(line.split())


def _cache(ctx) -> dict:
    if not isinstance(ctx.extra, dict):
        ctx.extra = {}
    return ctx.extra.setdefault("ssrtruth.programs", {})


def source_program(ctx, vertex: str, fragment_source: str, *, parameter: str, value):
    """The linked program of one of our vertex shaders and a fragment shader given as
    text (a user's), cached in ``ctx.extra`` by the text's SHA-256.

    Parameters
    ----------
    vertex : str
        Shader name (file ``raster/shaders/<name>.glsl``).
    fragment_source : str
        The GLSL text, compiled as it is (no includes, no defines).
    parameter, value
        What a compile error names (e.g. ``"shader"`` and the file's path).

    Raises
    ------
    RasterError
        ``<parameter> <value>: does not compile: <first error of the log>``, one line.
    """
    key = ("source", vertex, hashlib.sha256(fragment_source.encode()).hexdigest())
    cache = _cache(ctx)
    if key not in cache:
        try:
            cache[key] = ctx.program(vertex_shader=shader_source(vertex), fragment_shader=fragment_source)
        except Exception as exc:  # moderngl.Error carries the compiler log
            raise RasterError.for_parameter(parameter, value,
                                            f"does not compile: {compiler_error_line(exc)}") from None
    return cache[key]


def program(ctx, vertex: str, fragment: str, *, defines: dict | None = None):
    """The linked program of two shaders, cached in ``ctx.extra``.

    Parameters
    ----------
    vertex, fragment : str
        Shader names (files ``raster/shaders/<name>.glsl``).
    defines : dict, optional
        ``#define`` lines inserted after ``#version`` (compile-time variants).

    Raises
    ------
    RasterError
        With the first error line of the compiler's log.
    """
    defines = dict(defines or {})
    key = ("program", vertex, fragment, tuple(sorted(defines.items())))
    cache = _cache(ctx)
    if key in cache:
        return cache[key]
    try:
        linked = ctx.program(vertex_shader=_with_defines(shader_source(vertex), defines),
                             fragment_shader=_with_defines(shader_source(fragment), defines))
    except Exception as exc:  # moderngl.Error carries the compiler log
        raise RasterError(f"shader {vertex}+{fragment}: does not compile: {_first_error_line(exc)}") from None
    cache[key] = linked
    return linked


def set_uniforms(prog, **values) -> None:
    """Set uniforms by name: numbers and booleans as values, arrays as float32
    bytes (square matrices transposed: GLSL is column-major). Names the
    compiler optimised away are skipped."""
    for name, value in values.items():
        if name not in prog:
            continue
        uniform = prog[name]
        if isinstance(value, (bool, np.bool_)):
            uniform.value = bool(value)
        elif isinstance(value, (int, float, np.integer, np.floating)):
            uniform.value = value
        else:
            array = np.asarray(value, dtype=np.float32)
            if array.ndim == 2 and array.shape[0] == array.shape[1]:
                array = array.T
            uniform.write(np.ascontiguousarray(array).tobytes())


def fullscreen_pass(ctx, prog, framebuffer) -> None:
    """Draw one triangle covering the framebuffer with ``prog`` (vertex shader ``fullscreen_vertex``)."""
    import moderngl

    arrays = ctx.extra.setdefault("ssrtruth.fullscreen_vao", {})
    vao = arrays.get(prog.glo)
    if vao is None:
        vao = arrays[prog.glo] = ctx.vertex_array(prog, [])
    framebuffer.use()
    ctx.disable(moderngl.DEPTH_TEST)
    vao.render(moderngl.TRIANGLES, vertices=3)
