"""The headless GL context, GL error checks and per-pass timers."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from ssrtruth.exceptions import InputError

__all__ = ["RasterError", "create_context", "renderer", "is_software", "check_errors", "release_framebuffers",
           "PassTimer"]

#: Needed for compute-free fragment passes with integer textures, texelFetch and
#: explicit attribute locations.
GL_VERSION = 430


class RasterError(InputError):
    """The GL pipeline cannot run what was asked (no context, a shader that does
    not compile, a GL error, something the rasterizer cannot show). One line."""


def create_context(*, backend: str = "egl"):
    """A standalone (headless) moderngl context, OpenGL >= 4.3.

    Raises
    ------
    RasterError
        When no context can be created (no EGL, no driver, too old a GL).
    """
    try:
        import moderngl
    except ImportError as exc:  # a broken install
        raise RasterError(f"moderngl: cannot be imported ({exc})") from None
    try:
        ctx = moderngl.create_standalone_context(backend=backend, require=GL_VERSION)
    except Exception as exc:
        detail = " ".join(str(exc).split()) or type(exc).__name__
        raise RasterError(f"GL context ({backend}): cannot be created: {detail}") from None
    ctx.extra = {"ssrtruth.idle_framebuffer": ctx.simple_framebuffer((1, 1))}
    return ctx


def release_framebuffers(ctx, *framebuffers) -> None:
    """Release framebuffers safely.

    moderngl re-binds the last used framebuffer when it creates the next one;
    if that one was deleted, GL reports GL_INVALID_OPERATION. A 1x1 framebuffer
    kept for the context's lifetime is bound first.
    """
    idle = (ctx.extra or {}).get("ssrtruth.idle_framebuffer")
    if idle is not None:
        idle.use()
    for framebuffer in framebuffers:
        framebuffer.release()


def renderer(ctx) -> str:
    """The driver's renderer string, e.g. ``llvmpipe (LLVM 15.0.6, 256 bits)``."""
    return str(ctx.info.get("GL_RENDERER", "unknown"))


def is_software(ctx) -> bool:
    """Whether the context renders on the CPU (llvmpipe, softpipe, swrast)."""
    name = renderer(ctx).lower()
    return any(word in name for word in ("llvmpipe", "softpipe", "swrast", "software"))


def check_errors(ctx, what: str) -> None:
    """Raise :class:`RasterError` if GL recorded an error during ``what``."""
    error = ctx.error
    if error != "GL_NO_ERROR":
        raise RasterError(f"GL: {error} during {what}")


@dataclass
class PassTimer:
    """Times GL passes: timer queries on a real GPU, ``ctx.finish()`` and a
    wall clock on software renderers (whose timer queries return garbage).

    Use ``with timer.measure("ssr"): ...`` around each pass; ``samples`` holds
    the milliseconds of every measured run by pass name.
    """

    ctx: object
    use_queries: bool | None = None
    samples: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.use_queries is None:
            self.use_queries = not is_software(self.ctx)

    @property
    def clock(self) -> str:
        return "GL timer queries" if self.use_queries else "ctx.finish() + wall clock"

    def measure(self, name: str):
        return _Measurement(self, name)


class _Measurement:
    def __init__(self, timer: PassTimer, name: str):
        self.timer, self.name = timer, name

    def __enter__(self):
        ctx = self.timer.ctx
        if self.timer.use_queries:
            self.query = ctx.query(time=True)
            self.query.__enter__()
        else:
            ctx.finish()
            self.start = time.perf_counter()
        return self

    def __exit__(self, *exc):
        ctx = self.timer.ctx
        if self.timer.use_queries:
            self.query.__exit__(*exc)
            milliseconds = self.query.elapsed / 1e6
        else:
            ctx.finish()
            milliseconds = (time.perf_counter() - self.start) * 1e3
        if exc[0] is None:
            self.timer.samples.setdefault(self.name, []).append(milliseconds)
        return False
